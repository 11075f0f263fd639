"""A run interrupted in the test's own process once it has recorded some rows (as Ctrl-C does), its
checkpoint read back, and the bitwise comparison of a resumed run's table with a reference's."""

from __future__ import annotations

import json

import numpy as np
import pytest

from cosim.api import master_for
from cosim.engine.checkpoint import Checkpoint

from .runs import bits


class InterruptAt:
    """An observer that raises KeyboardInterrupt (as Ctrl-C does) once ``rows`` rows were taken."""

    def __init__(self, system, rows: int):
        self.variables, self.interval_ticks, self.rows, self.seen = system.record[:1], system.record_ticks, rows, 0

    def start(self, columns, rows, row_time):
        pass

    def observe(self, chunk):
        self.seen += chunk.rows
        if self.seen >= self.rows and self.rows:
            self.rows = 0
            raise KeyboardInterrupt

    def stop(self, status):
        pass


def interrupted(system, out, engine: str, rows: int, **options) -> Checkpoint:
    """The last checkpoint of a run of ``system`` into ``out`` interrupted after ``rows`` rows."""
    m = master_for(system, out, progress=False, engine=engine, **options)
    m.add_observer(InterruptAt(system, rows))
    with pytest.raises(KeyboardInterrupt):
        m.run()
    return Checkpoint.load(out)


def same_tables(a: dict, b: dict) -> None:
    """The same columns in the same order, bitwise equal."""
    assert list(a) == list(b)
    for name in a:
        np.testing.assert_array_equal(bits(a[name]), bits(b[name]), err_msg=name)


def same_results(folder, reference) -> None:
    """Two complete runs' folders: signals.npy byte for byte, signals.csv character for character,
    the scenario's metrics and the rows equal."""
    assert (folder / "signals.npy").read_bytes() == (reference / "signals.npy").read_bytes()
    assert (folder / "signals.csv").read_text() == (reference / "signals.csv").read_text()
    got, want = (json.loads((f / "summary.json").read_text()) for f in (folder, reference))
    assert got["status"] == want["status"] == "complete"
    assert got["metrics"] == want["metrics"] and got["rows"] == want["rows"]
