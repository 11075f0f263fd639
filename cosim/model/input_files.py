"""Inputs driven from files: time series in CSV or MATLAB .mat, read and checked before anything runs.

A system file names them in ``[[input_file]]`` tables (``python cosim/run.py ... --input`` adds one)::

    [[input_file]]
    path = "Counter_in.csv"   # relative to the working folder, else to the system file
    instance = "counter"      # its columns name inputs of this instance: "u", "q[2]"
                              # (without instance: each column names "instance.input")

The CSV layout is the FMI cross-check's (its rules, appendix "CSV Rules"): a header line of
(optionally double-quoted) names, the first column the time in s, one row per time, commas between
values, Booleans as 0 and 1; times never decrease, and a time given twice is a discontinuity, the
first row its left limit and the second its right limit. A .mat file holds either the layout of
``python -m cosim.results export --mat`` (a struct ``signals`` with a field per column and the cell
array ``columns`` of the original names) or one variable per column, ``time`` among them.

What the master sets (cosim/engine/file_inputs.py, the same in both loops): at each communication
point of the instance, before its step, the value at that time. A continuous input (a Real or
Float32 of variability continuous) is interpolated linearly between the rows around it; a
discrete one (an integer, Boolean or Enumeration, or a Real of variability discrete) holds the value
of the last row at or before it. At a time given twice the right limit is taken (the step starts
after the discontinuity). Before the first row the first row's value is held, after the last the
last one's. The time of a row is counted in base ticks from the start time, a row within
TICK_RESOLUTION of a tick being at that tick, so that a discontinuity at 0.5 s is at the
communication point of 0.5 s whatever the rounding of the tick's time.

Each problem (a file that does not exist or cannot be read, a column naming no input, a time that
decreases, a value that is not a number, does not fit its input's type or is not finite) is named
with the file, the column and the value, all of them at once, in the system file's error list.
"""

from __future__ import annotations

import csv
import hashlib
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..fmi.description import integer_range

TICK_RESOLUTION = 1e-6  # of a base tick: a row this close to a tick is at that tick
CONTINUOUS_TYPES = ("Real", "Float32")
# what a file may drive: numbers and Booleans (a String or Binary input has no value in a number table)
FILE_TYPES = (*CONTINUOUS_TYPES, "Integer", "Boolean", "Enumeration", "Int8", "UInt8", "Int16", "UInt16", "UInt32")
KEYS = {"path", "instance"}


@dataclass(frozen=True, eq=False)
class InputColumn:
    instance: str
    variable: str  # scalar variable name
    type: str  # the input's type (cosim/fmi/description.py's VALUE_TYPES)
    interpolate: bool  # continuous: linear between rows; else held
    items: frozenset[int] | None = None  # an Enumeration's item values


@dataclass(frozen=True, eq=False)
class InputFile:
    """One file's time series, checked against the inputs its columns drive."""

    path: Path
    columns: list[InputColumn]
    times: np.ndarray  # float64 [rows], s, never decreasing
    values: np.ndarray  # float64 [rows, columns]

    def ticks(self, start_time: float, base_tick: float) -> np.ndarray:
        """Each row's time in base ticks from the start time (float64), a row within
        TICK_RESOLUTION of a whole tick put on it."""
        x = (self.times - start_time) / base_tick
        whole = np.round(x)
        return np.where(np.abs(x - whole) <= TICK_RESOLUTION, whole, x)

    def fingerprint(self) -> str:
        """What makes the inputs: the columns driven and the table's numbers (not the file's name)."""
        digest = hashlib.sha256(self.times.tobytes() + self.values.tobytes())
        digest.update(repr([(c.instance, c.variable, c.interpolate) for c in self.columns]).encode())
        return digest.hexdigest()

    def summary(self) -> dict:
        return {
            "path": str(self.path),
            "rows": len(self.times),
            "columns": {f"{c.instance}.{c.variable}": "linear" if c.interpolate else "held" for c in self.columns},
        }


class TableError(ValueError):
    """A file that is no time series table; the message names the file and what is wrong."""


def read_table(path: Path) -> tuple[list[str], np.ndarray]:
    """(column names after the time, float64 array [rows, 1 + columns] with the time first)."""
    if path.suffix.lower() == ".mat":
        columns = read_mat_columns(path)
        return list(columns)[1:], np.column_stack([c.astype(np.float64) for c in columns.values()])
    return _read_csv(path)


def _read_csv(path: Path) -> tuple[list[str], np.ndarray]:
    with open(path, newline="", encoding="utf-8") as f:
        header = next(csv.reader(f, skipinitialspace=True), [])
        try:  # the common case in one call; a file it refuses is read again to say where and why
            data = np.loadtxt(f, delimiter=",", ndmin=2)
        except ValueError:
            data = None
    if data is not None and len(header) and data.shape[1] == len(header) and len(data):
        return _time_first(path, [h.strip() for h in header], data)
    with open(path, newline="", encoding="utf-8") as f:
        rows = list(csv.reader(f, skipinitialspace=True))
    rows = [r for r in rows if r]
    if not rows:
        raise TableError(f"{path}: empty (needs a header line of names, the time first, and rows of numbers)")
    header = [h.strip() for h in rows[0]]
    if len(rows) < 2:
        raise TableError(f"{path}: a header and no rows of values")
    data = np.empty((len(rows) - 1, len(header)))
    for r, row in enumerate(rows[1:], start=2):
        if len(row) != len(header):
            raise TableError(f"{path}: line {r} has {len(row)} values for the {len(header)} columns of the header")
        for c, text in enumerate(row):
            try:
                data[r - 2, c] = float(text)
            except ValueError:
                raise TableError(f"{path}: line {r}, column {header[c]!r}: {text!r} is not a number") from None
    return _time_first(path, header, data)


def _time_first(path: Path, header: list[str], data: np.ndarray) -> tuple[list[str], np.ndarray]:
    if not header or header[0].lower() != "time":
        raise TableError(f"{path}: the first column must be the time, named 'time' (got {header[:1]!r})")
    return header[1:], data


def read_mat_columns(path: Path) -> dict[str, np.ndarray]:
    """A .mat table's columns in their own classes (double, single, int32, logical, ...), "time"
    first, every one a vector of the same length."""
    from scipy.io import loadmat

    try:
        mat = loadmat(str(path), squeeze_me=True, struct_as_record=False)
    except Exception as exc:  # noqa: BLE001 - any unreadable file is reported the same way
        raise TableError(f"{path}: not a readable MATLAB .mat file: {exc}") from None
    if "signals" in mat and "columns" in mat:  # python -m cosim.results export --mat
        struct, names = mat["signals"], [str(n) for n in np.atleast_1d(mat["columns"])]
        fields = [str(n) for n in np.atleast_1d(mat.get("fields", names))]
        columns = {n: getattr(struct, f, None) for n, f in zip(names, fields)}
    else:
        columns = {k: v for k, v in mat.items() if not k.startswith("__")}
    if "time" not in columns:
        raise TableError(f"{path}: no variable 'time' (has {', '.join(sorted(columns)) or 'none'})")
    out = {}
    for name in ["time", *(n for n in columns if n != "time")]:
        values = np.atleast_1d(np.asarray(columns[name])).ravel()
        if values.dtype.kind not in "biuf":
            raise TableError(f"{path}: variable {name!r} is not a vector of numbers")
        out[name] = values
    lengths = {n: len(v) for n, v in out.items()}
    if len(set(lengths.values())) != 1:
        raise TableError(f"{path}: the variables are of different lengths {lengths}")
    return out


def resolve(path_text: str, system_dir: Path) -> Path | None:
    """The file a system file names: absolute, else relative to the working folder, else to the
    system file's folder; None when none exists."""
    p = Path(path_text)
    for candidate in [p] if p.is_absolute() else [Path.cwd() / p, system_dir / p]:
        if candidate.is_file():
            return candidate.resolve()
    return None


def load_input_files(raw: dict, instances: dict, driven: set, error, system_dir: Path) -> list[InputFile]:
    """The system's ``[[input_file]]`` tables, read and checked: ``instances`` name -> Instance (None
    when it failed to load), ``driven`` the (instance, variable) pairs connections and parameters
    already give, ``error(where, message)`` collects each problem."""
    specs = raw.get("input_file", [])
    if not isinstance(specs, list):
        error("field 'input_file'", f"{specs!r} is not a list of [[input_file]] tables")
        return []
    out, taken = [], dict(driven)
    for k, spec in enumerate(specs):
        where = f"input_file[{k}]"
        if not isinstance(spec, dict):
            error(where, f"{spec!r} is not a table with 'path' (and 'instance')")
            continue
        for key in sorted(set(spec) - KEYS):
            error(f"{where} field {key!r}", f"unknown field (allowed: {', '.join(sorted(KEYS))})")
        loaded = _load_one(spec, where, instances, taken, error, system_dir)
        if loaded is not None:
            out.append(loaded)
    return out


def _load_one(spec: dict, where: str, instances: dict, taken: dict, error, system_dir: Path) -> InputFile | None:
    path_text, instance = spec.get("path"), spec.get("instance")
    if not isinstance(path_text, str) or not path_text:
        error(f"{where} field 'path'", f"{path_text!r} is not the path of a CSV or .mat file")
        return None
    if instance is not None and instance not in instances:
        error(f"{where} field 'instance'", f"{instance!r} is no instance of the system ({', '.join(instances)})")
        return None
    path = resolve(path_text, system_dir)
    if path is None:
        tried = " or ".join(dict.fromkeys(str(d) for d in [Path.cwd(), system_dir]))
        error(f"{where} field 'path'", f"input file {path_text!r} not found (in {tried})")
        return None
    try:
        names, data = read_table(path)
    except (OSError, UnicodeDecodeError, TableError) as exc:
        error(f"{where} field 'path'", str(exc))
        return None
    problems = len(_table_problems(path, names, data, where, error))
    columns = []
    for c, name in enumerate(names):
        column = _column(path, name, instance, instances, taken, f"{where} ({path.name}) column {name!r}", error)
        if column is None:
            problems += 1
            continue
        problems += _value_problems(path, column, data[:, c + 1], f"{where} ({path.name}) column {name!r}", error)
        taken[(column.instance, column.variable)] = f"{path.name}"
        columns.append(column)
    if problems:
        return None
    return InputFile(path=path, columns=columns, times=np.ascontiguousarray(data[:, 0]), values=data[:, 1:].copy())


def _table_problems(path: Path, names: list[str], data: np.ndarray, where: str, error) -> list[str]:
    """The time column's problems (not finite, decreasing) and repeated column names, each reported."""
    found = []
    times = data[:, 0]
    for r in np.flatnonzero(~np.isfinite(times))[:1]:
        found.append(f"{_row(path, r)}: time {float(times[r])!r} is not finite")
    for r in np.flatnonzero(np.diff(times) < 0)[:1]:
        found.append(
            f"{_row(path, r + 1)}: time {float(times[r + 1])!r} s is before the previous row's {float(times[r])!r} s "
            "(times never decrease; a time given twice is a discontinuity)"
        )
    for r in np.flatnonzero((times[2:] == times[1:-1]) & (times[1:-1] == times[:-2]))[:1]:
        time = float(times[r + 2])
        found.append(f"{_row(path, r + 2)}: time {time!r} s given three times (twice is a discontinuity)")
    for name in sorted({n for n in names if names.count(n) > 1}):
        found.append(f"column {name!r} given twice")
    for message in found:
        error(f"{where} ({path.name})", message)
    return found


def _column(path: Path, name: str, instance, instances: dict, taken: dict, where: str, error) -> InputColumn | None:
    """The input a column drives, or None with the problem reported."""
    inst_name, variable = (instance, name) if instance is not None else name.partition(".")[::2]
    inst = instances.get(inst_name)
    if instance is None and (not variable or inst_name not in instances):
        error(where, f"names no input: without 'instance' a column is 'instance.input' ({', '.join(instances)})")
        return None
    if inst is None:  # its FMU failed to load: already reported
        return None
    var = inst.fmu.variables.get(variable)
    if var is None or var.causality != "input":
        what = "no variable" if var is None else f"a variable of causality {var.causality!r} there"
        inputs = ", ".join(v.name for v in inst.fmu.variables.values() if v.causality == "input") or "none"
        error(where, f"names no input of {inst_name} ({inst.fmu.path.name}): {what} (its inputs: {inputs})")
        return None
    if var.type not in FILE_TYPES:
        error(where, f"{inst_name}.{variable} is of type {var.type}: a file drives numbers and Booleans only")
        return None
    if (inst_name, variable) in taken:
        error(where, f"{inst_name}.{variable} is already given by {taken[(inst_name, variable)]}")
        return None
    if inst.model_exchange and var.variability != "continuous":
        error(where, f"{inst_name}.{variable} is a {var.variability} input of a Model Exchange instance: not supported")
        return None
    interpolate = var.type in CONTINUOUS_TYPES and var.variability == "continuous"
    items = None
    if var.type == "Enumeration" and var.declaredType is not None:
        items = frozenset(int(i.value) for i in var.declaredType.items)
    return InputColumn(inst_name, variable, var.type, interpolate, items)


def _value_problems(path: Path, column: InputColumn, values: np.ndarray, where: str, error) -> int:
    """Values that do not fit the column's input (not finite, not whole, out of range, a Boolean
    other than 0 or 1, no item of an Enumeration), the first of each column reported; returns how
    many were reported."""
    bad, why = np.flatnonzero(~np.isfinite(values)), "is not finite"
    if not len(bad) and column.type == "Boolean":
        bad, why = np.flatnonzero((values != 0) & (values != 1)), "is not 0 or 1 (a Boolean)"
    elif not len(bad) and column.type not in CONTINUOUS_TYPES:
        bounds = integer_range(column.type) or (-(2**31), 2**31 - 1)
        whole = (values == np.round(values)) & (values >= bounds[0]) & (values <= bounds[1])
        bad, why = np.flatnonzero(~whole), f"is not a whole number in [{bounds[0]}, {bounds[1]}] ({column.type})"
    if not len(bad) and column.items is not None:
        bad = np.flatnonzero(~np.isin(values, list(column.items)))
        why = f"is no item value of its enumeration ({', '.join(map(str, sorted(column.items)))})"
    elif not len(bad) and column.type == "Float32":
        bad, why = np.flatnonzero(np.abs(values) > np.finfo(np.float32).max), "is out of the range of a Float32"
    if len(bad):
        r = int(bad[0])
        value = float(values[r])
        error(where, f"{_row(path, r)}: value {value!r} {why}" if math.isfinite(value) else f"{_row(path, r)}: {why}")
        return 1
    return 0


def _row(path: Path, r: int) -> str:
    """Where data row r (from 0) is: a CSV's line (the header is line 1), a .mat file's row."""
    return f"row {r + 1}" if path.suffix.lower() == ".mat" else f"line {r + 2}"
