/* The version-neutral core under the FMI layers (see fmu_core.h): the instance and its state,
 * value access checked against the generated variable table, the step transaction with rollback,
 * FMU snapshots with serialization, and logging through the layer's callback. Every line it logs
 * about a call begins with the name of the entry point the importer called (m->function, set by
 * fmu_begin), so neither layer rewrites the other's messages.
 */
#include <math.h>
#include <stdarg.h>
#include <stddef.h>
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
    CAUSALITY_LOCAL,
    CAUSALITY_STRUCTURALPARAMETER /* FMI 3.0: set in (Re)Configuration Mode only */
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
    unsigned vr;
    unsigned char causality;
    unsigned char variability;
    double start;
    const char *start_string;
    double min, max;
    unsigned char checks;
    const char *unit;
} VariableInfo;

/* The exact start and bounds of a 64-bit integer (a double holds them to 2^53 only), and for an
 * Enumeration its item values. */
typedef struct {
    int64_t start, min, max;
    const int64_t *items;
    unsigned n_items;
} Int64Limits;
typedef struct {
    uint64_t start, min, max;
} UInt64Limits;

#include "variable_table.inc"

#ifndef FMU_FMI3_TYPES
/* a model of FMI 2.0's four kinds: empty tables for FMI 3.0's own types */
#define NO_VARIABLES               \
    {                              \
        { .name = "", .unit = "" } \
    }
static const VariableInfo FLOAT32_VARIABLES[1] = NO_VARIABLES, INT8_VARIABLES[1] = NO_VARIABLES,
                          UINT8_VARIABLES[1] = NO_VARIABLES, INT16_VARIABLES[1] = NO_VARIABLES,
                          UINT16_VARIABLES[1] = NO_VARIABLES, UINT32_VARIABLES[1] = NO_VARIABLES,
                          INT64_VARIABLES[1] = NO_VARIABLES, UINT64_VARIABLES[1] = NO_VARIABLES,
                          BINARY_VARIABLES[1] = NO_VARIABLES;
static const Int64Limits INT64_LIMITS[1] = {{.items = NULL}};
static const UInt64Limits UINT64_LIMITS[1] = {{.start = 0}};
#endif

/* Counts as objects, not literals: a model without Strings must not make `k < 0` loops warn. */
static const size_t n_reals = NUM_REAL, n_integers = NUM_INTEGER, n_booleans = NUM_BOOLEAN, n_strings = NUM_STRING,
                    n_states = NUM_STATES, n_event_indicators = NUM_EVENT_INDICATORS;
static const size_t n_float32s = NUM_FLOAT32, n_int8s = NUM_INT8, n_uint8s = NUM_UINT8, n_int16s = NUM_INT16,
                    n_uint16s = NUM_UINT16, n_uint32s = NUM_UINT32, n_int64s = NUM_INT64, n_uint64s = NUM_UINT64,
                    n_binaries = NUM_BINARY;

/* ------------------------------------------------------------------------------- logging, memory */

/* Entry k names the log category of bit k of a log mask (LOG_ERROR is bit 0, ...), as
 * modelDescription.xml lists them. */
#define FMU_LOG_CATEGORY_NAME(mask, name) name,
const char *const FMU_LOG_CATEGORY_NAMES[NUM_LOG_CATEGORIES] = {FMU_LOG_CATEGORIES(FMU_LOG_CATEGORY_NAME)};
#define ALWAYS_LOGGED (LOG_ERROR | LOG_WARNING)

static unsigned log_mask_for(int logging_on) { return logging_on ? (ALWAYS_LOGGED | LOG_EVENTS) : ALWAYS_LOGGED; }

void fmu_log(const ModelInstance *m, FmuStatus status, unsigned category, const char *fmt, ...) {
    char message[1024];
    va_list args;
    unsigned k = 0;
    if (!m || !m->cb.log || !(m->log_mask & category)) return;
    while (k + 1 < NUM_LOG_CATEGORIES && !(category & (1u << k))) k++;
    va_start(args, fmt);
    vsnprintf(message, sizeof message, fmt, args);
    va_end(args);
    /* FMI 2.0's logger takes a format string: keep a '%' from being read as one (in both versions,
     * so their lines are the same) */
    for (char *c = message; *c; c++)
        if (*c == '%') *c = '#';
    m->cb.log(&m->cb, m->name, status, FMU_LOG_CATEGORY_NAMES[k], message);
}

void *fmu_calloc(const ModelInstance *m, size_t count, size_t size) {
    return m->cb.allocate ? m->cb.allocate(count, size) : calloc(count, size);
}

void fmu_free(const ModelInstance *m, void *p) {
    if (!p) return;
    if (m->cb.free) m->cb.free(p);
    else free(p);
}

FmuStatus fmu_out_of_memory(const ModelInstance *m) {
    fmu_error(m, "%s: out of memory", fmu_function(m));
    return FMU_ERROR;
}

/* `n` bytes and a NUL after them, or NULL when memory runs out. */
static void *copy_bytes(const ModelInstance *m, const void *bytes, size_t n) {
    char *c = fmu_calloc(m, n + 1, 1);
    if (c && n > 0) memcpy(c, bytes, n);
    return c;
}

/* NULL reads as "": a string lost to an out-of-memory in a reset must not crash a later copy. */
static char *copy_string(const ModelInstance *m, const char *s) {
    if (!s) s = "";
    return copy_bytes(m, s, strlen(s));
}

/* A copy of a Binary (NULL data: none, after an out-of-memory) into *to; 0 when memory runs out. */
static int copy_binary(const ModelInstance *m, FmuBytes *to, const FmuBytes *from) {
    const size_t n = from->data ? from->size : 0;
    unsigned char *data = copy_bytes(m, from->data, n);
    if (!data) return 0;
    fmu_free(m, to->data);
    to->data = data;
    to->size = n;
    return 1;
}

FmuStatus fmu_store_string(ModelInstance *m, unsigned vr, const char *value) {
    char *copy = copy_string(m, value);
    if (!copy) return fmu_out_of_memory(m);
    fmu_free(m, m->s[vr]);
    m->s[vr] = copy;
    return FMU_OK;
}

FmuStatus fmu_store_binary(ModelInstance *m, unsigned vr, const void *bytes, size_t size) {
    const FmuBytes value = {(unsigned char *)bytes, size};
    return copy_binary(m, &m->bin[vr], &value) ? FMU_OK : fmu_out_of_memory(m);
}

const int64_t *fmu_enumeration_items(unsigned vr, size_t *n) {
    const Int64Limits *limits = vr < n_int64s ? &INT64_LIMITS[vr] : NULL;
    *n = limits ? limits->n_items : 0;
    return limits ? limits->items : NULL;
}

/* A Binary start (hexadecimal, two digits a byte, as fmugen writes it) into *to; 0 when memory runs out. */
static int set_binary_start(const ModelInstance *m, FmuBytes *to, const char *hex) {
    const size_t n = hex ? strlen(hex) / 2 : 0;
    FmuBytes start = {fmu_calloc(m, n + 1, 1), n};
    int ok;
    if (!start.data) return 0;
    for (size_t k = 0; k < n; k++) {
        unsigned byte = 0;
        sscanf(hex + 2 * k, "%2x", &byte);
        start.data[k] = (unsigned char)byte;
    }
    ok = copy_binary(m, to, &start);
    fmu_free(m, start.data);
    return ok;
}

const char *fmu_real_name(unsigned vr) { return vr < n_reals ? REAL_VARIABLES[vr].name : "?"; }

FmuStatus fmu_require(const ModelInstance *m, int condition, unsigned vr, const char *why) {
    if (condition) return FMU_OK;
    if (vr < n_reals)
        fmu_error(m, "%s = %.17g [%s] is not allowed: %s", REAL_VARIABLES[vr].name, m->data.r[vr],
                  REAL_VARIABLES[vr].unit, why);
    else fmu_error(m, "value reference %u: %s", vr, why);
    return FMU_ERROR;
}

/* by state bit, FMI 2.0's names */
static const char *const STATE_NAMES[NUM_FMU_STATES] = {
    "instantiated", "initializationMode", "stepComplete",      "terminated",         "error",
    "eventMode",    "continuousTimeMode", "configurationMode", "reconfigurationMode"};

static int state_bit(FmuState state) {
    for (int k = 0; k < NUM_FMU_STATES; k++)
        if (state == (FmuState)(1 << k)) return k;
    return -1;
}

const char *fmu_state_name(FmuState state) {
    const int k = state_bit(state);
    return k < 0 ? "?" : STATE_NAMES[k];
}

int fmu_begin(ModelInstance *m, unsigned states, const char *function, const FmuStateMachine *machine) {
    int k;
    if (!m) return 0;
    m->function = function;
    if (m->data.state & states) {
        if (m->log_mask & LOG_CALLS) fmu_log(m, FMU_OK, LOG_CALLS, "%s", function);
        return 1;
    }
    k = state_bit(m->data.state);
    fmu_error(m, "%s may not be called in %s%s (%s)", function, machine->prefix,
              k < 0 ? "?" : (machine->names ? machine->names : STATE_NAMES)[k], machine->reference(m));
    return 0;
}

FmuStatus fmu_refuse(void *instance, const char *function, const char *why) {
    ModelInstance *m = instance;
    if (m) {
        m->function = function;
        fmu_error(m, "%s: %s", function, why);
    }
    return FMU_ERROR;
}

void *fmu_refuse_instantiation(const FmuCallbacks *cb, const char *function, const char *why) {
    char message[512];
    snprintf(message, sizeof message, "%s: %s", function, why);
    if (cb->log) cb->log(cb, "?", FMU_ERROR, FMU_LOG_CATEGORY_NAMES[0], message);
    return NULL;
}

/* A Scheduled Execution build runs its instances as the core's Co-Simulation ones (it refuses
 * fmi3InstantiateCoSimulation), so there that interface is Scheduled Execution. */
static const char *interface_name(FmuInterface type) {
#ifdef FMI3_SCHEDULED_EXECUTION
    const char *const other = "Scheduled Execution";
#else
    const char *const other = "Co-Simulation";
#endif
    return type == FMU_MODEL_EXCHANGE ? "Model Exchange" : other;
}

int fmu_of_interface(const ModelInstance *m, FmuInterface type) {
    if (m->type == type) return 1;
    fmu_error(m, "%s is a %s function; this instance was instantiated for %s", fmu_function(m), interface_name(type),
              interface_name(m->type));
    return 0;
}

FmuStatus fmu_set_debug_logging(ModelInstance *m, int logging_on, size_t n_categories, const char *const categories[]) {
    unsigned bits = 0;
    if (n_categories > 0 && !categories) {
        fmu_error(m, "%s: %zu categories but no array", fmu_function(m), n_categories);
        return FMU_ERROR;
    }
    if (n_categories == 0) {
        m->log_mask = log_mask_for(logging_on);
        return FMU_OK;
    }
    /* every category is checked before any takes effect: a refused call changes nothing */
    for (size_t k = 0; k < n_categories; k++) {
        unsigned bit = 0;
        for (unsigned j = 0; j < NUM_LOG_CATEGORIES; j++)
            if (categories[k] && strcmp(categories[k], FMU_LOG_CATEGORY_NAMES[j]) == 0) bit = 1u << j;
        if (!bit) {
            fmu_error(m, "%s: unknown log category '%s'", fmu_function(m), categories[k] ? categories[k] : "(null)");
            return FMU_ERROR;
        }
        bits |= bit;
    }
    if (logging_on) m->log_mask |= bits;
    else m->log_mask &= ~bits;
    m->log_mask |= ALWAYS_LOGGED;
    return FMU_OK;
}

/* ------------------------------------------------------------------------------ start, parameters */

/* FMI 3.0's own types: the doubles of the table are exact up to 32 bits; 64 bits from their limits. A
 * Binary whose start is lost to an out-of-memory is empty (no data; new_instance refuses that). */
static void set_fmi3_start_values(ModelInstance *m) {
#define SET_STARTS(storage, CType, table, count) \
    for (size_t k = 0; k < count; k++) m->data.storage[k] = (CType)table[k].start
    SET_STARTS(f32, float, FLOAT32_VARIABLES, n_float32s);
    SET_STARTS(i8, int8_t, INT8_VARIABLES, n_int8s);
    SET_STARTS(u8, uint8_t, UINT8_VARIABLES, n_uint8s);
    SET_STARTS(i16, int16_t, INT16_VARIABLES, n_int16s);
    SET_STARTS(u16, uint16_t, UINT16_VARIABLES, n_uint16s);
    SET_STARTS(u32, uint32_t, UINT32_VARIABLES, n_uint32s);
    SET_STARTS(i64, int64_t, INT64_LIMITS, n_int64s);
    SET_STARTS(u64, uint64_t, UINT64_LIMITS, n_uint64s);
#undef SET_STARTS
    for (size_t k = 0; k < n_binaries; k++)
        if (!set_binary_start(m, &m->bin[k], BINARY_VARIABLES[k].start_string)) {
            fmu_free(m, m->bin[k].data);
            m->bin[k].data = NULL, m->bin[k].size = 0;
        }
}

static void set_start_values(ModelInstance *m) {
    for (size_t k = 0; k < n_reals; k++) m->data.r[k] = REAL_VARIABLES[k].start;
    for (size_t k = 0; k < n_integers; k++) m->data.i[k] = (int)INTEGER_VARIABLES[k].start;
    for (size_t k = 0; k < n_booleans; k++) m->data.b[k] = BOOLEAN_VARIABLES[k].start != 0.0;
    for (size_t k = 0; k < n_strings; k++) {
        fmu_free(m, m->s[k]);
        m->s[k] = copy_string(m, STRING_VARIABLES[k].start_string ? STRING_VARIABLES[k].start_string : "");
    }
    set_fmi3_start_values(m);
    memset(&m->data.model, 0, sizeof m->data.model);
    m->data.parameters_dirty = 1;
    m->data.outputs_dirty = 1;
    m->data.terminate_requested = 0;
    m->data.termination_time = 0.0;
    m->data.time = 0.0;
}

/* May a variable of this kind be set in the instance's current state? (FMI 2.0, tables 4.2.4, 3.2.3;
 * FMI 3.0 section 2.3.3 for structural parameters, which are set in (Re)Configuration Mode only) */
static int settable(const ModelInstance *m, const VariableInfo *v) {
    int exact = v->causality == CAUSALITY_PARAMETER; /* the only initial="exact" variables */
    switch (m->data.state) {
    case STATE_CONFIGURATION: return v->causality == CAUSALITY_STRUCTURALPARAMETER;
    case STATE_RECONFIGURATION:
        return v->causality == CAUSALITY_STRUCTURALPARAMETER && v->variability == VARIABILITY_TUNABLE;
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
static FmuStatus check_number(const ModelInstance *m, const VariableInfo *v, double value) {
    if (!isfinite(value)) {
        fmu_error(m, "%s: %s = %g is not finite; the value is refused", fmu_function(m), v->name, value);
        return FMU_ERROR;
    }
    if (((v->checks & CHECK_MIN) && value < v->min) || ((v->checks & CHECK_MAX) && value > v->max) ||
        ((v->checks & CHECK_POSITIVE) && !(value > 0.0))) {
        fmu_error(m, "%s: %s = %.17g [%s] is out of range (%s%g .. %g); the value is refused", fmu_function(m), v->name,
                  value, v->unit, (v->checks & CHECK_POSITIVE) ? ">" : "",
                  (v->checks & (CHECK_MIN | CHECK_POSITIVE)) ? v->min : -INFINITY,
                  (v->checks & CHECK_MAX) ? v->max : INFINITY);
        return FMU_ERROR;
    }
    return FMU_OK;
}

/* The check of value k of a set's array, one per value type. */
typedef FmuStatus CheckValue(const ModelInstance *m, const VariableInfo *v, const void *values, size_t k);

static FmuStatus check_real(const ModelInstance *m, const VariableInfo *v, const void *values, size_t k) {
    return check_number(m, v, ((const double *)values)[k]);
}

static FmuStatus check_integer(const ModelInstance *m, const VariableInfo *v, const void *values, size_t k) {
    return check_number(m, v, (double)((const int *)values)[k]);
}

static FmuStatus check_boolean(const ModelInstance *m, const VariableInfo *v, const void *values, size_t k) {
    return check_number(m, v, (double)((const int *)values)[k]);
}

static FmuStatus check_string(const ModelInstance *m, const VariableInfo *v, const void *values, size_t k) {
    if (((const char *const *)values)[k]) return FMU_OK;
    fmu_error(m, "%s: %s set to NULL", fmu_function(m), v->name);
    return FMU_ERROR;
}

/* FMI 3.0's own types up to 32 bits: a double holds each value and bound exactly. */
#define CHECK_AS_NUMBER(name, CType)                                                                             \
    static FmuStatus check_##name(const ModelInstance *m, const VariableInfo *v, const void *values, size_t k) { \
        return check_number(m, v, (double)((const CType *)values)[k]);                                           \
    }
CHECK_AS_NUMBER(float32, float)
CHECK_AS_NUMBER(int8, int8_t)
CHECK_AS_NUMBER(uint8, uint8_t)
CHECK_AS_NUMBER(int16, int16_t)
CHECK_AS_NUMBER(uint16, uint16_t)
CHECK_AS_NUMBER(uint32, uint32_t)

/* The line refusing a 64-bit value out of its variable's range. */
static FmuStatus out_of_range(const ModelInstance *m, const VariableInfo *v, const char *value, const char *range) {
    fmu_error(m, "%s: %s = %s is out of range (%s); the value is refused", fmu_function(m), v->name, value, range);
    return FMU_ERROR;
}

/* An Int64 within its bounds; an Enumeration's one of its items. */
static FmuStatus check_int64(const ModelInstance *m, const VariableInfo *v, const void *values, size_t k) {
    const Int64Limits *limits = &INT64_LIMITS[v->vr];
    const int64_t x = ((const int64_t *)values)[k];
    char value[32], range[64];
    snprintf(value, sizeof value, "%lld", (long long)x);
    if (limits->items) {
        for (unsigned j = 0; j < limits->n_items; j++)
            if (limits->items[j] == x) return FMU_OK;
        return out_of_range(m, v, value, "not an item of its enumeration");
    }
    if (((v->checks & CHECK_MIN) && x < limits->min) || ((v->checks & CHECK_MAX) && x > limits->max)) {
        snprintf(range, sizeof range, "%lld .. %lld",
                 (v->checks & CHECK_MIN) ? (long long)limits->min : (long long)INT64_MIN,
                 (v->checks & CHECK_MAX) ? (long long)limits->max : (long long)INT64_MAX);
        return out_of_range(m, v, value, range);
    }
    return FMU_OK;
}

static FmuStatus check_uint64(const ModelInstance *m, const VariableInfo *v, const void *values, size_t k) {
    const UInt64Limits *limits = &UINT64_LIMITS[v->vr];
    const uint64_t x = ((const uint64_t *)values)[k];
    char value[32], range[64];
    if (((v->checks & CHECK_MIN) && x < limits->min) || ((v->checks & CHECK_MAX) && x > limits->max)) {
        snprintf(value, sizeof value, "%llu", (unsigned long long)x);
        snprintf(range, sizeof range, "%llu .. %llu", (v->checks & CHECK_MIN) ? (unsigned long long)limits->min : 0ull,
                 (v->checks & CHECK_MAX) ? (unsigned long long)limits->max : (unsigned long long)UINT64_MAX);
        return out_of_range(m, v, value, range);
    }
    return FMU_OK;
}

/* A Binary's bytes are checked by fmu_set_binaries, which has their sizes. */
static FmuStatus check_binary(const ModelInstance *m, const VariableInfo *v, const void *values, size_t k) {
    (void)m, (void)v, (void)values, (void)k;
    return FMU_OK;
}

/* One value type: its variables and how one value of it is checked. */
typedef struct {
    const VariableInfo *variables;
    size_t count;
    CheckValue *check_value;
} ValueType;

static const ValueType REAL_TYPE = {REAL_VARIABLES, NUM_REAL, check_real};
static const ValueType INTEGER_TYPE = {INTEGER_VARIABLES, NUM_INTEGER, check_integer};
static const ValueType BOOLEAN_TYPE = {BOOLEAN_VARIABLES, NUM_BOOLEAN, check_boolean};
static const ValueType STRING_TYPE = {STRING_VARIABLES, NUM_STRING, check_string};
static const ValueType FLOAT32_TYPE = {FLOAT32_VARIABLES, NUM_FLOAT32, check_float32};
static const ValueType INT8_TYPE = {INT8_VARIABLES, NUM_INT8, check_int8};
static const ValueType UINT8_TYPE = {UINT8_VARIABLES, NUM_UINT8, check_uint8};
static const ValueType INT16_TYPE = {INT16_VARIABLES, NUM_INT16, check_int16};
static const ValueType UINT16_TYPE = {UINT16_VARIABLES, NUM_UINT16, check_uint16};
static const ValueType UINT32_TYPE = {UINT32_VARIABLES, NUM_UINT32, check_uint32};
static const ValueType INT64_TYPE = {INT64_VARIABLES, NUM_INT64, check_int64};
static const ValueType UINT64_TYPE = {UINT64_VARIABLES, NUM_UINT64, check_uint64};
static const ValueType BINARY_TYPE = {BINARY_VARIABLES, NUM_BINARY, check_binary};

static FmuStatus check_set(const ModelInstance *m, const ValueType *type, unsigned vr, const void *values, size_t k) {
    const VariableInfo *v;
    if (vr >= type->count) {
        fmu_error(m, "%s: unknown value reference %u", fmu_function(m), vr);
        return FMU_ERROR;
    }
    v = &type->variables[vr];
    if (!settable(m, v)) {
        fmu_error(m, "%s: %s (causality %d, variability %d) cannot be set in state %s", fmu_function(m), v->name,
                  v->causality, v->variability, fmu_state_name(m->data.state));
        return FMU_ERROR;
    }
    return type->check_value(m, v, values, k);
}

static void mark_changed(ModelInstance *m, const VariableInfo *v) {
    if (v->causality == CAUSALITY_PARAMETER || v->causality == CAUSALITY_STRUCTURALPARAMETER)
        m->data.parameters_dirty = 1;
    m->data.outputs_dirty = 1;
}

static FmuStatus apply_parameters_if_dirty(ModelInstance *m) {
    FmuStatus status;
    if (!m->data.parameters_dirty) return FMU_OK;
    status = model_apply_parameters(m);
    if (status == FMU_OK) m->data.parameters_dirty = 0;
    return status;
}

/* No call may hand a non-finite number to the importer. */
static FmuStatus check_outputs_finite(ModelInstance *m) {
    for (size_t k = 0; k < n_reals; k++) {
        if (!isfinite(m->data.r[k])) {
            fmu_error(m, "%s became %g at t = %.17g s", REAL_VARIABLES[k].name, m->data.r[k], m->data.time);
            return FMU_ERROR;
        }
    }
    for (size_t k = 0; k < n_float32s; k++) {
        if (!isfinite(m->data.f32[k])) {
            fmu_error(m, "%s became %g at t = %.17g s", FLOAT32_VARIABLES[k].name, m->data.f32[k], m->data.time);
            return FMU_ERROR;
        }
    }
    return FMU_OK;
}

/* In initialization mode outputs follow the values set so far (the importer propagates them).
 * Outputs that come out non-finite (admissible but wild start values, e.g. dq0 = 1e308) are an
 * error of this call, not a value to hand out: they stay dirty, so every get fails with a log line
 * until the importer corrects the value that caused them. */
static FmuStatus update_initial_outputs(ModelInstance *m) {
    FmuStatus status;
    if (m->data.state != STATE_INITIALIZATION || !m->data.outputs_dirty) return FMU_OK;
    status = apply_parameters_if_dirty(m);
    if (status != FMU_OK) return status;
    status = model_initialize(m);
    if (status == FMU_OK) status = check_outputs_finite(m);
    if (status == FMU_OK) m->data.outputs_dirty = 0;
    return status;
}

/* ------------------------------------------------------------------- what some models do not have */

#ifndef MODEL_EXCHANGE
/* Never called: a model without Model Exchange has no instance of that interface (fmu_instantiate). */
static void model_get_states(const ModelInstance *m, double x[]) { (void)m, (void)x; }
static void model_set_states(ModelInstance *m, const double x[]) { (void)m, (void)x; }
static FmuStatus model_evaluate(ModelInstance *m) {
    (void)m;
    return FMU_ERROR;
}
#endif

#ifdef MODEL_HAS_EVENTS
static const int model_has_events = 1;
#else
/* Never called: an event of a model without events changes nothing (fmu_update_discrete_states). */
static const int model_has_events = 0;
static FmuStatus model_update_discrete_states(ModelInstance *m, FmuEventUpdate *update) {
    (void)m, (void)update;
    return FMU_ERROR;
}
#endif

#ifndef FMI3_SCHEDULED_EXECUTION
/* Never called: a build without clocks refuses every activation (fmi3ActivateModelPartition). */
static FmuStatus model_activate_partition(ModelInstance *m, int clock, double t, int inputs_set) {
    (void)m, (void)clock, (void)t, (void)inputs_set;
    return FMU_ERROR;
}
#endif

/* In event and continuous-time mode the outputs and derivatives follow the time, states and inputs
 * set since they were computed; a failure leaves them dirty: the get is refused, the instance usable. */
static FmuStatus evaluate_if_dirty(ModelInstance *m) {
    FmuStatus status;
    if (!m->data.outputs_dirty) return FMU_OK;
    status = apply_parameters_if_dirty(m);
    if (status == FMU_OK) status = model_evaluate(m);
    if (status == FMU_OK) status = check_outputs_finite(m);
    if (status == FMU_OK) m->data.outputs_dirty = 0;
    return status;
}

/* Between steps, outputs with direct feedthrough follow newly set inputs (Co-Simulation: a master
 * may read them after setting the inputs, e.g. to solve an algebraic loop) -- for a model that
 * provides model_outputs (MODEL_HAS_OUTPUTS in its model.h). A model without it keeps the outputs
 * of the last communication point until the next step. */
static FmuStatus update_outputs(ModelInstance *m) {
    if (m->data.state == STATE_INITIALIZATION) return update_initial_outputs(m);
    /* (a Co-Simulation instance in Event Mode keeps the outputs its step and event update computed,
     * but for those of the clocks the importer set there: MODEL_HAS_CS_CLOCKS) */
    if ((m->data.state & MODEL_EXCHANGE_STATES) && m->type == FMU_MODEL_EXCHANGE) return evaluate_if_dirty(m);
#ifdef MODEL_HAS_OUTPUTS
#ifdef MODEL_HAS_CS_CLOCKS
    const int computes = m->data.state == STATE_STEP_COMPLETE || m->data.state == STATE_EVENT_MODE;
#else
    const int computes = m->data.state == STATE_STEP_COMPLETE;
#endif
    if (computes && m->data.outputs_dirty) {
        FmuStatus status = model_outputs(m);
        if (status == FMU_OK) status = check_outputs_finite(m);
        if (status == FMU_OK) m->data.outputs_dirty = 0;
        return status; /* a failure leaves them dirty: the get is refused, the instance usable */
    }
#endif
    return FMU_OK;
}

/* --------------------------------------------------------------------------------- instantiation */

/* A new instance in state instantiated with the start values, or NULL when memory runs out. */
static ModelInstance *new_instance(const ModelInstance *boot, const char *name, const char *resource_location,
                                   int logging_on) {
    ModelInstance *m = fmu_calloc(boot, 1, sizeof *m);
    int complete;
    if (!m) return NULL;
    m->cb = boot->cb;
    m->log_mask = log_mask_for(logging_on);
    m->name = copy_string(m, name);
    m->resource_location = copy_string(m, resource_location);
    m->type = boot->type;
    m->function = boot->function;
    set_start_values(m);
    m->data.state = STATE_INSTANTIATED;
    complete = m->name && m->resource_location;
    for (size_t k = 0; k < n_strings; k++) complete = complete && m->s[k];
    for (size_t k = 0; k < n_binaries; k++) complete = complete && m->bin[k].data;
    if (complete) return m;
    fmu_free_instance(m);
    return NULL;
}

ModelInstance *fmu_instantiate(const char *function, const FmuCallbacks *cb, FmuInterface type, const char *name,
                               const char *token, const char *resource_location, int logging_on) {
    ModelInstance boot, *m;
    memset(&boot, 0, sizeof boot);
    boot.cb = *cb;
    boot.name = (char *)(name ? name : "?");
    boot.log_mask = ALWAYS_LOGGED;
    boot.function = function;
    if (!name || !*name) {
        fmu_error(&boot, "%s: missing instance name", function);
        return NULL;
    }
    if (type != FMU_CO_SIMULATION && !(type == FMU_MODEL_EXCHANGE && n_states > 0)) {
        fmu_error(&boot, "%s: %s supports %s only (fmuType %d)", function, MODEL_NAME,
                  n_states > 0 ? "Co-Simulation and Model Exchange" : "Co-Simulation", (int)type);
        return NULL;
    }
    boot.type = type;
    if (!token || strcmp(token, INSTANTIATION_TOKEN) != 0) {
        fmu_error(&boot, "%s: GUID '%s' does not match this binary's %s", function, token ? token : "(null)",
                  INSTANTIATION_TOKEN);
        return NULL;
    }
    m = new_instance(&boot, name, resource_location, logging_on);
    if (!m) {
        fmu_out_of_memory(&boot);
        return NULL;
    }
    fmu_event(m, "instantiated %s %s for %s", MODEL_NAME, INSTANTIATION_TOKEN, interface_name(type));
    return m;
}

void fmu_free_instance(ModelInstance *m) {
    if (!m) return;
    for (size_t k = 0; k < n_strings; k++) fmu_free(m, m->s[k]);
    for (size_t k = 0; k < n_binaries; k++) fmu_free(m, m->bin[k].data);
    fmu_free(m, m->resource_location);
    fmu_free(m, m->name);
    fmu_free(m, m);
}

/* --------------------------------------------------------------------------------- modes */

FmuStatus fmu_setup_experiment(ModelInstance *m, double start_time, int stop_time_defined, double stop_time) {
    if (!isfinite(start_time) || (stop_time_defined && !(stop_time >= start_time))) {
        fmu_error(m, "%s: startTime = %g, stopTime = %g is not a valid interval", fmu_function(m), start_time,
                  stop_time_defined ? stop_time : INFINITY);
        return FMU_ERROR;
    }
    m->data.time = start_time;
    return FMU_OK;
}

FmuStatus fmu_enter_initialization(ModelInstance *m) {
    m->data.state = STATE_INITIALIZATION;
    m->data.outputs_dirty = 1;
    return FMU_OK;
}

FmuStatus fmu_exit_initialization(ModelInstance *m) {
    FmuStatus status;
    m->data.outputs_dirty = 1;
    status = update_initial_outputs(m);
    if (status != FMU_OK) return status; /* stays in initialization mode: fix the value and retry */
    /* Model Exchange, and Co-Simulation with the importer's event mode: the initial event iteration */
    m->data.state = m->type == FMU_MODEL_EXCHANGE || m->event_mode_used ? STATE_EVENT_MODE : STATE_STEP_COMPLETE;
    fmu_event(m, "initialized at t = %g s", m->data.time);
    return FMU_OK;
}

FmuStatus fmu_terminate(ModelInstance *m) {
    /* allowed after a completed (or failed) step, or in event or continuous-time mode, only; from the
     * error state the way out is a reset, setting an FMU state or freeing the instance */
    m->data.state = STATE_TERMINATED;
    return FMU_OK;
}

FmuStatus fmu_reset(ModelInstance *m) {
    set_start_values(m);
    m->data.state = STATE_INSTANTIATED;
    return FMU_OK;
}

FmuStatus fmu_enter_configuration(ModelInstance *m) {
    m->data.state = m->data.state == STATE_INSTANTIATED ? STATE_CONFIGURATION : STATE_RECONFIGURATION;
    return FMU_OK;
}

/* The storage of an array has room for its structural parameter's max (fmugen), so nothing is
 * allocated: the model applies the new values before it next computes, and the outputs follow. */
FmuStatus fmu_exit_configuration(ModelInstance *m) {
    if (m->data.state == STATE_CONFIGURATION) m->data.state = STATE_INSTANTIATED;
    else m->data.state = m->type == FMU_MODEL_EXCHANGE ? STATE_EVENT_MODE : STATE_STEP_COMPLETE;
    m->data.outputs_dirty = 1;
    return FMU_OK;
}

/* ----------------------------------------------------------------------------------- get and set */

static FmuStatus check_get(ModelInstance *m, const unsigned vr[], size_t nvr, const void *values, size_t n) {
    if (nvr > 0 && (!vr || !values)) {
        fmu_error(m, "%s: NULL array for %zu values", fmu_function(m), nvr);
        return FMU_ERROR;
    }
    for (size_t k = 0; k < nvr; k++) {
        if (vr[k] >= n) {
            fmu_error(m, "%s: unknown value reference %u", fmu_function(m), vr[k]);
            return FMU_ERROR;
        }
    }
    return update_outputs(m);
}

/* The body of a get of `n` variables of a type whose values live in `source`. */
#define GET_VALUES(n, source)                                     \
    FmuStatus status = check_get(m, vr, nvr, values, n);          \
    if (status != FMU_OK) return status;                          \
    for (size_t k = 0; k < nvr; k++) values[k] = (source)[vr[k]]; \
    return FMU_OK

FmuStatus fmu_get_reals(ModelInstance *m, const unsigned vr[], size_t nvr, double values[]) {
    GET_VALUES(NUM_REAL, m->data.r);
}

FmuStatus fmu_get_integers(ModelInstance *m, const unsigned vr[], size_t nvr, int values[]) {
    GET_VALUES(NUM_INTEGER, m->data.i);
}

FmuStatus fmu_get_booleans(ModelInstance *m, const unsigned vr[], size_t nvr, int values[]) {
    GET_VALUES(NUM_BOOLEAN, m->data.b);
}

FmuStatus fmu_get_strings(ModelInstance *m, const unsigned vr[], size_t nvr, const char *values[]) {
    GET_VALUES(NUM_STRING, (const char *const *)m->s);
}

/* All values are checked before any is stored: a refused call changes nothing. */
static FmuStatus check_set_array(const ModelInstance *m, const ValueType *type, const unsigned vr[], size_t nvr,
                                 const void *values) {
    if (nvr > 0 && (!vr || !values)) {
        fmu_error(m, "%s: NULL array for %zu values", fmu_function(m), nvr);
        return FMU_ERROR;
    }
    for (size_t k = 0; k < nvr; k++)
        if (check_set(m, type, vr[k], values, k) != FMU_OK) return FMU_ERROR;
    return FMU_OK;
}

/* The body of a set of numbers of `type` into `target`, each value as `convert` makes it. */
#define SET_NUMBERS(type, target, convert)                                      \
    if (check_set_array(m, &type, vr, nvr, values) != FMU_OK) return FMU_ERROR; \
    for (size_t k = 0; k < nvr; k++) {                                          \
        (target)[vr[k]] = convert(values[k]);                                   \
        mark_changed(m, &type.variables[vr[k]]);                                \
    }                                                                           \
    return FMU_OK

#define AS_IS(x)      (x)
#define AS_BOOLEAN(x) ((x) ? 1 : 0)

FmuStatus fmu_set_reals(ModelInstance *m, const unsigned vr[], size_t nvr, const double values[]) {
    SET_NUMBERS(REAL_TYPE, m->data.r, AS_IS);
}

FmuStatus fmu_set_integers(ModelInstance *m, const unsigned vr[], size_t nvr, const int values[]) {
    SET_NUMBERS(INTEGER_TYPE, m->data.i, AS_IS);
}

FmuStatus fmu_set_booleans(ModelInstance *m, const unsigned vr[], size_t nvr, const int values[]) {
    SET_NUMBERS(BOOLEAN_TYPE, m->data.b, AS_BOOLEAN);
}

FmuStatus fmu_set_strings(ModelInstance *m, const unsigned vr[], size_t nvr, const char *const values[]) {
    if (check_set_array(m, &STRING_TYPE, vr, nvr, values) != FMU_OK) return FMU_ERROR;
    for (size_t k = 0; k < nvr; k++) {
        char *copy = copy_string(m, values[k]);
        if (!copy) return fmu_out_of_memory(m);
        fmu_free(m, m->s[vr[k]]);
        m->s[vr[k]] = copy;
        mark_changed(m, &STRING_VARIABLES[vr[k]]);
    }
    return FMU_OK;
}

/* FMI 3.0's own numbers, each in the C type of its values. */
#define NUMBER_ACCESS(T, tag, name, CType, count, storage, type)                                        \
    FmuStatus fmu_get_##name(ModelInstance *m, const unsigned vr[], size_t nvr, CType values[]) {       \
        GET_VALUES(count, m->data.storage);                                                             \
    }                                                                                                   \
    FmuStatus fmu_set_##name(ModelInstance *m, const unsigned vr[], size_t nvr, const CType values[]) { \
        SET_NUMBERS(type, m->data.storage, AS_IS);                                                      \
    }
FMU_FMI3_NUMBERS(NUMBER_ACCESS)

FmuStatus fmu_get_binaries(ModelInstance *m, const unsigned vr[], size_t nvr, size_t sizes[],
                           const unsigned char *values[]) {
    FmuStatus status = check_get(m, vr, nvr, sizes ? (const void *)values : NULL, NUM_BINARY);
    if (status != FMU_OK) return status;
    for (size_t k = 0; k < nvr; k++) {
        values[k] = m->bin[vr[k]].data;
        sizes[k] = m->bin[vr[k]].size;
    }
    return FMU_OK;
}

FmuStatus fmu_set_binaries(ModelInstance *m, const unsigned vr[], size_t nvr, const size_t sizes[],
                           const unsigned char *const values[]) {
    if (check_set_array(m, &BINARY_TYPE, vr, nvr, sizes ? (const void *)values : NULL) != FMU_OK) return FMU_ERROR;
    for (size_t k = 0; k < nvr; k++) {
        if (!values[k] && sizes[k] > 0) {
            fmu_error(m, "%s: %s set to NULL with %zu bytes", fmu_function(m), BINARY_VARIABLES[vr[k]].name, sizes[k]);
            return FMU_ERROR;
        }
    }
    for (size_t k = 0; k < nvr; k++) {
        const FmuBytes value = {(unsigned char *)values[k], sizes[k]};
        if (!copy_binary(m, &m->bin[vr[k]], &value)) return fmu_out_of_memory(m);
        mark_changed(m, &BINARY_VARIABLES[vr[k]]);
    }
    return FMU_OK;
}

/* ------------------------------------------------------------------------------------- snapshots */

/* The tag marks a snapshot made by this binary: a state handed to another FMU (a master mixing up
 * its handles) or a pointer that never was a state is refused with a log line instead of being
 * copied from; the address differs per binary, so another FMU's states never pass. */
static const char snapshot_tag[] = "MRobot FMU state " INSTANTIATION_TOKEN;

typedef struct {
    const char *tag;
    InstanceData data;
    char *s[ARRAY_LEN(NUM_STRING)];
    FmuBytes bin[ARRAY_LEN(NUM_BINARY)];
} Snapshot;

/* The states only an instance of the other interface can be in. */
static unsigned foreign_states(const ModelInstance *m) {
    return m->type == FMU_MODEL_EXCHANGE ? CO_SIMULATION_STATES : MODEL_EXCHANGE_STATES;
}

static const Snapshot *as_snapshot(ModelInstance *m, const void *state) {
    const Snapshot *snap = state;
    if (!snap) fmu_error(m, "%s: NULL FMU state", fmu_function(m));
    else if (snap->tag != snapshot_tag)
        fmu_error(m, "%s: not an FMU state of this FMU (%s)", fmu_function(m), MODEL_NAME);
    else return snap;
    return NULL;
}

static void free_snapshot(const ModelInstance *m, Snapshot *snap) {
    for (size_t k = 0; k < n_strings; k++) fmu_free(m, snap->s[k]);
    for (size_t k = 0; k < n_binaries; k++) fmu_free(m, snap->bin[k].data);
    fmu_free(m, snap);
}

/* Copies of the Binaries `from` into `to` (each freed there first); 0 when memory runs out, with
 * the copies made so far in place. */
static int copy_binaries(const ModelInstance *m, FmuBytes to[], const FmuBytes from[]) {
    for (size_t k = 0; k < n_binaries; k++)
        if (!copy_binary(m, &to[k], &from[k])) return 0;
    return 1;
}

FmuStatus fmu_get_snapshot(ModelInstance *m, void **state) {
    Snapshot *snap;
    int fresh;
    if (!state) {
        fmu_error(m, "%s: NULL state pointer", fmu_function(m));
        return FMU_ERROR;
    }
    /* a non-NULL *state is a state of ours to overwrite (FMI 2.0, 2.1.8) */
    if (*state && !as_snapshot(m, *state)) return FMU_ERROR;
    fresh = *state == NULL;
    snap = fresh ? fmu_calloc(m, 1, sizeof *snap) : (Snapshot *)*state;
    if (!snap) return fmu_out_of_memory(m);
    snap->tag = snapshot_tag;
    for (size_t k = 0; k < n_strings; k++) {
        char *copy = copy_string(m, m->s[k]);
        if (!copy) {
            if (fresh) free_snapshot(m, snap); /* nothing leaks, and a reused state stays whole */
            return fmu_out_of_memory(m);
        }
        fmu_free(m, snap->s[k]);
        snap->s[k] = copy;
    }
    if (!copy_binaries(m, snap->bin, m->bin)) {
        if (fresh) free_snapshot(m, snap);
        return fmu_out_of_memory(m);
    }
    snap->data = m->data;
    *state = snap;
    return FMU_OK;
}

FmuStatus fmu_set_snapshot(ModelInstance *m, void *state) {
    const Snapshot *snap;
    char *copies[ARRAY_LEN(NUM_STRING)] = {0};
    FmuBytes binaries[ARRAY_LEN(NUM_BINARY)] = {{0}};
    if (!(snap = as_snapshot(m, state))) return FMU_ERROR;
    if (snap->data.state & foreign_states(m)) {
        fmu_error(m, "%s: a state in %s is one of an instance of the other interface", fmu_function(m),
                  fmu_state_name(snap->data.state));
        return FMU_ERROR;
    }
    for (size_t k = 0; k < n_strings; k++) {
        copies[k] = copy_string(m, snap->s[k]);
        if (!copies[k]) {
            for (size_t j = 0; j < k; j++) fmu_free(m, copies[j]);
            return fmu_out_of_memory(m);
        }
    }
    if (!copy_binaries(m, binaries, snap->bin)) {
        for (size_t k = 0; k < n_strings; k++) fmu_free(m, copies[k]);
        for (size_t k = 0; k < n_binaries; k++) fmu_free(m, binaries[k].data);
        return fmu_out_of_memory(m);
    }
    m->data = snap->data;
    for (size_t k = 0; k < n_strings; k++) {
        fmu_free(m, m->s[k]);
        m->s[k] = copies[k];
    }
    for (size_t k = 0; k < n_binaries; k++) {
        fmu_free(m, m->bin[k].data);
        m->bin[k] = binaries[k];
    }
    return FMU_OK;
}

FmuStatus fmu_free_snapshot(ModelInstance *m, void **state) {
    if (!state || !*state) return FMU_OK; /* a NULL state is ignored */
    if (!as_snapshot(m, *state)) return FMU_ERROR;
    free_snapshot(m, (Snapshot *)*state);
    *state = NULL;
    return FMU_OK;
}

/* Serialized layout: token, size of InstanceData, InstanceData, each string with its length, each
 * Binary with its length, and a 64-bit FNV-1a checksum of all that. The checksum makes a corrupted or foreign buffer (a flipped
 * bit, a file of the wrong FMU, garbage) an error instead of a state with nonsense values. */
static uint64_t fnv1a(uint64_t hash, const void *data, size_t n) {
    const unsigned char *p = data;
    for (size_t k = 0; k < n; k++) hash = (hash ^ p[k]) * 1099511628211ull;
    return hash;
}
#define FNV_OFFSET 14695981039346656037ull

static size_t serialized_size(const Snapshot *snap) {
    size_t n = sizeof INSTANTIATION_TOKEN + sizeof(uint64_t) + sizeof(InstanceData) + sizeof(uint64_t);
    for (size_t k = 0; k < n_strings; k++) n += sizeof(uint64_t) + strlen(snap->s[k]);
    for (size_t k = 0; k < n_binaries; k++) n += sizeof(uint64_t) + snap->bin[k].size;
    return n;
}

/* One string or Binary: its length, then its bytes; returns the end. */
static char *write_chunk(char *p, const void *bytes, size_t n) {
    uint64_t len = n;
    memcpy(p, &len, sizeof len), p += sizeof len;
    if (n > 0) memcpy(p, bytes, n);
    return p + n;
}

FmuStatus fmu_serialized_size(ModelInstance *m, void *state, size_t *size) {
    const Snapshot *snap;
    if (!(snap = as_snapshot(m, state))) return FMU_ERROR;
    if (!size) {
        fmu_error(m, "%s: NULL size pointer", fmu_function(m));
        return FMU_ERROR;
    }
    *size = serialized_size(snap);
    return FMU_OK;
}

FmuStatus fmu_serialize(ModelInstance *m, void *state, char bytes[], size_t size) {
    const Snapshot *snap;
    uint64_t n = sizeof(InstanceData), sum;
    char *p = bytes;
    if (!(snap = as_snapshot(m, state))) return FMU_ERROR;
    if (!bytes || size < serialized_size(snap)) {
        fmu_error(m, "%s: NULL buffer, or %zu bytes where %zu are needed", fmu_function(m), size,
                  serialized_size(snap));
        return FMU_ERROR;
    }
    memcpy(p, INSTANTIATION_TOKEN, sizeof INSTANTIATION_TOKEN), p += sizeof INSTANTIATION_TOKEN;
    memcpy(p, &n, sizeof n), p += sizeof n;
    memcpy(p, &snap->data, sizeof snap->data), p += sizeof snap->data;
    for (size_t k = 0; k < n_strings; k++) p = write_chunk(p, snap->s[k], strlen(snap->s[k]));
    for (size_t k = 0; k < n_binaries; k++) p = write_chunk(p, snap->bin[k].data, snap->bin[k].size);
    sum = fnv1a(FNV_OFFSET, bytes, (size_t)(p - bytes));
    memcpy(p, &sum, sizeof sum);
    return FMU_OK;
}

/* The checksum says the bytes are what this FMU wrote; the state machine value is checked too,
 * since an instance in no valid state could not even be reset. */
static int plausible(const InstanceData *data) {
    return state_bit(data->state) >= 0 && isfinite(data->time) &&
           (data->parameters_dirty == 0 || data->parameters_dirty == 1) &&
           (data->outputs_dirty == 0 || data->outputs_dirty == 1) &&
           (data->terminate_requested == 0 || data->terminate_requested == 1);
}

/* A copy (NUL-terminated) of the string or Binary at *p, its length in *n; NULL if the bytes end
 * early or memory runs out. */
static void *read_chunk(const ModelInstance *m, const char **p, const char *end, size_t *n) {
    uint64_t len;
    void *bytes;
    if ((size_t)(end - *p) < sizeof len) return NULL;
    memcpy(&len, *p, sizeof len), *p += sizeof len;
    if ((uint64_t)(end - *p) < len) return NULL;
    bytes = copy_bytes(m, *p, (size_t)len), *p += len;
    *n = (size_t)len;
    return bytes;
}

/* Reads the strings and Binaries after InstanceData into snap; 0 if the bytes end early. */
static int read_strings(const ModelInstance *m, Snapshot *snap, const char **p, const char *end) {
    size_t n;
    for (size_t k = 0; k < n_strings; k++)
        if (!(snap->s[k] = read_chunk(m, p, end, &n))) return 0;
    for (size_t k = 0; k < n_binaries; k++)
        if (!(snap->bin[k].data = read_chunk(m, p, end, &snap->bin[k].size))) return 0;
    return 1;
}

FmuStatus fmu_deserialize(ModelInstance *m, const char bytes[], size_t size, void **state) {
    const char *p = bytes, *end = bytes + size;
    uint64_t n, sum;
    Snapshot *snap;
    if (!state || (*state && !as_snapshot(m, *state))) {
        if (!state) fmu_error(m, "%s: NULL state pointer", fmu_function(m));
        return FMU_ERROR;
    }
    if (!bytes || size < sizeof INSTANTIATION_TOKEN + sizeof n + sizeof(InstanceData) + sizeof sum ||
        memcmp(p, INSTANTIATION_TOKEN, sizeof INSTANTIATION_TOKEN) != 0) {
        fmu_error(m, "%s: the %zu bytes are not a state of this FMU build", fmu_function(m), size);
        return FMU_ERROR;
    }
    p += sizeof INSTANTIATION_TOKEN;
    memcpy(&n, p, sizeof n), p += sizeof n;
    if (n != sizeof(InstanceData)) {
        fmu_error(m, "%s: state size %llu does not match %zu", fmu_function(m), (unsigned long long)n,
                  sizeof(InstanceData));
        return FMU_ERROR;
    }
    snap = fmu_calloc(m, 1, sizeof *snap);
    if (!snap) return fmu_out_of_memory(m);
    snap->tag = snapshot_tag;
    memcpy(&snap->data, p, sizeof snap->data), p += sizeof snap->data;
    if (!read_strings(m, snap, &p, end) || (size_t)(end - p) != sizeof sum) goto refused;
    memcpy(&sum, p, sizeof sum);
    if (sum != fnv1a(FNV_OFFSET, bytes, (size_t)(p - bytes)) || !plausible(&snap->data)) goto refused;
    if (*state) fmu_free_snapshot(m, state);
    *state = snap;
    return FMU_OK;
refused:
    fmu_error(m, "%s: %zu bytes that are truncated, corrupted or not written by this FMU", fmu_function(m), size);
    free_snapshot(m, snap);
    return FMU_ERROR;
}

/* ------------------------------------------------------------------------------- the transaction */

/* The model's advance of one transaction: a step of h from t (clock < 0), or the partition of clock
 * `clock` at t. */
typedef struct {
    int clock;
    double t, h;
} Advance;

static double end_time(const Advance *a) { return a->clock < 0 ? a->t + a->h : a->t; }

void fmu_request_termination(ModelInstance *m, double time, const char *why) {
    m->data.terminate_requested = 1;
    m->data.termination_time = time;
    fmu_event(m, "%s: the model ends the simulation at t = %.17g s: %s", fmu_function(m), time, why ? why : "");
}

FmuStatus fmu_discard_step(ModelInstance *m, double t, double h, const char *why) {
    m->step_discarded = 1;
    fmu_log(m, FMU_DISCARD, LOG_ERROR, "%s: the step of %.17g s from t = %.17g s is discarded: %s", fmu_function(m), h,
            t, why ? why : "");
    return FMU_DISCARD;
}

void fmu_return_at_event(ModelInstance *m, double time) {
    m->data.event_pending = 1;
    m->data.event_time = time;
    fmu_event(m, "%s: the step ends at t = %.17g s, at an event for the importer's Event Mode", fmu_function(m), time);
}

void fmu_intermediate_update(const ModelInstance *m, double time) {
    if (m->cb.intermediate_update) m->cb.intermediate_update(&m->cb, time);
}

/* A step the model ended (fmu_request_termination) or stopped at an event (fmu_return_at_event)
 * ends within it: t <= time <= t + h. */
static int ends_within(const ModelInstance *m, const Advance *a, int ends, double time, const char *what) {
    if (!ends || (time >= a->t && time <= end_time(a))) return 1;
    fmu_error(m, "%s: the model %s at t = %.17g s, outside the step from %.17g s to %.17g s", fmu_function(m), what,
              time, a->t, end_time(a));
    return 0;
}

static int termination_within(const ModelInstance *m, const Advance *a) {
    return ends_within(m, a, m->data.terminate_requested, m->data.termination_time, "asked to end the simulation") &&
           ends_within(m, a, m->data.event_pending, m->data.event_time, "stopped at an event");
}

/* Where a successful transaction leaves the time: the end of the step, or where the model ended it. */
static double time_reached(const ModelInstance *m, const Advance *a) {
    if (m->data.terminate_requested) return m->data.termination_time;
    return m->data.event_pending ? m->data.event_time : end_time(a);
}

/* The bytes of m->data a step's rollback point holds: all of them, but a model's plan (MODEL_HAS_PLAN,
 * last in InstanceData), which only model_apply_parameters and model_initialize write, unless the
 * step applies changed parameters first. The supervisor's plan is 45 kB against a few hundred bytes
 * of the rest: copied every step it cost more than the step itself, and it pushed the other
 * instances' data out of the cache. */
static size_t rollback_size(const ModelInstance *m) {
#ifdef MODEL_HAS_PLAN
    if (!m->data.parameters_dirty) return offsetof(InstanceData, plan);
#endif
    (void)m;
    return sizeof(InstanceData);
}

/* A tunable parameter set since is applied first (one the model refuses is a refused value); then
 * the model advances. A success (FMU_OK, or FMU_WARNING: done, with a log line) moves the time and
 * the outputs are those it computed; anything else leaves no trace: the values are those of the
 * rollback point, and the instance enters the error state unless the model refused (FMU_DISCARD)
 * before changing anything. */
static FmuStatus transaction(ModelInstance *m, const Advance *a) {
    const size_t saved = rollback_size(m);
    FmuStatus status;
    memcpy(&m->before_step, &m->data, saved);
    if (apply_parameters_if_dirty(m) != FMU_OK) {
        memcpy(&m->data, &m->before_step, saved);
        return FMU_ERROR;
    }
    status =
        a->clock < 0 ? model_step(m, a->t, a->h) : model_activate_partition(m, a->clock, a->t, m->data.outputs_dirty);
    if (status == FMU_OK || status == FMU_WARNING) {
        m->data.time = time_reached(m, a);
        m->data.outputs_dirty = 0; /* computed with the inputs held over the step (the partition's inputs) */
        if (termination_within(m, a) && check_outputs_finite(m) == FMU_OK) return status;
        status = FMU_ERROR;
    }
    memcpy(&m->data, &m->before_step, saved);
    if (status == FMU_DISCARD && m->step_discarded) { /* nothing changed: a shorter step may follow */
        m->step_discarded = 0;
        return FMU_DISCARD;
    }
    if (status != FMU_DISCARD) m->data.state = STATE_ERROR;
    return FMU_ERROR;
}

/* A step that cannot advance time, or whose end is not a finite number, is a bad step size. */
static int check_step_arguments(ModelInstance *m, double t, double h) {
    if (!isfinite(t) || !isfinite(h) || !(h > 0.0) || !isfinite(t + h) || !(t + h > t)) {
        fmu_error(m,
                  "%s: currentCommunicationPoint = %.17g s, communicationStepSize = %.17g s: the "
                  "step must be finite and positive, and t + h a finite time later than t",
                  fmu_function(m), t, h);
        return 0;
    }
    if (fabs(t - m->data.time) > 1e-6 * h + 1e-12 * (1.0 + fabs(t))) {
        fmu_error(m, "%s: currentCommunicationPoint = %.17g s but the FMU is at t = %.17g s", fmu_function(m), t,
                  m->data.time);
        return 0;
    }
    return 1;
}

FmuStatus fmu_do_step(ModelInstance *m, double t, double h) {
    const Advance step = {-1, t, h};
    if (m->data.terminate_requested) {
        fmu_error(m, "%s: the model ended the simulation at t = %.17g s; no step follows (terminate the instance)",
                  fmu_function(m), m->data.time);
        return FMU_ERROR;
    }
    if (!check_step_arguments(m, t, h)) return FMU_ERROR;
    m->data.event_pending = 0; /* an event the importer left unhandled is the model's at the step's start */
    return transaction(m, &step);
}

FmuStatus fmu_activate_partition(ModelInstance *m, int clock, double t) {
    const Advance activation = {clock, t, 0.0};
    FmuStatus status;
    if (!isfinite(t)) {
        fmu_error(m, "%s: activationTime = %g s is not finite", fmu_function(m), t);
        return FMU_ERROR;
    }
    /* The partitions are short and exchange their outputs through the one instance, so a scheduler
     * may preempt between activations, never inside one. */
    if (m->cb.lock_preemption) m->cb.lock_preemption();
    status = transaction(m, &activation);
    if (m->cb.unlock_preemption) m->cb.unlock_preemption();
    return status;
}

/* --------------------------------------------------------------------------------- model exchange */

/* A state-vector argument: an instance of Model Exchange, an array unless it is empty, and the
 * length the model description declares (the number of event indicators or of states). */
int fmu_check_vector(const ModelInstance *m, const void *array, size_t n, size_t expected) {
    if (!fmu_of_interface(m, FMU_MODEL_EXCHANGE)) return 0;
    if (n != expected || (n > 0 && !array)) {
        fmu_error(m, "%s: %zu values%s where the FMU has %zu", fmu_function(m), n,
                  n > 0 && !array ? " in a NULL array" : "", expected);
        return 0;
    }
    return 1;
}

FmuStatus fmu_set_time(ModelInstance *m, double time) {
    if (!isfinite(time)) {
        fmu_error(m, "%s: time = %g s is not finite", fmu_function(m), time);
        return FMU_ERROR;
    }
    m->data.time = time;
    m->data.outputs_dirty = 1;
    return FMU_OK;
}

FmuStatus fmu_set_continuous_states(ModelInstance *m, const double x[], size_t nx) {
    if (!fmu_check_vector(m, x, nx, n_states)) return FMU_ERROR;
    for (size_t k = 0; k < nx; k++) {
        if (!isfinite(x[k])) {
            fmu_error(m, "%s: state %zu (whose derivative is %s) = %g is not finite; refused", fmu_function(m), k,
                      fmu_real_name(DERIVATIVE_VRS[k]), x[k]);
            return FMU_ERROR;
        }
    }
    model_set_states(m, x);
    m->data.outputs_dirty = 1;
    return FMU_OK;
}

FmuStatus fmu_get_continuous_states(ModelInstance *m, double x[], size_t nx) {
    FmuStatus status;
    if (!fmu_check_vector(m, x, nx, n_states)) return FMU_ERROR;
    /* in initialization mode the states follow the start values set so far */
    status = update_initial_outputs(m);
    if (status == FMU_OK) model_get_states(m, x);
    return status;
}

/* Reals of the model read as a vector (the derivatives der(...), the event indicators): in every
 * state as a get of those Reals would read them, after the same update of the outputs. */
static FmuStatus get_real_vector(ModelInstance *m, const unsigned vrs[], double values[], size_t n, size_t expected) {
    FmuStatus status;
    if (!fmu_check_vector(m, values, n, expected)) return FMU_ERROR;
    status = update_outputs(m);
    for (size_t k = 0; status == FMU_OK && k < n; k++) values[k] = m->data.r[vrs[k]];
    return status;
}

FmuStatus fmu_get_derivatives(ModelInstance *m, double derivatives[], size_t nx) {
    return get_real_vector(m, DERIVATIVE_VRS, derivatives, nx, n_states);
}

/* Angles in rad and rates in rad/s of order one: the importer's absolute tolerance as it is. */
FmuStatus fmu_get_nominals(ModelInstance *m, double nominals[], size_t nx) {
    if (!fmu_check_vector(m, nominals, nx, n_states)) return FMU_ERROR;
    for (size_t k = 0; k < nx; k++) nominals[k] = 1.0;
    return FMU_OK;
}

FmuStatus fmu_get_event_indicators(ModelInstance *m, double indicators[], size_t ni) {
    return get_real_vector(m, EVENT_INDICATOR_VRS, indicators, ni, n_event_indicators);
}

FmuStatus fmu_completed_integrator_step(ModelInstance *m, int *enter_event_mode) {
    FmuStatus status = evaluate_if_dirty(m); /* the model sees the values at the step's end */
    *enter_event_mode = 0;
#ifdef MODEL_HAS_STEP_EVENTS
    if (status == FMU_OK) *enter_event_mode = model_completed_integrator_step(m) != 0;
#endif
    return status;
}

FmuStatus fmu_update_discrete_states(ModelInstance *m, FmuEventUpdate *update) {
    FmuStatus status;
    memset(update, 0, sizeof *update);
    if (!model_has_events) return FMU_OK;
    if (m->type == FMU_CO_SIMULATION) { /* the step computed the values at the event; the update, the outputs */
        m->data.event_pending = 0;
        status = model_update_discrete_states(m, update);
        update->states_changed = 0; /* no continuous states in the importer's hands */
    } else {
        status = evaluate_if_dirty(m); /* the model sees the values at the event */
        if (status == FMU_OK) status = model_update_discrete_states(m, update);
        m->data.outputs_dirty = 1; /* the outputs follow the new discrete (and continuous) states */
    }
    if (status == FMU_OK && update->next_event_time_defined && !isfinite(update->next_event_time)) {
        fmu_error(m, "%s: the model announced a next event time %g s", fmu_function(m), update->next_event_time);
        status = FMU_ERROR;
    }
    return status;
}

FmuStatus fmu_enter_event_mode(ModelInstance *m) {
    m->data.state = STATE_EVENT_MODE;
    return FMU_OK;
}

FmuStatus fmu_enter_continuous_time_mode(ModelInstance *m) {
    m->data.state = STATE_CONTINUOUS_TIME_MODE;
    return FMU_OK;
}

FmuStatus fmu_enter_step_mode(ModelInstance *m) {
    m->data.state = STATE_STEP_COMPLETE;
    return FMU_OK;
}
