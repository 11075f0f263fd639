"""Observers of a run: they say what to sample and how often; the master samples, they receive chunks.

An observer never changes what the algorithm does, and the schedule and the loops know nothing of
any particular one (libcosim's ``execution::add_observer``):

    master = master_for(system)               # cosim/api.py: the in-memory recorder of [record]
    master.add_observer(my_observer)          # any number more, each with its own variables
    master.run()

The recording of the system's [record] and the results folder are observers too
(cosim/results/folder.py), handed to the Master as its ``RunResults`` by cosim/api.py.

An observer has ``variables`` [(instance, variable)] and ``interval_ticks`` (a sample every that
many base ticks, from tick 0 to the last one at or before the stop), and three methods:

- ``start(columns, rows, row_time)``: before the first sample; ``columns`` are "inst.var" in the
  order of ``variables``, ``rows`` the samples a complete run gives, ``row_time`` the seconds
  between samples (row k at the run's start time + k * row_time: ``SampleChunk.time``);
- ``observe(chunk)``: consecutive samples (a ``SampleChunk``), whenever the master regains control
  from its loop: at most every ``CHUNK_WALL`` of wall time (cosim/engine/master.py) and whenever a chunk
  buffer is full, so an observer that streams to disk writes at least that often;
- ``stop(status)``: after the last chunk, with the run's status ("complete", "failed", "interrupted").

One that wants the run's coupling estimate (cosim/engine/coupling.py) as soon as the run has one
also has ``coupling_estimated(summary, history)``, called just before ``stop`` with the summary's
"coupling" section and the value history (RunResult.coupling), when the run estimated it.

The master groups the observers by interval into ``Sampler``s: one set of Get calls per
instance and type for every variable any observer of that interval wants, into a chunk buffer
of typed rows the Python loop and the compiled loop (cosim/engine/native) both write; a chunk
gives them as float64 (``values``) and typed (``records``). A sample at tick k is
taken before anything runs at k, so every sampled instance is exactly at that communication point.
"""

from __future__ import annotations

import ctypes
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np
from numpy.lib.recfunctions import structured_to_unstructured, unstructured_to_structured

from ..fmi.base import TRANSFERABLE, Instance
from ..fmi.description import OBJECT_TYPES, VALUE_TYPES
from .transfers import buffer_dtype, pointer_to, value_array

CHUNK_ROWS = 8192  # rows of a chunk buffer (more when one period of the schedule needs more)
NEVER = np.iinfo(np.int64).max


class SampleChunk:
    """Samples first_row .. first_row + rows - 1 of a run, every column of one observer.

    ``values``: (rows, columns) float64, valid during observe() only (copy what you keep).
    ``records``: the same rows typed, a structured array with one field per column in its type's
    dtype (int64 for an Int64, bool for a Boolean, str for a String, bytes for a Binary); ``values``
    holds them as float64 (NaN for a String or Binary), made when first asked for."""

    def __init__(
        self,
        first_row: int,
        row_time: float,
        columns: tuple[str, ...],
        values: np.ndarray | None = None,
        typed: np.ndarray | None = None,
        start_time: float = 0.0,  # s: the time of row 0 (the run's start)
    ):
        self.first_row, self.row_time, self.columns = first_row, row_time, columns
        self._values, self._typed = values, typed
        self.start_time = start_time

    @property
    def values(self) -> np.ndarray:
        if self._values is None:
            self._values = as_floats(self._typed)
        return self._values

    @property
    def rows(self) -> int:
        return len(self._typed) if self._typed is not None else len(self._values)

    @property
    def time(self) -> np.ndarray:
        return self.start_time + np.arange(self.first_row, self.first_row + self.rows) * self.row_time

    @property
    def records(self) -> np.ndarray:
        """The rows typed, as a structured array (fields named by the columns)."""
        if self._typed is None:
            self._typed = unstructured_to_structured(np.asarray(self._values, np.float64), record_dtype(self.columns))
        return self._typed


def record_dtype(columns, types=None) -> np.dtype:
    """A sample row's dtype: per column the recorded dtype of its master type (cosim/fmi/description.py's
    VALUE_TYPES; all Real when ``types`` is None), packed."""
    types = types or ["Real"] * len(columns)
    return np.dtype([(c, VALUE_TYPES[t].record) for c, t in zip(columns, types)])


def as_floats(rows: np.ndarray) -> np.ndarray:
    """Typed rows as (rows, columns) float64: a view when every column is a float64, else each
    number converted (NaN for String and Binary)."""
    names = rows.dtype.names
    if all(rows.dtype.fields[n][0] == np.float64 for n in names):
        return structured_to_unstructured(rows, dtype=np.float64, copy=False)
    out = np.full((len(rows), len(names)), np.nan)
    for k, n in enumerate(names):
        if rows.dtype.fields[n][0].kind != "O":
            out[:, k] = rows[n]
    return out


def blank(rows: np.ndarray, types) -> np.ndarray:
    """Typed rows with their String and Binary fields empty ("" and b"", not numpy's 0)."""
    for name, t in zip(rows.dtype.names, types):
        if t in OBJECT_TYPES:
            rows[name] = "" if t == "String" else b""
    return rows


class Observer(Protocol):
    variables: Sequence[tuple[str, str]]
    interval_ticks: int

    def start(self, columns: list[str], rows: int, row_time: float) -> None: ...

    def observe(self, chunk: SampleChunk) -> None: ...

    def stop(self, status: str) -> None: ...


@dataclass(frozen=True, eq=False)
class CrashRows:
    """What an observer streaming to a file gives (its ``crash_rows()``, optional) so that the rows
    of a process dying of a fatal signal reach the file (cosim/engine/native/crash_rows.h): the
    file's descriptor, its header for 0 rows and where its count is, the rows it holds (a one-int64
    array the observer keeps up to date), its record (``dtype``: "time", then ``columns``, each
    with the bytes of the chunk's field, unless ``text``: a String or Binary column, whose values
    only Python has), and the marker file written then."""

    fd: int
    header: bytes
    count_at: int
    rows_in_file: np.ndarray
    dtype: np.dtype
    columns: tuple[str, ...]
    text: bool
    marker: Path


# What a failed write of the results is wrapped in: ``attempt(what, function, *args)`` calls it and,
# when the run did not complete, keeps an OSError as "<what>: <error>" for the run's error instead
# of raising it (the master's; a complete run's failed write raises)
Attempt = Callable[..., object]


class RunResults(Protocol):
    """Where a run's recording goes and what the run leaves on the disk, handed to the Master, which
    makes none (cosim/results/folder.py: ``ResultsFolder`` for signals.npy, signals.csv and
    summary.json, ``MemoryResults`` for the recording in memory; cosim/api.py chooses). Its
    ``observers`` (the recorder of the system's [record], if any) observe the run before any other."""

    folder: Path | None  # the results folder, where the run's checkpoints go too; None: in memory
    observers: list[Observer]

    def begin(self, resumed_from: float | None) -> None:
        """Before anything runs: the folder checked for room, the run's status "running"."""

    def checkpoint_rows(self) -> int | None:
        """The rows of the recording a checkpoint saved now vouches for, made durable first."""

    def columns(self) -> list[str]:
        """The recorded columns but time."""

    def table(self) -> dict[str, np.ndarray]:
        """What was recorded: {"time": array, "inst.var": array, ...}."""

    def finish(self, attempt: Attempt) -> None:
        """The observers stopped: what is written from the recording (signals.csv)."""

    def write_summary(self, summary: dict, attempt: Attempt) -> None:
        """The run's summary (summary.json), written last."""

    def kept_rows(self) -> Path | None:
        """Where the rows of a failed run are (signals.csv, or the stream when it was not written)."""


@dataclass(frozen=True, eq=False)
class SampleGroup:
    """One Get<type> of one instance's sampled variables, into columns of a sample row."""

    instance: int  # index in the op table
    type: str
    vrs: ctypes.Array
    n: int
    columns: np.ndarray  # intp: the sampler column of each value
    scratch: np.ndarray  # where Get<type> writes (NP_TYPES[type], or bytes objects)
    target: object  # ctypes pointer to scratch (String, Binary: scratch itself)
    fn: object  # the instance's raw Get<type>


class Sampler:
    """The samples of one interval for every observer that asked for it.

    ``chunk`` holds the rows typed (``record_dtype``: a float64 for a Real, an int8 for an Int8, a
    bool for a Boolean, ..., str and bytes objects for a String and a Binary); both loops write it
    (the compiled one each value at its field's byte offset, a String's and a Binary's through
    Python, cosim/engine/native_loop.py)."""

    def __init__(
        self,
        interval_ticks: int,
        observers: list,
        li: list[Instance],
        names: list[str],
        stop_ticks: int,
        base_tick: float,
        min_capacity: int,
        start_time: float = 0.0,
    ):
        self.interval_ticks, self.base_tick, self.start_time = interval_ticks, base_tick, start_time
        self.row_time = interval_ticks * base_tick
        self.variables: list[tuple[str, str]] = []
        for obs in observers:
            self.variables += [v for v in map(tuple, obs.variables) if v not in self.variables]
        self.columns = [f"{i}.{v}" for i, v in self.variables]
        index = {n: k for k, n in enumerate(names)}
        self.types = [li[index[i]].type_of(v) for i, v in self.variables]
        self.groups = _sample_groups(self.variables, li, names)
        self.last_tick = stop_ticks // interval_ticks * interval_ticks
        total = stop_ticks // interval_ticks + 1
        self.dtype = record_dtype(self.columns, self.types)
        self.chunk = blank(np.zeros(min(total, max(CHUNK_ROWS, min_capacity)), self.dtype), self.types)
        # every column a Real: the rows as a (rows, columns) float64 array, the same memory
        self.flat = as_floats(self.chunk) if all(t == "Real" for t in self.types) else None
        self.fields = [[self.chunk[self.columns[c]] for c in g.columns] for g in self.groups]
        self.next_tick, self.filled = 0, 0
        self.li = li
        self.clients = []  # (observer, its columns in the chunk or None for all, their names)
        for obs in observers:
            cols = [self.variables.index(tuple(v)) for v in obs.variables]
            names = tuple(self.columns[c] for c in cols)
            self.clients.append((obs, None if cols == list(range(len(self.columns))) else list(names), names))
            obs.start(list(names), total, self.row_time)

    @property
    def first_row(self) -> int:
        """The run's row index of the chunk's first row."""
        return self.next_tick // self.interval_ticks - self.filled

    def take(self) -> None:
        """The sample at next_tick (the Python loop's; the compiled loop does the same in C)."""
        for k, g in enumerate(self.groups):
            status = g.fn(self.li[g.instance].component, g.vrs, g.n, g.target)
            if status > 1:
                time = self.start_time + self.next_tick * self.base_tick
                self.li[g.instance].fail(f"fmi2Get{g.type} (sampling)", time, status)
            self.write(k, self.filled)
        self.filled += 1
        self.next_tick += self.interval_ticks
        if self.filled == len(self.chunk):
            self.deliver()

    def write(self, k: int, row: int) -> None:
        """Group k's values (in its scratch) into row ``row`` of the chunk: numbers cast to their
        field (a Boolean's int to bool), a String's UTF-8 decoded (undecodable bytes kept as
        surrogate escapes)."""
        g = self.groups[k]
        if self.flat is not None:
            self.flat[row, g.columns] = g.scratch
        elif g.type == "String":
            for field, value in zip(self.fields[k], g.scratch):
                field[row] = value.decode("utf-8", "surrogateescape")
        else:
            for field, value in zip(self.fields[k], g.scratch):
                field[row] = value

    def deliver(self) -> None:
        """Hand the chunk's rows to every observer and empty it."""
        if not self.filled:
            return
        rows, first = self.chunk[: self.filled], self.first_row
        for obs, cols, names in self.clients:
            mine = rows if cols is None else rows[cols]
            obs.observe(SampleChunk(first, self.row_time, names, typed=mine, start_time=self.start_time))
        self.filled = 0


def _sample_groups(variables: list[tuple[str, str]], li: list[Instance], names: list[str]) -> list[SampleGroup]:
    """One group per (instance, type), in the order of first appearance."""
    index = {n: k for k, n in enumerate(names)}
    by_key: dict[tuple[str, str], list[tuple[int, str]]] = {}
    for col, (inst, var) in enumerate(variables):
        by_key.setdefault((inst, li[index[inst]].type_of(var)), []).append((col, var))
    groups = []
    for (inst, t), items in by_key.items():
        k = index[inst]
        scratch = np.zeros(len(items), dtype=buffer_dtype(t))
        groups.append(
            SampleGroup(
                instance=k,
                type=t,
                vrs=value_array(li[k].vrs([v for _, v in items])),
                n=len(items),
                columns=np.array([c for c, _ in items], dtype=np.intp),
                scratch=scratch,
                target=pointer_to(scratch, 0, t),
                fn=li[k].transfer_function("Get", t),
            )
        )
    return groups


def check_observer(observer, system) -> None:
    """Refuse an observer whose request the system cannot serve, naming what is wrong."""
    n = observer.interval_ticks
    if not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"observer {observer!r}: interval_ticks = {n!r} is not a positive whole number of base ticks")
    for inst, var in observer.variables:
        if inst not in system.instances:
            raise ValueError(f"observer {observer!r}: no instance {inst!r} in system {system.name!r}")
        if var not in system.instances[inst].fmu.variables:
            raise ValueError(f"observer {observer!r}: instance {inst!r} has no variable {var!r}")
        if system.instances[inst].fmu.variables[var].type not in TRANSFERABLE:
            raise ValueError(f"observer {observer!r}: {inst}.{var} is of a type the master does not sample")


class SamplingPlan:
    """Every sampler of a run, and the next tick any of them samples at."""

    def __init__(self, observers: list, li: list[Instance], names: list[str], system, period: int):
        by_interval: dict[int, list] = {}
        for obs in observers:
            if obs.variables:
                by_interval.setdefault(int(obs.interval_ticks), []).append(obs)
            else:  # nothing to sample: told so, and never called again until stop
                obs.start([], 0, obs.interval_ticks * system.base_tick)
        # a chunk must hold what one period (and the samples left before it) can take: see cosim_loop.c
        self.samplers = [
            Sampler(n, group, li, names, system.stop_ticks, system.base_tick, 2 * (period // n) + 2, system.start_time)
            for n, group in sorted(by_interval.items())
        ]

    def next_due(self) -> int:
        due = [s.next_tick for s in self.samplers if s.next_tick <= s.last_tick]
        return min(due) if due else NEVER

    def take_until(self, tick: int) -> int:
        """Take every sample due at or before ``tick``; returns the next due tick."""
        for s in self.samplers:
            while s.next_tick <= tick and s.next_tick <= s.last_tick:
                s.take()
        return self.next_due()

    def deliver(self) -> None:
        for s in self.samplers:
            s.deliver()
