/* FMI 3.0 Scheduled Execution: the clock functions of every FMI 3.0 build, over the core.
 *
 * A model with clocks (the generated variables.h defines FMI3_SCHEDULED_EXECUTION: fmugen generate3
 * --scheduled) has input clocks of every kind FMI 3.0 gives them (intervalVariability; the table
 * fmi3_clock_table.inc, from the [[clock]] tables of its variables.toml); an activation runs the
 * clock's model partition, model_activate_partition. A Co-Simulation build with clocks
 * (MODEL_HAS_CS_CLOCKS, [[co_simulation_clock]] tables) shares the clock table, the intervals and
 * fmi3GetIntervalDecimal/fmi3GetShiftDecimal (in the rows of fmi3_states.h's MASK_<function>), its
 * clocks activated by fmi3SetClock in Event Mode (fmi3_layer.c) and their intervals moved on at each
 * fmi3UpdateDiscreteStates (fmi3_clocks_before_update, fmi3_clocks_after_update). The other builds
 * have no clocks and refuse these functions (capabilities.h, generated from fmugen's capabilities.py).
 *
 * What this adds to the core:
 *  - fmi3ActivateModelPartition: the state check and the clock, then the core's one transaction
 *    (fmu_activate_partition), as fmi3DoStep and fmi2DoStep take a step: a tunable parameter set since
 *    is applied first; an activation the partition refuses (not its clock's next tick) is fmi3Error
 *    with nothing changed; a warning of the partition is fmi3Warning, the activation done; a failure
 *    (a non-finite output) rolls the values back and enters the error state. The values set since the
 *    previous activation are the partition's inputs at its time (the core's outputs_dirty flag);
 *  - preemption: an activation runs between the importer's lock and unlock callbacks (the core's);
 *  - the clocks' intervals per kind (FMI 3.0, section 2.2.9), fmi3GetIntervalDecimal's qualifiers:
 *      constant   the interval of modelDescription.xml, always fmi3IntervalUnchanged; its period
 *                 parameter must still equal it at fmi3ExitInitializationMode;
 *      fixed      its period parameter's value at fmi3ExitInitializationMode: fmi3IntervalChanged
 *                 once, then fmi3IntervalUnchanged;
 *      tunable    the same, and again fmi3IntervalChanged after an activation that applied a new
 *                 value of its (tunable) period parameter: the ticks from the clock's latest on are
 *                 that far apart;
 *      changing   its period parameter is the first interval, from the start time; its partition
 *                 sets each next one (fmu_clock_start), relative to the activation;
 *      countdown  none until a partition starts one (fmu_clock_start): fmi3IntervalNotYetKnown, then
 *                 fmi3IntervalChanged once, fmi3IntervalUnchanged until it ticks;
 *      triggered  no interval (fmi3GetIntervalDecimal is an error): the importer triggers it;
 *    fmi3GetShiftDecimal: the periodic clocks' shift (an error for the other kinds);
 *  - refused in every state, with a log line (capabilities.h, generated from fmugen's capabilities.py): fmi3DoStep and
 *    fmi3InstantiateCoSimulation (this build is Scheduled Execution only), fmi3SetClock (not for
 *    Scheduled Execution), fmi3GetClock (no output clocks), setting intervals or shifts (they are
 *    the FMU's, from its parameters) and fractions (supportsFraction is false).
 */

#include "fmi3_layer.h"

/* One input clock: its FMI 3.0 value reference, name, kind, interval and shift of
 * modelDescription.xml, the Real parameter that is its (first) interval (-1: none), and its
 * priority (smallest first). */
typedef struct {
    fmi3ValueReference vr;
    const char *name;
    FmuClockKind kind;
    double interval; /* [s] */
    double shift;    /* [s] */
    int period;
    unsigned priority;
} Fmi3Clock;

#if defined(FMI3_SCHEDULED_EXECUTION) || defined(MODEL_HAS_CS_CLOCKS)
#include "fmi3_clock_table.inc"
#else
static const Fmi3Clock FMI3_CLOCKS[1] = {{0u, "", FMU_CLOCK_CONSTANT, 0.0, 0.0, -1, 0u}};
#endif

static const char *const CLOCK_KIND_NAMES[] = {"constant", "fixed", "tunable", "changing", "countdown", "triggered"};

static int is_periodic(FmuClockKind kind) {
    return kind == FMU_CLOCK_CONSTANT || kind == FMU_CLOCK_FIXED || kind == FMU_CLOCK_TUNABLE;
}

/* The index in FMI3_CLOCKS (the model's CLOCK_<name>) of the clock `vr`; -1 with a log line. */
static int clock_index(const ModelInstance *m, fmi3ValueReference vr) {
    for (int k = 0; k < NUM_CLOCKS; k++)
        if (FMI3_CLOCKS[k].vr == vr) return k;
    fmu_error(m, "%s: value reference %u is not an input clock of %s (its clocks are %u .. %u)", fmu_function(m), vr,
              MODEL_NAME, FMI3_CLOCKS[0].vr, FMI3_CLOCKS[NUM_CLOCKS > 0 ? NUM_CLOCKS - 1 : 0].vr);
    return -1;
}

int fmi3_clock_periods_are_intervals(const ModelInstance *m) {
    for (int k = 0; k < NUM_CLOCKS; k++) {
        const Fmi3Clock *c = &FMI3_CLOCKS[k];
        if (c->kind != FMU_CLOCK_CONSTANT || c->period < 0 || m->data.r[c->period] == c->interval) continue;
        fmu_error(m,
                  "%s: %s = %.17g s is not allowed: it is the interval of the constant "
                  "clock %s, %.17g s",
                  fmu_function(m), fmu_real_name(c->period), m->data.r[c->period], c->name, c->interval);
        return 0;
    }
    return 1;
}

void fmi3_start_clocks(ModelInstance *m) {
    for (int k = 0; k < NUM_CLOCKS; k++) {
        const Fmi3Clock *c = &FMI3_CLOCKS[k];
        FmuClockState *state = &m->data.clocks[k];
        state->interval = c->period >= 0 ? m->data.r[c->period] : c->interval; /* constant: the XML's */
        if (c->kind == FMU_CLOCK_CONSTANT)
            state->qualifier = FMU_INTERVAL_UNCHANGED; /* the importer has it from modelDescription.xml */
        else state->qualifier = c->period >= 0 ? FMU_INTERVAL_CHANGED : FMU_INTERVAL_NOT_YET_KNOWN;
    }
}

void fmu_clock_start(ModelInstance *m, int clock, double interval) {
    m->data.clocks[clock].interval = interval;
    m->data.clocks[clock].qualifier = FMU_INTERVAL_CHANGED;
}

/* After an activation: a tunable clock whose period parameter now differs ticks that far apart. */
static void follow_tunable_periods(ModelInstance *m) {
    for (int k = 0; k < NUM_CLOCKS; k++) {
        const Fmi3Clock *c = &FMI3_CLOCKS[k];
        if (c->kind == FMU_CLOCK_TUNABLE && m->data.r[c->period] != m->data.clocks[k].interval)
            fmu_clock_start(m, k, m->data.r[c->period]);
    }
}

#ifdef MODEL_HAS_CS_CLOCKS
/* Co-Simulation: the rows of MASK_<function> (fmi3_states.h, section 4.2.5's) */
#define BEGIN_CLOCK_FUNCTION(function) BEGIN_FMI3_FUNCTION(function)

void fmi3_clocks_before_update(ModelInstance *m) {
    for (int k = 0; k < NUM_CLOCKS; k++)
        if (m->data.cs_clocks[k] && !is_periodic(FMI3_CLOCKS[k].kind))
            m->data.clocks[k].qualifier = FMU_INTERVAL_NOT_YET_KNOWN;
}

void fmi3_clocks_after_update(ModelInstance *m) { follow_tunable_periods(m); }
#else
#define BEGIN_CLOCK_FUNCTION(function) BEGIN_SE_FUNCTION(function)
#endif

/* In Initialization Mode (fmi3_start_clocks ran on entering it): a clock whose period parameter was
 * set since it was last told ticks that far apart, told again (fmi3IntervalChanged). */
static void follow_initial_periods(ModelInstance *m) {
    for (int k = 0; k < NUM_CLOCKS; k++) {
        const Fmi3Clock *c = &FMI3_CLOCKS[k];
        if (c->period >= 0 && c->kind != FMU_CLOCK_CONSTANT && m->data.r[c->period] != m->data.clocks[k].interval)
            fmu_clock_start(m, k, m->data.r[c->period]);
    }
}

/* Is every clock of `clocks` of a kind that has (periodic: `periodic_only`) an interval? A line if not. */
static int have_intervals(const ModelInstance *m, const int clocks[], size_t n, int periodic_only) {
    for (size_t k = 0; k < n; k++) {
        const Fmi3Clock *c = &FMI3_CLOCKS[clocks[k]];
        if (periodic_only ? is_periodic(c->kind) : c->kind != FMU_CLOCK_TRIGGERED) continue;
        fmu_error(m, "%s: clock %s is a %s clock: it has no %s", fmu_function(m), c->name, CLOCK_KIND_NAMES[c->kind],
                  periodic_only ? "shift (only periodic clocks have one)" : "interval (the importer triggers it)");
        return 0;
    }
    return 1;
}

/* Every value reference of `vr` a clock (its index into `clocks`), and the arrays there; at most
 * NUM_CLOCKS of them. */
static int clock_indices(const ModelInstance *m, const fmi3ValueReference vr[], size_t nvr, const void *values,
                         int clocks[]) {
    if (nvr > NUM_CLOCKS) {
        fmu_error(m, "%s: more value references than clocks", fmu_function(m));
        return 0;
    }
    if (nvr > 0 && (!vr || !values)) {
        fmu_error(m, "%s: NULL array for %zu clocks", fmu_function(m), nvr);
        return 0;
    }
    for (size_t k = 0; k < nvr; k++)
        if ((clocks[k] = clock_index(m, vr[k])) < 0) return 0;
    return 1;
}

fmi3Status fmi3GetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                  fmi3Float64 intervals[], fmi3IntervalQualifier qualifiers[]) {
    REFUSE_UNLESS_OFFERED(fmi3GetIntervalDecimal);
    BEGIN_CLOCK_FUNCTION(fmi3GetIntervalDecimal);
    int clocks[ARRAY_LEN(NUM_CLOCKS)] = {0}; /* (set by clock_indices; zeroed for the compiler) */
    if (m->data.state == STATE_INITIALIZATION) follow_initial_periods(m);
    if (!clock_indices(m, vr, nvr, qualifiers ? (void *)intervals : NULL, clocks)) return fmi3Error;
    if (!have_intervals(m, clocks, nvr, 0)) return fmi3Error;
    for (size_t k = 0; k < nvr; k++) {
        FmuClockState *state = &m->data.clocks[clocks[k]];
        intervals[k] = state->interval;
        qualifiers[k] = (fmi3IntervalQualifier)state->qualifier;
        if (state->qualifier == FMU_INTERVAL_CHANGED) state->qualifier = FMU_INTERVAL_UNCHANGED; /* told */
    }
    return fmi3OK;
}

fmi3Status fmi3GetShiftDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, fmi3Float64 shifts[]) {
    REFUSE_UNLESS_OFFERED(fmi3GetShiftDecimal);
    BEGIN_CLOCK_FUNCTION(fmi3GetShiftDecimal);
    int clocks[ARRAY_LEN(NUM_CLOCKS)] = {0}; /* (set by clock_indices; zeroed for the compiler) */
    if (!clock_indices(m, vr, nvr, shifts, clocks)) return fmi3Error;
    if (!have_intervals(m, clocks, nvr, 1)) return fmi3Error;
    for (size_t k = 0; k < nvr; k++) shifts[k] = FMI3_CLOCKS[clocks[k]].shift;
    return fmi3OK;
}

fmi3Status fmi3ActivateModelPartition(fmi3Instance instance, fmi3ValueReference clockReference,
                                      fmi3Float64 activationTime) {
    REFUSE_UNLESS_OFFERED(fmi3ActivateModelPartition);
    BEGIN_SE_FUNCTION(fmi3ActivateModelPartition);
    const int clock = clock_index(m, clockReference);
    if (clock < 0) return fmi3Error;
    /* an aperiodic clock's interval is used up by its tick: unknown unless the partition sets one */
    const FmuClockState before = m->data.clocks[clock];
    if (!is_periodic(FMI3_CLOCKS[clock].kind)) m->data.clocks[clock].qualifier = FMU_INTERVAL_NOT_YET_KNOWN;
    const FmuStatus status = fmu_activate_partition(m, clock, activationTime);
    if (status > FMU_WARNING)
        m->data.clocks[clock] = before; /* the transaction rolled back to after the change above */
    else follow_tunable_periods(m);
    return (fmi3Status)status;
}

/* The clock functions every build refuses (their arguments are ignored). */
#if defined(__GNUC__)
#pragma GCC diagnostic ignored "-Wunused-parameter"
#endif
#define CLOCK_ARGUMENTS fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr
FMU_REFUSED_FUNCTION(fmi3Status, fmi3GetIntervalFraction, CLOCK_ARGUMENTS, fmi3UInt64 counters[],
                     fmi3UInt64 resolutions[], fmi3IntervalQualifier qualifiers[])
FMU_REFUSED_FUNCTION(fmi3Status, fmi3GetShiftFraction, CLOCK_ARGUMENTS, fmi3UInt64 counters[], fmi3UInt64 resolutions[])
FMU_REFUSED_FUNCTION(fmi3Status, fmi3SetIntervalDecimal, CLOCK_ARGUMENTS, const fmi3Float64 intervals[])
FMU_REFUSED_FUNCTION(fmi3Status, fmi3SetIntervalFraction, CLOCK_ARGUMENTS, const fmi3UInt64 counters[],
                     const fmi3UInt64 resolutions[])
FMU_REFUSED_FUNCTION(fmi3Status, fmi3SetShiftDecimal, CLOCK_ARGUMENTS, const fmi3Float64 shifts[])
FMU_REFUSED_FUNCTION(fmi3Status, fmi3SetShiftFraction, CLOCK_ARGUMENTS, const fmi3UInt64 counters[],
                     const fmi3UInt64 resolutions[])
