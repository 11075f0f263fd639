"""Inputs from files (cosim/model/input_files.py, cosim/engine/file_inputs.py): at each communication
point of the instance, before its step, a continuous input takes the file's value interpolated
linearly between the rows around it, a discrete one (Integer, Boolean, the FMI 3.0 integers) the
value of the last row at or before it, the right limit at a time given twice. The expected values
here are worked out by hand from the rows; both loops give them, bitwise equal to each other.

What a recorded input shows: a row at t_n is sampled before the SET at t_n, so it holds what was
set at the previous communication point t_(n-1) (at t_0 the value set in initialization mode).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.io import savemat

import cosim.engine.native_loop as native
from cosim.api import master_for, run_system
from cosim.engine.checkpoint import ResumeError
from cosim.model.system import SystemFileError, load_system
from helpers import fmu_path
from helpers.resume import interrupted, same_tables
from helpers.runs import bits
from helpers.systems import connection, counter_instance, write_system

ENGINES = ["python"] + (["native"] if native.library() is not None else [])
H = 0.1  # s: the base tick and every step here

# u continuous, k_in and b_in discrete; a discontinuity at 0.25 s, between communication points
ROWS = '"time","u","k_in","b_in"\n0.0,0.0,1,0\n0.25,1.0,2,0\n0.25,5.0,3,1\n1.0,2.0,3,1\n'
# the file at the communication points 0, 0.1, ..., 0.9 s, by hand: before 0.25 s u = 4 t and k = 1
# (k = 2 only on the left limit's row, which no communication point reaches); after it
# u = 5 - 3 (t - 0.25) / 0.75 and k = 3, b = 1
U_SET = [0.0, 0.4, 0.8, 4.8, 4.4, 4.0, 3.6, 3.2, 2.8, 2.4]
K_SET = [1, 1, 1, 3, 3, 3, 3, 3, 3, 3]
B_SET = [0, 0, 0, 1, 1, 1, 1, 1, 1, 1]


def recorded(values_set: list) -> np.ndarray:
    """What the recording at t = 0, 0.1, ..., 1 s holds of an input set at 0, 0.1, ..., 0.9 s."""
    return np.array([values_set[0], *values_set])


def counter_system(tmp_path, rows: str = ROWS, extra: str = "", name: str = "c", **options):
    (tmp_path / "c_in.csv").write_text(rows)
    body = counter_instance(name, H) + f'\n[[input_file]]\npath = "{tmp_path / "c_in.csv"}"\ninstance = "{name}"\n'
    record = [f"{name}.{v}" for v in ("u", "k_in", "b_in", "u_used", "k_out", "b_out", "x")]
    settings = dict(stop_time=1.0, base_tick=H, record=record, interval=H)
    return write_system(tmp_path, body + extra, **{**settings, **options})


def run(path, engine: str):
    result = run_system(load_system(path), engine=engine)
    assert result.summary["engine"] == engine
    return result


@pytest.mark.parametrize("engine", ENGINES)
def test_continuous_inputs_interpolate_and_discrete_ones_hold(engine, tmp_path):
    result = run(counter_system(tmp_path), engine)
    np.testing.assert_allclose(result["c.u"], recorded(U_SET), rtol=0, atol=1e-15)
    np.testing.assert_array_equal(result["c.k_in"], recorded(K_SET))
    np.testing.assert_array_equal(result["c.b_in"], recorded(B_SET))
    # the FMU took them for its steps: its outputs report them, its integral x sums them
    np.testing.assert_allclose(result["c.u_used"], recorded(U_SET), rtol=0, atol=1e-15)
    np.testing.assert_array_equal(result["c.k_out"], recorded(K_SET))
    np.testing.assert_allclose(result["c.x"], np.concatenate([[0.0], np.cumsum(U_SET) * H]), rtol=1e-14, atol=1e-15)
    files = result.summary["input_files"]
    assert files[0]["columns"] == {"c.u": "linear", "c.k_in": "held", "c.b_in": "held"}


def test_the_python_and_the_compiled_loop_set_the_same_bits(tmp_path):
    if "native" not in ENGINES:
        pytest.skip("the compiled loop is not built")
    for extrapolation in ("zoh", "linear"):  # with the value history too (the file's inputs are not extrapolated)
        folder = tmp_path / extrapolation
        folder.mkdir()
        # a second counter fed from the first: file inputs beside connected ones
        extra = counter_instance("d", 2 * H) + connection("c.x", "d.u")
        path = counter_system(folder, extra=extra, extrapolation=extrapolation, interval=2 * H)
        python, compiled = run(path, "python"), run(path, "native")
        for column in python.table:
            np.testing.assert_array_equal(bits(python[column]), bits(compiled[column]), err_msg=column)


@pytest.mark.parametrize("engine", ENGINES)
def test_a_time_given_twice_on_a_tick_takes_the_right_limit(engine, tmp_path):
    # (1.1 - 0) / 0.1 = 11.000000000000002 ticks: the row is put on tick 11, so the communication
    # point of 1.1 s takes the value after the discontinuity, as the file means
    rows = '"time","k_in","u"\n0.0,1,0\n1.1,1,0\n1.1,9,0\n2.0,9,0\n'
    result = run(counter_system(tmp_path, rows, stop_time=1.5), engine)
    k = result["c.k_in"]  # rows at 0 .. 1.5 s: what was set at the communication point before
    assert list(k) == [1] * 12 + [9] * 4


@pytest.mark.parametrize("engine", ENGINES)
def test_before_the_first_row_and_after_the_last_the_end_values_hold(engine, tmp_path):
    rows = '"time","u"\n0.35,1.0\n0.55,3.0\n'
    result = run(counter_system(tmp_path, rows), engine)
    set_at = [1.0, 1.0, 1.0, 1.0, 1.0 + 2.0 * (0.05 / 0.2), 1.0 + 2.0 * (0.15 / 0.2), 3.0, 3.0, 3.0, 3.0]
    np.testing.assert_allclose(result["c.u"], recorded(set_at), rtol=0, atol=1e-14)


@pytest.mark.parametrize("engine", ENGINES)
def test_a_mat_file_and_system_level_columns(engine, tmp_path):
    t = np.array([0.0, 0.25, 0.25, 1.0])
    savemat(tmp_path / "in.mat", {"time": t, "u": np.array([0.0, 1.0, 5.0, 2.0])})
    body = counter_instance("c", H) + f'\n[[input_file]]\npath = "{tmp_path / "in.mat"}"\n'
    path = write_system(tmp_path, body, stop_time=1.0, base_tick=H, record=["c.u"], interval=H)
    with pytest.raises(SystemFileError, match=r"column 'u': names no input: without 'instance'"):
        load_system(path)  # a system-level file names "instance.input"
    savemat(tmp_path / "in.mat", {"time": t, "c.u": np.array([0.0, 1.0, 5.0, 2.0])})
    np.testing.assert_allclose(run(path, engine)["c.u"], recorded(U_SET), rtol=0, atol=1e-15)


@pytest.mark.parametrize("engine", ENGINES)
def test_fmi3_inputs_of_every_number_type_and_array_elements(engine, tmp_path):
    """Float32 interpolated and rounded to single precision, the integers, Boolean and Enumeration
    held, and an element of a 2-D array, through the FMI 3.0 functions of the loop."""
    header = '"time","u_Float32","u_Int8","u_UInt32","u_Boolean","u_Enumeration","u_matrix[2,3]"\n'
    (tmp_path / "t_in.csv").write_text(
        header + "0,0,-5,7,0,1,10\n0.5,1,-5,7,0,1,20\n0.5,1,100,4000000000,1,5,20\n1,0,100,4000000000,1,5,0\n"
    )
    body = f'\n[[instance]]\nname = "t"\nfmu = "{fmu_path("fmi3/TestTypes")}"\nstep = {H!r}\n'
    body += f'\n[[input_file]]\npath = "{tmp_path / "t_in.csv"}"\ninstance = "t"\n'
    names = ["u_Float32", "u_Int8", "u_UInt32", "u_Boolean", "u_Enumeration", "u_matrix[2,3]"]
    path = write_system(tmp_path, body, stop_time=1.0, base_tick=H, record=[f"t.{n}" for n in names], interval=H)
    result = run(path, engine)
    t_set = np.arange(10) * H
    ramp = np.where(t_set < 0.5 - 1e-9, t_set / 0.5, 1.0 - (t_set - 0.5) / 0.5)
    np.testing.assert_array_equal(result["t.u_Float32"], recorded(list(ramp.astype(np.float32))))
    after = t_set >= 0.5 - 1e-9
    np.testing.assert_array_equal(result["t.u_Int8"], recorded(list(np.where(after, 100, -5))))
    np.testing.assert_array_equal(result["t.u_UInt32"], recorded(list(np.where(after, 4000000000, 7))))
    np.testing.assert_array_equal(result["t.u_Boolean"], recorded(list(after)))
    np.testing.assert_array_equal(result["t.u_Enumeration"], recorded(list(np.where(after, 5, 1))))
    matrix = np.where(after, 20.0 - 20.0 * (t_set - 0.5) / 0.5, 10.0 + 10.0 * t_set / 0.5)
    np.testing.assert_allclose(result["t.u_matrix[2,3]"], recorded(list(matrix)), rtol=0, atol=1e-13)


@pytest.mark.parametrize(
    ("rows", "expected"),
    [
        (
            '"time","u","v"\n0,1,2\n',
            r"column 'v': names no input of c \(TestCounter.fmu\): no variable \(its inputs: u",
        ),
        ('"time","x"\n0,1\n', r"column 'x': names no input of c .*causality 'output'"),
        ('"time","u"\n0,1\n0.5,2\n0.4,3\n', r"line 4: time 0.4 s is before the previous row's 0.5 s"),
        ('"time","u"\n0,1\n0.5,abc\n', r"line 3, column 'u': 'abc' is not a number"),
        ('"time","b_in"\n0,1\n0.5,2\n', r"column 'b_in': line 3: value 2.0 is not 0 or 1"),
        ('"time","k_in"\n0,1.5\n', r"column 'k_in': line 2: value 1.5 is not a whole number"),
        ('"time","u"\n0,nan\n', r"column 'u': line 2: is not finite"),
        ('"t","u"\n0,1\n', r"the first column must be the time, named 'time'"),
        ('"time","u"\n0,1\n0,2\n0,3\n', r"line 4: time 0.0 s given three times"),
        ('"time","u","u"\n0,1,2\n', r"column 'u' given twice"),
    ],
)
def test_a_bad_file_is_named_with_its_column_and_value_before_anything_runs(rows, expected, tmp_path):
    with pytest.raises(SystemFileError, match=expected) as info:
        load_system(counter_system(tmp_path, rows))
    assert "c_in.csv" in str(info.value)


def test_every_problem_of_the_input_files_is_listed_at_once(tmp_path):
    (tmp_path / "bad.csv").write_text('"time","u","nope"\n0,1,2\n0.5,1,2\n0.4,1,2\n')
    body = counter_instance("c", H, u=1.0) + counter_instance("d", H) + connection("d.k_out", "c.k_in")
    for spec in (
        f'path = "{tmp_path / "bad.csv"}"\ninstance = "c"',
        'path = "missing.csv"',
        'path = "x.csv"\ninstance = "e"',
    ):
        body += f"\n[[input_file]]\n{spec}\n"
    (tmp_path / "k.csv").write_text('"time","c.k_in"\n0,1\n')
    body += f'\n[[input_file]]\npath = "{tmp_path / "k.csv"}"\n'
    path = write_system(tmp_path, body, stop_time=1.0, base_tick=H, record=["c.x"], interval=H)
    with pytest.raises(SystemFileError) as info:
        load_system(path)
    text = str(info.value)
    for fragment in (
        "line 4: time 0.4 s is before",
        "column 'nope': names no input",
        "column 'u': c.u is already given by its parameters",
        "input file 'missing.csv' not found",
        "field 'instance': 'e' is no instance",
        "column 'c.k_in': c.k_in is already given by the connection from d.k_out",
    ):
        assert fragment in text, fragment


def test_the_command_line_drives_a_lone_fmu_from_its_input_file(tmp_path):
    from cosim.cli import main

    (tmp_path / "TestCounter_in.csv").write_text(ROWS)
    out = tmp_path / "out"
    args = [str(fmu_path("TestCounter")), "--input", str(tmp_path / "TestCounter_in.csv"), "--out", str(out)]
    assert main([*args, "--stop-time", "1", "--no-progress"]) == 0
    assert (out / "signals.csv").is_file()
    assert main([str(fmu_path("TestCounter")), "--input", str(tmp_path / "none.csv"), "--out", str(out)]) == 2


def test_the_bare_c_master_refuses_inputs_from_files_rather_than_run_without_them(tmp_path):
    from analysis.benchmarks.plan import refuse_what_the_floor_cannot_run

    with pytest.raises(ValueError, match=r"inputs from c_in.csv: the bare C master reads no input files"):
        refuse_what_the_floor_cannot_run(load_system(counter_system(tmp_path)))


@pytest.mark.parametrize("engine", ENGINES)
def test_a_run_resumed_from_a_checkpoint_takes_the_same_inputs(engine, tmp_path):
    system = load_system(counter_system(tmp_path), {"checkpoint_interval": 0.3})
    reference = master_for(system, tmp_path / "reference", progress=False, engine=engine).run()
    checkpoint = interrupted(system, tmp_path / "out", engine, 8)
    assert checkpoint.time == pytest.approx(0.6)
    resumed = master_for(system, tmp_path / "out", progress=False, engine=engine, resume=checkpoint).run()
    same_tables(resumed.table, reference.table)
    # the checkpoint is of these inputs: another file's cannot resume it
    (tmp_path / "c_in.csv").write_text(ROWS.replace("5.0", "6.0"))
    with pytest.raises(ResumeError, match="saved by a run of another system"):
        checkpoint.check_system(load_system(system.path, {"checkpoint_interval": 0.3}))


def test_an_enumeration_value_that_is_no_item_is_refused(tmp_path):
    (tmp_path / "t_in.csv").write_text('"time","u_Enumeration"\n0,1\n0.5,4\n')  # Gear: 1, 2, 3, 5
    body = f'\n[[instance]]\nname = "t"\nfmu = "{fmu_path("fmi3/TestTypes")}"\nstep = {H!r}\n'
    body += f'\n[[input_file]]\npath = "{tmp_path / "t_in.csv"}"\ninstance = "t"\n'
    path = write_system(tmp_path, body, stop_time=1.0, base_tick=H, record=["t.y_Enumeration"], interval=H)
    with pytest.raises(SystemFileError, match=r"line 3: value 4.0 is no item value of its enumeration \(1, 2, 3, 5\)"):
        load_system(path)


def test_input_on_the_command_line_names_an_instance_or_a_file(tmp_path, monkeypatch):
    from cosim.cli import _input_file

    monkeypatch.chdir(tmp_path)
    assert _input_file("c=in.csv") == ("c", str(tmp_path / "in.csv"))  # absolute: run.json resumes anywhere
    assert _input_file("runs/a=b.csv") == (None, str(tmp_path / "runs/a=b.csv"))
    assert _input_file("in.csv") == (None, str(tmp_path / "in.csv"))
