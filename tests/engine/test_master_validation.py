"""A malformed or inconsistent system file is refused before anything runs, with every problem
listed at once, each naming the file, the field and the offending value."""

from __future__ import annotations

import pytest

from cosim.engine.master import Master
from cosim.model.system import SYSTEMS_DIR, SystemFileError, load_system
from helpers import fmu_path
from helpers.systems import connection, counter_instance, with_fmi3_fmus, write_system

MS = 1e-3


def _problems(path, overrides=None) -> list[str]:
    with pytest.raises(SystemFileError) as info:
        load_system(path, overrides)
    assert str(path) in str(info.value)
    return info.value.problems


def _one(problems, *needles):
    hits = [p for p in problems if all(n in p for n in needles)]
    assert len(hits) == 1, f"expected one problem with {needles}, got {hits} in:\n" + "\n".join(problems)
    return hits[0]


def test_every_problem_of_a_bad_file_is_listed_with_file_field_and_value(tmp_path):
    body = (
        counter_instance("a", 2 * MS, gain=1.0, nosuch=3.0, x0="high", n_steps=1)
        + counter_instance("b", 2 * MS)
        + '\n[[instance]]\nname = "ghost"\nfmu = "NoSuchModel.fmu"\nstep = 0.002\n'
        + connection("a.n_steps", "b.u")  # Integer -> Real
        + connection("a.x", "b.y")  # to an output
        + connection("zz.x", "b.u")  # unknown instance
        + connection("a.nope", "b.u")  # unknown variable
        + connection("a.u", "b.u")  # from an input
        + connection("a.x", "b.u")
        + connection("a.t_end", "b.u")  # driven twice
    )
    path = write_system(
        tmp_path,
        body,
        stop_time=0.011,
        base_tick=MS,
        interval=3 * MS,
        record=["a.x", "b.missing"],
        algorithm="gauss_seidel",
        extrapolation="cubic",
    )
    path.write_text('algoritm = "jacobi"\n' + path.read_text() + "every = 2\n")  # typos, top and [record]
    problems = _problems(path)
    name = path.name
    assert all(p.startswith(f"{name}: ") for p in problems), problems
    _one(problems, "field 'algorithm'", "'gauss_seidel'", "gauss-seidel, jacobi")
    _one(problems, "field 'extrapolation'", "'cubic'")
    _one(problems, "field 'algoritm'", "unknown field")
    _one(problems, "record field 'every'", "unknown field")
    _one(problems, "instance[2] (ghost) field 'fmu'", "NoSuchModel.fmu", "not found", "make fmus")
    _one(problems, "instance[0] (a) field 'parameters'.nosuch", "no variable 'nosuch'")
    _one(problems, "field 'parameters'.x0", "'high'", "type Real")
    _one(problems, "field 'parameters'.n_steps", "causality 'output'")
    _one(problems, "connection[0]", "type mismatch", "a.n_steps is Integer", "b.u is Real")
    _one(problems, "connection[1] field 'to'", "b.y has causality 'output'", "can only drive an input")
    _one(problems, "connection[2] field 'from'", "'zz.x'", "unknown instance 'zz'")
    _one(problems, "connection[3] field 'from'", "'a.nope'", "no variable 'nope'")
    _one(problems, "connection[4] field 'from'", "a.u has causality 'input'", "not an output")
    _one(problems, "connection[6] field 'to'", "b.u is already driven by a.x")
    _one(problems, "record field 'variables'[1]", "'b.missing'")
    _one(problems, "record field 'interval'", "0.003", "step of a (0.002 s)")
    _one(problems, "field 'stop_time'", "0.011", "step of a")
    _one(problems, "field 'stop_time'", "0.011", "step of b")


def test_a_rate_that_is_not_a_multiple_of_the_base_tick(tmp_path):
    path = write_system(tmp_path, counter_instance("a", 0.7 * MS), stop_time=0.01, base_tick=MS, interval=MS, record=[])
    (p,) = _problems(path)
    assert "instance[0] (a) field 'step'" in p and "0.0007" in p and "not a whole multiple of base_tick" in p


def test_wrong_value_types_and_sizes(tmp_path):
    arm = fmu_path("MRobotArm")
    body = (
        f'\n[[instance]]\nname = "arm"\nfmu = "{arm}"\nstep = 0.001\n'
        'parameters = { q0 = [0.1, 0.2], "dq0[1]" = true, h_int = 1e-4 }\n'
    )
    path = write_system(tmp_path, body, stop_time=0.01, base_tick=MS, interval=MS, record=["arm.q"])
    problems = _problems(path)
    _one(problems, "parameters'.q0", "2 values", "3 elements")
    _one(problems, "parameters'.dq0[1]", "True", "type Real")
    assert len(problems) == 2


def test_command_line_overrides_are_validated_like_the_file(tmp_path):
    path = write_system(tmp_path, counter_instance("a", MS), stop_time=0.01, base_tick=MS, interval=MS, record=["a.x"])
    problems = _problems(
        path, {"parameters": {"a": {"gain": "fast"}, "nobody": {"x": 1}}, "algorithm": "newton", "steps": {"b": 0.002}}
    )
    _one(problems, "parameters'.gain", "'fast'")
    _one(problems, "command line", "--set: unknown instance 'nobody'")
    _one(problems, "command line", "--step: unknown instance 'b'")
    _one(problems, "field 'algorithm'", "'newton'")


def test_not_toml_and_missing_file(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("stop_time = = 3\n")
    (p,) = _problems(bad)
    assert "bad.toml" in p and "not valid TOML" in p
    (p,) = _problems(tmp_path / "absent.toml")
    assert "no such system file" in p


def test_shipped_system_files_are_valid_when_their_fmus_exist():
    from cosim.mrobot.scenarios import SCENARIOS

    for s in SCENARIOS.values():
        try:
            system = load_system(s.path)
        except SystemFileError as exc:  # only a not-yet-built FMU is acceptable here
            assert all("not built yet" in p for p in exc.problems), exc
            continue
        assert system.record and system.stop_ticks > 0


def test_a_recording_too_large_for_memory_is_refused_in_memory_and_streamed_to_disk(tmp_path):
    path = write_system(
        tmp_path, counter_instance("a", MS), stop_time=1e6, base_tick=MS, interval=MS, record=["a.x", "a.u_used"]
    )
    system = load_system(path)  # a valid file: streamed to a results folder, its size is the disk's affair
    with pytest.raises(SystemFileError) as info:
        Master(system)  # in memory: refused before anything runs
    (p,) = info.value.problems
    assert info.value.path == path
    assert "record field 'interval'" in p and "1000000001 rows x 2 signals" in p and "GiB" in p
    streamed = Master(system, tmp_path / "out")  # the folder's room is checked when it runs
    assert type(streamed.recorder).__name__ == "StreamRecorder"


def test_isolating_an_fmi3_instance_is_refused_before_anything_runs(tmp_path):
    path = with_fmi3_fmus(SYSTEMS_DIR / "pendulum.toml", tmp_path)
    problems = _problems(path, {"isolate": ["drive"]})
    assert problems == [
        "pendulum.toml: instance[1] (drive) field 'isolate': true: Motor8526Drive.fmu is an FMI 3.0 FMU; "
        "isolation is for FMI 2.0"
    ], problems
