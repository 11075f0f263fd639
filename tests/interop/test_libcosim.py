"""Each shipped FMU accepts what other importers do, tested in fmpy (controlled, one behaviour at a
time) and in libcosim itself (all of them at once, as a real importer does them):

- start values set again in initialization mode (libcosim sets them before
  fmi2EnterInitializationMode and the values may be set again after it);
- logging on with every category, including the verbose per-call one;
- no stop time in fmi2SetupExperiment;
- fmi2Instantiate on one thread and every later call on another (libcosim's worker pool);
- and each FMU alone in libcosim gives what fmpy's simulate_fmu gives.

The "same results" checks are bitwise where the two runs make the same FMI calls with the same
arguments (threads, logging, re-set start values), and 1e-9 between libcosim and fmpy, whose step
sizes differ in the last bit (libcosim passes h = t(n+1) - t(n) from integer nanoseconds).
"""

from __future__ import annotations

import concurrent.futures
import re
import subprocess
import sys

import numpy as np
import pytest
from fmpy import read_model_description, simulate_fmu

from analysis.interop import libcosim_runner as lc
from helpers import ROOT, fmu_path
from helpers.fmu_harness import Slave

MODELS = sorted(
    p.parent.name for p in (ROOT / "models_src").glob("*/variables.toml") if not p.parent.name.startswith("Test")
)
N_STEPS = 300


def step_size(md) -> float:
    return float(md.defaultExperiment.stepSize)


def drive_inputs(slave) -> None:
    """Every Real input away from its start value, so the run exercises the model."""
    for v in slave.md.modelVariables:
        if v.causality == "input" and v.type == "Real":
            x = float(v.start or 0.0)
            slave.fmu.setReal([v.valueReference], [x + 0.05 * (1.0 + abs(x))])


def outputs(md):
    return [v for v in md.modelVariables if v.causality == "output" and v.type == "Real"]


def run_steps(slave, n: int, t0: float = 0.0) -> np.ndarray:
    """n doSteps of the default step; the Real outputs after each, as an (n, m) array."""
    h = step_size(slave.md)
    vrs = [v.valueReference for v in outputs(slave.md)]
    rows = []
    for k in range(n):
        slave.fmu.doStep(t0 + k * h, h)
        rows.append(slave.fmu.getReal(vrs))
    return np.array(rows)


def reference_run(path) -> np.ndarray:
    slave = Slave(path)
    try:
        slave.initialize()
        drive_inputs(slave)
        return run_steps(slave, N_STEPS)
    finally:
        slave.close()


@pytest.fixture(scope="module", params=MODELS)
def model(request):
    path = fmu_path(request.param)
    return request.param, path, reference_run(path)


def _other(v):
    if v.type == "Boolean":
        return str(v.start).lower() not in ("true", "1")
    x = float(v.start or 0.0)
    y = int(x) + 1 if v.type == "Integer" else x + 0.05 * (1.0 + abs(x))
    if v.max is not None and y > float(v.max):
        y = type(y)(2 * x - y)
    if v.min is not None and y < float(v.min):
        y = type(y)(float(v.min))
    return y


def _set(slave, v, value) -> None:
    {"Real": slave.fmu.setReal, "Integer": slave.fmu.setInteger, "Boolean": slave.fmu.setBoolean}[v.type](
        [v.valueReference], [value]
    )


def _start(v):
    if v.type == "Boolean":
        return str(v.start).lower() in ("true", "1")
    return int(v.start) if v.type == "Integer" else float(v.start)


def test_start_values_set_again_in_initialization_mode_count_last(model):
    """Every parameter and input is set to another value when instantiated, then to its start value
    again in initialization mode (as an importer re-applying an SSP would): the run equals the
    default run bitwise, so the second value is the one used and nothing of the first remains."""
    _, path, reference = model
    slave = Slave(path)
    try:
        settable = [
            v
            for v in slave.md.modelVariables
            if v.causality in ("parameter", "input")
            and v.type in ("Real", "Integer", "Boolean")
            and v.start is not None
        ]
        for v in settable:
            _set(slave, v, _other(v))
        slave.fmu.setupExperiment(startTime=0.0)
        slave.fmu.enterInitializationMode()
        for v in settable:
            _set(slave, v, _start(v))
        slave.fmu.exitInitializationMode()
        drive_inputs(slave)
        again = run_steps(slave, N_STEPS)
    finally:
        slave.close()
    assert np.array_equal(again, reference)


def test_logging_on_with_every_category_changes_nothing_but_the_log(model):
    _, path, reference = model
    slave = Slave(path, logging_on=True)
    try:
        categories = list(slave.md.logCategories and [c.name for c in slave.md.logCategories])
        assert categories, "the FMU lists its log categories"
        slave.fmu.setDebugLogging(True, categories)
        slave.initialize()
        drive_inputs(slave)
        logged = run_steps(slave, N_STEPS)
    finally:
        slave.close()
    assert np.array_equal(logged, reference)
    assert len(slave.log) >= N_STEPS, "logCalls should log each call"
    assert not slave.errors(), slave.errors()[:3]


def test_no_stop_time_and_steps_past_the_default_experiment(model):
    """fmi2SetupExperiment without a stop time (libcosim's default), starting just before the
    DefaultExperiment stopTime and stepping past it: every step is accepted, outputs stay finite."""
    _, path, _ = model
    slave = Slave(path)
    try:
        md = slave.md
        t0 = float(md.defaultExperiment.stopTime) - 50 * step_size(md)
        slave.fmu.setupExperiment(tolerance=None, startTime=t0, stopTime=None)
        slave.fmu.enterInitializationMode()
        slave.fmu.exitInitializationMode()
        rows = run_steps(slave, 100, t0)
    finally:
        slave.close()
    assert np.all(np.isfinite(rows))
    assert not slave.errors(), slave.errors()[:3]


def test_instantiate_on_one_thread_and_step_on_another(model):
    _, path, reference = model
    slave = Slave(path)  # instantiated here, on the test's thread
    try:
        with concurrent.futures.ThreadPoolExecutor(max_workers=1) as pool:
            pool.submit(slave.initialize).result()
            pool.submit(drive_inputs, slave).result()
            other_thread = pool.submit(run_steps, slave, N_STEPS).result()
    finally:
        slave.close()
    assert np.array_equal(other_thread, reference)


@pytest.mark.external
def test_each_fmu_alone_in_libcosim_equals_fmpy_simulate_fmu(model):
    name, path, _ = model
    md = read_model_description(str(path))
    h = step_size(md)
    stop = 200 * h
    starts = {
        v.name: float(v.start or 0.0) + 0.05 * (1.0 + abs(float(v.start or 0.0)))
        for v in md.modelVariables
        if v.causality == "input" and v.type == "Real"
    }
    ours = simulate_fmu(str(path), stop_time=stop, step_size=h, output_interval=h, start_values=starts)
    theirs = lc.run_fmus([lc.Component(name, path, starts)], [], h, stop, {name: [v.name for v in outputs(md)]})
    t = theirs[name]["time"]
    assert len(t) == len(ours) and np.allclose(t, ours["time"], rtol=0, atol=1e-12)
    diffs = {v.name: float(np.max(np.abs(ours[v.name] - theirs[name][v.name]))) for v in outputs(md)}
    assert max(diffs.values()) <= 1e-9, diffs
    assert any(np.ptp(ours[v.name]) > 0 for v in outputs(md)), "the run should move some output"


SCRIPT = """
import sys
sys.path.insert(0, {root!r})
from analysis.interop import libcosim_runner as lc
lc.set_log_level("trace")
lc.run_fmus([lc.Component("x", {fmu!r})], [], {h!r}, {stop!r}, {{}})
"""


@pytest.mark.external
def test_libcosim_instantiates_on_one_thread_steps_on_another_and_logs(tmp_path):
    """libcosim itself, with its own log at trace: the FMU's messages reach it (logging is on), the
    instantiation happens on one thread and initialization and stepping on a worker thread, and
    nothing is logged at warning or error."""
    path = fmu_path("MRobotArm")
    code = SCRIPT.format(root=str(ROOT), fmu=str(path), h=2e-4, stop=0.02)
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-2000:]
    lines = r.stdout.splitlines() + r.stderr.splitlines()
    thread = {}
    for line in lines:
        m = re.match(r"\[[^\]]+\] \[(0x[0-9a-f]+)\] \[(\w+)\]\s+(.*)", line)
        if m:
            tid, level, text = m.groups()
            assert level not in ("warning", "error", "fatal"), line
            if "instantiated MRobotArm" in text:
                thread["instantiate"] = tid
            if "initialized at t = 0" in text:  # the FMU's own logEvents line: logging reached libcosim
                thread["initialize"] = tid
    assert set(thread) == {"instantiate", "initialize"}, "\n".join(lines[-30:])
    assert thread["instantiate"] != thread["initialize"]


@pytest.mark.external
def test_an_fmu_failing_in_libcosim_is_reported_with_its_own_message():
    """The FMU's log line reaches the user through libcosim's error (instance name and reason)."""
    comp = lc.Component("counter", fmu_path("TestCounter"), {"fail_at": 0.005})
    with pytest.raises(lc.LibcosimError, match=r"counter: Model error: .*fail_at = 0\.005"):
        lc.run_fmus([comp], [], 1e-3, 0.01, {"counter": ["x"]})
