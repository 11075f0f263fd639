"""The compiled inner loop (cosim/engine/native) and the floor program give the Python loop's results bit for bit.

Same op table, same calls, same memory: any difference (one transfer too early, a record taken
at another point, a rounding of t) shows as a non-zero difference, so the comparisons are exact
(np.array_equal), not within a tolerance. Failure reports must be the Python loop's, word for word.

With the FMI 3.0 builds of the FMUs (fmus/fmi3/) the compiled loop calls the fmi3 functions on
whole array variables: its results must be the FMI 2.0 FMUs' and the Python loop's with the same
FMI 3.0 FMUs, bit for bit (the FMUs run the same model code; tests/fmu/test_fmi3.py).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time

import numpy as np
import pytest

import cosim.engine.master
import cosim.engine.native_loop as native
from analysis.benchmarks.plan import FLOOR, run_floor
from cosim.api import master_for
from cosim.engine.master import CosimError
from cosim.model.system import load_system
from helpers import ROOT, fmu_path, require_built, runs
from helpers.systems import (
    connection,
    counter_instance,
    discrete_transfer_system,
    oscillator,
    with_fmi3_fmus,
    write_system,
)

MS = 1e-3


@pytest.fixture(autouse=True)
def _native_loop_built(built_fmus):
    require_built(native.LIBRARY)
    assert native.library() is not None


def _run(system, engine: str, out=None):
    m = master_for(system, out, engine=engine)
    result = m.run()
    assert m.engine_used == engine
    return result


def _same(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for k in a:
        assert a[k].shape == b[k].shape, k
        assert np.array_equal(a[k], b[k]), (k, np.max(np.abs(a[k] - b[k])))


@pytest.mark.parametrize("name, stop", [("pendulum", 1.5), ("loops", 0.05), ("energy", 1.0)])
def test_native_loop_and_floor_match_the_python_loop_bit_for_bit(name, stop, tmp_path):
    system = load_system(ROOT / "cosim" / "mrobot" / "systems" / f"{name}.toml", {"stop_time": stop})
    py, c = _run(system, "python"), _run(system, "native")
    assert py.status == c.status == "complete"
    _same(py.table, c.table)
    if FLOOR.is_file():
        floor = run_floor(system, tmp_path)
        assert floor["status"] == 0
        _same(py.table, floor["table"])


@pytest.mark.parametrize("algorithm", ["jacobi", "gauss-seidel"])
def test_multirate_schedule(algorithm, tmp_path):
    path = oscillator(tmp_path, 1e-3, algorithm=algorithm, ratio=(1, 2), stop_time=0.402)
    system = load_system(path)
    _same(_run(system, "python").table, _run(system, "native").table)


def test_a_stop_inside_a_period_of_the_op_table(tmp_path):
    # record every 4 ms, steps 1 and 2 ms: the op table repeats every 4 ticks, the stop at 10 ticks
    # falls inside the third period, and the stop time is no record point (no final sample)
    body = (
        counter_instance("a", MS, x0=1.0)
        + counter_instance("b", 2 * MS, gain=-1.0)
        + connection("a.x", "b.u")
        + connection("b.x", "a.u")
    )
    path = write_system(
        tmp_path, body, stop_time=0.01, base_tick=MS, interval=4 * MS, record=["a.x", "b.x", "a.n_steps", "b.n_steps"]
    )
    system = load_system(path)
    py, c = _run(system, "python"), _run(system, "native")
    assert len(py.time) == 3
    _same(py.table, c.table)


@pytest.mark.parametrize("fmi", ["2.0", "3.0"])
@pytest.mark.parametrize("algorithm", ["jacobi", "gauss-seidel"])
def test_integer_and_boolean_transfers(algorithm, fmi, tmp_path):
    # a chain a -> b -> c of Integer and Boolean pass-throughs, multi-rate, next to the Reals
    body = (
        counter_instance("a", MS, k_in=7, b_in=True, u=1.0)
        + counter_instance("b", 2 * MS)
        + counter_instance("c", MS)
        + connection("a.k_out", "b.k_in")
        + connection("a.b_out", "b.b_in")
        + connection("b.k_out", "c.k_in")
        + connection("b.b_out", "c.b_in")
        + connection("a.x", "b.u")
    )
    record = ["b.k_out", "b.b_out", "c.k_out", "c.b_out", "b.x", "c.n_steps"]
    path = discrete_transfer_system(tmp_path, body, algorithm=algorithm, record=record)
    system = load_system(path if fmi == "2.0" else with_fmi3_fmus(path, tmp_path / "fmi3"))
    assert {f.md.fmiVersion for f in system.fmus.values()} == {fmi}
    py, c = _run(system, "python"), _run(system, "native")
    assert py.table["c.k_out"][-1] == 7 and py.table["c.b_out"][-1] == 1
    _same(py.table, c.table)
    if FLOOR.is_file() and fmi == "2.0":
        _same(py.table, run_floor(system, tmp_path)["table"])


def _fmi_versions(name: str, tmp_path, **overrides):
    """The system of cosim/mrobot/systems/<name>.toml with its FMI 2.0 FMUs and with their FMI 3.0 builds."""
    path = ROOT / "cosim" / "mrobot" / "systems" / f"{name}.toml"
    fmi2, fmi3 = load_system(path, overrides), load_system(with_fmi3_fmus(path, tmp_path), overrides)
    assert {f.md.fmiVersion for f in fmi3.fmus.values()} == {"3.0"}
    return fmi2, fmi3


@pytest.mark.parametrize("name", ["pendulum", pytest.param("draw_m", marks=pytest.mark.slow)])
def test_fmi3_fmus_in_the_compiled_loop_give_the_fmi2_results_bit_for_bit(name, tmp_path):
    """The whole run: FMI 2.0 in the compiled loop, FMI 3.0 in the compiled loop and in the Python
    loop, every recorded signal the same; "auto" takes the compiled loop for FMI 3.0 too."""
    fmi2, fmi3 = _fmi_versions(name, tmp_path)
    runs = {
        "fmi2 native": _run(fmi2, "native"),
        "fmi3 native": _run(fmi3, "native"),
        "fmi3 python": _run(fmi3, "python"),
    }
    for label, result in runs.items():
        assert result.status == "complete", label
        print(f"{name} {label}: wall {result.wall_time:.3f} s, real-time factor {result.real_time_factor:.1f}")
    _same(runs["fmi2 native"].table, runs["fmi3 native"].table)
    _same(runs["fmi3 python"].table, runs["fmi3 native"].table)
    m = master_for(fmi3, engine="auto")
    assert m.run().status == "complete" and m.engine_used == "native"


@pytest.mark.slow
def test_fmi3_extrapolation_and_coupling_estimate_in_the_compiled_loop(tmp_path):
    fmi2, fmi3 = _fmi_versions("draw_m", tmp_path, stop_time=0.5, extrapolation="quadratic")
    runs = [_run_estimating(fmi2, "native"), _run_estimating(fmi3, "native"), _run_estimating(fmi3, "python")]
    for r in runs[1:]:
        _same(runs[0].table, r.table)
        for section in ("connections", "power_bonds"):
            assert r.summary["coupling"][section] == runs[0].summary["coupling"][section]


def test_some_elements_of_fmi3_arrays_set_and_got(tmp_path):
    """Of the arm's torque array only tau[2] is connected and tau[1] set once as a start value: each
    set of tau[2] hands the FMI 3.0 FMU every element, tau[1] and tau[3] as they were. Of q only
    q[3] is connected and q[1], q[3] recorded: picked out of the whole array."""
    signal, arm = fmu_path("TestSignal"), fmu_path("MRobotArm")
    body = (
        f"""
[[instance]]
name = "ref"
fmu = "{signal}"
step = 1e-3
parameters = {{ kind = 1, amplitude = 2.0, offset = 0.0, t_start = 0.05, duration = 0.2 }}

[[instance]]
name = "arm"
fmu = "{arm}"
step = 5e-4
parameters = {{ "tau[1]" = 0.75 }}
"""
        + counter_instance("c", MS)
        + connection("ref.y", "arm.tau[2]", units="ignore")  # rad into N.m
        + connection("arm.q[3]", "c.u", units="ignore")  # rad into 1
    )
    path = write_system(
        tmp_path, body, stop_time=0.3, base_tick=5e-4, interval=MS, record=["arm.q[1]", "arm.q[3]", "arm.dq[2]", "c.x"]
    )
    fmi2 = load_system(path)
    fmi3 = load_system(with_fmi3_fmus(path, tmp_path / "fmi3"))
    ref, c3, py3 = _run(fmi2, "native"), _run(fmi3, "native"), _run(fmi3, "python")
    _same(ref.table, c3.table)
    _same(ref.table, py3.table)
    # every joint moved: tau[1] was held at its start value, tau[2] followed the signal
    assert all(np.ptp(ref.table[k]) > 1e-3 for k in ("arm.q[1]", "arm.q[3]", "arm.dq[2]", "c.x"))


def test_small_chunks_resume_where_they_stopped(monkeypatch):
    system = load_system(ROOT / "cosim" / "mrobot" / "systems" / "pendulum.toml", {"stop_time": 1.0})
    ref = _run(system, "python")
    monkeypatch.setattr(cosim.engine.master, "CHUNK_WALL", 1e-6)  # return to Python after (almost) every period
    _same(ref.table, _run(system, "native").table)


@pytest.mark.parametrize("fmi", ["2.0", "3.0"])
def test_a_failure_is_reported_exactly_as_the_python_loop_reports_it(fmi, tmp_path):
    body = counter_instance("a", MS, u=1.0) + counter_instance("b", 3 * MS, fail_at=0.05) + connection("a.x", "b.u")
    path = write_system(
        tmp_path, body, stop_time=0.099, base_tick=MS, interval=3 * MS, record=["a.x", "b.x", "b.n_steps"]
    )
    if fmi == "3.0":
        path = with_fmi3_fmus(path, tmp_path / "fmi3")
    errors = {}
    for engine in ("python", "native"):
        with pytest.raises(CosimError) as info:
            _run(load_system(path), engine, tmp_path / engine)
        errors[engine] = info.value
    py, c = errors["python"], errors["native"]
    assert str(py).replace("python", "native") == str(c)
    do_step = "fmi2DoStep" if fmi == "2.0" else "fmi3DoStep"
    assert c.cause.instance == "b" and c.cause.function == do_step and c.cause.status == 3
    assert f"{do_step} (step 0.003 s) returned fmi{fmi[0]}Error" in str(c)
    assert "failing on purpose" in str(c)
    assert c.result.summary["rows"] == py.result.summary["rows"] == 17
    assert c.result.time_reached == py.result.time_reached
    _same(py.result.table, c.result.table)


@pytest.mark.parametrize("extrapolation", ["linear", "quadratic"])
@pytest.mark.parametrize("name, stop", [("pendulum", 1.5), ("draw_m", 1.0)])
@pytest.mark.slow
def test_extrapolation_in_the_compiled_loop_is_the_python_loop_bit_for_bit(name, stop, extrapolation):
    """Results, coupling defects and energy residuals alike; "auto" now takes the compiled loop."""
    path = ROOT / "cosim" / "mrobot" / "systems" / f"{name}.toml"
    system = load_system(path, {"stop_time": stop, "extrapolation": extrapolation})
    py, c = _run_estimating(system, "python"), _run_estimating(system, "native")
    _same(py.table, c.table)
    held = _run(load_system(path, {"stop_time": stop}), "native")
    state = "pendulum.q" if name == "pendulum" else "arm.q[2]"
    assert not np.array_equal(held.table[state], c.table[state])  # it did extrapolate
    for section in ("connections", "power_bonds"):
        assert py.summary["coupling"][section] == c.summary["coupling"][section]
    assert np.array_equal(py.coupling.trace, c.coupling.trace, equal_nan=True)
    m = master_for(system, engine="auto")
    m.run()
    assert m.engine_used == "native"


def _run_estimating(system, engine: str):
    m = master_for(system, engine=engine, coupling_estimate=True)
    result = m.run()
    assert m.engine_used == engine and result.summary["coupling"]["estimated"]
    return result


@pytest.mark.slow
def test_the_coupling_estimate_is_the_same_in_both_loops_with_zero_order_hold():
    system = load_system(ROOT / "cosim" / "mrobot" / "systems" / "draw_m.toml", {"stop_time": 1.0})
    py, c = _run_estimating(system, "python"), _run_estimating(system, "native")
    _same(py.table, c.table)
    assert py.summary["coupling"]["connections"] == c.summary["coupling"]["connections"]
    assert py.summary["coupling"]["power_bonds"] == c.summary["coupling"]["power_bonds"]


def test_the_floor_runs_zero_order_hold_only(tmp_path):
    if not FLOOR.is_file():
        pytest.skip(f"{FLOOR} not built")
    system = load_system(oscillator(tmp_path, 1e-3, extrapolation="linear", stop_time=0.1))
    with pytest.raises(ValueError, match="zero-order hold only"):
        run_floor(system, tmp_path)


def test_the_floor_refuses_fmi3_fmus_by_instance(tmp_path):
    system = load_system(with_fmi3_fmus(oscillator(tmp_path, 1e-3, stop_time=0.1), tmp_path / "fmi3"))
    with pytest.raises(ValueError, match=r"instance\(s\) a, b use FMI 3.0 FMUs: the bare C master calls FMI 2.0"):
        run_floor(system, tmp_path)
    assert not (tmp_path / "fmus").exists()  # refused before extracting anything


def test_ctrl_c_reaches_python_during_a_long_native_run(tmp_path):
    """SIGINT while the C loop runs: the run stops within a chunk, writes what it recorded, exits 130."""
    out = tmp_path / "out"
    env = dict(os.environ, MROBOT_ENGINE="native")
    args = ["energy", "--stop-time", "5000", "--out", str(out), "--no-figures", "--no-progress"]
    proc = subprocess.Popen(
        runs.with_ctrl_c(runs.command(*args)),
        cwd=ROOT,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    # loading done, the C loop running: its first rows are in the file
    assert runs.wait_for(runs.rows_written(out, 11), proc, "the first rows"), proc.communicate()
    t0 = time.perf_counter()
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, (stdout, stderr)
    assert time.perf_counter() - t0 < 10.0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "interrupted" and 0 < summary["time_reached"] < 5000
    assert summary["rows"] > 10
