"""Model Exchange FMUs (FMI 2.0 and 3.0) stepped by the master like Co-Simulation ones.

An instance with ``interface = "ModelExchange"`` in its system file (cosim/model/integration.py) is
one of the classes here: the FMI 2.0 or FMI 3.0 instance of the master (cosim/fmi/fmi2.py's
LoadedInstance, cosim/fmi/fmi3.py's Instance3) with a ``DoStep`` of its own, so the master's loops, transfers,
observers and checkpoints run it unchanged. DoStep(t, h):

1. The inputs the master set at t are held over the step, as a Co-Simulation FMU sees them. When
   one of them changed since the last step (or after an event, or a restored checkpoint) the
   solver starts again at t, as its multistep history must not cross the discontinuity.
2. CVODE (cosim/fmi/cvode.py) integrates the states towards t + h, or towards the FMU's next time
   event (nextEventTime) when that comes first, locating the zero crossings of the event
   indicators (state events) with its root finding. While the inputs move (they changed at t)
   CVODE stops at t + h exactly; otherwise it may step past t + h and interpolate back, as fmpy's
   simulate_fmu does, which saves the steps a stop at every communication point costs.
3. At the time reached the FMU gets the solution (SetTime, SetContinuousStates) and, when it asks
   for it (needsCompletedIntegratorStep), CompletedIntegratorStep, which may call for an event
   (a step event) or end the simulation. completedIntegratorStep is called at each time the solver
   returns (a communication point, an event), as fmpy does, not after each internal CVODE step.
4. At a state, time or step event: EnterEventMode, the event iteration (NewDiscreteStates or
   UpdateDiscreteStates until no new discrete states are needed; its last nextEventTime is the
   next time event), EnterContinuousTimeMode, and the solver starts again from the FMU's states
   (its nominals read again when they changed). Then on to t + h.

Gets at t + h then read the outputs at t + h (before the master sets the next inputs). The FMU
ending the simulation (terminateSimulation) ends the step with fmi2Discard, ``terminated_at`` the
time (``ended_at``), as a Co-Simulation FMU's fmi2Discard with fmi2Terminated does: the master ends
the run there.

Engines: the compiled loop (cosim/engine/native) calls an instance's DoStep through a function pointer;
for these instances that pointer is a ctypes callback into ``do_step`` here, with the FMI 2.0 or
3.0 DoStep signature, so a system mixing Co-Simulation and Model Exchange instances runs on either
loop (same calls in the same order: the same results), its gets and sets still direct calls of
the FMU's own fmi2Get*/fmi3Get* functions.

Checkpoints: an instance's serialized state is the FMU's state followed by the importer's own
(the next event time), ``EXTRA_STATE``. CVODE's history is not part of it: the solver starts
again at each checkpoint, in the run that writes it and in the run resumed from it alike, so a
resumed run is bitwise the run it continues (and within the solver's tolerance of one without
checkpoints).
"""

from __future__ import annotations

import ctypes
import struct
from array import array
from ctypes import CFUNCTYPE, POINTER, byref, c_bool, c_double, c_int, c_size_t, c_uint, c_void_p
from types import SimpleNamespace
from typing import NamedTuple, Protocol

from fmpy.fmi2 import fmi2EventInfo

from .base import LOG_LINES
from .cvode import CV_ROOT_RETURN, Cvode, CvodeError
from .description import MODEL_EXCHANGE, is_fmi3
from .fmi2 import PROTOTYPES, LoadedInstance, Slave
from .fmi3 import Instance3, library_path

OK, WARNING, DISCARD, ERROR = 0, 1, 2, 3  # the same values in fmi2Status and fmi3Status
MAX_EVENT_ITERATIONS = 1000  # NewDiscreteStates calls of one event at most (then the event loops)
MAX_EVENTS_PER_STEP = 100_000  # events within one communication step at most (then it chatters)
TIME_RESOLUTION = 1e-12  # relative: times this close are one instant (events at a communication point)
EXTRA_STATE = struct.Struct("<?d")
EVENT_KINDS = ("state_events", "time_events", "step_events")  # after the FMU's state: next time event defined, its time

_VECTOR = CFUNCTYPE(c_int, c_void_p, c_void_p, c_size_t)  # fmi2/fmi3 Get/SetContinuousStates, ...
_TIME = CFUNCTYPE(c_int, c_void_p, c_double)
_INSTANCE = CFUNCTYPE(c_int, c_void_p)
DO_STEP2 = CFUNCTYPE(c_int, c_void_p, c_double, c_double, c_int)  # fmi2DoStep


class SolverSettings(Protocol):
    """An instance's solver settings as the system file gives them (cosim/model/integration.py's
    SolverSettings: this layer sits below the system description and does not import it)."""

    solver: str  # one of cosim/fmi/cvode.py's METHODS
    relative_tolerance: float
    max_step: float | None  # s

    def summary(self) -> dict: ...


def _same_time(a: float, b: float) -> bool:
    return abs(a - b) <= TIME_RESOLUTION * max(1.0, abs(a), abs(b))


def _function(dll, name: str, prototype):
    """The library's function ``name`` as a function object of its own, of the given prototype."""
    return prototype(ctypes.cast(dll[name], c_void_p).value)


class EventUpdate(NamedTuple):
    """What one NewDiscreteStates / UpdateDiscreteStates call says."""

    needs_update: bool
    terminate: bool
    nominals_changed: bool
    values_changed: bool
    next_time: float | None


class Calls:
    """The Model Exchange functions of one FMI version on one library; the state-vector functions
    take addresses (their C signatures are the same in FMI 2.0 and 3.0)."""

    def __init__(self, dll, prefix: str, derivatives: str):
        self.prefix = prefix
        self.set_time = _function(dll, f"{prefix}SetTime", _TIME)
        vector = {
            "set_states": "SetContinuousStates",
            "get_states": "GetContinuousStates",
            "get_derivatives": derivatives,
            "get_indicators": "GetEventIndicators",
            "get_nominals": "GetNominalsOfContinuousStates",
        }
        for attribute, name in vector.items():
            setattr(self, attribute, _function(dll, f"{prefix}{name}", _VECTOR))
        self.enter_event_mode = _function(dll, f"{prefix}EnterEventMode", _INSTANCE)
        self.enter_continuous_time_mode = _function(dll, f"{prefix}EnterContinuousTimeMode", _INSTANCE)
        modes = {"set_time": "SetTime", "enter_event_mode": "EnterEventMode"}
        modes["enter_continuous_time_mode"] = "EnterContinuousTimeMode"
        self.names = {attribute: f"{prefix}{name}" for attribute, name in {**vector, **modes}.items()}


class Calls2(Calls):
    update_name = "fmi2NewDiscreteStates"

    def __init__(self, dll):
        super().__init__(dll, "fmi2", "GetDerivatives")
        self._new_discrete_states = _function(
            dll, "fmi2NewDiscreteStates", CFUNCTYPE(c_int, c_void_p, POINTER(fmi2EventInfo))
        )
        self._completed = _function(
            dll, "fmi2CompletedIntegratorStep", CFUNCTYPE(c_int, c_void_p, c_int, POINTER(c_int), POINTER(c_int))
        )
        self._info, self._event, self._terminate = fmi2EventInfo(), c_int(), c_int()

    def update_discrete_states(self, component) -> tuple[int, EventUpdate]:
        i = self._info
        status = self._new_discrete_states(component, byref(i))
        return status, EventUpdate(
            bool(i.newDiscreteStatesNeeded),
            bool(i.terminateSimulation),
            bool(i.nominalsOfContinuousStatesChanged),
            bool(i.valuesOfContinuousStatesChanged),
            i.nextEventTime if i.nextEventTimeDefined else None,
        )

    def completed_integrator_step(self, component) -> tuple[int, bool, bool]:
        """(status, enter event mode, terminate simulation); no FMU state is set before it (fmi2True)."""
        status = self._completed(component, 1, byref(self._event), byref(self._terminate))
        return status, bool(self._event.value), bool(self._terminate.value)


class Calls3(Calls):
    update_name = "fmi3UpdateDiscreteStates"

    def __init__(self, dll):
        super().__init__(dll, "fmi3", "GetContinuousStateDerivatives")
        flag = POINTER(c_bool)
        self._update = _function(
            dll, "fmi3UpdateDiscreteStates", CFUNCTYPE(c_int, c_void_p, flag, flag, flag, flag, flag, POINTER(c_double))
        )
        self._completed = _function(dll, "fmi3CompletedIntegratorStep", CFUNCTYPE(c_int, c_void_p, c_bool, flag, flag))
        self._flags = [c_bool() for _ in range(5)]
        self._next_time = c_double()

    def update_discrete_states(self, component) -> tuple[int, EventUpdate]:
        f = self._flags
        status = self._update(component, *(byref(x) for x in f), byref(self._next_time))
        needs, terminate, nominals, values, defined = (x.value for x in f)
        return status, EventUpdate(needs, terminate, nominals, values, self._next_time.value if defined else None)

    def completed_integrator_step(self, component) -> tuple[int, bool, bool]:
        event, terminate = self._flags[:2]
        status = self._completed(component, True, byref(event), byref(terminate))
        return status, event.value, terminate.value


class ModelExchange:
    """The master's DoStep for a Model Exchange instance (see the module doc), mixed into the FMI
    2.0 and 3.0 instance classes below; their ``check``/``fail`` report a failed call."""

    steps_in_python = True

    def _start_model_exchange(self, settings: SolverSettings, calls: Calls, needs_completed_step: bool) -> None:
        self.settings, self.calls, self.needs_completed_step = settings, calls, needs_completed_step
        self.solver: Cvode | None = None
        self.n_states = self.n_indicators = 0
        self._step_error: BaseException | None = None
        self._new_run()
        # the Real inputs, read at each step to see whether they changed
        inputs = [n for n, v in self.variables.items() if v.causality == "input" and v.type == "Real"]
        self._input_vrs = (c_uint * max(1, len(inputs)))(*self.vrs(inputs))
        self._n_inputs = len(inputs)
        self._inputs_now, self._inputs_before = (c_double * max(1, len(inputs)))(), (c_double * max(1, len(inputs)))()

    def _new_run(self) -> None:
        """What the importer knows of one run (again after Reset)."""
        self.terminated_at: float | None = None  # the time the FMU ended the simulation
        self.counts = {"state_events": 0, "time_events": 0, "step_events": 0, "restarts": 0}
        self.event_times = {kind: array("d") for kind in EVENT_KINDS}  # per kind, the times of the events
        self._next_event: float | None = None
        self._restart_due = False

    # ------------------------------------------------------------------------- initialization
    def exit_initialization(self) -> None:
        """ExitInitializationMode, then (the FMU in event mode) the initial event iteration,
        continuous-time mode and the solver's start at the start time."""
        super().exit_initialization()
        self._release_solver()
        time = self.start_time  # the run's (setup_and_enter_initialization)
        self.n_states, self.n_indicators = self._sizes()
        self._iterate_events(time)
        if self.terminated_at is not None:  # ended in its initial event: the first step says so
            return
        self._call("enter_continuous_time_mode", time)
        # an FMU without states gets one that stays 0, so that CVODE still finds its state events
        self.solver = Cvode(
            self.settings.solver,
            max(self.n_states, 1),
            self.n_indicators,
            self._derivatives_function(),
            self._indicators_function(),
            self.settings.relative_tolerance,
            self.settings.max_step,
        )
        self._read_nominals(time)
        self._inputs_changed(time)
        self._restart(time)

    def _sizes(self) -> tuple[int, int]:
        return self.md.numberOfContinuousStates, self.md.numberOfEventIndicators

    # ------------------------------------------------------------------- the solver's callbacks
    def _derivatives_function(self):
        """rhs(t, x, dx) for CVODE: SetTime, SetContinuousStates, GetDerivatives."""
        comp, n, c = self.component, self.n_states, self.calls
        set_time, set_states, get_derivatives, refused = c.set_time, c.set_states, c.get_derivatives, self._refused
        derivatives_name = c.names["get_derivatives"].removeprefix(c.prefix)
        if n == 0:

            def no_states(t, x, dx):
                ctypes.c_double.from_address(dx).value = 0.0
                s = set_time(comp, t)
                return refused("SetTime", s, t) if s > WARNING else 0

            return no_states

        def derivatives(t, x, dx):
            if (s := set_time(comp, t)) > WARNING:
                return refused("SetTime", s, t)
            if (s := set_states(comp, x, n)) > WARNING:
                return refused("SetContinuousStates", s, t)
            if (s := get_derivatives(comp, dx, n)) > WARNING:
                return refused(derivatives_name, s, t)
            return 0

        return derivatives

    def _indicators_function(self):
        """roots(t, x, z) for CVODE: SetTime, SetContinuousStates, GetEventIndicators."""
        comp, n, nz, c, refused = self.component, self.n_states, self.n_indicators, self.calls, self._refused

        def indicators(t, x, z):
            if (s := c.set_time(comp, t)) > WARNING:
                return refused("SetTime", s, t)
            if n and (s := c.set_states(comp, x, n)) > WARNING:
                return refused("SetContinuousStates", s, t)
            if (s := c.get_indicators(comp, z, nz)) > WARNING:
                return refused("GetEventIndicators", s, t)
            return 0

        return indicators

    def _refused(self, function: str, status: int, t: float) -> int:
        """An FMU call in a solver callback failed: kept for the error; fmi2Discard is recoverable
        (the state is outside the model's domain: CVODE tries a smaller step), worse is not."""
        self._call_failure = (self.calls.prefix + function, status, t)
        return 1 if status == DISCARD else -1

    # ------------------------------------------------------------------------------- stepping
    def do_step(self, component, t: float, h: float, no_set_prior: int = 1) -> int:
        """The master's DoStep (see the module doc): the status; the error of a failed step is
        raised by ``fail`` (a callback from the compiled loop must return)."""
        try:
            return self._step(t, t + h)
        except BaseException as exc:  # noqa: BLE001 - re-raised by fail(), which the master calls next
            self._step_error = exc
            return ERROR

    def _step(self, t: float, end: float) -> int:
        if self.terminated_at is not None:
            return DISCARD
        moving = self._inputs_changed(t)
        if moving or self._restart_due:
            self._restart(t)
        now, events = t, 0
        while now < end and not _same_time(now, end):
            te = self._next_event
            timed = te is not None and (te <= end or _same_time(te, end))
            target = max(te, now) if timed else end
            if _same_time(target, now):  # an event due now: no integration
                reached, state_event = target, False
                self._call("set_time", reached, reached)
            else:
                stop = te  # never past the next time event, nor past t + h while the inputs move
                if moving:
                    stop = end if stop is None else min(stop, end)
                flag, reached = self._advance(target, stop)
                state_event = flag == CV_ROOT_RETURN
            kind = self._event_kind(reached, state_event, timed and not state_event)
            if kind is not None and self.terminated_at is None:
                events += 1
                if events > MAX_EVENTS_PER_STEP:
                    self.fail(
                        self.calls.update_name, reached, ERROR, f"more than {MAX_EVENTS_PER_STEP} events in a step"
                    )
                self._event(reached, kind)
            if self.terminated_at is not None:
                return DISCARD
            now = end if _same_time(reached, end) else reached
        return OK

    def _event_kind(self, time: float, state_event: bool, time_event: bool) -> str | None:
        """At a time the solver returned: CompletedIntegratorStep when the FMU needs it (a step
        event, or the end of the simulation), and which event is due there, if any."""
        step_event = self.needs_completed_step and self._completed_step(time)
        if state_event:
            return "state_events"
        if time_event:
            return "time_events"
        return "step_events" if step_event else None

    def _advance(self, target: float, stop: float | None) -> tuple[int, float]:
        """The solver towards target; the FMU set to the solution at the time reached."""
        self._call_failure = None
        try:
            flag, reached = self.solver.advance(target, stop)
        except CvodeError as exc:
            if self._call_failure is not None:  # the FMU refused a call in the solver's callback
                function, status, at = self._call_failure
                self.fail(function, at, status, f"called by CVODE: {exc}")
            self.fail("CVode", self.solver.time_reached, ERROR, str(exc))
        self._call("set_time", reached, reached)
        if self.n_states:
            self._call("set_states", reached, self.solver.x_address, self.n_states)
        return flag, reached

    def _completed_step(self, time: float) -> bool:
        status, event, terminate = self.calls.completed_integrator_step(self.component)
        self.check(status, self.calls.prefix + "CompletedIntegratorStep", time)
        if terminate:
            self.terminated_at = time
        return event

    def _event(self, time: float, kind: str) -> None:
        """An event at ``time``: event mode, the event iteration, continuous-time mode, the solver
        started again from the FMU's states."""
        self.counts[kind] += 1
        self.event_times[kind].append(time)
        self._call("enter_event_mode", time)
        self._iterate_events(time)
        if self.terminated_at is not None:
            return
        self._call("enter_continuous_time_mode", time)
        self._restart(time)

    def _iterate_events(self, time: float) -> None:
        """NewDiscreteStates / UpdateDiscreteStates until the discrete states settle; the next time
        event and the termination from what it said last."""
        nominals_changed = False
        for _ in range(MAX_EVENT_ITERATIONS):
            status, update = self.calls.update_discrete_states(self.component)
            self.check(status, self.calls.update_name, time)
            nominals_changed |= update.nominals_changed
            if update.terminate:
                self.terminated_at = time
                return
            if not update.needs_update:
                break
        else:
            self.fail(
                self.calls.update_name,
                time,
                ERROR,
                f"the event iteration did not settle in {MAX_EVENT_ITERATIONS} calls",
            )
        self._next_event = update.next_time
        if nominals_changed and self.solver is not None:
            self._read_nominals(time)
            self.solver.set_tolerances()

    def _restart(self, time: float) -> None:
        """The solver started at ``time`` from the FMU's states."""
        self._call("set_time", time, time)
        if self.n_states:
            self._call("get_states", time, self.solver.x_address, self.n_states)
        try:
            self.solver.restart(time)
        except CvodeError as exc:
            self.fail("CVodeReInit", time, ERROR, str(exc))
        self.counts["restarts"] += 1
        self._restart_due = False

    def _read_nominals(self, time: float) -> None:
        if self.n_states:
            self._call("get_nominals", time, self.solver.nominals_address, self.n_states)

    def _inputs_changed(self, time: float) -> bool:
        """Whether a Real input differs (bitwise) from what it was at the last step."""
        if not self._n_inputs:
            return False
        now, before = self._inputs_now, self._inputs_before
        self.check(self.raw.fmi2GetReal(self.component, self._input_vrs, self._n_inputs, now), "fmi2GetReal", time)
        if bytes(now) == bytes(before):
            return False
        ctypes.memmove(before, now, ctypes.sizeof(now))
        return True

    def _call(self, attribute: str, time: float, *args) -> None:
        """One of ``calls``' functions on the instance, checked."""
        status = getattr(self.calls, attribute)(self.component, *args)
        self.check(status, self.calls.names[attribute], time)

    # ---------------------------------------------------------------------------------- errors
    def fail(self, function: str, time: float, status: int, what: str = "") -> None:
        """A failed DoStep is the failure inside it (kept by do_step); the FMU's termination is no
        failure (``ended_at``: the master ends the run there)."""
        if function in ("fmi2DoStep", "fmi3DoStep"):
            error, self._step_error = self._step_error, None
            if error is not None:
                raise error
        super().fail(function, time, status, what)

    def ended_at(self, status: int, reported: float | None = None) -> float | None:
        """The FMU ended the simulation (terminateSimulation of an event update or a completed
        integrator step): at the time it did."""
        return self.terminated_at if status == DISCARD else None

    # ---------------------------------------------------------------------------- lifecycle
    def integration_summary(self) -> dict:
        """For the run's summary: the interface, the solver's settings and what it did."""
        stats = self.solver.statistics() if self.solver is not None else {}
        return {"interface": MODEL_EXCHANGE, **self.settings.summary(), **stats, **self.counts}

    def serialized_state(self, time: float) -> bytes:
        """The FMU's state and the next time event. CVODE's history cannot be saved: the solver
        starts again here, as it will in the run resumed from here, so that both are one run."""
        te = self._next_event
        self._restart_due = True
        return super().serialized_state(time) + EXTRA_STATE.pack(te is not None, te if te is not None else 0.0)

    def restore_serialized_state(self, data: bytes, time: float) -> None:
        fmu_state, extra = data[: -EXTRA_STATE.size], data[-EXTRA_STATE.size :]
        super().restore_serialized_state(fmu_state, time)
        defined, te = EXTRA_STATE.unpack(extra)
        self._next_event = te if defined else None
        self._restart_due = True

    def reset(self) -> None:
        super().reset()
        self._release_solver()
        self._new_run()

    def _release_solver(self) -> None:
        if self.solver is not None:
            self.solver.free()
            self.solver = None

    def free(self) -> None:
        self._release_solver()
        super().free()


class ModelExchangeInstance2(ModelExchange, LoadedInstance):
    """An FMI 2.0 Model Exchange instance for the master: ``raw`` holds the library's functions
    and, as fmi2DoStep, the master's DoStep behind a C function pointer (``DO_STEP2``)."""

    def __init__(self, name: str, unzip_dir: str, md, settings: SolverSettings):
        Slave.__init__(self, unzip_dir, md, name, log_lines=LOG_LINES, model_exchange=True)
        dll = self.raw
        self.raw = SimpleNamespace(**{f: getattr(dll, f) for f in PROTOTYPES if hasattr(dll, f)})
        self.raw.fmi2DoStep = DO_STEP2(self.do_step)
        self._start_model_exchange(settings, Calls2(dll), md.modelExchange.needsCompletedIntegratorStep)


class ModelExchangeInstance3(ModelExchange, Instance3):
    """An FMI 3.0 Model Exchange instance for the master: Instance3's translation of gets and sets,
    its DoStep the master's (``fn["DoStep"]``; for the compiled loop behind Instance3's DO_STEP3)."""

    instantiate_function = "fmi3InstantiateModelExchange"

    def __init__(self, name: str, unzip_dir: str, md, settings: SolverSettings, log_lines: int | None):
        super().__init__(name, unzip_dir, md, log_lines)
        self.fn["DoStep"] = self.raw.fmi2DoStep = self.do_step  # for the compiled loop: native_do_step
        self._start_model_exchange(settings, Calls3(self.dll), md.modelExchange.needsCompletedIntegratorStep)

    def _library(self, unzip_dir: str, md):
        return library_path(unzip_dir, md, md.modelExchange)

    def _instantiate(self, resources: bytes, logging_on: bool):
        return self.dll.fmi3InstantiateModelExchange(
            *self._instantiation_arguments(resources, logging_on), None, self._logger
        )

    def _sizes(self) -> tuple[int, int]:
        """The FMU's own counts: fmpy's model description counts an array state once."""
        states, indicators = c_size_t(), c_size_t()
        self.check(
            self.dll.fmi3GetNumberOfContinuousStates(self.component, byref(states)),
            "fmi3GetNumberOfContinuousStates",
            0.0,
        )
        self.check(
            self.dll.fmi3GetNumberOfEventIndicators(self.component, byref(indicators)),
            "fmi3GetNumberOfEventIndicators",
            0.0,
        )
        return states.value, indicators.value


def model_exchange_instance(name: str, unzip_dir: str, md, settings: SolverSettings) -> ModelExchange:
    """The master's instance of an FMU run through its Model Exchange interface."""
    if is_fmi3(md):
        return ModelExchangeInstance3(name, unzip_dir, md, settings, LOG_LINES)
    return ModelExchangeInstance2(name, unzip_dir, md, settings)
