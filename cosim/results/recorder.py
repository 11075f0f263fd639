"""Recording: the in-memory observer of a run (cosim/engine/observers.py), and writing CSV.

The recorder keeps every sample of its variables in one numpy buffer allocated for the whole run
(cosim/model/system.py refuses a recording too large for memory); the master uses it for a run
without a results folder, and cosim/results/stream.py's StreamRecorder, which writes to disk as the
run goes, for a run with one. Files are written atomically (cosim/results/atomic.py).

Every column keeps its type (cosim/fmi/description.py's VALUE_TYPES: the recorder's ``table()``
gives an int8 array for an Int8, a bool array for a Boolean, str objects for a String, bytes for
a Binary), and signals.csv writes each value's exact text: a Real as "%.17g" (the 17 significant
digits that give the same float64 back), a Float32 as the shortest text that gives the same
Float32 back, an integer and an Enumeration's value in full, a Boolean as 1 or 0, a String quoted
('"' doubled inside, as RFC 4180 has it), a Binary as 0x and its bytes in hexadecimal.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from ..engine.observers import as_floats, blank, record_dtype
from .atomic import atomic_open

# rows formatted at a time when writing CSV: the text of a block is held in memory once (25 bytes
# a value at most), and Python's formatter, when the compiled one is not built, holds the GIL for
# a block, which short ones let the render pool's sender thread interleave with
CSV_BLOCK_ROWS = 500


def write_csv_blocks(csv_path: Path | str, names, blocks) -> None:
    """A CSV file, atomically: the header line of ``names``, then the rows of each block, typed
    rows (a structured array of len(names) fields) or float64 (rows, len(names)). Float64 values
    are "%.17g" (np.savetxt's text), by the compiled formatter when it is built
    (cosim/engine/native/csv_text.c, some six times faster) else by Python's '%'; other types as
    the module's docstring says."""
    from ..engine.native_loop import csv_rows  # the compiled library's binding: imported when a CSV is written

    row = ",".join(["%.17g"] * len(names)) + "\n"
    with atomic_open(Path(csv_path), "wb") as f:
        f.write((",".join(_header_field(n) for n in names) + "\n").encode())
        for block in blocks:
            for first in range(0, len(block), CSV_BLOCK_ROWS):
                rows = block[first : first + CSV_BLOCK_ROWS]
                if rows.dtype.names is not None and not _prints_as_floats(rows):
                    f.write(_typed_text(rows))
                    continue
                rows = as_floats(rows) if rows.dtype.names is not None else rows
                text = csv_rows(rows)
                f.write(text if text is not None else ((row * len(rows)) % tuple(rows.ravel().tolist())).encode())


def _header_field(name: str) -> str:
    """A column's name in the header: quoted when it holds a comma (an element of an array of
    more dimensions, ``A[1,2]``) or a quote."""
    return _text_value(name) if "," in name or '"' in name else name


def _prints_as_floats(rows: np.ndarray) -> bool:
    """Whether every column's text is that of its value as a float64 in "%.17g" (so the block goes
    through the compiled formatter): Float64 columns, Booleans (1, 0) and integers whose values a
    double holds exactly (|x| <= 2**53 prints as the integer); not Float32 (its own shortest text),
    String or Binary."""
    for name in rows.dtype.names:
        kind, column = rows.dtype.fields[name][0], rows[name]
        if kind == np.float64 or kind.kind == "b":
            continue
        if kind.kind in "iu" and (len(column) == 0 or (int(column.max()) <= 2**53 and int(column.min()) >= -(2**53))):
            continue
        return False
    return True


def _column_text(values: np.ndarray) -> list[str]:
    """One column's values as CSV text (see the module's docstring)."""
    kind = values.dtype
    if kind == np.float64:
        return ["%.17g" % x for x in values.tolist()]
    if kind == np.float32:
        return [str(x) for x in values]  # numpy's shortest text that reads back as the same Float32
    if kind == np.bool_:
        return ["1" if x else "0" for x in values.tolist()]
    if kind.kind in "iu":
        return [str(x) for x in values.tolist()]
    return [_text_value(x) for x in values]


def _text_value(x) -> str:
    if isinstance(x, (bytes, bytearray)):
        return "0x" + bytes(x).hex()
    return '"' + str(x).replace('"', '""') + '"'


def _typed_text(rows: np.ndarray) -> bytes:
    columns = [_column_text(rows[n]) for n in rows.dtype.names]
    lines = [",".join(values) + "\n" for values in zip(*columns)]
    return "".join(lines).encode("utf-8", "surrogateescape")


def with_time(time: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """Typed rows with a float64 "time" field first."""
    out = np.empty(len(rows), np.dtype([("time", "<f8"), *[(n, rows.dtype.fields[n][0]) for n in rows.dtype.names]]))
    out["time"] = time
    for n in rows.dtype.names:
        out[n] = rows[n]
    return out


class Recorder:
    """The in-memory observer (see cosim/engine/observers.py): every sample of ``variables`` [(instance,
    variable)] every ``interval_ticks``, in one buffer allocated for the whole run at ``start``,
    typed: ``types`` the variables' master types (all Real when not given)."""

    def __init__(
        self,
        variables: list[tuple[str, str]],
        interval_ticks: int,
        row_time: float = 0.0,
        types=None,
        start_time: float = 0.0,
    ):
        self.variables = [tuple(v) for v in variables]
        self.start_time = start_time  # s: the time of row 0
        self.interval_ticks = interval_ticks
        self.columns = [f"{i}.{v}" for i, v in self.variables]
        self.types = list(types) if types else ["Real"] * len(self.columns)
        self.dtype = record_dtype(self.columns, self.types)
        self.row_time = row_time
        self.rows = 0
        self.data = np.zeros(0, self.dtype)

    @classmethod
    def for_system(cls, system) -> Recorder:
        """The recorder of the system file's [record] section."""
        return cls(
            system.record,
            system.record_ticks,
            system.record_ticks * system.base_tick,
            recorded_types(system),
            system.start_time,
        )

    def start(self, columns: list[str], rows: int, row_time: float) -> None:
        self.data = blank(np.zeros(rows, self.dtype), self.types)
        self.rows, self.row_time = 0, row_time

    def observe(self, chunk) -> None:
        end = chunk.first_row + chunk.rows
        records = chunk.records
        if [records.dtype.fields[n][0] for n in records.dtype.names] != [self.dtype.fields[c][0] for c in self.columns]:
            self._retype(records)
        self.data[chunk.first_row : end] = records
        self.rows = end

    def _retype(self, records: np.ndarray) -> None:
        """The columns typed as the samples are (a recorder made without the variables' types)."""
        self.dtype = np.dtype([(c, records.dtype.fields[n][0]) for c, n in zip(self.columns, records.dtype.names)])
        old, self.data = self.data, np.zeros(len(self.data), self.dtype)
        for c in self.columns:
            self.data[c][: self.rows] = old[c][: self.rows]

    def stop(self, status: str) -> None:
        pass

    @property
    def time(self) -> np.ndarray:
        return self.start_time + np.arange(self.rows) * self.row_time

    def table(self) -> dict:
        """Recorded signals so far: {"time": array, "inst.var": array, ...}."""
        out = {"time": self.time}
        for c in self.columns:
            out[c] = self.data[c][: self.rows]
        return out

    def write_csv(self, path: Path) -> None:
        write_csv_blocks(path, ["time"] + self.columns, [with_time(self.time, self.data[: self.rows])])


def recorded_types(system) -> list[str]:
    """The master type of each variable of the system's [record]."""
    return [system.instances[i].fmu.variables[v].type for i, v in system.record]


def read_csv(path: Path) -> dict:
    """A results CSV back as {"time": array, "inst.var": array, ...}: numbers as float64 (an
    integer beyond 2^53 as int64 or uint64, exactly), a quoted column as str, a 0x column as bytes."""
    path = Path(path)
    with open(path, newline="", encoding="utf-8", errors="surrogateescape") as f:
        header = next(csv.reader([f.readline()]))
        first = f.readline()
    if '"' not in first and "0x" not in first:  # numbers only: numpy's reader, fast
        has_rows = len(first.strip()) > 0
        data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2) if has_rows else np.zeros((0, len(header)))
        out = {name: data[:, k] for k, name in enumerate(header)}
        big = [k for k in range(len(header)) if len(data) and np.max(np.abs(data[:, k])) > 2.0**53]
        if big:  # integers float64 does not hold exactly: read again as text
            text = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2, dtype=str)
            out.update({header[k]: _numbers(text[:, k]) for k in big})
        return out
    with open(path, newline="", encoding="utf-8", errors="surrogateescape") as f:
        reader = csv.reader(f)
        next(reader)
        columns = list(zip(*reader)) or [()] * len(header)
    out = {}
    quoted = _quoted_columns(first, len(header))
    for k, name in enumerate(header):
        texts = columns[k]
        if quoted[k]:
            out[name] = np.array(texts, dtype=object)
        elif texts and texts[0].startswith("0x"):
            out[name] = np.array([bytes.fromhex(t[2:]) for t in texts], dtype=object)
        else:
            out[name] = _numbers(np.array(texts, dtype=str))
    return out


def _quoted_columns(line: str, n: int) -> list[bool]:
    """Which fields of a CSV line are quoted."""
    quoted, k, inside, start = [False] * n, 0, False, True
    for ch in line:
        if start and ch == '"':
            quoted[k] = True
        start = False
        if ch == '"':
            inside = not inside
        elif ch == "," and not inside:
            k, start = k + 1, True
    return quoted


def _numbers(texts: np.ndarray) -> np.ndarray:
    """A column's text as float64, or as int64/uint64 when it holds integers float64 does not hold exactly."""
    floats = texts.astype(np.float64)
    if len(texts) and np.all(np.char.isdigit(np.char.lstrip(texts, "-"))) and np.max(np.abs(floats)) > 2.0**53:
        return texts.astype(np.int64) if np.all(floats < 2.0**63) else texts.astype(np.uint64)
    return floats
