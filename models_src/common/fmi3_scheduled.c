/* FMI 3.0 Scheduled Execution: the entry points of the build of a model with clocks.
 *
 * Included at the end of fmi3_layer.c when the generated variables.h defines FMI3_SCHEDULED_EXECUTION
 * (fmugen.py generate3 --scheduled; the other builds refuse these functions). The model's clocks are
 * constant periodic input clocks (fmi3_clock_table.inc, from the [[clock]] tables of its
 * variables.toml); an activation runs the clock's model partition, model_activate_partition.
 *
 * What this adds to the layers below:
 *  - the importer of fmi3InstantiateScheduledExecution's instance: the importer's preemption
 *    callbacks kept beside its log callback;
 *  - fmi3ActivateModelPartition: the state check, the clock, then the partition as one transaction,
 *    as fmi2DoStep takes a step: a tunable parameter set since is applied first; an activation the
 *    partition refuses (not its clock's next tick) is fmi3Error with nothing changed; a failure (a
 *    non-finite output) rolls the values back and enters the error state. The values set since the
 *    previous activation are the partition's inputs at its time (the layer's outputs_dirty flag);
 *  - preemption: an activation runs between the importer's lock and unlock callbacks. The partitions
 *    are short and exchange their outputs through the one instance, so a scheduler may preempt
 *    between activations, never inside one;
 *  - the clocks' intervals and shifts from the table; fmi3ExitInitializationMode refuses a period
 *    parameter that no longer equals its clock's interval (they are one quantity here);
 *  - refused in every state, with a log line: fmi3DoStep (fmi3InstantiateCoSimulation too, in
 *    fmi3_layer.c: this build is Scheduled Execution only), fmi3SetClock (not for Scheduled Execution), fmi3GetClock (no
 *    output clocks), setting intervals or shifts (constant clocks) and fractions (supportsFraction
 *    is false).
 */

/* One input clock: its FMI 3.0 value reference, name, interval, the Real parameter that is its
 * period in the model, and its priority (smallest first). */
typedef struct {
    fmi3ValueReference vr;
    const char *name;
    double interval; /* [s] */
    fmi2ValueReference period;
    unsigned priority;
} Fmi3Clock;

#include "fmi3_clock_table.inc"

/* The importer of a Scheduled Execution instance: the layer's Importer (first, so importer_of
 * finds it) and the preemption callbacks. */
typedef struct {
    Importer importer;
    fmi3LockPreemptionCallback lock_preemption;
    fmi3UnlockPreemptionCallback unlock_preemption;
} ScheduledImporter;

/* As BEGIN_FMI3_FUNCTION, for the rows of Scheduled Execution's own functions (SE_MASK_<function>). */
#define BEGIN_SE_FUNCTION(function)                     \
    ModelInstance *const m = (ModelInstance *)instance; \
    if (!fmi3_allowed(m, SE_MASK_##function, #function)) return fmi3Error

/* ------------------------------------------------------------------------------- instantiation */

/* The importer of an instance of fmi3InstantiateScheduledExecution: `boot` and the preemption
 * callbacks; NULL when memory runs out. */
static Importer *scheduled_importer(const Importer *boot, fmi3LockPreemptionCallback lock_preemption,
                                    fmi3UnlockPreemptionCallback unlock_preemption) {
    ScheduledImporter *importer = calloc(1, sizeof *importer);
    if (!importer) return NULL;
    importer->importer = *boot;
    importer->lock_preemption = lock_preemption;
    importer->unlock_preemption = unlock_preemption;
    return &importer->importer;
}

/* ------------------------------------------------------------------------------------- clocks */

/* The index in FMI3_CLOCKS (the model's CLOCK_<name>) of the clock `vr`; -1 with a log line. */
static int clock_index(const ModelInstance *m, const char *function, fmi3ValueReference vr) {
    for (int k = 0; k < NUM_CLOCKS; k++)
        if (FMI3_CLOCKS[k].vr == vr) return k;
    fmu_error(m, "%s: value reference %u is not an input clock of %s (its clocks are %u .. %u)", function, vr,
              MODEL_NAME, FMI3_CLOCKS[0].vr, FMI3_CLOCKS[NUM_CLOCKS - 1].vr);
    return -1;
}

static int clock_periods_are_intervals(const ModelInstance *m) {
    for (int k = 0; k < NUM_CLOCKS; k++) {
        const Fmi3Clock *c = &FMI3_CLOCKS[k];
        if (m->data.r[c->period] == c->interval) continue;
        fmu_error(m,
                  "fmi3ExitInitializationMode: %s = %.17g s is not allowed: it is the interval of the constant "
                  "clock %s, %.17g s",
                  fmu_real_name(c->period), m->data.r[c->period], c->name, c->interval);
        return 0;
    }
    return 1;
}

/* Every value reference of `vr` a clock (its index into `clocks`), and the arrays there. */
static int clock_indices(const ModelInstance *m, const char *function, const fmi3ValueReference vr[], size_t nvr,
                         const void *values, int clocks[]) {
    if (nvr > 0 && (!vr || !values)) {
        fmu_error(m, "%s: NULL array for %zu clocks", function, nvr);
        return 0;
    }
    for (size_t k = 0; k < nvr; k++)
        if ((clocks[k] = clock_index(m, function, vr[k])) < 0) return 0;
    return 1;
}

fmi3Status fmi3GetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                  fmi3Float64 intervals[], fmi3IntervalQualifier qualifiers[]) {
    BEGIN_SE_FUNCTION(fmi3GetIntervalDecimal);
    int clocks[NUM_CLOCKS];
    if (nvr > NUM_CLOCKS) return refuse(m, "fmi3GetIntervalDecimal", "more value references than clocks");
    if (!clock_indices(m, "fmi3GetIntervalDecimal", vr, nvr, qualifiers ? (void *)intervals : NULL, clocks))
        return fmi3Error;
    for (size_t k = 0; k < nvr; k++) {
        intervals[k] = FMI3_CLOCKS[clocks[k]].interval;
        qualifiers[k] = fmi3IntervalUnchanged; /* constant: the importer knows it from modelDescription.xml */
    }
    return fmi3OK;
}

fmi3Status fmi3GetShiftDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, fmi3Float64 shifts[]) {
    BEGIN_SE_FUNCTION(fmi3GetShiftDecimal);
    int clocks[NUM_CLOCKS];
    if (nvr > NUM_CLOCKS) return refuse(m, "fmi3GetShiftDecimal", "more value references than clocks");
    if (!clock_indices(m, "fmi3GetShiftDecimal", vr, nvr, shifts, clocks)) return fmi3Error;
    for (size_t k = 0; k < nvr; k++) shifts[k] = 0.0; /* every clock ticks first at the start time */
    return fmi3OK;
}

#define CONSTANT_CLOCKS "the clocks are constant: intervals and shifts are those of modelDescription.xml"
#define NO_FRACTIONS    "supportsFraction is false: fmi3GetIntervalDecimal and fmi3GetShiftDecimal give them"

REFUSED_CLOCK_FUNCTIONS(NO_FRACTIONS, CONSTANT_CLOCKS)

fmi3Status fmi3GetClock(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, fmi3Clock values[]) {
    return refuse(instance, "fmi3GetClock", "the FMU has no output clocks; its input clocks are not read");
}

fmi3Status fmi3SetClock(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, const fmi3Clock values[]) {
    return refuse(instance, "fmi3SetClock",
                  "not in Scheduled Execution (FMI 3.0, section 2.2.9): fmi3ActivateModelPartition activates a clock");
}

/* ---------------------------------------------------------------------------------- activation */

static void lock_preemption(const ModelInstance *m) {
    const ScheduledImporter *importer = (const ScheduledImporter *)importer_of(m);
    if (importer->lock_preemption) importer->lock_preemption();
}

static void unlock_preemption(const ModelInstance *m) {
    const ScheduledImporter *importer = (const ScheduledImporter *)importer_of(m);
    if (importer->unlock_preemption) importer->unlock_preemption();
}

/* The partition of clock `clock` at t as one transaction (see the file's comment). */
static fmi3Status activate(ModelInstance *m, int clock, double t) {
    fmi2Status status;
    m->before_step = m->data;
    if (apply_parameters_if_dirty(m) != fmi2OK) {
        m->data = m->before_step; /* a changed tunable parameter the model refuses: a refused value */
        return fmi3Error;
    }
    status = model_activate_partition(m, clock, t, m->data.outputs_dirty);
    if (status == fmi2OK) {
        m->data.time = t;
        m->data.outputs_dirty = 0; /* the partition took the values set as its inputs */
        if (check_outputs_finite(m) == fmi2OK) return fmi3OK;
        status = fmi2Error;
    }
    m->data = m->before_step;
    if (status != fmi2Discard) m->data.state = STATE_ERROR;
    return fmi3Error;
}

fmi3Status fmi3ActivateModelPartition(fmi3Instance instance, fmi3ValueReference clockReference,
                                      fmi3Float64 activationTime) {
    BEGIN_SE_FUNCTION(fmi3ActivateModelPartition);
    const int clock = clock_index(m, "fmi3ActivateModelPartition", clockReference);
    fmi3Status status;
    if (clock < 0) return fmi3Error;
    if (!isfinite(activationTime)) {
        fmu_error(m, "fmi3ActivateModelPartition: activationTime = %g s is not finite", activationTime);
        return fmi3Error;
    }
    lock_preemption(m);
    status = activate(m, clock, activationTime);
    unlock_preemption(m);
    return status;
}

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint, fmi3Float64 communicationStepSize,
                      fmi3Boolean noSetFMUStatePriorToCurrentPoint, fmi3Boolean *eventHandlingNeeded,
                      fmi3Boolean *terminateSimulation, fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime) {
    return refuse(instance, "fmi3DoStep", NOT_SCHEDULED_EXECUTION("Co-Simulation") "; fmi3ActivateModelPartition");
}
