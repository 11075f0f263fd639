"""Crash isolation: with an instance ``isolate = true`` the compiled loop runs in a process of its
own (cosim/engine/isolated_run.py), the Python loop puts each isolated instance in a worker process
of its own (cosim/fmi/isolation.py).

Isolated, an FMU gives bitwise the results it gives in process; when it crashes, the run stops
with an error naming the instance, the call, the time and the signal, everything recorded up to
then is written, and the caller's process goes on."""

from __future__ import annotations

import json
import os
import threading

import numpy as np
import pytest

from cosim.api import run_system
from cosim.engine.master import CosimError
from cosim.fmi.isolation import PROXY, WORKER
from cosim.model.system import SystemFileError, load_named_system, load_system
from cosim.results.recorder import read_csv
from helpers import FMUS, require_built
from helpers.systems import two_crashing_instances


@pytest.fixture(autouse=True)
def built_isolation():
    require_built(PROXY)
    require_built(WORKER)


CRASH_SYSTEM = """
name = "crash"
stop_time = 1.0
base_tick = 1e-3

[[instance]]
name = "crash"
fmu = "TestCrash.fmu"
step = 1e-3
isolate = {isolate}

[record]
interval = 1e-2
variables = ["crash.x"]
"""


HOW = {"auto": "the loop in a process of its own", "python": "a worker process per instance"}


@pytest.mark.parametrize(
    "engine, isolate",
    [("auto", ["*"]), ("auto", ["arm"]), ("python", ["*"])],  # the compiled loop (all, one), the Python loop
)
def test_isolated_instances_give_bitwise_the_in_process_results(engine, isolate):
    systems = [load_named_system("draw_m", {"stop_time": 0.5, "isolate": iso}) for iso in ([], isolate)]
    runs = [run_system(system, engine=engine) for system in systems]
    isolated = list(systems[1].instances) if isolate == ["*"] else isolate
    assert runs[1].summary["isolation"] == {"instances": isolated, "how": HOW[engine]}
    assert runs[0].table.keys() == runs[1].table.keys()
    for name, column in runs[0].table.items():
        np.testing.assert_array_equal(column, runs[1].table[name], err_msg=name)
    assert json.dumps(runs[1].summary["coupling"]) == json.dumps(runs[0].summary["coupling"])  # NaN as NaN
    if engine == "auto":  # the compiled loop estimates the coupling by default: the history comes over
        assert runs[1].coupling.connections == runs[0].coupling.connections
        for mine, theirs in zip(runs[1].coupling.residual_trace(), runs[0].coupling.residual_trace()):
            np.testing.assert_array_equal(mine, theirs)


@pytest.mark.parametrize("engine", ["auto", "python"])
def test_a_crashing_isolated_fmu_is_a_clear_error_and_the_results_are_kept(tmp_path, monkeypatch, engine):
    path = tmp_path / "crash.toml"
    path.write_text(CRASH_SYSTEM.format(isolate="true"))
    monkeypatch.setenv("MROBOT_TEST_CRASH_AT", "0.3")  # the isolated process inherits it; this one never steps the FMU
    out = tmp_path / "out"
    with pytest.raises(CosimError) as info:
        run_system(load_system(path), out, engine=engine)
    msg = str(info.value)
    assert "instance 'crash'" in msg and "fmi2DoStep" in msg and "fmi2Fatal" in msg, msg
    assert "died of signal 11" in msg, msg  # SIGSEGV, named
    assert "crashing on purpose" in msg, msg  # the FMU's own last log line, sent before it died
    assert info.value.cause.time == pytest.approx(0.3)  # the step from 0.3 s passes 0.3 s
    table = read_csv(out / "signals.csv")
    np.testing.assert_allclose(table["time"], np.arange(31) * 1e-2, atol=1e-12)  # 0 .. 0.3 s, every row
    np.testing.assert_allclose(table["crash.x"], table["time"], atol=1e-12)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "failed" and "signal 11" in summary["error"]
    assert summary["isolation"]["how"] == HOW[engine]


LONG_CRASH_SYSTEM = """
name = "crash"
stop_time = 20.0
base_tick = 1e-3

[[instance]]
name = "crash"
fmu = "TestCrash.fmu"
step = 1e-3
isolate = true

[record]
interval = 1e-3
variables = ["crash.x", "crash.u"]
"""


def test_the_callers_process_survives_and_the_recording_in_memory_is_complete(tmp_path, monkeypatch):
    """A crash 12 s into a run recorded in memory: 12001 rows, more than a chunk holds, so some rows
    reach this process as chunks of the running loop and the rest from the crash handler's spill;
    every one is in the result the error carries, no process is left behind, and this process
    runs the system again."""
    path = tmp_path / "crash.toml"
    path.write_text(LONG_CRASH_SYSTEM)
    monkeypatch.setenv("MROBOT_TEST_CRASH_AT", "12")
    pid, children = os.getpid(), _children()
    with pytest.raises(CosimError) as info:
        run_system(load_system(path))  # no results folder: the rows are only in this process
    assert os.getpid() == pid and _children() == children
    assert "instance 'crash'" in str(info.value) and "died of signal 11" in str(info.value)
    assert info.value.cause.time == pytest.approx(12.0)
    table = info.value.result.table
    assert info.value.result.status == "failed" and len(table["time"]) == 12001
    np.testing.assert_allclose(table["time"], np.arange(12001) * 1e-3, atol=1e-9)
    np.testing.assert_allclose(table["crash.x"], table["time"], atol=1e-9)
    monkeypatch.setenv("MROBOT_TEST_CRASH_AT", "100")  # past the stop: this time it runs to the end
    again = run_system(load_system(path))
    assert again.status == "complete" and len(again.time) == 20001


def test_a_crash_on_the_loops_threads_names_the_instances_stepping_there(tmp_path, monkeypatch):
    """Two independent instances step at once on the compiled loop's threads: which one was in its
    call when the process died is not known, so both are named, with their log lines."""
    from cosim.engine import native_loop
    from cosim.engine.native_loop import PoolOrSerial

    path = tmp_path / "crash.toml"
    path.write_text(two_crashing_instances(isolate_first=True))
    monkeypatch.setenv("MROBOT_TEST_CRASH_AT", "0.3")
    monkeypatch.setattr(PoolOrSerial, "on_pool", lambda self: True)  # every tick on the threads (the child's too)
    # one group: the pool steps both at each tick (as groups, the tick in the shared state is the call's start)
    monkeypatch.setattr(native_loop, "instance_groups", lambda n, pairs: [list(range(n))])
    with pytest.raises(CosimError) as info:
        run_system(load_system(path), tmp_path / "out")
    msg = str(info.value)
    assert "one of 'c1', 'c2' (on the loop's threads)" in msg and "died of signal 11" in msg, msg
    assert "crashing on purpose" in msg and info.value.cause.time == pytest.approx(0.3)
    table = read_csv(tmp_path / "out" / "signals.csv")
    np.testing.assert_allclose(table["time"], np.arange(31) * 1e-2, atol=1e-12)


def test_a_crash_while_groups_run_names_the_crashing_instance_its_call_and_time(tmp_path, monkeypatch):
    """The two instances share nothing, so they run as groups, each many periods per wake-up of the
    pool: the crashing thread's handler finds its group, and the report names that instance alone,
    its fmi2DoStep and the time of its step, not the time the loop's call began at."""
    from cosim.engine.native_loop import PoolOrSerial

    path = tmp_path / "crash.toml"
    path.write_text(two_crashing_instances(isolate_first=True))
    monkeypatch.setenv("MROBOT_TEST_CRASH_AT", "0.3")
    monkeypatch.setattr(PoolOrSerial, "on_pool", lambda self: True)  # the groups on the threads (the child's too)
    with pytest.raises(CosimError) as info:
        run_system(load_system(path), tmp_path / "out")
    cause, msg = info.value.cause, str(info.value)
    assert cause.instance in ("c1", "c2") and "on the loop's threads" not in msg, msg
    assert cause.function == "fmi2DoStep" and "died of signal 11" in msg, msg
    assert cause.time == pytest.approx(0.3, abs=1.5e-3), msg  # the step that crashes starts at 0.3 s


def test_a_resumed_isolated_run_that_crashes_keeps_the_rows_from_where_it_resumed(tmp_path, monkeypatch):
    """Resumed at a checkpoint, the rows the crash handler saves continue the resumed ones: row k at
    k ms, none lost or doubled, none made up before the checkpoint's. (TestCrash keeps its crash
    time in its state: the resumed run crashes where the first one did.)"""
    from cosim.api import master_for
    from cosim.engine.checkpoint import Checkpoint

    path = tmp_path / "crash.toml"
    path.write_text(LONG_CRASH_SYSTEM.replace("isolate = true", "isolate = true\n\n[checkpoint]\ninterval = 1.0"))
    out = tmp_path / "out"
    monkeypatch.setenv("MROBOT_TEST_CRASH_AT", "5.5")
    with pytest.raises(CosimError) as first:
        run_system(load_system(path), out)
    crashed_at = first.value.cause.time
    checkpoint = Checkpoint.load(out)
    assert 0 < checkpoint.time <= 5.0 and crashed_at == pytest.approx(5.5, abs=2e-3)
    with pytest.raises(CosimError) as info:
        master_for(load_system(path), out, progress=False, resume=checkpoint).run()
    assert info.value.cause.time == crashed_at and "died of signal 11" in str(info.value)
    table = read_csv(out / "signals.csv")
    np.testing.assert_allclose(table["time"], np.arange(round(crashed_at / 1e-3) + 1) * 1e-3, atol=1e-9)
    np.testing.assert_allclose(table["crash.x"], table["time"], atol=1e-9)


def _children() -> set[int]:
    """The processes whose parent is this one."""
    return {pid for pid, parent in _parents().items() if parent == os.getpid()}


TYPED_SYSTEM = """
name = "typed"
stop_time = 0.05
base_tick = 1e-3

[[instance]]
name = "a"
fmu = "{types}"
step = 1e-3

[[instance]]
name = "c"
fmu = "{counter}"
step = 1e-3
isolate = {isolate}

[record]
interval = 1e-3
variables = ["a.y_String", "a.y_Binary", "a.y_Boolean", "a.y_Int64", "a.y_UInt8", "c.x"]
"""


def test_typed_and_text_columns_come_over_from_the_isolated_loop_as_in_process(tmp_path):
    """Every recorded type (a String's and a Binary's values are Python objects) reaches the
    caller's process from the isolated loop as the run in process records it."""
    tables = []
    for isolate in ("false", "true"):
        path = tmp_path / f"typed-{isolate}.toml"
        path.write_text(
            TYPED_SYSTEM.format(
                types=FMUS / "fmi3" / "TestTypes.fmu", counter=FMUS / "TestCounter.fmu", isolate=isolate
            )
        )
        result = run_system(load_system(path), tmp_path / f"out-{isolate}")
        assert (result.summary["isolation"] is not None) == (isolate == "true")
        tables.append(result.table)
    assert tables[0].keys() == tables[1].keys()
    for name, column in tables[0].items():
        assert column.dtype == tables[1][name].dtype and list(column) == list(tables[1][name]), name
    assert all(tables[1]["a.y_String"]) and all(tables[1]["a.y_Binary"])  # the FMU's values, not blanks


def test_beside_another_thread_each_isolated_instance_has_a_worker_and_the_run_says_why():
    """A fork beside a running thread could leave the child a lock that thread holds: the run
    falls back to a worker process per instance, warns naming the thread, and gives the same rows."""
    reference = run_system(load_named_system("pendulum", {"stop_time": 0.1, "isolate": ["*"]}))
    release = threading.Event()
    thread = threading.Thread(target=release.wait, name="a-callers-thread")
    thread.start()
    try:
        with pytest.warns(UserWarning, match="threads a-callers-thread are running"):
            beside = run_system(load_named_system("pendulum", {"stop_time": 0.1, "isolate": ["*"]}))
    finally:
        release.set()
        thread.join()
    assert reference.summary["isolation"]["how"] == HOW["auto"]
    assert beside.summary["isolation"]["how"] == HOW["python"] and beside.summary["engine"] == "native"
    for name, column in reference.table.items():
        np.testing.assert_array_equal(column, beside.table[name], err_msg=name)


def test_dasks_idle_offload_thread_does_not_keep_the_loop_from_its_own_process():
    """A process that once had a Dask client (a notebook that ran a sweep; the suite's sweep tests)
    keeps dask.distributed's offload executor thread for good: an idle pool the child never uses,
    so the loop still runs in a process of its own, with the in-process rows."""
    import distributed.utils

    distributed.utils._offload_executor.submit(lambda: None).result()  # the thread Dask starts
    assert any(t.name.startswith("Dask-Offload") for t in threading.enumerate())
    run = run_system(load_named_system("pendulum", {"stop_time": 0.1, "isolate": ["*"]}))
    assert run.summary["isolation"]["how"] == HOW["auto"]
    in_process = run_system(load_named_system("pendulum", {"stop_time": 0.1}))
    for name, column in in_process.table.items():
        np.testing.assert_array_equal(column, run.table[name], err_msg=name)


def test_isolate_must_be_true_or_false(tmp_path):
    path = tmp_path / "crash.toml"
    path.write_text(CRASH_SYSTEM.format(isolate='"yes"'))
    with pytest.raises(SystemFileError) as info:
        load_system(path)
    assert "instance[0] (crash) field 'isolate'" in str(info.value) and "'yes'" in str(info.value)


def test_an_unknown_instance_to_isolate_is_named(tmp_path):
    with pytest.raises(SystemFileError) as info:
        load_named_system("pendulum", {"isolate": ["nope"]})
    assert "--isolate: unknown instance 'nope'" in str(info.value)


@pytest.mark.parametrize("engine", ["auto", "python"])
def test_the_isolated_process_never_outlives_the_run(engine):
    before, children = _workers(), _children()
    run_system(load_named_system("pendulum", {"stop_time": 0.1, "isolate": ["*"]}), engine=engine)
    assert _workers() == before and _children() == children


def _workers() -> set[int]:
    """The isolation workers descending from this process (another test process's, running beside
    this one under pytest-xdist, are not this run's)."""
    parents, pids = _parents(), set()
    for proc in parents:
        try:
            if os.readlink(f"/proc/{proc}/exe") == str(WORKER.resolve()) and _descends_from_this(proc, parents):
                pids.add(proc)
        except OSError:
            pass
    return pids


def _parents() -> dict[int, int]:
    """Every process's parent, from /proc."""
    found = {}
    for proc in os.listdir("/proc"):
        if proc.isdigit():
            try:
                with open(f"/proc/{proc}/stat") as f:
                    found[int(proc)] = int(f.read().rsplit(")", 1)[1].split()[1])
            except (OSError, ValueError, IndexError):
                continue
    return found


def _descends_from_this(pid: int, parents: dict[int, int]) -> bool:
    while pid > 1:
        pid = parents.get(pid, 0)
        if pid == os.getpid():
            return True
    return False


def _status_answers(unzip_dir, model_identifier: str, md) -> list:
    """TestCounter after one 1 ms step: each status inquiry's status and value, read through the raw
    entry points (fmpy's wrappers raise on the fmi2Discard of a kind the FMU does not report)."""
    from ctypes import byref, c_double, c_int

    from fmpy.fmi2 import FMU2Slave

    fmu = FMU2Slave(guid=md.guid, unzipDirectory=str(unzip_dir), modelIdentifier=model_identifier, instanceName="s")
    fmu.instantiate()
    try:
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        fmu.doStep(0.0, 1e-3)
        answers = []
        for getter, kind, value in (
            (fmu.dll.fmi2GetStatus, 0, c_int(-1)),  # fmi2DoStepStatus
            (fmu.dll.fmi2GetRealStatus, 2, c_double(-1.0)),  # fmi2LastSuccessfulTime
            (fmu.dll.fmi2GetIntegerStatus, 1, c_int(-1)),  # fmi2PendingStatus
            (fmu.dll.fmi2GetBooleanStatus, 3, c_int(-1)),  # fmi2Terminated
        ):
            status = getter(fmu.component, kind, byref(value))
            answers.append((status, value.value if status == 0 else None))
        return answers
    finally:
        fmu.terminate()
        fmu.freeInstance()


def test_status_inquiries_of_an_isolated_fmu_are_its_own(tmp_path):
    """Each of fmi2GetStatus, fmi2GetRealStatus, fmi2GetIntegerStatus and fmi2GetBooleanStatus
    through the worker gives the status and value the FMU gives in process."""
    from fmpy import extract, read_model_description

    from cosim.fmi.isolation import isolated_copy

    path = FMUS / "TestCounter.fmu"
    md = read_model_description(path)
    model_identifier = md.coSimulation.modelIdentifier
    unzip_dir = extract(path, unzipdir=tmp_path / "fmu")
    in_process = _status_answers(unzip_dir, model_identifier, md)
    isolated = _status_answers(isolated_copy(unzip_dir, model_identifier, tmp_path / "isolated"), model_identifier, md)
    assert in_process == [(2, None), (0, 1e-3), (2, None), (0, 0)]  # fmi2Discard: the kinds it has no answer to
    assert isolated == in_process


def _counter_copies(tmp_path):
    """TestCounter unzipped, and an isolated copy of it: (unzip_dir, isolated_dir, md)."""
    from fmpy import extract, read_model_description

    from cosim.fmi.isolation import isolated_copy

    path = FMUS / "TestCounter.fmu"
    md = read_model_description(path)
    unzip_dir = extract(path, unzipdir=tmp_path / "fmu")
    return unzip_dir, isolated_copy(unzip_dir, md.coSimulation.modelIdentifier, tmp_path / "isolated"), md


def _stepping(unzip_dir, md, script):
    """TestCounter initialized, then `script(slave, real_get, real_set)` with the raw entry points;
    its answers, and the instance's log lines."""
    from ctypes import c_double, c_uint

    from cosim.fmi.fmi2 import Slave

    slave = Slave(str(unzip_dir), md, "c")
    raw, comp = slave.raw, slave.component

    def get(names):
        vrs, out = (c_uint * len(names))(*slave.vrs(names)), (c_double * len(names))()
        return raw.fmi2GetReal(comp, vrs, len(names), out), list(out)

    def set_(names, values):
        return raw.fmi2SetReal(
            comp, (c_uint * len(names))(*slave.vrs(names)), len(names), (c_double * len(names))(*values)
        )

    try:
        assert raw.fmi2SetupExperiment(comp, 0, 0.0, 0.0, 0, 0.0) == 0
        assert raw.fmi2EnterInitializationMode(comp) == 0 and raw.fmi2ExitInitializationMode(comp) == 0
        return script(slave, get, set_), [line.message for line in slave.log]
    finally:
        slave.free()


def test_gets_after_a_step_are_the_fmus_answers_even_when_an_input_changes_between(tmp_path):
    """The proxy answers a Get after a step from what the worker read right after it, and defers a
    Set to the next call: every answer, the direct-feedthrough output's after a Set too, is the one
    the FMU gives in process, bit for bit."""
    unzip_dir, isolated, md = _counter_copies(tmp_path)

    def script(slave, get, set_):
        answers, t, h = [], 0.0, 1e-3
        for k in range(5):
            answers.append(set_(["u"], [0.1 * (k + 1)]))
            answers.append(slave.raw.fmi2DoStep(slave.component, t, h, 1))
            answers += [get(["x", "y", "u"]), get(["x"]), get(["x", "y", "u"])]  # learnt, then answered
            answers += [set_(["u"], [7.0 + k]), get(["u"]), get(["x", "y", "u"])]  # the Set is seen
            t += h
        return answers

    in_process, isolated_answers = _stepping(unzip_dir, md, script)[0], _stepping(isolated, md, script)[0]
    assert isolated_answers == in_process
    assert in_process[-1] == (0, [in_process[-6][1][0], 0.5, 11.0])  # x and y of the step, the u just set


def test_a_deferred_set_that_fails_stops_the_next_call_and_is_named(tmp_path):
    """Once the instance steps, a Set travels with the next call: when the FMU refuses it, that call
    returns the Set's status and does not happen, and a log line names the Set (in process the Set
    itself returns it)."""
    unzip_dir, isolated, md = _counter_copies(tmp_path)

    def script(slave, get, set_):
        assert slave.raw.fmi2DoStep(slave.component, 0.0, 1e-3, 1) == 0
        refused = set_(["x"], [5.0])  # an output: not settable while stepping
        return refused, slave.raw.fmi2DoStep(slave.component, 1e-3, 1e-3, 1), get(["t_end"])

    (refused, step, t_end), _ = _stepping(unzip_dir, md, script)
    assert refused == 3 and step == 0 and t_end == (0, [2e-3])  # fmi2Error from the Set, in process
    (refused, step, t_end), log = _stepping(isolated, md, script)
    assert refused == 0 and step == 3 and t_end == (0, [1e-3])  # the step was not made
    assert "fmi2SetReal, deferred until fmi2DoStep, returned fmi2Error: fmi2DoStep was not made" in log, log
    assert any("cannot be set" in line for line in log), log  # the FMU's own reason, replayed
