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

Clocks: constant periodic input clocks (intervalVariability "constant"), their intervals, shifts
and priorities read from modelDescription.xml; activation i of a clock is at startTime + shift +
i*interval, computed from i, never accumulated. An activation within ``TIME_WINDOW`` intervals of
the communication point t is at t itself, so the partitions see the master's own time there.
Another kind of clock is refused when the FMU is loaded.

``activations``: per clock name, the times of its activations so far (an ``array('d')``).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from array import array
from ctypes import c_bool, c_char_p, c_double, c_int, c_uint32, c_void_p
from dataclasses import dataclass
from pathlib import Path

from fmpy.fmi3 import fmi3LogMessageCallback

from .base import WARNING
from .description import clock_problem, is_scheduled
from .fmi3 import Instance3

TIME_WINDOW = 1e-9  # of the shortest interval: activations this close are at the same instant

PROTOTYPES_SE = {
    "fmi3InstantiateScheduledExecution": (
        c_void_p,
        [c_char_p, c_char_p, c_char_p, c_bool, c_bool, c_void_p, fmi3LogMessageCallback, c_void_p, c_void_p, c_void_p],
    ),
    "fmi3ActivateModelPartition": (c_int, [c_void_p, c_uint32, c_double]),
}


@dataclass(frozen=True)
class InputClock:
    name: str
    vr: int
    interval: float  # [s]
    shift: float  # [s] after the start time
    priority: int

    def time(self, i: int, start_time: float = 0.0) -> float:
        """Activation i, counted from the run's start time."""
        return start_time + self.shift + i * self.interval


def input_clocks(unzip_dir: str | Path) -> list[InputClock]:
    """The FMU's input clocks in priority order (fmpy reads no interval or priority, so from the XML)."""
    root = ET.parse(Path(unzip_dir) / "modelDescription.xml").getroot()
    clocks = []
    for c in root.iter("Clock"):
        a = c.attrib
        if a.get("causality") != "input":
            continue
        if problem := clock_problem(a):  # refused when the system file is loaded already
            raise ValueError(problem)
        clocks.append(
            InputClock(
                a["name"],
                int(a["valueReference"]),
                float(a["intervalDecimal"]),
                float(a.get("shiftDecimal", 0.0)),
                int(a["priority"]),
            )
        )
    if not clocks:
        raise ValueError("a Scheduled Execution FMU without input clocks has nothing to schedule")
    return sorted(clocks, key=lambda c: c.priority)


class Scheduler:
    """The activations of one instance's clocks, step by step (see the module doc)."""

    def __init__(self, instance: ScheduledInstance, clocks: list[InputClock]):
        self.instance, self.clocks = instance, clocks
        self.activate = instance.dll.fmi3ActivateModelPartition
        self.window = TIME_WINDOW * min(c.interval for c in clocks)
        self.reset()

    def reset(self) -> None:
        self.next = [0] * len(self.clocks)
        self.start_time = 0.0  # the run's (setup_and_enter_initialization)
        self.activations = {c.name: array("d") for c in self.clocks}

    def step(self, component, t: float, h: float, no_set_prior: int = 1) -> int:
        """Every activation in [t, t + h): the earliest instant first, its clocks by priority."""
        end = t + h - self.window
        clocks, nxt = self.clocks, self.next
        while True:
            times = [c.time(i, self.start_time) for c, i in zip(clocks, nxt)]
            first = min(times)
            if first >= end:
                return 0
            for k, c in enumerate(clocks):
                if times[k] > first + self.window:
                    continue
                at = t if abs(times[k] - t) <= self.window else times[k]
                status = self.activate(component, c.vr, at)
                if status > WARNING:
                    return status
                self.activations[c.name].append(at)
                nxt[k] += 1


class ScheduledInstance(Instance3):
    """An FMI 3.0 Scheduled Execution instance for the master: Instance3's interface, and its
    ``DoStep`` (``fn`` and ``raw.fmi2DoStep``) the Scheduler's step."""

    instantiate_function = "fmi3InstantiateScheduledExecution"

    def __init__(self, name: str, unzip_dir: str, md, log_lines: int | None = 20, logging_on: bool = False):
        clocks = input_clocks(unzip_dir)
        super().__init__(name, unzip_dir, md, log_lines, logging_on)
        self.scheduler = Scheduler(self, clocks)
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
        self.scheduler.start_time = start_time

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


def instance_for(name: str, unzip_dir: str, md, log_lines: int | None) -> Instance3:
    """The master's instance of an FMI 3.0 FMU: scheduled for a Scheduled Execution FMU."""
    cls = ScheduledInstance if is_scheduled(md) else Instance3
    return cls(name, unzip_dir, md, log_lines)
