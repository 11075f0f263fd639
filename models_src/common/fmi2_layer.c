/* Every FMI 2.0 entry point, Co-Simulation and Model Exchange, once, for all MRobot FMUs: a thin
 * translation over the version-neutral core (fmu_core.h), which holds the instance, value access
 * checked against the generated variable table, the step transaction with its rollback, FMU states
 * with serialization, and logging. Model Exchange is offered by the models whose variables.toml
 * declares it (MODEL_EXCHANGE in variables.h), with the events of a model that has them (event
 * indicators, time events, the event update: fmu_instance.h).
 *
 * Which call is allowed in which state is the table of FMI 2.0 sections 4.2.4 and 3.2.3, kept in
 * fmi2_states.h: every entry point begins with BEGIN_FUNCTION, which checks the function's row and
 * names the call for the core's log lines. tests/fmu/test_fmi_robustness.py checks that table against the
 * standard's and every entry point against it. The errors are the core's (fmu_core.h): a refused
 * argument changes nothing; a failure of the model in a step rolls the values back to the last
 * successful communication point and enters the error state, from which only fmi2Reset,
 * fmi2SetFMUstate or fmi2FreeInstance lead out.
 */
#include <string.h>

#include "fmi2Functions.h"
#include "fmu_core.h"
#include "fmi2_states.h"

/* The core's status and interface numbers are FMI 2.0's, so they convert by a cast. */
typedef char status_numbers_are_fmi2s[(FMU_OK == (int)fmi2OK && FMU_WARNING == (int)fmi2Warning &&
                                       FMU_DISCARD == (int)fmi2Discard && FMU_ERROR == (int)fmi2Error &&
                                       FMU_FATAL == (int)fmi2Fatal)
                                          ? 1
                                          : -1];
typedef char interface_numbers_are_fmi2s
    [(FMU_MODEL_EXCHANGE == (int)fmi2ModelExchange && FMU_CO_SIMULATION == (int)fmi2CoSimulation) ? 1 : -1];
/* and so are its value types */
typedef char
    value_types_are_fmi2s[(sizeof(fmi2Real) == sizeof(double) && sizeof(fmi2Integer) == sizeof(int) &&
                           sizeof(fmi2Boolean) == sizeof(int) && sizeof(fmi2ValueReference) == sizeof(unsigned))
                              ? 1
                              : -1];

static const char *fmi2_reference(const ModelInstance *m) {
    (void)m;
    return "FMI 2.0, section 4.2.4";
}

static const FmuStateMachine FMI2_STATE_MACHINE = {"state ", NULL, fmi2_reference};

/* The first line of every entry point that takes an instance `c`: names it `m`, and refuses the
 * call (fmi2Error, with a log line naming the function and the state) unless the function's row of
 * the state table (MASK_<function> in fmi2_states.h) holds the instance's state. */
#define BEGIN_FUNCTION(function)                 \
    ModelInstance *const m = (ModelInstance *)c; \
    if (!fmu_begin(m, MASK_##function, #function, &FMI2_STATE_MACHINE)) return fmi2Error

/* The core's logger: the importer's, which takes the message as a format string (the core has
 * replaced every '%'). */
static void log_to_importer(const FmuCallbacks *cb, const char *instance_name, FmuStatus status, const char *category,
                            const char *message) {
    const fmi2CallbackLogger logger = (fmi2CallbackLogger)cb->importer_logger;
    logger(cb->environment, instance_name, (fmi2Status)status, category, message);
}

/* ------------------------------------------------------------------------- inquiry, instantiation */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    BEGIN_FUNCTION(fmi2SetDebugLogging);
    return (fmi2Status)fmu_set_debug_logging(m, loggingOn, nCategories, categories);
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
    FmuCallbacks cb;
    (void)visible;
    memset(&cb, 0, sizeof cb);
    if (functions) {
        cb.log = functions->logger ? log_to_importer : NULL;
        cb.importer_logger = (void (*)(void))functions->logger;
        cb.environment = functions->componentEnvironment;
        cb.allocate = functions->allocateMemory;
        cb.free = functions->freeMemory;
    }
    return fmu_instantiate("fmi2Instantiate", &cb, (FmuInterface)fmuType, instanceName, fmuGUID, fmuResourceLocation,
                           loggingOn);
}

void fmi2FreeInstance(fmi2Component c) { fmu_free_instance(c); }

/* --------------------------------------------------------------------------------- initialization */

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance, fmi2Real startTime,
                               fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    BEGIN_FUNCTION(fmi2SetupExperiment);
    (void)toleranceDefined;
    (void)tolerance;
    return (fmi2Status)fmu_setup_experiment(m, startTime, stopTimeDefined, stopTime);
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    BEGIN_FUNCTION(fmi2EnterInitializationMode);
    return (fmi2Status)fmu_enter_initialization(m);
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    BEGIN_FUNCTION(fmi2ExitInitializationMode);
    return (fmi2Status)fmu_exit_initialization(m);
}

fmi2Status fmi2Terminate(fmi2Component c) {
    BEGIN_FUNCTION(fmi2Terminate);
    return (fmi2Status)fmu_terminate(m);
}

fmi2Status fmi2Reset(fmi2Component c) {
    BEGIN_FUNCTION(fmi2Reset);
    return (fmi2Status)fmu_reset(m);
}

/* ----------------------------------------------------------------------------------- get and set */

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
    BEGIN_FUNCTION(fmi2GetReal);
    return (fmi2Status)fmu_get_reals(m, vr, nvr, value);
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[]) {
    BEGIN_FUNCTION(fmi2GetInteger);
    return (fmi2Status)fmu_get_integers(m, vr, nvr, value);
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[]) {
    BEGIN_FUNCTION(fmi2GetBoolean);
    return (fmi2Status)fmu_get_booleans(m, vr, nvr, value);
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[]) {
    BEGIN_FUNCTION(fmi2GetString);
    return (fmi2Status)fmu_get_strings(m, vr, nvr, value);
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
    BEGIN_FUNCTION(fmi2SetReal);
    return (fmi2Status)fmu_set_reals(m, vr, nvr, value);
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[]) {
    BEGIN_FUNCTION(fmi2SetInteger);
    return (fmi2Status)fmu_set_integers(m, vr, nvr, value);
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[]) {
    BEGIN_FUNCTION(fmi2SetBoolean);
    return (fmi2Status)fmu_set_booleans(m, vr, nvr, value);
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[]) {
    BEGIN_FUNCTION(fmi2SetString);
    return (fmi2Status)fmu_set_strings(m, vr, nvr, value);
}

/* ------------------------------------------------------------------------------------- FMU states */

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *state) {
    BEGIN_FUNCTION(fmi2GetFMUstate);
    return (fmi2Status)fmu_get_snapshot(m, state);
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate state) {
    BEGIN_FUNCTION(fmi2SetFMUstate);
    return (fmi2Status)fmu_set_snapshot(m, state);
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *state) {
    BEGIN_FUNCTION(fmi2FreeFMUstate);
    return (fmi2Status)fmu_free_snapshot(m, state);
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate state, size_t *size) {
    BEGIN_FUNCTION(fmi2SerializedFMUstateSize);
    return (fmi2Status)fmu_serialized_size(m, state, size);
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate state, fmi2Byte bytes[], size_t size) {
    BEGIN_FUNCTION(fmi2SerializeFMUstate);
    return (fmi2Status)fmu_serialize(m, state, bytes, size);
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte bytes[], size_t size, fmi2FMUstate *state) {
    BEGIN_FUNCTION(fmi2DeSerializeFMUstate);
    return (fmi2Status)fmu_deserialize(m, bytes, size, state);
}

/* ---------------------------------------------------------------------------------- co-simulation */

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    BEGIN_FUNCTION(fmi2DoStep);
    FmuStatus status;
    (void)noSetFMUStatePriorToCurrentPoint;
    status = fmu_do_step(m, currentCommunicationPoint, communicationStepSize);
    /* the model ended the simulation in this step: fmi2Discard, with fmi2Terminated true and the time
     * reached as fmi2LastSuccessfulTime (FMI 2.0, section 4.2.3) */
    if ((status == FMU_OK || status == FMU_WARNING) && fmu_termination_requested(m)) return fmi2Discard;
    return (fmi2Status)status;
}

/* The functions of capabilities these FMUs do not have: refused in every state, with the line of
 * the capability table (capabilities.h) saying which capability flag of modelDescription.xml is false. */
#if defined(__GNUC__)
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wunused-parameter"
#endif
FMU_REFUSED_FUNCTION(fmi2Status, fmi2CancelStep, fmi2Component instance)
FMU_REFUSED_FUNCTION(fmi2Status, fmi2SetRealInputDerivatives, fmi2Component instance, const fmi2ValueReference vr[],
                     size_t nvr, const fmi2Integer order[], const fmi2Real value[])
FMU_REFUSED_FUNCTION(fmi2Status, fmi2GetRealOutputDerivatives, fmi2Component instance, const fmi2ValueReference vr[],
                     size_t nvr, const fmi2Integer order[], fmi2Real value[])
FMU_REFUSED_FUNCTION(fmi2Status, fmi2GetDirectionalDerivative, fmi2Component instance,
                     const fmi2ValueReference vUnknown[], size_t nUnknown, const fmi2ValueReference vKnown[],
                     size_t nKnown, const fmi2Real dvKnown[], fmi2Real dvUnknown[])
#if defined(__GNUC__)
#pragma GCC diagnostic pop
#endif

/* The status inquiries, after their state check. doStep is synchronous, so the only status there
 * is to report is fmi2LastSuccessfulTime and fmi2Terminated (has the model ended the simulation?); any other kind is
 * fmi2Discard, "the slave cannot give this status" (FMI 2.0, 4.2.3), with a log line. */
static fmi2Status status_inquiry(const ModelInstance *m, fmi2StatusKind s, int available, const void *value) {
    if (!fmu_of_interface(m, FMU_CO_SIMULATION)) return fmi2Error;
    if (!value) {
        fmu_error(m, "%s: NULL value pointer", fmu_function(m));
        return fmi2Error;
    }
    if (!available) {
        fmu_log(m, FMU_DISCARD, LOG_ERROR, "%s: status kind %d is not available (no asynchronous doStep)",
                fmu_function(m), (int)s);
        return fmi2Discard;
    }
    return fmi2OK;
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    BEGIN_FUNCTION(fmi2GetStatus);
    return status_inquiry(m, s, 0, value);
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    BEGIN_FUNCTION(fmi2GetRealStatus);
    fmi2Status status = status_inquiry(m, s, s == fmi2LastSuccessfulTime, value);
    if (status == fmi2OK) *value = m->data.time;
    return status;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    BEGIN_FUNCTION(fmi2GetIntegerStatus);
    return status_inquiry(m, s, 0, value);
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    BEGIN_FUNCTION(fmi2GetBooleanStatus);
    fmi2Status status = status_inquiry(m, s, s == fmi2Terminated, value);
    if (status == fmi2OK) *value = fmu_termination_requested(m) ? fmi2True : fmi2False;
    return status;
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    BEGIN_FUNCTION(fmi2GetStringStatus);
    return status_inquiry(m, s, 0, value);
}

/* --------------------------------------------------------------------------------- model exchange */

fmi2Status fmi2SetTime(fmi2Component c, fmi2Real time) {
    BEGIN_FUNCTION(fmi2SetTime);
    return (fmi2Status)fmu_set_time(m, time);
}

fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx) {
    BEGIN_FUNCTION(fmi2SetContinuousStates);
    return (fmi2Status)fmu_set_continuous_states(m, x, nx);
}

fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx) {
    BEGIN_FUNCTION(fmi2GetContinuousStates);
    return (fmi2Status)fmu_get_continuous_states(m, x, nx);
}

fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real derivatives[], size_t nx) {
    BEGIN_FUNCTION(fmi2GetDerivatives);
    return (fmi2Status)fmu_get_derivatives(m, derivatives, nx);
}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x_nominal[], size_t nx) {
    BEGIN_FUNCTION(fmi2GetNominalsOfContinuousStates);
    return (fmi2Status)fmu_get_nominals(m, x_nominal, nx);
}

fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real eventIndicators[], size_t ni) {
    BEGIN_FUNCTION(fmi2GetEventIndicators);
    return (fmi2Status)fmu_get_event_indicators(m, eventIndicators, ni);
}

fmi2Status fmi2EnterEventMode(fmi2Component c) {
    BEGIN_FUNCTION(fmi2EnterEventMode);
    return (fmi2Status)fmu_enter_event_mode(m);
}

/* The model's event update (fmu_update_discrete_states): one call ends the event iteration. */
fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *eventInfo) {
    BEGIN_FUNCTION(fmi2NewDiscreteStates);
    FmuEventUpdate update;
    FmuStatus status;
    if (!eventInfo) {
        fmu_error(m, "fmi2NewDiscreteStates: NULL eventInfo");
        return fmi2Error;
    }
    status = fmu_update_discrete_states(m, &update);
    if (status != FMU_OK) return (fmi2Status)status;
    memset(eventInfo, 0, sizeof *eventInfo);
    eventInfo->newDiscreteStatesNeeded = fmi2False;
    eventInfo->terminateSimulation = fmu_termination_requested(m) ? fmi2True : fmi2False;
    eventInfo->nominalsOfContinuousStatesChanged = fmi2False;
    eventInfo->valuesOfContinuousStatesChanged = update.states_changed ? fmi2True : fmi2False;
    eventInfo->nextEventTimeDefined = update.next_event_time_defined ? fmi2True : fmi2False;
    eventInfo->nextEventTime = update.next_event_time_defined ? update.next_event_time : 0.0;
    return fmi2OK;
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c) {
    BEGIN_FUNCTION(fmi2EnterContinuousTimeMode);
    return (fmi2Status)fmu_enter_continuous_time_mode(m);
}

/* A step event where the model asks for one (model_completed_integrator_step); none otherwise. */
fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi2Boolean *enterEventMode, fmi2Boolean *terminateSimulation) {
    BEGIN_FUNCTION(fmi2CompletedIntegratorStep);
    (void)noSetFMUStatePriorToCurrentPoint;
    int enter_event_mode;
    FmuStatus status;
    if (!enterEventMode || !terminateSimulation) {
        fmu_error(m, "fmi2CompletedIntegratorStep: NULL enterEventMode or terminateSimulation");
        return fmi2Error;
    }
    status = fmu_completed_integrator_step(m, &enter_event_mode);
    *enterEventMode = enter_event_mode ? fmi2True : fmi2False;
    *terminateSimulation = fmi2False;
    return (fmi2Status)status;
}
