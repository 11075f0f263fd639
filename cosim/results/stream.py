"""Results streamed to disk while a run goes on: ``signals.npy``, readable after any death of the run.

The file is a NumPy ``.npy`` file holding a record array, one field per column, "time" (float64)
first (the column names are in the file's own header), each column in its type's dtype
(cosim/fmi/description.py's VALUE_TYPES: float64 for a Real, float32, int8 .. uint64, int64 for an
Enumeration's value, bool for a Boolean); a String's or a Binary's column holds, in a field of one
field named "string" or "binary", the index of its value in ``signals.text.jsonl`` beside it (one
JSON text a line, each distinct value once: a String's text, a Binary's bytes in hexadecimal),
appended before the rows naming it. ``numpy.load(path, mmap_mode="r")``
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
import json
import os
import shutil
import signal
import time as _time
from pathlib import Path

import numpy as np
from numpy.lib import format as npy

from ..engine.observers import CrashRows, as_floats
from ..fmi.description import VALUE_TYPES
from .recorder import CSV_BLOCK_ROWS, Recorder, recorded_types, write_csv_blocks
from .atomic import atomic_open

SIGNALS = "signals.npy"
CRASH = "crash.json"  # beside it: written by the crash handler of a process dying of a signal (crash_rows.h)
TIME_SLACK = 1e-9  # of the record interval: a row's time this close to its own is the row's
SYNC_WALL = 0.1  # s of wall time between fdatasyncs (and header updates) at least: ~1 ms each
MAX_HEADER_BYTES = 2**24  # the header of a file with very many columns is larger than numpy's default limit


class ResultsFolderError(RuntimeError):
    """The results folder cannot hold the run's results (not writable, or not enough free space)."""


# A String's or a Binary's column in the file: the index of its value in the text file beside it
# (TEXTS), a field of one named field, so a reader tells it from an Int64
TEXT_FIELDS = {"String": np.dtype([("string", "<i8")]), "Binary": np.dtype([("binary", "<i8")])}


def record_dtype(columns: list[str], types=None) -> np.dtype:
    """The file's record: "time", then each column in its type's recorded dtype (cosim/fmi/description.py's
    VALUE_TYPES; all Real when ``types`` is None), a String or a Binary as TEXT_FIELDS."""
    types = types or ["Real"] * len(columns)
    fields = [(c, TEXT_FIELDS[t] if t in TEXT_FIELDS else np.dtype(VALUE_TYPES[t].record)) for c, t in zip(columns, types)]
    return np.dtype([("time", "<f8"), *fields])


def texts_path(signals: Path | str) -> Path:
    """The text file beside a signals file: line k (from 0) is the k-th distinct String or Binary
    value recorded, as JSON text: a String's own text, a Binary's bytes in hexadecimal."""
    signals = Path(signals)
    return signals.with_name(signals.stem + ".text.jsonl")


def _texts(signals: Path) -> list[str]:
    path = texts_path(signals)
    if not path.is_file():
        return []
    with open(path, encoding="utf-8") as f:
        return [json.loads(line) for line in f if line.endswith("\n")]  # a torn last line is no value


def _objects(values: list) -> np.ndarray:
    out = np.empty(len(values), dtype=object)
    out[:] = values
    return out


def decoded(records: np.ndarray, signals: Path) -> dict[str, np.ndarray]:
    """A signals file's records as {"time": array, "inst.var": array}: a String's column as str
    objects and a Binary's as bytes, from the text file beside it; the others as they are."""
    texts, out = None, {}
    for name in records.dtype.names:
        field = records.dtype.fields[name][0]
        if field.names is None:
            out[name] = records[name]
            continue
        texts = _texts(signals) if texts is None else texts
        index = records[name][field.names[0]]
        if field.names[0] == "string":
            out[name] = _objects([texts[k] for k in index])
        else:
            out[name] = _objects([bytes.fromhex(texts[k]) for k in index])
    return out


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
    """A signals file as {"time": array, "inst.var": array, ...} (views of the mapped file; a
    String's or Binary's column decoded, see ``decoded``)."""
    return decoded(read_signals(path), Path(path))


def _blocks(path: Path, rows: int, block_rows: int):
    """The first ``rows`` records as typed blocks (String and Binary decoded) read (not mapped)
    one at a time, so that memory stays at one block whatever the file's size."""
    with open(path, "rb") as f:
        _, dtype, offset = _read_header(f)
        f.seek(offset)
        for first in range(0, rows, block_rows):
            n = min(block_rows, rows - first)
            block = np.fromfile(f, dtype=dtype, count=n)
            if any(dtype.fields[c][0].names for c in dtype.names):
                table = decoded(block, path)
                block = np.empty(n, [(c, table[c].dtype) for c in dtype.names])
                for c in dtype.names:
                    block[c] = table[c]
            yield block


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
    table = decoded(rec, Path(signals))
    taken: set[str] = set()
    fields = [matlab_name(c, taken) for c in rec.dtype.names]
    struct = {f: _mat_column(table[c]) for f, c in zip(fields, rec.dtype.names)}
    cells = {"columns": np.array(rec.dtype.names, dtype=object), "fields": np.array(fields, dtype=object)}
    with atomic_open(Path(mat), "wb") as f:
        savemat(f, {"signals": struct, **cells}, do_compression=False, oned_as="column")
    return len(rec)


def _mat_column(values: np.ndarray) -> np.ndarray:
    """A column as MATLAB takes it: numbers as a column vector of their class (int8 .. uint64,
    single, double, logical), a String's values as a cell column of char, a Binary's as a cell
    column of uint8 vectors."""
    if values.dtype != object:
        return np.ascontiguousarray(values).reshape(-1, 1)
    cells = np.empty((len(values), 1), dtype=object)
    for k, v in enumerate(values):
        cells[k, 0] = np.frombuffer(v, np.uint8).copy() if isinstance(v, bytes) else v
    return cells


# ------------------------------------------------------------------------------------ the folder
def crash_report(folder: Path | str) -> dict | None:
    """What the crash handler wrote (``CRASH``) of a run that died of a signal, or None:
    {"signal": 11, "signal_name": "SIGSEGV", "time": s or None (the Python loop's tick is not
    known), "rows": the rows saved, "message": "died at t = 0.29 s (signal 11, SIGSEGV)"}."""
    path = Path(folder) / CRASH
    try:
        marker = json.loads(path.read_text())
    except (OSError, ValueError):  # none, or torn by a second death while it was written
        return None
    sig, bits = int(marker["signal"]), marker.get("time_bits")
    time = float(np.int64(bits).view(np.float64)) if bits is not None else None
    try:
        name = signal.Signals(sig).name
    except ValueError:
        name = "unknown"
    when = f"at t = {time:.9g} s" if time is not None else "during the run"
    return {
        "signal": sig,
        "signal_name": name,
        "time": time,
        "rows": int(marker["rows"]),
        "message": f"died {when} (signal {sig}, {name})",
    }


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
        types=None,
        start_time: float = 0.0,
    ):
        super().__init__(variables, interval_ticks, row_time, types, start_time)
        self.path = Path(path)
        self.resume_rows = resume_rows
        self.file_dtype = record_dtype(self.columns, self.types)
        self.text_columns = [(c, t) for c, t in zip(self.columns, self.types) if t in TEXT_FIELDS]
        self._fd: int | None = None
        self._texts_fd: int | None = None
        self._text_index: dict[tuple[str, str], int] = {}  # (type, text) -> its line in the text file
        self._text_lines = 0
        self._synced_at = 0.0
        self._synced_rows = 0
        self._rows_in_file = np.zeros(1, np.int64)  # self.rows, where a crash handler reads it

    @classmethod
    def for_system(cls, system, path: Path, resume_rows: int | None = None) -> StreamRecorder:
        return cls(
            system.record,
            system.record_ticks,
            path,
            system.record_ticks * system.base_tick,
            resume_rows,
            recorded_types(system),
            system.start_time,
        )

    # ----------------------------------------------------------------------------- observer
    def start(self, columns: list[str], rows: int, row_time: float) -> None:
        self.row_time = row_time
        self.close()
        if self.resume_rows is None:
            self._create()
        else:
            self._continue(self.resume_rows)
        self._fd = os.open(self.path, os.O_WRONLY)
        if self.text_columns:
            self._texts_fd = os.open(texts_path(self.path), os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
        self._data_offset = len(header_bytes(self.file_dtype, 0))
        self._synced_rows, self._synced_at = self.rows, _time.monotonic()
        self._rows_in_file[0] = self.rows

    def observe(self, chunk) -> None:
        """The chunk's rows written at their place in the file, so a chunk handed again (after a
        Ctrl-C that interrupted this very call) overwrites itself instead of repeating; a String's
        or Binary's new values first appended to the text file, so a row never names a value the
        file does not hold."""
        block = np.empty(chunk.rows, self.file_dtype)
        if all(t == "Real" for t in self.types):  # the rows as float64, "time" first (packed)
            flat = block.view(np.float64).reshape(chunk.rows, len(self.columns) + 1)
            flat[:, 0] = chunk.time
            flat[:, 1:] = chunk.values
        else:
            block["time"] = chunk.time
            records, text = chunk.records, dict(self.text_columns)
            for c, n in zip(self.columns, records.dtype.names):
                if c in text:
                    block[c][TEXT_FIELDS[text[c]].names[0]] = self._text_indices(text[c], records[n])
                else:
                    block[c] = records[n]
        data = memoryview(block).cast("B")
        at = self._data_offset + chunk.first_row * self.file_dtype.itemsize
        while data:  # a write to a regular file may be short
            written = os.pwrite(self._fd, data, at)
            data, at = data[written:], at + written
        self.rows = chunk.first_row + chunk.rows
        self._rows_in_file[0] = self.rows
        if _time.monotonic() - self._synced_at >= SYNC_WALL:
            self.sync()

    def stop(self, status: str) -> None:
        self.close()

    def crash_rows(self) -> CrashRows | None:
        """What saves this file's rows when the process dies of a fatal signal (see CrashRows);
        None before ``start`` or after ``stop``. Every chunk handed to ``observe`` is in the file
        already (written straight to the operating system): the handler adds the chunk the loop
        holds, syncs and counts them."""
        if self._fd is None:
            return None
        header = header_bytes(self.file_dtype, 0)
        return CrashRows(
            fd=self._fd,
            header=header,
            count_at=header.index(b"'shape': (0,") + len(b"'shape': ("),
            rows_in_file=self._rows_in_file,
            dtype=self.file_dtype,
            columns=tuple(self.columns),
            text=bool(self.text_columns),
            marker=self.path.with_name(CRASH),
        )

    def _text_indices(self, t: str, values) -> np.ndarray:
        """Each value's line in the text file (``texts_path``), new values appended to it first."""
        lines, out = [], np.empty(len(values), np.int64)
        for k, value in enumerate(values):
            key = (t, value if t == "String" else bytes(value).hex())
            index = self._text_index.get(key)
            if index is None:
                index = self._text_index[key] = self._text_lines
                self._text_lines += 1
                lines.append(json.dumps(key[1]) + "\n")
            out[k] = index
        data = memoryview("".join(lines).encode())
        while data:
            data = data[os.write(self._texts_fd, data) :]
        return out

    # -------------------------------------------------------------------------------- file
    def sync(self) -> None:
        """The rows written so far onto the disk, then counted by the header."""
        if self._fd is None:
            return
        if self.rows != self._synced_rows:
            if self._texts_fd is not None:  # the values the rows name on the disk before the rows
                _data_sync(self._texts_fd)
            _data_sync(self._fd)
            os.pwrite(self._fd, header_bytes(self.file_dtype, self.rows), 0)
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
                if self._texts_fd is not None:
                    os.close(self._texts_fd)
                    self._texts_fd = None

    def _create(self) -> None:
        """A new file (a new inode: a table still mapped from an earlier run's file stays valid)."""
        with atomic_open(self.path, "wb") as f:
            f.write(header_bytes(self.file_dtype, 0))
        texts_path(self.path).unlink(missing_ok=True)
        self._text_index, self._text_lines = {}, 0
        self.rows = 0

    def _continue(self, rows: int) -> None:
        """The existing file's first ``rows`` rows, copied to a new file that replaces it."""
        with open(self.path, "rb") as src:
            counted, dtype, offset = _read_header(src)
            if dtype != self.file_dtype:
                raise ValueError(f"{self.path}: its columns are not those of this run's recording")
            have = _complete_rows(self.path, counted, dtype, offset)
            if have < rows:
                raise ValueError(f"{self.path} holds {have} rows, the checkpoint counts {rows}")
            with atomic_open(self.path, "wb") as dst:
                dst.write(header_bytes(self.file_dtype, rows))
                src.seek(offset)
                _copy_bytes(src, dst, rows * dtype.itemsize)
        kinds = dict.fromkeys(t for _, t in self.text_columns)  # the values so far, to name them again
        texts = _texts(self.path)
        self._text_index, self._text_lines = {}, len(texts)
        for k, text in enumerate(texts):
            for t in kinds:  # a line may be a String's or a Binary's: either kind finds it
                self._text_index.setdefault((t, text), k)
        self.rows = rows

    # ------------------------------------------------------------------------------ results
    def table(self) -> dict:
        """Recorded signals so far, read back from the file (mapped, not loaded)."""
        if not self.path.is_file():
            return {"time": np.zeros(0), **{c: np.zeros(0, self.dtype.fields[c][0]) for c in self.columns}}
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
