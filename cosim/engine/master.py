"""The co-simulation master: runs a validated System on fmpy-loaded FMUs by its integer-tick schedule.

    result = run_system(load_system("cosim/mrobot/systems/energy.toml"), out_dir="results/energy")

Per-step cost is kept low by design (the performance issue compares it with libcosim): every
connected output of an instance lives in one master-side numpy buffer per type, and each instance
has pre-built value-reference arrays, so one GET is one fmi2GetReal per source instance, one SET is
a numpy gather into a pre-allocated array plus one fmi2SetReal per target, and nothing is allocated
in the loop (with zero-order hold). The loop only walks the flat op table of cosim/model/schedule.py,
taking the samples due at a tick before its operations for the run's observers (cosim/engine/observers.py:
the recording of cosim/results/folder.py and any other), who receive them in chunks whenever the
loop returns. The run's state is one RunState (run_state.py) handed to the loop and the checkpoints.
The same loop runs in Python (python_loop.py) or compiled (native_loop.py over native/), chosen by ``engine``; with
extrapolation (or the coupling estimate) both work on the value history of cosim/engine/coupling.py.

Initialization: every instance enters initialization mode with its parameters set; outputs are then
passed to connected inputs in dependency order until nothing changes (the FMUs recompute their
outputs from the inputs set in initialization mode), so the first step starts from consistent values.

The FMU's end: an instance that ends the simulation itself (FMI 2.0 fmi2Discard with fmi2Terminated,
FMI 3.0 terminateSimulation, a Model Exchange FMU's terminateSimulation) ends the run normally at
the last communication point at or before its time: the other instances run up to it (the one that
ended steps no more and is set nothing), every row up to it is recorded and written, and the status
is "complete", with "ended_by" (instance, time) in the summary and time_reached the FMU's time.

Failure: when an FMI call returns fmi2Discard (not an end) or worse the run stops; the results recorded so far
are written (atomically, by the run's RunResults) and a CosimError names the instance, call,
time, status and the FMU's last log lines. Ctrl-C likewise writes what was recorded, then lets the
KeyboardInterrupt through. A write of the results that fails mid-run (the disk full) ends the run
"failed" alike, with every whole row kept in the stream and what could not be written named in the
error.

Death: with a results folder (cosim/results/folder.py) the recording streams to signals.npy as the
run goes (cosim/results/stream.py) and summary.json says "running" until the run ends, so a killed
process leaves every row written and a status that says it did not finish. A fatal signal in the
process (an FMU's SIGSEGV) first saves the rows the loop holds and says so in crash.json
(native_loop.saving_rows_on_crash). Checkpoints (cosim/engine/checkpoint.py, saved into the results
folder, by default by the wall clock) let a run resume.

Isolation: with an isolated instance (``isolate = true``) and the compiled loop, loading,
initialization and the loop run in a child process (cosim/engine/isolated_run.py) while this
process keeps the observers; an FMU's crash kills only the child and ends the run "failed" here,
with the FmuError of the call in progress and every row kept. With the Python loop each isolated
instance has a worker process of its own (cosim/fmi/isolation.py).
"""

from __future__ import annotations

import contextlib
import os
import time as _time
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..fmi.base import FmuError
from ..fmi.loading import LoadedSystem
from ..model.schedule import schedule_for
from ..model.system import System
from ..model.units import units_summary
from .checkpoint import Checkpoint, Checkpointing, restore
from .coupling import CouplingRecord, History, power_bonds
from .file_inputs import file_input_groups
from .isolated_run import IsolatedRun, isolated_instances, threads_against_forking
from .observers import Observer, RunResults, SamplingPlan, check_observer
from .python_loop import PythonLoop
from .run_state import RunEnded, RunState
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
    # the value history, defects and energy residuals (coupling_estimate); of an isolated run, its record
    coupling: History | CouplingRecord | None = None

    def __getitem__(self, name: str) -> np.ndarray:
        return self.table[name]

    @property
    def time(self) -> np.ndarray:
        return self.table["time"]

    @property
    def real_time_factor(self) -> float:
        return self.time_reached / self.wall_time if self.wall_time > 0 else float("inf")


class Master:
    """One run of a System: load, initialize, step by the schedule, hand samples to the observers.

    engine: "auto" = the compiled loop of cosim/engine/native when it is built (bit-identical results,
    any extrapolation), else the Python loop; "python" forces the Python loop, "native" requires
    the compiled one (RuntimeError if it cannot be used).
    results: where the recording goes and what the run leaves on the disk (a RunResults of
    cosim/results/folder.py: a results folder or the recording in memory; cosim/api.py's
    ``master_for`` and ``run_system`` choose it); None: nothing recorded but by the observers that
    join with ``add_observer``. The Master itself writes nothing but its checkpoints, into the
    results' folder.
    coupling_estimate: the coupling defect of every Real connection and the energy residual of
    every power bond (cosim/engine/coupling.py), in the summary's "coupling" section. None (default):
    with the compiled loop, where it costs about 7 % of the wall time of draw_m, not with the
    Python loop, where it costs several times the run (numpy calls per transfer); True or False
    to choose.
    resume: a Checkpoint (cosim/engine/checkpoint.py) of a run of this system into the results'
    folder to continue.
    The system's ``threads`` ([run] threads, --threads): the compiled loop steps the instances that
    exchange no values at a tick on that many native threads (cosim/engine/native_loop.py), with
    the serial loop's results bit for bit; the Python loop runs serially.

    A run's state (schedule, instances, transfers, samplers, history, tick, initialization) is one
    RunState (run_state.py), made by ``run`` and handed to the loop and the checkpoints; ``state``
    holds the last run's."""

    # What gives a run its instantiated FMUs (with the system's parameters applied); its close()
    # ends the run's use of them. cosim/mrobot/sweep.py substitutes one that reuses a worker's instances
    # across runs with fmi2Reset.
    loader = LoadedSystem

    def __init__(
        self,
        system: System,
        progress: bool | None = None,
        engine: str = "auto",
        coupling_estimate: bool | None = None,
        resume: Checkpoint | None = None,
        results: RunResults | None = None,
    ):
        if engine not in ENGINES:
            raise ValueError(f"engine {engine!r} is not one of {', '.join(ENGINES)}")
        self.system = system
        self.results = results
        self.folder = results.folder if results is not None else None
        self.schedule = schedule_for(system)
        self.progress = progress
        self.engine = engine
        if resume is not None:
            if self.folder is None:
                raise ValueError("resuming needs the out_dir of the checkpointed run")
            resume.check_system(system)
        self.resume = resume
        self.observers: list[Observer] = list(results.observers) if results is not None else []
        self.engine_used: str | None = None  # "python" or "native" once a run has chosen
        self.state: RunState | None = None
        self._python: PythonLoop | None = None
        self._loop = None
        self.coupling_choice = coupling_estimate
        self._checkpoints: Checkpointing | None = None
        self._child: IsolatedRun | None = None  # an isolated run's process (cosim/engine/isolated_run.py)

    def add_observer(self, observer: Observer) -> None:
        """Observe the runs of this master as well (see cosim/engine/observers.py)."""
        check_observer(observer, self.system)
        self.observers.append(observer)

    # ------------------------------------------------------------------------------ public
    def run(self) -> RunResult:
        t0 = _time.perf_counter()
        native = self._native_module()
        if self.results is not None:
            self.results.begin(self.resume.time if self.resume is not None else None)
        loaded, self._loop, self.state, self._child = None, None, None, None
        try:
            try:
                if self._loop_isolated(native):
                    self.engine_used = "native"
                    self._child = IsolatedRun(self, native)  # the loop in a process of its own
                    self._child.initialized()
                    self._run_all()
                else:
                    loaded = self.loader(self.system)  # instantiate, apply parameters (may fail: reported alike)
                    self._prepare(loaded, native)
                    self._initialize()
                    if self.resume is not None:
                        restore(self.state, self.resume)
                    self._run_all()
            except FmuError as exc:
                result = self._finish("failed", t0, str(exc), exc.time)
                raise CosimError(self._failure_message(result), result, exc) from exc
            except OSError as exc:  # writing the results mid-run: the disk full, the folder gone
                reached = self._time_reached()
                error = f"writing the results failed at t = {reached:.9g} s: {exc}"
                result = self._finish("failed", t0, error, reached)
                raise CosimError(self._failure_message(result), result, exc) from exc
            except KeyboardInterrupt:
                self._finish("interrupted", t0, "interrupted by the user (SIGINT)", self._time_reached())
                raise
            return self._finish("complete", t0, None, self._time_ended())
        finally:
            if self._child is not None:
                self._child.close()
            if self._loop is not self._python and self._loop is not None:
                self._loop.close()  # the compiled loop's threads
            if loaded is not None:
                loaded.close()

    def _loop_isolated(self, native) -> bool:
        """Whether this run's loop runs in a process of its own (cosim/engine/isolated_run.py):
        with an isolated instance and the compiled loop, unless threads are running that a fork
        is not safe beside (then each isolated instance has a worker process of its own)."""
        if native is None or not isolated_instances(self.system) or not hasattr(os, "fork"):
            return False
        threads = threads_against_forking()
        if threads:
            warnings.warn(  # noqa: B028 - about the run, not the caller's line
                f"{self.system.name}: threads {', '.join(threads)} are running, so the isolated instances "
                "run in worker processes of their own (one round trip per step) instead of the loop in a "
                "process of its own (cosim/engine/isolated_run.py)"
            )
            return False
        return True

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
        """The run's state (instances, value buffers, samplers, history) and loop, all made once."""
        sys_, names = self.system, list(self.schedule.names)
        instances = [loaded.instances[n] for n in names]
        transfers = Transfers(sys_, loaded.instances, names)
        estimate = native is not None if self.coupling_choice is None else bool(self.coupling_choice)
        history = (
            History(sys_, self.schedule, transfers, estimate, power_bonds(sys_) if estimate else [])
            if estimate or sys_.extrapolation != "zoh"
            else None
        )
        self.state = RunState(
            system=sys_,
            schedule=self.schedule,
            instances=instances,
            transfers=transfers,
            sampling=SamplingPlan(self.observers, instances, names, sys_, self.schedule.period),
            history=history,
            coupling_estimate=estimate,
            file_inputs=file_input_groups(sys_, loaded.instances, names),
        )
        self._python = PythonLoop(self.state)
        self._loop = native.NativeLoop(self.state, sys_.threads) if native is not None else self._python
        self.engine_used = "native" if native is not None else "python"

    def _time_reached(self) -> float:
        if self._child is not None:
            return self._child.time_reached()
        return self.state.time if self.state is not None else self.system.start_time

    def _time_ended(self) -> float:
        """The time a complete run reached: the stop time, or where an FMU ended the simulation."""
        if self._child is not None:
            return self._child.time_reached()
        ended = self.state.ended
        return ended.time if ended is not None else self.system.stop_time

    # ------------------------------------------------------------------------ initialization
    def _initialize(self) -> None:
        start, stop, loop, st = self.system.start_time, self.system.stop_time, self._python, self.state
        for li in st.instances:
            li.setup_and_enter_initialization(stop, start)
        for k in range(len(st.instances)):  # the files' values at the start, for the whole initialization
            loop.set_from_files(k, 0, start, "initialization mode")
        self._get_all("initialization mode")
        for _ in range(INIT_PASSES):
            snap = st.transfers.snapshot()
            for k in range(len(st.instances)):
                loop.set_held(k, start, "initialization mode")
                loop.get_held(k, start, "initialization mode")
            st.init_passes += 1
            if st.transfers.same_as(snap):
                st.init_converged = True
                break
        if not st.init_converged:  # an algebraic loop that does not settle: run, but say so
            warnings.warn(  # noqa: B028 - the warning is about the system, not about the caller's line
                f"{self.system.name}: connected values still changed after {INIT_PASSES} "
                "initialization passes (an algebraic loop?); starting from the last pass"
            )
        for li in st.instances:
            li.exit_initialization()
        self._get_all()

    def _get_all(self, what: str = "") -> None:
        for k in range(len(self.state.instances)):
            self._python.get_held(k, self.system.start_time, what)

    # -------------------------------------------------------------------------------- stepping
    def _run_all(self) -> None:
        """The loop in chunks of at most CHUNK_WALL s of wall time; between chunks the observers
        receive their samples, the progress bar moves and Python's signal handlers run (Ctrl-C)."""
        if self._child is not None:  # an isolated run: its child loops, the observers are here
            with self._progress() as progress:
                self._child.finished(progress)
            return
        sys_, period, st = self.system, self.schedule.period, self.state
        n_periods = -(-sys_.stop_ticks // period)
        c = self.resume.period if self.resume is not None else 0
        checkpoints = self._checkpoints = Checkpointing(st, self.folder, self.results, c)
        with self._progress() as progress, self._saving_rows_on_crash():
            try:
                while c < n_periods:
                    c = self._loop.run_periods(c, checkpoints.limit(n_periods), CHUNK_WALL)
                    st.sampling.deliver()
                    checkpoints.reached(c, n_periods)
                    progress(st.tick)
            except RunEnded as end:  # an FMU ended the simulation: the run ends there, normally
                st.ended = self._loop.run_after_end(end)
                progress(st.tick)
            finally:
                st.sampling.deliver()

    def _saving_rows_on_crash(self):
        """A fatal signal during the loop (an FMU crashing in process) saves the streamed rows first
        (native_loop.saving_rows_on_crash); without the compiled library, nothing."""
        from . import native_loop

        return native_loop.saving_rows_on_crash(self.state, self._loop if self.engine_used == "native" else None)

    def _progress(self):
        """The progress bar of the loop: a function taking the tick reached."""
        return _progress_bar(self.system, self._show_progress())

    def _show_progress(self) -> bool:
        return self.progress if self.progress is not None else self.system.stop_ticks > 200_000

    # ------------------------------------------------------------------------------- results
    def _finish(self, status: str, t0: float, error: str | None, time_reached: float) -> RunResult:
        """The run's result, its observers stopped and its results written. A run that failed keeps
        what it can: a step that fails to write (the disk full) is named in the error and the
        others are still tried, the summary last, so that it says why."""
        lost: list[str] = []

        def attempt(what: str, step, *args):
            if status == "complete":
                return step(*args)
            try:
                return step(*args)
            except OSError as exc:
                lost.append(f"{what}: {exc}")

        if self.state is not None:
            attempt("the last samples not written", self.state.sampling.deliver)
        facts = self._facts()
        for obs in self.observers:
            if facts["history"] is not None and hasattr(obs, "coupling_estimated"):
                obs.coupling_estimated(facts["coupling"], facts["history"])
            attempt(f"stopping {type(obs).__name__}", obs.stop, status)
        wall = _time.perf_counter() - t0
        results = self.results
        result = RunResult(
            system=self.system,
            status=status,
            table=results.table() if results is not None else {"time": np.zeros(0)},
            wall_time=wall,
            time_reached=time_reached,
            error=error,
            out_dir=self.folder,
            coupling=facts["history"],
        )
        if results is not None:
            results.finish(attempt)
        if lost:
            result.error = "; ".join([error or status, *lost])
        result.summary = self._summary(result, results.columns() if results is not None else [], facts)
        if results is not None:
            results.write_summary(result.summary, attempt)
        return result

    def _facts(self) -> dict:
        """What the summary says of the run's own state: this process's, or an isolated run's child's."""
        if self._child is not None:
            return self._child.facts or self._child.facts_so_far or self._run_facts(none=True)
        return self._run_facts(none=self.state is None)

    def _run_facts(self, none: bool = False) -> dict:
        """The summary's entries that the run's state gives (``none``: of a run that has none yet),
        and its value history (RunResult.coupling); an isolated run's child hands them over."""
        st = None if none else self.state
        instances = st.instances if st is not None else []
        return {
            "engine": self.engine_used,  # "native" (the compiled loop) or "python"
            # the compiled loop's pool: threads asked for, and the periods it stepped on them
            "threads": {
                "requested": self.system.threads,
                **(getattr(self._loop, "threads_summary", lambda: None)() or {}),
            },
            "model_exchange": {
                li.name: li.integration_summary() for li in instances if hasattr(li, "integration_summary")
            },
            # FMI 3.0 Co-Simulation instances in event mode: their events, early returns, intermediate updates
            "co_simulation_events": {li.name: li.events_summary() for li in instances if hasattr(li, "events_summary")},
            # the shorter steps taken after an instance discarded a step (python_loop.step_failed)
            "discard_retries": {li.name: li.discard_retries for li in instances if li.discard_retries},
            # the instance that ended the run before its stop time, and when ("complete" all the same)
            "ended_by": st.ended.summary() if st is not None and st.ended is not None else None,
            "initialization": {
                "passes": st.init_passes if st is not None else 0,
                "converged": st.init_converged if st is not None else False,
            },
            "coupling": self._coupling_summary() if st is not None else {"estimated": False},
            "checkpoints": self._checkpoints.summary() if self._checkpoints is not None else None,
            "time_reached": st.time if st is not None else self.system.start_time,
            "history": st.history if st is not None and st.coupling_estimate else None,
        }

    def _summary(self, result: RunResult, columns: list[str], facts: dict) -> dict:
        sys_ = self.system
        return {
            "system": sys_.name,
            "file": str(sys_.path),
            "status": result.status,
            "error": result.error,
            "algorithm": sys_.algorithm,
            "extrapolation": sys_.extrapolation,
            "base_tick": sys_.base_tick,
            "steps": {n: sys_.step_size(n) for n in self.schedule.names},
            "order": list(self.schedule.names),
            "engine": facts["engine"],
            "threads": facts["threads"],
            "model_exchange": facts["model_exchange"],
            "co_simulation_events": facts["co_simulation_events"],
            "discard_retries": facts["discard_retries"],
            "late_publishers": list(self.schedule.late_get),
            "input_files": [f.summary() for f in sys_.input_files],  # inputs driven from time series files
            "fmus": {f.name: {"path": str(f.path), "guid": f.md.guid} for f in sys_.fmus.values()},
            "start_time": sys_.start_time,
            "stop_time": sys_.stop_time,
            "time_reached": result.time_reached,
            "ended_by": facts["ended_by"],
            "wall_time": result.wall_time,
            "real_time_factor": result.real_time_factor,
            "rows": len(result.table["time"]),  # what the recording holds (a stream: its whole rows)
            "columns": columns,
            "initialization": facts["initialization"],
            "coupling": facts["coupling"],
            # the Real connections whose units were checked; those converted, unitless, ignored, explicit
            "units": units_summary(sys_.unit_notes, sys_.units_checked),
            "resumed_from": self.resume.time if self.resume is not None else None,
            "checkpoints": facts["checkpoints"],
            # the isolated instances, and how: the loop in a process of its own (cosim/engine/isolated_run.py)
            # or a worker process per instance (the Python loop: cosim/fmi/isolation.py)
            "isolation": self._isolation_summary(),
        }

    def _isolation_summary(self) -> dict | None:
        isolated = isolated_instances(self.system)
        if not isolated:
            return None
        how = "the loop in a process of its own" if self._child is not None else "a worker process per instance"
        return {"instances": isolated, "how": how}

    def _coupling_summary(self) -> dict:
        st = self.state
        if st is None or not st.coupling_estimate:
            return {"estimated": False}
        return {
            "estimated": True,
            "engine": self.engine_used,
            "connections": st.history.summary() if st.history is not None else {},
            "power_bonds": st.history.bond_summary() if st.history is not None else {},
        }

    def _failure_message(self, result: RunResult) -> str:
        """What stopped the run (and what could not be written then) and where the rows recorded up
        to then are: signals.csv, or the stream signals.npy when the CSV could not be written."""
        kept = self.results.kept_rows() if self.results is not None else None
        where = f"; the {result.summary['rows']} rows recorded up to then are in {kept}" if kept is not None else ""
        return f"{self.system.name}: the co-simulation stopped. {result.error}{where}"


@contextlib.contextmanager
def _progress_bar(system, show: bool):
    """A function taking the tick reached, moving a tqdm bar in simulated seconds (or doing nothing)."""
    if not show:
        yield lambda tick: None
        return
    from tqdm import tqdm

    bar = tqdm(
        total=round(system.stop_time - system.start_time, 9),
        unit="s",
        desc=system.name,
        leave=False,
        bar_format="{l_bar}{bar}| {n:.3g}/{total:.3g} s [{elapsed}<{remaining}]",
    )
    try:
        yield lambda tick: bar.update(tick * system.base_tick - bar.n)
    finally:
        bar.close()
