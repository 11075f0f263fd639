/* Every FMI 2.0 entry point, Co-Simulation and Model Exchange, once, for all MRobot FMUs.
 *
 * The model's equations live in its own folder (model.c); this file holds the state machines of the
 * FMI 2.0 standard (sections 4.2.4 and 3.2.3), value access checked against the generated variable
 * table, logging through the importer's callback, and FMU states with serialization. Model Exchange
 * is offered by the models whose variables.toml declares it (MODEL_EXCHANGE in variables.h): their
 * continuous states and derivatives come from the model (fmu_instance.h); there are no events.
 *
 * Two kinds of error:
 *  - a refused argument (unknown value reference, non-finite or out-of-range value, a call in the
 *    wrong state, a bad step size): fmi2Error with a log line, and nothing changes, so the importer
 *    can correct the call and go on;
 *  - a failure of the model during a step (e.g. a non-finite result): fmi2Error and the instance
 *    enters the error state, from which only fmi2Reset, fmi2SetFMUstate or fmi2FreeInstance lead out.
 *    The values are rolled back to the last successful communication point, so what fmi2GetReal
 *    reports there (allowed in the error state, for debugging) is finite and consistent with
 *    fmi2LastSuccessfulTime; the log line says what failed and where.
 * Which call is allowed in which state is the Co-Simulation table of FMI 2.0 section 4.2.4, kept
 * in fmi2_states.h: every entry point begins with BEGIN_FUNCTION, which checks the function's row.
 * tests/test_fmi_robustness.py checks that table against the standard's and every entry point
 * against it.
 */
#include <math.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmu_instance.h"

typedef enum {
    CAUSALITY_PARAMETER,
    CAUSALITY_CALCULATEDPARAMETER,
    CAUSALITY_INPUT,
    CAUSALITY_OUTPUT,
    CAUSALITY_LOCAL
} Causality;
typedef enum {
    VARIABILITY_CONSTANT,
    VARIABILITY_FIXED,
    VARIABILITY_TUNABLE,
    VARIABILITY_DISCRETE,
    VARIABILITY_CONTINUOUS
} Variability;
enum { CHECK_MIN = 1, CHECK_MAX = 2, CHECK_POSITIVE = 4 };

typedef struct {
    const char *name;
    fmi2ValueReference vr;
    unsigned char causality;
    unsigned char variability;
    double start;
    const char *start_string;
    double min, max;
    unsigned char checks;
    const char *unit;
} VariableInfo;

#include "variable_table.inc"

/* Counts as objects, not literals: a model without Strings must not make `k < 0` loops warn. */
static const size_t n_reals = NUM_REAL, n_integers = NUM_INTEGER, n_booleans = NUM_BOOLEAN, n_strings = NUM_STRING,
                    n_states = NUM_STATES;

/* ------------------------------------------------------------------------------- logging, memory */

/* Entry k names the log category of bit k of a log mask (LOG_ERROR is bit 0, ...), as
 * modelDescription.xml lists them. */
static const char *const LOG_CATEGORY_NAMES[] = {"logStatusError", "logStatusWarning", "logEvents", "logCalls"};
enum { NUM_LOG_CATEGORIES = sizeof LOG_CATEGORY_NAMES / sizeof LOG_CATEGORY_NAMES[0] };
#define ALWAYS_LOGGED (LOG_ERROR | LOG_WARNING)

static unsigned log_mask_for(fmi2Boolean loggingOn) { return loggingOn ? (ALWAYS_LOGGED | LOG_EVENTS) : ALWAYS_LOGGED; }

void fmu_log(const ModelInstance *m, fmi2Status status, unsigned category, const char *fmt, ...) {
    char message[1024];
    va_list args;
    unsigned k = 0;
    if (!m || !m->cb.logger || !(m->log_mask & category)) return;
    while (k + 1 < NUM_LOG_CATEGORIES && !(category & (1u << k))) k++;
    va_start(args, fmt);
    vsnprintf(message, sizeof message, fmt, args);
    va_end(args);
    /* the importer's logger takes a format string: keep a '%' from being read as one */
    for (char *c = message; *c; c++)
        if (*c == '%') *c = '#';
    m->cb.logger(m->cb.componentEnvironment, m->name, status, LOG_CATEGORY_NAMES[k], message);
}

void *fmu_calloc(const ModelInstance *m, size_t count, size_t size) {
    return m->cb.allocateMemory ? m->cb.allocateMemory(count, size) : calloc(count, size);
}

void fmu_free(const ModelInstance *m, void *p) {
    if (!p) return;
    if (m->cb.freeMemory) m->cb.freeMemory(p);
    else free(p);
}

static fmi2Status out_of_memory(const ModelInstance *m, const char *function) {
    fmu_error(m, "%s: out of memory", function);
    return fmi2Error;
}

/* NULL reads as "": a string lost to an out-of-memory in fmi2Reset must not crash a later copy. */
static char *copy_string(const ModelInstance *m, const char *s) {
    size_t n;
    if (!s) s = "";
    n = strlen(s) + 1;
    char *c = fmu_calloc(m, n, 1);
    if (c) memcpy(c, s, n);
    return c;
}

const char *fmu_real_name(fmi2ValueReference vr) { return vr < n_reals ? REAL_VARIABLES[vr].name : "?"; }

fmi2Status fmu_require(const ModelInstance *m, int condition, fmi2ValueReference vr, const char *why) {
    if (condition) return fmi2OK;
    if (vr < n_reals)
        fmu_error(m, "%s = %.17g [%s] is not allowed: %s", REAL_VARIABLES[vr].name, m->data.r[vr],
                  REAL_VARIABLES[vr].unit, why);
    else fmu_error(m, "value reference %u: %s", vr, why);
    return fmi2Error;
}

static const char *state_name(FmuState state) {
    switch (state) {
    case STATE_INSTANTIATED: return "instantiated";
    case STATE_INITIALIZATION: return "initializationMode";
    case STATE_STEP_COMPLETE: return "stepComplete";
    case STATE_TERMINATED: return "terminated";
    case STATE_ERROR: return "error";
    case STATE_EVENT_MODE: return "eventMode";
    case STATE_CONTINUOUS_TIME_MODE: return "continuousTimeMode";
    default: return "?";
    }
}

/* Is `function` allowed in the instance's state, whose row of the state table is `states`? */
static int allowed(const ModelInstance *m, unsigned states, const char *function) {
    if (!m) return 0;
    if (m->data.state & states) {
        if (m->log_mask & LOG_CALLS) fmu_log(m, fmi2OK, LOG_CALLS, "%s", function);
        return 1;
    }
    fmu_error(m, "%s may not be called in state %s (FMI 2.0, section 4.2.4)", function, state_name(m->data.state));
    return 0;
}

/* The first line of every entry point that takes an instance `c`: names it `m`, and refuses the
 * call (fmi2Error, with a log line naming the function and the state) unless the function's row of
 * the state table (MASK_<function> in fmi2_states.h) holds the instance's state. */
#define BEGIN_FUNCTION(function)                 \
    ModelInstance *const m = (ModelInstance *)c; \
    if (!allowed(m, MASK_##function, #function)) return fmi2Error

/* For a function of one interface whose row holds a state both interfaces share. */
static int of_interface(const ModelInstance *m, fmi2Type type, const char *function) {
    if (m->type == type) return 1;
    fmu_error(m, "%s is a %s function; this instance was instantiated for %s", function,
              type == fmi2ModelExchange ? "Model Exchange" : "Co-Simulation",
              m->type == fmi2ModelExchange ? "Model Exchange" : "Co-Simulation");
    return 0;
}

/* ------------------------------------------------------------------------------ start, parameters */

static void set_start_values(ModelInstance *m) {
    for (size_t k = 0; k < n_reals; k++) m->data.r[k] = REAL_VARIABLES[k].start;
    for (size_t k = 0; k < n_integers; k++) m->data.i[k] = (fmi2Integer)INTEGER_VARIABLES[k].start;
    for (size_t k = 0; k < n_booleans; k++) m->data.b[k] = BOOLEAN_VARIABLES[k].start != 0.0;
    for (size_t k = 0; k < n_strings; k++) {
        fmu_free(m, m->s[k]);
        m->s[k] = copy_string(m, STRING_VARIABLES[k].start_string ? STRING_VARIABLES[k].start_string : "");
    }
    memset(&m->data.model, 0, sizeof m->data.model);
    m->data.parameters_dirty = 1;
    m->data.outputs_dirty = 1;
    m->data.time = 0.0;
}

/* May a variable of this kind be set in the instance's current state? (FMI 2.0, tables 4.2.4, 3.2.3) */
static int settable(const ModelInstance *m, const VariableInfo *v) {
    int exact = v->causality == CAUSALITY_PARAMETER; /* the only initial="exact" variables */
    switch (m->data.state) {
    case STATE_INSTANTIATED: return exact || v->causality == CAUSALITY_INPUT;
    case STATE_INITIALIZATION: return exact || v->causality == CAUSALITY_INPUT;
    case STATE_STEP_COMPLETE:
    case STATE_EVENT_MODE:
        return v->causality == CAUSALITY_INPUT ||
               (v->causality == CAUSALITY_PARAMETER && v->variability == VARIABILITY_TUNABLE);
    case STATE_CONTINUOUS_TIME_MODE: return v->causality == CAUSALITY_INPUT && v->variability == VARIABILITY_CONTINUOUS;
    default: return 0;
    }
}

/* A number for a Real, Integer or Boolean variable: finite and within the variable's range. */
static fmi2Status check_number(const ModelInstance *m, const char *function, const VariableInfo *v, double value) {
    if (!isfinite(value)) {
        fmu_error(m, "%s: %s = %g is not finite; the value is refused", function, v->name, value);
        return fmi2Error;
    }
    if (((v->checks & CHECK_MIN) && value < v->min) || ((v->checks & CHECK_MAX) && value > v->max) ||
        ((v->checks & CHECK_POSITIVE) && !(value > 0.0))) {
        fmu_error(m, "%s: %s = %.17g [%s] is out of range (%s%g .. %g); the value is refused", function, v->name, value,
                  v->unit, (v->checks & CHECK_POSITIVE) ? ">" : "",
                  (v->checks & (CHECK_MIN | CHECK_POSITIVE)) ? v->min : -INFINITY,
                  (v->checks & CHECK_MAX) ? v->max : INFINITY);
        return fmi2Error;
    }
    return fmi2OK;
}

/* The check of value k of an fmi2SetXXX array, one per value type. */
typedef fmi2Status CheckValue(const ModelInstance *m, const char *function, const VariableInfo *v, const void *values,
                              size_t k);

static fmi2Status check_real(const ModelInstance *m, const char *function, const VariableInfo *v, const void *values,
                             size_t k) {
    return check_number(m, function, v, ((const fmi2Real *)values)[k]);
}

static fmi2Status check_integer(const ModelInstance *m, const char *function, const VariableInfo *v, const void *values,
                                size_t k) {
    return check_number(m, function, v, (double)((const fmi2Integer *)values)[k]);
}

static fmi2Status check_boolean(const ModelInstance *m, const char *function, const VariableInfo *v, const void *values,
                                size_t k) {
    return check_number(m, function, v, (double)((const fmi2Boolean *)values)[k]);
}

static fmi2Status check_string(const ModelInstance *m, const char *function, const VariableInfo *v, const void *values,
                               size_t k) {
    if (((const fmi2String *)values)[k]) return fmi2OK;
    fmu_error(m, "%s: %s set to NULL", function, v->name);
    return fmi2Error;
}

/* One value type of the FMI: its variables and how one value of it is checked. */
typedef struct {
    const VariableInfo *variables;
    size_t count;
    CheckValue *check_value;
} ValueType;

static const ValueType REAL_TYPE = {REAL_VARIABLES, NUM_REAL, check_real};
static const ValueType INTEGER_TYPE = {INTEGER_VARIABLES, NUM_INTEGER, check_integer};
static const ValueType BOOLEAN_TYPE = {BOOLEAN_VARIABLES, NUM_BOOLEAN, check_boolean};
static const ValueType STRING_TYPE = {STRING_VARIABLES, NUM_STRING, check_string};

static fmi2Status check_set(const ModelInstance *m, const char *function, const ValueType *type, fmi2ValueReference vr,
                            const void *values, size_t k) {
    const VariableInfo *v;
    if (vr >= type->count) {
        fmu_error(m, "%s: unknown value reference %u", function, vr);
        return fmi2Error;
    }
    v = &type->variables[vr];
    if (!settable(m, v)) {
        fmu_error(m, "%s: %s (causality %d, variability %d) cannot be set in state %s", function, v->name, v->causality,
                  v->variability, state_name(m->data.state));
        return fmi2Error;
    }
    return type->check_value(m, function, v, values, k);
}

static void mark_changed(ModelInstance *m, const VariableInfo *v) {
    if (v->causality == CAUSALITY_PARAMETER) m->data.parameters_dirty = 1;
    m->data.outputs_dirty = 1;
}

static fmi2Status apply_parameters_if_dirty(ModelInstance *m) {
    fmi2Status status;
    if (!m->data.parameters_dirty) return fmi2OK;
    status = model_apply_parameters(m);
    if (status == fmi2OK) m->data.parameters_dirty = 0;
    return status;
}

/* No call may hand a non-finite number to the importer. */
static fmi2Status check_outputs_finite(ModelInstance *m) {
    for (size_t k = 0; k < n_reals; k++) {
        if (!isfinite(m->data.r[k])) {
            fmu_error(m, "%s became %g at t = %.17g s", REAL_VARIABLES[k].name, m->data.r[k], m->data.time);
            return fmi2Error;
        }
    }
    return fmi2OK;
}

/* In initialization mode outputs follow the values set so far (the importer propagates them).
 * Outputs that come out non-finite (admissible but wild start values, e.g. dq0 = 1e308) are an
 * error of this call, not a value to hand out: they stay dirty, so every get fails with a log line
 * until the importer corrects the value that caused them. */
static fmi2Status update_initial_outputs(ModelInstance *m) {
    fmi2Status status;
    if (m->data.state != STATE_INITIALIZATION || !m->data.outputs_dirty) return fmi2OK;
    status = apply_parameters_if_dirty(m);
    if (status != fmi2OK) return status;
    status = model_initialize(m);
    if (status == fmi2OK) status = check_outputs_finite(m);
    if (status == fmi2OK) m->data.outputs_dirty = 0;
    return status;
}

/* ------------------------------------------------------------------------ Model Exchange: the model */

#ifndef MODEL_EXCHANGE
/* Never called: a model without Model Exchange has no instance of that interface (fmi2Instantiate). */
static void model_get_states(const ModelInstance *m, fmi2Real x[]) { (void)m, (void)x; }
static void model_set_states(ModelInstance *m, const fmi2Real x[]) { (void)m, (void)x; }
static fmi2Status model_evaluate(ModelInstance *m) {
    (void)m;
    return fmi2Error;
}
#endif

/* In event and continuous-time mode the outputs and derivatives follow the time, states and inputs
 * set since they were computed; a failure leaves them dirty: the get is refused, the instance usable. */
static fmi2Status evaluate_if_dirty(ModelInstance *m) {
    fmi2Status status;
    if (!m->data.outputs_dirty) return fmi2OK;
    status = apply_parameters_if_dirty(m);
    if (status == fmi2OK) status = model_evaluate(m);
    if (status == fmi2OK) status = check_outputs_finite(m);
    if (status == fmi2OK) m->data.outputs_dirty = 0;
    return status;
}

/* Between steps, outputs with direct feedthrough follow newly set inputs (FMI 2.0 CS: a master
 * may read them after setting the inputs, e.g. to solve an algebraic loop) -- for a model that
 * provides model_outputs (MODEL_HAS_OUTPUTS in its model.h). A model without it keeps the outputs
 * of the last communication point until the next step. */
static fmi2Status update_outputs(ModelInstance *m) {
    if (m->data.state == STATE_INITIALIZATION) return update_initial_outputs(m);
    if (m->data.state & MODEL_EXCHANGE_STATES) return evaluate_if_dirty(m);
#ifdef MODEL_HAS_OUTPUTS
    if (m->data.state == STATE_STEP_COMPLETE && m->data.outputs_dirty) {
        fmi2Status status = model_outputs(m);
        if (status == fmi2OK) status = check_outputs_finite(m);
        if (status == fmi2OK) m->data.outputs_dirty = 0;
        return status; /* a failure leaves them dirty: the get is refused, the instance usable */
    }
#endif
    return fmi2OK;
}

/* ------------------------------------------------------------------------- inquiry, instantiation */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    BEGIN_FUNCTION(fmi2SetDebugLogging);
    unsigned bits = 0;
    if (nCategories > 0 && !categories) {
        fmu_error(m, "fmi2SetDebugLogging: %zu categories but no array", nCategories);
        return fmi2Error;
    }
    if (nCategories == 0) {
        m->log_mask = log_mask_for(loggingOn);
        return fmi2OK;
    }
    /* every category is checked before any takes effect: a refused call changes nothing */
    for (size_t k = 0; k < nCategories; k++) {
        unsigned bit = 0;
        for (unsigned j = 0; j < NUM_LOG_CATEGORIES; j++)
            if (categories[k] && strcmp(categories[k], LOG_CATEGORY_NAMES[j]) == 0) bit = 1u << j;
        if (!bit) {
            fmu_error(m, "fmi2SetDebugLogging: unknown log category '%s'", categories[k] ? categories[k] : "(null)");
            return fmi2Error;
        }
        bits |= bit;
    }
    if (loggingOn) m->log_mask |= bits;
    else m->log_mask &= ~bits;
    m->log_mask |= ALWAYS_LOGGED;
    return fmi2OK;
}

/* A new instance in state instantiated with the start values, or NULL when memory runs out. */
static ModelInstance *new_instance(const ModelInstance *boot, fmi2String instanceName, fmi2String fmuResourceLocation,
                                   fmi2Boolean loggingOn) {
    ModelInstance *m = fmu_calloc(boot, 1, sizeof *m);
    int complete;
    if (!m) return NULL;
    m->cb = boot->cb;
    m->log_mask = log_mask_for(loggingOn);
    m->name = copy_string(m, instanceName);
    m->resource_location = copy_string(m, fmuResourceLocation);
    m->type = boot->type;
    set_start_values(m);
    m->data.state = STATE_INSTANTIATED;
    complete = m->name && m->resource_location;
    for (size_t k = 0; k < n_strings; k++) complete = complete && m->s[k];
    if (complete) return m;
    fmi2FreeInstance(m);
    return NULL;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
    ModelInstance boot, *m;
    (void)visible;
    memset(&boot, 0, sizeof boot);
    if (functions) boot.cb = *functions;
    boot.name = (char *)(instanceName ? instanceName : "?");
    boot.log_mask = ALWAYS_LOGGED;
    if (!instanceName || !*instanceName) {
        fmu_error(&boot, "fmi2Instantiate: missing instance name");
        return NULL;
    }
    if (fmuType != fmi2CoSimulation && !(fmuType == fmi2ModelExchange && n_states > 0)) {
        fmu_error(&boot, "fmi2Instantiate: %s supports %s only (fmuType %d)", MODEL_NAME,
                  n_states > 0 ? "Co-Simulation and Model Exchange" : "Co-Simulation", (int)fmuType);
        return NULL;
    }
    boot.type = fmuType;
    if (!fmuGUID || strcmp(fmuGUID, INSTANTIATION_TOKEN) != 0) {
        fmu_error(&boot, "fmi2Instantiate: GUID '%s' does not match this binary's %s", fmuGUID ? fmuGUID : "(null)",
                  INSTANTIATION_TOKEN);
        return NULL;
    }
    m = new_instance(&boot, instanceName, fmuResourceLocation, loggingOn);
    if (!m) {
        out_of_memory(&boot, __func__);
        return NULL;
    }
    fmu_event(m, "instantiated %s %s for %s", MODEL_NAME, INSTANTIATION_TOKEN,
              fmuType == fmi2ModelExchange ? "Model Exchange" : "Co-Simulation");
    return m;
}

void fmi2FreeInstance(fmi2Component c) {
    ModelInstance *m = (ModelInstance *)c;
    if (!m) return;
    for (size_t k = 0; k < n_strings; k++) fmu_free(m, m->s[k]);
    fmu_free(m, m->resource_location);
    fmu_free(m, m->name);
    fmu_free(m, m);
}

/* --------------------------------------------------------------------------------- initialization */

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance, fmi2Real startTime,
                               fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    BEGIN_FUNCTION(fmi2SetupExperiment);
    (void)toleranceDefined;
    (void)tolerance;
    if (!isfinite(startTime) || (stopTimeDefined && !(stopTime >= startTime))) {
        fmu_error(m, "fmi2SetupExperiment: startTime = %g, stopTime = %g is not a valid interval", startTime,
                  stopTimeDefined ? stopTime : INFINITY);
        return fmi2Error;
    }
    m->data.time = startTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    BEGIN_FUNCTION(fmi2EnterInitializationMode);
    m->data.state = STATE_INITIALIZATION;
    m->data.outputs_dirty = 1;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    BEGIN_FUNCTION(fmi2ExitInitializationMode);
    fmi2Status status;
    m->data.outputs_dirty = 1;
    status = update_initial_outputs(m);
    if (status != fmi2OK) return status; /* stays in initialization mode: fix the value and retry */
    m->data.state = m->type == fmi2ModelExchange ? STATE_EVENT_MODE : STATE_STEP_COMPLETE;
    fmu_event(m, "initialized at t = %g s", m->data.time);
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c) {
    BEGIN_FUNCTION(fmi2Terminate);
    /* FMI 2.0 allows fmi2Terminate after a completed (or failed) step, or in event or continuous-time
     * mode, only; from the error state the way out is fmi2Reset, fmi2SetFMUstate or fmi2FreeInstance */
    m->data.state = STATE_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c) {
    BEGIN_FUNCTION(fmi2Reset);
    set_start_values(m);
    m->data.state = STATE_INSTANTIATED;
    return fmi2OK;
}

/* ----------------------------------------------------------------------------------- get and set */

static fmi2Status check_get(ModelInstance *m, const fmi2ValueReference vr[], size_t nvr, const void *value, size_t n,
                            const char *function) {
    if (nvr > 0 && (!vr || !value)) {
        fmu_error(m, "%s: NULL array for %zu values", function, nvr);
        return fmi2Error;
    }
    for (size_t k = 0; k < nvr; k++) {
        if (vr[k] >= n) {
            fmu_error(m, "%s: unknown value reference %u", function, vr[k]);
            return fmi2Error;
        }
    }
    return update_outputs(m);
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
    BEGIN_FUNCTION(fmi2GetReal);
    fmi2Status status = check_get(m, vr, nvr, value, NUM_REAL, __func__);
    if (status != fmi2OK) return status;
    for (size_t k = 0; k < nvr; k++) value[k] = m->data.r[vr[k]];
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[]) {
    BEGIN_FUNCTION(fmi2GetInteger);
    fmi2Status status = check_get(m, vr, nvr, value, NUM_INTEGER, __func__);
    if (status != fmi2OK) return status;
    for (size_t k = 0; k < nvr; k++) value[k] = m->data.i[vr[k]];
    return fmi2OK;
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[]) {
    BEGIN_FUNCTION(fmi2GetBoolean);
    fmi2Status status = check_get(m, vr, nvr, value, NUM_BOOLEAN, __func__);
    if (status != fmi2OK) return status;
    for (size_t k = 0; k < nvr; k++) value[k] = m->data.b[vr[k]];
    return fmi2OK;
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[]) {
    BEGIN_FUNCTION(fmi2GetString);
    fmi2Status status = check_get(m, vr, nvr, value, NUM_STRING, __func__);
    if (status != fmi2OK) return status;
    for (size_t k = 0; k < nvr; k++) value[k] = m->s[vr[k]];
    return fmi2OK;
}

/* All values are checked before any is stored: a refused call changes nothing. */
static fmi2Status check_set_array(const ModelInstance *m, const char *function, const ValueType *type,
                                  const fmi2ValueReference vr[], size_t nvr, const void *values) {
    if (nvr > 0 && (!vr || !values)) {
        fmu_error(m, "%s: NULL array for %zu values", function, nvr);
        return fmi2Error;
    }
    for (size_t k = 0; k < nvr; k++)
        if (check_set(m, function, type, vr[k], values, k) != fmi2OK) return fmi2Error;
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
    BEGIN_FUNCTION(fmi2SetReal);
    if (check_set_array(m, __func__, &REAL_TYPE, vr, nvr, value) != fmi2OK) return fmi2Error;
    for (size_t k = 0; k < nvr; k++) {
        m->data.r[vr[k]] = value[k];
        mark_changed(m, &REAL_VARIABLES[vr[k]]);
    }
    return fmi2OK;
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[]) {
    BEGIN_FUNCTION(fmi2SetInteger);
    if (check_set_array(m, __func__, &INTEGER_TYPE, vr, nvr, value) != fmi2OK) return fmi2Error;
    for (size_t k = 0; k < nvr; k++) {
        m->data.i[vr[k]] = value[k];
        mark_changed(m, &INTEGER_VARIABLES[vr[k]]);
    }
    return fmi2OK;
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[]) {
    BEGIN_FUNCTION(fmi2SetBoolean);
    if (check_set_array(m, __func__, &BOOLEAN_TYPE, vr, nvr, value) != fmi2OK) return fmi2Error;
    for (size_t k = 0; k < nvr; k++) {
        m->data.b[vr[k]] = value[k] ? fmi2True : fmi2False;
        mark_changed(m, &BOOLEAN_VARIABLES[vr[k]]);
    }
    return fmi2OK;
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[]) {
    BEGIN_FUNCTION(fmi2SetString);
    if (check_set_array(m, __func__, &STRING_TYPE, vr, nvr, value) != fmi2OK) return fmi2Error;
    for (size_t k = 0; k < nvr; k++) {
        char *copy = copy_string(m, value[k]);
        if (!copy) return out_of_memory(m, __func__);
        fmu_free(m, m->s[vr[k]]);
        m->s[vr[k]] = copy;
        mark_changed(m, &STRING_VARIABLES[vr[k]]);
    }
    return fmi2OK;
}

/* ------------------------------------------------------------------------------------- FMU states */

/* The tag marks a snapshot made by this binary: a state handed to another FMU (a master mixing up
 * its handles) or a pointer that never was a state is refused with a log line instead of being
 * copied from; the address differs per binary, so another FMU's states never pass. */
static const char snapshot_tag[] = "MRobot FMU state " INSTANTIATION_TOKEN;

typedef struct {
    const char *tag;
    InstanceData data;
    char *s[ARRAY_LEN(NUM_STRING)];
} Snapshot;

/* The states only an instance of the other interface can be in. */
static unsigned foreign_states(const ModelInstance *m) {
    return m->type == fmi2ModelExchange ? CO_SIMULATION_STATES : MODEL_EXCHANGE_STATES;
}

static const Snapshot *as_snapshot(ModelInstance *m, fmi2FMUstate state, const char *function) {
    const Snapshot *snap = (const Snapshot *)state;
    if (!snap) fmu_error(m, "%s: NULL FMU state", function);
    else if (snap->tag != snapshot_tag) fmu_error(m, "%s: not an FMU state of this FMU (%s)", function, MODEL_NAME);
    else return snap;
    return NULL;
}

static void free_snapshot(const ModelInstance *m, Snapshot *snap) {
    for (size_t k = 0; k < n_strings; k++) fmu_free(m, snap->s[k]);
    fmu_free(m, snap);
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *state) {
    BEGIN_FUNCTION(fmi2GetFMUstate);
    Snapshot *snap;
    int fresh;
    if (!state) {
        fmu_error(m, "fmi2GetFMUstate: NULL state pointer");
        return fmi2Error;
    }
    /* a non-NULL *state is a state of ours to overwrite (FMI 2.0, 2.1.8) */
    if (*state && !as_snapshot(m, *state, __func__)) return fmi2Error;
    fresh = *state == NULL;
    snap = fresh ? fmu_calloc(m, 1, sizeof *snap) : (Snapshot *)*state;
    if (!snap) return out_of_memory(m, __func__);
    snap->tag = snapshot_tag;
    for (size_t k = 0; k < n_strings; k++) {
        char *copy = copy_string(m, m->s[k]);
        if (!copy) {
            if (fresh) free_snapshot(m, snap); /* nothing leaks, and a reused state stays whole */
            return out_of_memory(m, __func__);
        }
        fmu_free(m, snap->s[k]);
        snap->s[k] = copy;
    }
    snap->data = m->data;
    *state = snap;
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate state) {
    BEGIN_FUNCTION(fmi2SetFMUstate);
    const Snapshot *snap;
    char *copies[ARRAY_LEN(NUM_STRING)] = {0};
    if (!(snap = as_snapshot(m, state, __func__))) return fmi2Error;
    if (snap->data.state & foreign_states(m)) {
        fmu_error(m, "fmi2SetFMUstate: a state in %s is one of an instance of the other interface",
                  state_name(snap->data.state));
        return fmi2Error;
    }
    for (size_t k = 0; k < n_strings; k++) {
        copies[k] = copy_string(m, snap->s[k]);
        if (!copies[k]) {
            for (size_t j = 0; j < k; j++) fmu_free(m, copies[j]);
            return out_of_memory(m, __func__);
        }
    }
    m->data = snap->data;
    for (size_t k = 0; k < n_strings; k++) {
        fmu_free(m, m->s[k]);
        m->s[k] = copies[k];
    }
    return fmi2OK;
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *state) {
    BEGIN_FUNCTION(fmi2FreeFMUstate);
    if (!state || !*state) return fmi2OK; /* FMI 2.0: a NULL state is ignored */
    if (!as_snapshot(m, *state, __func__)) return fmi2Error;
    free_snapshot(m, (Snapshot *)*state);
    *state = NULL;
    return fmi2OK;
}

/* Serialized layout: token, size of InstanceData, InstanceData, each string with its length, and
 * a 64-bit FNV-1a checksum of all that. The checksum makes a corrupted or foreign buffer (a flipped
 * bit, a file of the wrong FMU, garbage) an fmi2Error instead of a state with nonsense values. */
static uint64_t fnv1a(uint64_t hash, const void *data, size_t n) {
    const unsigned char *p = data;
    for (size_t k = 0; k < n; k++) hash = (hash ^ p[k]) * 1099511628211ull;
    return hash;
}
#define FNV_OFFSET 14695981039346656037ull

static size_t serialized_size(const Snapshot *snap) {
    size_t n = sizeof INSTANTIATION_TOKEN + sizeof(uint64_t) + sizeof(InstanceData) + sizeof(uint64_t);
    for (size_t k = 0; k < n_strings; k++) n += sizeof(uint64_t) + strlen(snap->s[k]);
    return n;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate state, size_t *size) {
    BEGIN_FUNCTION(fmi2SerializedFMUstateSize);
    const Snapshot *snap;
    if (!(snap = as_snapshot(m, state, __func__))) return fmi2Error;
    if (!size) {
        fmu_error(m, "fmi2SerializedFMUstateSize: NULL size pointer");
        return fmi2Error;
    }
    *size = serialized_size(snap);
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate state, fmi2Byte bytes[], size_t size) {
    BEGIN_FUNCTION(fmi2SerializeFMUstate);
    const Snapshot *snap;
    uint64_t n = sizeof(InstanceData), sum;
    char *p = bytes;
    if (!(snap = as_snapshot(m, state, __func__))) return fmi2Error;
    if (!bytes || size < serialized_size(snap)) {
        fmu_error(m, "fmi2SerializeFMUstate: NULL buffer, or %zu bytes where %zu are needed", size,
                  serialized_size(snap));
        return fmi2Error;
    }
    memcpy(p, INSTANTIATION_TOKEN, sizeof INSTANTIATION_TOKEN), p += sizeof INSTANTIATION_TOKEN;
    memcpy(p, &n, sizeof n), p += sizeof n;
    memcpy(p, &snap->data, sizeof snap->data), p += sizeof snap->data;
    for (size_t k = 0; k < n_strings; k++) {
        uint64_t len = strlen(snap->s[k]);
        memcpy(p, &len, sizeof len), p += sizeof len;
        memcpy(p, snap->s[k], len), p += len;
    }
    sum = fnv1a(FNV_OFFSET, bytes, (size_t)(p - bytes));
    memcpy(p, &sum, sizeof sum);
    return fmi2OK;
}

/* The checksum says the bytes are what this FMU wrote; the state machine value is checked too,
 * since an instance in no valid state could not even be reset. */
static int plausible(const InstanceData *data) {
    switch (data->state) {
    case STATE_INSTANTIATED:
    case STATE_INITIALIZATION:
    case STATE_STEP_COMPLETE:
    case STATE_TERMINATED:
    case STATE_ERROR:
    case STATE_EVENT_MODE:
    case STATE_CONTINUOUS_TIME_MODE: break;
    default: return 0;
    }
    return isfinite(data->time) && (data->parameters_dirty == 0 || data->parameters_dirty == 1) &&
           (data->outputs_dirty == 0 || data->outputs_dirty == 1);
}

/* Reads the strings after InstanceData into snap; 0 if the bytes end early. */
static int read_strings(const ModelInstance *m, Snapshot *snap, const char **p, const char *end) {
    for (size_t k = 0; k < n_strings; k++) {
        uint64_t len;
        if ((size_t)(end - *p) < sizeof len) return 0;
        memcpy(&len, *p, sizeof len), *p += sizeof len;
        if ((uint64_t)(end - *p) < len) return 0;
        snap->s[k] = fmu_calloc(m, (size_t)len + 1, 1);
        if (!snap->s[k]) return 0;
        memcpy(snap->s[k], *p, (size_t)len), *p += len;
    }
    return 1;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte bytes[], size_t size, fmi2FMUstate *state) {
    BEGIN_FUNCTION(fmi2DeSerializeFMUstate);
    const char *p = bytes, *end = bytes + size;
    uint64_t n, sum;
    Snapshot *snap;
    if (!state || (*state && !as_snapshot(m, *state, __func__))) {
        if (!state) fmu_error(m, "fmi2DeSerializeFMUstate: NULL state pointer");
        return fmi2Error;
    }
    if (!bytes || size < sizeof INSTANTIATION_TOKEN + sizeof n + sizeof(InstanceData) + sizeof sum ||
        memcmp(p, INSTANTIATION_TOKEN, sizeof INSTANTIATION_TOKEN) != 0) {
        fmu_error(m, "fmi2DeSerializeFMUstate: the %zu bytes are not a state of this FMU build", size);
        return fmi2Error;
    }
    p += sizeof INSTANTIATION_TOKEN;
    memcpy(&n, p, sizeof n), p += sizeof n;
    if (n != sizeof(InstanceData)) {
        fmu_error(m, "fmi2DeSerializeFMUstate: state size %llu does not match %zu", (unsigned long long)n,
                  sizeof(InstanceData));
        return fmi2Error;
    }
    snap = fmu_calloc(m, 1, sizeof *snap);
    if (!snap) return out_of_memory(m, __func__);
    snap->tag = snapshot_tag;
    memcpy(&snap->data, p, sizeof snap->data), p += sizeof snap->data;
    if (!read_strings(m, snap, &p, end) || (size_t)(end - p) != sizeof sum) goto refused;
    memcpy(&sum, p, sizeof sum);
    if (sum != fnv1a(FNV_OFFSET, bytes, (size_t)(p - bytes)) || !plausible(&snap->data)) goto refused;
    if (*state) fmi2FreeFMUstate(c, state);
    *state = snap;
    return fmi2OK;
refused:
    fmu_error(m, "fmi2DeSerializeFMUstate: %zu bytes that are truncated, corrupted or not written by this FMU", size);
    free_snapshot(m, snap);
    return fmi2Error;
}

/* ---------------------------------------------------------------------------------- co-simulation */

/* A step that cannot advance time, or whose end is not a finite number, is a bad step size. */
static int check_step_arguments(ModelInstance *m, double t, double h) {
    if (!isfinite(t) || !isfinite(h) || !(h > 0.0) || !isfinite(t + h) || !(t + h > t)) {
        fmu_error(m,
                  "fmi2DoStep: currentCommunicationPoint = %.17g s, communicationStepSize = %.17g s: the "
                  "step must be finite and positive, and t + h a finite time later than t",
                  t, h);
        return 0;
    }
    if (fabs(t - m->data.time) > 1e-6 * h + 1e-12 * (1.0 + fabs(t))) {
        fmu_error(m, "fmi2DoStep: currentCommunicationPoint = %.17g s but the FMU is at t = %.17g s", t, m->data.time);
        return 0;
    }
    return 1;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    BEGIN_FUNCTION(fmi2DoStep);
    double t = currentCommunicationPoint, h = communicationStepSize;
    fmi2Status status;
    (void)noSetFMUStatePriorToCurrentPoint;
    if (!check_step_arguments(m, t, h)) return fmi2Error;
    m->before_step = m->data; /* the rollback point: a step that does not complete leaves no trace */
    if (apply_parameters_if_dirty(m) != fmi2OK) {
        m->data = m->before_step; /* a changed tunable parameter the model refuses: a refused value */
        return fmi2Error;
    }
    status = model_step(m, t, h);
    if (status == fmi2OK || status == fmi2Warning) {
        m->data.time = t + h;
        m->data.outputs_dirty = 0; /* the step computed them with the inputs held over it */
        if (check_outputs_finite(m) == fmi2OK) return status;
        status = fmi2Error;
    }
    m->data = m->before_step;
    if (status == fmi2Discard) return fmi2Error; /* refused before anything changed: stays usable */
    m->data.state = STATE_ERROR;
    return fmi2Error;
}

fmi2Status fmi2CancelStep(fmi2Component c) {
    ModelInstance *m = (ModelInstance *)c;
    if (m) fmu_error(m, "fmi2CancelStep: doStep never runs asynchronously here, there is nothing to cancel");
    return fmi2Error;
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    ModelInstance *m = (ModelInstance *)c;
    (void)vr, (void)nvr, (void)order, (void)value;
    if (m) fmu_error(m, "fmi2SetRealInputDerivatives: canInterpolateInputs is false");
    return fmi2Error;
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
    ModelInstance *m = (ModelInstance *)c;
    (void)vr, (void)nvr, (void)order, (void)value;
    if (m) fmu_error(m, "fmi2GetRealOutputDerivatives: maxOutputDerivativeOrder is 0");
    return fmi2Error;
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown[], size_t nUnknown,
                                        const fmi2ValueReference vKnown[], size_t nKnown, const fmi2Real dvKnown[],
                                        fmi2Real dvUnknown[]) {
    ModelInstance *m = (ModelInstance *)c;
    (void)vUnknown, (void)nUnknown, (void)vKnown, (void)nKnown, (void)dvKnown, (void)dvUnknown;
    if (m) fmu_error(m, "fmi2GetDirectionalDerivative: providesDirectionalDerivative is false");
    return fmi2Error;
}

/* The status inquiries, after their state check. doStep is synchronous, so the only status there
 * is to report is fmi2LastSuccessfulTime and fmi2Terminated (always false); any other kind is
 * fmi2Discard, "the slave cannot give this status" (FMI 2.0, 4.2.3), with a log line. */
static fmi2Status status_inquiry(const ModelInstance *m, const char *function, fmi2StatusKind s, int available,
                                 const void *value) {
    if (!of_interface(m, fmi2CoSimulation, function)) return fmi2Error;
    if (!value) {
        fmu_error(m, "%s: NULL value pointer", function);
        return fmi2Error;
    }
    if (!available) {
        fmu_log(m, fmi2Discard, LOG_ERROR, "%s: status kind %d is not available (no asynchronous doStep)", function,
                (int)s);
        return fmi2Discard;
    }
    return fmi2OK;
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    BEGIN_FUNCTION(fmi2GetStatus);
    return status_inquiry(m, __func__, s, 0, value);
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    BEGIN_FUNCTION(fmi2GetRealStatus);
    fmi2Status status = status_inquiry(m, __func__, s, s == fmi2LastSuccessfulTime, value);
    if (status == fmi2OK) *value = m->data.time;
    return status;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    BEGIN_FUNCTION(fmi2GetIntegerStatus);
    return status_inquiry(m, __func__, s, 0, value);
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    BEGIN_FUNCTION(fmi2GetBooleanStatus);
    fmi2Status status = status_inquiry(m, __func__, s, s == fmi2Terminated, value);
    if (status == fmi2OK) *value = fmi2False; /* the FMU never asks to end the simulation */
    return status;
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    BEGIN_FUNCTION(fmi2GetStringStatus);
    return status_inquiry(m, __func__, s, 0, value);
}

/* --------------------------------------------------------------------------------- model exchange */

/* A state-vector argument: an instance of Model Exchange, an array unless it is empty, and the
 * length the model description declares (numberOfEventIndicators, or the number of <Derivatives>). */
static int check_vector(const ModelInstance *m, const char *function, const void *array, size_t n, size_t expected) {
    if (!of_interface(m, fmi2ModelExchange, function)) return 0;
    if (n != expected || (n > 0 && !array)) {
        fmu_error(m, "%s: %zu values%s where the FMU has %zu", function, n, n > 0 && !array ? " in a NULL array" : "",
                  expected);
        return 0;
    }
    return 1;
}

fmi2Status fmi2SetTime(fmi2Component c, fmi2Real time) {
    BEGIN_FUNCTION(fmi2SetTime);
    if (!isfinite(time)) {
        fmu_error(m, "fmi2SetTime: time = %g s is not finite", time);
        return fmi2Error;
    }
    m->data.time = time;
    m->data.outputs_dirty = 1;
    return fmi2OK;
}

fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx) {
    BEGIN_FUNCTION(fmi2SetContinuousStates);
    if (!check_vector(m, __func__, x, nx, n_states)) return fmi2Error;
    for (size_t k = 0; k < nx; k++) {
        if (!isfinite(x[k])) {
            fmu_error(m, "fmi2SetContinuousStates: state %zu (whose derivative is %s) = %g is not finite; refused", k,
                      fmu_real_name(DERIVATIVE_VRS[k]), x[k]);
            return fmi2Error;
        }
    }
    model_set_states(m, x);
    m->data.outputs_dirty = 1;
    return fmi2OK;
}

/* A get of a state-length vector (`out`, nx values): its argument checks, then `update` bringing the
 * values up to date; fmi2OK when they may be copied. */
static fmi2Status state_vector_ready(ModelInstance *m, const char *function, const fmi2Real out[], size_t nx,
                                     fmi2Status (*update)(ModelInstance *)) {
    if (!check_vector(m, function, out, nx, n_states)) return fmi2Error;
    return update(m);
}

fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx) {
    BEGIN_FUNCTION(fmi2GetContinuousStates);
    /* in initialization mode the states follow the start values set so far */
    fmi2Status status = state_vector_ready(m, __func__, x, nx, update_initial_outputs);
    if (status == fmi2OK) model_get_states(m, x);
    return status;
}

fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real derivatives[], size_t nx) {
    BEGIN_FUNCTION(fmi2GetDerivatives);
    fmi2Status status = state_vector_ready(m, __func__, derivatives, nx, update_outputs);
    for (size_t k = 0; status == fmi2OK && k < nx; k++) derivatives[k] = m->data.r[DERIVATIVE_VRS[k]];
    return status;
}

/* Angles in rad and rates in rad/s of order one: the importer's absolute tolerance as it is. */
static void state_nominals(fmi2Real x_nominal[], size_t nx) {
    for (size_t k = 0; k < nx; k++) x_nominal[k] = 1.0;
}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x_nominal[], size_t nx) {
    BEGIN_FUNCTION(fmi2GetNominalsOfContinuousStates);
    if (!check_vector(m, __func__, x_nominal, nx, n_states)) return fmi2Error;
    state_nominals(x_nominal, nx);
    return fmi2OK;
}

fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real eventIndicators[], size_t ni) {
    BEGIN_FUNCTION(fmi2GetEventIndicators);
    return check_vector(m, __func__, eventIndicators, ni, 0) ? fmi2OK : fmi2Error;
}

fmi2Status fmi2EnterEventMode(fmi2Component c) {
    BEGIN_FUNCTION(fmi2EnterEventMode);
    m->data.state = STATE_EVENT_MODE;
    return fmi2OK;
}

/* No discrete states, no time events: one call ends the event iteration, with nothing changed. */
fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *eventInfo) {
    BEGIN_FUNCTION(fmi2NewDiscreteStates);
    if (!eventInfo) {
        fmu_error(m, "fmi2NewDiscreteStates: NULL eventInfo");
        return fmi2Error;
    }
    memset(eventInfo, 0, sizeof *eventInfo);
    eventInfo->newDiscreteStatesNeeded = fmi2False;
    eventInfo->terminateSimulation = fmi2False;
    eventInfo->nominalsOfContinuousStatesChanged = fmi2False;
    eventInfo->valuesOfContinuousStatesChanged = fmi2False;
    eventInfo->nextEventTimeDefined = fmi2False;
    return fmi2OK;
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c) {
    BEGIN_FUNCTION(fmi2EnterContinuousTimeMode);
    m->data.state = STATE_CONTINUOUS_TIME_MODE;
    return fmi2OK;
}

/* No step events: the integrator never has to stop for the FMU. */
fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi2Boolean *enterEventMode, fmi2Boolean *terminateSimulation) {
    BEGIN_FUNCTION(fmi2CompletedIntegratorStep);
    (void)noSetFMUStatePriorToCurrentPoint;
    if (!enterEventMode || !terminateSimulation) {
        fmu_error(m, "fmi2CompletedIntegratorStep: NULL enterEventMode or terminateSimulation");
        return fmi2Error;
    }
    *enterEventMode = fmi2False;
    *terminateSimulation = fmi2False;
    return fmi2OK;
}
