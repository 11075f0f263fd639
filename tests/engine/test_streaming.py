"""Streaming recording (cosim/results/stream.py): a run that dies keeps every row it wrote, readable, with a
status that says it did not finish, and memory stays flat however long the run.

The runs that die are processes of their own (``python cosim/run.py``), killed with SIGKILL or
crashing with SIGSEGV in an FMU; what the test reads back is only what they left on the disk.
Comparisons with the uninterrupted run are bit for bit."""

from __future__ import annotations

import json
import random
import shutil
import signal
import subprocess
import sys

import numpy as np
import pytest

from cosim.api import run_system
from cosim.model.system import load_named_system, load_system
from cosim.results.cli import status as folder_status
from cosim.results.recorder import read_csv
from cosim.results.stream import (
    ResultsFolderError,
    check_results_folder,
    header_bytes,
    read_signals,
    signals_table,
    write_mat,
)
from helpers import ROOT, runs
from helpers.systems import draw_m_with_crash

DRAW_M_30 = ("draw_m", "--stop-time", "30", "--no-video", "--no-figures", "--no-progress")
KILLS = 6


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The uninterrupted run of the command line the killed runs use."""
    out = tmp_path_factory.mktemp("reference") / "draw_m"
    done = runs.run(*DRAW_M_30, "--out", str(out))
    assert done.returncode == 0, done.stderr
    return out


def test_the_stream_csv_and_an_in_memory_run_agree_bit_for_bit(reference):
    memory = run_system(load_named_system("draw_m", {"stop_time": 30.0}))
    rows = len(memory.time)
    assert rows == 30001
    runs.assert_rows_equal(signals_table(reference / "signals.npy"), memory.table, rows)
    runs.assert_rows_equal(read_csv(reference / "signals.csv"), memory.table, rows)
    plain = np.load(reference / "signals.npy")  # numpy's own reader: a record array, names inside
    runs.assert_rows_equal({n: plain[n] for n in plain.dtype.names}, memory.table, rows)
    summary = json.loads((reference / "summary.json").read_text())
    assert summary["status"] == "complete" and summary["rows"] == rows


@pytest.mark.slow
def test_kill_9_at_random_wall_times_keeps_every_row_written(reference, tmp_path):
    """Killed at a random time (up to 60 % of the uninterrupted run's wall time) after the first rows
    reached the file: sometimes while stepping, sometimes while writing signals.csv at the end."""
    ref = signals_table(reference / "signals.npy")
    total = len(ref["time"])
    wall = json.loads((reference / "summary.json").read_text())["wall_time"]
    rng = random.Random(20261215)
    kept = []
    for k in range(KILLS):
        out = tmp_path / f"killed{k}"
        proc = runs.start(*DRAW_M_30, "--out", str(out))
        assert runs.wait_for((out / "summary.json").is_file, proc, "summary.json"), "the run ended early"
        assert runs.wait_for(runs.signals_written(out), proc, "the first rows"), "the run ended early"
        if not runs.kill_9(proc, rng.uniform(0.0, 0.6 * wall)):
            continue  # it had finished: nothing to check about a death
        assert runs.status(out) == "running"  # the summary says the run did not finish
        table = signals_table(out / "signals.npy")
        n = len(table["time"])
        assert 0 < n <= total  # (all of them when killed while writing the CSV)
        runs.assert_rows_equal(table, ref, n)  # every row up to the last one written, bit for bit
        synced = np.load(out / "signals.npy")  # numpy's own reader: the rows synced to the disk
        assert len(synced) <= n
        runs.assert_rows_equal({c: synced[c] for c in synced.dtype.names}, ref, len(synced))
        assert folder_status(out)["rows"] == n
        kept.append((n, len(synced)))
    print(
        f"\nkilled {len(kept)} of {KILLS} times before the run ended; rows kept (read back, synced to the "
        f"disk): {kept} of {total}"
    )
    assert sum(n < total for n, _ in kept) >= 3, f"only {kept} kills landed during the stepping"


def test_a_truncated_signals_file_reads_back_its_whole_rows(reference, tmp_path):
    """A file cut anywhere (a power loss before the data reached the disk) reads as its whole rows; a
    tail of zeros (blocks allocated, never written) is not taken for rows."""
    source = reference / "signals.npy"
    whole = read_signals(source)
    itemsize, data = whole.dtype.itemsize, source.read_bytes()
    offset = len(data) - len(whole) * itemsize
    rng = random.Random(7)
    for cut in [offset, offset + 1, offset + itemsize - 1, len(data) - 1] + [
        rng.randrange(offset, len(data)) for _ in range(6)
    ]:
        path = tmp_path / "cut.npy"
        path.write_bytes(data[:cut])
        rec = read_signals(path)
        n = (cut - offset) // itemsize
        assert len(rec) == n
        assert rec.tobytes() == whole[:n].tobytes()
    # the header counts 10 rows (those synced), 100 were written before a kill: all 100 are read
    behind = tmp_path / "behind.npy"
    behind.write_bytes(header_bytes(whole.dtype, 10) + data[offset : offset + 100 * itemsize])
    assert read_signals(behind).tobytes() == whole[:100].tobytes()
    assert len(np.load(behind)) == 10
    # ... and after them 50 rows of zeros (room the file system gave, never written before a power loss)
    padded = tmp_path / "padded.npy"
    padded.write_bytes(behind.read_bytes() + bytes(50 * itemsize))
    assert read_signals(padded).tobytes() == whole[:100].tobytes()


def test_csv_and_matlab_files_are_written_from_the_stream_on_demand(reference, tmp_path):
    from scipy.io import loadmat

    folder = tmp_path / "copy"
    folder.mkdir()
    shutil.copy(reference / "signals.npy", folder)
    done = subprocess.run(
        [sys.executable, "-m", "cosim.results", "export", str(folder), "--csv", "--mat"],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    assert done.returncode == 0, done.stderr
    assert (folder / "signals.csv").read_text() == (reference / "signals.csv").read_text()
    mat = loadmat(folder / "signals.mat")
    table = signals_table(reference / "signals.npy")
    names = [str(c[0]) for c in mat["columns"].ravel()]
    fields = [str(f[0]) for f in mat["fields"].ravel()]
    assert names == list(table) and fields[:2] == ["time", "sup_q_ref_1"]
    for name, field in zip(names, fields):
        np.testing.assert_array_equal(runs.bits(mat["signals"][field][0, 0].ravel()), runs.bits(table[name]))
    assert write_mat(reference / "signals.npy", tmp_path / "again.mat") == len(table["time"])


@pytest.mark.skipif(sys.platform == "win32", reason="POSIX signals")
def test_an_fmu_crashing_in_process_keeps_the_rows_written_before(tmp_path, monkeypatch):
    path = draw_m_with_crash(tmp_path)
    monkeypatch.delenv("MROBOT_TEST_CRASH_AT", raising=False)
    reference = run_system(load_system(path, {"stop_time": 30.0}))  # the same system, no crash
    out = tmp_path / "out"
    done = runs.run(
        str(path), "--stop-time", "30", "--out", str(out), "--no-progress", env={"MROBOT_TEST_CRASH_AT": "20"}
    )
    assert done.returncode == -signal.SIGSEGV, (done.returncode, done.stderr[-2000:])
    assert runs.status(out) == "running"  # summary.json: what the results command reads as died
    died = folder_status(out)["died"]  # the step that passes 20 s, from 20 s less a hair or a step
    assert died["signal"] == signal.SIGSEGV and 20 - 1e-3 - 1e-9 <= died["time"] <= 20, died
    table = signals_table(out / "signals.npy")
    n = len(table["time"])
    print(f"\nthe process died of SIGSEGV at t = 20 s; {n} rows kept (up to t = {table['time'][-1]:.3f} s)")
    assert n == round(died["time"] / 1e-3) + 1  # every row up to the step that crashed (its crash handler's)
    runs.assert_rows_equal(table, reference.table, n)


def test_an_unwritable_results_folder_is_refused_before_the_run(tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("not a folder")
    out = blocker / "results"
    done = runs.run("pendulum", "--out", str(out), "--no-figures", "--no-progress")
    assert done.returncode == 2, done.stderr
    assert f"results folder {out} is not writable" in done.stderr, done.stderr
    assert "Traceback" not in done.stderr


def test_a_results_folder_without_room_for_the_results_is_refused(tmp_path):
    free = shutil.disk_usage(tmp_path).free
    with pytest.raises(ResultsFolderError) as info:
        check_results_folder(tmp_path, free + 2**30)
    assert f"results folder {tmp_path} has" in str(info.value) and "MiB free" in str(info.value)
    check_results_folder(tmp_path, 2**20)  # room enough: no error, nothing left behind
    assert list(tmp_path.iterdir()) == []


PEAK_RSS_SCRIPT = """
import json, resource, sys
sys.path.insert(0, {root!r})
from cosim.api import master_for
from cosim.model.system import load_named_system
system = load_named_system("draw_m", {{"stop_time": {stop!r}}})
result = master_for(system, {out!r}, progress=False).run()
status = open("/proc/self/status").read()
hwm = int(status.split("VmHWM:")[1].split()[0])
print(json.dumps({{"rows": result.summary["rows"], "status": result.status, "vm_hwm_kib": hwm,
                  "ru_maxrss_kib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss}}))
"""


@pytest.mark.slow
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc/self/status")
def test_peak_memory_of_a_600_s_run_is_that_of_a_60_s_run(tmp_path):
    """The whole run (loading, stepping, streaming, signals.csv written from the stream) in a process of
    its own; its peak resident memory. The recording of 600 s (600001 rows x 35 columns, 168 MB)
    would show on its own; scenario post-processing, which reads the whole table, is not run.

    The peak compared is VmHWM, the process's own high-water mark: Linux carries ru_maxrss over
    fork and exec, so a child's ru_maxrss is at least the RSS of the test session that started it
    (printed beside it)."""
    peaks = {}
    for stop in (60.0, 600.0):
        script = PEAK_RSS_SCRIPT.format(root=str(ROOT), stop=stop, out=str(tmp_path / f"run{stop:g}"))
        done = subprocess.run([sys.executable, "-c", script], cwd=ROOT, capture_output=True, text=True)
        assert done.returncode == 0, done.stderr
        peaks[stop] = json.loads(done.stdout.strip().splitlines()[-1])
        assert peaks[stop]["status"] == "complete" and peaks[stop]["rows"] == int(stop * 1000) + 1
    ratio = peaks[600.0]["vm_hwm_kib"] / peaks[60.0]["vm_hwm_kib"]
    shown = [
        f"{stop:g} s {p['vm_hwm_kib'] / 1024:.1f} MiB; {p['ru_maxrss_kib'] / 1024:.1f} MiB" for stop, p in peaks.items()
    ]
    print(f"\npeak resident memory (VmHWM; ru_maxrss): {', '.join(shown)}; ratio {ratio:.3f}")
    assert ratio <= 1.2
    assert peaks[600.0]["ru_maxrss_kib"] <= 1.2 * peaks[60.0]["ru_maxrss_kib"]


def test_a_chunk_handed_again_overwrites_itself(tmp_path):
    """A Ctrl-C inside observe() leaves the sampler's chunk to be handed again at the end of the run:
    its rows go to their own place in the file, never twice."""
    from cosim.engine.observers import SampleChunk
    from cosim.results.stream import StreamRecorder

    rec = StreamRecorder([("a", "x"), ("a", "y")], 1, tmp_path / "signals.npy")
    rec.start(["a.x", "a.y"], 10, 0.5)
    chunks = [
        SampleChunk(first, 0.5, ("a.x", "a.y"), np.arange(2 * n, dtype=float).reshape(n, 2) + first)
        for first, n in ((0, 3), (3, 4))
    ]
    for chunk in (chunks[0], chunks[0], chunks[1], chunks[1]):
        rec.observe(chunk)
    rec.stop("interrupted")
    table = signals_table(tmp_path / "signals.npy")
    np.testing.assert_array_equal(table["time"], np.arange(7) * 0.5)
    np.testing.assert_array_equal(table["a.x"], np.concatenate([c.values[:, 0] for c in chunks]))
    assert len(np.load(tmp_path / "signals.npy")) == 7 == rec.rows


def test_signals_csv_is_numpy_savetxt_text_byte_for_byte(tmp_path):
    """write_csv formats a block at a time: the text is np.savetxt's ("%.17g"), special values too."""
    import io

    from cosim.engine.observers import SampleChunk
    from cosim.results.stream import StreamRecorder, write_csv

    values = np.array([[0.1, -0.0, np.nan], [np.inf, -np.inf, 5e-324], [1e300, -123456789.123456789, 1 / 3]])
    rec = StreamRecorder([("a", "x"), ("a", "y"), ("a", "z")], 1, tmp_path / "s.npy", row_time=0.5)
    rec.start(rec.columns, 3, 0.5)
    rec.observe(SampleChunk(0, 0.5, tuple(rec.columns), values))
    rec.stop("complete")
    assert write_csv(tmp_path / "s.npy", tmp_path / "s.csv") == 3
    expected = io.StringIO()
    np.savetxt(
        expected,
        np.column_stack([np.arange(3) * 0.5, values]),
        delimiter=",",
        fmt="%.17g",
        header="time,a.x,a.y,a.z",
        comments="",
    )
    assert (tmp_path / "s.csv").read_text() == expected.getvalue()


def _file_size_limited(limit_bytes: int):
    """A child's set-up: files it writes stop at ``limit_bytes`` (a write beyond fails with EFBIG,
    as one on a full disk fails with ENOSPC; SIGXFSZ, which would kill it instead, ignored)."""

    def limit():
        import resource

        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit_bytes, limit_bytes))

    return limit


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="RLIMIT_FSIZE and SIGXFSZ")
def test_results_that_outgrow_the_disk_mid_run_keep_every_whole_row_and_say_why(reference, tmp_path):
    """The results folder had room when the run started (checked), then a write fails mid-run: the
    run ends "failed" with the cause in summary.json and on stderr, signals.csv (larger still) is
    not written, and the stream keeps every whole row it got, bitwise those of the full run."""
    out = tmp_path / "full"
    limit = 2**20  # signals.npy of the 30 s run is some 6 MiB: the limit is reached near t = 5 s
    done = subprocess.run(
        runs.command(*DRAW_M_30, "--out", str(out)),
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
        preexec_fn=_file_size_limited(limit),
    )
    assert done.returncode == 1, (done.returncode, done.stderr[-3000:])
    assert "Traceback" not in done.stderr, done.stderr[-3000:]
    assert "writing the results failed at t = " in done.stderr and "File too large" in done.stderr, done.stderr
    assert "signals.csv not written" in done.stderr and f"are in {out / 'signals.npy'}" in done.stderr, done.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "failed" and "File too large" in summary["error"], summary
    assert not (out / "signals.csv").exists()
    table = signals_table(out / "signals.npy")
    n = len(table["time"])
    record = read_signals(out / "signals.npy").dtype  # each column in its type (Integers 4 bytes, ...)
    header = len(header_bytes(record, 0))
    assert n == (limit - header) // record.itemsize, (n, limit, header)  # every whole row that fitted
    # the loop hands the rows over in chunks: it may have stepped past the last row that fitted
    assert summary["rows"] == n and 0 < table["time"][-1] <= summary["time_reached"]
    print(f"\nfiles limited to {limit} bytes: {n} rows kept, up to t = {table['time'][-1]:.3f} s")
    runs.assert_rows_equal(table, signals_table(reference / "signals.npy"), n)
