"""The co-simulation master: runs a validated System on fmpy-loaded FMUs by its integer-tick schedule.

    result = run_system(load_system("cosim/mrobot/systems/energy.toml"), out_dir="results/energy")

Per-step cost is kept low by design (the performance issue compares it with libcosim): every
connected output of an instance lives in one master-side numpy buffer per type, and each instance
has pre-built value-reference arrays, so one GET is one fmi2GetReal per source instance, one SET is
a numpy gather into a pre-allocated array plus one fmi2SetReal per target, and nothing is allocated
in the loop (with zero-order hold). The loop only walks the flat op table of cosim/model/schedule.py,
taking the samples due at a tick before its operations for the run's observers (cosim/engine/observers.py:
the in-memory Recorder and any other), who receive them in chunks whenever the loop returns.
The same loop runs in Python (python_loop.py) or compiled (native_loop.py over native/), chosen by ``engine``; with
extrapolation (or the coupling estimate) both work on the value history of cosim/engine/coupling.py.

Initialization: every instance enters initialization mode with its parameters set; outputs are then
passed to connected inputs in dependency order until nothing changes (the FMUs recompute their
outputs from the inputs set in initialization mode), so the first step starts from consistent values.

Failure: when an FMI call returns fmi2Discard or worse the run stops; the results recorded so far
are written (atomically) and a CosimError names the instance, call, time, status and the FMU's last
log lines. Ctrl-C likewise writes what was recorded, then lets the KeyboardInterrupt through. A
write of the results that fails mid-run (the disk full) ends the run "failed" alike, with every
whole row kept in the stream and what could not be written named in the error.

Death: with an out_dir the recorder streams to out_dir/signals.npy as the run goes (cosim/results/stream.py)
and summary.json says "running" until the run ends, so a killed process leaves every row written
and a status that says it did not finish. Checkpoints (cosim/engine/checkpoint.py) let a run resume.
"""

from __future__ import annotations

import contextlib
import os
import time as _time
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..fmi.base import FmuError, Instance
from ..fmi.loading import LoadedSystem
from ..model.schedule import schedule_for
from ..model.system import PathLike, System, check_recording_fits_in_memory
from ..results.atomic import atomic_write_json
from ..results.recorder import Recorder
from ..results.stream import SIGNALS, StreamRecorder, check_results_folder, results_bytes
from .checkpoint import Checkpoint, Checkpointing, restore
from .coupling import History, power_bonds
from .observers import Observer, SamplingPlan, check_observer
from .python_loop import PythonLoop
from .transfers import Transfers

INIT_PASSES = 20  # output -> input propagation passes in initialization mode, at most
CHUNK_WALL = 0.1  # s of wall time per call of the loop at most: observers, progress bar and Ctrl-C get control
ENGINES = ("auto", "python", "native")


class CosimError(RuntimeError):
    """The run stopped on a failed FMI call, or on writing its results (the disk full, the folder
    gone); ``result`` holds what was recorded (already written, as far as the disk allowed)."""

    def __init__(self, message: str, result: RunResult, cause: FmuError | OSError):
        super().__init__(message)
        self.result, self.cause = result, cause


@dataclass
class RunResult:
    system: System
    status: str  # "complete", "failed", "interrupted"
    table: dict[str, np.ndarray]  # {"time": array, "inst.var": array}
    wall_time: float
    time_reached: float
    error: str | None = None
    out_dir: Path | None = None
    summary: dict = field(default_factory=dict)
    coupling: History | None = None  # the value history, defects and energy residuals (coupling_estimate)

    def __getitem__(self, name: str) -> np.ndarray:
        return self.table[name]

    @property
    def time(self) -> np.ndarray:
        return self.table["time"]

    @property
    def real_time_factor(self) -> float:
        return self.time_reached / self.wall_time if self.wall_time > 0 else float("inf")


class Master:
    """One run of a System: load, initialize, step by the schedule, hand samples to the observers, write.

    engine: "auto" = the compiled loop of cosim/engine/native when it is built (bit-identical results,
    any extrapolation), else the Python loop; "python" forces the Python loop, "native" requires
    the compiled one (RuntimeError if it cannot be used).
    record: record the system's [record] variables (``recorder``: the RunResult's table and
    out_dir's signals.npy and signals.csv), streamed to out_dir when there is one, else in memory;
    False when other observers take its place. More observers join with ``add_observer``.
    coupling_estimate: the coupling defect of every Real connection and the energy residual of
    every power bond (cosim/engine/coupling.py), in the summary's "coupling" section. None (default):
    with the compiled loop, where it costs about 7 % of the wall time of draw_m, not with the
    Python loop, where it costs several times the run (numpy calls per transfer); True or False
    to choose.
    resume: a Checkpoint (cosim/engine/checkpoint.py) of a run of this system into out_dir to continue."""

    # What gives a run its instantiated FMUs (with the system's parameters applied); its close()
    # ends the run's use of them. cosim/mrobot/sweep.py substitutes one that reuses a worker's instances
    # across runs with fmi2Reset.
    loader = LoadedSystem

    def __init__(
        self,
        system: System,
        out_dir: PathLike | None = None,
        progress: bool | None = None,
        engine: str = "auto",
        record: bool = True,
        coupling_estimate: bool | None = None,
        resume: Checkpoint | None = None,
    ):
        if engine not in ENGINES:
            raise ValueError(f"engine {engine!r} is not one of {', '.join(ENGINES)}")
        self.system = system
        self.out_dir = Path(out_dir) if out_dir is not None else None
        self.schedule = schedule_for(system)
        self.progress = progress
        self.engine = engine
        self.names = list(self.schedule.names)
        if resume is not None:
            if self.out_dir is None:
                raise ValueError("resuming needs the out_dir of the checkpointed run")
            resume.check_system(system)
        self.resume = resume
        self.recorder = self._recorder() if record else None
        self.observers: list[Observer] = [self.recorder] if self.recorder is not None else []
        self.engine_used: str | None = None  # "python" or "native" once a run has chosen
        self.li: list[Instance] = []
        self.transfers: Transfers | None = None
        self.sampling: SamplingPlan | None = None
        self.init_passes, self.init_converged = 0, False
        self._python: PythonLoop | None = None
        self._loop = None
        self.coupling_choice = coupling_estimate
        self.coupling_estimate = False  # what the run does, once it has chosen its engine
        self.history: History | None = None
        # whether the last run wrote its signals.csv (one left from an earlier run is no record of it)
        self.csv_written = False
        self._checkpoints: Checkpointing | None = None

    def _recorder(self) -> Recorder:
        if self.out_dir is None:
            check_recording_fits_in_memory(self.system)
            return Recorder.for_system(self.system)
        rows = self.resume.rows if self.resume is not None else None
        return StreamRecorder.for_system(self.system, self.out_dir / SIGNALS, resume_rows=rows)

    def add_observer(self, observer: Observer) -> None:
        """Observe the runs of this master as well (see cosim/engine/observers.py)."""
        check_observer(observer, self.system)
        self.observers.append(observer)

    # ------------------------------------------------------------------------------ public
    def run(self) -> RunResult:
        t0 = _time.perf_counter()
        native = self._native_module()
        self._start_results()
        loaded, self._loop, self.sampling = None, None, None
        try:
            try:
                loaded = self.loader(self.system)  # instantiate, apply parameters (may fail: reported alike)
                self._prepare(loaded, native)
                self._initialize()
                if self.resume is not None:
                    restore(self, self.resume)
                    self._loop.tick = self.resume.tick
                self._run_all()
            except FmuError as exc:
                result = self._finish("failed", t0, str(exc), exc.time)
                raise CosimError(self._failure_message(result), result, exc) from exc
            except OSError as exc:  # writing the results mid-run: the disk full, the folder gone
                reached = self._tick() * self.system.base_tick
                error = f"writing the results failed at t = {reached:.9g} s: {exc}"
                result = self._finish("failed", t0, error, reached)
                raise CosimError(self._failure_message(result), result, exc) from exc
            except KeyboardInterrupt:
                self._finish(
                    "interrupted", t0, "interrupted by the user (SIGINT)", self._tick() * self.system.base_tick
                )
                raise
            return self._finish("complete", t0, None, self.system.stop_time)
        finally:
            if loaded is not None:
                loaded.close()

    def _native_module(self):
        """cosim.engine.native_loop when this run uses the compiled loop, None for the Python loop."""
        if self.engine == "python":
            return None
        from . import native_loop as native

        reason = native.unusable_reason(self.system)
        if reason is None:
            return native
        if self.engine == "native":
            raise RuntimeError(f"engine 'native' cannot be used: {reason}")
        return None

    def _prepare(self, loaded, native) -> None:
        """The run's instances, value buffers, samplers and loop, all made once."""
        self.li = [loaded.instances[n] for n in self.names]
        self.transfers = Transfers(self.system, loaded.instances, self.names)
        self.sampling = SamplingPlan(self.observers, self.li, self.names, self.system, self.schedule.period)
        self.init_passes, self.init_converged = 0, False
        self.coupling_estimate = native is not None if self.coupling_choice is None else bool(self.coupling_choice)
        self.history = (
            History(
                self.system,
                self.schedule,
                self.transfers,
                self.coupling_estimate,
                power_bonds(self.system) if self.coupling_estimate else [],
            )
            if self.coupling_estimate or self.system.extrapolation != "zoh"
            else None
        )
        self._python = PythonLoop(self)
        self._loop = native.NativeLoop(self) if native is not None else self._python
        self.engine_used = "native" if native is not None else "python"

    def _tick(self) -> int:
        return self._loop.tick if self._loop is not None else 0

    def loop_state(self) -> dict[str, np.ndarray]:
        """The run's state outside the FMUs between periods (see PythonLoop.state_arrays)."""
        return self._python.state_arrays()

    def _start_results(self) -> None:
        """Before anything runs: a results folder that can take the results, and summary.json saying
        "running" (replaced when the run ends; a run that dies leaves it so)."""
        if self.out_dir is None:
            return
        sys_ = self.system
        check_results_folder(self.out_dir, results_bytes(sys_, self.recorder is not None))
        atomic_write_json(
            self.out_dir / "summary.json",
            {
                "system": sys_.name,
                "file": str(sys_.path),
                "status": "running",
                "error": "the run has not finished (if no process is running it, it died)",
                "stop_time": sys_.stop_time,
                "pid": os.getpid(),
                "started": _time.strftime("%Y-%m-%dT%H:%M:%S%z"),
                "resumed_from": self.resume.time if self.resume is not None else None,
            },
        )

    # ------------------------------------------------------------------------ initialization
    def _initialize(self) -> None:
        stop, loop = self.system.stop_time, self._python
        for li in self.li:
            li.setup_and_enter_initialization(stop)
        self._get_all("initialization mode")
        for _ in range(INIT_PASSES):
            snap = self.transfers.snapshot()
            for k in range(len(self.li)):
                loop.set_held(k, 0.0, "initialization mode")
                loop.get_held(k, 0.0, "initialization mode")
            self.init_passes += 1
            if self.transfers.same_as(snap):
                self.init_converged = True
                break
        if not self.init_converged:  # an algebraic loop that does not settle: run, but say so
            warnings.warn(  # noqa: B028 - the warning is about the system, not about the caller's line
                f"{self.system.name}: connected values still changed after {INIT_PASSES} "
                "initialization passes (an algebraic loop?); starting from the last pass"
            )
        for li in self.li:
            li.exit_initialization()
        self._get_all()

    def _get_all(self, what: str = "") -> None:
        for k in range(len(self.li)):
            self._python.get_held(k, 0.0, what)

    # -------------------------------------------------------------------------------- stepping
    def _run_all(self) -> None:
        """The loop in chunks of at most CHUNK_WALL s of wall time; between chunks the observers
        receive their samples, the progress bar moves and Python's signal handlers run (Ctrl-C)."""
        sys_, period = self.system, self.schedule.period
        n_periods = -(-sys_.stop_ticks // period)
        c = self.resume.period if self.resume is not None else 0
        checkpoints = self._checkpoints = Checkpointing(self, c)
        with _progress_bar(sys_, self._show_progress()) as progress:
            try:
                while c < n_periods:
                    c = self._loop.run_periods(c, checkpoints.limit(n_periods), CHUNK_WALL)
                    self.sampling.deliver()
                    checkpoints.reached(c, n_periods)
                    progress(self._loop.tick)
            finally:
                self.sampling.deliver()

    def _show_progress(self) -> bool:
        return self.progress if self.progress is not None else self.system.stop_ticks > 200_000

    # ------------------------------------------------------------------------------- results
    def _finish(self, status: str, t0: float, error: str | None, time_reached: float) -> RunResult:
        """The run's result, its observers stopped and its files written. A run that failed keeps
        what it can: a step that fails to write (the disk full) is named in the error and the
        others are still tried, summary.json last, so that it says why."""
        lost: list[str] = []
        self.csv_written = False

        def attempt(what: str, step, *args):
            if status == "complete":
                return step(*args)
            try:
                return step(*args)
            except OSError as exc:
                lost.append(f"{what}: {exc}")

        if self.sampling is not None:
            attempt("the last samples not written", self.sampling.deliver)
        for obs in self.observers:
            attempt(f"stopping {type(obs).__name__}", obs.stop, status)
        wall = _time.perf_counter() - t0
        recorder = self.recorder if self.recorder is not None else Recorder([], 1)
        result = RunResult(
            system=self.system,
            status=status,
            table=recorder.table(),
            wall_time=wall,
            time_reached=time_reached,
            error=error,
            out_dir=self.out_dir,
            coupling=self.history if self.coupling_estimate else None,
        )
        if self.out_dir is not None:
            attempt("signals.csv not written", recorder.write_csv, self.out_dir / "signals.csv")
            self.csv_written = not any(x.startswith("signals.csv") for x in lost)
        if lost:
            result.error = "; ".join([error or status, *lost])
        result.summary = self._summary(result, recorder)
        if self.out_dir is not None:
            attempt("summary.json not written", atomic_write_json, self.out_dir / "summary.json", result.summary)
        return result

    def _summary(self, result: RunResult, recorder: Recorder) -> dict:
        sys_ = self.system
        return {
            "system": sys_.name,
            "file": str(sys_.path),
            "status": result.status,
            "error": result.error,
            "algorithm": sys_.algorithm,
            "extrapolation": sys_.extrapolation,
            "base_tick": sys_.base_tick,
            "steps": {n: sys_.step_size(n) for n in self.names},
            "order": self.names,
            "engine": self.engine_used,  # "native" (the compiled loop) or "python"
            "model_exchange": {
                li.name: li.integration_summary() for li in self.li if hasattr(li, "integration_summary")
            },
            "late_publishers": list(self.schedule.late_get),
            "fmus": {f.name: {"path": str(f.path), "guid": f.md.guid} for f in sys_.fmus.values()},
            "stop_time": sys_.stop_time,
            "time_reached": result.time_reached,
            "wall_time": result.wall_time,
            "real_time_factor": result.real_time_factor,
            "rows": len(result.table["time"]),  # what the recording holds (a stream: its whole rows)
            "columns": recorder.columns,
            "initialization": {"passes": self.init_passes, "converged": self.init_converged},
            "coupling": self._coupling_summary(),
            "resumed_from": self.resume.time if self.resume is not None else None,
            "checkpoints": self._checkpoints.summary() if self._checkpoints is not None else None,
        }

    def _coupling_summary(self) -> dict:
        if not self.coupling_estimate:
            return {"estimated": False}
        return {
            "estimated": True,
            "engine": self.engine_used,
            "connections": self.history.summary() if self.history is not None else {},
            "power_bonds": self.history.bond_summary() if self.history is not None else {},
        }

    def _failure_message(self, result: RunResult) -> str:
        """What stopped the run (and what could not be written then) and where the rows recorded up
        to then are: signals.csv, or the stream signals.npy when the CSV could not be written."""
        where = ""
        if self.out_dir is not None:
            kept = self.out_dir / ("signals.csv" if self.csv_written else "signals.npy")
            where = f"; the {result.summary['rows']} rows recorded up to then are in {kept}"
        return f"{self.system.name}: the co-simulation stopped. {result.error}{where}"


@contextlib.contextmanager
def _progress_bar(system, show: bool):
    """A function taking the tick reached, moving a tqdm bar in simulated seconds (or doing nothing)."""
    if not show:
        yield lambda tick: None
        return
    from tqdm import tqdm

    bar = tqdm(
        total=round(system.stop_time, 9),
        unit="s",
        desc=system.name,
        leave=False,
        bar_format="{l_bar}{bar}| {n:.3g}/{total:.3g} s [{elapsed}<{remaining}]",
    )
    try:
        yield lambda tick: bar.update(tick * system.base_tick - bar.n)
    finally:
        bar.close()
