"""Input extrapolation and the coupling-defect estimate as tables of weights: pure functions, no FMUs.

Both loops (PythonLoop of cosim/engine/python_loop.py and the compiled one of cosim/engine/native) extrapolate from
the same tables with the same floating-point operations in the same order, so their results are
bit-identical. Everything that depends on time is worked out here once, from the integer ticks of
the schedule, in exact rational arithmetic, and rounded once to a double.

History. The master keeps, for every connected Real output, its last ``depth`` published values:
slot 0 is the value buffer itself (the newest publication), slot s the one s publications older.
A GET shifts the history first, unless its outputs are for the same time as the newest ones (a
source read before its step at tick 0 publishes the initial values a second time). The time of
a publication is the GET's tick plus the source's step for a Gauss-Seidel source read after its
step, else the GET's tick (``publish_delay``).

Extrapolation of order q (0 zero-order hold, 1 linear, 2 quadratic). A target stepping over
[t, t + h] holds its inputs over the step, so what matters is the input's mean over the step:
each input is the mean over [t, t + h] of the polynomial through the source's q + 1 newest
publications (fewer while it has published fewer), written with the newest values a, b, c as

    y = a + (a - b) * w1                      (linear)
    y = a + (a - b) * w1 + (b - c) * w2       (quadratic, evaluated left to right)

For linear extrapolation the mean is the value in the middle of the step; for quadratic it is not,
and taking the mean is what gives a target that integrates a held input third-order accuracy.
The weights repeat with the period of the op table once every history is full; before that, the
first periods have weights of their own (``levels``: period c uses level min(c, levels - 1)).

Coupling defect (local error of the coupling, per connection). At each communication point of
a target, for its previous step [t - h, t]: the polynomial the master extrapolated with for that
step (the one through the q + 1 newest publications it had then), evaluated at the step's end t,
minus the source's publication at t (its newest at or before t, as it is now known). For zero-
order hold that is the change of the source's output over the step; when the source had already
published for the step's end (a Gauss-Seidel source ahead of its target), it is zero. In the
history as it is now, the old polynomial's values are slots b, b + 1, b + 2 (b: publications
since then) and the publication at t is slot a:

    d = (H[b] + (H[b] - H[b+1]) * e1 + (H[b+1] - H[b+2]) * e2) - H[a]      (terms up to the order)

with (b, a) = (-1, -1) where no defect is defined (the first step, or a history too short).
"""

from __future__ import annotations

from dataclasses import dataclass
from fractions import Fraction
from functools import cache

import numpy as np

from .schedule import GET, SET

ORDERS = {"zoh": 0, "linear": 1, "quadratic": 2}
MAX_DEPTH = 8  # history slots at most; a defect that would need more is not estimated


@dataclass(frozen=True, eq=False)
class Tables:
    order: int  # 0, 1, 2
    depth: int  # history slots (slot 0: the value buffer)
    defects: bool  # whether the coupling defect is estimated
    publish_delay: np.ndarray  # int64 per instance: ticks from a GET to its outputs' time
    op_slot: np.ndarray  # int64 per op of the period: its first weight slot, -1 if no Real SET
    weights: np.ndarray  # float64 (levels, slots, 2): w1, w2
    defect_slots: np.ndarray  # int32 (levels, slots, 2): b, a (-1: none)
    defect_weights: np.ndarray  # float64 (levels, slots, 2): e1, e2

    @property
    def levels(self) -> int:
        return self.weights.shape[0]

    def level(self, period_index: int) -> int:
        return min(period_index, self.levels - 1)


def _basis(nodes: list[int]) -> list[list[Fraction]]:
    """Coefficients (constant first) of the Lagrange basis polynomials through ``nodes``."""
    out = []
    for j, xj in enumerate(nodes):
        coef = [Fraction(1)]
        for m, xm in enumerate(nodes):
            if m != j:
                scale = Fraction(1, xj - xm)
                coef = [
                    (coef[i - 1] if i else 0) * scale - (coef[i] if i < len(coef) else 0) * xm * scale
                    for i in range(len(coef) + 1)
                ]
        out.append(coef)
    return out


def _mean(coef: list[Fraction], lo: int, hi: int) -> Fraction:
    """Mean of the polynomial over [lo, hi] (lo < hi)."""
    return sum(c * Fraction(hi ** (i + 1) - lo ** (i + 1), i + 1) for i, c in enumerate(coef)) / (hi - lo)


def _value(coef: list[Fraction], x: int) -> Fraction:
    return sum(c * x**i for i, c in enumerate(coef))


def newest_first_weights(basis_values: list[Fraction]) -> tuple[float, float]:
    """(w1, w2) of y = a + (a - b) w1 + (b - c) w2 for y = L0 a + L1 b + L2 c (L0 + L1 + L2 = 1)."""
    L = list(basis_values) + [Fraction(0)] * (3 - len(basis_values))
    return float(-(L[1] + L[2])), float(-L[2])


def mean_weights(pubs: list[int], order: int, lo: int, hi: int) -> tuple[float, float]:
    """Weights of the mean over [lo, hi] of the polynomial through the order + 1 newest ``pubs``."""
    return _mean_weights(tuple(p - lo for p in pubs[: order + 1]), hi - lo)


def point_weights(pubs: list[int], order: int, x: int) -> tuple[float, float]:
    """Weights of the value at x of the polynomial through the order + 1 newest ``pubs``."""
    return _point_weights(tuple(p - x for p in pubs[: order + 1]))


@cache
def _mean_weights(nodes: tuple, length: int) -> tuple[float, float]:
    """Relative to the start of the interval: the same pattern repeats every period."""
    if len(nodes) < 2:
        return 0.0, 0.0
    return newest_first_weights([_mean(c, 0, length) for c in _basis(list(nodes))])


@cache
def _point_weights(nodes: tuple) -> tuple[float, float]:
    if len(nodes) < 2:
        return 0.0, 0.0
    return newest_first_weights([_value(c, 0) for c in _basis(list(nodes))])


def build_tables(schedule, algorithm: str, order: int, set_sources: list, publishers: set, defects: bool) -> Tables:
    """The tables for a schedule (cosim/model/schedule.py). ``set_sources[i]``: the source instance of
    each Real input of instance i (empty when it has none); ``publishers``: instances with
    connected Real outputs. Walks the op table in integer ticks, keeping each source's list of
    publication ticks as the loops keep its values, until the weights of a period repeat."""
    n_inst = len(schedule.names)
    late = {schedule.names.index(n) for n in schedule.late_get}
    steps = [int(n) for n in schedule.step_ticks]
    delay = np.array(
        [steps[k] if algorithm == "gauss-seidel" and k not in late else 0 for k in range(n_inst)], dtype=np.int64
    )
    op_slot = np.full(len(schedule.ops), -1, dtype=np.int64)
    n_slots = 0
    for o, (code, i) in enumerate(schedule.ops):
        if code == SET and len(set_sources[i]):
            op_slot[o], n_slots = n_slots, n_slots + len(set_sources[i])
    pubs = {s: [0] for s in publishers}  # publication ticks, newest first
    previous = {}  # (target, input) -> publication ticks at its last SET
    levels, depth = [], order + 1
    for c in range(2 * MAX_DEPTH + 4):
        w = np.zeros((max(n_slots, 1), 2))
        ds = np.full((max(n_slots, 1), 2), -1, dtype=np.int32)
        de = np.zeros((max(n_slots, 1), 2))
        for j, off in enumerate(schedule.offsets):
            k = c * schedule.period + int(off)
            for o in range(int(schedule.op_start[j]), int(schedule.op_start[j + 1])):
                code, i = (int(x) for x in schedule.ops[o])
                if code == SET and op_slot[o] >= 0:
                    for m, s in enumerate(set_sources[i]):
                        slot = op_slot[o] + m
                        w[slot] = mean_weights(pubs[s], order, k, k + steps[i])
                        if defects:
                            depth = max(depth, _defect(pubs[s], previous.get((i, m)), order, k, ds[slot], de[slot]))
                        previous[(i, m)] = list(pubs[s])
                elif code == GET and i in pubs:
                    t_out = k + int(delay[i])
                    if t_out > pubs[i][0]:
                        pubs[i].insert(0, t_out)
        levels.append((w, ds, de))
        if c >= MAX_DEPTH + 2 and all(np.array_equal(x, y) for x, y in zip(levels[-1], levels[-2])):
            levels.pop()
            break
    else:
        raise RuntimeError("extrapolation weights did not become periodic (a bug in cosim/model/extrapolation.py)")
    return Tables(
        order=order,
        depth=min(depth, MAX_DEPTH),
        defects=defects,
        publish_delay=delay,
        op_slot=op_slot,
        weights=np.stack([x[0] for x in levels]),
        defect_slots=np.stack([x[1] for x in levels]),
        defect_weights=np.stack([x[2] for x in levels]),
    )


def _defect(
    now: list[int], before: list[int] | None, order: int, k: int, slots: np.ndarray, weights: np.ndarray
) -> int:
    """Fill the defect slots (b, a) and weights (e1, e2) of one input at tick k; returns the history
    depth it needs (0 when there is no defect here)."""
    if before is None:
        return 0
    b = now.index(before[0])
    a = next(s for s, p in enumerate(now) if p <= k)
    need = max(b + order + 1, a + 1)  # the formula reads slots b .. b + order
    if need > MAX_DEPTH:
        return 0
    slots[:] = (b, a)
    weights[:] = point_weights(before, order, k)
    return need
