"""Long run: 600 s of draw_m motion (the letter M drawn over and over) without drift.

The full system of cosim/mrobot/systems/draw_m.toml (supervisor + 3 drives + arm, at its rates) runs
through the master's API with a waypoint file that repeats the letter of cosim/mrobot/paths/M.csv,
closed by a straight stroke from its last point back to its first, for at least LONG_S seconds
of drawing. Every recorded value must be finite, the run complete, the joint and end-point
tracking errors within the draw_m targets at every recorded instant, and the worst error of the
last minute no larger than DRIFT_RATIO times that of the second minute (no growth of the error
over ten minutes of repetition).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from helpers import ROOT

LONG_S = 600.0
DRIFT_RATIO = 1.5
WINDOW_S = 60.0
MAX_WAYPOINTS = 512  # the supervisor's path_file limit


def read_waypoints(path):
    rows = []
    for line in path.read_text().splitlines():
        line = line.strip()
        if not line or line.startswith("#") or line.startswith("t"):
            continue
        rows.append([float(x) for x in line.split(",")])
    return np.array(rows)


def repeated_path(letter: np.ndarray, duration: float) -> np.ndarray:
    """The letter's waypoints, again and again, each repetition joined to the next by a straight
    stroke timed like the letter's own strokes (duration proportional to length, as in M.csv)."""
    dt, p = np.diff(letter[:, 0]), letter[:, 1:]
    seconds_per_metre = dt[0] / np.linalg.norm(p[1] - p[0])
    closing = seconds_per_metre * np.linalg.norm(p[0] - p[-1])
    rows, t = [], 0.0
    while t < duration:
        for k in range(len(p)):
            rows.append([t, *p[k]])
            if k < len(dt):
                t += dt[k]
        t += closing
    rows.append([t, *p[0]])
    assert len(rows) <= MAX_WAYPOINTS, f"{len(rows)} waypoints, the supervisor takes {MAX_WAYPOINTS}"
    return np.array(rows)


@pytest.mark.slow
def test_600_s_of_repeated_drawing_without_drift(tmp_path):
    from cosim import load_system, run_system
    from cosim.mrobot.scenarios import JOINT_ERROR_TARGET, PATH_ERROR_TARGET

    path = repeated_path(read_waypoints(ROOT / "cosim" / "mrobot" / "paths" / "M.csv"), LONG_S)
    csv = tmp_path / "M_repeated.csv"
    csv.write_text("t,x,y,z\n" + "\n".join(",".join(repr(float(x)) for x in row) for row in path) + "\n")
    system = load_system(
        ROOT / "cosim" / "mrobot" / "systems" / "draw_m.toml",
        {
            "stop_time": math.ceil(path[-1, 0]) + 30.0,
            "record_interval": 0.01,
            "parameters": {"sup": {"path_file": str(csv)}},
        },
    )
    result = run_system(system, out_dir=tmp_path / "out", progress=False)
    assert result.status == "complete", result.error

    bad = [name for name, column in result.table.items() if not np.all(np.isfinite(column))]
    assert not bad, f"non-finite values recorded in {bad}"
    t = result.time
    drawing = result["sup.phase"] == 1
    assert t[drawing][-1] - t[drawing][0] >= LONG_S, "the drawing phase is shorter than the long run"
    q_err = np.column_stack([result[f"sup.q_ref[{k}]"] - result[f"arm.q[{k}]"] for k in (1, 2, 3)])
    p_err = np.linalg.norm(
        np.column_stack([result[f"sup.p_ref[{k}]"] - result[f"arm.p[{k}]"] for k in (1, 2, 3)]), axis=1
    )
    joint, point = np.max(np.abs(q_err), axis=1), p_err
    assert joint.max() < JOINT_ERROR_TARGET, f"joint error {joint.max():.3g} rad at t = {t[joint.argmax()]:.3f} s"
    assert point.max() < PATH_ERROR_TARGET, f"end-point error {point.max():.3g} m at t = {t[point.argmax()]:.3f} s"

    t0 = t[drawing][0]
    windows = [
        (
            joint[drawing & (t >= t0 + a) & (t < t0 + a + WINDOW_S)].max(),
            point[drawing & (t >= t0 + a) & (t < t0 + a + WINDOW_S)].max(),
        )
        for a in np.arange(0.0, LONG_S, WINDOW_S)
    ]
    print(
        "worst joint / end-point error per minute of drawing:",
        ", ".join(f"{j:.2e}/{p:.2e}" for j, p in windows),
        f"(wall {result.wall_time:.1f} s)",
    )
    (j2, p2), (j_last, p_last) = windows[1], windows[-1]
    assert j_last <= DRIFT_RATIO * j2, f"joint error grew from {j2:.3g} to {j_last:.3g} rad over {LONG_S:.0f} s"
    assert p_last <= DRIFT_RATIO * p2, f"end-point error grew from {p2:.3g} to {p_last:.3g} m over {LONG_S:.0f} s"
