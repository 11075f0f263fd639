"""A start time, and the defaults a newcomer's FMU needs (issue 21): ``start_time`` in a system file
and ``--start-time``, by default for a one-FMU system its FMU's default experiment's; the schedule
counts its integer ticks from it (time = start_time + k * base_tick); a system file without
[record] records every output of every instance; ``python cosim/run.py MODEL.fmu`` runs the FMU
alone over its default experiment.

Against fmpy: its simulate_fmu(start_time=...) at the same steps gives the same times bit for bit;
the values agree to the rounding of one communication time, not bitwise: fmpy steps by
h = t_(k+1) - t_k, the master by the constant step (which keeps every existing run's results
bitwise what they were), so the FMU's t + h differs by an ulp of t, and TestSignal's sine
y(t + h) by at most |y'| ulp(t) = 2 pi * 2.2e-16 (amplitude 1 at 1 Hz, t < 2 s).
"""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from fmpy import read_model_description, simulate_fmu

import cosim.engine.native_loop as native
from cosim.api import master_for
from cosim.engine.checkpoint import Checkpoint
from cosim.model.system import DEFAULT_DURATION, DEFAULT_STEPS, SystemFileError, load_system
from helpers import fmu_path, runs
from helpers.fmus import edited_fmu
from helpers.resume import interrupted, same_tables
from helpers.systems import counter_instance, write_system

ENGINES = ["python"] + (["native"] if native.library() is not None else [])
FMI = ["fmi2", "fmi3"]
START, STOP, STEP = 0.3, 1.3, 0.01  # s
# 4 ulps of t < 2 s times the sine's largest rate (see the module doc)
FMPY_TOLERANCE = 4 * 2 * np.pi * np.spacing(2.0)


def _fmu(name: str, fmi: str):
    return fmu_path(name if fmi == "fmi2" else f"fmi3/{name}")


def signal_system(tmp_path, fmi: str, header: str = f"start_time = {START!r}\n", **options):
    body = header + f'\n[[instance]]\nname = "sig"\nfmu = "{_fmu("TestSignal", fmi)}"\nstep = {STEP!r}\n'
    body += "parameters = { kind = 2 }\n"
    settings = dict(stop_time=STOP, base_tick=STEP, record=["sig.y", "sig.dy"], interval=STEP, name=f"sig_{fmi}")
    return load_system(write_system(tmp_path, body, **{**settings, **options}))


@pytest.mark.parametrize("fmi", FMI)
def test_a_run_from_a_start_time_is_fmpys_at_the_same_steps(fmi, tmp_path):
    system = signal_system(tmp_path, fmi)
    assert system.start_time == START and system.stop_ticks == round((STOP - START) / STEP)
    reference = simulate_fmu(
        str(_fmu("TestSignal", fmi)),
        start_time=START,
        stop_time=STOP,
        output_interval=STEP,
        start_values={"kind": 2},
        output=["y", "dy"],
    )
    results = {e: master_for(system, tmp_path / e, engine=e).run() for e in ENGINES}
    for r in results.values():
        assert r.status == "complete" and r.time_reached == STOP and r.summary["start_time"] == START
        np.testing.assert_array_equal(runs.bits(r.time), runs.bits(reference["time"]))
        # time = start + k * step, never accumulated
        np.testing.assert_array_equal(runs.bits(r.time), runs.bits(START + np.arange(len(r.time)) * STEP))
        for ours, theirs in (("sig.y", "y"), ("sig.dy", "dy")):
            off = np.max(np.abs(r[ours] - reference[theirs]))
            assert off <= FMPY_TOLERANCE * (2 * np.pi if theirs == "dy" else 1.0), (ours, off)
        assert np.ptp(r["sig.y"]) > 1.5, "the sine must move"
        same_tables(r.table, results["python"].table)


def test_the_start_time_is_checked_with_the_stop_time(tmp_path):
    with pytest.raises(SystemFileError) as info:
        signal_system(tmp_path, "fmi2", header='start_time = "soon"\n')
    assert any("field 'start_time': 'soon' is not a number of seconds" in p for p in info.value.problems)
    with pytest.raises(SystemFileError) as info:
        signal_system(tmp_path, "fmi2", header="start_time = 2.0\n")
    assert any("field 'stop_time': 1.3 s is not after start_time = 2.0 s" in p for p in info.value.problems)
    with pytest.raises(SystemFileError) as info:
        signal_system(tmp_path, "fmi2", header="start_time = 0.305\n")
    assert any("after start_time = 0.305 s: not a whole multiple of base_tick" in p for p in info.value.problems)


def with_default_experiment(tmp_path, fmi: str, attributes: str | None) -> str:
    """A copy of TestSignal whose <DefaultExperiment> has ``attributes`` (None: no element at all)."""
    element = f"<DefaultExperiment {attributes} />" if attributes is not None else ""
    target = tmp_path / f"TestSignal_{fmi}.fmu"
    return edited_fmu(_fmu("TestSignal", fmi), target, [(r"<DefaultExperiment[^>]*/>", element)])


@pytest.mark.parametrize("fmi", FMI)
def test_a_one_fmu_system_starts_at_its_default_experiment(fmi, tmp_path):
    fmu = with_default_experiment(tmp_path, fmi, 'startTime="0.3" stopTime="1.3" stepSize="0.01"')
    assert read_model_description(fmu).defaultExperiment.startTime == "0.3"
    body = f'[[instance]]\nname = "sig"\nfmu = "{fmu}"\nstep = {STEP!r}\nparameters = {{ kind = 2 }}\n'
    path = write_system(tmp_path, body, stop_time=STOP, base_tick=STEP, record=["sig.y"], interval=STEP)
    assert load_system(path).start_time == START
    # the file's own start time, and --start-time's, before the FMU's
    assert load_system(path, {"start_time": 0.5}).start_time == 0.5
    # two instances (or two FMUs): no single default experiment to follow
    two = body + body.replace('name = "sig"', 'name = "sig2"')
    path = write_system(tmp_path, two, stop_time=STOP, base_tick=STEP, record=["sig.y"], interval=STEP, name="two")
    assert load_system(path).start_time == 0.0


@pytest.mark.parametrize("engine", ENGINES)
def test_a_run_with_a_start_time_resumes_bitwise_from_a_checkpoint(engine, tmp_path):
    system = load_system(signal_system(tmp_path, "fmi3").path, {"checkpoint_interval": 0.25})
    reference = master_for(system, tmp_path / "reference", progress=False, engine=engine).run()
    assert reference.summary["checkpoints"]["saved"] == 3
    checkpoint = interrupted(system, tmp_path / "out", engine, 60)
    assert checkpoint.time == START + 0.5 and isinstance(checkpoint, Checkpoint)
    resumed = master_for(system, tmp_path / "out", progress=False, engine=engine, resume=checkpoint).run()
    same_tables(resumed.table, reference.table)
    assert resumed.time[0] == START


def test_without_record_every_output_of_every_instance_is_recorded(tmp_path):
    body = f'[[instance]]\nname = "sig"\nfmu = "{_fmu("TestSignal", "fmi3")}"\nstep = 0.002\n'
    body += counter_instance("count", 0.001)
    path = tmp_path / "no_record.toml"
    path.write_text(f'name = "no_record"\nstop_time = 0.02\nbase_tick = 0.001\n{body}')
    system = load_system(path)
    outputs = {
        name: [v.name for v in inst.fmu.variables.values() if v.causality == "output" and v.type != "String"]
        for name, inst in system.instances.items()
    }
    assert outputs["sig"] == ["y", "dy", "ddy"] and outputs["count"]
    assert system.record == [(name, v) for name, vs in outputs.items() for v in vs]
    assert system.record_ticks == 2  # the least common multiple of the steps
    result = master_for(system).run()
    assert list(result.table) == ["time", *(f"{i}.{v}" for i, v in system.record)]
    assert len(result.time) == 11


@pytest.mark.parametrize("fmi", FMI)
def test_a_lone_fmu_runs_over_its_default_experiment_from_the_command_line(fmi, tmp_path):
    fmu = with_default_experiment(tmp_path, fmi, 'startTime="0.3" stopTime="1.3" stepSize="0.01"')
    done = runs.run(fmu, "--out", str(tmp_path / "out"), "--no-progress", "--no-figures")
    assert done.returncode == 0, done.stderr
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["status"] == "complete"
    assert (summary["start_time"], summary["stop_time"], summary["base_tick"]) == (START, STOP, STEP)
    assert summary["columns"] == [f"TestSignal_{fmi}.{v}" for v in ("y", "dy", "ddy")]
    assert summary["rows"] == 101
    signals = np.load(tmp_path / "out" / "signals.npy")
    assert signals["time"][0] == START and signals["time"][-1] == pytest.approx(STOP, abs=1e-12)


@pytest.mark.parametrize("fmi", FMI)
def test_a_lone_fmu_without_a_default_experiment_runs_on_the_defaults(fmi, tmp_path):
    fmu = with_default_experiment(tmp_path, fmi, None)
    assert read_model_description(fmu).defaultExperiment is None
    system = load_system(fmu)
    assert (system.start_time, system.stop_time) == (0.0, DEFAULT_DURATION)
    assert system.base_tick == DEFAULT_DURATION / DEFAULT_STEPS and system.stop_ticks == DEFAULT_STEPS
    result = master_for(system).run()
    assert result.status == "complete" and len(result.time) == DEFAULT_STEPS + 1


def test_a_lone_fmu_whose_stop_is_no_whole_number_of_steps_stops_after_it(tmp_path):
    fmu = with_default_experiment(tmp_path, "fmi2", 'startTime="0" stopTime="1.005" stepSize="0.01"')
    system = load_system(fmu)
    assert system.stop_ticks == 101 and system.stop_time == pytest.approx(1.01, abs=1e-12)


def test_a_missing_fmu_is_named(tmp_path):
    with pytest.raises(SystemFileError, match="no such FMU"):
        load_system(tmp_path / "Missing.fmu")
    shutil.copy(fmu_path("TestSignal"), tmp_path / "copy.fmu")
    assert load_system(tmp_path / "copy.fmu").name == "copy"
