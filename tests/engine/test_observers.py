"""Observers of a run (cosim/engine/observers.py): a second observer next to the recorder, or one in its
place, sees exactly the recorder's samples, with either engine, and changes no result.

Comparisons are exact (np.array_equal): the samples are the same fmi2Get calls at the same
ticks, whoever receives them."""

from __future__ import annotations

import io

import numpy as np
import pytest

import cosim.engine.master
import cosim.engine.native_loop as native
from cosim.engine.master import CosimError, Master
from cosim.model.system import load_system
from helpers import ROOT
from helpers.systems import connection, counter_instance, write_system

DRAW_M = ROOT / "cosim" / "mrobot" / "systems" / "draw_m.toml"
ENGINES = ["python"] + (["native"] if native.library() is not None else [])
MS = 1e-3


class RunningMax:
    """A second observer: every chunk it was handed (copied), its running maximum per column."""

    def __init__(self, variables, interval_ticks: int):
        self.variables, self.interval_ticks = list(variables), interval_ticks
        self.chunks: list[np.ndarray] = []
        self.maximum = None
        self.rows = 0
        self.status = None

    def start(self, columns, rows, row_time):
        self.columns, self.expected_rows, self.row_time = columns, rows, row_time

    def observe(self, chunk):
        assert chunk.first_row == self.rows, "chunks must be consecutive"
        assert list(chunk.columns) == self.columns
        self.chunks.append(chunk.values.copy())
        top = chunk.values.max(axis=0)
        self.maximum = top if self.maximum is None else np.maximum(self.maximum, top)
        self.rows += chunk.rows

    def stop(self, status):
        self.status = status

    def samples(self) -> np.ndarray:
        return np.concatenate(self.chunks) if self.chunks else np.zeros((0, len(self.columns)))


class CsvStream:
    """A streaming recorder: every chunk appended to a CSV as it arrives (what replaces the
    in-memory recorder when a run does not fit in memory)."""

    def __init__(self, variables, interval_ticks: int, path):
        self.variables, self.interval_ticks, self.path = list(variables), interval_ticks, path
        self.writes = 0

    def start(self, columns, rows, row_time):
        self.file = open(self.path, "w", newline="")  # noqa: SIM115 - open from start() to stop()
        self.file.write(",".join(["time"] + columns) + "\n")

    def observe(self, chunk):
        buf = io.StringIO()
        np.savetxt(buf, np.column_stack([chunk.time, chunk.values]), delimiter=",", fmt="%.17g")
        self.file.write(buf.getvalue())
        self.file.flush()
        self.writes += 1

    def stop(self, status):
        self.file.close()


def _table_array(table: dict, columns: list[str]) -> np.ndarray:
    return np.column_stack([table[c] for c in columns])


def _same(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for k in a:
        assert np.array_equal(a[k], b[k]), k


@pytest.fixture(scope="module")
def system():
    return load_system(DRAW_M, {"stop_time": 0.4})


@pytest.fixture(scope="module")
def recorder_only(system):
    return {engine: Master(system, engine=engine).run() for engine in ENGINES}


@pytest.mark.parametrize("engine", ENGINES)
def test_a_second_observer_sees_the_recorders_samples_and_changes_nothing(engine, system, recorder_only, monkeypatch):
    monkeypatch.setattr(cosim.engine.master, "CHUNK_WALL", 1e-6)  # many chunks: their boundaries must not show
    m = Master(system, engine=engine)
    second = RunningMax(system.record, system.record_ticks)
    m.add_observer(second)
    result = m.run()
    assert m.engine_used == engine and result.status == "complete"
    _same(result.table, recorder_only[engine].table)  # the results are unchanged
    _same(result.table, recorder_only[ENGINES[0]].table)  # and the engines agree
    columns = [f"{i}.{v}" for i, v in system.record]
    assert second.columns == columns and second.status == "complete"
    assert second.rows == second.expected_rows == len(result.time) == 401
    assert len(second.chunks) > 1
    assert np.array_equal(second.samples(), _table_array(result.table, columns))
    assert np.array_equal(second.maximum, _table_array(result.table, columns).max(axis=0))


@pytest.mark.parametrize("engine", ENGINES)
def test_an_observer_of_its_own_variables_and_interval(engine, system, recorder_only):
    """Every 5th record tick, two variables (a Real and an Integer) in another order."""
    m = Master(system, engine=engine)
    coarse = RunningMax([("sup", "status"), ("arm", "q[2]")], 5 * system.record_ticks)
    m.add_observer(coarse)
    result = m.run()
    _same(result.table, recorder_only[engine].table)
    assert coarse.columns == ["sup.status", "arm.q[2]"]
    expected = _table_array(result.table, coarse.columns)[::5]
    assert coarse.rows == len(expected) == 81
    assert np.array_equal(coarse.samples(), expected)


@pytest.mark.parametrize("engine", ENGINES)
def test_a_streaming_recorder_in_place_of_the_in_memory_one_writes_the_same_csv(engine, system, tmp_path):
    reference = Master(system, tmp_path / "memory", engine=engine).run()
    stream = CsvStream(system.record, system.record_ticks, tmp_path / "stream.csv")
    m = Master(system, engine=engine, record=False)
    m.add_observer(stream)
    result = m.run()
    assert result.status == "complete" and list(result.table) == ["time"]  # nothing kept in memory
    assert stream.writes >= 1
    assert (tmp_path / "stream.csv").read_text() == (tmp_path / "memory" / "signals.csv").read_text()
    assert reference.status == "complete"


@pytest.mark.parametrize("engine", ENGINES)
def test_observers_receive_the_samples_up_to_a_failure(engine, tmp_path):
    body = counter_instance("a", MS, u=1.0) + counter_instance("b", 3 * MS, fail_at=0.05) + connection("a.x", "b.u")
    path = write_system(
        tmp_path, body, stop_time=0.099, base_tick=MS, interval=3 * MS, record=["a.x", "b.x", "b.n_steps"]
    )
    system = load_system(path)
    m = Master(system, engine=engine)
    second = RunningMax(system.record, system.record_ticks)
    m.add_observer(second)
    with pytest.raises(CosimError) as info:
        m.run()
    table = info.value.result.table
    assert second.status == "failed" and second.rows == len(table["time"]) == 17
    assert np.array_equal(second.samples(), _table_array(table, second.columns))


def test_an_observer_asking_for_what_the_system_lacks_is_refused(system):
    m = Master(system)
    with pytest.raises(ValueError, match="'arm' has no variable 'nope'"):
        m.add_observer(RunningMax([("arm", "nope")], 1))
    with pytest.raises(ValueError, match="no instance 'ghost'"):
        m.add_observer(RunningMax([("ghost", "x")], 1))
    with pytest.raises(ValueError, match="interval_ticks = 0"):
        m.add_observer(RunningMax([("arm", "q[1]")], 0))
