"""The results of a run as observers of it, in the manner of libcosim's ``file_observer``: the Master
(cosim/engine/master.py) samples and hands chunks to observers; these record them and write what a
run leaves behind. cosim/api.py attaches one to every run (``results_for``).

- ``ResultsFolder``: a run into a results folder. Before anything runs the folder is checked for
  room and ``summary.json`` says "running" (a run that dies leaves it so); the system's [record]
  is streamed to ``signals.npy`` as the run goes (cosim/results/stream.py, continued from a
  checkpoint's rows on resume); at the end ``signals.csv`` is written from it, then the run's
  summary (``summary.json``), atomically, then ``report.html`` (cosim/results/report.py) unless
  ``report`` is False.
- ``MemoryResults``: a run without a folder, its [record] in one numpy buffer
  (cosim/results/recorder.py; cosim/model/system.py refuses a recording too large for memory).

Both give the run's table (``table()``), which the Master puts in its RunResult.
"""

from __future__ import annotations

import os
import sys
import time as _time
from pathlib import Path

import numpy as np

from ..engine.observers import Attempt, Observer
from ..model.system import System, check_recording_fits_in_memory
from .atomic import atomic_write_json
from .recorder import Recorder
from .stream import CRASH, SIGNALS, StreamRecorder, check_results_folder, results_bytes
from .summary import REPORT

SUMMARY, CSV = "summary.json", "signals.csv"


class MemoryResults:
    """The recording of a run without a results folder (``record``: of the system's [record];
    False: nothing is recorded but the time of no rows)."""

    folder: Path | None = None

    def __init__(self, system: System, record: bool = True):
        if record:
            check_recording_fits_in_memory(system)
        self.recorder = Recorder.for_system(system) if record else Recorder([], 1)
        self.observers: list[Observer] = [self.recorder] if record else []

    def begin(self, resumed_from: float | None) -> None:
        pass

    def checkpoint_rows(self) -> int | None:
        return None

    def columns(self) -> list[str]:
        return self.recorder.columns

    def table(self) -> dict[str, np.ndarray]:
        return self.recorder.table()

    def finish(self, attempt: Attempt) -> None:
        pass

    def write_summary(self, summary: dict, attempt: Attempt) -> None:
        pass

    def kept_rows(self) -> Path | None:
        return None


class ResultsFolder(MemoryResults):
    """A run's results folder ``folder`` (see the module doc). ``record``: stream the system's
    [record] (False: summary.json and a signals.csv of no columns only); ``resume_rows``: the rows of
    signals.npy a checkpoint vouches for, from which a resumed run continues it; ``recorder``: the
    recording to use instead (one in memory, for the benchmark: signals.csv is then written from it)."""

    def __init__(
        self,
        system: System,
        folder: Path | str,
        record: bool = True,
        resume_rows: int | None = None,
        recorder: Recorder | None = None,
        report: bool = True,
    ):
        self.system, self.folder, self.report = system, Path(folder), report
        if recorder is None and record:
            recorder = StreamRecorder.for_system(system, self.folder / SIGNALS, resume_rows=resume_rows)
        self.recorder = recorder if recorder is not None else Recorder([], 1)
        self.observers = [recorder] if recorder is not None else []
        self.resumed = resume_rows is not None
        # whether this run wrote its signals.csv (one left from an earlier run is no record of it)
        self.csv_written = False

    def begin(self, resumed_from: float | None) -> None:
        """Room for the results, and summary.json saying "running" (replaced when the run ends)."""
        sys_ = self.system
        check_results_folder(self.folder, results_bytes(sys_, bool(self.observers)))
        (self.folder / CRASH).unlink(missing_ok=True)  # an earlier run's death is not this run's
        atomic_write_json(
            self.folder / SUMMARY,
            {
                "system": sys_.name,
                "file": str(sys_.path),
                "status": "running",
                "error": "the run has not finished (if no process is running it, it died)",
                "stop_time": sys_.stop_time,
                "pid": os.getpid(),
                "started": _time.strftime("%Y-%m-%dT%H:%M:%S%z"),
                "resumed_from": resumed_from,
            },
        )

    def checkpoint_rows(self) -> int | None:
        """The rows streamed so far, synced to the disk first (a recording in memory: its rows)."""
        if not self.observers:
            return None
        if isinstance(self.recorder, StreamRecorder):
            self.recorder.sync()
        return self.recorder.rows

    def finish(self, attempt: Attempt) -> None:
        self.csv_written = False
        attempt(f"{CSV} not written", self._write_csv)

    def _write_csv(self) -> None:
        self.recorder.write_csv(self.folder / CSV)
        self.csv_written = True

    def write_summary(self, summary: dict, attempt: Attempt) -> None:
        if self.system.notes:  # what the system's reader read leniently (an SSP from another tool)
            summary = {**summary, "notes": list(self.system.notes)}
        attempt(f"{SUMMARY} not written", atomic_write_json, self.folder / SUMMARY, summary)
        if self.report:
            attempt(f"{REPORT} not written", report_or_note, self.folder, self.system, summary)

    def kept_rows(self) -> Path:
        return self.folder / (CSV if self.csv_written else SIGNALS)


def report_or_note(folder: Path, system: System, summary: dict | None = None, data: dict | None = None) -> Path | None:
    """``folder``'s report.html (cosim/results/report.py; ``data``: its signals prepared before);
    where plotly is missing, a note on stderr instead (the run's other results are whole without it)."""
    from .report import ReportUnavailable, write_report  # the page's module only for a report

    try:
        return write_report(folder, system, summary, data=data)
    except ReportUnavailable as exc:
        print(f"note: {REPORT} not written: {exc}", file=sys.stderr)
        return None


def results_for(
    system: System,
    folder: Path | str | None = None,
    record: bool = True,
    resume_rows: int | None = None,
    report: bool = True,
) -> MemoryResults:
    """The results of a run of ``system``: into ``folder`` (with its report.html unless ``report``
    is False), else in memory."""
    if folder is None:
        return MemoryResults(system, record)
    return ResultsFolder(system, folder, record, resume_rows, report=report)
