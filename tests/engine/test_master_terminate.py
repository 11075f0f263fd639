"""The FMU decides when it ends: an instance that ends the simulation itself (FMI 2.0 fmi2Discard with
fmi2Terminated, FMI 3.0 terminateSimulation, a Model Exchange FMU's terminateSimulation) ends the
master's run normally at the last communication point at or before its time, on both engines.

Expected, derived here and not from the master: the rows are every record time at or before the
FMU's end (no later one), the status "complete", the summary's "ended_by" the instance and its
time, exit status 0 from the command line; the rows equal, bit for bit, those of a run of the same
system stopped at the last row's time (nothing is lost or changed at the end), and the FMUs' values
their own definitions: TestTerminate's ramp y = rate * min(t, t_end_request), TestBouncingBall's
free fall (tests/helpers/bouncing_ball.py).

A discard that does not end the simulation (TestCounter's max_step) is taken in shorter steps:
tests/engine/test_master_discard.py.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

import cosim.engine.native_loop as native
from cosim.api import master_for
from cosim.model.system import load_system
from helpers import fmu_path, runs
from helpers.bouncing_ball import analytic, analytic_state
from helpers.systems import write_system

ENGINES = ["python"] + (["native"] if native.library() is not None else [])
FMI = ["fmi2", "fmi3"]
BALL = dict(h0=1.0, g=9.81, e=0.7, t_kick=1.0, dv_kick=2.0, h_min=0.01)  # TestBouncingBall's start values


def _fmu(name: str, fmi: str):
    return fmu_path(name if fmi == "fmi2" else f"fmi3/{name}")


def _instance(name: str, fmu, step: float, parameters: str = "", extra: str = "") -> str:
    return f'\n[[instance]]\nname = "{name}"\nfmu = "{fmu}"\nstep = {step!r}\n{extra}parameters = {{ {parameters} }}\n'


def ramp_system(tmp_path, fmi: str, ramp_step: float, t_end: float, stop: float = 2.0, rate: float = 2.0):
    """TestTerminate (its step ``ramp_step``) beside a TestSignal sine stepped every 10 ms, recorded
    at every step of the ramp."""
    body = _instance("ramp", _fmu("TestTerminate", fmi), ramp_step, f"rate = {rate!r}, t_end_request = {t_end!r}")
    body += _instance("sig", _fmu("TestSignal", fmi), 0.01, "kind = 2")
    path = write_system(
        tmp_path,
        body,
        stop_time=stop,
        base_tick=0.01,
        record=["ramp.y", "sig.y"],
        interval=ramp_step,
        name=f"ramp_{fmi}",
    )
    return load_system(path)


@pytest.mark.parametrize("fmi", FMI)
@pytest.mark.parametrize(
    "ramp_step, t_end", [(0.1, 1.25), (0.25, 1.25), (0.05, 0.0)], ids=["inside-a-step", "on-a-point", "at-start"]
)
def test_a_terminating_fmu_ends_the_run_normally_at_its_time(fmi, ramp_step, t_end, tmp_path):
    rate = 2.0
    system = ramp_system(tmp_path, fmi, ramp_step, t_end, rate=rate)
    results = {e: master_for(system, tmp_path / e, engine=e).run() for e in ENGINES}
    # the rows: every record time at or before the end (a whole number of steps: counted, not divided)
    rows = math.floor(t_end / ramp_step + 1e-9) + 1
    expected_time = np.arange(rows) * (round(ramp_step / 0.01) * 0.01)
    for engine, r in results.items():
        assert r.status == "complete" and r.error is None, engine
        assert r.time_reached == t_end and r.summary["time_reached"] == t_end
        assert r.summary["ended_by"] == {"instance": "ramp", "time": t_end}
        assert len(r.time) == rows and r.summary["rows"] == rows
        np.testing.assert_allclose(r.time, expected_time, rtol=0, atol=1e-12)
        np.testing.assert_allclose(r["ramp.y"], rate * np.minimum(r.time, t_end), rtol=1e-12, atol=1e-15)
        # what the folder holds: every row, the summary saying who ended the run
        summary = json.loads((tmp_path / engine / "summary.json").read_text())
        assert summary["status"] == "complete" and summary["ended_by"] == {"instance": "ramp", "time": t_end}
        csv = (tmp_path / engine / "signals.csv").read_text().splitlines()
        assert len(csv) == 1 + rows
    for name in results["python"].table:
        for r in results.values():
            np.testing.assert_array_equal(runs.bits(r[name]), runs.bits(results["python"][name]), err_msg=name)
    # nothing lost or changed at the end: the rows of a run stopped at the last row's time
    if rows > 1:
        last = float(results["python"].time[-1])
        (tmp_path / "stopped").mkdir()
        stopped = master_for(ramp_system(tmp_path / "stopped", fmi, ramp_step, t_end, stop=last, rate=rate)).run()
        assert (stopped.summary["ended_by"] is None) == (last < t_end)
        for name in stopped.table:
            np.testing.assert_array_equal(runs.bits(results["python"][name]), runs.bits(stopped[name]), err_msg=name)


def ball_system(tmp_path, fmi: str, interface: str, step: float = 0.01):
    extra = 'interface = "ModelExchange"\nrelative_tolerance = 1e-8\n' if interface == "ModelExchange" else ""
    parameters = ", ".join(f"{k} = {v!r}" for k, v in BALL.items())
    body = _instance("ball", _fmu("TestBouncingBall", fmi), step, parameters, extra)
    path = write_system(
        tmp_path,
        body,
        stop_time=10.0,
        base_tick=step,
        record=["ball.h", "ball.v", "ball.bounces"],
        interval=step,
        name=f"ball_{fmi}_{interface}",
    )
    return load_system(path)


@pytest.mark.parametrize("fmi", FMI)
@pytest.mark.parametrize("interface", ["CoSimulation", "ModelExchange"])
def test_the_bouncing_ball_ends_the_run_at_its_last_bounce(fmi, interface, tmp_path):
    """Co-Simulation: the FMU solves the fall exactly, so it ends at the analytic last bounce (to
    1e-12 s) and every row is the analytic state. Model Exchange: the master's CVODE finds the last
    bounce within the solver's tolerance (as tests/engine/test_master_model_exchange.py states it)."""
    system = ball_system(tmp_path, fmi, interface)
    results = {e: master_for(system, engine=e).run() for e in ENGINES}
    end = analytic(**BALL).end
    tolerance = 1e-12 if interface == "CoSimulation" else 100 * 1e-8 * (1.0 + end)
    for r in results.values():
        assert r.status == "complete" and r.summary["ended_by"]["instance"] == "ball"
        assert abs(r.time_reached - end) <= tolerance, (r.time_reached, end)
        assert r.time[-1] <= r.time_reached < r.time[-1] + 0.01
    for name in results["python"].table:
        for r in results.values():
            np.testing.assert_array_equal(runs.bits(r[name]), runs.bits(results["python"][name]), err_msg=name)
    if interface == "CoSimulation":
        r = results[ENGINES[-1]]
        states = np.array([analytic_state(BALL, float(t)) for t in r.time])
        np.testing.assert_array_equal(r["ball.bounces"], states[:, 2])
        np.testing.assert_allclose(r["ball.h"], states[:, 0], rtol=0, atol=1e-9)
        np.testing.assert_allclose(r["ball.v"], states[:, 1], rtol=0, atol=1e-9)


@pytest.mark.parametrize("fmi", FMI)
def test_the_command_line_exits_0_when_the_fmu_ends_the_run(fmi, tmp_path):
    system = ramp_system(tmp_path, fmi, 0.1, 1.25)
    done = runs.run(str(system.path), "--out", str(tmp_path / "out"), "--no-progress", "--no-figures")
    assert done.returncode == 0, done.stderr
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["status"] == "complete" and summary["ended_by"] == {"instance": "ramp", "time": 1.25}
    assert summary["rows"] == 13
