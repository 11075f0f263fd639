/* The contract between the FMU core (fmu_core.c, under the FMI 2.0 and 3.0 layers) and one model's
 * equations, in the core's own types (fmu_core.h): the model knows no FMI version.
 *
 * The core owns the state machine, logging, value access, the step transaction and FMU states.
 * Values: m->data.r (Float64, FMI 2.0's Real), .i (Int32, Integer), .b (Boolean), m->s (String), and
 * FMI 3.0's own types m->data.f32, .i8, .u8, .i16, .u16, .u32, .i64 (Int64 and Enumeration), .u64 and
 * m->bin (Binary), each indexed by the value references VR_<name> of variables.h.
 *
 * A model supplies its internal data type `ModelData` (in its own model.h: plain data, no pointers,
 * so an FMU state is a copy) and three functions:
 *
 *   model_apply_parameters  check the parameters (log + FMU_ERROR naming the variable if one is
 *                           non-physical) and derive what the equations need; leaves ModelData
 *                           untouched on error. Called before initialization and before a step
 *                           that follows a change of a tunable parameter.
 *   model_initialize        set the internal state from parameters and start values, compute the
 *                           outputs at the start time. Idempotent: called again whenever a start
 *                           value changes during initialization mode.
 *   model_step              advance from t to t + h with the inputs held; compute the outputs at
 *                           t + h. It returns FMU_DISCARD to refuse a step it cannot take (e.g. a
 *                           step size its loops cannot divide) before changing anything: the core
 *                           then answers FMU_ERROR and the instance stays usable. FMU_ERROR from
 *                           it is a failure during the step: the instance enters the error state.
 *                           FMU_WARNING (with a log line) is a step taken: the call returns it.
 *   model_outputs           optional: a model whose outputs depend directly on inputs (depends_on
 *                           in variables.toml) defines MODEL_HAS_OUTPUTS in its model.h and
 *                           recomputes here the outputs at the current time from its state and the
 *                           inputs now set, without advancing anything else. The core calls it on
 *                           a get between steps after a value was set, so the declared
 *                           feedthrough holds; without it, outputs keep the values of the last step.
 *
 * A model with a large part of its data that only model_apply_parameters and model_initialize write
 * (a plan, a table) defines MODEL_HAS_PLAN and the plain-data type `ModelPlan` in its model.h: the
 * core keeps it in m->data.plan, in FMU states as the rest, but out of a step's rollback point unless
 * the step applies changed parameters, so model_step must only read it.
 *
 * A model whose variables.toml lists "ModelExchange" in its interfaces (the generated variables.h
 * then defines MODEL_EXCHANGE and NUM_STATES, and the states' order) also supplies:
 *
 *   model_get_states        copy its continuous states into x[0 .. NUM_STATES-1], in that order.
 *   model_set_states        take the continuous states from x (finite: the core checked them).
 *   model_evaluate          compute every output and every state derivative variable (der(...)) at
 *                           the current time from the states and the inputs now set, advancing
 *                           nothing. FMU_ERROR (with a log line) if they cannot be computed; the
 *                           core then refuses the get that asked and keeps the instance usable.
 *                           The core reads the derivatives from the der(...) variables.
 * model_initialize sets the states as well, so Model Exchange starts where Co-Simulation does.
 *
 * A Model Exchange model with events: its event indicators are Real variables (event_indicator =
 * true in variables.toml; the generated variables.h defines NUM_EVENT_INDICATORS) that
 * model_evaluate computes; a state event is where one changes sign. Such a model (or one with time
 * events) defines MODEL_HAS_EVENTS in its model.h and supplies
 *
 *   model_update_discrete_states  at an event at the current time (a state event, a time event it
 *                           announced, or the event iteration that ends initialization), handle
 *                           whatever is due: change discrete states, make the continuous states
 *                           jump (update->states_changed), announce the next time event
 *                           (update->next_event_time_defined, next_event_time), and it may end the
 *                           simulation (fmu_request_termination at the current time). One call
 *                           handles it all: the event iteration ends after it. The core zeroes
 *                           *update before the call. Without it, an event changes nothing.
 * A model with step events ([model] step_events in variables.toml: the importer calls
 * completedIntegratorStep) defines MODEL_HAS_STEP_EVENTS in its model.h and supplies
 *
 *   model_completed_integrator_step  after an integrator step, at the current time, the states and
 *                           inputs now set: 1 to ask for event mode there (a step event, handled by
 *                           model_update_discrete_states), 0 not; it changes nothing.
 *
 * A Co-Simulation step of such a model handles its events inside model_step, telling the importer
 * of each (fmu_intermediate_update). With [model] co_simulation_events in variables.toml its FMI 3.0
 * Co-Simulation offers the importer's Event Mode: when fmu_returns_at_events says so, model_step
 * stops at its first event instead (fmu_return_at_event, the event not yet handled) and the
 * importer handles it there in Event Mode by model_update_discrete_states, which in Co-Simulation
 * leaves the outputs computed, as model_step does.
 *
 * A model whose variables.toml declares input clocks ([[clock]] tables) has an FMI 3.0 Scheduled
 * Execution build (the generated variables.h then defines FMI3_SCHEDULED_EXECUTION and a CLOCK_<name>
 * per clock, numbered from 0 in declaration order); for it the model also supplies:
 *
 *   model_activate_partition  run the model partition of clock `clock` at its activation at time t,
 *                           `inputs_set` when a value was set since the previous activation. It
 *                           returns FMU_DISCARD (with a log line, nothing changed) for an activation
 *                           its clock cannot have at t; FMU_ERROR is a failure (the error state);
 *                           FMU_WARNING an activation done, as for model_step (one transaction).
 *
 *   and may call, in a partition, fmu_clock_start(m, CLOCK_<name>, interval): the next tick of a
 *   changing or countdown clock is `interval` seconds after the activation (the importer learns it
 *   from fmi3GetIntervalDecimal, qualifier fmi3IntervalChanged).
 *
 * A model with clocks of FMI 3.0 Co-Simulation ([[co_simulation_clock]] tables; its variables.h then
 * defines MODEL_HAS_CS_CLOCKS and a CLOCK_<name> per clock) handles them in Event Mode: model_step
 * ticks an output clock with fmu_tick_output_clock (computing its clocked outputs, and stopping
 * there for the importer's Event Mode, fmu_return_at_event); the importer activates an input clock
 * with fmi3SetClock, after which fmu_clock_active is true until fmi3UpdateDiscreteStates, which
 * deactivates every clock after model_update_discrete_states. A get in Event Mode runs
 * model_outputs (MODEL_HAS_OUTPUTS) after a clock was set, so the clocked outputs of an active input
 * clock are computed before the update commits them. An input clock may be of any time-based kind
 * (fixed, tunable, changing, countdown: its interval is the importer's to ask, fmi3GetIntervalDecimal,
 * as in Scheduled Execution); model_update_discrete_states may call fmu_clock_start for a changing
 * or countdown clock: its next tick `interval` seconds after the event (an active aperiodic clock's
 * interval is used up by the event's update otherwise).
 *
 * All instance data lives in ModelInstance: no global or static mutable state, so instances in one
 * process, on different threads, are independent.
 */
#ifndef FMU_INSTANCE_H
#define FMU_INSTANCE_H

#include "fmu_core.h"

/* FMU_ERROR with a log line naming the Real `vr` and its value unless `condition` holds. */
FmuStatus fmu_require(const ModelInstance *m, int condition, unsigned vr, const char *why);

/* An output String (m->s[vr]) or Binary (m->bin[vr]) the model computed: a copy replaces the value;
 * FMU_ERROR with a log line when memory runs out (the old value is kept). */
FmuStatus fmu_store_string(ModelInstance *m, unsigned vr, const char *value);
FmuStatus fmu_store_binary(ModelInstance *m, unsigned vr, const void *bytes, size_t size);

/* The item values of the Enumeration whose values are the Int64 `vr`'s, in declaration order, and
 * their number in *n; NULL (and 0) for a plain Int64. */
const int64_t *fmu_enumeration_items(unsigned vr, size_t *n);

/* The model ends the simulation at `time` [s] (logged under logEvents with `why`): called from
 * model_step, with t <= time <= t + h and the outputs computed at `time` (the step is then taken up
 * to `time` only), or from model_update_discrete_states at the event's time. FMI 2.0 Co-Simulation
 * answers fmi2Discard with fmi2Terminated true and fmi2LastSuccessfulTime `time`; FMI 3.0
 * Co-Simulation sets fmi3DoStep's terminateSimulation; Model Exchange sets the event update's
 * terminateSimulation. A later step is refused; fmi2Terminate / fmi3Terminate end the instance. */
void fmu_request_termination(ModelInstance *m, double time, const char *why);

/* model_step cannot take a step this long and changed nothing: its return value. The step is
 * discarded (fmi2Discard, fmi3Discard, the log line saying `why`), the instance still at t and
 * usable, so the importer may take the interval in shorter steps; fmi2LastSuccessfulTime is t.
 * (A plain FMU_DISCARD from model_step is a refused step: FMU_ERROR, the instance usable.) */
FmuStatus fmu_discard_step(ModelInstance *m, double t, double h, const char *why);

/* FMI 3.0 Co-Simulation instantiated with eventModeUsed and earlyReturnAllowed: does a step end at
 * its first event (fmu_return_at_event)? 0 otherwise: model_step handles its events itself. */
static inline int fmu_returns_at_events(const ModelInstance *m) { return m->returns_at_events; }

/* model_step stops at `time` (t <= time <= t + h, the outputs computed there) before the event due
 * then, which the importer handles in Event Mode: fmi3DoStep returns eventHandlingNeeded, and
 * earlyReturn when `time` is before t + h, with lastSuccessfulTime `time`. */
void fmu_return_at_event(ModelInstance *m, double time);

/* model_step reached an event at `time`: the importer is told (FMI 3.0 Co-Simulation: its
 * intermediate update callback, when it gave one; nothing else in the importer's hands there). */
void fmu_intermediate_update(const ModelInstance *m, double time);

#ifdef MODEL_HAS_CS_CLOCKS
/* Co-Simulation clocks (see above): is clock `clock` (CLOCK_<name>) active now? */
static inline int fmu_clock_active(const ModelInstance *m, int clock) { return m->data.cs_clocks[clock]; }
/* The model ticks its output clock `clock` (in model_step, at the event it stops at). */
static inline void fmu_tick_output_clock(ModelInstance *m, int clock) { m->data.cs_clocks[clock] = 1; }
#endif

FmuStatus model_apply_parameters(ModelInstance *m);
FmuStatus model_initialize(ModelInstance *m);
FmuStatus model_step(ModelInstance *m, double t, double h);
#ifdef MODEL_HAS_OUTPUTS
FmuStatus model_outputs(ModelInstance *m);
#endif
#ifdef FMI3_SCHEDULED_EXECUTION
FmuStatus model_activate_partition(ModelInstance *m, int clock, double t, int inputs_set);
#endif
#if defined(FMI3_SCHEDULED_EXECUTION) || defined(MODEL_HAS_CS_CLOCKS)
void fmu_clock_start(ModelInstance *m, int clock, double interval);
#endif
#ifdef MODEL_EXCHANGE
void model_get_states(const ModelInstance *m, double x[]);
void model_set_states(ModelInstance *m, const double x[]);
FmuStatus model_evaluate(ModelInstance *m);
#endif
#ifdef MODEL_HAS_EVENTS
FmuStatus model_update_discrete_states(ModelInstance *m, FmuEventUpdate *update);
#endif
#ifdef MODEL_HAS_STEP_EVENTS
int model_completed_integrator_step(const ModelInstance *m);
#endif

#endif
