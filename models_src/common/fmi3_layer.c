/* Every FMI 3.0 entry point, Co-Simulation and Model Exchange, once, for all MRobot FMUs.
 *
 * The FMI 3.0 FMU runs the same model code on the same layer as the FMI 2.0 FMU: this file includes
 * fmi2_layer.c with its entry points renamed and hidden, and each fmi3 entry
 * point checks its row of the FMI 3.0 state table (fmi3_states.h), translates its arguments and
 * calls the FMI 2.0 layer for the work. So value checks, the rollback of a failed step, FMU states
 * and their serialization, the continuous states and their derivatives, and logging are the FMI 2.0
 * FMU's, and both FMUs compute bit for bit the same numbers. Model Exchange is offered by the models
 * whose variables.toml declares it, as in FMI 2.0.
 *
 * What FMI 3.0 changes and is translated here:
 *  - arrays: a variable declared with `size` in variables.toml is one FMI 3.0 variable with one
 *    value reference; the layer below keeps one value reference per element. fmi3_variable_table.inc
 *    (generated) maps each FMI 3.0 value reference to its type and element range.
 *  - value references are unique over all types; a call naming one of another type is refused.
 *  - fmi3Boolean is a C bool, the layer below keeps an int per Boolean.
 *  - the log callback has another signature, and messages name the fmi3 function that was called.
 * Functions of a capability these FMUs do not have (event mode in Co-Simulation, clocks,
 * intermediate update, directional derivatives, configuration mode, value types without variables)
 * return fmi3Error with a log line naming the function and the capability's flag in
 * modelDescription.xml.
 * The Scheduled Execution build of a model with clocks (FMI3_SCHEDULED_EXECUTION) takes its
 * instance's importer, the clock and interval functions and fmi3DoStep from fmi3_scheduled.c, included
 * at the end.
 */
#include "fmi2Functions.h"
/* The FMI 2.0 entry points compiled below get names of their own, hidden (-fvisibility=hidden): the
 * binary exports fmi3 functions only. (fmpy's fmi2Functions.h ignores FMI2_FUNCTION_PREFIX.) */
#undef fmi2FullName
#define fmi2FullName(name) mrobot_fmi3_core_##name
fmi2FreeInstanceTYPE fmi2FreeInstance; /* called in fmi2_layer.c before its definition */
#include "fmi2_layer.c"

#include <stdbool.h>
#include "fmi3Functions.h"
#include "fmi3_states.h"

typedef enum { FMI3_NO_TYPE, FMI3_FLOAT64, FMI3_INT32, FMI3_BOOLEAN, FMI3_STRING } Fmi3Type;

/* One FMI 3.0 variable: its type and the value references of its elements in the layer below. */
typedef struct {
    Fmi3Type type;
    fmi2ValueReference first;
    size_t count;
} Fmi3Variable;

#include "fmi3_variable_table.inc"

static const char *const FMI3_TYPE_NAMES[] = {"?", "Float64", "Int32", "Boolean", "String"};

/* The independent variable `time`: the layer below keeps it in m->data.time, not among its Reals. */
enum { TIME_VR = 0 };

/* The importer's side of an instance, what fmi2CallbackFunctions cannot hold; the layer below
 * carries it as its componentEnvironment and hands it to forward_log. */
typedef struct {
    fmi3InstanceEnvironment environment;
    fmi3LogMessageCallback log_message;
    const char *function; /* the fmi3 function being called, for the log */
} Importer;

/* ------------------------------------------------------------------------------ logging, states */

static Importer *importer_of(const ModelInstance *m) { return (Importer *)m->cb.componentEnvironment; }

static int is_identifier_char(char c) {
    return (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') || c == '_';
}

/* The layer below's logger: the message is formatted already ('%' replaced), and a leading fmi2
 * function name (the layer below names its own function) becomes the fmi3 function called. */
static void forward_log(fmi2ComponentEnvironment environment, fmi2String instance_name, fmi2Status status,
                        fmi2String category, fmi2String message, ...) {
    const Importer *importer = environment;
    char renamed[1200];
    size_t n = 0;
    (void)instance_name;
    const char *fmi2_name;
    if (!importer || !importer->log_message) return;
    while (is_identifier_char(message[n])) n++;
    fmi2_name = strstr(message, "fmi2"); /* within the first word: the message names an fmi2 function */
    if (importer->function && fmi2_name && fmi2_name < message + n) {
        snprintf(renamed, sizeof renamed, "%s%s", importer->function, message + n);
        message = renamed;
    }
    importer->log_message(importer->environment, (fmi3Status)status, category, message);
}

static const char *fmi3_state_name(FmuState state) {
    switch (state) {
    case FMI3_INSTANTIATED: return "Instantiated";
    case FMI3_INITIALIZATION_MODE: return "Initialization Mode";
    case FMI3_STEP_MODE: return FMI3_STEP_MODE_NAME;
    case FMI3_TERMINATED: return "Terminated";
    case FMI3_ERROR: return "an error state";
    case FMI3_EVENT_MODE: return "Event Mode";
    case FMI3_CONTINUOUS_TIME_MODE: return "Continuous-Time Mode";
    default: return "?";
    }
}

/* Is `function` allowed in the instance's state, whose row of the state table is `states`? The
 * function is remembered for the log lines of the call. */
static int fmi3_allowed(ModelInstance *m, unsigned states, const char *function) {
    if (!m) return 0;
    importer_of(m)->function = function;
    if (m->data.state & states) return 1;
    fmu_error(m, "%s may not be called in %s (%s)", function, fmi3_state_name(m->data.state),
              m->type == fmi2ModelExchange ? "FMI 3.0, sections 2.3 and 3.2.1" : FMI3_STATE_MACHINE_NAME);
    return 0;
}

/* The first line of every fmi3 entry point with a state table row: names the instance `m` and
 * refuses the call (fmi3Error and a log line naming the function and the state) unless the
 * function's row (MASK_<function> in fmi3_states.h) holds the instance's state. */
#define BEGIN_FMI3_FUNCTION(function)                   \
    ModelInstance *const m = (ModelInstance *)instance; \
    if (!fmi3_allowed(m, MASK_##function, #function)) return fmi3Error

/* fmi3Error for a function these FMUs do not offer, with a log line naming it and why. */
static fmi3Status refuse(fmi3Instance instance, const char *function, const char *why) {
    ModelInstance *m = instance;
    if (m) {
        importer_of(m)->function = function;
        fmu_error(m, "%s: %s", function, why);
    }
    return fmi3Error;
}

/* ------------------------------------------------------------------------- instantiation, modes */

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[]) {
    BEGIN_FMI3_FUNCTION(fmi3SetDebugLogging);
    return (fmi3Status)fmi2SetDebugLogging(m, loggingOn, nCategories, categories);
}

/* An instantiation refused before there is an instance: the log line goes straight to the importer. */
static fmi3Instance refuse_instantiation(const Importer *importer, const char *function, const char *why) {
    char message[512];
    snprintf(message, sizeof message, "%s: %s", function, why);
    if (importer->log_message) importer->log_message(importer->environment, fmi3Error, "logStatusError", message);
    return NULL;
}

/* The layer below's instance of `type` for `importer` (the caller's, freed with the instance). */
static fmi3Instance instantiate_for(Importer *importer, fmi2Type type, fmi3String instanceName,
                                    fmi3String instantiationToken, fmi3String resourcePath, fmi3Boolean visible,
                                    fmi3Boolean loggingOn) {
    fmi2CallbackFunctions callbacks = {forward_log, NULL, NULL, NULL, importer};
    return fmi2Instantiate(instanceName, type, instantiationToken, resourcePath, &callbacks, visible, loggingOn);
}

/* A copy of `boot` on the heap, for an instance to keep; NULL when memory runs out. */
static Importer *importer_copy(const Importer *boot) {
    Importer *importer = calloc(1, sizeof *importer);
    if (importer) *importer = *boot;
    return importer;
}

/* A new instance of the layer below for `type` with `importer` (the caller's allocation, NULL when
 * that failed), which the instance frees; NULL (logged) when there is no importer, that layer refuses
 * the arguments or memory runs out. */
static fmi3Instance instantiate(const Importer *boot, Importer *importer, fmi2Type type, fmi3String instanceName,
                                fmi3String instantiationToken, fmi3String resourcePath, fmi3Boolean visible,
                                fmi3Boolean loggingOn) {
    fmi2Component c;
    if (!importer) return refuse_instantiation(boot, boot->function, "out of memory");
    c = instantiate_for(importer, type, instanceName, instantiationToken, resourcePath, visible, loggingOn);
    if (!c) free(importer);
    return c;
}

#ifdef FMI3_SCHEDULED_EXECUTION /* in fmi3_scheduled.c */
#define NOT_SCHEDULED_EXECUTION(function) "this FMU offers Scheduled Execution only: " function " is not offered"
static Importer *scheduled_importer(const Importer *boot, fmi3LockPreemptionCallback lock_preemption,
                                    fmi3UnlockPreemptionCallback unlock_preemption);
static int clock_periods_are_intervals(const ModelInstance *m);
#endif

/* Why this build refuses a Co-Simulation instance with these arguments; NULL: it does not. */
static const char *co_simulation_refusal(fmi3Boolean event_mode_used, size_t n_required_intermediate_variables) {
#ifdef FMI3_SCHEDULED_EXECUTION
    (void)event_mode_used, (void)n_required_intermediate_variables;
    return NOT_SCHEDULED_EXECUTION("Co-Simulation");
#else
    if (event_mode_used) return "hasEventMode is false";
    if (n_required_intermediate_variables > 0) return "providesIntermediateUpdate is false";
    return NULL;
#endif
}

fmi3Instance fmi3InstantiateCoSimulation(fmi3String instanceName, fmi3String instantiationToken,
                                         fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                         fmi3Boolean eventModeUsed, fmi3Boolean earlyReturnAllowed,
                                         const fmi3ValueReference requiredIntermediateVariables[],
                                         size_t nRequiredIntermediateVariables,
                                         fmi3InstanceEnvironment instanceEnvironment, fmi3LogMessageCallback logMessage,
                                         fmi3IntermediateUpdateCallback intermediateUpdate) {
    const Importer boot = {instanceEnvironment, logMessage, "fmi3InstantiateCoSimulation"};
    const char *refused = co_simulation_refusal(eventModeUsed, nRequiredIntermediateVariables);
    (void)earlyReturnAllowed, (void)requiredIntermediateVariables, (void)intermediateUpdate;
    if (refused) return refuse_instantiation(&boot, boot.function, refused);
    return instantiate(&boot, importer_copy(&boot), fmi2CoSimulation, instanceName, instantiationToken, resourcePath,
                       visible, loggingOn);
}

fmi3Instance fmi3InstantiateScheduledExecution(fmi3String instanceName, fmi3String instantiationToken,
                                               fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                               fmi3InstanceEnvironment instanceEnvironment,
                                               fmi3LogMessageCallback logMessage, fmi3ClockUpdateCallback clockUpdate,
                                               fmi3LockPreemptionCallback lockPreemption,
                                               fmi3UnlockPreemptionCallback unlockPreemption) {
    const Importer boot = {instanceEnvironment, logMessage, "fmi3InstantiateScheduledExecution"};
    (void)clockUpdate; /* no output or countdown clocks: the FMU never calls it */
#ifdef FMI3_SCHEDULED_EXECUTION
    return instantiate(&boot, scheduled_importer(&boot, lockPreemption, unlockPreemption), fmi2CoSimulation,
                       instanceName, instantiationToken, resourcePath, visible, loggingOn);
#else
    (void)instanceName, (void)instantiationToken, (void)resourcePath, (void)visible, (void)loggingOn;
    (void)lockPreemption, (void)unlockPreemption;
    return refuse_instantiation(&boot, boot.function, MODEL_NAME " is a Co-Simulation FMU only");
#endif
}

void fmi3FreeInstance(fmi3Instance instance) {
    ModelInstance *m = instance;
    Importer *importer;
    if (!m) return;
    importer = importer_of(m);
    fmi2FreeInstance(m);
    free(importer);
}

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined, fmi3Float64 tolerance,
                                       fmi3Float64 startTime, fmi3Boolean stopTimeDefined, fmi3Float64 stopTime) {
    BEGIN_FMI3_FUNCTION(fmi3EnterInitializationMode);
    fmi2Status status = fmi2SetupExperiment(m, toleranceDefined, tolerance, startTime, stopTimeDefined, stopTime);
    if (status != fmi2OK) return (fmi3Status)status;
    return (fmi3Status)fmi2EnterInitializationMode(m);
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance) {
    BEGIN_FMI3_FUNCTION(fmi3ExitInitializationMode);
#ifdef FMI3_SCHEDULED_EXECUTION
    if (!clock_periods_are_intervals(m)) return fmi3Error;
#endif
    return (fmi3Status)fmi2ExitInitializationMode(m);
}

fmi3Status fmi3Terminate(fmi3Instance instance) {
    BEGIN_FMI3_FUNCTION(fmi3Terminate);
    return (fmi3Status)fmi2Terminate(m);
}

fmi3Status fmi3Reset(fmi3Instance instance) {
    BEGIN_FMI3_FUNCTION(fmi3Reset);
    return (fmi3Status)fmi2Reset(m);
}

/* ----------------------------------------------------------------------------------- get and set */

/* The arrays a get or set works on (its element value references, a Boolean copy) have up to
 * SMALL_ARRAY elements in the co-simulation loop's calls: those live on the caller's stack, so a get
 * or set allocates nothing. A longer one comes from the heap. */
enum { SMALL_ARRAY = 64 };

/* `stack` (SMALL_ARRAY elements) when `count` elements fit there, else `count` zeroed elements of
 * `size` bytes from the heap; NULL with a log line naming `function` when memory runs out. */
static void *working_array(const ModelInstance *m, const char *function, void *stack, size_t count, size_t size) {
    void *heap;
    if (count <= SMALL_ARRAY) return stack;
    heap = fmu_calloc(m, count, size);
    if (!heap) out_of_memory(m, function);
    return heap;
}

static void free_working_array(const ModelInstance *m, void *array, const void *stack) {
    if (array != stack) fmu_free(m, array);
}

/* The value references, in the layer below, of the elements of the FMI 3.0 variables `vr` (all of
 * type `type`, nValues elements in all), in order, in `stack` (SMALL_ARRAY) or on the heap
 * (free_working_array); NULL with a log line for an unknown value reference, one of another type, a
 * wrong nValues, or no memory. */
static fmi2ValueReference *element_references(const ModelInstance *m, const char *function, Fmi3Type type,
                                              const fmi3ValueReference vr[], size_t nvr, size_t nValues,
                                              fmi2ValueReference stack[SMALL_ARRAY]) {
    size_t n = 0;
    fmi2ValueReference *elements;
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
        if (vr[k] >= NUM_FMI3_VARIABLES || FMI3_VARIABLES[vr[k]].type != type) {
            fmu_error(m, "%s: value reference %u is not a %s variable of %s", function, vr[k], FMI3_TYPE_NAMES[type],
                      MODEL_NAME);
            return NULL;
        }
        n += FMI3_VARIABLES[vr[k]].count;
    }
    if (n != nValues) {
        fmu_error(m, "%s: the %zu value references have %zu elements, not nValues = %zu", function, nvr, n, nValues);
        return NULL;
    }
    elements = working_array(m, function, stack, n, sizeof *elements);
    if (!elements) return NULL;
    n = 0;
    for (size_t k = 0; k < nvr; k++)
        for (size_t j = 0; j < FMI3_VARIABLES[vr[k]].count; j++) elements[n++] = FMI3_VARIABLES[vr[k]].first + j;
    return elements;
}

/* The body of an fmi3Get/Set for a type the layer below stores as the FMI 3.0 type itself: the
 * state check, the element value references, and `call` on them. */
#define FORWARD_VALUES(function, type, call, values)                                                \
    BEGIN_FMI3_FUNCTION(function);                                                                  \
    fmi2ValueReference stack[SMALL_ARRAY];                                                          \
    fmi2ValueReference *elements = element_references(m, #function, type, vr, nvr, nValues, stack); \
    fmi2Status status;                                                                              \
    if (!elements) return fmi3Error;                                                                \
    status = call(m, elements, nValues, values);                                                    \
    free_working_array(m, elements, stack);                                                         \
    return (fmi3Status)status

/* The layer's value types are the FMI 3.0 ones, so values pass through unconverted. */
typedef char fmi3_int32_is_fmi2_integer[sizeof(fmi3Int32) == sizeof(fmi2Integer) ? 1 : -1];
typedef char fmi3_float64_is_fmi2_real[sizeof(fmi3Float64) == sizeof(fmi2Real) ? 1 : -1];

static fmi3Status get_float64_with_time(ModelInstance *m, const fmi3ValueReference vr[], size_t nvr,
                                        fmi3Float64 values[], size_t nValues);

static int names_time(const fmi3ValueReference vr[], size_t nvr) {
    for (size_t k = 0; vr && k < nvr; k++)
        if (vr[k] == TIME_VR) return 1;
    return 0;
}

fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, fmi3Float64 values[],
                          size_t nValues) {
    if (names_time(vr, nvr)) return get_float64_with_time(instance, vr, nvr, values, nValues);
    FORWARD_VALUES(fmi3GetFloat64, FMI3_FLOAT64, fmi2GetReal, values);
}

/* A get that names time: each variable on its own, time from m->data.time. */
static fmi3Status get_float64_with_time(ModelInstance *m, const fmi3ValueReference vr[], size_t nvr,
                                        fmi3Float64 values[], size_t nValues) {
    size_t offset = 0;
    if (!fmi3_allowed(m, MASK_fmi3GetFloat64, "fmi3GetFloat64")) return fmi3Error;
    if (!values) return refuse(m, "fmi3GetFloat64", "NULL value array");
    for (size_t k = 0; k < nvr; k++) {
        size_t n = vr[k] < NUM_FMI3_VARIABLES ? FMI3_VARIABLES[vr[k]].count : 0;
        fmi3Status status = fmi3OK;
        if (offset + n > nValues) break;
        if (vr[k] == TIME_VR) values[offset] = m->data.time;
        else status = fmi3GetFloat64(m, &vr[k], 1, values + offset, n);
        if (status != fmi3OK) return status;
        offset += n;
    }
    if (offset == nValues) return fmi3OK;
    fmu_error(m, "fmi3GetFloat64: the %zu value references have more or fewer elements than nValues = %zu", nvr,
              nValues);
    return fmi3Error;
}

fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, const fmi3Float64 values[],
                          size_t nValues) {
    FORWARD_VALUES(fmi3SetFloat64, FMI3_FLOAT64, fmi2SetReal, values);
}

/* The layer below keeps a Boolean in an int: get and set go through a converted copy. */
static fmi2Status get_booleans(fmi2Component m, const fmi2ValueReference elements[], size_t n, fmi3Boolean values[]) {
    fmi2Boolean stack[SMALL_ARRAY];
    fmi2Boolean *copy = working_array(m, "fmi3GetBoolean", stack, n, sizeof *copy);
    fmi2Status status;
    if (!copy) return fmi2Error;
    status = fmi2GetBoolean(m, elements, n, n > 0 && !values ? NULL : copy); /* NULL: refused there, logged */
    if (status == fmi2OK)
        for (size_t k = 0; k < n; k++) values[k] = copy[k] != fmi2False;
    free_working_array(m, copy, stack);
    return status;
}

static fmi2Status set_booleans(fmi2Component m, const fmi2ValueReference elements[], size_t n,
                               const fmi3Boolean values[]) {
    fmi2Boolean stack[SMALL_ARRAY];
    fmi2Boolean *copy;
    fmi2Status status;
    if (n > 0 && !values) return fmi2SetBoolean(m, elements, n, NULL); /* refused there, with its log line */
    copy = working_array(m, "fmi3SetBoolean", stack, n, sizeof *copy);
    if (!copy) return fmi2Error;
    for (size_t k = 0; k < n; k++) copy[k] = values[k] ? fmi2True : fmi2False;
    status = fmi2SetBoolean(m, elements, n, copy);
    free_working_array(m, copy, stack);
    return status;
}

/* fmi3Get<T> and fmi3Set<T>, FORWARD_VALUES to `get` and `set` of the layer below, which takes the
 * values as `Fmi2T`. */
#define FORWARDED_TYPE(T, type, get, set, Fmi2T)                                                                    \
    fmi3Status fmi3Get##T(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, fmi3##T values[],       \
                          size_t nValues) {                                                                         \
        FORWARD_VALUES(fmi3Get##T, type, get, (Fmi2T *)values);                                                     \
    }                                                                                                               \
    fmi3Status fmi3Set##T(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, const fmi3##T values[], \
                          size_t nValues) {                                                                         \
        FORWARD_VALUES(fmi3Set##T, type, set, (const Fmi2T *)values);                                               \
    }

FORWARDED_TYPE(Int32, FMI3_INT32, fmi2GetInteger, fmi2SetInteger, fmi2Integer)
FORWARDED_TYPE(String, FMI3_STRING, fmi2GetString, fmi2SetString, fmi2String)
FORWARDED_TYPE(Boolean, FMI3_BOOLEAN, get_booleans, set_booleans, fmi3Boolean)

/* ------------------------------------------------------------------------------------- FMU states */

fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    BEGIN_FMI3_FUNCTION(fmi3GetFMUState);
    return (fmi3Status)fmi2GetFMUstate(m, FMUState);
}

fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState) {
    BEGIN_FMI3_FUNCTION(fmi3SetFMUState);
    return (fmi3Status)fmi2SetFMUstate(m, FMUState);
}

fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    BEGIN_FMI3_FUNCTION(fmi3FreeFMUState);
    return (fmi3Status)fmi2FreeFMUstate(m, FMUState);
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState FMUState, size_t *size) {
    BEGIN_FMI3_FUNCTION(fmi3SerializedFMUStateSize);
    return (fmi3Status)fmi2SerializedFMUstateSize(m, FMUState, size);
}

fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState FMUState, fmi3Byte serializedState[],
                                 size_t size) {
    BEGIN_FMI3_FUNCTION(fmi3SerializeFMUState);
    return (fmi3Status)fmi2SerializeFMUstate(m, FMUState, (fmi2Byte *)serializedState, size);
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[], size_t size,
                                   fmi3FMUState *FMUState) {
    BEGIN_FMI3_FUNCTION(fmi3DeserializeFMUState);
    return (fmi3Status)fmi2DeSerializeFMUstate(m, (const fmi2Byte *)serializedState, size, FMUState);
}

/* ---------------------------------------------------------------------------------- co-simulation */

#ifndef FMI3_SCHEDULED_EXECUTION /* that build refuses it in fmi3_scheduled.c */
fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint, fmi3Float64 communicationStepSize,
                      fmi3Boolean noSetFMUStatePriorToCurrentPoint, fmi3Boolean *eventHandlingNeeded,
                      fmi3Boolean *terminateSimulation, fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime) {
    BEGIN_FMI3_FUNCTION(fmi3DoStep);
    fmi2Status status;
    if (!eventHandlingNeeded || !terminateSimulation || !earlyReturn || !lastSuccessfulTime) {
        fmu_error(m, "fmi3DoStep: NULL pointer for eventHandlingNeeded, terminateSimulation, earlyReturn or "
                     "lastSuccessfulTime");
        return fmi3Error;
    }
    status = fmi2DoStep(m, currentCommunicationPoint, communicationStepSize, noSetFMUStatePriorToCurrentPoint);
    *eventHandlingNeeded = false; /* no event mode */
    *terminateSimulation = false; /* the FMU never asks to end the simulation */
    *earlyReturn = false;         /* every step is taken whole or not at all */
    *lastSuccessfulTime = m->data.time;
    return (fmi3Status)status;
}
#endif

/* ---------------------------------------------------------------------------------- model exchange */

/* FMI 3.0 Model Exchange, for the models whose variables.toml offers it (MODEL_EXCHANGE): the layer
 * below's Model Exchange instance under FMI 3.0 calls. The continuous states are the FMI 2.0 FMU's,
 * in the order of <ContinuousStateDerivative>; no event indicators, no time events, no step events,
 * so an event iteration ends at the first fmi3UpdateDiscreteStates. */

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage) {
    const Importer boot = {instanceEnvironment, logMessage, "fmi3InstantiateModelExchange"};
#ifdef MODEL_EXCHANGE
    return instantiate(&boot, importer_copy(&boot), fmi2ModelExchange, instanceName, instantiationToken, resourcePath,
                       visible, loggingOn);
#else
    (void)instanceName, (void)instantiationToken, (void)resourcePath, (void)visible, (void)loggingOn;
    return refuse_instantiation(
        &boot, boot.function, MODEL_NAME " offers Co-Simulation only: its modelDescription.xml has no <ModelExchange>");
#endif
}

/* The length of one of a Model Exchange instance's vectors into *n. */
static fmi3Status vector_length(ModelInstance *m, const char *function, size_t *n, size_t length) {
    if (!of_interface(m, fmi2ModelExchange, function)) return fmi3Error;
    if (!n) {
        fmu_error(m, "%s: NULL pointer for the count", function);
        return fmi3Error;
    }
    *n = length;
    return fmi3OK;
}

fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t *nContinuousStates) {
    BEGIN_FMI3_FUNCTION(fmi3GetNumberOfContinuousStates);
    return vector_length(m, "fmi3GetNumberOfContinuousStates", nContinuousStates, n_states);
}

fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t *nEventIndicators) {
    BEGIN_FMI3_FUNCTION(fmi3GetNumberOfEventIndicators);
    return vector_length(m, "fmi3GetNumberOfEventIndicators", nEventIndicators, 0);
}

fmi3Status fmi3GetContinuousStates(fmi3Instance instance, fmi3Float64 continuousStates[], size_t nContinuousStates) {
    BEGIN_FMI3_FUNCTION(fmi3GetContinuousStates);
    return (fmi3Status)fmi2GetContinuousStates(m, continuousStates, nContinuousStates);
}

/* FMI 3.0 allows the derivatives in Initialization Mode too, where FMI 2.0 has no fmi2GetDerivatives:
 * they are read as the Reals they are in the layer below, which is what fmi2GetDerivatives does after
 * the same update of the outputs, so both give the same bits. */
fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance instance, fmi3Float64 derivatives[],
                                             size_t nContinuousStates) {
    BEGIN_FMI3_FUNCTION(fmi3GetContinuousStateDerivatives);
    if (!check_vector(m, "fmi3GetContinuousStateDerivatives", derivatives, nContinuousStates, n_states))
        return fmi3Error;
    return (fmi3Status)fmi2GetReal(m, DERIVATIVE_VRS, nContinuousStates, derivatives);
}

/* FMI 3.0 allows the nominals in Initialization Mode, FMI 2.0 in Instantiated: the same values. */
fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance instance, fmi3Float64 nominals[], size_t nContinuousStates) {
    BEGIN_FMI3_FUNCTION(fmi3GetNominalsOfContinuousStates);
    if (!check_vector(m, "fmi3GetNominalsOfContinuousStates", nominals, nContinuousStates, n_states)) return fmi3Error;
    state_nominals(nominals, nContinuousStates);
    return fmi3OK;
}

fmi3Status fmi3GetEventIndicators(fmi3Instance instance, fmi3Float64 eventIndicators[], size_t nEventIndicators) {
    BEGIN_FMI3_FUNCTION(fmi3GetEventIndicators);
    return (fmi3Status)fmi2GetEventIndicators(m, eventIndicators, nEventIndicators);
}

fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time) {
    BEGIN_FMI3_FUNCTION(fmi3SetTime);
    return (fmi3Status)fmi2SetTime(m, time);
}

fmi3Status fmi3SetContinuousStates(fmi3Instance instance, const fmi3Float64 continuousStates[],
                                   size_t nContinuousStates) {
    BEGIN_FMI3_FUNCTION(fmi3SetContinuousStates);
    return (fmi3Status)fmi2SetContinuousStates(m, continuousStates, nContinuousStates);
}

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean *enterEventMode, fmi3Boolean *terminateSimulation) {
    BEGIN_FMI3_FUNCTION(fmi3CompletedIntegratorStep);
    fmi2Boolean enter = fmi2False, terminate = fmi2False;
    fmi2Status status;
    if (!enterEventMode || !terminateSimulation) {
        fmu_error(m, "fmi3CompletedIntegratorStep: NULL pointer for enterEventMode or terminateSimulation");
        return fmi3Error;
    }
    status = fmi2CompletedIntegratorStep(m, noSetFMUStatePriorToCurrentPoint, &enter, &terminate);
    *enterEventMode = enter != fmi2False;
    *terminateSimulation = terminate != fmi2False;
    return (fmi3Status)status;
}

/* A Co-Simulation instance has no event mode (hasEventMode is false); a Model Exchange one enters
 * it from Continuous-Time Mode. */
fmi3Status fmi3EnterEventMode(fmi3Instance instance) {
    if (instance && ((ModelInstance *)instance)->type == fmi2CoSimulation)
        return refuse(instance, "fmi3EnterEventMode", "hasEventMode is false: the FMU has no event mode");
    BEGIN_FMI3_FUNCTION(fmi3EnterEventMode);
    return (fmi3Status)fmi2EnterEventMode(m);
}

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *discreteStatesNeedUpdate,
                                    fmi3Boolean *terminateSimulation, fmi3Boolean *nominalsOfContinuousStatesChanged,
                                    fmi3Boolean *valuesOfContinuousStatesChanged, fmi3Boolean *nextEventTimeDefined,
                                    fmi3Float64 *nextEventTime) {
    BEGIN_FMI3_FUNCTION(fmi3UpdateDiscreteStates);
    fmi2EventInfo info;
    fmi2Status status;
    if (!discreteStatesNeedUpdate || !terminateSimulation || !nominalsOfContinuousStatesChanged ||
        !valuesOfContinuousStatesChanged || !nextEventTimeDefined || !nextEventTime) {
        fmu_error(m, "fmi3UpdateDiscreteStates: NULL pointer among its six results");
        return fmi3Error;
    }
    status = fmi2NewDiscreteStates(m, &info);
    if (status != fmi2OK) return (fmi3Status)status;
    *discreteStatesNeedUpdate = info.newDiscreteStatesNeeded != fmi2False;
    *terminateSimulation = info.terminateSimulation != fmi2False;
    *nominalsOfContinuousStatesChanged = info.nominalsOfContinuousStatesChanged != fmi2False;
    *valuesOfContinuousStatesChanged = info.valuesOfContinuousStatesChanged != fmi2False;
    *nextEventTimeDefined = info.nextEventTimeDefined != fmi2False;
    *nextEventTime = info.nextEventTime;
    return fmi3OK;
}

fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance) {
    BEGIN_FMI3_FUNCTION(fmi3EnterContinuousTimeMode);
    return (fmi3Status)fmi2EnterContinuousTimeMode(m);
}

/* -------------------------------------------------------------- what these FMUs do not offer */

/* A refused function ignores its arguments beyond the instance, whatever they are. */
#if defined(__GNUC__)
#pragma GCC diagnostic ignored "-Wunused-parameter"
#endif

#define NO_EVENT_MODE   "hasEventMode is false: the FMU has no event mode"
#define NO_CLOCKS       "the FMU has no clocks"
#define NO_DERIVATIVES  "providesDirectionalDerivatives and providesAdjointDerivatives are false"
#define NO_DEPENDENCIES "providesPerElementDependencies is false: the dependencies are in modelDescription.xml"
#define NO_STRUCTURAL   "the FMU has no structural parameters, so no configuration mode"

/* Value types of FMI 3.0 that no variable of these FMUs has: an empty call is fine, any value
 * reference is unknown. */
static fmi3Status no_variables_of_type(fmi3Instance instance, const char *function, const char *type,
                                       const fmi3ValueReference vr[], size_t nvr) {
    ModelInstance *m = instance;
    if (!m) return fmi3Error;
    importer_of(m)->function = function;
    if (nvr == 0) return fmi3OK;
    fmu_error(m, "%s: value reference %u is not a %s variable of %s (it has none)", function, vr ? vr[0] : 0u, type,
              MODEL_NAME);
    return fmi3Error;
}

#define NO_VARIABLES_OF_TYPE(T, CType)                                                                            \
    fmi3Status fmi3Get##T(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, CType values[],       \
                          size_t nValues) {                                                                       \
        return no_variables_of_type(instance, "fmi3Get" #T, #T, vr, nvr);                                         \
    }                                                                                                             \
    fmi3Status fmi3Set##T(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, const CType values[], \
                          size_t nValues) {                                                                       \
        return no_variables_of_type(instance, "fmi3Set" #T, #T, vr, nvr);                                         \
    }

NO_VARIABLES_OF_TYPE(Float32, fmi3Float32)
NO_VARIABLES_OF_TYPE(Int8, fmi3Int8)
NO_VARIABLES_OF_TYPE(UInt8, fmi3UInt8)
NO_VARIABLES_OF_TYPE(Int16, fmi3Int16)
NO_VARIABLES_OF_TYPE(UInt16, fmi3UInt16)
NO_VARIABLES_OF_TYPE(UInt32, fmi3UInt32)
NO_VARIABLES_OF_TYPE(Int64, fmi3Int64)
NO_VARIABLES_OF_TYPE(UInt64, fmi3UInt64)

fmi3Status fmi3GetBinary(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, size_t valueSizes[],
                         fmi3Binary values[], size_t nValues) {
    return no_variables_of_type(instance, "fmi3GetBinary", "Binary", vr, nvr);
}

fmi3Status fmi3SetBinary(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, const size_t valueSizes[],
                         const fmi3Binary values[], size_t nValues) {
    return no_variables_of_type(instance, "fmi3SetBinary", "Binary", vr, nvr);
}

fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance instance, fmi3ValueReference valueReference,
                                               size_t *nDependencies) {
    return refuse(instance, "fmi3GetNumberOfVariableDependencies", NO_DEPENDENCIES);
}

fmi3Status fmi3GetVariableDependencies(fmi3Instance instance, fmi3ValueReference dependent,
                                       size_t elementIndicesOfDependent[], fmi3ValueReference independents[],
                                       size_t elementIndicesOfIndependents[], fmi3DependencyKind dependencyKinds[],
                                       size_t nDependencies) {
    return refuse(instance, "fmi3GetVariableDependencies", NO_DEPENDENCIES);
}

fmi3Status fmi3GetDirectionalDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns,
                                        const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[],
                                        size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity) {
    return refuse(instance, "fmi3GetDirectionalDerivative", NO_DERIVATIVES);
}

fmi3Status fmi3GetAdjointDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns,
                                    const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[],
                                    size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity) {
    return refuse(instance, "fmi3GetAdjointDerivative", NO_DERIVATIVES);
}

fmi3Status fmi3EnterConfigurationMode(fmi3Instance instance) {
    return refuse(instance, "fmi3EnterConfigurationMode", NO_STRUCTURAL);
}

fmi3Status fmi3ExitConfigurationMode(fmi3Instance instance) {
    return refuse(instance, "fmi3ExitConfigurationMode", NO_STRUCTURAL);
}

/* An FMI 3.0 function on clocks (the instance, the clocks' value references and their number, then
 * `...`: its arrays) that the build refuses in every state, `why` in the log line. */
#define REFUSED_CLOCK_FUNCTION(function, why, ...)                                                       \
    fmi3Status function(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, __VA_ARGS__) { \
        return refuse(instance, #function, why);                                                         \
    }

/* The clock functions that every build refuses: reading an interval or a shift as a fraction
 * (`why_fraction`) and setting an interval or a shift (`why_set`). A build without clocks refuses
 * them for that; the Scheduled Execution build (fmi3_scheduled.c) has clocks, constant ones whose
 * intervals and shifts are decimals. */
#define REFUSED_CLOCK_FUNCTIONS(why_fraction, why_set)                                                             \
    REFUSED_CLOCK_FUNCTION(fmi3GetIntervalFraction, why_fraction, fmi3UInt64 counters[], fmi3UInt64 resolutions[], \
                           fmi3IntervalQualifier qualifiers[])                                                     \
    REFUSED_CLOCK_FUNCTION(fmi3GetShiftFraction, why_fraction, fmi3UInt64 counters[], fmi3UInt64 resolutions[])    \
    REFUSED_CLOCK_FUNCTION(fmi3SetIntervalDecimal, why_set, const fmi3Float64 intervals[])                         \
    REFUSED_CLOCK_FUNCTION(fmi3SetIntervalFraction, why_set, const fmi3UInt64 counters[],                          \
                           const fmi3UInt64 resolutions[])                                                         \
    REFUSED_CLOCK_FUNCTION(fmi3SetShiftDecimal, why_set, const fmi3Float64 shifts[])                               \
    REFUSED_CLOCK_FUNCTION(fmi3SetShiftFraction, why_set, const fmi3UInt64 counters[], const fmi3UInt64 resolutions[])

#ifndef FMI3_SCHEDULED_EXECUTION /* that build's clock functions are in fmi3_scheduled.c */
fmi3Status fmi3GetClock(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, fmi3Clock values[]) {
    return no_variables_of_type(instance, "fmi3GetClock", "Clock", vr, nvr);
}

fmi3Status fmi3SetClock(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, const fmi3Clock values[]) {
    return no_variables_of_type(instance, "fmi3SetClock", "Clock", vr, nvr);
}

REFUSED_CLOCK_FUNCTION(fmi3GetIntervalDecimal, NO_CLOCKS, fmi3Float64 intervals[], fmi3IntervalQualifier qualifiers[])
REFUSED_CLOCK_FUNCTION(fmi3GetShiftDecimal, NO_CLOCKS, fmi3Float64 shifts[])
REFUSED_CLOCK_FUNCTIONS(NO_CLOCKS, NO_CLOCKS)

fmi3Status fmi3ActivateModelPartition(fmi3Instance instance, fmi3ValueReference clockReference,
                                      fmi3Float64 activationTime) {
    return refuse(instance, "fmi3ActivateModelPartition", NO_CLOCKS);
}
#endif

fmi3Status fmi3EnterStepMode(fmi3Instance instance) { return refuse(instance, "fmi3EnterStepMode", NO_EVENT_MODE); }

fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance instance) {
    return refuse(instance, "fmi3EvaluateDiscreteStates", NO_EVENT_MODE);
}

fmi3Status fmi3GetOutputDerivatives(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                    const fmi3Int32 orders[], fmi3Float64 values[], size_t nValues) {
    return refuse(instance, "fmi3GetOutputDerivatives", "maxOutputDerivativeOrder is 0");
}
/* ---------------------------------------------------------------------------- scheduled execution */

#ifdef FMI3_SCHEDULED_EXECUTION
#include "fmi3_scheduled.c"
#endif
