"""Clocks in FMI 3.0 Co-Simulation: an FMU's own input and output clocks, handled in Event Mode.

An FMI 3.0 Co-Simulation FMU with event mode may have Clocks (FMI 3.0 sections 2.2.9 and 4.1.3):
output clocks it ticks itself, telling the importer by eventHandlingNeeded from fmi3DoStep, and
input clocks the importer activates with fmi3SetClock in Event Mode; each clock's clocked variables
can be read (outputs) or set (inputs) only while it is active, that is in Event Mode, never in Step
Mode. ``ClockedInstance`` is such an instance for the master, an EventModeInstance
(cosim/fmi/fmi3_events.py: event mode, early return) that also:

* at each event (the FMU's eventHandlingNeeded, an early return, or its own), in Event Mode before
  each fmi3UpdateDiscreteStates: activates the input clocks due then (fmi3SetClock, then the
  clocked inputs they take, as last given), reads the output clocks (fmi3GetClock), and reads the
  clocked outputs of every clock active in it; then updates the discrete states and enters Step
  Mode (fmi3_events.py);
* activates its input clocks at their times (cosim/fmi/fmi3_clock_ticks.py, shared with Scheduled
  Execution): a constant clock at start + shift + j*interval, and so a fixed or tunable one with
  an intervalDecimal; one without, the same, its shift and interval the FMU's (asked in
  Initialization Mode, and a tunable one's new interval after an event); a changing or countdown
  one at the next tick the FMU announces (intervals asked in Initialization Mode and after each
  event iteration, in Event Mode); a triggered one at the times
  of the instance's ``clock_triggers`` in the system file, or at the communication point where a
  connected output clock's count has moved. The instance's step from
  t to t + h stops at each such time inside it, a tick the FMU tells at an event of its own inside
  the step (an early return) too (fmi3DoStep to it, Event Mode there, fmi3DoStep on:
  the communication schedule of the FMU stops there, the inputs held over the whole step as for
  every Co-Simulation FMU); one at t itself is handled before the step, after the inputs of t are
  set. cosim/model/system.py refuses a constant clock or trigger whose times are not on the base
  tick (so every activation time is start + k * base_tick, as the master's grid) and an output
  clock that is not triggered (the standard has none); an interval, shift or next tick the FMU
  tells off the base tick stops the run, naming the instance, clock and value;
* moves the clocks and clocked variables as the master's other values (cosim/fmi/fmi3.py's
  ScalarFunctions, replaced here for them): a Clock's value is the number of its activations the
  instance has handled so far (an Int64 count: recorded, and connected to a Clock only); a clocked
  output's value is the one read at its clock's latest activation (its start, else 0, before the
  first); a clocked input keeps the value last set until its clock's next activation takes it. A
  connection from an output clock to an input clock activates the input clock at the receiving
  instance's first communication point at or after the tick, with the clocked inputs transferred
  there; two ticks between two of its points activate it once. At a communication point an output
  clock's count includes the ticks of the step that ended there; an input clock's count excludes an
  activation at the point itself, which the next step handles.

``activations``: per clock name, the times of its activations (ticks) so far (``array('d')``).
The compiled loop (cosim/engine/native_loop.py) runs such an instance as the Python loop does: its
DoStep is a C callback into ``do_step`` (Instance3.native_do_step, as for every EventModeInstance),
and so is each of its gets and sets that moves a Clock or a clocked variable (``native_call``): the
same calls in the same order, the results bit for bit the same.
"""

from __future__ import annotations

import ctypes
import dataclasses
import math
from array import array
from collections.abc import Sequence
from ctypes import CFUNCTYPE, POINTER, c_bool, c_int, c_size_t, c_uint32, c_void_p
from types import SimpleNamespace

from .base import C_TYPES, DISCARD, ERROR, OK, WARNING
from .description import CLOCK, FMI3_TYPE_OF, CoSimulationClock, co_simulation_clocks, parse_start, whole_ticks
from .fmi3 import NativeCall
from .fmi3_clock_ticks import ClockIntervals, ClockTicks
from .fmi3_events import EventModeInstance

TIME_WINDOW = 1e-9  # of the base tick: a clock time this close to a step's start or end is at it


class _GridTicks(ClockTicks):
    """ClockTicks (fmi3_clock_ticks.py) whose times are those of the master's grid: a time-based
    clock's tick at start + k*base_tick, k the whole number of ticks it is from the start (which
    ``off_grid`` checks of what the FMU tells); a trigger's at its time."""

    def __init__(self, clock: CoSimulationClock, triggers: Sequence[float], base_tick: float, start_time: float):
        super().__init__(clock, triggers, start_time)
        self.base_tick, self.start = base_tick, start_time

    @property
    def time(self) -> float:
        raw = ClockTicks.time.fget(self)
        if self.clock.kind == "triggered" or raw == math.inf:
            return raw
        return self.start + round((raw - self.start) / self.base_tick) * self.base_tick

    def off_grid(self) -> str:
        """What of the clock's times is off the base tick ("" when nothing): a periodic clock's
        shift and interval, an aperiodic clock's next tick from the start."""
        if self.clock.periodic:
            told = (("shift", self.base - self.start), ("interval", self.interval))
        else:
            told = (("next activation", self.next - self.start),) if self.next != math.inf else ()
        for what, seconds in told:
            if whole_ticks(seconds, self.base_tick) is None:
                return (
                    f"clock {self.clock.name}'s {what} {seconds!r} s (from the start time), told by the FMU, is not a "
                    f"whole multiple of base_tick = {self.base_tick!r} s: the master activates clocks on the base tick"
                )
        return ""


class ClockedInstance(EventModeInstance):
    """An FMI 3.0 Co-Simulation instance in event mode with Clocks (see the module doc)."""

    steps_in_python = True  # its step and its clocked transfers: the compiled loop's pool calls it on its thread

    def __init__(
        self,
        name: str,
        unzip_dir: str,
        md,
        *args,
        clock_triggers: dict[str, Sequence[float]] | None = None,
        base_tick: float,
        **kw,
    ):
        """EventModeInstance's arguments; ``clock_triggers``: the times each triggered input clock
        fires (the system file's), ``base_tick``: the system's [s], the grid of every clock time."""
        self.clocks = co_simulation_clocks(unzip_dir)
        self.triggers, self.base_tick = clock_triggers or {}, base_tick
        super().__init__(name, unzip_dir, md, *args, **kw)
        self.inputs = [c for c in self.clocks if c.causality == "input"]
        self.outputs = [c for c in self.clocks if c.causality == "output"]
        self._output_vrs = (c_uint32 * max(1, len(self.outputs)))(*[c.vr for c in self.outputs])
        self._output_active = (c_bool * max(1, len(self.outputs)))()
        self._callbacks: list = []  # the compiled loop's callbacks (native_call)
        self._split_scalars()
        self._replace_functions()
        self._new_clock_run(0.0)

    # -------------------------------------------------------------------- the scalar view's parts
    def _split_scalars(self) -> None:
        """Each clock's scalars (the master's value references): its own, its clocked outputs and
        inputs, by master type."""
        clock_of = {c.vr: c for c in self.clocks}
        member = {vr: c for c in self.clocks for vr in c.clocked}
        self.clock_scalar: dict[int, CoSimulationClock] = {}  # Clock scalar vr -> clock
        self.clocked_out: dict[str, dict[str, list[int]]] = {c.name: {} for c in self.clocks}
        self.clocked_in: dict[str, dict[str, list[int]]] = {c.name: {} for c in self.clocks}
        self.held: dict[tuple[str, int], object] = {}  # (type, vr) -> a clocked output's latest value
        self.given: dict[tuple[str, int], object] = {}  # (type, vr) -> a clocked input's value set last
        scalar = {(v.type, v.valueReference): v for v in self.variables.values()}
        for (stype, vr), element in self.functions.where.items():
            if element.vr in clock_of:
                self.clock_scalar[vr] = clock_of[element.vr]
            elif element.vr in member:
                clock, variable = member[element.vr], scalar[(stype, vr)]
                parts = self.clocked_in if variable.causality == "input" else self.clocked_out
                parts[clock.name].setdefault(stype, []).append(vr)
                if variable.causality != "input":
                    self.held[(stype, vr)] = _start(stype, variable.start)
        self._held_starts = dict(self.held)

    def _replace_functions(self) -> None:
        """The master's own GetClock and SetClock, and gets and sets of the types with clocked
        variables that serve those from ``held`` and into ``given``; the raw namespace anew."""
        self._plain = dict(self.fn)  # the FMU's own functions, for the calls in Event Mode
        fn = self.fn
        fn["GetClock"], fn["SetClock"] = self._get_clocks, self._set_clocks
        types = {t for parts in (self.clocked_in, self.clocked_out) for p in parts.values() for t in p}
        for stype in types:
            fn[f"Get{stype}"] = self._held_getter(stype, self._plain[f"Get{stype}"])
            fn[f"Set{stype}"] = self._given_setter(stype, self._plain[f"Set{stype}"])
        self.raw = SimpleNamespace(**{f"fmi2{k}": f for k, f in fn.items()})

    def _held_getter(self, stype: str, plain):
        held = self.held

        def get(instance, vrs, n, values) -> int:
            rest = [k for k in range(n) if (stype, vrs[k]) not in held]
            status = _call_on(plain, instance, stype, vrs, values, rest, fill=True) if rest else OK
            for k in range(n):
                if (stype, vrs[k]) in held:
                    values[k] = held[(stype, vrs[k])]
            return status

        return get

    def _given_setter(self, stype: str, plain):
        given, clocked = self.given, {vr for p in self.clocked_in.values() for vr in p.get(stype, ())}

        def set_(instance, vrs, n, values) -> int:
            rest = [k for k in range(n) if vrs[k] not in clocked]
            for k in range(n):
                if vrs[k] in clocked:  # taken by the clock's next activation
                    given[(stype, vrs[k])] = values[k]
            return _call_on(plain, instance, stype, vrs, values, rest, fill=False) if rest else OK

        return set_

    def _get_clocks(self, instance, vrs, n, values) -> int:
        for k in range(n):
            values[k] = self.counts[self.clock_scalar[vrs[k]].name]
        return OK

    def _set_clocks(self, instance, vrs, n, values) -> int:
        """A connected output clock's count: where it moved, the input clock is due at this
        communication point (an output clock set is ignored: the FMU ticks it)."""
        for k in range(n):
            clock = self.clock_scalar[vrs[k]]
            if clock.causality == "input" and values[k] != self.seen[clock.name]:
                self.seen[clock.name] = values[k]
                self.connected_due.add(clock.name)
        return OK

    # -------------------------------------------------------------------------------- one run
    def _new_clock_run(self, start_time: float) -> None:
        """What the master knows of the clocks in one run (again after Reset): none activated yet,
        the clocked outputs at their starts, no clocked input given; triggers before the start are
        never reached."""
        self.held.update(self._held_starts)
        self.given.clear()
        self.counts = {c.name: 0 for c in self.clocks}
        self.seen = {c.name: 0 for c in self.inputs}
        self.connected_due: set[str] = set()
        self.activations = {c.name: array("d") for c in self.clocks}
        earliest = start_time - TIME_WINDOW * self.base_tick
        triggers = {name: sorted({x for x in times if x >= earliest}) for name, times in self.triggers.items()}
        self.ticks = [_GridTicks(c, triggers.get(c.name, ()), self.base_tick, start_time) for c in self.inputs]
        self.intervals = ClockIntervals(self.dll, self.ticks, tells=lambda clock: clock.told_by_fmu)
        self._activating: list[CoSimulationClock] = []

    def setup_and_enter_initialization(self, stop_time: float, start_time: float = 0.0) -> None:
        super().setup_and_enter_initialization(stop_time, start_time)
        self._new_clock_run(start_time)  # the clocks count from the run's start time

    def reset(self) -> None:
        super().reset()
        self._new_clock_run(0.0)

    def exit_initialization(self) -> None:
        """In Initialization Mode, the shifts and intervals of the clocks the FMU tells (section
        2.2.9: fixed and tunable ones' depend on its parameters); then Event Mode (fmi3_events.py)."""
        if self.intervals.asked:
            status = self.intervals.read_shifts(self.component, self.start_time)
            self.check(status, "fmi3GetShiftDecimal", self.start_time)
            self._ask_intervals(self.start_time)
        super().exit_initialization()

    def _iterate_events(self, time: float) -> None:
        """The event iteration, then (in Event Mode still) the intervals the FMU tells after it: a
        changing clock's next after its activation, a countdown's in every Event Mode."""
        super()._iterate_events(time)
        if self.functions.ended is None and self.intervals.asked:
            self._ask_intervals(time)

    def _ask_intervals(self, time: float) -> None:
        status, problem = self.intervals.ask(self.component, time)
        self.check(status, "fmi3GetIntervalDecimal", time)
        problem = problem or next((p for tk in self.intervals.asked if (p := tk.off_grid())), "")
        if problem:
            self.fail("fmi3GetIntervalDecimal", time, ERROR, problem)

    # ------------------------------------------------------------------------------ stepping
    def do_step(self, component, t: float, h: float, no_set_prior: int = 1) -> int:
        """From t to t + h, stopping at each input clock's time inside (see the module doc): the
        worst status, or the first failing one (fmi2Discard: the FMU's end)."""
        window = TIME_WINDOW * self.base_tick
        end, now, worst = t + h, t, OK
        while True:
            due = [tk for tk in self.ticks if abs(tk.time - now) <= window]
            if now == t:
                due += [tk for tk in self.ticks if tk.clock.name in self.connected_due and tk not in due]
                self.connected_due.clear()
            if due:
                self._activate(due, now)
                if self.functions.ended is not None:  # the FMU ended the simulation in that event
                    return DISCARD
            stop = self._next_stop(now, end)
            status = super().do_step(component, now, stop - now, no_set_prior)
            if status > WARNING:
                return status
            if self.stopped_at is not None:  # an event of the FMU's own made a tick due before stop
                stop = self.stopped_at
            self._check_none_passed(stop - window)
            worst = max(worst, status)
            if stop == end:
                return worst
            now = stop

    def _next_stop(self, now: float, end: float) -> float:
        """Where a stretch of the step from ``now`` to ``end`` ends: the first input clock's tick
        inside it (those within the time window of either end belong to that end), else ``end``."""
        window = TIME_WINDOW * self.base_tick
        return min([tk.time for tk in self.ticks if now + window < tk.time < end - window], default=end)

    def _stops_after_event(self, time: float, end: float) -> bool:
        """An event of the FMU's own at ``time`` inside a stretch (an early return) may have told a
        changing or countdown clock's next tick (its interval, asked in that Event Mode): when that
        tick lies before the stretch's ``end``, the stretch ends here, and the step goes on from
        ``time`` to the tick, where the clock is activated, as at any tick inside a step."""
        return self._next_stop(time, end) < end

    def _check_none_passed(self, time: float) -> None:
        """No tick before ``time``, the end of the stretch just stepped: one the FMU announced for a
        time the step has passed already (inside the time window before the stretch's end at most,
        or before the event that announced it) cannot be activated any more."""
        passed = next((tk for tk in self.ticks if tk.time < time), None)
        if passed is not None:
            self.fail(
                "fmi3GetIntervalDecimal",
                time,
                ERROR,
                f"clock {passed.clock.name}'s activation at {passed.time!r} s, announced at an event inside a step, "
                "lies inside the part of the step the FMU has taken already",
            )

    def _activate(self, due: list[_GridTicks], time: float) -> None:
        """The importer's event at ``time``: Event Mode with the clocks of ``due`` activated."""
        self._activating = [tk.clock for tk in due]
        for tk in due:  # a tick of its own at this time is used up (one due by a connection only is not)
            if abs(tk.time - time) <= TIME_WINDOW * self.base_tick:
                tk.ticked(time)
        self._event(time)

    def _before_update(self, time: float, first: bool) -> None:
        """The input clocks being activated set with their clocked inputs (first update only), the
        output clocks read, and the clocked outputs of every clock active now kept."""
        active = list(self._activating) if first else []
        self._activating = []
        if active:
            vrs = (c_uint32 * len(active))(*[c.vr for c in active])
            on = (c_bool * len(active))(*[True] * len(active))
            self.check(self.dll.fmi3SetClock(self.component, vrs, len(active), on), "fmi3SetClock", time)
            for clock in active:
                self._set_clocked_inputs(clock, time)
        if self.outputs:
            status = self.dll.fmi3GetClock(self.component, self._output_vrs, len(self.outputs), self._output_active)
            self.check(status, "fmi3GetClock", time)
            active += [c for c, on in zip(self.outputs, self._output_active) if on]
        for clock in active:
            self.counts[clock.name] += 1
            self.activations[clock.name].append(time)
            self._read_clocked_outputs(clock, time)

    def _set_clocked_inputs(self, clock: CoSimulationClock, time: float) -> None:
        for stype, vrs in self.clocked_in[clock.name].items():
            chosen = [vr for vr in vrs if (stype, vr) in self.given]
            if not chosen:
                continue
            values = (C_TYPES[stype] * len(chosen))(*[self.given[(stype, vr)] for vr in chosen])
            status = self._plain[f"Set{stype}"](self.component, (c_uint32 * len(chosen))(*chosen), len(chosen), values)
            self.check(status, f"fmi2Set{stype}", time, f"the clocked inputs of {clock.name}")

    def _read_clocked_outputs(self, clock: CoSimulationClock, time: float) -> None:
        for stype, vrs in self.clocked_out[clock.name].items():
            values = (C_TYPES[stype] * len(vrs))()
            status = self._plain[f"Get{stype}"](self.component, (c_uint32 * len(vrs))(*vrs), len(vrs), values)
            self.check(status, f"fmi2Get{stype}", time, f"the clocked outputs of {clock.name}")
            for vr, value in zip(vrs, values):
                self.held[(stype, vr)] = value

    # ------------------------------------------------------------------- for the compiled loop
    def native_call(self, direction: str, stype: str, vrs, n: int) -> NativeCall:
        """Instance3's call, but where it moves a Clock or a clocked variable: a C callback into this
        instance's own get or set of those scalars (as its DoStep is one, Instance3.native_do_step),
        on the same element buffer, so both loops make the same calls."""
        call = super().native_call(direction, stype, vrs, n)
        scalars = tuple(vrs[:n])
        moved = {vr for parts in (self.clocked_in, self.clocked_out) for p in parts.values() for vr in p.get(stype, ())}
        if stype != CLOCK and moved.isdisjoint(scalars):
            return call
        callback = self._native_transfer(direction, stype, call.plan, scalars)
        self._callbacks.append(callback)  # alive as long as the instance
        return dataclasses.replace(call, function=ctypes.cast(callback, c_void_p).value)

    def _native_transfer(self, direction: str, stype: str, plan, scalars: tuple[int, ...]):
        """fmi3Get<type>/fmi3Set<type>'s signature over ``fn[direction + stype]`` of ``scalars``, each
        at its position in the plan's elements."""
        function, n = self.fn[f"{direction}{stype}"], len(scalars)
        vrs, values = (c_uint32 * n)(*scalars), (C_TYPES[stype] * n)()
        positions = plan.positions

        def call(instance, _vrs, _n_vrs, elements, _n_elements) -> int:
            try:
                if direction == "Get":
                    status = function(instance, vrs, n, values)
                    for k, position in enumerate(positions):
                        elements[position] = values[k]
                    return status
                for k, position in enumerate(positions):
                    values[k] = elements[position]
                return function(instance, vrs, n, values)
            except Exception as exc:  # noqa: BLE001 - cannot cross C: told in the log, the call failed
                self._on_log(None, ERROR, b"master", f"{direction}{stype} of the clocked values: {exc!r}".encode())
                return ERROR

        prototype = CFUNCTYPE(c_int, c_void_p, POINTER(c_uint32), c_size_t, POINTER(plan.buffer._type_), c_size_t)
        return prototype(call)

    def events_summary(self) -> dict:
        return super().events_summary() | {"clock_activations": dict(self.counts)}


def _start(stype: str, start):
    """A clocked output's value before its clock's first activation: its start, else 0 (a Boolean's
    as the master holds it, 0 or 1)."""
    if start is None:
        return 0
    value = parse_start(FMI3_TYPE_OF[stype], start)
    return int(value) if isinstance(value, bool) else value


def _call_on(plain, instance, stype: str, vrs, values, picked: list[int], fill: bool) -> int:
    """``plain`` on the scalars ``picked`` of a call (k-th of ``vrs`` / ``values``): a get copies
    their values back (``fill``), a set hands them on."""
    ctype = getattr(values, "_type_", C_TYPES[stype])
    sub = (ctype * len(picked))(*([] if fill else [values[k] for k in picked]))
    status = plain(instance, (c_uint32 * len(picked))(*[vrs[k] for k in picked]), len(picked), sub)
    if fill and status <= WARNING:
        for j, k in enumerate(picked):
            values[k] = sub[j]
    return status
