"""MRobotSupervisor FMU: waypoint CSV paths, refused input, unreachable targets, FMU states."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from fmpy.fmi1 import FMICallException

from analysis.mrobot_lib import default_parameters
from cosim.mrobot.scenarios import JOINT_ERROR_TARGET, PATH_ERROR_TARGET, evaluate
from helpers import ROOT, fmu_path
from helpers.fmu_harness import STATUS, Slave
from helpers.pinocchio_arm import PinocchioArm
from helpers.supervisor import ARM, OUTPUTS, TRAJ, H, central, fk, jacobian, jdot_dq, letter_corners, simulate

PATHS = ROOT / "cosim" / "mrobot" / "paths"
SHOULDER = np.array([0.0, 0.0, ARM["L1"]])
REACH = ARM["L2"] + ARM["L3"]


def csv_rows(path) -> np.ndarray:
    """The waypoints of an example file (comments and the header skipped)."""
    lines = [ln for ln in path.read_text().splitlines() if ln.strip() and not ln.startswith(("#", "t,"))]
    return np.array([[float(x) for x in ln.split(",")] for ln in lines])


def open_supervisor(
    path_file: str = "", strict: bool = True, integers: dict | None = None, **reals
) -> tuple[Slave, str]:
    """A Slave with the path file and policy set, after initialization; returns its init status."""
    s = Slave(fmu_path("MRobotSupervisor"))
    s.fmu.setString([s.vr["path_file"]], [path_file])
    s.fmu.setBoolean([s.vr["stop_on_ik_failure"]], [strict])
    for name, value in (integers or {}).items():
        s.fmu.setInteger([s.vr[name]], [value])
    s.set(**reals)
    s.fmu.setupExperiment(startTime=0.0)
    s.fmu.enterInitializationMode()
    return s, s.status_of(s.fmu.exitInitializationMode)


def do_step(s: Slave, t: float, h: float) -> str:
    """fmi2DoStep's own status (fmpy's doStep drops an fmi2Warning)."""
    try:
        return STATUS[s.fmu.fmi2DoStep(s.fmu.component, t, h, 1)]
    except FMICallException as exc:
        return STATUS[exc.status]


def step_through(s: Slave, stop: float, step: float = H) -> dict[str, np.ndarray]:
    """doStep to `stop`, recording p_ref, q_ref, ik_residual, status and each step's FMI status."""
    rows, statuses, ints = [], [], []
    n = int(round(stop / step))
    vr_real = [s.vr[f"{v}[{k}]"] for v in ("p_ref", "q_ref") for k in (1, 2, 3)] + [s.vr["ik_residual"]]
    vr_int = [s.vr["status"], s.vr["phase"]]
    for k in range(n):
        statuses.append(do_step(s, k * step, step))
        rows.append(s.fmu.getReal(vr_real))
        ints.append(s.fmu.getInteger(vr_int))
    rows, ints = np.array(rows), np.array(ints)
    return {
        "t": (np.arange(n) + 1) * step,
        "p_ref": rows[:, :3],
        "q_ref": rows[:, 3:6],
        "ik_residual": rows[:, 6],
        "status": ints[:, 0],
        "phase": ints[:, 1],
        "fmi": np.array(statuses),
    }


# ---------------------------------------------------------------------------------- waypoint files
def test_m_csv_reproduces_the_built_in_letter():
    builtin = simulate()
    from_file = simulate(path_file=str(PATHS / "M.csv"))
    for name in ("q_ref", "dq_ref", "ddq_ref", "tau_ff", "p_ref", "phase"):
        np.testing.assert_allclose(from_file[name], builtin[name], atol=1e-12, err_msg=name)
    np.testing.assert_allclose(csv_rows(PATHS / "M.csv")[:, 1:], letter_corners(), atol=1e-15)


def test_a_waypoint_file_drives_another_path():
    rows = csv_rows(PATHS / "Z.csv")
    run = simulate(path_file=str(PATHS / "Z.csv"))
    assert np.all(run["status"] == 0) and run["phase"][-1] == 3
    # the waypoints' own times, after the approach and the dwell
    t_path = TRAJ["T_approach"] + TRAJ["dwell"]
    for t, *corner in rows:
        k = int(round((t_path + t) / H))  # at most H/2 from the waypoint's time, where it rests
        np.testing.assert_allclose(run["p_ref"][k], corner, atol=1e-9)
    t_done = t_path + rows[-1, 0] + TRAJ["dwell"] + TRAJ["T_return"]
    assert abs(run["t"][np.argmax(run["phase"] == 3)] - t_done) <= H + 1e-9
    assert np.linalg.norm(fk(run["q_ref"]) - run["p_ref"], axis=1).max() < 1e-10


def test_comments_blank_lines_header_crlf_and_512_waypoints_are_accepted(tmp_path):
    t = np.arange(512) * 0.01
    y = 0.02 * np.sin(2 * np.pi * t / t[-1])
    lines = ["# a comment", "", " T , X , Y , Z "] + [f"{a:.17g}, 0.325, {b:.17g}, 0.30" for a, b in zip(t, y)]
    f = tmp_path / "wave.csv"
    f.write_bytes(("\r\n".join(lines) + "\r\n").encode())
    s, status = open_supervisor(str(f))
    try:
        assert status == "OK", s.log
        assert any("512 waypoints" in text for _, _, text in s.log)
    finally:
        s.close()


def test_a_single_waypoint_is_a_visit_and_back(tmp_path):
    f = tmp_path / "point.csv"
    f.write_text("0, 0.30, 0.10, 0.35\n")
    s, status = open_supervisor(str(f))
    try:
        assert status == "OK"
        run = step_through(s, 5.0)
        drawing = run["p_ref"][run["phase"] == 1]
        assert len(drawing) > 400
        np.testing.assert_allclose(drawing, np.broadcast_to([0.30, 0.10, 0.35], drawing.shape), atol=1e-10)
        t_done = TRAJ["T_approach"] + 2 * TRAJ["dwell"] + TRAJ["T_return"]
        assert abs(run["t"][np.argmax(run["phase"] == 3)] - t_done) <= H + 1e-9
    finally:
        s.close()


MALFORMED = [
    ("0, 0.325, 0.05, 0.24\n1.0, 0.325, abc, 0.30\n", 2, "'abc'"),
    ("0, 0.325, 0.05, 0.24\n1.0, 0.325, 0.0, 0.30\n1.0, 0.325, -0.05, 0.24\n", 3, "does not increase"),
    ("0, 0.325, 0.05, 0.24\n2.0, 0.325, 0.0, 0.30\n1.5, 0.325, -0.05, 0.24\n", 3, "1.5 s does not increase"),
    ("# header comment\n0.5, 0.325, 0.05, 0.24\n", 2, "must be 0"),
    ("0, 0.325, 0.05\n", 1, "found 3 of the 4 values"),
    ("0, 0.325, 0.05, 0.24, 1\n", 1, "more than 4 values"),
    ("0, nan, 0.05, 0.24\n", 1, "'nan'"),
    ("0, 0.325, 0.05, 0.24\n1, 0.325, 0.0, 1e999\n", 2, "'1e999'"),
    ("t,x,y,z\n0, 0.325, 0.05, 0.24\nt,x,y,z\n", 3, "'t'"),
]


@pytest.mark.parametrize("content, line, what", MALFORMED)
def test_malformed_waypoint_file_is_an_error_naming_file_line_and_value(tmp_path, content, line, what):
    f = tmp_path / "bad path.csv"
    f.write_text(content)
    s, status = open_supervisor(str(f))
    try:
        assert status == "Error"
        message = " ".join(s.errors())
        assert f"'{f}', line {line}:" in message and what in message, message
    finally:
        s.close()


def test_more_than_512_waypoints_is_refused_at_the_513th(tmp_path):
    f = tmp_path / "long.csv"
    f.write_text("# too long\n" + "".join(f"{k * 0.01:.2f}, 0.325, 0.0, 0.30\n" for k in range(513)))
    s, status = open_supervisor(str(f))
    try:
        assert status == "Error"
        assert f"'{f}', line 514: more than 512 waypoints" in " ".join(s.errors())
    finally:
        s.close()


@pytest.mark.parametrize("content, what", [(None, "cannot be opened"), ("# nothing\n\nt,x,y,z\n", "no waypoints")])
def test_missing_or_empty_file_is_an_error(tmp_path, content, what):
    f = tmp_path / "empty.csv"
    if content is not None:
        f.write_text(content)
    s, status = open_supervisor(str(f))
    try:
        assert status == "Error" and what in " ".join(s.errors()) and str(f) in " ".join(s.errors())
    finally:
        s.close()


def test_changing_the_path_in_initialization_mode_replans():
    s = Slave(fmu_path("MRobotSupervisor"))
    try:
        s.fmu.setupExperiment(startTime=0.0)
        s.fmu.enterInitializationMode()
        assert s.get("q_ref_2") == [ARM["q_home"][1]]  # outputs computed with the built-in M
        s.fmu.setString([s.vr["path_file"]], [str(PATHS / "Z.csv")])
        s.fmu.exitInitializationMode()
        run = step_through(s, TRAJ["T_approach"] + 0.01)
        np.testing.assert_allclose(run["p_ref"][-1], csv_rows(PATHS / "Z.csv")[0, 1:], atol=1e-9)
    finally:
        s.close()


def test_letter_parameters_move_and_scale_the_letter():
    centre, height, width = [0.30, 0.05, 0.32], 0.08, 0.06
    run = simulate(
        **{
            "letter_centre[1]": centre[0],
            "letter_centre[2]": centre[1],
            "letter_centre[3]": centre[2],
            "letter_height": height,
            "letter_width": width,
            "letter_v[2]": 0.3,
        }
    )  # v is re-orthogonalized
    u, v = np.array(TRAJ["letter_u"]), np.array(TRAJ["letter_v"])
    for a, b in [(-0.5, -0.5), (-0.5, 0.5), (0, 0), (0.5, 0.5), (0.5, -0.5)]:
        corner = np.array(centre) + a * width * u + b * height * v
        assert np.linalg.norm(run["p_ref"] - corner, axis=1).min() < 1e-9
    assert np.all(run["status"] == 0)


# ---------------------------------------------------------------------------- unreachable targets
def far_path(tmp_path):
    f = tmp_path / "far.csv"
    f.write_text("0, 0.325, 0.05, 0.24\n1.0, 0.70, 0.0, 0.30\n2.0, 0.325, -0.05, 0.24\n")
    return f


def logged_target(text: str) -> tuple[float, np.ndarray]:
    m = re.search(
        r"t = ([\d.]+) s: IK target p_ref = \(([-\d.]+), ([-\d.]+), ([-\d.]+)\) m is outside the workspace", text
    )
    assert m, text
    return float(m[1]), np.array([float(m[k]) for k in (2, 3, 4)])


def test_unreachable_target_stops_the_run_with_time_and_position(tmp_path):
    s, status = open_supervisor(str(far_path(tmp_path)))
    try:
        assert status == "Error", "refused at initialization, before any motion"
        t, p = logged_target(" ".join(s.errors()))
        assert np.linalg.norm(p - SHOULDER) > REACH
        # the logged position is the path's point at the logged time (segment 1, min-jerk)
        t_seg = (t - TRAJ["T_approach"] - TRAJ["dwell"]) / 1.0
        sm = 10 * t_seg**3 - 15 * t_seg**4 + 6 * t_seg**5
        np.testing.assert_allclose(p, [0.325 + sm * 0.375, 0.05 - sm * 0.05, 0.24 + sm * 0.06], atol=2e-6)
    finally:
        s.close()


def test_unreachable_target_without_stop_is_reported_and_followed_as_closely_as_possible(tmp_path):
    s, status = open_supervisor(str(far_path(tmp_path)), strict=False)
    try:
        assert status == "OK"
        run = step_through(s, 6.0)
        outside = np.linalg.norm(run["p_ref"] - SHOULDER, axis=1) > REACH
        assert outside.sum() > 100
        np.testing.assert_array_equal((run["status"] & 1) == 1, outside)
        assert np.all(run["fmi"][(run["status"] & 3) != 0] == "Warning")
        assert np.all(run["fmi"][run["status"] == 0] == "OK")
        # the reference is the closest reachable point: the stretched arm, pointing at the target
        dist = np.linalg.norm(run["p_ref"][outside] - SHOULDER, axis=1)
        np.testing.assert_allclose(run["ik_residual"][outside], dist - REACH, atol=1e-4)
        reached = np.linalg.norm(fk(run["q_ref"][outside]) - SHOULDER, axis=1)
        assert np.abs(reached - REACH).max() < 1e-4
        # back on the path once it is reachable again, through to the end of the motion
        assert run["status"][-1] == 0 and run["phase"][-1] == 3
        warnings = [text for status_, _, text in s.log if status_ == "Warning"]
        t, p = logged_target(" ".join(warnings))
        assert np.linalg.norm(p - SHOULDER) > REACH
        assert any("near a singular pose" in w for w in warnings)
        assert len(warnings) < 10, "logged when the status changes, not at every step"
    finally:
        s.close()


def test_ik_that_does_not_converge_within_the_cap_is_reported():
    """A reachable path, but one Newton step cannot reach 1e-14 m from the home pose."""
    s, status = open_supervisor(integers={"ik_max_iter": 1}, ik_tol=1e-14)
    try:
        assert status == "Error"
        assert any("is not reached" in e and "after 1 iterations" in e for e in s.errors()), s.log
    finally:
        s.close()


# -------------------------------------------------------------------------------- refused parameters
@pytest.mark.parametrize(
    "name, value",
    [
        ("letter_height", float("nan")),
        ("letter_centre[1]", float("inf")),
        ("L2", float("nan")),
        ("ik_tol", -1e-9),
        ("draw_speed", 0.0),
    ],
)
def test_non_finite_or_non_physical_parameter_is_refused(name, value):
    s = Slave(fmu_path("MRobotSupervisor"))
    try:
        assert s.status_of(s.fmu.setReal, [s.vr[name]], [value]) == "Error"
        assert any(name in e for e in s.errors())
        s.initialize()  # the refused value changed nothing
        assert s.get("p_ref_1")[0] == pytest.approx(fk(np.array([ARM["q_home"]]))[0, 0], abs=1e-12)
    finally:
        s.close()


@pytest.mark.parametrize(
    "values, named",
    [
        ({"letter_u_1": 0.0, "letter_u_2": 0.0, "letter_u_3": 0.0}, "letter_u[1]"),
        ({"letter_v_1": 0.0, "letter_v_2": -2.0, "letter_v_3": 0.0}, "letter_v[1]"),
    ],
)
def test_degenerate_letter_plane_is_an_error(values, named):
    s, status = open_supervisor(**values)
    try:
        assert status == "Error" and any(named in e for e in s.errors()), s.log
    finally:
        s.close()


# ------------------------------------------------------------------------------------- FMU states
@pytest.mark.parametrize("path_shape", [0, 1])
def test_fmu_state_restores_the_plan_and_the_ik_warm_start(path_shape):
    s, status = open_supervisor(integers={"path_shape": path_shape})
    try:
        assert status == "OK"
        step_through(s, 3.0)
        state = s.fmu.getFMUstate()
        blob = s.fmu.serializeFMUstate(state)
        after = [
            s.fmu.doStep(3.0 + k * 0.01, 0.01) or s.fmu.getReal([s.vr[n] for n in OUTPUTS[:21]]) for k in range(50)
        ]
        s.fmu.setFMUstate(s.fmu.deSerializeFMUstate(blob))
        again = [
            s.fmu.doStep(3.0 + k * 0.01, 0.01) or s.fmu.getReal([s.vr[n] for n in OUTPUTS[:21]]) for k in range(50)
        ]
        np.testing.assert_array_equal(np.array(after), np.array(again))
        s.fmu.freeFMUstate(state)
    finally:
        s.close()


# ------------------------------------------------------------------------ smooth path (path_shape 1)
SMOOTH = {"path_shape": 1}
T_PATH = TRAJ["T_approach"] + TRAJ["dwell"]  # absolute time of the first waypoint [s]
TIGHT = [{}, {"v_max": 0.05}, {"a_max": 0.05}]  # the defaults (not binding on Z), then each limit binding


def time_scale(log) -> float:
    """The factor the waypoint times were stretched by, from the FMU's report of its fit."""
    fits = [re.search(r"waypoint times x ([\d.e+-]+)\)", text) for _, _, text in log]
    fits = [float(m[1]) for m in fits if m]
    assert len(fits) == 1, log
    return fits[0]


def reference_at(s: Slave, times) -> dict[str, np.ndarray]:
    """The end-point and joint reference at each of the increasing `times`, stepping exactly there
    (the outputs depend on time only, so any step size will do)."""
    names = ("p_ref", "v_ref", "a_ref", "q_ref", "dq_ref", "ddq_ref")
    vrs = [s.vr[f"{n}[{k}]"] for n in names for k in (1, 2, 3)]
    t_now, rows = 0.0, []
    for t in times:
        assert do_step(s, t_now, t - t_now) == "OK", s.log[-3:]
        t_now = t
        rows.append(s.fmu.getReal(vrs))
    rows = np.array(rows)
    return {n: rows[:, 3 * i : 3 * i + 3] for i, n in enumerate(names)}


def smooth_run(path_file: str = str(PATHS / "Z.csv"), stop: float = 12.0, **limits) -> dict[str, np.ndarray]:
    return simulate(stop=stop, path_file=path_file, **SMOOTH, **limits)


@pytest.fixture(scope="module")
def smooth_z():
    return smooth_run()


def two_point_file(tmp_path):
    f = tmp_path / "line.csv"
    f.write_text("0, 0.325, 0.05, 0.24\n2.0, 0.325, -0.03, 0.33\n")
    return f


@pytest.mark.parametrize("limits", TIGHT + [{"builtin_m": True}, {"two_points": True}], ids=lambda d: str(d))
def test_smooth_path_passes_through_every_waypoint_at_its_stretched_time_and_starts_and_ends_at_rest(tmp_path, limits):
    limits = dict(limits)
    is_z = not (limits.get("builtin_m") or limits.get("two_points"))
    if limits.pop("builtin_m", False):
        path_file, rows = "", csv_rows(PATHS / "M.csv")  # M.csv holds the built-in letter's waypoints
    elif limits.pop("two_points", False):
        path_file = str(two_point_file(tmp_path))
        rows = csv_rows(Path(path_file))
    else:
        path_file, rows = str(PATHS / "Z.csv"), csv_rows(PATHS / "Z.csv")
    s, status = open_supervisor(path_file, integers=SMOOTH, **limits)
    try:
        assert status == "OK", s.log
        factor = time_scale(s.log)
        assert factor >= 1.0
        if not limits and is_z:
            assert factor == 1.0, "Z within the default limits keeps its times"
        if limits:
            assert factor > 1.5, "a binding limit stretches the times"
        ref = reference_at(s, T_PATH + factor * rows[:, 0])
        # the factor is logged to 9 digits: 1e-8 s at most on the waypoint times, 1e-9 m at 0.1 m/s
        np.testing.assert_allclose(ref["p_ref"], rows[:, 1:], atol=1e-8)
        np.testing.assert_allclose(fk(ref["q_ref"]), rows[:, 1:], atol=1e-8)
        # at rest at both ends; the last waypoint's time may be 1e-8 s early (the factor's digits):
        # jerk < 1 m/s3 leaves < 1e-8 m/s2 there
        for end, atol in ((0, 1e-12), (-1, 1e-8)):
            for name in ("v_ref", "a_ref", "dq_ref", "ddq_ref"):
                np.testing.assert_allclose(ref[name][end], 0.0, atol=atol, err_msg=f"{name} at waypoint {end}")
        speeds = np.linalg.norm(ref["v_ref"][1:-1], axis=1)
        assert np.all(speeds > 0.02), f"the pen passes the inner waypoints without stopping: {speeds} m/s"
    finally:
        s.close()


def test_smooth_path_is_c2_at_the_waypoints():
    """Across each waypoint and the free knots in the middle of the first and last interval, the
    left and right values differ by no more than the next derivative allows over the gap."""
    rows = csv_rows(PATHS / "Z.csv")
    t = rows[:, 0]
    knots = T_PATH + np.sort(np.concatenate([t[1:-1], [t[:2].mean(), t[-2:].mean()]]))
    gap = 1e-7
    s, status = open_supervisor(str(PATHS / "Z.csv"), integers=SMOOTH)
    try:
        assert status == "OK" and time_scale(s.log) == 1.0
        ref = reference_at(s, np.column_stack([knots - gap / 2, knots + gap / 2]).ravel())
    finally:
        s.close()
    left, right = ({n: ref[n][k::2] for n in ("p_ref", "v_ref", "a_ref")} for k in (0, 1))
    # bounds: speed < 0.1 m/s, acceleration < 0.25 m/s2, jerk < 1 m/s3 (0.34 measured); a jump in
    # velocity or acceleration at a knot would be of the order of the values themselves (~0.1)
    for name, rate_bound in (("p_ref", 0.1), ("v_ref", 0.25), ("a_ref", 1.0)):
        jump = np.linalg.norm(right[name] - left[name], axis=1).max()
        assert jump < rate_bound * gap + 1e-15, f"{name} jumps by {jump:.3g} across a knot"
    assert np.linalg.norm(left["v_ref"], axis=1).min() > 0.02 and np.linalg.norm(left["a_ref"], axis=1).max() > 0.05


def test_smooth_path_is_c2_and_its_outputs_are_each_others_exact_rates(smooth_z):
    """Over the whole motion at 1 kHz: no jump of velocity or acceleration, v_ref and a_ref the
    rates of p_ref and v_ref, and the joint reference the same motion through the IK."""
    run = smooth_z
    t, draw = run["t"], run["phase"] == 1
    # the spline and 0.1 s of the dwells beside it, away from the joint-space phases (jerk < 10 m/s3)
    waypoint_times = csv_rows(PATHS / "Z.csv")[:, 0]
    on_path = (t > T_PATH - 0.1) & (t < T_PATH + waypoint_times[-1] + 0.1)
    assert np.all(run["status"] == 0) and run["phase"][-1] == 3
    # one step changes a quantity by at most h * its rate; the spline's jerk is < 1 m/s3, the
    # joint-space phases' end-point jerk < 10 m/s3 (as for the default path)
    for name, rate_bound in (("v_ref", np.abs(run["a_ref"]).max()), ("a_ref", 10.0)):
        jump = np.abs(np.diff(run[name], axis=0)).max()
        assert jump < 1.01 * H * rate_bound, f"{name} jumps by {jump:.3g} in one step"
    assert np.abs(np.diff(run["a_ref"][on_path], axis=0)).max() < H * 1.0, "the spline's jerk < 1 m/s3"
    # central differences: h^2/6 |jerk| = 1.7e-7 m/s for v (measured 5.7e-8); for a, exact on
    # the quadratic velocity between knots (rounding only), and h/4 * (jerk jump < 2 m/s3) = 5e-4
    # m/s2 where a knot falls between two samples. An error of 0.1 % in v_ref or a_ref is 1e-4.
    inner = on_path[1:-1]
    w = waypoint_times  # the knots: the waypoints and the middle of the first and last interval
    knots = T_PATH + np.concatenate([w, [w[:2].mean(), w[-2:].mean()]])
    between_knots = np.min(np.abs(t[1:-1, None] - knots[None, :]), axis=1) > 1.5 * H
    a_fd_error = np.abs(central(run["v_ref"], t) - run["a_ref"][1:-1])
    assert np.abs(central(run["p_ref"], t) - run["v_ref"][1:-1])[inner].max() < 2e-7
    assert a_fd_error[inner & between_knots].max() < 1e-9
    assert a_fd_error[inner].max() < 5e-4
    # the IK and the feedforward take the spline's own derivatives
    q, dq, ddq = run["q_ref"][draw], run["dq_ref"][draw], run["ddq_ref"][draw]
    assert np.linalg.norm(fk(q) - run["p_ref"][draw], axis=1).max() < 1e-10
    assert np.abs(np.einsum("nij,nj->ni", jacobian(q), dq) - run["v_ref"][draw]).max() < 1e-9
    a_model = np.einsum("nij,nj->ni", jacobian(q), ddq) + jdot_dq(q, dq)
    assert np.abs(a_model - run["a_ref"][draw]).max() < 1e-6
    arm = PinocchioArm(default_parameters())
    tau = np.array([arm.inverse_dynamics(*x) for x in zip(q[::10], dq[::10], ddq[::10])])
    assert np.abs(tau - run["tau_ff"][draw][::10]).max() < 1e-9


@pytest.mark.parametrize("limits", TIGHT, ids=lambda d: str(d) or "defaults")
def test_smooth_path_respects_v_max_and_a_max(limits):
    run = smooth_run(stop=20.0, **limits)  # a stretched Z takes up to 13 s
    v_max, a_max = limits.get("v_max", TRAJ["v_max"]), limits.get("a_max", TRAJ["a_max"])
    draw = run["phase"] == 1
    speed = np.linalg.norm(run["v_ref"][draw], axis=1).max()
    accel = np.linalg.norm(run["a_ref"][draw], axis=1).max()
    assert speed <= v_max * (1 + 1e-12) and accel <= a_max * (1 + 1e-12), (speed, accel)
    # a binding limit is reached, not just kept (sampled at 1 ms: the peak may fall between samples)
    if "v_max" in limits:
        assert speed > v_max * (1 - 1e-4)
    if "a_max" in limits:
        assert accel > a_max * (1 - 1e-2)
    # the stretched path ends later and the return follows it
    duration = run["t"][np.argmax(run["phase"] == 2)] - T_PATH - TRAJ["dwell"]
    t_last = csv_rows(PATHS / "Z.csv")[-1, 0]
    assert (duration > 1.5 * t_last) == bool(limits) and duration >= t_last - H
    assert np.all(run["status"] == 0)


def test_a_single_waypoint_on_the_smooth_path_is_a_visit_and_back(tmp_path):
    f = tmp_path / "point.csv"
    f.write_text("0, 0.30, 0.10, 0.35\n")
    run = smooth_run(str(f))
    drawing = run["p_ref"][run["phase"] == 1]
    assert len(drawing) > 400
    np.testing.assert_allclose(drawing, np.broadcast_to([0.30, 0.10, 0.35], drawing.shape), atol=1e-10)
    assert run["phase"][-1] == 3


@pytest.mark.parametrize(
    "name, value",
    [("path_shape", 2), ("path_shape", -1), ("v_max", 0.0), ("v_max", 5e-5), ("a_max", -1.0), ("a_max", float("nan"))],
)
def test_unknown_path_shape_or_limit_below_its_minimum_is_refused(name, value):
    s = Slave(fmu_path("MRobotSupervisor"))
    try:
        setter = s.fmu.setInteger if name == "path_shape" else s.fmu.setReal
        assert s.status_of(setter, [s.vr[name]], [value]) == "Error"
        assert any(name in e and ("out of range" in e or "not finite" in e) for e in s.errors()), s.log
    finally:
        s.close()


def test_a_spline_that_overflows_is_an_error(tmp_path):
    f = tmp_path / "huge.csv"
    f.write_text("0, 1.7e308, 0, 0.3\n1, -1.7e308, 0, 0.3\n")  # the positions' difference overflows
    s, status = open_supervisor(str(f), integers=SMOOTH)
    try:
        assert status == "Error"
        assert any("has no finite times or positions" in e for e in s.errors()), s.log
    finally:
        s.close()


@pytest.mark.parametrize("shape", ["stop", "smooth"])
def test_the_arm_draws_z_within_the_draw_m_targets(shape):
    """The whole system through the master: the drives and the arm follow the supervisor's path."""
    parameters = {"sup": {"path_file": "cosim/mrobot/paths/Z.csv", "path_shape": {"stop": 0, "smooth": 1}[shape]}}
    result, metrics = evaluate("draw_m", {"parameters": parameters})
    assert result.status == "complete" and metrics["motion_done_at"] is not None
    assert metrics["joint_error"]["max"] < JOINT_ERROR_TARGET, metrics
    assert metrics["path_error"]["max"] < PATH_ERROR_TARGET, metrics
    assert metrics["targets"]["met"]
    # while drawing (measured: 1.6e-6 rad, 0.54 um smooth; 1.5e-6 rad, 0.48 um stopping)
    table = result.table
    draw = table["sup.phase"] == 1
    q_err = np.abs(np.column_stack([table[f"sup.q_ref[{k}]"] - table[f"arm.q[{k}]"] for k in (1, 2, 3)]))[draw]
    p_err = np.linalg.norm(
        np.column_stack([table[f"sup.p_ref[{k}]"] - table[f"arm.p[{k}]"] for k in (1, 2, 3)]), axis=1
    )[draw]
    assert q_err.max() < JOINT_ERROR_TARGET / 4 and p_err.max() < PATH_ERROR_TARGET / 4
    # the letter is drawn: the pen went through every corner of Z
    p_ref = np.column_stack([table[f"sup.p_ref[{k}]"] for k in (1, 2, 3)])[draw]
    for corner in csv_rows(PATHS / "Z.csv")[:, 1:]:
        assert np.linalg.norm(p_ref - corner, axis=1).min() < 1e-4
