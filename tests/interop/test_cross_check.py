"""An FMU in the FMI cross-check's layout (Model.fmu, Model_in.csv, Model_ref.csv, Model_ref.opt)
run as its exporter meant, ``python cosim/run.py Model.fmu --input Model_in.csv``, and checked
with ``python -m cosim.results compare RUN Model_ref.csv`` (cosim/results/compare.py).

The FMU is our TestCounter (an exact integrator of its held input that reports what it was given);
its reference is derived here from the input's rows alone: a continuous u interpolated at each
communication point t_j and held over the step, the discrete k and b held, the outputs at t_n
those of the step from t_(n-1) (u_used(t_n) = u(t_(n-1)), x(t_n) = h * sum u(t_j) for j < n).
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys

import numpy as np
import pytest

import cosim.engine.native_loop as native
from cosim.results.compare import CompareInputError, Tolerance, compare_files, compare_signals
from cosim.results.stream import write_mat
from helpers import ROOT, fmu_path
from helpers.runs import run

ENGINES = ["python"] + (["native"] if native.library() is not None else [])
H, STOP = 1e-3, 1.0  # TestCounter's default experiment
INPUT_ROWS = [(0.0, 0.0, 1, 0), (0.25, 0.5, 2, 0), (0.5, 1.0, 2, 0), (0.5, 3.0, 7, 1), (1.0, -1.0, 7, 1)]
OPT = "StartTime, 0.0\nStopTime, 1.0\nStepSize, 0.001\nRelTol, 1e-9\nAbsTol, 1e-12\n"


def u_of(t: float) -> float:
    """The input file's u at t: 2 t up to the jump at 0.5 s, then 3 - 8 (t - 0.5) (the right limit)."""
    return 2.0 * t if t < 0.5 - 1e-12 else 3.0 - 8.0 * (t - 0.5)


def k_of(t: float) -> int:
    return 1 if t < 0.25 - 1e-12 else 2 if t < 0.5 - 1e-12 else 7


def reference_rows() -> list[tuple]:
    """time, u_used, y, k_out, b_out, x at every 5th communication point and just after the jump."""
    n_all = round(STOP / H)
    set_at = [(u_of(j * H), k_of(j * H), int(j * H >= 0.5 - 1e-12)) for j in range(n_all)]
    x = np.concatenate([[0.0], np.cumsum([u for u, _, _ in set_at]) * H])
    rows = []
    for n in sorted({*range(0, n_all + 1, 5), 501}):
        u, k, b = set_at[max(n - 1, 0)]
        rows.append((n * H, u, u, k, b, float(x[n])))
    return rows


@pytest.fixture
def cross_check(tmp_path):
    """The layout for TestCounter (FMI 2.0) in tmp_path/fmi2, for its FMI 3.0 build in tmp_path/fmi3."""
    for fmi, name in (("fmi2", "TestCounter"), ("fmi3", "fmi3/TestCounter")):
        folder = tmp_path / fmi
        folder.mkdir()
        shutil.copy(fmu_path(name), folder / "TestCounter.fmu")
        lines = ['"time","u","k_in","b_in"'] + [f"{t!r},{u!r},{k},{b}" for t, u, k, b in INPUT_ROWS]
        (folder / "TestCounter_in.csv").write_text("\n".join(lines) + "\n")
        ref = ['"time","u_used","y","k_out","b_out","x"'] + [",".join(repr(v) for v in r) for r in reference_rows()]
        (folder / "TestCounter_ref.csv").write_text("\n".join(ref) + "\n")
        (folder / "TestCounter_ref.opt").write_text(OPT)
    return tmp_path


def compare(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "cosim.results", "compare", *args], cwd=ROOT, capture_output=True, text=True, timeout=120
    )


@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("fmi", ["fmi2", "fmi3"])
def test_an_fmu_with_its_input_file_passes_its_reference_and_fails_a_changed_one(cross_check, fmi, engine):
    folder = cross_check / fmi
    out = folder / "out"
    done = run(
        str(folder / "TestCounter.fmu"),
        "--input",
        str(folder / "TestCounter_in.csv"),
        "--out",
        str(out),
        "--no-progress",
        env={"MROBOT_ENGINE": engine},
    )
    assert done.returncode == 0, done.stderr
    assert json.loads((out / "summary.json").read_text())["engine"] == engine
    passed = compare(str(out), str(folder / "TestCounter_ref.csv"))
    assert passed.returncode == 0, passed.stdout + passed.stderr
    assert "tolerances: TestCounter_ref.opt" in passed.stdout and "PASS: 5 signals compared" in passed.stdout

    lines = (folder / "TestCounter_ref.csv").read_text().splitlines()
    row = next(k for k, line in enumerate(lines) if line.startswith("0.3,"))
    values = lines[row].split(",")
    values[1] = repr(float(values[1]) + 1e-6)  # u_used at 0.3 s, off by 1e-6 (the tolerance: ~6e-10)
    lines[row] = ",".join(values)
    (folder / "changed_ref.csv").write_text("\n".join(lines) + "\n")
    failed = compare(str(out), str(folder / "changed_ref.csv"), "--rtol", "1e-9", "--atol", "1e-12")
    assert failed.returncode == 1, failed.stdout + failed.stderr
    fail_lines = [line for line in failed.stdout.splitlines() if line.startswith("  FAIL")]
    assert len(fail_lines) == 1 and "u_used" in fail_lines[0], failed.stdout
    assert "1 of 202 points" in fail_lines[0] and "t = 0.3 s" in fail_lines[0] and "|error| 1e-06" in fail_lines[0]
    # the same change within a tolerance given for that signal alone passes
    assert compare(str(out), str(folder / "changed_ref.csv"), "--atol", "u_used=2e-6").returncode == 0
    # the run exported for MATLAB compares as the run itself (its Integer and Boolean columns typed)
    write_mat(out / "signals.npy", out / "signals.mat")
    from_mat = compare_files(out / "signals.mat", folder / "TestCounter_ref.csv")
    assert from_mat.passed and [s.held for s in from_mat.signals] == [False, False, True, True, False]


def test_inputs_that_cannot_be_compared_exit_2(cross_check):
    folder = cross_check / "fmi2"
    ref = folder / "TestCounter_ref.csv"
    (folder / "back.csv").write_text('"time","x"\n0,0\n0.5,1\n0.4,1\n')
    (folder / "other.csv").write_text('"time","nope"\n0,0\n')
    for args, message in [
        ((str(folder / "none"), str(ref)), "no such file or results folder"),
        ((str(ref), str(folder / "back.csv")), "time 0.4 s in data row 3 is before 0.5 s in row 2"),
        ((str(ref), str(folder / "other.csv")), "column(s) ['nope'] not in"),
        ((str(ref), str(ref), "--rtol", "abc"), "--rtol 'abc': 'abc' is not a number"),
        ((str(ref), str(ref), "--atol", "-1"), "not finite and >= 0"),
    ]:
        done = compare(*args)
        assert done.returncode == 2 and message in done.stderr, (args, done.stderr)
    assert compare(str(ref), str(ref), "--json").returncode == 0  # a table is its own reference


# ------------------------------------------------------------------------- the library function
def table(time, **columns):
    return {"time": np.array(time, dtype=np.float64), **{k: np.asarray(v) for k, v in columns.items()}}


def test_the_run_is_interpolated_onto_the_references_times_and_discrete_columns_held():
    run_table = table([0.0, 1.0, 2.0], y=[0.0, 10.0, 20.0], k=np.array([1, 2, 3], dtype=np.int32))
    reference = table([0.5, 1.5], y=[5.0, 15.0], k=[1.0, 2.0])  # k held: 1 at 0.5 s, 2 at 1.5 s
    comparison = compare_signals(run_table, reference, Tolerance(0.0, 0.0))
    assert comparison.passed, comparison.report()
    assert [s.held for s in comparison.signals] == [False, True]
    # a CSV's numbers are all floats: a column named as held is held
    floats = dict(run_table, k=run_table["k"].astype(float))
    assert not compare_signals(floats, reference, Tolerance(0.0, 0.0)).passed
    assert compare_signals(floats, reference, Tolerance(0.0, 0.0), held_names={"k"}).passed


def test_a_discontinuity_passes_on_either_limit_and_the_worst_point_is_named():
    run_table = table([0.0, 1.0, 1.0 + 1e-3, 2.0], y=[0.0, 0.0, 1.0, 1.0])
    reference = table([0.0, 1.0, 1.0, 2.0], y=[0.0, 0.0, 1.0, 1.0])  # left and right limit at 1 s
    assert compare_signals(run_table, reference).passed
    wrong = table([0.0, 1.0, 1.0, 2.0], y=[0.0, 0.5, 0.5, 1.3])  # neither limit the run's 0 at 1 s
    result = compare_signals(run_table, wrong, Tolerance(1e-3, 0.0)).signals[0]
    assert (result.failed, result.worst_time, result.worst_run, result.worst_reference) == (3, 1.0, 0.0, 0.5)
    assert result.max_error == pytest.approx(0.5)


def test_reference_points_outside_the_run_fail_as_not_covered():
    run_table = table([0.0, 0.5], y=[1.0, 1.0])  # a run that ended at 0.5 s
    result = compare_signals(run_table, table([0.0, 0.5, 1.0], y=[1.0, 1.0, 1.0])).signals[0]
    assert (result.failed, result.not_covered, result.worst_time) == (1, 1, 1.0)
    assert "outside the run's time span" in compare_signals(run_table, table([0.0, 1.0], y=[1.0, 1.0])).report()


def test_per_signal_tolerances_and_a_missing_column(tmp_path):
    (tmp_path / "run.csv").write_text("time,a.y,a.z\n0,1,1\n1,2,2\n")
    (tmp_path / "ref.csv").write_text('"time","y","z"\n0,1.001,1\n1,2,2.5\n')
    comparison = compare_files(tmp_path / "run.csv", tmp_path / "ref.csv", atols={"y": 1e-2}, rtols={"z": 0.3})
    assert comparison.passed and [s.run_name for s in comparison.signals] == ["a.y", "a.z"]
    assert not compare_files(tmp_path / "run.csv", tmp_path / "ref.csv", atols={"y": 1e-2}).passed
    with pytest.raises(CompareInputError, match=r"\['w'\] given on the command line: no such column"):
        compare_files(tmp_path / "run.csv", tmp_path / "ref.csv", atols={"w": 1.0})
