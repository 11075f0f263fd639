"""The multi-rate schedule as flat integer arrays: pure functions, no FMUs, no floating-point time.

Time is counted in base ticks. Instance ``i`` is at a communication point at every tick that is a
multiple of its step ``n_i`` ticks, and steps from there by ``n_i`` ticks. The pattern of operations
repeats with the period ``P = lcm(n_i)``, so it is stored once, for offsets
``0 .. P-1``, as a CSR table: ``ops[op_start[j]:op_start[j+1]]`` are the operations at tick offset
``offsets[j]``, each a pair (opcode, instance index). A compiled inner loop can run the same arrays.

Operations, and what they mean for the values passed between instances:

- ``GET i``: read instance i's connected outputs into the master's value buffer (one get per type).
- ``SET i``: write instance i's connected inputs from the buffer (one set per type).
- ``STEP i``: doStep(t, n_i * base_tick).

Gauss-Seidel (default): at each tick, the instances at a communication point go in dependency
order, each ``SET, STEP, GET``: an instance sees the outputs its sources produced at the end of the
step they just took (the drive's mean torque over the step reaches the arm for that same step).
Two kinds of source publish their outputs only when time reaches them, with a ``GET`` at the start
of their next communication point instead (a "late" GET):
- an instance whose step is longer than that of one of its targets: stepping first, a 1 ms
  supervisor would hand a 5 kHz drive the reference for 1 ms ahead, five drive steps early
  (measured in draw_m: 1.5e-3 rad of joint error, against 9e-6 rad with the reference passed at its
  own time);
- an instance with no connected input (a pure source such as a reference generator): there is no
  loop for the Gauss-Seidel update to help, and its outputs are values at its current time, which a
  sampling target (a drive reading its reference at the start of its step) wants at that time, not
  one step early.
The drives, whose torque output is the mean over the step just taken, keep the Gauss-Seidel GET.
Jacobi: at each tick, ``GET`` of every instance at a communication point, then ``SET`` of each, then
``STEP`` of each: every input is the source's output at the latest communication point of the
source at or before the target's step start (what libcosim's fixed-step algorithm does).
Between communication points a value stays as it was last published (zero-order hold).

Sampling for the recorder and other observers is no operation here: the loops take the samples
due at a tick before its operations (cosim/engine/observers.py).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

GET, SET, STEP = 1, 2, 3
OP_NAMES = {GET: "GET", SET: "SET", STEP: "STEP"}


@dataclass(frozen=True)
class Schedule:
    names: tuple  # instance names; an instance's index in the op table
    step_ticks: np.ndarray  # int64 per instance
    period: int  # ticks after which the pattern repeats
    offsets: np.ndarray  # int64 tick offsets (within the period) that have operations
    op_start: np.ndarray  # int64, len(offsets) + 1
    ops: np.ndarray  # int32 (n, 2): opcode, instance index
    late_get: tuple = ()  # Gauss-Seidel: instances whose GET comes before their STEP (at time t)

    def ops_at(self, tick: int) -> list[tuple[str, str]]:
        """The operations at an absolute tick, readable: [("STEP", "arm"), ...] (for tests and docs)."""
        j = np.searchsorted(self.offsets, tick % self.period)
        if j >= len(self.offsets) or self.offsets[j] != tick % self.period:
            return []
        return [(OP_NAMES[int(c)], self.names[i]) for c, i in self.ops[self.op_start[j] : self.op_start[j + 1]]]

    def steppers_at(self, tick: int) -> list[str]:
        return [n for op, n in self.ops_at(tick) if op == "STEP"]


def _reachable(start: str, succ: dict) -> set[str]:
    seen, stack = {start}, [start]
    while stack:
        for m in succ[stack.pop()]:
            if m not in seen:
                seen.add(m)
                stack.append(m)
    return seen


def dependency_order(
    names: list[str],
    edges: set[tuple[str, str]],
    explicit: list[str] | None = None,
    steps: dict[str, int] | None = None,
) -> list[str]:
    """Gauss-Seidel order: every instance after the instances it takes inputs from.

    The connection graph (edge src -> dst) is split into strongly connected components (feedback
    loops); the components go in topological order. Inside a loop, which has no topological order,
    instances go by their distance from the loop's entry points, the instances fed from outside
    the loop: the drives, fed by the supervisor, go before the arm they drive, and the arm, whose
    outputs are its state and do not depend on its input within a step, then integrates under the
    torque the drives produced for the step. A loop nobody feeds from outside (e.g. a supervisor
    that also monitors the arm) is entered at its slowest instance (largest ``steps``), the outer
    loop that leads. Among equals file order decides. A system file can give ``order`` explicitly."""
    if explicit:
        return list(explicit)
    rank = {n: k for k, n in enumerate(names)}
    succ = {n: {d for s, d in edges if s == n and d != n} for n in names}
    pred = {n: {s for s, d in edges if d == n and s != n} for n in names}
    reach = {n: _reachable(n, succ) for n in names}
    comp_of, comps = {}, []
    for n in names:
        if n not in comp_of:
            members = sorted((m for m in reach[n] if n in reach[m]), key=rank.get)
            for m in members:
                comp_of[m] = len(comps)
            comps.append(members)
    comp_pred = [{comp_of[p] for m in c for p in pred[m]} - {k} for k, c in enumerate(comps)]
    order: list[str] = []
    done: set[int] = set()
    while len(done) < len(comps):
        ready = [k for k in range(len(comps)) if k not in done and comp_pred[k] <= done]
        k = min(ready, key=lambda c: rank[comps[c][0]])
        done.add(k)
        order += _loop_order(comps[k], pred, succ, rank, steps or {})
    return order


def _loop_order(members: list[str], pred: dict, succ: dict, rank: dict, steps: dict) -> list[str]:
    """Members of one feedback loop by breadth-first distance from its entry points."""
    inside = set(members)
    slowest = max(steps.get(m, 1) for m in members)
    entries = [m for m in members if pred[m] - inside] or [m for m in members if steps.get(m, 1) == slowest][:1]
    dist = {m: 0 for m in entries}
    frontier = list(entries)
    while frontier:
        nxt = []
        for m in frontier:
            for d in sorted(succ[m] & inside, key=rank.get):
                if d not in dist:
                    dist[d] = dist[m] + 1
                    nxt.append(d)
        frontier = nxt
    return sorted(members, key=lambda m: (dist.get(m, len(members)), rank[m]))


def build_schedule(
    step_ticks: dict[str, int],
    order: list[str],
    algorithm: str,
    has_inputs: set[str],
    has_outputs: set[str],
    late_get: set[str] = frozenset(),
) -> Schedule:
    """The op table for instances (name -> step in ticks) in ``order``.

    has_inputs / has_outputs: instances with connected inputs / outputs (only they get SET / GET).
    late_get (Gauss-Seidel): instances whose outputs are read at the start of their communication
    point instead of right after their step (see late_publishers)."""
    if algorithm not in ("gauss-seidel", "jacobi"):
        raise ValueError(f"algorithm {algorithm!r} is not gauss-seidel or jacobi")
    for name, n in step_ticks.items():
        if not isinstance(n, (int, np.integer)) or n < 1:
            raise ValueError(f"instance {name!r}: step of {n!r} ticks is not a positive whole number of base ticks")
    names = tuple(order)
    index = {n: k for k, n in enumerate(names)}
    period = math.lcm(*[int(step_ticks[n]) for n in names])
    offsets, op_start, ops = [], [0], []
    for off in range(period):
        here = []
        active = [n for n in names if off % step_ticks[n] == 0]
        if algorithm == "gauss-seidel":
            here += [(GET, index[n]) for n in active if n in has_outputs and n in late_get]
            for n in active:
                if n in has_inputs:
                    here.append((SET, index[n]))
                here.append((STEP, index[n]))
                if n in has_outputs and n not in late_get:
                    here.append((GET, index[n]))
        else:
            here += [(GET, index[n]) for n in active if n in has_outputs]
            here += [(SET, index[n]) for n in active if n in has_inputs]
            here += [(STEP, index[n]) for n in active]
        if here:
            offsets.append(off)
            ops += here
            op_start.append(len(ops))
    return Schedule(
        names=names,
        step_ticks=np.array([step_ticks[n] for n in names], dtype=np.int64),
        period=period,
        offsets=np.array(offsets, dtype=np.int64),
        op_start=np.array(op_start, dtype=np.int64),
        ops=np.array(ops, dtype=np.int32).reshape(-1, 2),
        late_get=tuple(n for n in names if algorithm == "gauss-seidel" and n in late_get),
    )


def late_publishers(step_ticks: dict[str, int], edges: set[tuple[str, str]]) -> set[str]:
    """Sources Gauss-Seidel passes on at their next communication point (see the module notes):
    those with a step longer than one of their targets', and those with no connected input."""
    fed = {d for _, d in edges}
    return {s for s, d in edges if step_ticks[s] > step_ticks[d] or s not in fed}


def schedule_for(system) -> Schedule:
    """The schedule of a validated cosim.model.system.System."""
    names = list(system.instances)
    edges = {(c.src, c.dst) for c in system.connections}
    steps = {n: system.instances[n].step_ticks for n in names}
    order = dependency_order(names, edges, system.order, steps)
    return build_schedule(
        steps,
        order,
        system.algorithm,
        # an instance with inputs from a file takes them at its SET (cosim/engine/file_inputs.py)
        has_inputs={c.dst for c in system.connections} | {c.instance for f in system.input_files for c in f.columns},
        has_outputs={c.src for c in system.connections},
        late_get=late_publishers(steps, edges),
    )


@dataclass(frozen=True)
class Tasks:
    """The independent tasks of every offset of a Schedule (``independent_tasks``), as CSR arrays:
    the tasks at offset ``offsets[j]`` are ``task_start[j] .. task_start[j+1]``, task k the op indices
    ``task_ops[task_op_start[k] : task_op_start[k+1]]`` in table order."""

    task_start: np.ndarray  # int64, len(offsets) + 1
    task_op_start: np.ndarray  # int64, tasks + 1
    task_ops: np.ndarray  # int64 op indices
    task_instances: tuple  # per task: the instance indices it steps (a frozenset)


def independent_tasks(schedule: Schedule, edges: set[tuple[int, int]]) -> Tasks:
    """The ops of each offset split into tasks that may run at once: the connected parts of the
    instances active there (those with an op) under the connections between them (``edges``: pairs of
    instance indices, either direction). Instances of different parts exchange no value at that tick:
    a connection to an instance that is not at a communication point there carries what that one
    published before, so the order between the parts does not matter, and running them at once gives
    what the serial loop gives. Each part keeps its ops in table order (Gauss-Seidel within it)."""
    neighbours: dict[int, set[int]] = {}
    for a, b in edges:
        neighbours.setdefault(a, set()).add(b)
        neighbours.setdefault(b, set()).add(a)
    task_start, task_op_start, task_ops, task_instances = [0], [0], [], []
    for j in range(len(schedule.offsets)):
        ops = range(int(schedule.op_start[j]), int(schedule.op_start[j + 1]))
        active = {int(schedule.ops[o, 1]) for o in ops}
        part_of: dict[int, int] = {}
        for i in sorted(active):
            if i in part_of:
                continue
            stack, part_of[i] = [i], i
            while stack:
                for m in neighbours.get(stack.pop(), ()):
                    if m in active and m not in part_of:
                        part_of[m] = i
                        stack.append(m)
        parts = sorted(set(part_of.values()))
        for p in parts:
            task_ops += [o for o in ops if part_of[int(schedule.ops[o, 1])] == p]
            task_op_start.append(len(task_ops))
            task_instances.append(frozenset(i for i, q in part_of.items() if q == p))
        task_start.append(task_start[-1] + len(parts))
    return Tasks(
        task_start=np.array(task_start, dtype=np.int64),
        task_op_start=np.array(task_op_start, dtype=np.int64),
        task_ops=np.array(task_ops, dtype=np.int64),
        task_instances=tuple(task_instances),
    )
