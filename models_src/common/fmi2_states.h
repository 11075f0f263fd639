/* The FMI 2.0 state machines, Co-Simulation (section 4.2.4) and Model Exchange (section 3.2.3), as one
 * table: the states an instance can be in, and for every fmi2 function that takes an instance the
 * states in which it may be called. A row is the union of the function's rows in the two standard
 * tables: stepComplete belongs to Co-Simulation instances only, eventMode and continuousTimeMode to
 * Model Exchange instances only, so the union allows nothing either table forbids, except in the
 * states both share; the few functions of one interface whose rows hold shared states (the status
 * inquiries, the state-vector getters) also check the instance's interface.
 *
 * fmi2_layer.c refuses a call outside its row (BEGIN_FUNCTION), and tests/fmu/test_fmi_robustness.py
 * reads this file and checks every row against the standard's table written out there, so keep the
 * plain form: one `#define MASK_<function> <states>` per row, states joined with `|`.
 *
 * doStep is synchronous, so the standard's states stepInProgress, stepFailed and stepCanceled never
 * occur. Not in the table: fmi2Instantiate (there is no instance yet), fmi2FreeInstance (allowed in
 * every state, and it returns no status), fmi2CancelStep and the derivative functions (refused in
 * every state: no step is ever pending, and their capability flags are false).
 * Model Exchange columns absent here: fatal (never entered: every failure is recoverable by fmi2Reset).
 */
#ifndef FMI2_STATES_H
#define FMI2_STATES_H

/* The states (STATE_*) are the core's (fmu_core.h), under FMI 2.0's names. */

#define ANY_STATE                                                                                       \
    (STATE_INSTANTIATED | STATE_INITIALIZATION | STATE_STEP_COMPLETE | STATE_TERMINATED | STATE_ERROR | \
     STATE_EVENT_MODE | STATE_CONTINUOUS_TIME_MODE)
/* values can be read once initialization has begun, also after a failure (for debugging) */
#define GET_STATES                                                                                    \
    (STATE_INITIALIZATION | STATE_STEP_COMPLETE | STATE_TERMINATED | STATE_ERROR | STATE_EVENT_MODE | \
     STATE_CONTINUOUS_TIME_MODE)
/* which variable may be set in which of these states: the tables' footnotes, in fmu_core.c (settable) */
#define SET_STATES \
    (STATE_INSTANTIATED | STATE_INITIALIZATION | STATE_STEP_COMPLETE | STATE_EVENT_MODE | STATE_CONTINUOUS_TIME_MODE)
/* the state vector's getters: after initialization has begun (its nominals: from instantiation on) */
#define STATE_VECTOR_STATES \
    (STATE_INITIALIZATION | STATE_EVENT_MODE | STATE_CONTINUOUS_TIME_MODE | STATE_TERMINATED | STATE_ERROR)
/* the status inquiries belong to stepComplete and terminated (and the states that never occur) */
#define STATUS_STATES (STATE_STEP_COMPLETE | STATE_TERMINATED)

#define MASK_fmi2SetDebugLogging         ANY_STATE
#define MASK_fmi2SetupExperiment         STATE_INSTANTIATED
#define MASK_fmi2EnterInitializationMode STATE_INSTANTIATED
#define MASK_fmi2ExitInitializationMode  STATE_INITIALIZATION
#define MASK_fmi2Terminate               (STATE_STEP_COMPLETE | STATE_EVENT_MODE | STATE_CONTINUOUS_TIME_MODE)
#define MASK_fmi2Reset                   ANY_STATE
#define MASK_fmi2GetReal                 GET_STATES
#define MASK_fmi2GetInteger              GET_STATES
#define MASK_fmi2GetBoolean              GET_STATES
#define MASK_fmi2GetString               GET_STATES
#define MASK_fmi2SetReal                 SET_STATES
#define MASK_fmi2SetInteger              SET_STATES
#define MASK_fmi2SetBoolean              SET_STATES
#define MASK_fmi2SetString               SET_STATES
#define MASK_fmi2GetFMUstate             ANY_STATE
#define MASK_fmi2SetFMUstate             ANY_STATE
#define MASK_fmi2FreeFMUstate            ANY_STATE
#define MASK_fmi2SerializedFMUstateSize  ANY_STATE
#define MASK_fmi2SerializeFMUstate       ANY_STATE
#define MASK_fmi2DeSerializeFMUstate     ANY_STATE
#define MASK_fmi2DoStep                  STATE_STEP_COMPLETE
#define MASK_fmi2GetStatus               STATUS_STATES
#define MASK_fmi2GetRealStatus           STATUS_STATES
#define MASK_fmi2GetIntegerStatus        STATUS_STATES
#define MASK_fmi2GetBooleanStatus        STATUS_STATES
#define MASK_fmi2GetStringStatus         STATUS_STATES
#define MASK_fmi2SetTime                 (STATE_EVENT_MODE | STATE_CONTINUOUS_TIME_MODE)
#define MASK_fmi2SetContinuousStates     STATE_CONTINUOUS_TIME_MODE
#define MASK_fmi2EnterEventMode          (STATE_EVENT_MODE | STATE_CONTINUOUS_TIME_MODE)
#define MASK_fmi2NewDiscreteStates       STATE_EVENT_MODE
#define MASK_fmi2EnterContinuousTimeMode STATE_EVENT_MODE
#define MASK_fmi2CompletedIntegratorStep STATE_CONTINUOUS_TIME_MODE
#define MASK_fmi2GetDerivatives          (STATE_EVENT_MODE | STATE_CONTINUOUS_TIME_MODE | STATE_TERMINATED | STATE_ERROR)
#define MASK_fmi2GetEventIndicators      STATE_VECTOR_STATES
#define MASK_fmi2GetContinuousStates     STATE_VECTOR_STATES
#define MASK_fmi2GetNominalsOfContinuousStates \
    (STATE_INSTANTIATED | STATE_EVENT_MODE | STATE_CONTINUOUS_TIME_MODE | STATE_TERMINATED | STATE_ERROR)

#endif
