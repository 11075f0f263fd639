"""The master's scheduled-execution mode: FMI 3.0 Scheduled Execution FMUs run beside Co-Simulation ones.

A Scheduled Execution FMU (an FMI 3.0 FMU with ``<ScheduledExecution>`` and no ``<CoSimulation>``,
e.g. fmus/fmi3/scheduled/Motor8526Drive.fmu) has no doStep: its importer runs each of its model
partitions with fmi3ActivateModelPartition at the activations of the partition's input clock, in
priority order where clocks activate at the same time. ``ScheduledInstance`` is such an instance
behind the interface of the master's other instances (cosim/fmi/fmi3.py ``Instance3``), so the master's
loop, transfers and observers run it unchanged: its ``DoStep`` from t to t + h is the scheduler,
activating every clock activation in [t, t + h) in time order, those of one instant in priority
order (smallest value first, as the standard has it). Values are exchanged with the other instances
at the communication points as before: the inputs set there are the partitions' inputs from their
next activation on, the outputs read there are those of the last activation before.

Clocks: input clocks of every kind (FMI 3.0 intervalVariability, cosim/fmi/description.py
input_clocks), in the FMU's priorities; the activations of each as cosim/fmi/fmi3_clock_ticks.py
computes them (shared with Co-Simulation's clocks): constant ones from modelDescription.xml, fixed
and tunable ones from the interval and shift the FMU tells after initialization (a tunable one's
new interval after an activation), changing and countdown ones at each next tick the FMU announces,
triggered ones at the times of the instance's ``clock_triggers`` in the system file
(cosim/model/system.py), e.g. clock_triggers = { trig = [0.3] }.
The FMU is asked for the intervals
of its fixed, tunable, changing and countdown clocks after initialization and after every
activation. A clock the master cannot schedule (an output clock, no priority, ...) is refused when
the system file is loaded, in its one-pass list of problems.

``activations``: per clock name, the times of its activations so far (an ``array('d')``).
"""

from __future__ import annotations

from array import array
from collections.abc import Sequence
from ctypes import c_bool, c_char_p, c_double, c_int, c_uint32, c_void_p

from fmpy.fmi3 import fmi3LogMessageCallback

from .base import ERROR, WARNING, LogLine3
from .description import InputClock, has_co_simulation_clocks, input_clocks, is_scheduled
from .fmi3 import Instance3
from .fmi3_clock_ticks import PROTOTYPES_INTERVALS, TIME_WINDOW, ClockIntervals, ClockTicks
from .fmi3_cs_clocks import ClockedInstance
from .fmi3_events import EventModeInstance, has_event_mode

PROTOTYPES_SE = {
    "fmi3InstantiateScheduledExecution": (
        c_void_p,
        [c_char_p, c_char_p, c_char_p, c_bool, c_bool, c_void_p, fmi3LogMessageCallback, c_void_p, c_void_p, c_void_p],
    ),
    "fmi3ActivateModelPartition": (c_int, [c_void_p, c_uint32, c_double]),
    **PROTOTYPES_INTERVALS,
}


class Scheduler:
    """The activations of one instance's clocks, step by step (see the module doc)."""

    def __init__(self, instance: ScheduledInstance, clocks: list[InputClock], triggers: dict | None = None):
        self.instance, self.clocks, self.triggers = instance, clocks, triggers or {}
        self.activate = instance.dll.fmi3ActivateModelPartition
        constant = [c.interval for c in clocks if c.kind == "constant"]
        self.window = TIME_WINDOW * min(constant) if constant else None
        self.reset()

    def reset(self, start_time: float = 0.0) -> None:
        """Before a run from ``start_time`` (the instance's setup_and_enter_initialization)."""
        self.start_time = start_time
        self.ticks = [ClockTicks(c, self.triggers.get(c.name, ()), start_time) for c in self.clocks]
        self.intervals = ClockIntervals(self.instance.dll, self.ticks)
        self.started = False
        self.activations = {c.name: array("d") for c in self.clocks}

    def _start(self, component) -> int:
        """After initialization: the shifts of the fixed and tunable clocks, every asked interval."""
        if (status := self.intervals.read_shifts(component, self.start_time)) > WARNING:
            return status
        self.started = True
        return self._ask(component, self.start_time)

    def _ask(self, component, now: float) -> int:
        """The FMU's intervals of its fixed, tunable, changing and countdown clocks, at ``now``."""
        status, problem = self.intervals.ask(component, now)
        if problem:
            self.instance.log.append(LogLine3("Error", "master", problem))
            return ERROR
        return status

    def step(self, component, t: float, h: float, no_set_prior: int = 1) -> int:
        """Every activation in [t, t + h): the earliest instant first, its clocks by priority, the
        FMU asked for its intervals after each."""
        if not self.started and (status := self._start(component)) > WARNING:
            return status
        window = self.window or TIME_WINDOW * h
        end = t + h - window
        while True:
            times = [ticks.time for ticks in self.ticks]
            first = min(times)
            if first >= end:
                return 0
            k = next(k for k, at in enumerate(times) if at <= first + window)  # clocks in priority order
            at = t if abs(times[k] - t) <= window else times[k]
            status = self.activate(component, self.clocks[k].vr, at)
            if status > WARNING:
                return status
            self.activations[self.clocks[k].name].append(at)
            self.ticks[k].ticked(at)
            if (status := self._ask(component, at)) > WARNING:
                return status


class ScheduledInstance(Instance3):
    """An FMI 3.0 Scheduled Execution instance for the master: Instance3's interface, and its
    ``DoStep`` (``fn`` and ``raw.fmi2DoStep``) the Scheduler's step."""

    instantiate_function = "fmi3InstantiateScheduledExecution"
    steps_in_python = True

    def __init__(
        self, name: str, unzip_dir: str, md, *args, clock_triggers: dict[str, Sequence[float]] | None = None, **kw
    ):
        """Instance3's arguments, and ``clock_triggers``: the times each triggered clock fires."""
        clocks = input_clocks(unzip_dir)
        super().__init__(name, unzip_dir, md, *args, **kw)
        self.scheduler = Scheduler(self, clocks, clock_triggers or {})
        self.fn["DoStep"] = self.raw.fmi2DoStep = self.scheduler.step

    def _instantiate(self, resources: bytes, logging_on: bool):
        for function, (restype, argtypes) in PROTOTYPES_SE.items():
            f = getattr(self.dll, function)
            f.restype, f.argtypes = restype, argtypes
        # no instance environment; no clock update, preemption lock or unlock callbacks
        return self.dll.fmi3InstantiateScheduledExecution(
            *self._instantiation_arguments(resources, logging_on), None, self._logger, None, None, None
        )

    def setup_and_enter_initialization(self, stop_time: float, start_time: float = 0.0) -> None:
        super().setup_and_enter_initialization(stop_time, start_time)
        self.scheduler.reset(start_time)  # the clocks count from the run's start time

    @property
    def activations(self) -> dict[str, array]:
        return self.scheduler.activations

    def reset(self) -> None:
        super().reset()
        self.scheduler.reset()

    def fail(self, function: str, time: float, status: int, what: str = "") -> None:
        """A failed "step" is a failed activation: named so in the error."""
        if function == "fmi2DoStep":
            function, what = "fmi3ActivateModelPartition", f"an activation in the {what}"
        super().fail(function, time, status, what)


def instance_for(
    name: str,
    unzip_dir: str,
    md,
    log_lines: int | None,
    clock_triggers: dict | None = None,
    structural: dict | None = None,
    *,
    base_tick: float,
) -> Instance3:
    """The master's instance of an FMI 3.0 FMU: scheduled for a Scheduled Execution FMU (its
    triggered clocks fired at ``clock_triggers``' times), in event mode for a Co-Simulation FMU that
    has one (fmi3_events.py), with its clocks (fmi3_cs_clocks.py: triggered at ``clock_triggers``'
    times, every clock time on the system's ``base_tick`` [s], which has no default: a grid guessed
    would move every clock time onto it) when it has some; its arrays sized by the structural
    parameters ``structural`` (name -> value) it will be given."""
    if is_scheduled(md):
        return ScheduledInstance(name, unzip_dir, md, log_lines, clock_triggers=clock_triggers, structural=structural)
    if has_co_simulation_clocks(md):
        return ClockedInstance(
            name, unzip_dir, md, log_lines, clock_triggers=clock_triggers, base_tick=base_tick, structural=structural
        )
    if has_event_mode(md):
        return EventModeInstance(name, unzip_dir, md, log_lines, structural=structural)
    return Instance3(name, unzip_dir, md, log_lines, structural=structural)
