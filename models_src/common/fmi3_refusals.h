/* What this FMI 3.0 build offers: for each fmi3 function whose presence depends on a capability,
 * FMI3_OFFERS_<function> (1: offered, 0: refused in every state) and FMI3_REFUSAL_<function>, the
 * line's reason when refused, naming the capability flag of modelDescription.xml that is false.
 * fmi3_layer.c and fmi3_scheduled.c define each of these functions once and begin it with
 * REFUSE_UNLESS_OFFERED (fmi3_layer.h), or define it with FMU_REFUSED_FUNCTION when every build
 * refuses it.
 */
#ifndef FMI3_REFUSALS_H
#define FMI3_REFUSALS_H

#define FMI3_NO_EVENT_MODE       "hasEventMode is false: the FMU has no event mode"
#define FMI3_NO_CLOCKS           "the FMU has no clocks"
#define FMI3_NOT_SCHEDULED(what) "this FMU offers Scheduled Execution only: " what " is not offered"

/* refused by every build */
#define FMI3_REFUSAL_fmi3EnterStepMode          FMI3_NO_EVENT_MODE
#define FMI3_REFUSAL_fmi3EvaluateDiscreteStates FMI3_NO_EVENT_MODE
#define FMI3_REFUSAL_fmi3GetOutputDerivatives   "maxOutputDerivativeOrder is 0"
#define FMI3_REFUSAL_fmi3GetDirectionalDerivative \
    "providesDirectionalDerivatives and providesAdjointDerivatives are false"
#define FMI3_REFUSAL_fmi3GetAdjointDerivative FMI3_REFUSAL_fmi3GetDirectionalDerivative
#define FMI3_REFUSAL_fmi3GetNumberOfVariableDependencies \
    "providesPerElementDependencies is false: the dependencies are in modelDescription.xml"
#define FMI3_REFUSAL_fmi3GetVariableDependencies FMI3_REFUSAL_fmi3GetNumberOfVariableDependencies
#define FMI3_REFUSAL_fmi3EnterConfigurationMode  "the FMU has no structural parameters, so no configuration mode"
#define FMI3_REFUSAL_fmi3ExitConfigurationMode   FMI3_REFUSAL_fmi3EnterConfigurationMode
/* arguments of fmi3InstantiateCoSimulation refused by every build */
#define FMI3_REFUSAL_EVENT_MODE_USED        "hasEventMode is false"
#define FMI3_REFUSAL_INTERMEDIATE_VARIABLES "providesIntermediateUpdate is false"
/* Co-Simulation instances only */
#define FMI3_REFUSAL_fmi3EnterEventMode_CO_SIMULATION FMI3_NO_EVENT_MODE

#ifdef MODEL_EXCHANGE
#define FMI3_OFFERS_fmi3InstantiateModelExchange  1
#define FMI3_REFUSAL_fmi3InstantiateModelExchange ""
#else
#define FMI3_OFFERS_fmi3InstantiateModelExchange 0
#define FMI3_REFUSAL_fmi3InstantiateModelExchange \
    MODEL_NAME " offers Co-Simulation only: its modelDescription.xml has no <ModelExchange>"
#endif

#ifdef FMI3_SCHEDULED_EXECUTION
#define FMI3_OFFERS_fmi3InstantiateCoSimulation        0
#define FMI3_REFUSAL_fmi3InstantiateCoSimulation       FMI3_NOT_SCHEDULED("Co-Simulation")
#define FMI3_OFFERS_fmi3InstantiateScheduledExecution  1
#define FMI3_REFUSAL_fmi3InstantiateScheduledExecution ""
#define FMI3_OFFERS_fmi3DoStep                         0
#define FMI3_REFUSAL_fmi3DoStep                        FMI3_NOT_SCHEDULED("Co-Simulation") "; fmi3ActivateModelPartition"
#define FMI3_OFFERS_fmi3ActivateModelPartition         1
#define FMI3_REFUSAL_fmi3ActivateModelPartition        ""
#define FMI3_OFFERS_fmi3GetIntervalDecimal             1
#define FMI3_REFUSAL_fmi3GetIntervalDecimal            ""
#define FMI3_OFFERS_fmi3GetShiftDecimal                1
#define FMI3_REFUSAL_fmi3GetShiftDecimal               ""
/* Get and set Clock: refused in every state (rather than "no variables of that type") */
#define FMI3_OFFERS_fmi3GetClock  0
#define FMI3_REFUSAL_fmi3GetClock "the FMU has no output clocks; its input clocks are not read"
#define FMI3_OFFERS_fmi3SetClock  0
#define FMI3_REFUSAL_fmi3SetClock \
    "not in Scheduled Execution (FMI 3.0, section 2.2.9): fmi3ActivateModelPartition activates a clock"
#define FMI3_CONSTANT_CLOCKS "the clocks are constant: intervals and shifts are those of modelDescription.xml"
#define FMI3_NO_FRACTIONS    "supportsFraction is false: fmi3GetIntervalDecimal and fmi3GetShiftDecimal give them"
#else
#define FMI3_OFFERS_fmi3InstantiateCoSimulation        1
#define FMI3_REFUSAL_fmi3InstantiateCoSimulation       ""
#define FMI3_OFFERS_fmi3InstantiateScheduledExecution  0
#define FMI3_REFUSAL_fmi3InstantiateScheduledExecution MODEL_NAME " is a Co-Simulation FMU only"
#define FMI3_OFFERS_fmi3DoStep                         1
#define FMI3_REFUSAL_fmi3DoStep                        ""
#define FMI3_OFFERS_fmi3ActivateModelPartition         0
#define FMI3_REFUSAL_fmi3ActivateModelPartition        FMI3_NO_CLOCKS
#define FMI3_OFFERS_fmi3GetIntervalDecimal             0
#define FMI3_REFUSAL_fmi3GetIntervalDecimal            FMI3_NO_CLOCKS
#define FMI3_OFFERS_fmi3GetShiftDecimal                0
#define FMI3_REFUSAL_fmi3GetShiftDecimal               FMI3_NO_CLOCKS
/* Get and set Clock: no variables of that type (an empty call is fine) */
#define FMI3_OFFERS_fmi3GetClock                       1
#define FMI3_REFUSAL_fmi3GetClock                      ""
#define FMI3_OFFERS_fmi3SetClock                       1
#define FMI3_REFUSAL_fmi3SetClock                      ""
#define FMI3_CONSTANT_CLOCKS                           FMI3_NO_CLOCKS
#define FMI3_NO_FRACTIONS                              FMI3_NO_CLOCKS
#endif

/* the clock functions refused by every build: fractions, and setting intervals or shifts */
#define FMI3_REFUSAL_fmi3GetIntervalFraction FMI3_NO_FRACTIONS
#define FMI3_REFUSAL_fmi3GetShiftFraction    FMI3_NO_FRACTIONS
#define FMI3_REFUSAL_fmi3SetIntervalDecimal  FMI3_CONSTANT_CLOCKS
#define FMI3_REFUSAL_fmi3SetIntervalFraction FMI3_CONSTANT_CLOCKS
#define FMI3_REFUSAL_fmi3SetShiftDecimal     FMI3_CONSTANT_CLOCKS
#define FMI3_REFUSAL_fmi3SetShiftFraction    FMI3_CONSTANT_CLOCKS

#endif
