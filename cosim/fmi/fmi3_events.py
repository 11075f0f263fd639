"""FMI 3.0 Co-Simulation with events: event mode, early return and intermediate update in the master.

An FMI 3.0 Co-Simulation FMU may offer the importer its events (``<CoSimulation hasEventMode>``,
``mightReturnEarlyFromDoStep``, ``providesIntermediateUpdate``; FMI 3.0 section 4.2). The master
takes what it offers: ``EventModeInstance`` is such an instance behind the interface of the others
(cosim/fmi/fmi3.py's ``Instance3``), instantiated with eventModeUsed, earlyReturnAllowed when the FMU
might return early, and an intermediate update callback when it provides one. Its ``DoStep`` from
t to t + h (``fn["DoStep"]``; for the compiled loop behind Instance3's callback, so both loops make
the same calls) is:

1. fmi3DoStep from t; when the FMU says eventHandlingNeeded, the event is handled at once where the
   step ended (lastSuccessfulTime): fmi3EnterEventMode, fmi3UpdateDiscreteStates until the discrete
   states settle, fmi3EnterStepMode.
2. An early return (earlyReturn, the FMU at lastSuccessfulTime < t + h): the master steps the rest,
   fmi3DoStep from lastSuccessfulTime to t + h, and again after each further event. The master's
   communication grid stays as the system file made it: the other instances, the recording and the
   checkpoints see t and t + h only, the inputs held over the whole step as for any Co-Simulation
   FMU, and the FMU's event is handled at its own time inside the step. This is what fmpy's
   simulate_fmu does too (it steps to the next regular point after an early return), so both give
   the same values at the communication points; the event times are kept (``event_times``) and
   counted in the run's summary ("co_simulation_events"), where a row at each event, as fmpy's
   recorder writes, would break the integer-tick schedule every engine and observer relies on.
3. The FMU ending the simulation (terminateSimulation from fmi3DoStep or from an event update) ends
   the step with fmi2Discard and its time, as an Instance3's do: the master ends the run there.

After initialization the FMU is in Event Mode (eventModeUsed): the initial event iteration, then
Step Mode. The intermediate update callback is accepted at any time: the master records its time
(``intermediate_updates``), sets and gets nothing then, and never asks for an early return from it.
"""

from __future__ import annotations

import ctypes
from array import array
from ctypes import byref, c_bool, c_double

from fmpy.fmi3 import fmi3IntermediateUpdateCallback

from .base import DISCARD, ERROR, OK, WARNING
from .fmi3 import Instance3

MAX_EVENT_ITERATIONS = 1000  # fmi3UpdateDiscreteStates calls of one event at most (then it loops)
MAX_EVENTS_PER_STEP = 100_000  # events within one communication step at most (then it chatters)


def has_event_mode(md) -> bool:
    """Does the FMU's Co-Simulation offer the importer event mode (hasEventMode)?"""
    return md.coSimulation is not None and bool(md.coSimulation.hasEventMode)


class EventModeInstance(Instance3):
    """An FMI 3.0 Co-Simulation instance in event mode for the master (see the module doc)."""

    def __init__(self, name: str, unzip_dir: str, md, *args, **kw):
        """Instance3's arguments."""
        cs = md.coSimulation
        self.early_return_allowed = bool(cs.mightReturnEarlyFromDoStep)
        self._intermediate_update = (
            fmi3IntermediateUpdateCallback(self._on_intermediate_update) if cs.providesIntermediateUpdate else None
        )
        self._new_run()
        super().__init__(name, unzip_dir, md, *args, **kw)
        self.fn["DoStep"] = self.raw.fmi2DoStep = self.do_step
        self._step_flags = [c_bool() for _ in range(3)]  # fmi3DoStep's, and fmi3UpdateDiscreteStates' own
        self._update_flags = [c_bool() for _ in range(5)]
        self._time = c_double()

    def _new_run(self) -> None:
        """What the importer knows of one run (again after Reset)."""
        self.event_times = array("d")  # the time of every event handled
        self.early_returns = 0
        self.intermediate_updates = array("d")  # the time of every intermediate update callback
        self.stopped_at = None  # where the last do_step ended before its end (_stops_after_event)

    def _instantiate(self, resources: bytes, logging_on: bool):
        """eventModeUsed; earlyReturnAllowed when the FMU might return early; no intermediate
        variables required; the intermediate update callback when the FMU provides it."""
        callback = ctypes.cast(self._intermediate_update, ctypes.c_void_p) if self._intermediate_update else None
        return self.dll.fmi3InstantiateCoSimulation(
            *self._instantiation_arguments(resources, logging_on),
            True,
            self.early_return_allowed,
            None,
            0,
            None,
            self._logger,
            callback,
        )

    def _on_intermediate_update(self, environment, time, set_requested, get_allowed, finished, can_return, request, at):
        """The FMU inside fmi3DoStep tells of an intermediate time: recorded; no early return asked."""
        self.intermediate_updates.append(time)
        request[0] = False
        at[0] = time

    # ------------------------------------------------------------------------ initialization
    def exit_initialization(self) -> None:
        """ExitInitializationMode leads to Event Mode (eventModeUsed): the initial event iteration,
        then Step Mode."""
        super().exit_initialization()
        self._iterate_events(self.start_time)
        if self.functions.ended is None:
            self.check(self.dll.fmi3EnterStepMode(self.component), "fmi3EnterStepMode", self.start_time)

    # ------------------------------------------------------------------------------- stepping
    def do_step(self, component, t: float, h: float, no_set_prior: int = 1) -> int:
        """The master's DoStep (see the module doc): the worst status of its calls, fmi2Discard for
        the FMU's end (``ended_at``); a failed event handling raises (Instance3's native callback
        keeps it for ``fail``)."""
        if self.functions.ended is not None:
            return DISCARD
        self.stopped_at = None
        event, terminate, early = self._step_flags
        end, now, worst = t + h, t, OK
        for _ in range(MAX_EVENTS_PER_STEP):
            step = h if now == t else end - now
            status = self.dll.fmi3DoStep(
                component,
                now,
                step,
                bool(no_set_prior),
                byref(event),
                byref(terminate),
                byref(early),
                byref(self._time),
            )
            if status > WARNING:
                return status
            worst, reached = max(worst, status), self._time.value
            if terminate.value:
                self.functions.ended = reached
                return DISCARD
            if event.value:
                self._event(reached)
                if self.functions.ended is not None:
                    return DISCARD
            if not early.value:
                return worst
            if not (reached > now or event.value) or reached > end:
                self.fail("fmi3DoStep", now, ERROR, f"an early return at {reached!r} s: no progress within the step")
            self.early_returns += 1
            now = reached
            if event.value and self._stops_after_event(now, end):
                self.stopped_at = now
                return worst
        self.fail("fmi3DoStep", t, ERROR, f"more than {MAX_EVENTS_PER_STEP} early returns in one step")

    def _stops_after_event(self, time: float, end: float) -> bool:
        """After an early return and its event at ``time``, inside a call of do_step to ``end``:
        does the call end there, ``stopped_at`` saying so, for its caller to step on from
        ``time`` (a subclass whose event made something due before ``end``)? Here never."""
        return False

    def _event(self, time: float) -> None:
        """eventHandlingNeeded at ``time`` (or the importer's own event, a subclass's): Event Mode,
        the event iteration, back to Step Mode."""
        self.event_times.append(time)
        self.check(self.dll.fmi3EnterEventMode(self.component), "fmi3EnterEventMode", time)
        self._iterate_events(time)
        if self.functions.ended is None:
            self.check(self.dll.fmi3EnterStepMode(self.component), "fmi3EnterStepMode", time)

    def _before_update(self, time: float, first: bool) -> None:
        """In Event Mode before each fmi3UpdateDiscreteStates (``first``: of this Event Mode): what
        the importer does there besides (a subclass's clocks, fmi3_cs_clocks.py); here nothing."""

    def _iterate_events(self, time: float) -> None:
        """fmi3UpdateDiscreteStates until no update is needed, or the FMU ends the simulation."""
        needs, terminate = self._update_flags[:2]
        for k in range(MAX_EVENT_ITERATIONS):
            self._before_update(time, k == 0)
            status = self.dll.fmi3UpdateDiscreteStates(
                self.component, *(byref(f) for f in self._update_flags), byref(self._time)
            )
            self.check(status, "fmi3UpdateDiscreteStates", time)
            if terminate.value:
                self.functions.ended = time
                return
            if not needs.value:
                return
        self.fail(
            "fmi3UpdateDiscreteStates",
            time,
            ERROR,
            f"the event iteration did not settle in {MAX_EVENT_ITERATIONS} calls",
        )

    # ---------------------------------------------------------------------------- lifecycle
    def events_summary(self) -> dict:
        """For the run's summary: what the FMU offered and what the master handled."""
        return {
            "early_return_allowed": self.early_return_allowed,
            "intermediate_update": self._intermediate_update is not None,
            "events": len(self.event_times),
            "early_returns": self.early_returns,
            "intermediate_updates": len(self.intermediate_updates),
        }

    def reset(self) -> None:
        super().reset()
        self._new_run()
