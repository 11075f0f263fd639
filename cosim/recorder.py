"""Recording: an observer of the run that never changes what the algorithm does.

Values are sampled at the record interval into numpy buffers allocated once for the whole run
(one get call per recorded instance and type per sample). Results are written atomically: to a
temporary file in the same folder, then ``os.replace``, so a reader (or a run interrupted while
writing) never sees a half-written CSV or JSON. SIGINT is held back while a file is written.
"""
from __future__ import annotations

import contextlib
import io
import json
import os
import signal
import threading
from ctypes import POINTER, c_uint
from pathlib import Path

import numpy as np

from .fmu_loader import C_TYPES

NP_TYPES = {"Real": np.float64, "Integer": np.int32, "Boolean": np.int32}


@contextlib.contextmanager
def sigint_deferred():
    """Hold a Ctrl-C until the block is done (only possible in the main thread)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    pending = []
    old = signal.signal(signal.SIGINT, lambda *a: pending.append(a))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)
        if pending and callable(old):
            old(*pending[0])


def atomic_write_text(path: Path, text: str) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with sigint_deferred():
        with open(tmp, "w", newline="") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)


def atomic_write_json(path: Path, data: dict) -> None:
    atomic_write_text(path, json.dumps(data, indent=2, sort_keys=False, default=_json_default) + "\n")


def _json_default(x):
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, Path):
        return str(x)
    raise TypeError(f"{type(x).__name__} is not JSON serializable")


class Recorder:
    """Samples ``variables`` [(instance, scalar)] of loaded instances into pre-allocated buffers."""

    def __init__(self, loaded: dict, variables: list, n_rows: int, dt_row: float, columns: list | None = None):
        self.columns = columns if columns is not None else [f"{i}.{v}" for i, v in variables]
        self.dt_row = dt_row
        self.n_rows = n_rows
        self.rows = 0
        self.data = np.zeros((n_rows, len(self.columns)))
        self._groups = []   # (get function, component, vr array, n, scratch array view, column indices)
        by_key: dict[tuple[str, str], list[tuple[int, str]]] = {}
        for col, (inst, var) in enumerate(variables):
            by_key.setdefault((inst, loaded[inst].type_of(var)), []).append((col, var))
        for (inst, t), items in by_key.items():
            li = loaded[inst]
            vrs = (c_uint * len(items))(*[li.vr(v) for _, v in items])
            scratch = np.zeros(len(items), dtype=NP_TYPES[t])
            ptr = scratch.ctypes.data_as(POINTER(C_TYPES[t]))
            cols = np.array([c for c, _ in items], dtype=np.intp)
            self._groups.append((li, li.fn[f"Get{t}"], li.component, vrs, len(items), ptr, scratch, cols))

    def sample(self, time: float) -> None:
        if self.rows >= self.n_rows:
            return
        row = self.data[self.rows]
        for li, get, comp, vrs, n, ptr, scratch, cols in self._groups:
            status = get(comp, vrs, n, ptr)
            if status > 1:
                li.fail("fmi2Get (recording)", time, status)
            row[cols] = scratch
        self.rows += 1

    @property
    def time(self) -> np.ndarray:
        return np.arange(self.rows) * self.dt_row

    def table(self) -> dict:
        """Recorded signals so far: {"time": array, "inst.var": array, ...}."""
        out = {"time": self.time}
        for k, c in enumerate(self.columns):
            out[c] = self.data[:self.rows, k]
        return out

    def write_csv(self, path: Path) -> None:
        header = ",".join(["time"] + self.columns)
        block = np.column_stack([self.time, self.data[:self.rows]]) if self.rows else np.zeros((0, 1 + len(self.columns)))
        buf = io.StringIO()
        np.savetxt(buf, block, delimiter=",", header=header, comments="", fmt="%.17g")
        atomic_write_text(path, buf.getvalue())


def read_csv(path: Path) -> dict:
    """A results CSV back as {"time": array, "inst.var": array, ...}."""
    path = Path(path)
    with open(path) as f:
        header = f.readline().strip().split(",")
    with open(path) as f:
        has_rows = len(f.readline()) > 0 and len(f.readline().strip()) > 0
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2) if has_rows else np.zeros((0, len(header)))
    return {name: data[:, k] for k, name in enumerate(header)}

