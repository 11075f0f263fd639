"""Scheduled Execution with every input clock kind: TestClocks (models_src/TestClocks) run by the
master, its activation times against the ones derived here from the clock definitions alone, and
the whole run of a system file on either engine against fmpy's FMU3ScheduledExecution activated by
hand at those times."""

from __future__ import annotations

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi3 import FMU3ScheduledExecution

from cosim.api import master_for
from cosim.fmi.base import OK
from cosim.fmi.fmi3_scheduled import ScheduledInstance
from cosim.model.system import SystemFileError, load_system
from helpers import FMUS
from helpers.capabilities import description_root

FMU = FMUS / "fmi3" / "scheduled" / "TestClocks.fmu"
STOP, STEP = 2.0, 0.125
T_PERIODIC, T_TUNABLE, SHIFT_TUNABLE, T_CHANGING, DELAY, EVERY = 0.125, 0.25, 0.0625, 0.0625, 0.3125, 4
TRIGGERS = [0.3, 0.55, 1.0]
T_FIXED, SHIFT_FIXED = 0.1875, 0.125
BASE_TICK = 0.0125  # the system file's: the master's triggers fire at its ticks (0.3 is tick 24)


def expected() -> dict[str, list[float]]:
    """Every clock's activations in [0, STOP), from variables.toml's definitions."""
    periodic = [k * T_PERIODIC for k in range(round(STOP / T_PERIODIC))]
    changing, n, t = [], 1, T_CHANGING  # tick n is n*(n+1)/2 * T_changing
    while t < STOP:
        changing.append(t)
        n += 1
        t = n * (n + 1) / 2 * T_CHANGING
    return {
        "periodic_clock": periodic,
        "tunable_clock": list(np.arange(SHIFT_TUNABLE, STOP, T_TUNABLE)),
        "changing_clock": changing,
        "countdown_clock": [t + DELAY for t in periodic[::EVERY] if t + DELAY < STOP],
        "trigger_clock": TRIGGERS,
        "fixed_clock": list(np.arange(SHIFT_FIXED, STOP, T_FIXED)),
    }


def write_system(tmp_path, triggers: str) -> object:
    path = tmp_path / "clocks.toml"
    path.write_text(
        f'base_tick = {BASE_TICK}\nstop_time = {STOP}\n[[instance]]\nname = "c"\nfmu = "{FMU}"\nstep = {STEP}\n'
        f"clock_triggers = {triggers}\n"
    )
    return path


def test_every_clock_kind_is_activated_at_its_derived_times(tmp_path):
    system = load_system(write_system(tmp_path, "{ trigger_clock = [0.3, 0.55, 1.0] }"))
    spec = system.instances["c"]
    assert np.allclose(spec.clock_triggers["trigger_clock"], TRIGGERS, rtol=0, atol=1e-15)
    unzip_dir = extract(str(FMU))
    inst = ScheduledInstance("c", unzip_dir, read_model_description(str(FMU)), clock_triggers=spec.clock_triggers)
    try:
        inst.setup_and_enter_initialization(STOP)
        inst.exit_initialization()
        for k in range(round(STOP / STEP)):
            assert inst.fn["DoStep"](inst.component, k * STEP, STEP, 1) == OK, inst.log_text()
        for clock, times in expected().items():
            assert np.allclose(np.frombuffer(inst.activations[clock]), times, rtol=0, atol=1e-12), clock
    finally:
        inst.free()


def test_a_trigger_of_no_triggered_clock_is_a_system_file_error(tmp_path):
    with pytest.raises(SystemFileError, match="periodic_clock.*not a triggered input clock"):
        load_system(write_system(tmp_path, "{ periodic_clock = [0.5] }"))


# ------------------------------------------------------------------------- the whole master run
OUTPUTS = ("n_periodic", "t_periodic", "n_tunable", "t_tunable", "n_changing", "t_changing")
OUTPUTS += ("n_countdown", "t_countdown", "n_trigger", "t_trigger", "u_sum", "n_fixed", "t_fixed")


@pytest.fixture(scope="module")
def master_runs(tmp_path_factory):
    """TestClocks in a system file run by Master.run on each engine (auto: the compiled loop)."""
    path = write_system(tmp_path_factory.mktemp("clocks"), "{ trigger_clock = [0.3, 0.55, 1.0] }")
    runs = {}
    for engine in ("auto", "python", "native"):
        master = master_for(load_system(path), engine=engine)
        runs[engine] = (master.run(), master.engine_used)
    return runs


def fmpy_by_hand() -> dict[str, list[float]]:
    """fmpy's FMU3ScheduledExecution activated at the times ``expected`` derives (the clocks of one
    instant in priority order, as the standard has it), the outputs read at every communication
    point: what the master's run must record."""
    md = read_model_description(str(FMU))
    clocks = {c.get("name"): (int(c.get("valueReference")), int(c.get("priority"))) for c in _clock_elements()}
    times = {**expected(), "trigger_clock": [round(t / BASE_TICK) * BASE_TICK for t in TRIGGERS]}  # on the base tick
    activations = sorted((t, clocks[name][1], clocks[name][0]) for name, at in times.items() for t in at)
    vrs = {v.name: v.valueReference for v in md.modelVariables}
    fmu = FMU3ScheduledExecution(
        guid=md.guid, unzipDirectory=extract(str(FMU)), modelIdentifier=md.scheduledExecution.modelIdentifier
    )
    fmu.instantiate()
    try:
        fmu.enterInitializationMode(startTime=0.0, stopTime=STOP)
        fmu.exitInitializationMode()
        rows: dict[str, list[float]] = {name: [] for name in OUTPUTS}
        pending = list(activations)
        for k in range(round(STOP / STEP) + 1):
            while pending and pending[0][0] < k * STEP - 1e-12:  # activations in [t - h, t)
                t, _, vr = pending.pop(0)
                fmu.activateModelPartition(vr, t)
            for name in OUTPUTS:
                get = fmu.getFloat64 if name.startswith(("t_", "u_")) else fmu.getInt32
                rows[name].append(get([vrs[name]])[0])
        return rows
    finally:
        fmu.terminate()
        fmu.freeInstance()


def _clock_elements():
    return [v for v in description_root(FMU).find("ModelVariables") if v.tag == "Clock"]


def test_master_run_of_every_clock_kind_equals_fmpy_activated_by_hand_on_either_engine(master_runs):
    """The whole run (system file, Master.run, recording) on either engine: the outputs at every
    communication point those of fmpy's FMU3ScheduledExecution activated at the derived times;
    engine "auto" takes the compiled loop, which calls the scheduler (this build refuses
    fmi3DoStep: a call would fail the run) and gives the Python loop's bits."""
    reference = fmpy_by_hand()
    python, _ = master_runs["python"]
    assert python.status == "complete" and len(python.time) == round(STOP / STEP) + 1
    for name in OUTPUTS:
        assert np.array_equal(python[f"c.{name}"], reference[name]), name
    assert master_runs["auto"][1] == master_runs["native"][1] == "native"
    for engine in ("auto", "native"):
        result, _ = master_runs[engine]
        assert result.status == "complete"
        assert all(np.array_equal(result[k], python[k]) for k in python.table), engine
    assert max(python["c.n_countdown"]) > 0 and max(python["c.n_trigger"]) == len(TRIGGERS)
