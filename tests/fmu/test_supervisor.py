"""MRobotSupervisor FMU: the default motion (home -> "M" -> home) checked against independent references.

References: the seed's forward kinematics typed in with numpy (and its Jacobian by central
differences of it), finite differences of the FMU's own sampled outputs, and Pinocchio's recursive
Newton-Euler built from the same parameters (tests/helpers/pinocchio_arm.py). Nothing here reuses the C
code under test.
"""

from __future__ import annotations

import numpy as np
import pytest
from fmpy import simulate_fmu
from fmpy.validation import validate_fmu

from analysis.mrobot_lib import default_parameters
from helpers import fmu_path
from helpers.pinocchio_arm import PinocchioArm
from helpers.supervisor import (
    ARM,
    IK_TOL,
    TRAJ,
    H,
    away_from_breakpoints,
    central,
    fk,
    jacobian,
    jdot_dq,
    letter_corners,
    simulate,
)


@pytest.fixture(scope="module")
def run():
    return simulate()


# ------------------------------------------------------------------------------------------- basics
def test_fmu_validates():
    assert validate_fmu(str(fmu_path("MRobotSupervisor"))) == []


def test_runs_the_whole_motion_in_order(run):
    phase = run["phase"]
    assert phase[0] == 0 and phase[-1] == 3
    assert np.all(np.diff(phase) >= 0), "phases go approach -> draw -> return -> done, never back"
    assert set(phase) == {0, 1, 2, 3}
    np.testing.assert_array_equal(run["done"] == 1, phase == 3)
    # phase boundaries where trajectory.toml puts them (strokes of 15/8 L / draw_speed)
    strokes = np.linalg.norm(np.diff(letter_corners(), axis=0), axis=1)
    t_draw = TRAJ["T_approach"]
    t_ret = t_draw + 2 * TRAJ["dwell"] + 1.875 * strokes.sum() / TRAJ["draw_speed"]
    t_done = t_ret + TRAJ["T_return"]
    t = run["t"]
    for value, start in [(1, t_draw), (2, t_ret), (3, t_done)]:
        assert abs(t[np.argmax(phase == value)] - start) <= H + 1e-9
    assert 8.0 <= t_done <= 12.0, f"total default motion {t_done:.2f} s"
    # starts and ends at rest in the home pose
    q_home = np.array(ARM["q_home"])
    for k in (0, -1):
        np.testing.assert_allclose(run["q_ref"][k], q_home, atol=1e-12)
        np.testing.assert_allclose(run["dq_ref"][k], 0, atol=1e-12)
        np.testing.assert_allclose(run["ddq_ref"][k], 0, atol=1e-12)


def test_ik_is_healthy_on_the_default_path(run):
    assert np.all(run["status"] == 0)
    draw = run["phase"] == 1
    assert run["ik_residual"][draw].max() < IK_TOL
    assert run["ik_iterations"].max() <= 3, "the warm start is within one communication step of the solution"
    assert np.all(run["ik_residual"][~draw] == 0) and np.all(run["ik_iterations"][~draw] == 0)


# ----------------------------------------------------------------------------------- kinematics
def test_fk_of_q_ref_is_p_ref(run):
    err = np.linalg.norm(fk(run["q_ref"]) - run["p_ref"], axis=1)
    assert err.max() < IK_TOL + 1e-14, f"max |FK(q_ref) - p_ref| = {err.max():.3g} m"


def test_dq_ref_is_the_rate_of_q_ref_and_maps_to_v_ref(run):
    t, q, dq = run["t"], run["q_ref"], run["dq_ref"]
    # central difference error h^2/6 |q'''| <= 1.7e-7 * ~25 rad/s3; a one-step delay would be ~3e-3
    assert np.abs(central(q, t) - dq[1:-1]).max() < 1e-5
    # h^2/6 |jerk|: the end point's jerk peaks at ~7 m/s3 at the ends of the joint-space phases
    v_fd = central(run["p_ref"], t)
    assert np.abs(v_fd - run["v_ref"][1:-1]).max() < 3e-6
    Jdq = np.einsum("nij,nj->ni", jacobian(q), dq)
    assert np.abs(Jdq - run["v_ref"]).max() < 1e-9
    assert np.abs(Jdq[1:-1] - v_fd).max() < 3e-6


def test_ddq_ref_is_the_rate_of_dq_ref_and_maps_to_a_ref(run):
    t, q, dq, ddq = run["t"], run["q_ref"], run["dq_ref"], run["ddq_ref"]
    # Where the jerk jumps (phase changes, corners) a central difference is off by ~h/4 * jump
    # (5e-3 rad/s2 at the approach's ends): compare away from those points, where the error is
    # h^2/6 |d4q/dt4| <= 1.7e-7 * 90 rad/s4. A one-step delay would show as h * jerk ~ 2e-2.
    inner = away_from_breakpoints(t[1:-1])
    assert inner.sum() > 0.95 * len(inner)
    assert np.abs(central(dq, t) - ddq[1:-1])[inner].max() < 1e-4
    a_fd = central(run["v_ref"], t)
    assert np.abs(a_fd - run["a_ref"][1:-1])[inner].max() < 1e-5
    a_model = np.einsum("nij,nj->ni", jacobian(q), ddq) + jdot_dq(q, dq)
    assert np.abs(a_model - run["a_ref"]).max() < 1e-6


def test_tau_ff_is_the_inverse_dynamics_of_the_reference(run):
    arm = PinocchioArm(default_parameters())
    tau = np.array(
        [
            arm.inverse_dynamics(q, dq, ddq)
            for q, dq, ddq in zip(run["q_ref"][::5], run["dq_ref"][::5], run["ddq_ref"][::5])
        ]
    )
    err = np.abs(tau - run["tau_ff"][::5]).max()
    assert err < 1e-9, f"max |tau_ff - rnea| = {err:.3g} N.m"
    assert np.abs(run["tau_ff"]).max() > 1.0, "gravity alone holds the arm with > 1 N.m"


def test_reference_is_smooth_at_every_join(run):
    """C2 timing: no jump of velocity or acceleration between samples beyond h * max jerk."""
    t = run["t"]
    # a step changes a rate by at most h * its derivative; the jerk (no output) is bounded by the
    # quintics' 60 |dq| / T^3 = 21.9 rad/s3 (approach) and ~7.5 m/s3 at the end point. A jump in
    # velocity or acceleration (e.g. a trapezoidal profile, ~3 rad/s2) would exceed these bounds.
    bounds = [
        ("dq_ref", 1.01 * H * np.abs(run["ddq_ref"]).max()),
        ("ddq_ref", 0.025),
        ("v_ref", 1.01 * H * np.abs(run["a_ref"]).max()),
        ("a_ref", 0.01),
    ]
    for name, bound in bounds:
        jump = np.abs(np.diff(run[name], axis=0)).max()
        assert jump < bound, f"{name} jumps by {jump:.3g} in one step of {H} s"
    # zero velocity at the letter's corners: the path stops at each (minimum-jerk strokes)
    for corner in letter_corners():
        k = np.argmin(np.linalg.norm(run["p_ref"] - corner, axis=1))
        assert np.linalg.norm(run["v_ref"][k]) < 1e-6, f"moving at the corner {corner} at t = {t[k]}"


def test_path_visits_the_corners_of_the_letter_along_straight_strokes(run):
    corners = letter_corners()
    draw = run["phase"] == 1
    p, t = run["p_ref"][draw], run["t"][draw]
    when = []
    for corner in corners:
        d = np.linalg.norm(p - corner, axis=1)
        assert d.min() < 1e-9, f"corner {corner} missed by {d.min():.3g} m"
        when.append(t[np.argmin(d)])
    assert np.all(np.diff(when) > 0), "the corners are visited in the letter's order"
    # every drawing sample lies on the stroke between its corners
    for k in range(4):
        seg = (t >= when[k]) & (t <= when[k + 1])
        a, b = corners[k], corners[k + 1]
        u = (b - a) / np.linalg.norm(b - a)
        off = (p[seg] - a) - np.outer((p[seg] - a) @ u, u)
        # the samples nearest a corner lie ~1e-11 m from it, on the neighbouring stroke
        assert np.linalg.norm(off, axis=1).max() < 1e-10


def test_the_letter_stays_away_from_singular_poses(run):
    draw = run["phase"] == 1
    det = np.abs(np.linalg.det(jacobian(run["q_ref"][draw])))
    # measured 0.0158 m^3 (the arm's best is 0.0276 m^3, the home pose 0.0067 m^3)
    assert det.min() > 0.012, f"min |det J| along the letter = {det.min():.4g} m^3"
    sigma = np.linalg.svd(jacobian(run["q_ref"][draw]), compute_uv=False)[:, -1]
    np.testing.assert_allclose(run["sigma_min"][draw], sigma, rtol=1e-6)
    assert sigma.min() > 0.15, f"min sigma_min(J) along the letter = {sigma.min():.4g} m/rad"


# ------------------------------------------------------------------------------------------ timing
def test_outputs_are_the_reference_at_the_communication_point(run):
    """Any step size gives the same reference at the same time: no step of delay, and the IK
    continuation keeps the branch however far apart the communication points are."""
    for step in (7e-3, 0.25):
        coarse = simulate(step=step)
        idx = np.rint(coarse["t"] / H).astype(int)
        keep = np.abs(coarse["t"] - idx * H) < 1e-9  # the fine run's sample at the same time
        keep &= idx < len(run["t"])
        assert keep.sum() > 5
        for name in ("q_ref", "dq_ref", "ddq_ref", "tau_ff", "p_ref"):
            diff = np.abs(coarse[name][keep] - run[name][idx[keep]]).max()
            assert diff < 1e-8, f"{name} differs by {diff:.3g} at step {step} s"


def test_start_time_other_than_zero_shifts_the_plan():
    res = simulate_fmu(
        fmu_path("MRobotSupervisor"), start_time=2.0, stop_time=4.0, step_size=H, output=["phase", "q_ref[2]"]
    )
    assert res["phase"][0] == 0
    t_draw = 2.0 + TRAJ["T_approach"]
    assert abs(res["time"][np.argmax(res["phase"] == 1)] - t_draw) <= H + 1e-9


def test_nominal_parameters_and_home_pose_are_the_fmus_own():
    """tau_ff follows the supervisor's own arm parameters (not a copy compiled in), and the motion
    starts and ends at its q_home."""
    changes = {"m2": 1.1, "rc3": 0.10, "Jr[2]": 0.02, "b[1]": 0.05, "g": 9.80}
    q_home = [0.1, 0.7, -0.4]
    run = simulate(stop=12.0, **changes, **{f"q_home[{k + 1}]": q for k, q in enumerate(q_home)})
    params = default_parameters()
    params.update(changes)
    arm = PinocchioArm(params)
    rows = range(0, len(run["t"]), 37)
    tau = np.array([arm.inverse_dynamics(run["q_ref"][k], run["dq_ref"][k], run["ddq_ref"][k]) for k in rows])
    assert np.abs(tau - run["tau_ff"][list(rows)]).max() < 1e-9
    np.testing.assert_allclose(run["q_ref"][[0, -1]], [q_home, q_home], atol=1e-12)
    assert np.all(run["status"] == 0)
