"""Checkpoints by default (cosim/engine/checkpoint.py's WALL_FIRST and WALL_EVERY): a run with a
results folder and no checkpoint interval saves one by the wall clock, so that ``--resume`` works
after any death; ``--no-checkpoint`` ([checkpoint] wall_clock = false) takes none.

The killed run is a process of its own (``python cosim/run.py``), started without any checkpoint
option, its first checkpoint brought sooner than WALL_FIRST by MROBOT_CHECKPOINT_WALL_FIRST (the
test's only knob: a 300 s run lasts longer than 5 s of wall time on a slow machine only), SIGKILLed
when the checkpoint file appears and resumed with ``--resume`` alone; its results are byte for
byte those of the uninterrupted run."""

from __future__ import annotations

import json

import pytest

from cosim.api import run_system
from cosim.engine.checkpoint import CHECKPOINT, WALL_EVERY, WALL_FIRST, WALL_FIRST_VARIABLE, Checkpoint
from cosim.model.system import SystemFileError, load_named_system, load_system
from helpers import runs
from helpers.resume import same_results

RUN = ("pendulum", "--stop-time", "300", "--no-video", "--no-figures", "--no-progress")


def test_the_defaults_are_a_checkpoint_after_5_s_of_wall_time_then_every_30_s():
    assert (WALL_FIRST, WALL_EVERY) == (5.0, 30.0)


def test_a_300_s_run_killed_after_its_default_checkpoint_resumes_bitwise(tmp_path):
    reference = tmp_path / "reference"
    done = runs.run(*RUN, "--out", str(reference))
    assert done.returncode == 0, done.stderr
    out = tmp_path / "killed"
    proc = runs.start(*RUN, "--out", str(out), env={WALL_FIRST_VARIABLE: "0.5"})
    assert runs.wait_for((out / CHECKPOINT).is_file, proc, "the first checkpoint"), "the run ended before it"
    assert runs.kill_9(proc, 0.0), "the run ended before it could be killed"
    at = Checkpoint.load(out).time
    assert 0 < at < 300 and runs.status(out) == "running"
    resumed = runs.run("--resume", str(out), "--no-progress")
    assert resumed.returncode == 0, resumed.stderr
    print(f"\npendulum 300 s: killed after its first default checkpoint, at {at:g} s, resumed")
    summary = json.loads((out / "summary.json").read_text())
    assert summary["resumed_from"] == at
    assert summary["checkpoints"]["wall_clock"] == {"first": WALL_FIRST, "every": WALL_EVERY}
    same_results(out, reference)


def test_a_run_takes_its_default_checkpoint_at_the_loops_first_return_after_the_wall_time(tmp_path, monkeypatch):
    monkeypatch.setenv(WALL_FIRST_VARIABLE, "0")
    result = run_system(load_named_system("pendulum", {"stop_time": 30.0}), out_dir=tmp_path, progress=False)
    assert result.summary["checkpoints"]["saved"] >= 1 and (tmp_path / CHECKPOINT).is_file()
    assert 0 < Checkpoint.load(tmp_path).time < 30.0  # at a return of the loop (a full chunk: 8.192 s)


def test_no_checkpoint_turns_them_off(tmp_path, monkeypatch):
    monkeypatch.setenv(WALL_FIRST_VARIABLE, "0")
    system = load_named_system("pendulum", {"stop_time": 30.0, "checkpoint_wall_clock": False})
    result = run_system(system, out_dir=tmp_path, progress=False)
    assert result.summary["checkpoints"] is None and not (tmp_path / CHECKPOINT).is_file()
    shown = runs.run(
        "pendulum",
        "--stop-time",
        "1",
        "--no-checkpoint",
        "--no-video",
        "--no-figures",
        "--out",
        str(tmp_path / "cli"),
        env={WALL_FIRST_VARIABLE: "0"},
    )
    assert shown.returncode == 0, shown.stderr
    assert not (tmp_path / "cli" / CHECKPOINT).is_file()


def test_without_a_results_folder_no_checkpoint_is_taken(monkeypatch):
    monkeypatch.setenv(WALL_FIRST_VARIABLE, "0")
    assert run_system(load_named_system("pendulum", {"stop_time": 1.0}), progress=False).summary["checkpoints"] is None


def test_a_wall_clock_field_that_is_not_a_boolean_is_named(tmp_path):
    path = tmp_path / "p.toml"
    text = (load_named_system("pendulum").path).read_text()
    path.write_text(text + '\n[checkpoint]\nwall_clock = "no"\n')
    with pytest.raises(SystemFileError) as info:
        load_system(path)
    assert "checkpoint field 'wall_clock'" in str(info.value) and "'no' is not true or false" in str(info.value)


def test_a_bad_first_wall_time_in_the_environment_is_named(tmp_path, monkeypatch):
    monkeypatch.setenv(WALL_FIRST_VARIABLE, "soon")
    with pytest.raises(ValueError, match=f"{WALL_FIRST_VARIABLE}='soon' is not seconds"):
        run_system(load_named_system("pendulum", {"stop_time": 1.0}), out_dir=tmp_path, progress=False)


def test_a_system_with_a_model_exchange_instance_takes_none_and_says_why(tmp_path, monkeypatch):
    """A checkpoint restarts a Model Exchange instance's solver: taken when the wall clock says, it
    would make the results depend on the machine's speed."""
    monkeypatch.setenv(WALL_FIRST_VARIABLE, "0")
    text = load_named_system("pendulum").path.read_text()
    marker = '[[instance]]\nname = "pendulum"\n'
    assert marker in text
    path = tmp_path / "pendulum_me.toml"
    path.write_text(text.replace(marker, marker + 'interface = "ModelExchange"\n'))
    result = run_system(load_system(path, {"stop_time": 30.0}), out_dir=tmp_path / "out", progress=False)
    assert not (tmp_path / "out" / CHECKPOINT).is_file()
    assert (
        result.summary["checkpoints"]["not_taken"]
        == "instance pendulum is Model Exchange (a checkpoint restarts its solver)"
    )
