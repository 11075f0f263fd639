"""The op table walked in Python: the readable reference loop the compiled one (native_loop.py,
native/cosim_loop.c) is held to bit for bit (tests/engine/test_native.py), and the transfers of
initialization for either engine (cosim/engine/master.py).

It walks the flat op table of cosim/model/schedule.py: per tick offset of a period its GETs, SETs
and STEPs, the samples due at a tick taken before its operations (cosim/engine/observers.py), on
the value buffers and get/set groups of cosim/engine/transfers.py; with extrapolation or the
coupling estimate it works on the value history of cosim/engine/coupling.py, computing what the
compiled loop computes with the same operations in the same order (cosim/model/extrapolation.py).
"""

from __future__ import annotations

import time as _time

import numpy as np

from ..model.schedule import SET, STEP


class PythonLoop:
    """The op table walked in Python. It also makes the transfers of initialization (for every
    engine). With a History (extrapolation, coupling defects) it computes what the compiled loop
    computes, operation by operation (cosim/model/extrapolation.py)."""

    def __init__(self, master):
        sch, sys_ = master.schedule, master.system
        self.schedule, self.system, self.li, self.sampling = sch, sys_, master.li, master.sampling
        self.tr = master.transfers
        self.h = [int(n) * sys_.base_tick for n in sch.step_ticks]
        self.tick = 0
        self.history = master.history
        self.level = 0
        if self.history is not None:
            self.scratch = [[(np.zeros(g.n), np.zeros(g.n)) for g in groups] for groups in self.tr.sets]

    def state_arrays(self) -> dict[str, np.ndarray]:
        """The loop's state between periods outside the FMUs, by name (what a checkpoint saves and a
        resume restores in place): the held outputs, and with extrapolation or the coupling estimate
        their history (shared with the compiled loop)."""
        out = {f"values.{t}": v for t, v in self.tr.values.items()}
        # the inputs last set, which the energy residual of a power bond reads for the next step
        out.update({f"inputs.{k}": g.inputs for k, g in enumerate(self.tr.all_sets())})
        if self.history is not None:
            out.update(self.history.state_arrays())
        return out

    # ------------------------------------------------------------------------------ transfers
    def get_held(self, k: int, t: float, what: str = "") -> None:
        comp = self.li[k].component
        for g in self.tr.gets[k]:
            status = g.fn(comp, g.vrs, g.n, g.target)
            if status > 1:
                self.li[k].fail(g.function_name, t, status, what)
            if g.into is not None:  # outputs of a narrower type: cast into the buffer (exact)
                np.copyto(g.into, g.scratch)

    def set_held(self, k: int, t: float, what: str = "") -> None:
        comp, values = self.li[k].component, self.tr.values
        for g in self.tr.sets[k]:
            np.take(values[g.type], g.gather, out=g.inputs)
            status = g.fn(comp, g.vrs, g.n, g.target)
            if status > 1:
                self.li[k].fail(g.function_name, t, status, what)

    def get_shifting(self, k: int, t: float, tick: int) -> None:
        """The history moves one slot down when these outputs are for a later time than the newest."""
        hist = self.history
        t_out = tick + int(hist.tables.publish_delay[k])
        if t_out > hist.last_publication[k]:
            hist.last_publication[k] = t_out
            older, reals = hist.older, self.tr.values["Real"]
            for g in self.tr.gets[k]:
                if g.type == "Real":
                    older[1:, g.values] = older[:-1, g.values]
                    older[0, g.values] = reals[g.values]
        self.get_held(k, t)

    def set_from_history(self, k: int, t: float, o: int, tick: int) -> None:
        """Power bonds and defects accumulated, then the Real inputs extrapolated as
        y = a + (a - b) w1 [+ (b - c) w2] in the compiled loop's order of operations; other types
        held. In place."""
        hist, comp, values = self.history, self.li[k].component, self.tr.values
        tables, slot = hist.tables, int(hist.tables.op_slot[o])
        if hist.bonds_of[k]:
            self._exchange_power(k, tick)
        for g, (diff, older) in zip(self.tr.sets[k], self.scratch[k]):
            np.take(values[g.type], g.gather, out=g.inputs)
            if g.type == "Real" and slot >= 0:
                if tables.defects:
                    self._accumulate_defects(g, slot)
                if tables.order >= 1:
                    w = tables.weights[self.level, slot : slot + g.n]
                    np.take(hist.older[0], g.gather, out=older)
                    np.subtract(g.inputs, older, out=diff)
                    np.multiply(diff, w[:, 0], out=diff)
                    np.add(g.inputs, diff, out=g.inputs)
                    if tables.order == 2:
                        np.take(hist.older[1], g.gather, out=diff)
                        np.subtract(older, diff, out=diff)
                        np.multiply(diff, w[:, 1], out=diff)
                        np.add(g.inputs, diff, out=g.inputs)
            status = g.fn(comp, g.vrs, g.n, g.target)
            if status > 1:
                self.li[k].fail(g.function_name, t, status)

    def _exchange_power(self, k: int, tick: int) -> None:
        """The energy of instance k's last step across its power bonds (cosim/engine/coupling.py), from
        the inputs it was given for that step, before they are replaced."""
        hist, reals = self.history, self.tr.values["Real"]
        inputs = next(g.inputs for g in self.tr.sets[k] if g.type == "Real")
        for n in hist.bonds_of[k]:
            a, b, e_a, f_a, e_b, f_b = (int(x) for x in hist.bond_index[n])
            state, (h_a, h_b) = hist.bond_state[n], hist.bond_step[n]
            if k == a and tick > 0:
                state[0] += (reals[e_a] * inputs[f_a]) * h_a
            if k == b:
                if tick > 0:
                    state[1] += (inputs[e_b] * (0.5 * (state[2] + reals[f_b]))) * h_b
                state[2] = reals[f_b]
            residual = state[0] - state[1]
            state[3] = max(state[3], abs(residual))
            hist.trace[n, tick // hist.trace_every] = residual

    def _accumulate_defects(self, g, slot: int) -> None:
        hist, tables = self.history, self.history.tables
        b, a = tables.defect_slots[self.level, slot : slot + g.n].T
        e = tables.defect_weights[self.level, slot : slot + g.n]
        ok = b >= 0
        if not np.any(ok):
            return
        stack = np.vstack([self.tr.values["Real"][None, :], hist.older])
        idx, b, a, e = g.gather[ok], b[ok], a[ok], e[ok]
        pred = stack[b, idx]
        if tables.order >= 1:
            nxt = stack[b + 1, idx]
            pred = pred + (pred - nxt) * e[:, 0]
            if tables.order == 2:
                pred = pred + (nxt - stack[b + 2, idx]) * e[:, 1]
        d = pred - stack[a, idx]
        inputs = hist.first_input[g.instance] + np.flatnonzero(ok)
        hist.defect_max[inputs] = np.fmax(hist.defect_max[inputs], np.abs(d))
        hist.defect_sum_sq[inputs] += d * d
        hist.defect_count[inputs] += 1

    # -------------------------------------------------------------------------------- stepping
    def run_periods(self, c0: int, c1: int, max_wall: float) -> int:
        """Periods c0 .. c1-1 of the op table, the samples due before each tick's ops; returns the
        period reached (less than c1 once max_wall seconds have passed, at a period boundary)."""
        sch, dt, stop, period = self.schedule, self.system.base_tick, self.system.stop_ticks, self.schedule.period
        pattern = [
            (
                int(sch.offsets[j]),
                [
                    (int(sch.ops[o, 0]), int(sch.ops[o, 1]), o)
                    for o in range(int(sch.op_start[j]), int(sch.op_start[j + 1]))
                ],
            )
            for j in range(len(sch.offsets))
        ]
        comps = [li.component for li in self.li]
        dostep = [li.raw.fmi2DoStep for li in self.li]
        set_held, get_held, h = self.set_held, self.get_held, self.h
        history, set_from_history, get_shifting = self.history, self.set_from_history, self.get_shifting
        sampling = self.sampling
        due = sampling.next_due()
        deadline = _time.perf_counter() + max_wall if max_wall > 0 else np.inf
        for cyc in range(c0, c1):
            base = cyc * period
            if cyc > c0 and _time.perf_counter() >= deadline:
                self.tick = base
                return cyc
            if history is not None:
                self.level = history.tables.level(cyc)
            for off, ops in pattern:
                k = base + off
                if k >= stop:
                    return self._finish_run(c1)
                self.tick = k
                if k >= due:
                    due = sampling.take_until(k)
                t = k * dt
                for code, i, o in ops:
                    if code == STEP:
                        status = dostep[i](comps[i], t, h[i], 1)
                        if status > 1:
                            self.li[i].fail("fmi2DoStep", t, status, f"step {h[i]:.9g} s")
                    elif code == SET:
                        if history is None:
                            set_held(i, t)
                        else:
                            set_from_history(i, t, o, k)
                    elif history is None:
                        get_held(i, t)
                    else:
                        get_shifting(i, t, k)
        if c1 * period >= stop:
            return self._finish_run(c1)
        self.tick = c1 * period
        return c1

    def _finish_run(self, c1: int) -> int:
        """At the stop: the samples due up to it (the last at the stop time itself)."""
        self.tick = self.system.stop_ticks
        self.sampling.take_until(self.tick)
        return c1
