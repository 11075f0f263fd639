"""Convergence of the co-simulation as the coupling step shrinks, with the observed order checked.

1. Two exact integrators in a loop (a harmonic oscillator, a = cos t exactly): the error against
   the exact solution has order 1 with zero-order hold and order 2 with linear extrapolation to
   the middle of the step, for Jacobi and Gauss-Seidel, single- and multi-rate. Quadratic
   extrapolation is order 2 there too, with a smaller error: at t = 0 a source has published
   once, so the first step holds its input whatever the order, and that one step's O(h^2) error
   stays in the solution. A smooth reference that starts at rest into an exact integrator has
   no such start, and there each extrapolation shows its own order: 1, 2, 3.
2. The arm with a joint spring in a feedback loop, and a drive with a pendulum: no exact solution,
   so each run is compared with one at the finest step. The error of a run at step h against the
   finest step h_f behaves like C (h^p - h_f^p) for an order-p method, so the order is read from
   two steps h and 2h through that relation, not from the raw ratio, which would be biased by the
   finest run's own error.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import brentq

from cosim.api import run_system
from cosim.model.system import load_system
from cosim.mrobot.scenarios import SCENARIOS
from helpers import fmu_path
from helpers import fmu_path as _fmu_path
from helpers.systems import connection, counter_instance, oscillator, write_system

STEPS = [8e-3, 4e-3, 2e-3, 1e-3]


def raw_orders(errors):
    e = np.asarray(errors)
    return np.log2(e[:-1] / e[1:])


def observed_order(e_coarse: float, e_fine: float, h: float, h_ref: float) -> float:
    """p such that (2h)^p - h_ref^p over h^p - h_ref^p equals the error ratio of steps 2h and h."""
    ratio = e_coarse / e_fine
    return brentq(lambda p: ((2 * h) ** p - h_ref**p) / (h**p - h_ref**p) - ratio, 0.05, 6.0)


@pytest.mark.parametrize("algorithm", ["jacobi", "gauss-seidel"])
@pytest.mark.parametrize("extrapolation,order", [("zoh", 1), ("linear", 2)])
@pytest.mark.parametrize("ratio", [(1, 1), (1, 2)], ids=["single-rate", "multi-rate"])
def test_oscillator_converges_to_the_exact_solution_at_the_expected_order(
    tmp_path, algorithm, extrapolation, order, ratio
):
    errors = []
    for h in STEPS:
        r = run_system(
            load_system(oscillator(tmp_path, h, algorithm=algorithm, extrapolation=extrapolation, ratio=ratio))
        )
        errors.append(np.max(np.abs(r["a.x"] - np.cos(r.time))))
    p = raw_orders(errors)
    # measured: 0.99..1.00 (zoh) and 1.997..2.000 (linear); the exact solution makes the ratio clean,
    # so +-0.05 would already flag a transfer at the wrong time (that shifts the order or the constant)
    assert np.all(np.abs(p - order) < 0.05), (errors, p)
    # and the constant: at 1 ms (2 ms for the slow side of the multi-rate loop, H) the measured
    # errors are 0.42..0.50 H (zoh) and 0.5..1.0 H^2 (linear, H in s); bounds 0.55 H and 4 H^2
    H = STEPS[-1] * max(ratio)
    assert errors[-1] < (0.55 * H if order == 1 else 4.0 * H**2), errors


@pytest.mark.parametrize("algorithm", ["jacobi", "gauss-seidel"])
@pytest.mark.parametrize("ratio", [(1, 1), (1, 2)], ids=["single-rate", "multi-rate"])
def test_quadratic_extrapolation_on_the_oscillator_is_second_order_with_a_smaller_error(tmp_path, algorithm, ratio):
    errors = {}
    for extrapolation in ("linear", "quadratic"):
        errors[extrapolation] = []
        for h in STEPS:
            path = oscillator(tmp_path, h, algorithm=algorithm, extrapolation=extrapolation, ratio=ratio)
            r = run_system(load_system(path))
            errors[extrapolation].append(np.max(np.abs(r["a.x"] - np.cos(r.time))))
    p = raw_orders(errors["quadratic"])
    # measured: 2.000 at every step (the held first step: 0.5 h^2 in a at 1 ms, single-rate)
    assert np.all(np.abs(p - 2.0) < 0.05), (errors, p)
    # measured: quadratic/linear 0.52 .. 0.98 at 1 ms: never worse than linear
    assert errors["quadratic"][-1] < errors["linear"][-1], errors


def _ramp_into_integrator(tmp_path, h: float, extrapolation: str):
    """A quintic swing (TestSignal, at rest until 0.1 s, 1 rad over 1 s) into x' = u (TestCounter)."""
    body = (
        f'\n[[instance]]\nname = "ref"\nfmu = "{_fmu_path("TestSignal")}"\nstep = {h!r}\n'
        "parameters = { kind = 1, amplitude = 1.0, offset = 0.0, t_start = 0.1, duration = 1.0 }\n"
        + counter_instance("x", h, gain=1.0)
        + connection("ref.y", "x.u", units="ignore")  # rad into 1
    )
    path = write_system(
        tmp_path,
        body,
        stop_time=1.3,
        base_tick=h,
        interval=h * round(0.01 / h),
        record=["x.x"],
        extrapolation=extrapolation,
        name=f"ramp_{extrapolation}_{h:g}",
    )
    return run_system(load_system(path))


def _ramp_integral(t: np.ndarray) -> np.ndarray:
    """The exact integral of the quintic swing 10 s^3 - 15 s^4 + 6 s^5, s = (t - 0.1) / 1 s."""
    s = np.clip(t - 0.1, 0.0, 1.0)
    return 2.5 * s**4 - 3.0 * s**5 + s**6 + np.maximum(t - 1.1, 0.0)


@pytest.mark.parametrize("extrapolation,order", [("zoh", 1), ("linear", 2), ("quadratic", 3)])
def test_each_extrapolation_has_its_order_when_the_start_is_at_rest(tmp_path, extrapolation, order):
    steps = [1e-2, 5e-3, 2.5e-3, 1.25e-3]
    errors = []
    for h in steps:
        r = _ramp_into_integrator(tmp_path, h, extrapolation)
        errors.append(np.max(np.abs(r["x.x"] - _ramp_integral(r.time))))
    p = raw_orders(errors)
    # measured: zoh 1.000, linear 2.000, quadratic 3.000 (errors at 1.25 ms: 6.3e-4, 1.2e-6, 4.2e-9)
    assert np.all(np.abs(p - order) < 0.15), (errors, p)


HF = 1e-3 / 64  # finest coupling step of the arm loop [s]


def _arm_with_springs(tmp_path, h: float, algorithm: str):
    """The arm with a torsion spring tau = -50 N.m/rad * q on every joint, through three TestCounter
    instances (y = gain * u): a stiff mechanical feedback loop swinging at about 50 rad/s."""
    body = (
        f'\n[[instance]]\nname = "arm"\nfmu = "{fmu_path("MRobotArm")}"\nstep = {h!r}\n'
        "parameters = { q0 = [0.0, 0.3, -0.2], dq0 = [1.0, 0.0, 0.5] }\n"
    )
    for k in (1, 2, 3):
        body += (
            counter_instance(f"spring{k}", h, gain=-50.0)
            + connection(f"arm.q[{k}]", f"spring{k}.u", units="ignore")  # rad into 1
            + connection(f"spring{k}.y", f"arm.tau[{k}]", units="ignore")  # a rate (1/s) as a torque (N.m)
        )
    path = write_system(
        tmp_path,
        body,
        stop_time=0.5,
        base_tick=HF,
        interval=2e-3,
        record=["arm.q"],
        algorithm=algorithm,
        name=f"arm_springs_{algorithm}_{h:g}",
    )
    r = run_system(load_system(path))
    return np.column_stack([r[f"arm.q[{k}]"] for k in (1, 2, 3)])


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_arm_spring_loop_converges_to_the_finest_step_at_first_order(tmp_path, algorithm):
    steps = [2e-3, 1e-3, 0.5e-3, 0.25e-3]
    finest = _arm_with_springs(tmp_path, HF, algorithm)
    errors = [np.max(np.abs(_arm_with_springs(tmp_path, h, algorithm) - finest)) for h in steps]
    assert all(a > b for a, b in zip(errors, errors[1:])), errors
    # measured order at the two finest steps: 1.04 (Gauss-Seidel), 1.13 (Jacobi, still approaching
    # its asymptote from above); zero-order hold is a first-order coupling, so 0.85 .. 1.3
    p = observed_order(errors[-2], errors[-1], steps[-1], HF)
    assert 0.85 < p < 1.3, (errors, p)


def test_drive_pendulum_loop_converges_to_the_finest_step(tmp_path):
    """The pendulum scenario with every coupling step set to h (the drive accepts multiples of its
    50 us current-loop period); compared with the run at 50 us."""

    def pendulum_q(h):
        s = load_system(
            SCENARIOS["pendulum"].path,
            {"base_tick": 5e-5, "steps": {"*": h}, "stop_time": 1.6, "record_interval": 1.6e-3},
        )
        return run_system(s)["pendulum.q"]

    finest = pendulum_q(5e-5)
    steps = [8e-4, 4e-4, 2e-4, 1e-4]
    errors = [np.max(np.abs(pendulum_q(h) - finest)) for h in steps]
    assert all(a > b for a, b in zip(errors, errors[1:])), errors
    # Steps up to the drive's 200 us velocity-loop period are in the asymptotic range: every loop
    # tick is then a communication point, so the loops sample the encoder exactly and only the
    # back-EMF sees it held within a step: measured order 2.5 at 2e-4 / 1e-4, errors 1.9e-9 and
    # 3.4e-10 rad. Beyond that period the velocity loop runs on an encoder held over several of its
    # ticks, a first-order effect: 4.3e-8 rad at 4e-4 s, 22 times the error at 2e-4 s (with the
    # drive's references carried forward to its ticks and its voltage feedforward, the loops correct
    # far less than when they held the references, which made it 2.3e-4 rad): the coarser steps are
    # only required to be worse, by at least ten times.
    assert errors[-1] < 1e-8 and errors[1] > 10 * errors[2], errors
