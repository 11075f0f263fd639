"""Recording: the in-memory observer of a run (cosim/engine/observers.py), and writing CSV.

The recorder keeps every sample of its variables in one numpy buffer allocated for the whole run
(cosim/model/system.py refuses a recording too large for memory); the master uses it for a run
without a results folder, and cosim/results/stream.py's StreamRecorder, which writes to disk as the
run goes, for a run with one. Files are written atomically (cosim/results/atomic.py).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .atomic import atomic_open


# rows formatted at a time when writing CSV: the text of a block is held in memory once (25 bytes
# a value at most), and Python's formatter, when the compiled one is not built, holds the GIL for
# a block, which short ones let the render pool's sender thread interleave with
CSV_BLOCK_ROWS = 500


def write_csv_blocks(csv: Path | str, names, blocks) -> None:
    """A CSV file, atomically: the header line of ``names``, then the rows of each float64 block
    (rows, len(names)), every value as "%.17g" (np.savetxt's text), by the compiled formatter when
    it is built (cosim/engine/native/csv_text.c, some six times faster), else by Python's '%'."""
    from ..engine.native_loop import csv_rows  # the compiled library's binding: imported when a CSV is written

    row = ",".join(["%.17g"] * len(names)) + "\n"
    with atomic_open(Path(csv), "wb") as f:
        f.write((",".join(names) + "\n").encode())
        for block in blocks:
            for first in range(0, len(block), CSV_BLOCK_ROWS):
                rows = block[first : first + CSV_BLOCK_ROWS]
                text = csv_rows(rows)
                f.write(text if text is not None else ((row * len(rows)) % tuple(rows.ravel().tolist())).encode())


class Recorder:
    """The in-memory observer (see cosim/engine/observers.py): every sample of ``variables`` [(instance,
    variable)] every ``interval_ticks``, in one buffer allocated for the whole run at ``start``."""

    def __init__(
        self, variables: list[tuple[str, str]], interval_ticks: int, row_time: float = 0.0, start_time: float = 0.0
    ):
        self.variables = [tuple(v) for v in variables]
        self.start_time = start_time  # s: the time of row 0
        self.interval_ticks = interval_ticks
        self.columns = [f"{i}.{v}" for i, v in self.variables]
        self.row_time = row_time
        self.rows = 0
        self.data = np.zeros((0, len(self.columns)))

    @classmethod
    def for_system(cls, system) -> Recorder:
        """The recorder of the system file's [record] section."""
        return cls(system.record, system.record_ticks, system.record_ticks * system.base_tick, system.start_time)

    def start(self, columns: list[str], rows: int, row_time: float) -> None:
        self.data = np.zeros((rows, len(self.columns)))
        self.rows, self.row_time = 0, row_time

    def observe(self, chunk) -> None:
        end = chunk.first_row + chunk.rows
        self.data[chunk.first_row : end] = chunk.values
        self.rows = end

    def stop(self, status: str) -> None:
        pass

    @property
    def time(self) -> np.ndarray:
        return self.start_time + np.arange(self.rows) * self.row_time

    def table(self) -> dict:
        """Recorded signals so far: {"time": array, "inst.var": array, ...}."""
        out = {"time": self.time}
        for k, c in enumerate(self.columns):
            out[c] = self.data[: self.rows, k]
        return out

    def write_csv(self, path: Path) -> None:
        write_csv_blocks(path, ["time"] + self.columns, [np.column_stack([self.time, self.data[: self.rows]])])


def read_csv(path: Path) -> dict:
    """A results CSV back as {"time": array, "inst.var": array, ...}."""
    path = Path(path)
    with open(path) as f:
        header = f.readline().strip().split(",")
    with open(path) as f:
        has_rows = len(f.readline()) > 0 and len(f.readline().strip()) > 0
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2) if has_rows else np.zeros((0, len(header)))
    return {name: data[:, k] for k, name in enumerate(header)}
