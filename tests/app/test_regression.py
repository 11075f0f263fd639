"""Co-simulation regression of every scenario at its default settings, against the stored
reference (tests/reference/<scenario>.json: metrics and a 40-row trace), plus the physical bounds
each scenario must meet whatever the reference says.

Tolerances:
- Trace: 1e-9 relative to each signal's largest magnitude. The co-simulation is deterministic
  (integer-tick schedule, fixed-step solvers in the FMUs, no threads), so the same sources and
  compiler reproduce the trace bit for bit; 1e-9 leaves room only for a different compiler or libm
  (last-bit differences in sin/cos/exp, carried through at most 12 s of closed-loop motion) while
  any change of a model, a gain, a rate or the master's transfer timing moves the trace by orders
  of magnitude more (measured in draw_m, where q is about 1.5 rad: passing the drives' torque one
  0.2 ms step later, as Jacobi does, moves q by 7e-6 rad; a 0.1 % change of one position gain by
  8e-7 rad; the tolerance is 1.5e-9 rad).
- Metrics: 1e-6 relative, 1e-12 absolute. They are maxima and RMS values of those trajectories;
  the absolute part covers the energy drift, which is rounding noise of order 1e-14. The loops'
  Bode deviations from the prediction are rounding noise too (1e-14 .. 2e-12 dB and degrees):
  compared to 1e-9 absolute here, and against the design's 1 dB / 5 degrees below.
If a change of the results is intended, regenerate with `python tests/reference/update.py` and
commit the JSON files with the change.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from cosim.mrobot.scenarios import JOINT_ERROR_TARGET, PATH_ERROR_TARGET, SCENARIOS, evaluate

REFERENCE = Path(__file__).resolve().parents[1] / "reference"
TRACE_RTOL = 1e-9
METRIC_RTOL, METRIC_ATOL = 1e-6, 1e-12
NOISE_ATOL = {"max_gain_error_db": 1e-9, "max_phase_error_deg": 1e-9}
REGENERATE = "if the change is intended: python tests/reference/update.py"


def _compare_metrics(actual, expected, where="metrics"):
    if isinstance(expected, dict):
        assert set(actual) == set(expected), f"{where}: keys {sorted(actual)} != {sorted(expected)}"
        for k in expected:
            _compare_metrics(actual[k], expected[k], f"{where}.{k}")
    elif isinstance(expected, list):
        np.testing.assert_allclose(
            actual, expected, rtol=METRIC_RTOL, atol=METRIC_ATOL, err_msg=f"{where}; {REGENERATE}"
        )
    elif isinstance(expected, (int, float)) and not isinstance(expected, bool):
        atol = NOISE_ATOL.get(where.rsplit(".", 1)[-1], METRIC_ATOL)
        assert actual == pytest.approx(expected, rel=METRIC_RTOL, abs=atol), f"{where}; {REGENERATE}"
    else:
        assert actual == expected, f"{where}: {actual!r} != {expected!r}"


@pytest.fixture(scope="module")
def runs():
    cache = {}

    def get(name):
        if name not in cache:
            cache[name] = evaluate(name)
        return cache[name]

    return get


@pytest.mark.parametrize("name", list(SCENARIOS))
def test_scenario_matches_its_stored_reference(runs, name):
    ref = json.loads((REFERENCE / f"{name}.json").read_text())
    result, metrics = runs(name)
    assert result.status == "complete"
    assert result.system.stop_time == ref["stop_time"]
    rows = ref["trace_rows"]
    assert len(result.time) > rows[-1]
    for column, expected in ref["trace"].items():
        expected = np.asarray(expected)
        scale = max(np.max(np.abs(expected)), 1e-300)
        np.testing.assert_allclose(
            result[column][rows],
            expected,
            rtol=0,
            atol=TRACE_RTOL * scale,
            err_msg=f"{name}: {column} moved from the reference; {REGENERATE}",
        )
    _compare_metrics(metrics, ref["metrics"])


def test_energy_is_conserved_in_free_fall(runs):
    _, m = runs("energy")
    # RK4 at 0.1 ms inside the arm, no friction: measured 2.3e-14 (rounding); 1e-10 still proves
    # conservation while a wrong sign in C(q, dq) or a missing rotor inertia gives 1e-2 and more
    assert m["max_relative_energy_drift"] < 1e-10
    assert m["max_joint_rate"] > 5.0  # the arm really swings (a motionless arm conserves anything)


def test_pendulum_follows_its_reference_within_limits(runs):
    result, m = runs("pendulum")
    # measured 2.2e-5 rad max, without gravity feedforward: the 1.2 rad swing is followed to 5e-5 rad
    assert m["tracking_error"]["max"] < 5e-5
    par = {v.name: v.start for v in result.system.instances["drive"].fmu.md.modelVariables}
    assert m["max_current"] <= float(par["i_max"]) + 1e-9 and m["max_voltage"] <= float(par["V_bus"]) + 1e-9


def test_drive_loops_settle_on_their_targets_as_predicted(runs):
    _, m = runs("loops")
    for loop in ("current", "velocity", "position"):
        fmu, pred = m[loop]["fmu"], m[loop]["predicted"]
        assert abs(fmu["final_value"] - fmu["target"]) < 0.01 * abs(fmu["target"]), (loop, fmu)
        # through the FMU vs python-control's model of the design, which it follows closely (rise
        # times a few per cent apart, overshoots equal to 1e-4): 10 % on rise time, 0.02 absolute on overshoot
        assert abs(m[loop]["rise_time_ratio_fmu_to_predicted"] - 1) < 0.10, (loop, fmu, pred)
        assert abs(fmu["overshoot"] - pred["overshoot"]) < 0.02, (loop, fmu, pred)
    # the closed-loop Bode check through the FMU (1 dB, 5 deg, 0.1 .. 1 bandwidth) is a control-design
    # verification: tests/app/test_drive_design.py::test_measured_frequency_response_matches_prediction
    # each loop is faster than the one it serves: the cascade's premise
    assert m["current"]["fmu"]["rise_time"] < m["velocity"]["fmu"]["rise_time"] < m["position"]["fmu"]["rise_time"]


def test_draw_m_meets_the_tracking_targets_at_the_default_settings(runs):
    result, m = runs("draw_m")
    assert m["joint_error"]["max"] < JOINT_ERROR_TARGET, m["joint_error"]  # 1e-6 rad; measured 5.0e-8
    assert m["path_error"]["max"] < PATH_ERROR_TARGET, m["path_error"]  # 0.4 um; measured 0.016 um
    assert m["targets"]["met"]
    assert m["motion_done_at"] is not None and m["motion_done_at"] < result.system.stop_time
    assert np.all(result["sup.status"] == 0)  # the planned path stayed clear of the workspace limits
