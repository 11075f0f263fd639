"""Every FMU under an importer that keeps time the way most importers do: in doubles, t += h.

Such an importer hands the FMU steps that the project's own master (integer ticks) never does:
slivers of 1e-14 .. 1e-9 s left over at a stop time, steps a few ulp short or long of a tick,
steps shorter than any internal period, steps many periods long. Every FMU declares
canHandleVariableCommunicationStepSize, so each such step must be taken (fmpy raises on any status
other than OK, and no warning may be logged), and the results must match a run on the integer-tick
grid:

- Where the grids coincide (whole-tick steps, only the time accumulated in doubles), bit for bit:
  the drive's tick window takes every rounded communication point as its tick, the mechanical
  FMUs never read t, the signal sources evaluate the same t.
- Otherwise, at checkpoints both runs reach exactly, within the bounds stated at each test and the
  reasons given there. Inputs change only at checkpoints, so both runs see the same input on the
  same intervals.

The rough step sequences are random with fixed seeds: deterministic, and one seed per run keeps
failures reproducible.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from helpers import fmu_path
from helpers.fmu_harness import Slave

EPS = np.finfo(float).eps
SEEDS = (1, 2, 3)
KINDS = ("sliver", "ulp off a tick", "shorter than a period", "whole ticks", "long")


# ------------------------------------------------------------------------------------ the importer


def rough_step(rng: np.random.Generator, t: float, tick: float, long: float) -> tuple[str, float]:
    """One step size of the kind an importer's arithmetic produces, from time t on a grid of `tick`."""
    kind = KINDS[rng.integers(len(KINDS))]
    if kind == "sliver":
        return kind, 10.0 ** rng.uniform(-14, -9)
    if kind == "ulp off a tick":  # aims at a tick ahead and misses it by a few ulp of t
        target = (math.floor(t / tick + 1e-6) + rng.integers(1, 4)) * tick
        return kind, (target - t) + int(rng.integers(-6, 7)) * math.ulp(max(t, tick))
    if kind == "shorter than a period":
        return kind, rng.uniform(0.02, 0.98) * tick
    if kind == "whole ticks":
        return kind, int(rng.integers(1, 5)) * tick
    return kind, rng.uniform(1.0, long / tick) * tick


class RoughImporter:
    """Steps one instance from checkpoint to checkpoint with random step sizes, t += h; the last
    step of each stretch is what is left to the checkpoint (t is then the checkpoint exactly)."""

    def __init__(self, slave: Slave, seed: int, tick: float, long: float):
        self.slave, self.rng, self.tick, self.long = slave, np.random.default_rng(seed), tick, long
        self.t = 0.0
        self.kinds: dict[str, int] = dict.fromkeys(KINDS, 0)
        self.steps = 0
        self.smallest = math.inf

    def step(self, h: float, after_step=None) -> None:
        self.slave.fmu.doStep(self.t, h)  # raises on any status but OK
        if after_step:
            after_step(self.t, h)
        self.t += h
        self.steps += 1
        self.smallest = min(self.smallest, h)

    def step_to(self, checkpoint: float, after_step=None) -> None:
        while True:
            kind, h = rough_step(self.rng, self.t, self.tick, self.long)
            if not (h > 0.0) or self.t + h >= checkpoint:
                break
            self.kinds[kind] += 1
            self.step(h, after_step)
        while self.t < checkpoint:
            self.step(checkpoint - self.t, after_step)


def integer_tick_run(slave: Slave, tick: float, checkpoints, at_checkpoint, after_step=None) -> None:
    """The reference: steps of one tick at t = k * tick, k an integer, as the project's master."""
    first = 0
    for j, c in enumerate(checkpoints):
        for k in range(first, round(c / tick)):
            slave.fmu.doStep(k * tick, tick)
            if after_step:
                after_step(k * tick, tick)
        first = round(c / tick)
        at_checkpoint(j)


def rough_run(importer: RoughImporter, checkpoints, at_checkpoint, after_step=None) -> None:
    for j, c in enumerate(checkpoints):
        importer.step_to(c, after_step)
        at_checkpoint(j)


def open_fmu(name: str, integers: dict[str, int] | None = None, **reals) -> Slave:
    s = Slave(fmu_path(name), name)
    s.fmu.setupExperiment(startTime=0.0)
    s.set(**reals)
    for key, value in (integers or {}).items():
        s.fmu.setInteger([s.vr[key]], [value])
    s.fmu.enterInitializationMode()
    s.fmu.exitInitializationMode()
    return s


def assert_quiet(*slaves: Slave) -> None:
    """No step was refused or warned about (fmpy raised already on a refusal)."""
    for s in slaves:
        assert [entry for entry in s.log if entry[0] != "OK"] == []


def assert_every_kind_was_taken(importer: RoughImporter) -> None:
    assert all(importer.kinds[k] > 0 for k in KINDS), importer.kinds
    assert importer.smallest < 1e-12


# ----------------------------------------------------------------------------------------- drive

T_CURRENT = 5e-5
DRIVE_OUTPUTS = ("i", "i_ref", "u", "omega_m")


def drive_inputs(mode: int, j: int) -> dict[str, float]:
    """Inputs for the stretch after checkpoint j: references and encoder readings that change at
    every checkpoint, as a coupled joint's would. The loop errors change sign, so that the
    integrators stay far from the limits (i about 1 A of i_max = 15 A, u a few V of 24 V): no
    anti-windup decision sits where a rounding difference could flip it. In position mode the
    encoder rate is zero: a position tick inside a step extrapolates q_meas + dq_meas*(time since
    the step began), which by design depends on where the steps begin."""
    w, e = math.sin(0.7 * j), math.sin(1.3 * j)
    q_meas = 0.001 * j
    if mode == 2:
        return dict(q_ref=q_meas + 2e-5 * e, dq_ref=0.002 * w, tau_ff=0.3 + 0.1 * w, q_meas=q_meas, dq_meas=0.0)
    return dict(q_ref=0.0, dq_ref=0.05 * w, tau_ff=0.3 + 0.1 * w, q_meas=q_meas, dq_meas=0.05 * w - 0.003 * e)


def distance_to_a_tick(t: float) -> float:
    """How far the drive moves a communication point: to the nearest tick if it lies within the
    documented tick window (1e-5 T_current + 1e-12 |t|), else not at all."""
    gap = abs(t - round(t / T_CURRENT) * T_CURRENT)
    return gap if gap <= 1e-5 * T_CURRENT + 1e-12 * abs(t) else 0.0


def drive_trace(mode: int, importer_seed: int | None, checkpoints):
    """Outputs at every checkpoint; per stretch the charge (sum of tau*h) and how far the importer's
    weights h may be from the times the FMU's means cover (sum of |tau| * the distances its step's
    ends are moved to a tick)."""
    s = open_fmu("Motor8526Drive", {"mode": mode})
    rows, charge, slack = [], [0.0] * len(checkpoints), [0.0] * len(checkpoints)
    stretch = [0]
    s.set(**drive_inputs(mode, 0))

    def at_checkpoint(j):
        rows.append(s.get(*DRIVE_OUTPUTS))
        s.set(**drive_inputs(mode, j + 1))
        stretch[0] = j + 1

    def after_step(t, h):
        tau = s.get("tau")[0]
        charge[stretch[0]] += tau * h
        slack[stretch[0]] += abs(tau) * (distance_to_a_tick(t) + distance_to_a_tick(t + h))

    importer = None
    if importer_seed is None:
        integer_tick_run(s, T_CURRENT, checkpoints, at_checkpoint, after_step)
    else:
        importer = RoughImporter(s, importer_seed, T_CURRENT, long=3e-3)
        rough_run(importer, checkpoints, at_checkpoint, after_step)
    assert_quiet(s)
    s.close()
    return np.array(rows), np.array(charge), np.array(slack), importer


@pytest.mark.parametrize("mode", [1, 2])
@pytest.mark.parametrize("seed", SEEDS)
def test_drive_rough_steps_match_the_integer_tick_run(mode, seed):
    """Checkpoints every 5 ms (a whole number of position periods) over 0.2 s (4000 ticks).

    Outputs: within 1e-13 (A, V). The ticks fire at the same absolute times in both runs and the
    electrical state is the exact solution between events in both, so the runs differ only by
    rounding: cutting one exact exponential step into pieces (an ulp of i per cut) carried through
    the stable current loop; measured below 1e-14. A tick run one step early or late, or a part of
    a period lost, would move u by the current loop's correction, 1e-4 V and more.

    Charge per stretch: within 1e-14 relative plus the slack of drive_trace. tau is the exact mean
    over the time a step covers; a step's end within the tick window is moved to the tick, and the
    importer, weighing tau by its own h, is off by |tau| times that distance."""
    checkpoints = [5e-3 * (k + 1) for k in range(40)]
    ref_out, ref_charge, ref_slack, _ = drive_trace(mode, None, checkpoints)
    out, charge, slack, importer = drive_trace(mode, seed, checkpoints)
    assert_every_kind_was_taken(importer)
    assert 0.5 < np.abs(ref_out[:, 0]).max() < 5.0 and np.abs(ref_out[:, 2]).max() < 10.0  # off the limits
    assert np.abs(out - ref_out).max() <= 1e-13
    assert np.all(np.abs(charge - ref_charge) <= 1e-14 * np.abs(ref_charge) + slack + ref_slack)


@pytest.mark.parametrize("step_ticks, stop", [(1, 0.3), (1, 1.0), (4, 1.0), (20, 1.0), (4, 0.7)])
def test_drive_whole_tick_steps_with_time_in_doubles_equal_the_integer_run_bit_for_bit(step_ticks, stop):
    """The summing importer: h a whole number of ticks, t += h, up to a stop time it misses by
    the drift of the sum (7.7e-14 s after 1 s of 0.2 ms steps), closing with the sliver left.
    Every output after every step equals the integer-tick run's bit for bit; after the sliver, the
    state equals the integer run's at the stop time (tau is the mean over the sliver itself, the
    current then)."""
    H = step_ticks * T_CURRENT
    inputs = dict(q_ref=0.02, dq_ref=0.01, tau_ff=0.3, q_meas=0.001, dq_meas=0.002)
    ref, rough = open_fmu("Motor8526Drive", {"mode": 2}), open_fmu("Motor8526Drive", {"mode": 2})
    ref.set(**inputs)
    rough.set(**inputs)
    outputs = ("tau",) + DRIVE_OUTPUTS
    t, n, slivers = 0.0, round(stop / H), []
    for k in range(n):
        ref.fmu.doStep(k * H, H)
        h = min(H, stop - t)
        rough.fmu.doStep(t, h)
        t += h
        assert rough.get(*outputs) == ref.get(*outputs), f"step {k} at t = {t!r}"
    while t < stop:
        slivers.append(stop - t)
        rough.fmu.doStep(t, stop - t)
        t += slivers[-1]
    assert rough.get(*DRIVE_OUTPUTS) == ref.get(*DRIVE_OUTPUTS)
    assert all(h < 1e-12 for h in slivers)
    if (step_ticks, stop) == (4, 1.0):
        assert slivers == [7.7493567118835927e-14]  # the sliver of the example above
    assert_quiet(ref, rough)
    ref.close()
    rough.close()


# ---------------------------------------------------------------------------- mechanical FMUs


def mechanical_trace(name, states, h_int, importer_seed, checkpoints, inputs_at, **parameters):
    s = open_fmu(name, h_int=h_int, **parameters)
    rows = []
    s.set(**inputs_at(0))

    def at_checkpoint(j):
        rows.append(s.get(*states))
        s.set(**inputs_at(j + 1))

    importer = None
    if importer_seed is None:
        integer_tick_run(s, h_int, checkpoints, at_checkpoint)
    else:
        importer = RoughImporter(s, importer_seed, h_int, long=2e-2)
        rough_run(importer, checkpoints, at_checkpoint)
    assert_quiet(s)
    s.close()
    return np.array(rows), importer


def rk4_bound(name, states, h_int, checkpoints, inputs_at, **parameters) -> float:
    """Twice the global error of the integer-tick run, measured against h_int/8.

    Any step sequence with sub-steps of at most h_int has local errors summing to at most what
    the integer run's do (sum of s^5 <= h_int^4 * sum of s), so each run is within E of the exact
    solution, and the two within 2E; 1e-13 on top for rounding."""
    coarse, _ = mechanical_trace(name, states, h_int, None, checkpoints, inputs_at, **parameters)
    fine, _ = mechanical_trace(name, states, h_int / 8, None, checkpoints, inputs_at, **parameters)
    return 2.0 * np.abs(coarse - fine).max() + 1e-13


ARM_STATES = ("q_1", "q_2", "q_3", "dq_1", "dq_2", "dq_3")
ARM_START = dict(q0_1=0.3, q0_2=0.8, q0_3=-0.6, dq0_1=1.0, dq0_2=-0.5, dq0_3=2.0)


def arm_inputs(j: int) -> dict[str, float]:
    return dict(tau_1=0.5 * math.sin(0.3 * j), tau_2=3.0 + math.cos(0.2 * j), tau_3=-0.4)


PENDULUM_STATES = ("q", "dq")


def pendulum_inputs(j: int) -> dict[str, float]:
    return dict(tau=0.8 * math.sin(0.4 * j))


MECHANICAL = {
    "MRobotArm": (ARM_STATES, arm_inputs, ARM_START),
    "Pendulum": (PENDULUM_STATES, pendulum_inputs, dict(q0=2.5, dq0=0.5)),
}


@pytest.mark.parametrize("name", list(MECHANICAL))
@pytest.mark.parametrize("seed", SEEDS)
def test_mechanical_rough_steps_match_the_integer_tick_run_within_the_rk4_error(name, seed):
    """Checkpoints every 10 ms over 0.4 s at h_int = 1e-4 s; the bound is rk4_bound (measured
    here, about 1e-12 rad for these motions)."""
    states, inputs_at, start = MECHANICAL[name]
    checkpoints = [1e-2 * (k + 1) for k in range(40)]
    bound = rk4_bound(name, states, 1e-4, checkpoints, inputs_at, **start)
    ref, _ = mechanical_trace(name, states, 1e-4, None, checkpoints, inputs_at, **start)
    out, importer = mechanical_trace(name, states, 1e-4, seed, checkpoints, inputs_at, **start)
    assert_every_kind_was_taken(importer)
    assert bound < 1e-9  # the bound itself is tight: RK4 at 0.1 ms on a smooth motion
    assert np.abs(out - ref).max() <= bound


@pytest.mark.parametrize("name", list(MECHANICAL))
def test_mechanical_whole_steps_with_time_in_doubles_equal_the_integer_run_bit_for_bit(name):
    """h = h_int with t += h: the sub-steps are the same, and the FMU never reads t."""
    states, inputs_at, start = MECHANICAL[name]
    ref, rough = open_fmu(name, **start), open_fmu(name, **start)
    h = ref.get("h_int")[0]
    t = 0.0
    for k in range(3000):
        for s in (ref, rough):
            s.set(**inputs_at(k // 100))
        ref.fmu.doStep(k * h, h)
        rough.fmu.doStep(t, h)
        t += h
    assert rough.get(*states) == ref.get(*states)
    assert t != 3000 * h  # the times did drift apart
    ref.close()
    rough.close()


# ------------------------------------------------------------------------- signals and counters

SUPERVISOR_OUTPUTS = tuple(f"{v}_{i}" for v in ("q_ref", "dq_ref", "ddq_ref", "p_ref", "tau_ff") for i in (1, 2, 3))


def supervisor_trace(importer_seed, checkpoints):
    s = open_fmu("MRobotSupervisor")
    rows = []

    def at_checkpoint(j):
        rows.append(s.get(*SUPERVISOR_OUTPUTS))

    if importer_seed is None:
        integer_tick_run(s, 1e-3, checkpoints, at_checkpoint)
        importer = None
    else:
        importer = RoughImporter(s, importer_seed, 1e-3, long=4e-2)
        rough_run(importer, checkpoints, at_checkpoint)
    assert_quiet(s)
    s.close()
    return np.array(rows), importer


@pytest.mark.parametrize("seed", SEEDS)
def test_supervisor_rough_steps_give_the_plan_at_the_checkpoints(seed):
    """The whole motion (12 s), checkpoints every 50 ms. The reference is a function of time; only
    the IK warm start depends on the steps, and it moves the solution by less than the IK
    tolerance (residual 1e-10 m): q_ref by at most ik_tol / sigma_min ~ 3e-9 rad. The rates and
    accelerations come from the Jacobian at q_ref and the feedforward from inverse dynamics, each
    Lipschitz in q_ref with constants of order 10 .. 100 for this arm: 1e-6 in their units covers
    them with margin and is still a thousandth of a degree per second."""
    checkpoints = [5e-2 * (k + 1) for k in range(240)]
    ref, _ = supervisor_trace(None, checkpoints)
    out, importer = supervisor_trace(seed, checkpoints)
    assert_every_kind_was_taken(importer)
    diff = np.abs(out - ref)
    assert diff[:, :3].max() <= 1e-8  # q_ref [rad]
    assert diff.max() <= 1e-6


def test_signal_source_is_the_same_function_of_time_whatever_the_steps():
    """TestSignal evaluates its signal at the FMU's time t + h. At every checkpoint the rough run
    equals bit for bit one step from 0 straight to the checkpoint (0 + c is c exactly)."""
    checkpoints = [1e-2 * (k + 1) for k in range(150)]
    parameters = dict(t_start=0.2, duration=0.9, amplitude=0.7)
    s = open_fmu("TestSignal", {"kind": 1}, **parameters)
    rows = []
    importer = RoughImporter(s, 1, 1e-3, long=5e-3)
    rough_run(importer, checkpoints, lambda j: rows.append(s.get("y", "dy", "ddy")))
    assert_every_kind_was_taken(importer)
    assert_quiet(s)
    exact = []
    for c in checkpoints:
        s.fmu.reset()
        s.fmu.setInteger([s.vr["kind"]], [1])
        s.set(**parameters)
        s.initialize()
        s.fmu.doStep(0.0, c)
        exact.append(s.get("y", "dy", "ddy"))
    s.close()
    assert np.array_equal(np.array(rows), np.array(exact))
    assert np.ptp(np.array(exact)[:, 0]) > 0.5  # the signal did move


def test_counter_integrates_exactly_whatever_the_steps():
    """TestCounter: x += gain*u*h. Against the integer run: each step rounds x once (half an ulp
    of x) and the importer's h differ from the grid's by rounding of t; with n steps the sums
    differ by at most n ulp of the largest |x|."""
    checkpoints = [1e-2 * (k + 1) for k in range(50)]

    def u_at(j):
        return 1.0 + 0.5 * math.sin(j)

    traces, counts = [], []
    for seed in (None, 2):
        s = open_fmu("TestCounter", gain=1.7, x0=0.1)
        s.set(u=u_at(0))
        rows = []

        def at_checkpoint(j, rows=rows, s=s):
            rows.append(s.get("x", "t_end"))
            s.set(u=u_at(j + 1))

        if seed is None:
            integer_tick_run(s, 1e-3, checkpoints, at_checkpoint)
            counts.append(len(checkpoints) * 10)
        else:
            importer = RoughImporter(s, seed, 1e-3, long=5e-3)
            rough_run(importer, checkpoints, at_checkpoint)
            assert_every_kind_was_taken(importer)
            counts.append(importer.steps)
            assert s.fmu.getInteger([s.vr["n_steps"]])[0] == importer.steps
        assert_quiet(s)
        s.close()
        traces.append(np.array(rows))
    x_ref, x = traces[0][:, 0], traces[1][:, 0]
    assert np.array_equal(traces[1][:, 1], checkpoints)  # t_end: the checkpoint exactly
    assert np.abs(x - x_ref).max() <= max(counts) * math.ulp(np.abs(x_ref).max())
