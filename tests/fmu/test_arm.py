"""MRobotArm FMU and the arm's C mechanics, checked against the seed and independent references.

References: the seed report's printed FK and Jacobian, a finite difference of FK, Pinocchio (an
independent rigid-body library) built from the same parameters, and scipy's solve_ivp integrating
Pinocchio's forward dynamics at rtol 1e-12.
"""

from __future__ import annotations

import numpy as np
import pytest
from fmpy import simulate_fmu
from fmpy.validation import validate_fmu
from numpy import cos, sin
from scipy.integrate import solve_ivp

from analysis.mrobot_lib import MRobotLib, default_parameters
from helpers import fmu_path
from helpers.fmu_harness import Slave
from helpers.pinocchio_arm import PinocchioArm

RNG = np.random.default_rng(20261212)
STATES = [(RNG.uniform(-np.pi, np.pi, 3), RNG.uniform(-4, 4, 3)) for _ in range(50)]


@pytest.fixture(scope="module")
def arm():
    return MRobotLib()


@pytest.fixture(scope="module")
def reference():
    return PinocchioArm(default_parameters())


def seed_fk(q, L1, L2, L3):
    """The seed report's printed forward kinematics, typed in from the report."""
    c1, c2, c3, s1, s2, s3 = cos(q[0]), cos(q[1]), cos(q[2]), sin(q[0]), sin(q[1]), sin(q[2])
    return np.array(
        [
            L2 * c1 * s2 - L3 * (c3 * s1 - c1 * s2 * s3),
            L3 * (c1 * c3 + s1 * s2 * s3) + L2 * s1 * s2,
            L1 + L2 * c2 + L3 * c2 * s3,
        ]
    )


def seed_jacobian(q, L2, L3):
    """The seed report's printed end-point Jacobian, typed in from the report."""
    c1, c2, c3, s1, s2, s3 = cos(q[0]), cos(q[1]), cos(q[2]), sin(q[0]), sin(q[1]), sin(q[2])
    return np.array(
        [
            [-L3 * (c1 * c3 + s1 * s2 * s3) - L2 * s1 * s2, c1 * c2 * (L2 + L3 * s3), L3 * (s1 * s3 + c1 * c3 * s2)],
            [L2 * c1 * s2 - L3 * (c3 * s1 - c1 * s2 * s3), c2 * s1 * (L2 + L3 * s3), L3 * c3 * s1 * s2 - L3 * c1 * s3],
            [0.0, -s2 * (L2 + L3 * s3), L3 * c2 * c3],
        ]
    )


# ------------------------------------------------------------------------------------ FMU basics
def test_fmu_validates():
    assert validate_fmu(str(fmu_path("MRobotArm"))) == []


def test_simulate_fmu_runs_and_reports_the_end_point():
    result = simulate_fmu(fmu_path("MRobotArm"), stop_time=0.5, output=["q[1]", "q[2]", "q[3]", "p[1]", "p[2]", "p[3]"])
    p = default_parameters()
    for row in result[::50]:
        q = [row["q[1]"], row["q[2]"], row["q[3]"]]
        assert np.allclose([row["p[1]"], row["p[2]"], row["p[3]"]], seed_fk(q, p["L1"], p["L2"], p["L3"]), atol=1e-14)
    assert result["q[2]"][-1] != result["q[2]"][0], "the arm must fall under gravity"


# ----------------------------------------------------------------------------------- kinematics
@pytest.mark.parametrize("q, _", STATES[:20])
def test_fk_is_the_seed_formula(arm, q, _):
    p = arm.values
    assert np.allclose(arm.fk(q), seed_fk(q, p["L1"], p["L2"], p["L3"]), rtol=0, atol=1e-15)


@pytest.mark.parametrize("q, _", STATES[:20])
def test_jacobian_is_the_seed_matrix_and_the_derivative_of_fk(arm, q, _):
    p = arm.values
    J = arm.jacobian(q)
    assert np.allclose(J, seed_jacobian(q, p["L2"], p["L3"]), rtol=0, atol=1e-15)
    h = 1e-6
    numeric = np.column_stack([(arm.fk(q + h * e) - arm.fk(q - h * e)) / (2 * h) for e in np.eye(3)])
    assert np.allclose(J, numeric, rtol=0, atol=1e-9)  # central difference: error ~ h^2 * |FK'''| ~ 1e-13


@pytest.mark.parametrize("q, dq", STATES[:20])
def test_jdot_dq_is_the_time_derivative_of_the_jacobian(arm, q, dq):
    h = 1e-6
    jdot = (arm.jacobian(q + h * dq) - arm.jacobian(q - h * dq)) / (2 * h)
    assert np.allclose(arm.jdot_dq(q, dq), jdot @ dq, rtol=0, atol=1e-8)


# ------------------------------------------------------------------------------------- dynamics
def relative_error(a, b):
    return np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300)


@pytest.mark.parametrize("q, dq", STATES)
def test_dynamics_terms_equal_pinocchio(arm, reference, q, dq):
    assert relative_error(arm.mass_matrix(q), reference.mass_matrix(q)) < 1e-9
    assert relative_error(arm.coriolis(q, dq), reference.coriolis(q, dq)) < 1e-9
    assert relative_error(arm.gravity(q), reference.gravity(q)) < 1e-9


@pytest.mark.parametrize("q, dq", STATES[:10])
def test_inverse_dynamics_inverts_forward_dynamics(arm, reference, q, dq):
    tau = RNG.uniform(-5, 5, 3)
    ddq = arm.forward_dynamics(q, dq, tau)
    assert np.allclose(arm.inverse_dynamics(q, dq, ddq), tau, rtol=0, atol=1e-12)
    assert relative_error(ddq, reference.forward_dynamics(q, dq, tau)) < 1e-9


def test_energy_is_the_lagrangian_of_the_equations(arm):
    """E_kin = 1/2 dq' M dq (M from the same derivation, rotor inertias included)."""
    for q, dq in STATES[:10]:
        E_kin, E_pot = arm.energy(q, dq)
        assert np.isclose(E_kin, 0.5 * dq @ arm.mass_matrix(q) @ dq, rtol=1e-12)
        p = arm.values
        assert E_pot == pytest.approx(
            p["g"]
            * (
                p["m1"] * p["rc1"]
                + p["m2"] * (p["L1"] + p["rc2"] * cos(q[1]))
                + p["m3"] * (seed_fk(q, p["L1"], p["L2"], 0)[2] + p["rc3"] * cos(q[1]) * sin(q[2]))
            ),
            rel=1e-12,
        )


# ----------------------------------------------------------------------------- FMU simulations
FREE_FALL = {"q0[1]": 0.3, "q0[2]": 1.0, "q0[3]": -0.8, "dq0[1]": 1.0, "b[1]": 0.0, "b[2]": 0.0, "b[3]": 0.0}


def test_free_fall_conserves_energy_at_the_default_h_int():
    """Zero torque, no friction, 10 s from a non-trivial pose: E_total constant."""
    result = simulate_fmu(
        fmu_path("MRobotArm"),
        stop_time=10.0,
        output_interval=1e-3,
        start_values=FREE_FALL,
        output=["E_total", "E_kin", "q[2]"],
    )
    E = result["E_total"]
    drift = np.max(np.abs(E - E[0])) / abs(E[0])
    assert drift < 1e-8, f"relative energy drift {drift:.3g}"
    assert np.ptp(result["E_kin"]) > 0.1 * abs(E[0]), "the arm must actually swing (energy exchanged)"


def test_trajectory_under_torque_matches_solve_ivp_on_pinocchio():
    """2 s under constant joint torques: the FMU (RK4, h_int) against solve_ivp (rtol 1e-12)."""
    p = default_parameters()
    tau = np.array([0.4, 1.5, -0.2])
    q0, dq0 = np.array([0.1, 0.5, -0.4]), np.array([0.2, -0.1, 0.3])
    start = {f"q0[{k + 1}]": q0[k] for k in range(3)} | {f"dq0[{k + 1}]": dq0[k] for k in range(3)}
    start |= {f"tau[{k + 1}]": tau[k] for k in range(3)}
    fmu = simulate_fmu(
        fmu_path("MRobotArm"), stop_time=2.0, output_interval=0.01, start_values=start, output=["q[1]", "q[2]", "q[3]"]
    )
    ref = PinocchioArm(p)
    sol = solve_ivp(
        lambda t, x: np.concatenate([x[3:], ref.forward_dynamics(x[:3], x[3:], tau)]),
        (0.0, 2.0),
        np.concatenate([q0, dq0]),
        method="DOP853",
        rtol=1e-12,
        atol=1e-12,
        t_eval=fmu["time"],
    )
    q_fmu = np.column_stack([fmu["q[1]"], fmu["q[2]"], fmu["q[3]"]])
    error = np.max(np.abs(q_fmu - sol.y[:3].T))
    assert error < 1e-6, f"max joint error {error:.3g} rad"
    assert np.max(np.abs(sol.y[:3, -1] - q0)) > 0.1, "the torque must move the arm"


# --------------------------------------------------------------------------------- bad input
@pytest.mark.parametrize(
    "name, value, phase, words",
    [
        ("tau[2]", float("nan"), "step", "tau[2]"),
        ("tau[1]", float("inf"), "step", "tau[1]"),
        ("L1", 0.0, "instantiated", "L1"),
        ("m2", -1.0, "instantiated", "m2"),
        ("h_int", float("nan"), "instantiated", "h_int"),
        ("g", -9.81, "instantiated", "g"),
    ],
)
def test_bad_value_is_refused_with_a_message_naming_it(name, value, phase, words):
    s = Slave(fmu_path("MRobotArm"))
    if phase == "step":
        s.initialize()
    assert s.status_of(s.fmu.setReal, [s.vr[name]], [value]) == "Error"
    assert any(words in line for line in s.errors()), s.log
    if phase == "instantiated":
        s.initialize()  # the refused value did not land, so the defaults still initialize
    assert s.get(name) == [float(s.var[name].start)]  # nothing lost: the previous value stays
    assert s.status_of(s.fmu.doStep, 0.0, 2e-4) == "OK"
    s.close()


def test_inertia_that_no_rigid_body_has_is_refused_at_initialization():
    s = Slave(fmu_path("MRobotArm"))
    s.set(I2xx=1.0, I2yy=0.1, I2zz=0.1)  # 1.0 > 0.1 + 0.1: violates the triangle inequality
    s.fmu.setupExperiment(startTime=0.0)
    s.fmu.enterInitializationMode()
    assert s.status_of(s.fmu.exitInitializationMode) == "Error"
    assert any("I2xx" in line and "rigid body" in line for line in s.errors()), s.log
    s.set(I2xx=0.15)  # corrected in initialization mode, the same instance goes on
    assert s.status_of(s.fmu.exitInitializationMode) == "OK"
    s.close()


# ------------------------------------------------------------------------- independent instances
def run_arm(slave: Slave, params: dict, steps=500):
    slave.set(**params)
    slave.initialize()
    for k in range(steps):
        slave.fmu.doStep(k * 2e-4, 2e-4)
    return slave.get("q[1]", "q[2]", "q[3]", "E_total")


def test_three_instances_in_one_process_equal_three_separate_runs():
    variants = [{"m3": 0.35}, {"m3": 1.0, "q0[2]": 0.2}, {"L2": 0.5, "g": 0.0, "dq0[1]": 2.0}]
    together = [Slave(fmu_path("MRobotArm"), f"arm{k}") for k in range(3)]
    for s, v in zip(together, variants):
        s.set(**v)
        s.initialize()
    for k in range(500):  # interleaved: any shared state between instances would show
        for s in together:
            s.fmu.doStep(k * 2e-4, 2e-4)
    joint = [s.get("q[1]", "q[2]", "q[3]", "E_total") for s in together]
    for s in together:
        s.close()
    for v, result in zip(variants, joint):
        alone = Slave(fmu_path("MRobotArm"), "alone")
        assert run_arm(alone, v) == result
        alone.close()
    assert len({tuple(r) for r in joint}) == 3
