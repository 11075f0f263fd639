"""Results streamed to disk while a run goes on: ``signals.npy``, readable after any death of the run.

The file is a NumPy ``.npy`` file holding a record array, one float64 field per column, "time"
first (the column names are in the file's own header), so ``numpy.load(path, mmap_mode="r")``
and any other ``.npy`` reader open it, and ``cosim.results.stream.read_signals`` (or ``python -m
cosim.results``) writes CSV and MATLAB ``.mat`` from it. ``signals.csv`` is written from it at
the end of a run, as before.

How it survives a death: each chunk of samples is appended as the observer receives it (at least
every 0.1 s of wall time, cosim/engine/master.py's CHUNK_WALL), straight to the operating system, so a
killed process (kill -9, SIGSEGV in an FMU, the kernel's OOM killer) leaves every row written.
With the first chunk that arrives ``SYNC_WALL`` seconds or more after the last sync, the rows are
forced to the disk (fdatasync) and then the header's row count is rewritten in place (numpy's
header leaves room for the count to grow, so its length never changes): the header never counts
rows that are not on the disk, even after a power loss, so numpy and other readers see the rows
synced. ``read_signals`` reads the rows the header counts and the whole rows after them whose time
is the row's own (k times the record interval, exactly as written): after kill -9, every row
written. Nothing but the chunk being written is held in memory, however long the run.
"""

from __future__ import annotations

import io
import os
import shutil
import time as _time
from pathlib import Path

import numpy as np
from numpy.lib import format as npy

from .recorder import CSV_BLOCK_ROWS, Recorder, write_csv_blocks
from .atomic import atomic_open

SIGNALS = "signals.npy"
TIME_SLACK = 1e-9  # of the record interval: a row's time this close to its own is the row's
SYNC_WALL = 0.1  # s of wall time between fdatasyncs (and header updates) at least: ~1 ms each
MAX_HEADER_BYTES = 2**24  # the header of a file with very many columns is larger than numpy's default limit


class ResultsFolderError(RuntimeError):
    """The results folder cannot hold the run's results (not writable, or not enough free space)."""


def record_dtype(columns: list[str]) -> np.dtype:
    return np.dtype([("time", "<f8")] + [(c, "<f8") for c in columns])


def header_bytes(dtype: np.dtype, rows: int) -> bytes:
    """The .npy header for ``rows`` records; the same length for any row count (numpy pads for it)."""
    d = {"descr": npy.dtype_to_descr(dtype), "fortran_order": False, "shape": (rows,)}
    buf = io.BytesIO()
    try:
        npy.write_array_header_1_0(buf, d)
    except ValueError:  # more than 64 KiB of column names
        npy.write_array_header_2_0(buf, d)
    return buf.getvalue()


def _read_header(f) -> tuple[int, np.dtype, int]:
    """(rows the header counts, record dtype, offset of the first record)."""
    version = npy.read_magic(f)
    read = npy.read_array_header_1_0 if version == (1, 0) else npy.read_array_header_2_0
    shape, fortran_order, dtype = read(f, max_header_size=MAX_HEADER_BYTES)
    if len(shape) != 1 or fortran_order or dtype.names is None or dtype.names[0] != "time":
        raise ValueError(f"{getattr(f, 'name', f)}: not a signals file (a record array with 'time' first)")
    return int(shape[0]), dtype, f.tell()


def _complete_rows(path: Path, counted: int, dtype: np.dtype, offset: int) -> int:
    """The rows the header counts plus the whole rows after them whose time is the start time plus k
    times the interval, as written (bit for bit for a run from 0; to a hair for another start,
    where the interval read back is rounded); rows of zeros from a power loss, or a torn last row,
    end the file there."""
    whole = (os.path.getsize(path) - offset) // dtype.itemsize
    if whole <= counted:
        return whole
    times = np.memmap(path, dtype=dtype, mode="r", offset=offset, shape=(whole,))["time"]
    start = times[0]
    interval = times[1] - start if whole > 1 else 0.0
    tail = start + np.arange(counted, whole) * interval
    bad = np.flatnonzero(np.abs(times[counted:] - tail) > TIME_SLACK * abs(interval))
    return counted + int(bad[0]) if bad.size else whole


def read_signals(path: Path | str) -> np.ndarray:
    """Every complete row of a signals file (see the module's docstring) as a read-only record
    array mapped from the file: ``rec["time"]``, ``rec["arm.q[1]"]``."""
    path = Path(path)
    with open(path, "rb") as f:
        counted, dtype, offset = _read_header(f)
    rows = _complete_rows(path, counted, dtype, offset)
    if rows == 0:
        return np.zeros(0, dtype)
    return np.memmap(path, dtype=dtype, mode="r", offset=offset, shape=(rows,))


def signals_table(path: Path | str) -> dict[str, np.ndarray]:
    """A signals file as {"time": array, "inst.var": array, ...} (views of the mapped file)."""
    rec = read_signals(path)
    return {name: rec[name] for name in rec.dtype.names}


def _blocks(path: Path, rows: int, block_rows: int):
    """The first ``rows`` records as (n, columns) float64 blocks read (not mapped) one at a time,
    so that memory stays at one block whatever the file's size."""
    with open(path, "rb") as f:
        _, dtype, offset = _read_header(f)
        width = len(dtype.names)
        f.seek(offset)
        for first in range(0, rows, block_rows):
            n = min(block_rows, rows - first)
            yield np.fromfile(f, dtype=np.float64, count=n * width).reshape(n, width)


def write_csv(signals: Path | str, csv: Path | str) -> int:
    """signals.csv from a signals file, atomically, in blocks (the same text as the in-memory
    recorder writes: a header line, then every value as %.17g). Returns the rows written."""
    signals = Path(signals)
    rec = read_signals(signals)
    rows, names = len(rec), rec.dtype.names
    del rec
    write_csv_blocks(csv, names, _blocks(signals, rows, CSV_BLOCK_ROWS))
    return rows


def matlab_name(column: str, taken: set[str]) -> str:
    """A MATLAB field name for a column ("arm.q[1]" -> "arm_q_1"), unique among ``taken``."""
    base = "".join(ch if ch.isalnum() else "_" for ch in column).strip("_") or "signal"
    if not base[0].isalpha():
        base = f"s_{base}"
    base = base[:60]
    name, k = base, 2
    while name in taken:
        name, k = f"{base[:56]}_{k}", k + 1
    taken.add(name)
    return name


def write_mat(signals: Path | str, mat: Path | str) -> int:
    """A MATLAB .mat file from a signals file, atomically: the struct ``signals`` with one field
    per column (``signals.time``, ``signals.arm_q_1``, column vectors) and the cell arrays
    ``columns`` (the original names) and ``fields`` (the field of each). Returns the rows."""
    from scipy.io import savemat

    rec = read_signals(signals)
    taken: set[str] = set()
    fields = [matlab_name(c, taken) for c in rec.dtype.names]
    struct = {f: np.ascontiguousarray(rec[c]).reshape(-1, 1) for f, c in zip(fields, rec.dtype.names)}
    cells = {"columns": np.array(rec.dtype.names, dtype=object), "fields": np.array(fields, dtype=object)}
    with atomic_open(Path(mat), "wb") as f:
        savemat(f, {"signals": struct, **cells}, do_compression=False, oned_as="column")
    return len(rec)


# ------------------------------------------------------------------------------------ the folder
def results_bytes(system, recorded: bool = True) -> int:
    """Disk space a run's results take: the signals file plus its CSV (about 24 characters a value)."""
    rows = system.stop_ticks // system.record_ticks + 1 if recorded else 0
    return rows * (len(system.record) + 1) * (8 + 24) + 2**20


def check_results_folder(folder: Path, need_bytes: int) -> None:
    """Refuse, before anything runs, a results folder that cannot be made, written or filled."""
    folder = Path(folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        probe = folder / f".write-test.{os.getpid()}"
        with open(probe, "wb") as f:
            f.write(b"\0" * 4096)
            f.flush()
            os.fsync(f.fileno())
        probe.unlink()
    except OSError as exc:
        raise ResultsFolderError(f"results folder {folder} is not writable: {exc.strerror or exc}") from None
    free = shutil.disk_usage(folder).free
    if free < need_bytes:
        raise ResultsFolderError(
            f"results folder {folder} has {free / 2**20:.1f} MiB free; this run's results "
            f"need about {need_bytes / 2**20:.1f} MiB (record less often, fewer signals, "
            "or choose another folder with --out)"
        )


# -------------------------------------------------------------------------------- the observer
class StreamRecorder(Recorder):
    """The recorder that streams to ``path`` (a signals file, see the module's docstring) instead of
    keeping the samples in memory; its ``table()`` reads them back from the file.

    ``resume_rows``: continue a file whose first ``resume_rows`` rows a checkpoint vouches for
    (cosim/engine/checkpoint.py); the rows after them are dropped and written again by the resumed run."""

    def __init__(
        self,
        variables,
        interval_ticks: int,
        path: Path,
        row_time: float = 0.0,
        resume_rows: int | None = None,
        start_time: float = 0.0,
    ):
        super().__init__(variables, interval_ticks, row_time, start_time)
        self.path = Path(path)
        self.resume_rows = resume_rows
        self.dtype = record_dtype(self.columns)
        self._fd: int | None = None
        self._synced_at = 0.0
        self._synced_rows = 0

    @classmethod
    def for_system(cls, system, path: Path, resume_rows: int | None = None) -> StreamRecorder:
        row_time = system.record_ticks * system.base_tick
        return cls(system.record, system.record_ticks, path, row_time, resume_rows, system.start_time)

    # ----------------------------------------------------------------------------- observer
    def start(self, columns: list[str], rows: int, row_time: float) -> None:
        self.row_time = row_time
        self.close()
        if self.resume_rows is None:
            self._create()
        else:
            self._continue(self.resume_rows)
        self._fd = os.open(self.path, os.O_WRONLY)
        self._data_offset = len(header_bytes(self.dtype, 0))
        self._synced_rows, self._synced_at = self.rows, _time.monotonic()

    def observe(self, chunk) -> None:
        """The chunk's rows written at their place in the file, so a chunk handed again (after a
        Ctrl-C that interrupted this very call) overwrites itself instead of repeating."""
        block = np.empty((chunk.rows, len(self.columns) + 1))
        block[:, 0] = chunk.time
        block[:, 1:] = chunk.values
        data = memoryview(block).cast("B")
        at = self._data_offset + chunk.first_row * self.dtype.itemsize
        while data:  # a write to a regular file may be short
            written = os.pwrite(self._fd, data, at)
            data, at = data[written:], at + written
        self.rows = chunk.first_row + chunk.rows
        if _time.monotonic() - self._synced_at >= SYNC_WALL:
            self.sync()

    def stop(self, status: str) -> None:
        self.close()

    # -------------------------------------------------------------------------------- file
    def sync(self) -> None:
        """The rows written so far onto the disk, then counted by the header."""
        if self._fd is None:
            return
        if self.rows != self._synced_rows:
            _data_sync(self._fd)
            os.pwrite(self._fd, header_bytes(self.dtype, self.rows), 0)
            self._synced_rows = self.rows
        self._synced_at = _time.monotonic()

    def close(self) -> None:
        if self._fd is not None:
            fd = self._fd
            try:
                self.sync()
                os.fsync(fd)
            finally:  # closed even when the disk refuses the last sync (full)
                os.close(fd)
                self._fd = None

    def _create(self) -> None:
        """A new file (a new inode: a table still mapped from an earlier run's file stays valid)."""
        with atomic_open(self.path, "wb") as f:
            f.write(header_bytes(self.dtype, 0))
        self.rows = 0

    def _continue(self, rows: int) -> None:
        """The existing file's first ``rows`` rows, copied to a new file that replaces it."""
        with open(self.path, "rb") as src:
            counted, dtype, offset = _read_header(src)
            if dtype != self.dtype:
                raise ValueError(f"{self.path}: its columns are not those of this run's recording")
            have = _complete_rows(self.path, counted, dtype, offset)
            if have < rows:
                raise ValueError(f"{self.path} holds {have} rows, the checkpoint counts {rows}")
            with atomic_open(self.path, "wb") as dst:
                dst.write(header_bytes(self.dtype, rows))
                src.seek(offset)
                _copy_bytes(src, dst, rows * dtype.itemsize)
        self.rows = rows

    # ------------------------------------------------------------------------------ results
    def table(self) -> dict:
        """Recorded signals so far, read back from the file (mapped, not loaded)."""
        if not self.path.is_file():
            return {"time": np.zeros(0), **{c: np.zeros(0) for c in self.columns}}
        return signals_table(self.path)

    @property
    def time(self) -> np.ndarray:
        return self.table()["time"]

    def write_csv(self, path: Path) -> None:
        if not self.path.is_file():  # the run failed before its first sample: no rows, the header
            self._create()
        write_csv(self.path, path)


_data_sync = getattr(os, "fdatasync", os.fsync)  # macOS has no fdatasync


def _copy_bytes(src, dst, n: int, block: int = 2**24) -> None:
    while n > 0:
        data = src.read(min(block, n))
        if not data:
            raise ValueError(f"{src.name} ended {n} bytes early")
        dst.write(data)
        n -= len(data)
