/* Every FMI 3.0 entry point, Co-Simulation, Model Exchange and Scheduled Execution, once, for all
 * MRobot FMUs: a thin translation over the version-neutral core (fmu_core.h), the same core as the
 * FMI 2.0 layer's, so value checks, the step transaction with its rollback, FMU states and their
 * serialization, the continuous states and their derivatives, and logging are the FMI 2.0 FMU's, and
 * both FMUs compute bit for bit the same numbers. Each entry point checks its row of the FMI 3.0
 * state table (fmi3_states.h), translates its arguments and calls the core; the core's log lines
 * name the fmi3 function that was called. The clocks of Scheduled Execution are in fmi3_scheduled.c.
 *
 * What FMI 3.0 changes and is translated here:
 *  - arrays: a variable declared with `size` in variables.toml is one FMI 3.0 variable with one
 *    value reference; the core keeps one value reference per element. fmi3_variable_table.inc
 *    (generated) maps each FMI 3.0 value reference to its type and element range.
 *  - value references are unique over all types; a call naming one of another type is refused.
 *  - fmi3Boolean is a C bool, the core keeps an int per Boolean.
 *  - the log callback has another signature.
 *  - FMI 3.0's own types (Float32, Int8 .. UInt64, Binary; an Enumeration is got and set as an
 *    Int64) forward to the core's arrays of them; an array sized by a structural parameter has as
 *    many elements as the parameter says now (Configuration Mode sets it).
 * What a build offers is capabilities.h, generated from fmugen's capabilities.py: a function of a capability these FMUs do not have (event
 * mode in Co-Simulation, clocks outside Scheduled Execution, Co-Simulation in it, intermediate
 * update, directional derivatives, configuration mode without structural parameters) returns
 * fmi3Error with a log line naming the function and the capability's flag in modelDescription.xml; a
 * value type without variables takes an empty call and refuses any value reference.
 */
#include <stdbool.h>
#include <string.h>

#include "fmi3_layer.h"

/* The core's status numbers are FMI 3.0's, so they convert by a cast. */
typedef char status_numbers_are_fmi3s[(FMU_OK == (int)fmi3OK && FMU_WARNING == (int)fmi3Warning &&
                                       FMU_DISCARD == (int)fmi3Discard && FMU_ERROR == (int)fmi3Error &&
                                       FMU_FATAL == (int)fmi3Fatal)
                                          ? 1
                                          : -1];

/* FMI 2.0's four kinds first, then FMI 3.0's own types (an Enumeration is got and set as an Int64) */
typedef enum {
    FMI3_NO_TYPE,
    FMI3_FLOAT64,
    FMI3_INT32,
    FMI3_BOOLEAN,
    FMI3_STRING,
    FMI3_FLOAT32,
    FMI3_INT8,
    FMI3_UINT8,
    FMI3_INT16,
    FMI3_UINT16,
    FMI3_UINT32,
    FMI3_INT64,
    FMI3_UINT64,
    FMI3_BINARY,
    FMI3_ENUMERATION
} Fmi3Type;

/* One FMI 3.0 variable: its type and the value references of its elements in the core. */
typedef struct {
    Fmi3Type type;
    unsigned first;
    size_t count;
} Fmi3Variable;

/* An array sized by a structural parameter: the FMI 3.0 variable, the core's UInt64 of its parameter
 * and the product of its other dimensions (fmi3_variable_table.inc; Fmi3Variable.count is the most
 * elements it has room for). */
typedef struct {
    unsigned vr;
    unsigned parameter;
    size_t factor;
} Fmi3StructuralArray;

#include "fmi3_variable_table.inc"

/* The number of elements of the FMI 3.0 variable `vr` (known, not time) now. */
static size_t element_count(const ModelInstance *m, fmi3ValueReference vr) {
#ifdef FMU_STRUCTURAL_PARAMETERS
    for (size_t k = 0; k < NUM_FMI3_STRUCTURAL_ARRAYS; k++)
        if (FMI3_STRUCTURAL_ARRAYS[k].vr == vr)
            return (size_t)m->data.u64[FMI3_STRUCTURAL_ARRAYS[k].parameter] * FMI3_STRUCTURAL_ARRAYS[k].factor;
#else
    (void)m;
#endif
    return FMI3_VARIABLES[vr].count;
}

static const char *const FMI3_TYPE_NAMES[] = {"?",       "Float64", "Int32",  "Boolean", "String",
                                              "Float32", "Int8",    "UInt8",  "Int16",   "UInt16",
                                              "UInt32",  "Int64",   "UInt64", "Binary",  "Enumeration"};

/* The independent variable `time`: the core keeps it in m->data.time, not among its Reals. */
enum { TIME_VR = 0 };

/* ------------------------------------------------------------------------------ logging, states */

/* The core's logger: the importer's FMI 3.0 one. */
static void log_to_importer(const FmuCallbacks *cb, const char *instance_name, FmuStatus status, const char *category,
                            const char *message) {
    const fmi3LogMessageCallback log_message = (fmi3LogMessageCallback)cb->importer_logger;
    (void)instance_name;
    log_message(cb->environment, (fmi3Status)status, category, message);
}

/* by state bit, as the core numbers them */
static const char *const FMI3_STATE_NAMES[NUM_FMU_STATES] = {
    "Instantiated", "Initialization Mode",  FMI3_STEP_MODE_NAME,  "Terminated",          "an error state",
    "Event Mode",   "Continuous-Time Mode", "Configuration Mode", "Reconfiguration Mode"};

static const char *fmi3_reference(const ModelInstance *m) {
    return m->type == FMU_MODEL_EXCHANGE ? "FMI 3.0, sections 2.3 and 3.2.1" : FMI3_STATE_MACHINE_NAME;
}

const FmuStateMachine FMI3_STATE_MACHINE = {"", FMI3_STATE_NAMES, fmi3_reference};

/* ------------------------------------------------------------------------- instantiation, modes */

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[]) {
    BEGIN_FMI3_FUNCTION(fmi3SetDebugLogging);
    return (fmi3Status)fmu_set_debug_logging(m, loggingOn, nCategories, categories);
}

/* The core's callbacks for an importer's FMI 3.0 logger (memory: calloc and free). */
static FmuCallbacks callbacks_of(fmi3InstanceEnvironment environment, fmi3LogMessageCallback log_message) {
    FmuCallbacks cb;
    memset(&cb, 0, sizeof cb);
    cb.log = log_message ? log_to_importer : NULL;
    cb.importer_logger = (void (*)(void))log_message;
    cb.environment = environment;
    return cb;
}

/* The importer's intermediate update callback at an event inside a step: no intermediate variables
 * to set or get (none has intermediateUpdate = true), no early return offered there
 * (canReturnEarlyAfterIntermediateUpdate is false: a step returns early at an event only). */
static void intermediate_update_to_importer(const FmuCallbacks *cb, double time) {
    const fmi3IntermediateUpdateCallback update = (fmi3IntermediateUpdateCallback)cb->importer_intermediate_update;
    fmi3Boolean early_return_requested = false;
    fmi3Float64 early_return_time = time;
    update(cb->environment, time, false, false, false, false, &early_return_requested, &early_return_time);
}

/* `function` refused before there is an instance when the build does not offer it. */
#define REFUSE_INSTANTIATION_UNLESS_OFFERED(function, cb) \
    if (!FMU_OFFERS_##function) return fmu_refuse_instantiation(&cb, #function, FMU_REFUSAL_##function)

fmi3Instance fmi3InstantiateCoSimulation(fmi3String instanceName, fmi3String instantiationToken,
                                         fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                         fmi3Boolean eventModeUsed, fmi3Boolean earlyReturnAllowed,
                                         const fmi3ValueReference requiredIntermediateVariables[],
                                         size_t nRequiredIntermediateVariables,
                                         fmi3InstanceEnvironment instanceEnvironment, fmi3LogMessageCallback logMessage,
                                         fmi3IntermediateUpdateCallback intermediateUpdate) {
    FmuCallbacks cb = callbacks_of(instanceEnvironment, logMessage);
    const char *const function = "fmi3InstantiateCoSimulation";
    ModelInstance *m;
    (void)visible, (void)requiredIntermediateVariables;
    REFUSE_INSTANTIATION_UNLESS_OFFERED(fmi3InstantiateCoSimulation, cb);
    if (eventModeUsed && !FMU_OFFERS_fmi3InstantiateCoSimulation_eventModeUsed)
        return fmu_refuse_instantiation(&cb, function, FMU_REFUSAL_fmi3InstantiateCoSimulation_eventModeUsed);
    if (nRequiredIntermediateVariables > 0 && !FMU_OFFERS_fmi3InstantiateCoSimulation_requiredIntermediateVariables)
        return fmu_refuse_instantiation(&cb, function,
                                        FMU_REFUSAL_fmi3InstantiateCoSimulation_requiredIntermediateVariables);
    if (intermediateUpdate && FMU_OFFERS_fmi3EnterStepMode) { /* providesIntermediateUpdate: with event mode */
        cb.importer_intermediate_update = (void (*)(void))intermediateUpdate;
        cb.intermediate_update = intermediate_update_to_importer;
    }
    m = fmu_instantiate(function, &cb, FMU_CO_SIMULATION, instanceName, instantiationToken, resourcePath, loggingOn);
    if (m) {
        m->event_mode_used = eventModeUsed != 0;
        m->returns_at_events = eventModeUsed && earlyReturnAllowed;
    }
    return m;
}

fmi3Instance fmi3InstantiateScheduledExecution(fmi3String instanceName, fmi3String instantiationToken,
                                               fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                               fmi3InstanceEnvironment instanceEnvironment,
                                               fmi3LogMessageCallback logMessage, fmi3ClockUpdateCallback clockUpdate,
                                               fmi3LockPreemptionCallback lockPreemption,
                                               fmi3UnlockPreemptionCallback unlockPreemption) {
    FmuCallbacks cb = callbacks_of(instanceEnvironment, logMessage);
    (void)visible, (void)clockUpdate; /* no output or countdown clocks: the FMU never calls it */
    REFUSE_INSTANTIATION_UNLESS_OFFERED(fmi3InstantiateScheduledExecution, cb);
    cb.lock_preemption = lockPreemption;
    cb.unlock_preemption = unlockPreemption;
    return fmu_instantiate("fmi3InstantiateScheduledExecution", &cb, FMU_CO_SIMULATION, instanceName,
                           instantiationToken, resourcePath, loggingOn);
}

void fmi3FreeInstance(fmi3Instance instance) { fmu_free_instance(instance); }

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined, fmi3Float64 tolerance,
                                       fmi3Float64 startTime, fmi3Boolean stopTimeDefined, fmi3Float64 stopTime) {
    BEGIN_FMI3_FUNCTION(fmi3EnterInitializationMode);
    FmuStatus status = fmu_setup_experiment(m, startTime, stopTimeDefined, stopTime);
    (void)toleranceDefined, (void)tolerance;
    if (status != FMU_OK) return (fmi3Status)status;
    status = fmu_enter_initialization(m);
    if (status <= FMU_WARNING) fmi3_start_clocks(m); /* the intervals the importer may ask for there */
    return (fmi3Status)status;
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance) {
    BEGIN_FMI3_FUNCTION(fmi3ExitInitializationMode);
    if (!fmi3_clock_periods_are_intervals(m)) return fmi3Error;
    fmi3_start_clocks(m);
    return (fmi3Status)fmu_exit_initialization(m);
}

fmi3Status fmi3Terminate(fmi3Instance instance) {
    BEGIN_FMI3_FUNCTION(fmi3Terminate);
    return (fmi3Status)fmu_terminate(m);
}

fmi3Status fmi3Reset(fmi3Instance instance) {
    BEGIN_FMI3_FUNCTION(fmi3Reset);
    return (fmi3Status)fmu_reset(m);
}

/* Configuration Mode, for a model with structural parameters (refused in every state otherwise). */
fmi3Status fmi3EnterConfigurationMode(fmi3Instance instance) {
    REFUSE_UNLESS_OFFERED(fmi3EnterConfigurationMode);
    BEGIN_FMI3_FUNCTION(fmi3EnterConfigurationMode);
    return (fmi3Status)fmu_enter_configuration(m);
}

fmi3Status fmi3ExitConfigurationMode(fmi3Instance instance) {
    REFUSE_UNLESS_OFFERED(fmi3ExitConfigurationMode);
    BEGIN_FMI3_FUNCTION(fmi3ExitConfigurationMode);
    return (fmi3Status)fmu_exit_configuration(m);
}

/* ----------------------------------------------------------------------------------- get and set */

/* The arrays a get or set works on (its element value references, a Boolean copy) have up to
 * SMALL_ARRAY elements in the co-simulation loop's calls: those live on the caller's stack, so a get
 * or set allocates nothing. A longer one comes from the heap. */
enum { SMALL_ARRAY = 64 };

/* `stack` (SMALL_ARRAY elements) when `count` elements fit there, else `count` zeroed elements of
 * `size` bytes from the heap; NULL with a log line naming the call when memory runs out. */
static void *working_array(const ModelInstance *m, void *stack, size_t count, size_t size) {
    void *heap;
    if (count <= SMALL_ARRAY) return stack;
    heap = fmu_calloc(m, count, size);
    if (!heap) fmu_out_of_memory(m);
    return heap;
}

static void free_working_array(const ModelInstance *m, void *array, const void *stack) {
    if (array != stack) fmu_free(m, array);
}

/* Is the FMI 3.0 variable `vr` one fmi3Get/Set of `type` takes: of that type, or an Enumeration for Int64? */
static int of_type(fmi3ValueReference vr, Fmi3Type type) {
    if (vr >= NUM_FMI3_VARIABLES) return 0;
    return FMI3_VARIABLES[vr].type == type || (type == FMI3_INT64 && FMI3_VARIABLES[vr].type == FMI3_ENUMERATION);
}

/* One copy shared by every fmi3Get/Set rather than one inlined into each: the loop calls four or
 * five of them per step, and one copy of the translation stays in the instruction cache. */
#if defined(__GNUC__)
#define SHARED_BY_EVERY_CALL static __attribute__((noinline, hot))
#else
#define SHARED_BY_EVERY_CALL static
#endif

/* The co-simulation loop's case of element_references, in one pass: every value reference one of
 * a variable of `type` with an FMI3_ELEMENTS word (not time, not sized by a structural parameter),
 * nValues <= SMALL_ARRAY elements in all, which go into `stack`: one look-up per variable. NULL,
 * with nothing logged, for anything else: the caller then takes the general path, which handles
 * time and Enumerations, finds the fault and names it, or takes the heap. */
SHARED_BY_EVERY_CALL unsigned *elements_in_one_pass(Fmi3Type type, const fmi3ValueReference vr[], size_t nvr,
                                                    size_t nValues, unsigned stack[SMALL_ARRAY]) {
    const unsigned type_shift = FMI3_ELEMENT_BITS + FMI3_COUNT_BITS;
    const unsigned count_mask = (1u << FMI3_COUNT_BITS) - 1u, first_mask = (1u << FMI3_ELEMENT_BITS) - 1u;
    const unsigned scalar = (unsigned)type << FMI3_COUNT_BITS | 1u; /* a word's top 12 bits for a scalar */
    size_t n = 0;
    if (nValues > SMALL_ARRAY || (nvr > 0 && !vr)) return NULL;
    for (size_t k = 0; k < nvr; k++) {
        unsigned word, count, first;
        if (vr[k] >= NUM_FMI3_VARIABLES) return NULL;
        word = FMI3_ELEMENTS[vr[k]];
        if (word >> FMI3_ELEMENT_BITS == scalar) { /* most of them: one comparison */
            if (n == nValues) return NULL;
            stack[n++] = word & first_mask;
            continue;
        }
        if (word >> type_shift != (unsigned)type) return NULL;
        count = (word >> FMI3_ELEMENT_BITS) & count_mask;
        first = word & first_mask;
        if (count > nValues - n) return NULL;
        for (unsigned j = 0; j < count; j++) stack[n++] = first + j;
    }
    return n == nValues ? stack : NULL;
}

/* The value references, in the core, of the elements of the FMI 3.0 variables `vr` (all of
 * type `type`, nValues elements in all), in order, in `stack` (SMALL_ARRAY) or on the heap
 * (free_working_array); NULL with a log line for an unknown value reference, one of another type, a
 * wrong nValues, or no memory. */
static unsigned *element_references(const ModelInstance *m, const char *function, Fmi3Type type,
                                    const fmi3ValueReference vr[], size_t nvr, size_t nValues,
                                    unsigned stack[SMALL_ARRAY]) {
    size_t n = 0;
    unsigned *elements;
    if (nvr > 0 && !vr) {
        fmu_error(m, "%s: NULL value reference array for %zu values", function, nvr);
        return NULL;
    }
    for (size_t k = 0; k < nvr; k++) {
        if (vr[k] == TIME_VR) {
            fmu_error(m, "%s: value reference %u is time, the independent variable, which is read-only", function,
                      vr[k]);
            return NULL;
        }
        if (!of_type(vr[k], type)) {
            fmu_error(m, "%s: value reference %u is not a %s variable of %s", function, vr[k], FMI3_TYPE_NAMES[type],
                      MODEL_NAME);
            return NULL;
        }
        n += element_count(m, vr[k]);
    }
    if (n != nValues) {
        fmu_error(m, "%s: the %zu value references have %zu elements, not nValues = %zu", function, nvr, n, nValues);
        return NULL;
    }
    elements = working_array(m, stack, n, sizeof *elements);
    if (!elements) return NULL;
    n = 0;
    for (size_t k = 0; k < nvr; k++)
        for (size_t j = 0, count = element_count(m, vr[k]); j < count; j++)
            elements[n++] = FMI3_VARIABLES[vr[k]].first + (unsigned)j;
    return elements;
}

/* The kind of a get or set, for the translations the instance remembers: never 0. */
enum { GET_VALUES = 0, SET_VALUES = 1 };
#define CALL_KIND(type, direction) ((unsigned)(type) << 1 | (unsigned)(direction))

/* The elements of a call the instance translated before with the same value references, else NULL:
 * a master's get or set of every step costs this comparison and no translation. */
SHARED_BY_EVERY_CALL const unsigned *remembered_elements(const ModelInstance *m, unsigned kind,
                                                         const fmi3ValueReference vr[], size_t nvr, size_t nValues) {
    if (!vr) return NULL;
    for (int e = 0; e < FMU_MEMO_ENTRIES; e++) {
        const FmuTranslation *t = &m->translations[e];
        size_t k = 0;
        if (t->kind != kind || t->nvr != nvr || t->nvalues != nValues) continue;
        while (k < nvr && t->vr[k] == vr[k]) k++;
        if (k == nvr) return t->elements;
    }
    return NULL;
}

/* The elements of a get or set not remembered, logging nothing: translated in one pass into `stack`
 * and remembered when they fit an entry; NULL for the general path. */
static const unsigned *translated_elements(ModelInstance *m, unsigned kind, Fmi3Type type,
                                           const fmi3ValueReference vr[], size_t nvr, size_t nValues,
                                           unsigned stack[SMALL_ARRAY]) {
    const unsigned *elements = elements_in_one_pass(type, vr, nvr, nValues, stack);
    FmuTranslation *t;
    if (!elements || nvr == 0 || nvr > FMU_MEMO_VRS || nValues > FMU_MEMO_ELEMENTS) return elements;
    t = &m->translations[m->next_translation];
    m->next_translation = (m->next_translation + 1) % FMU_MEMO_ENTRIES;
    t->kind = kind, t->nvr = (unsigned)nvr, t->nvalues = nValues;
    memcpy(t->vr, vr, nvr * sizeof *vr);
    memcpy(t->elements, elements, nValues * sizeof *elements);
    return t->elements;
}

#ifdef MODEL_HAS_CS_CLOCKS
/* A clocked variable is accessed while its clock is active (FMI 3.0 sections 2.2.9 and 4.2.5: in
 * Event Mode; in Step Mode no clock is). These FMUs answer any access with the value they hold, and
 * with logging on tell of one outside its clock's activation under logEvents: an importer's test
 * can see that it never makes one (tests/engine/test_master_cs_clocks.py). */
static const struct {
    fmi3ValueReference vr;
    int clock;
} CS_CLOCKED[NUM_CS_CLOCKED_VARIABLES] = CS_CLOCKED_VARIABLES;
static const fmi3ValueReference CS_CLOCK_VR[NUM_CS_CLOCKS] = CS_CLOCK_VRS;
static const int CS_CLOCK_INPUT[NUM_CS_CLOCKS] = CS_CLOCK_IS_INPUT;
static const char *const CS_CLOCK_NAME[NUM_CS_CLOCKS] = CS_CLOCK_NAMES;

static void note_clocked_access(const ModelInstance *m, const char *function, const fmi3ValueReference vr[],
                                size_t nvr) {
    if (!vr || !(m->log_mask & LOG_EVENTS)) return;
    for (size_t k = 0; k < nvr; k++)
        for (int j = 0; j < NUM_CS_CLOCKED_VARIABLES; j++)
            if (CS_CLOCKED[j].vr == vr[k] &&
                (m->data.state != STATE_EVENT_MODE || !m->data.cs_clocks[CS_CLOCKED[j].clock]))
                fmu_event(m, "%s: value reference %u is clocked by %s, which is not active: outside its activation",
                          function, vr[k], CS_CLOCK_NAME[CS_CLOCKED[j].clock]);
}
#else
#define note_clocked_access(m, function, vr, nvr) ((void)0)
#endif

/* After the state check and the look for a remembered translation: the element value references
 * of an fmi3Get/Set (`direction`) for a type the core stores as the FMI 3.0 type itself, and `call`
 * on them with the arguments that follow. */
#define TRANSLATED_CALL(function, direction, type, call, ...)                                                     \
    unsigned stack[SMALL_ARRAY];                                                                                  \
    const unsigned *elements = translated_elements(m, CALL_KIND(type, direction), type, vr, nvr, nValues, stack); \
    unsigned *general = NULL;                                                                                     \
    FmuStatus status;                                                                                             \
    if (!elements) elements = general = element_references(m, #function, type, vr, nvr, nValues, stack);          \
    if (!elements) return fmi3Error;                                                                              \
    status = call(m, elements, nValues, __VA_ARGS__);                                                             \
    if (general) free_working_array(m, general, stack);                                                           \
    return (fmi3Status)status

/* `call` on the elements of a remembered translation, if there is one. */
#define CALL_IF_REMEMBERED(direction, type, call, ...)                                                     \
    do {                                                                                                   \
        const unsigned *remembered = remembered_elements(m, CALL_KIND(type, direction), vr, nvr, nValues); \
        if (remembered) return (fmi3Status)call(m, remembered, nValues, __VA_ARGS__);                      \
    } while (0)

/* The body of an fmi3Get/Set: the state check, a remembered translation, or TRANSLATED_CALL. */
#define FORWARD_VALUES(function, direction, type, call, ...) \
    BEGIN_FMI3_FUNCTION(function);                           \
    note_clocked_access(m, #function, vr, nvr);              \
    CALL_IF_REMEMBERED(direction, type, call, __VA_ARGS__);  \
    TRANSLATED_CALL(function, direction, type, call, __VA_ARGS__)

/* The core's value types are the FMI 3.0 ones but Boolean, so values pass through unconverted. */
typedef char fmi3_int32_is_int[sizeof(fmi3Int32) == sizeof(int) ? 1 : -1];
typedef char fmi3_float64_is_double[sizeof(fmi3Float64) == sizeof(double) ? 1 : -1];

/* fmi3GetFloat64 after its state check, of variables other than time. */
static fmi3Status get_float64s(ModelInstance *m, const fmi3ValueReference vr[], size_t nvr, fmi3Float64 values[],
                               size_t nValues) {
    TRANSLATED_CALL(fmi3GetFloat64, GET_VALUES, FMI3_FLOAT64, fmu_get_reals, values);
}

static int names_time(const fmi3ValueReference vr[], size_t nvr) {
    for (size_t k = 0; vr && k < nvr; k++)
        if (vr[k] == TIME_VR) return 1;
    return 0;
}

/* A get that names time, after the state check: each variable on its own, time from m->data.time. */
static fmi3Status get_float64_with_time(ModelInstance *m, const fmi3ValueReference vr[], size_t nvr,
                                        fmi3Float64 values[], size_t nValues) {
    size_t offset = 0;
    if (!values) return (fmi3Status)fmu_refuse(m, "fmi3GetFloat64", "NULL value array");
    for (size_t k = 0; k < nvr; k++) {
        size_t n = vr[k] < NUM_FMI3_VARIABLES ? element_count(m, vr[k]) : 0;
        fmi3Status status = fmi3OK;
        if (offset + n > nValues) break;
        if (vr[k] == TIME_VR) values[offset] = m->data.time;
        else status = get_float64s(m, &vr[k], 1, values + offset, n);
        if (status != fmi3OK) return status;
        offset += n;
    }
    if (offset == nValues) return fmi3OK;
    fmu_error(m, "fmi3GetFloat64: the %zu value references have more or fewer elements than nValues = %zu", nvr,
              nValues);
    return fmi3Error;
}

fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, fmi3Float64 values[],
                          size_t nValues) {
    BEGIN_FMI3_FUNCTION(fmi3GetFloat64);
    note_clocked_access(m, "fmi3GetFloat64", vr, nvr);
    CALL_IF_REMEMBERED(GET_VALUES, FMI3_FLOAT64, fmu_get_reals, values); /* the loop's case */
    if (names_time(vr, nvr)) return get_float64_with_time(m, vr, nvr, values, nValues);
    return get_float64s(m, vr, nvr, values, nValues);
}

fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, const fmi3Float64 values[],
                          size_t nValues) {
    FORWARD_VALUES(fmi3SetFloat64, SET_VALUES, FMI3_FLOAT64, fmu_set_reals, values);
}

/* The core keeps a Boolean in an int: get and set go through a converted copy. */
static FmuStatus get_booleans(ModelInstance *m, const unsigned elements[], size_t n, fmi3Boolean values[]) {
    int stack[SMALL_ARRAY];
    int *copy = working_array(m, stack, n, sizeof *copy);
    FmuStatus status;
    if (!copy) return FMU_ERROR;
    status = fmu_get_booleans(m, elements, n, n > 0 && !values ? NULL : copy); /* NULL: refused there, logged */
    if (status == FMU_OK)
        for (size_t k = 0; k < n; k++) values[k] = copy[k] != 0;
    free_working_array(m, copy, stack);
    return status;
}

static FmuStatus set_booleans(ModelInstance *m, const unsigned elements[], size_t n, const fmi3Boolean values[]) {
    int stack[SMALL_ARRAY] = {0}; /* (written before it is read; zeroed for GCC's -Wmaybe-uninitialized) */
    int *copy;
    FmuStatus status;
    if (n > 0 && !values) return fmu_set_booleans(m, elements, n, NULL); /* refused there, with its log line */
    copy = working_array(m, stack, n, sizeof *copy);
    if (!copy) return FMU_ERROR;
    for (size_t k = 0; k < n; k++) copy[k] = values[k] ? 1 : 0;
    status = fmu_set_booleans(m, elements, n, copy);
    free_working_array(m, copy, stack);
    return status;
}

typedef const char *CoreString;

/* fmi3Get<T> and fmi3Set<T>, FORWARD_VALUES to `get` and `set` of the core, which takes the
 * values as `CoreT`. */
#define FORWARDED_TYPE(T, type, get, set, CoreT)                                                                    \
    fmi3Status fmi3Get##T(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, fmi3##T values[],       \
                          size_t nValues) {                                                                         \
        FORWARD_VALUES(fmi3Get##T, GET_VALUES, type, get, (CoreT *)values);                                         \
    }                                                                                                               \
    fmi3Status fmi3Set##T(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, const fmi3##T values[], \
                          size_t nValues) {                                                                         \
        FORWARD_VALUES(fmi3Set##T, SET_VALUES, type, set, (const CoreT *)values);                                   \
    }

FORWARDED_TYPE(Int32, FMI3_INT32, fmu_get_integers, fmu_set_integers, int)
FORWARDED_TYPE(String, FMI3_STRING, fmu_get_strings, fmu_set_strings, CoreString)
FORWARDED_TYPE(Boolean, FMI3_BOOLEAN, get_booleans, set_booleans, fmi3Boolean)
/* FMI 3.0's own types: the core keeps each in the C type of its FMI 3.0 values (fmi3PlatformTypes.h) */
typedef char fmi3_float32_is_float[sizeof(fmi3Float32) == sizeof(float) ? 1 : -1];
#define FORWARDED_NUMBER(T, tag, name, CType, count, storage, type) \
    FORWARDED_TYPE(T, tag, fmu_get_##name, fmu_set_##name, CType)
FMU_FMI3_NUMBERS(FORWARDED_NUMBER)

/* A Binary is its bytes and their number: the sizes go along. */
fmi3Status fmi3GetBinary(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, size_t valueSizes[],
                         fmi3Binary values[], size_t nValues) {
    FORWARD_VALUES(fmi3GetBinary, GET_VALUES, FMI3_BINARY, fmu_get_binaries, valueSizes,
                   (const unsigned char **)values);
}

fmi3Status fmi3SetBinary(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, const size_t valueSizes[],
                         const fmi3Binary values[], size_t nValues) {
    FORWARD_VALUES(fmi3SetBinary, SET_VALUES, FMI3_BINARY, fmu_set_binaries, valueSizes,
                   (const unsigned char *const *)values);
}

/* ------------------------------------------------------------------------------------- FMU states */

fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    BEGIN_FMI3_FUNCTION(fmi3GetFMUState);
    return (fmi3Status)fmu_get_snapshot(m, FMUState);
}

fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState) {
    BEGIN_FMI3_FUNCTION(fmi3SetFMUState);
    return (fmi3Status)fmu_set_snapshot(m, FMUState);
}

fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    BEGIN_FMI3_FUNCTION(fmi3FreeFMUState);
    return (fmi3Status)fmu_free_snapshot(m, FMUState);
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState FMUState, size_t *size) {
    BEGIN_FMI3_FUNCTION(fmi3SerializedFMUStateSize);
    return (fmi3Status)fmu_serialized_size(m, FMUState, size);
}

fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState FMUState, fmi3Byte serializedState[],
                                 size_t size) {
    BEGIN_FMI3_FUNCTION(fmi3SerializeFMUState);
    return (fmi3Status)fmu_serialize(m, FMUState, (char *)serializedState, size);
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[], size_t size,
                                   fmi3FMUState *FMUState) {
    BEGIN_FMI3_FUNCTION(fmi3DeserializeFMUState);
    return (fmi3Status)fmu_deserialize(m, (const char *)serializedState, size, FMUState);
}

/* ---------------------------------------------------------------------------------- co-simulation */

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint, fmi3Float64 communicationStepSize,
                      fmi3Boolean noSetFMUStatePriorToCurrentPoint, fmi3Boolean *eventHandlingNeeded,
                      fmi3Boolean *terminateSimulation, fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime) {
    REFUSE_UNLESS_OFFERED(fmi3DoStep);
    BEGIN_FMI3_FUNCTION(fmi3DoStep);
    FmuStatus status;
    (void)noSetFMUStatePriorToCurrentPoint;
    if (!eventHandlingNeeded || !terminateSimulation || !earlyReturn || !lastSuccessfulTime) {
        fmu_error(m, "fmi3DoStep: NULL pointer for eventHandlingNeeded, terminateSimulation, earlyReturn or "
                     "lastSuccessfulTime");
        return fmi3Error;
    }
    status = fmu_do_step(m, currentCommunicationPoint, communicationStepSize);
    /* an event for the importer's Event Mode (fmu_return_at_event): before the step's end, an early
     * return; otherwise every step is taken whole or not at all */
    *eventHandlingNeeded = m->data.event_pending != 0;
    *terminateSimulation = fmu_termination_requested(m) != 0; /* then lastSuccessfulTime is when it ended */
    *earlyReturn = m->data.event_pending && m->data.time < currentCommunicationPoint + communicationStepSize;
    *lastSuccessfulTime = m->data.time;
    return (fmi3Status)status;
}

/* ---------------------------------------------------------------------------------- model exchange */

/* FMI 3.0 Model Exchange, for the models whose variables.toml offers it (MODEL_EXCHANGE): the core's
 * Model Exchange instance under FMI 3.0 calls. The continuous states are the FMI 2.0 FMU's, in the
 * order of <ContinuousStateDerivative>; the event indicators and time events of a model that has
 * them (fmu_instance.h), step events where it asks for them; an event iteration ends at the first
 * fmi3UpdateDiscreteStates. */

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage) {
    const FmuCallbacks cb = callbacks_of(instanceEnvironment, logMessage);
    (void)visible;
    REFUSE_INSTANTIATION_UNLESS_OFFERED(fmi3InstantiateModelExchange, cb);
    return fmu_instantiate("fmi3InstantiateModelExchange", &cb, FMU_MODEL_EXCHANGE, instanceName, instantiationToken,
                           resourcePath, loggingOn);
}

/* The length of one of a Model Exchange instance's vectors into *n. */
static fmi3Status vector_length(ModelInstance *m, size_t *n, size_t length) {
    if (!fmu_of_interface(m, FMU_MODEL_EXCHANGE)) return fmi3Error;
    if (!n) {
        fmu_error(m, "%s: NULL pointer for the count", fmu_function(m));
        return fmi3Error;
    }
    *n = length;
    return fmi3OK;
}

fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t *nContinuousStates) {
    BEGIN_FMI3_FUNCTION(fmi3GetNumberOfContinuousStates);
    return vector_length(m, nContinuousStates, NUM_STATES);
}

fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t *nEventIndicators) {
    BEGIN_FMI3_FUNCTION(fmi3GetNumberOfEventIndicators);
    return vector_length(m, nEventIndicators, NUM_EVENT_INDICATORS);
}

fmi3Status fmi3GetContinuousStates(fmi3Instance instance, fmi3Float64 continuousStates[], size_t nContinuousStates) {
    BEGIN_FMI3_FUNCTION(fmi3GetContinuousStates);
    return (fmi3Status)fmu_get_continuous_states(m, continuousStates, nContinuousStates);
}

/* FMI 3.0 allows the derivatives in Initialization Mode too, where FMI 2.0 has no fmi2GetDerivatives:
 * the core reads them as the Reals they are, after the same update of the outputs in every state. */
fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance instance, fmi3Float64 derivatives[],
                                             size_t nContinuousStates) {
    BEGIN_FMI3_FUNCTION(fmi3GetContinuousStateDerivatives);
    return (fmi3Status)fmu_get_derivatives(m, derivatives, nContinuousStates);
}

/* FMI 3.0 allows the nominals in Initialization Mode, FMI 2.0 in Instantiated: the same values. */
fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance instance, fmi3Float64 nominals[], size_t nContinuousStates) {
    BEGIN_FMI3_FUNCTION(fmi3GetNominalsOfContinuousStates);
    return (fmi3Status)fmu_get_nominals(m, nominals, nContinuousStates);
}

fmi3Status fmi3GetEventIndicators(fmi3Instance instance, fmi3Float64 eventIndicators[], size_t nEventIndicators) {
    BEGIN_FMI3_FUNCTION(fmi3GetEventIndicators);
    return (fmi3Status)fmu_get_event_indicators(m, eventIndicators, nEventIndicators);
}

fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time) {
    BEGIN_FMI3_FUNCTION(fmi3SetTime);
    return (fmi3Status)fmu_set_time(m, time);
}

fmi3Status fmi3SetContinuousStates(fmi3Instance instance, const fmi3Float64 continuousStates[],
                                   size_t nContinuousStates) {
    BEGIN_FMI3_FUNCTION(fmi3SetContinuousStates);
    return (fmi3Status)fmu_set_continuous_states(m, continuousStates, nContinuousStates);
}

/* A step event where the model asks for one (model_completed_integrator_step); none otherwise. */
fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean *enterEventMode, fmi3Boolean *terminateSimulation) {
    BEGIN_FMI3_FUNCTION(fmi3CompletedIntegratorStep);
    int enter_event_mode;
    FmuStatus status;
    (void)noSetFMUStatePriorToCurrentPoint;
    if (!enterEventMode || !terminateSimulation) {
        fmu_error(m, "fmi3CompletedIntegratorStep: NULL pointer for enterEventMode or terminateSimulation");
        return fmi3Error;
    }
    status = fmu_completed_integrator_step(m, &enter_event_mode);
    *enterEventMode = enter_event_mode != 0;
    *terminateSimulation = false;
    return (fmi3Status)status;
}

/* A Model Exchange instance enters Event Mode from Continuous-Time Mode; a Co-Simulation one from
 * Step Mode, in a build with event mode (hasEventMode) and instantiated with eventModeUsed. */
fmi3Status fmi3EnterEventMode(fmi3Instance instance) {
    if (instance && ((ModelInstance *)instance)->type == FMU_CO_SIMULATION &&
        !FMU_OFFERS_fmi3EnterEventMode_CoSimulation)
        return (fmi3Status)fmu_refuse(instance, "fmi3EnterEventMode", FMU_REFUSAL_fmi3EnterEventMode_CoSimulation);
    BEGIN_FMI3_FUNCTION(fmi3EnterEventMode);
    if (m->type == FMU_CO_SIMULATION && !m->event_mode_used) {
        fmu_error(m, "fmi3EnterEventMode: the instance was instantiated with eventModeUsed = false");
        return fmi3Error;
    }
    return (fmi3Status)fmu_enter_event_mode(m);
}

static void deactivate_clocks(ModelInstance *m); /* (with the clock functions below) */

/* The model's event update (fmu_update_discrete_states): one call ends the event iteration, and the
 * super-dense instant: the clocks active in it are deactivated. */
fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *discreteStatesNeedUpdate,
                                    fmi3Boolean *terminateSimulation, fmi3Boolean *nominalsOfContinuousStatesChanged,
                                    fmi3Boolean *valuesOfContinuousStatesChanged, fmi3Boolean *nextEventTimeDefined,
                                    fmi3Float64 *nextEventTime) {
    BEGIN_FMI3_FUNCTION(fmi3UpdateDiscreteStates);
    FmuEventUpdate update;
    FmuStatus status;
    if (!discreteStatesNeedUpdate || !terminateSimulation || !nominalsOfContinuousStatesChanged ||
        !valuesOfContinuousStatesChanged || !nextEventTimeDefined || !nextEventTime) {
        fmu_error(m, "fmi3UpdateDiscreteStates: NULL pointer among its six results");
        return fmi3Error;
    }
#ifdef MODEL_HAS_CS_CLOCKS
    fmi3_clocks_before_update(m);
#endif
    status = fmu_update_discrete_states(m, &update);
    if (status != FMU_OK) return (fmi3Status)status;
#ifdef MODEL_HAS_CS_CLOCKS
    fmi3_clocks_after_update(m);
#endif
    deactivate_clocks(m);
    *discreteStatesNeedUpdate = false;
    *terminateSimulation = fmu_termination_requested(m) != 0;
    *nominalsOfContinuousStatesChanged = false;
    *valuesOfContinuousStatesChanged = update.states_changed != 0;
    *nextEventTimeDefined = update.next_event_time_defined != 0;
    *nextEventTime = update.next_event_time_defined ? update.next_event_time : 0.0;
    return fmi3OK;
}

#if FMU_OFFERS_fmi3EnterStepMode
/* Co-Simulation with event mode: back to Step Mode after the importer handled an event. */
fmi3Status fmi3EnterStepMode(fmi3Instance instance) {
    BEGIN_FMI3_FUNCTION(fmi3EnterStepMode);
    if (!fmu_of_interface(m, FMU_CO_SIMULATION)) return fmi3Error;
    return (fmi3Status)fmu_enter_step_mode(m);
}
#else
FMU_REFUSED_FUNCTION(fmi3Status, fmi3EnterStepMode, fmi3Instance instance)
#endif

fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance) {
    BEGIN_FMI3_FUNCTION(fmi3EnterContinuousTimeMode);
    return (fmi3Status)fmu_enter_continuous_time_mode(m);
}

/* -------------------------------------------------------------- what these FMUs do not offer */

/* A refused function ignores its arguments beyond the instance, whatever they are. */
#if defined(__GNUC__)
#pragma GCC diagnostic ignored "-Wunused-parameter"
#endif

#ifndef MODEL_HAS_CS_CLOCKS
/* Clocks, which no variable of these FMUs is: an empty call is fine, any value reference is unknown. */
static fmi3Status no_variables_of_type(fmi3Instance instance, const char *function, const char *type,
                                       const fmi3ValueReference vr[], size_t nvr) {
    ModelInstance *m = instance;
    if (!m) return fmi3Error;
    m->function = function;
    if (nvr == 0) return fmi3OK;
    fmu_error(m, "%s: value reference %u is not a %s variable of %s (it has none)", function, vr ? vr[0] : 0u, type,
              MODEL_NAME);
    return fmi3Error;
}
#endif

#ifdef MODEL_HAS_CS_CLOCKS
/* Co-Simulation clocks (fmu_instance.h): read and set in Event Mode only (section 4.2.5: in Step Mode
 * no clock is active), an input clock set by the importer, an output clock read. The index of each
 * value reference in CLOCK_<name> order, or -1 with a log line naming why not. */

static int cs_clocks_callable(ModelInstance *m, const char *function, const void *vr, const void *values, size_t nvr) {
    if (!m) return 0;
    m->function = function;
    if (m->data.state != STATE_EVENT_MODE) {
        fmu_error(m, "%s: only in Event Mode (a clock is active there alone; FMI 3.0, section 4.2.5)", function);
        return 0;
    }
    if (nvr > 0 && (!vr || !values)) {
        fmu_error(m, "%s: NULL array for %zu clocks", function, nvr);
        return 0;
    }
    return 1;
}

static int cs_clock_index(ModelInstance *m, fmi3ValueReference vr, int input) {
    for (int k = 0; k < NUM_CS_CLOCKS; k++)
        if (CS_CLOCK_VR[k] == vr) {
            if (!input || CS_CLOCK_INPUT[k]) return k;
            fmu_error(m, "%s: %s is an output clock: the FMU ticks it, the importer only reads it", fmu_function(m),
                      CS_CLOCK_NAME[k]);
            return -1;
        }
    fmu_error(m, "%s: value reference %u is not a clock of %s", fmu_function(m), vr, MODEL_NAME);
    return -1;
}

fmi3Status fmi3GetClock(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, fmi3Clock values[]) {
    ModelInstance *m = instance;
    if (!cs_clocks_callable(m, "fmi3GetClock", vr, values, nvr)) return fmi3Error;
    for (size_t k = 0; k < nvr; k++) {
        const int clock = cs_clock_index(m, vr[k], 0);
        if (clock < 0) return fmi3Error;
        values[k] = m->data.cs_clocks[clock] != 0;
    }
    return fmi3OK;
}

/* An input clock set active (or inactive again: canBeDeactivated is not declared, but the same
 * instant's partition is computed again on the next get) makes the outputs follow (update_outputs). */
fmi3Status fmi3SetClock(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, const fmi3Clock values[]) {
    ModelInstance *m = instance;
    if (!cs_clocks_callable(m, "fmi3SetClock", vr, values, nvr)) return fmi3Error;
    for (size_t k = 0; k < nvr; k++)
        if (cs_clock_index(m, vr[k], 1) < 0) return fmi3Error;
    for (size_t k = 0; k < nvr; k++) m->data.cs_clocks[cs_clock_index(m, vr[k], 1)] = values[k] != 0;
    m->data.outputs_dirty = 1;
    return fmi3OK;
}

/* The end of a super-dense instant (fmi3UpdateDiscreteStates): every clock deactivated. */
static void deactivate_clocks(ModelInstance *m) {
    for (int k = 0; k < NUM_CS_CLOCKS; k++) m->data.cs_clocks[k] = 0;
}
#else
/* Clocks: a build without them has no variables of that type; Scheduled Execution refuses both. */
fmi3Status fmi3GetClock(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, fmi3Clock values[]) {
    REFUSE_UNLESS_OFFERED(fmi3GetClock);
    return no_variables_of_type(instance, "fmi3GetClock", "Clock", vr, nvr);
}

fmi3Status fmi3SetClock(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, const fmi3Clock values[]) {
    REFUSE_UNLESS_OFFERED(fmi3SetClock);
    return no_variables_of_type(instance, "fmi3SetClock", "Clock", vr, nvr);
}

static void deactivate_clocks(ModelInstance *m) { (void)m; }
#endif

FMU_REFUSED_FUNCTION(fmi3Status, fmi3GetNumberOfVariableDependencies, fmi3Instance instance,
                     fmi3ValueReference valueReference, size_t *nDependencies)
FMU_REFUSED_FUNCTION(fmi3Status, fmi3GetVariableDependencies, fmi3Instance instance, fmi3ValueReference dependent,
                     size_t elementIndicesOfDependent[], fmi3ValueReference independents[],
                     size_t elementIndicesOfIndependents[], fmi3DependencyKind dependencyKinds[], size_t nDependencies)

/* The directional and the adjoint derivative take the same arguments. */
#define DERIVATIVE_ARGUMENTS                                                                                         \
    fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns, const fmi3ValueReference knowns[], \
        size_t nKnowns, const fmi3Float64 seed[], size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity
FMU_REFUSED_FUNCTION(fmi3Status, fmi3GetDirectionalDerivative, DERIVATIVE_ARGUMENTS)
FMU_REFUSED_FUNCTION(fmi3Status, fmi3GetAdjointDerivative, DERIVATIVE_ARGUMENTS)

FMU_REFUSED_FUNCTION(fmi3Status, fmi3EvaluateDiscreteStates, fmi3Instance instance)
FMU_REFUSED_FUNCTION(fmi3Status, fmi3GetOutputDerivatives, fmi3Instance instance, const fmi3ValueReference vr[],
                     size_t nvr, const fmi3Int32 orders[], fmi3Float64 values[], size_t nValues)
