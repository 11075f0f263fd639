"""The scenarios of ``python cosim/run.py``: a system file each, plus its metrics and figures.

A scenario writes ``results/<scenario>/``: ``signals.npy`` (every recorded signal, streamed during
the run, cosim/results/stream.py) and ``signals.csv`` written from it, the figures as PNG (and the drawing
video for ``draw_m``), ``summary.json``: the run (status, rates, wall time, real-time factor) and the
scenario's metrics, and ``run.json``: how the run was started, so that ``resume_scenario`` can
continue it from its last checkpoint. Post-processing reads only the recorded table, so it can be
re-run on a CSV. The figures are handed to the render pool (cosim/mrobot/render.py) as soon as the
recording is complete, so they draw while the master writes signals.csv; summary.json's
"rendering" says what each cost.
"""

from __future__ import annotations

import contextlib
import json
import os
import sys
import time
import tomllib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..locations import CLOSED_LOOPS, results_dir
from ..results.atomic import atomic_write_json
from .render import RenderPool, collect, inline

if TYPE_CHECKING:
    from ..engine.checkpoint import Checkpoint
    from ..engine.master import RunResult
    from ..model.system import PathLike

# The master, the checkpoints and the system loader (all of them import fmpy) are imported where a
# run needs them: the command line reads its options and starts the render pool first, which then
# imports matplotlib meanwhile (tests/app/test_render.py holds the command line to it).

# draw_m tracking targets at the default settings
JOINT_ERROR_TARGET = 1e-6  # rad, at every instant
PATH_ERROR_TARGET = 4e-7  # m, at every instant


@dataclass(frozen=True)
class Scenario:
    name: str
    system: str  # file in cosim/mrobot/systems/
    help: str
    post: Callable  # (table, system, out_dir, options) -> (metrics, [figure jobs, see render.collect])
    # may draw figures: a RenderPool is started for them before the run (stopped at once if it
    # draws none); a system file's run draws its coupling figure when it has connections
    renders: bool = True
    video: bool = False  # draws a video too (the pool finds its encoder while the master runs)

    @property
    def path(self) -> Path:
        from ..model.system import SYSTEMS_DIR

        return SYSTEMS_DIR / self.system


def tracking(ref: np.ndarray, actual: np.ndarray) -> dict:
    """Max and RMS of ref - actual over all samples (and all columns)."""
    e = np.asarray(ref) - np.asarray(actual)
    return {
        "max": float(np.max(np.abs(e))) if e.size else float("nan"),
        "rms": float(np.sqrt(np.mean(e**2))) if e.size else float("nan"),
    }


def _stack(table: dict, prefix: str, n: int = 3) -> np.ndarray:
    return np.column_stack([table[f"{prefix}[{k + 1}]"] for k in range(n)])


def _arm_lengths(system, inst: str = "arm") -> tuple[float, float]:
    fmu = system.instances[inst].fmu
    par = system.instances[inst].parameters
    return tuple(float(par.get(n, fmu.variables[n].start)) for n in ("L1", "L2"))


# ------------------------------------------------------------------------------------- energy
def post_energy(table, system, out: Path, opt: dict):
    t, E = table["time"], table["arm.E_total"]
    drift = (E - E[0]) / abs(E[0])
    metrics = {
        "E0": float(E[0]),
        "max_relative_energy_drift": float(np.max(np.abs(drift))),
        "final_relative_energy_drift": float(drift[-1]),
        "max_joint_rate": float(np.max(np.abs(_stack(table, "arm.dq")))),
    }
    figs = []
    if opt.get("figures", True):
        figs.append(
            opt.get("render", inline)("energy", t, table["arm.E_kin"], table["arm.E_pot"], E, out / "energy.png")
        )
    return metrics, figs


# ----------------------------------------------------------------------------------- pendulum
def post_pendulum(table, system, out: Path, opt: dict):
    t, ref, q = table["time"], table["ref.y"], table["pendulum.q"]
    metrics = {
        "tracking_error": tracking(ref, q),
        "max_current": float(np.max(np.abs(table["drive.i"]))),
        "max_voltage": float(np.max(np.abs(table["drive.u"]))),
    }
    figs = []
    if opt.get("figures", True):
        figs.append(opt.get("render", inline)("pendulum", t, ref, q, table["drive.i"], out / "pendulum_tracking.png"))
    return metrics, figs


# -------------------------------------------------------------------------------------- loops
def step_metrics(t: np.ndarray, y: np.ndarray, t_step: float, target: float) -> dict:
    """Step response from t_step: 10-90 % rise time (crossings interpolated between samples),
    overshoot, 2 % settling time, final value."""
    after = t >= t_step
    tt, yy = t[after] - t_step, y[after] / target

    def crossing(level):
        k = np.flatnonzero(yy >= level)
        if not k.size:
            return float("nan")
        k = k[0]
        if k == 0:
            return float(tt[0])
        return float(tt[k - 1] + (level - yy[k - 1]) / (yy[k] - yy[k - 1]) * (tt[k] - tt[k - 1]))

    outside = np.flatnonzero(np.abs(yy - 1.0) > 0.02)
    settle = (
        float(tt[outside[-1] + 1])
        if outside.size and outside[-1] + 1 < tt.size
        else (0.0 if not outside.size else float("nan"))
    )
    return {
        "rise_time": crossing(0.9) - crossing(0.1),
        "overshoot": float(max(0.0, yy.max() - 1.0)),
        "settling_time_2pct": settle,
        "final_value": float(y[-1]),
        "target": float(target),
    }


LOOPS = (  # label, reference signal instance, response column, reference column, unit
    ("current", "ref_i", "drive_i.i", "drive_i.i_ref", "A"),
    ("velocity", "ref_v", "load_v.dq", "ref_v.y", "rad/s"),
    ("position", "ref_q", "load_q.q", "ref_q.y", "rad"),
)


def predicted_steps(duration: float):
    """Unit-step responses of the three loops as designed: {loop: (t, y)}, simulated from the
    closed loops that ``python analysis/drive_design.py`` writes (discrete state space), or None
    when that file is missing."""
    if not CLOSED_LOOPS.is_file():
        return None
    from scipy.signal import dlsim

    out = {}
    for name, m in tomllib.loads(CLOSED_LOOPS.read_text()).items():
        n = int(round(duration / m["dt"])) + 1
        _, y, _ = dlsim((np.array(m["A"]), np.array(m["B"]), np.array(m["C"]), np.array(m["D"]), m["dt"]), np.ones(n))
        out[name] = (np.arange(n) * m["dt"], np.ravel(y))
    return out


def post_loops(table, system, out: Path, opt: dict):
    t = table["time"]
    metrics, curves = {}, []
    t_steps = {label: float(system.instances[ref].parameters.get("t_start", 0.0)) for label, ref, *_ in LOOPS}
    predicted = predicted_steps(float(t[-1] - max(t_steps.values())))
    for label, _, response, reference, unit in LOOPS:
        t0, target = t_steps[label], table[reference][-1]
        m = {"fmu": step_metrics(t, table[response], t0, target)}
        pred = None
        if predicted is not None:
            tp, yp = predicted[label]
            m["predicted"] = {
                k: v
                for k, v in step_metrics(tp, yp, 0.0, 1.0).items()
                if k in ("rise_time", "overshoot", "settling_time_2pct")
            }
            m["rise_time_ratio_fmu_to_predicted"] = m["fmu"]["rise_time"] / m["predicted"]["rise_time"]
            pred = (tp + t0, yp * target)
        metrics[label] = m
        curves.append((label, t, table[reference], table[response], unit, pred))
    # named by its source, the same from a checkout and from an installed package's copy
    metrics["predicted_from"] = (
        "models_src/params/drive_closed_loops.toml (python analysis/drive_design.py)"
        if predicted is not None
        else f"not available ({CLOSED_LOOPS} missing)"
    )
    figs = []
    if opt.get("figures", True):
        figs.append(opt.get("render", inline)("step_responses", curves, out / "loop_steps.png"))
    return metrics, figs


# ------------------------------------------------------------------------------------- draw_m
def post_draw_m(table, system, out: Path, opt: dict):
    t = table["time"]
    q_ref, q = _stack(table, "sup.q_ref"), _stack(table, "arm.q")
    p_ref, p = _stack(table, "sup.p_ref"), _stack(table, "arm.p")
    err = q_ref - q
    path_err = np.linalg.norm(p - p_ref, axis=1)
    joint = tracking(q_ref, q)
    metrics = {
        "joint_error": {**joint, "max_per_joint": np.max(np.abs(err), axis=0).tolist()},
        "path_error": {"max": float(path_err.max()), "rms": float(np.sqrt(np.mean(path_err**2)))},
        "targets": {
            "joint_error_max": JOINT_ERROR_TARGET,
            "path_error_max": PATH_ERROR_TARGET,
            "met": bool(joint["max"] < JOINT_ERROR_TARGET and path_err.max() < PATH_ERROR_TARGET),
        },
    }
    if "sup.done" in table:
        done = np.flatnonzero(table["sup.done"] > 0.5)
        metrics["motion_done_at"] = float(t[done[0]]) if done.size else None
    figs = []
    if opt.get("figures", True):
        draw = opt.get("render", inline)
        phase = table.get("sup.phase")
        if opt.get("video", True):  # the longest job first: it starts first, at a higher priority
            figs.append(draw("animation", t, q, p, p_ref, *_arm_lengths(system), out / "drawing", phase))
        figs.append(draw("drawn_path", t, p_ref, p, out / "drawn_path_3d.png", None if phase is None else phase == 1))
        figs.append(draw("joint_tracking", t, q_ref, q, out / "joint_tracking.png"))
        figs.append(draw("joint_errors", t, err, out / "joint_errors.png"))
    return metrics, figs


SCENARIOS = {
    s.name: s
    for s in (
        Scenario(
            "draw_m",
            "draw_m.toml",
            "the full system: supervisor + 3 drives + arm draw the letter M "
            "(joint tracking, path error, drawing video)",
            post_draw_m,
            video=True,
        ),
        Scenario(
            "energy",
            "energy.toml",
            "the arm alone in free fall, zero torque, no friction: energy conservation",
            post_energy,
        ),
        Scenario(
            "pendulum",
            "pendulum.toml",
            "one drive in position mode swings a pendulum along a smooth reference",
            post_pendulum,
        ),
        Scenario(
            "loops",
            "loops.toml",
            "step responses of the drive's current, velocity and position loops "
            "through the FMU, on an inertia load, against the designed closed loops",
            post_loops,
        ),
    )
}


def post_none(table, system, out: Path, opt: dict):
    """Any other system file: its signals and run summary, no scenario metrics or figures."""
    return {}, []


def scenario_for(name_or_path: str) -> Scenario:
    """A named scenario, or any system file (a path ending in .toml), an SSP package (.ssp, or its
    .ssd), or an FMU alone over its default experiment (a path ending in .fmu), run without
    post-processing."""
    if name_or_path in SCENARIOS:
        return SCENARIOS[name_or_path]
    path = Path(name_or_path)
    if path.suffix.lower() not in (".toml", ".fmu", ".ssp", ".ssd"):
        raise KeyError(
            f"unknown scenario {name_or_path!r}: one of {', '.join(SCENARIOS)}, a system .toml file, an SSP "
            "package (.ssp) or an .fmu"
        )
    alone = path.suffix.lower() == ".fmu"  # no connections: no coupling figure
    what = {".toml": "the system file", ".fmu": "the FMU alone"}.get(path.suffix.lower(), "the SSP package")
    return Scenario(path.stem, str(path.resolve()), f"{what} {path}", post_none, renders=not alone)


def evaluate(name: str, overrides: dict | None = None, progress: bool | None = False) -> tuple[RunResult, dict]:
    """Run a scenario in memory, no files: (RunResult, metrics). For tests and sweeps."""
    from ..api import run_system
    from ..interop.load import load_description

    scenario = scenario_for(name)
    system = load_description(scenario.path, overrides)
    result = run_system(system, None, progress)
    metrics, _ = scenario.post(result.table, system, Path("."), {"figures": False, "video": False})
    return result, metrics


RUN_FILE = "run.json"


def run_scenario(
    name: str,
    out_dir: PathLike | None = None,
    overrides: dict | None = None,
    progress: bool | None = None,
    figures: bool = True,
    video: bool = True,
    mat: bool = False,
    report: bool = True,
) -> tuple[RunResult, dict]:
    """Run one scenario end to end; returns (RunResult, summary dict). Raises SystemFileError before
    anything runs if the system file (with overrides) is invalid, e.g. an FMU not built yet.
    ``mat``: also write signals.mat (MATLAB) from the recording; ``report``: report.html (after the
    figures, which it embeds; for a run that failed or was interrupted, of what it recorded). A
    CosimError or KeyboardInterrupt raised through it carries the folder as ``results_folder``."""
    phases = Phases()
    scenario = scenario_for(name)
    with _renderer(scenario, figures, video) as render:
        from ..interop.load import load_description
        from ..results.stream import check_results_folder, results_bytes

        system = load_description(scenario.path, overrides)
        out = (
            results_dir() / (scenario.name if name in SCENARIOS else system.name) if out_dir is None else Path(out_dir)
        )
        started = {
            "scenario": name if name in SCENARIOS else str(scenario.path),
            "overrides": overrides or {},
            "figures": figures,
            "video": video,
            "mat": mat,
            "report": report,
        }
        check_results_folder(out, results_bytes(system))
        atomic_write_json(out / RUN_FILE, started)
        return _run_and_post(scenario, system, out, started, progress, render, phases)


def resume_scenario(out_dir: PathLike, progress: bool | None = None) -> tuple[RunResult, dict]:
    """Continue a scenario's run in ``out_dir`` (started by run_scenario) from its last checkpoint,
    as it was started; the results are bitwise those of a run that was never interrupted."""
    from ..engine.checkpoint import ResumeError

    out = Path(out_dir)
    try:
        started = json.loads((out / RUN_FILE).read_text())
        status = json.loads((out / "summary.json").read_text()).get("status")
    except (OSError, ValueError) as exc:
        raise ResumeError(f"{out} is not the results folder of a scenario run that can be resumed: {exc}") from None
    if status == "complete":
        raise ResumeError(f"the run in {out} is complete: there is nothing to resume")
    phases = Phases()
    scenario = scenario_for(started["scenario"])
    checkpoint = _checkpoint_of(out)
    with _renderer(scenario, started["figures"], started["video"]) as render:
        from ..interop.load import load_description

        system = load_description(scenario.path, started["overrides"])
        return _run_and_post(scenario, system, out, started, progress, render, phases, checkpoint)


def _checkpoint_of(out: Path) -> Checkpoint:
    """The folder's checkpoint; a run that died of a signal (its crash handler's crash.json) is said
    to have died, when and of what, on stderr or in the error."""
    from ..engine.checkpoint import Checkpoint, ResumeError
    from ..results.stream import crash_report

    died = crash_report(out)
    try:
        checkpoint = Checkpoint.load(out)
    except ResumeError as exc:
        if died is None:
            raise
        raise ResumeError(f"the run in {out} {died['message']}; {exc}") from None
    if died is not None:
        print(
            f"resuming {out}: the run {died['message']}; from its checkpoint at {checkpoint.time:.9g} s",
            file=sys.stderr,
        )
    return checkpoint


def _run_and_post(
    scenario: Scenario,
    system,
    out: Path,
    started: dict,
    progress: bool | None,
    render,
    phases: Phases,
    resume: Checkpoint | None = None,
) -> tuple[RunResult, dict]:
    from ..api import run_system
    from ..engine.master import CosimError
    from ..results.folder import report_or_note

    post = _PostWhenRecorded(scenario, system, out, started, render)
    report = started.get("report", True)  # a run started before the report existed: with one
    phases.mark(LOADING)
    try:
        result = run_system(system, out, progress, resume=resume, observers=(post,), report=False)
    except (CosimError, KeyboardInterrupt) as exc:  # the report of what was recorded, summary.json saying why
        exc.results_folder = out  # for the command line's summary of an interrupted run
        if report:
            with contextlib.suppress(OSError):  # the run's own error is the one to tell
                report_or_note(out, system)
        raise
    phases.mark(COSIM, result.wall_time)
    phases.mark(CSV)
    result, summary, signals = _post(post, result, report, phases)
    if report:
        report_or_note(out, system, summary, signals)
        phases.mark(REPORT)
        summary["phases"] = phases.seconds  # with the report's own: summary.json written again, after it
        atomic_write_json(out / "summary.json", summary)
    return result, summary


# Where a scenario run's wall time goes, phase by phase in the order the command goes through them
# (summary.json's "phases", in seconds; the benchmark prints them beside the total): the
# interpreter, the imports and the command line; the system loaded (the render pool started
# first); the co-simulation (the summary's wall_time: the FMUs loaded, the stepping, the metrics,
# the figures handed over); signals.csv written while the figures draw; the report's signals
# prepared; the wait for the figures and the video; report.html written.
STARTUP, LOADING, COSIM, CSV = "startup", "loading", "co-simulation", "signals.csv"
REPORT_DATA, FIGURES, REPORT = "report data", "figures and video", "report"


def process_age() -> float | None:
    """Wall time since this process started [s] (Linux's /proc, to its clock tick), None where
    unknown: the interpreter's start-up and the imports before any of the command's code ran."""
    try:
        with open("/proc/self/stat", "rb") as stat:
            fields = stat.read().rsplit(b")", 1)[1].split()  # after the command's name, from field 3
        return time.clock_gettime(time.CLOCK_BOOTTIME) - int(fields[19]) / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError, AttributeError):
        return None


class Phases:
    """The wall time of each phase of a run, from one mark to the next: ``seconds``, {phase: s}."""

    def __init__(self):
        self.last = time.perf_counter()
        age = process_age()
        self.seconds: dict[str, float] = {} if age is None else {STARTUP: age}

    def mark(self, phase: str, seconds: float | None = None) -> None:
        """``phase`` ends now (``seconds``: of which only these, the next phase's start now)."""
        now = time.perf_counter()
        self.seconds[phase] = now - self.last if seconds is None else seconds
        self.last = now if seconds is None else self.last + seconds


def _renderer(scenario: Scenario, figures: bool, video: bool):
    """The figures' processes, started before the system is loaded so that they import matplotlib
    (and find the video's encoder) while the master is imported and runs (cosim/mrobot/render.py);
    drawing in this process when the scenario has no figures to draw. A system file's run (no
    figures of its own) gets one for its coupling figure: drawn here, matplotlib's import would
    come on top of the co-simulation instead of beside it, and without connections the pool,
    handed no job, is stopped at once."""
    if not (figures and scenario.renders):
        return contextlib.nullcontext(inline)
    return RenderPool(warm_up=("find_encoder",) if video and scenario.video else ())


class _PostWhenRecorded:
    """The scenario's metrics, and its figures handed to the render pool, as soon as the run's
    recording is complete: an observer of no variable, stopped after the recorder has closed
    signals.npy and before the master writes signals.csv, so the figures draw while it writes.
    The coupling figure (of the run's estimate, which the master hands over just before) goes
    right after the scenario's first job, the longest by the callers' convention: on two cores
    the two longest jobs start first (draw_m: a tenth off the command's time, against the coupling
    figure last)."""

    variables = ()

    def __init__(self, scenario: Scenario, system, out: Path, started: dict, render):
        self.scenario, self.system, self.out, self.started, self.render = scenario, system, out, started, render
        self.interval_ticks = system.record_ticks
        self.metrics, self.figures = None, []
        self.coupling: tuple | None = None  # (summary section, value history), from the master
        self.coupling_figure = None  # its job, once handed over
        self.began = 0.0
        self.failure: BaseException | None = None

    def start(self, columns: list[str], rows: int, row_time: float) -> None:
        pass

    def observe(self, chunk) -> None:
        pass

    def coupling_estimated(self, summary: dict, history) -> None:
        self.coupling = (summary, history)

    def stop(self, status: str) -> None:
        if status != "complete":
            return
        from ..results.stream import SIGNALS, signals_table, write_mat

        self.began = time.perf_counter()
        try:
            if self.started["mat"]:
                write_mat(self.out / SIGNALS, self.out / "signals.mat")
            self.metrics, self.figures = self.scenario.post(
                signals_table(self.out / SIGNALS),
                self.system,
                self.out,
                {"figures": self.started["figures"], "video": self.started["video"], "render": self._render},
            )
            if self.coupling_figure is None:  # the scenario drew nothing
                self._draw_coupling()
        except Exception as exc:  # noqa: BLE001 - raised by _post, once the master has written the results
            self.failure = exc

    def _render(self, name: str, *args, **kwargs):
        """The scenario's render: its first job, then the coupling figure, then the others."""
        job = self.render(name, *args, **kwargs)
        if self.coupling_figure is None:
            self._draw_coupling()
        return job

    def _draw_coupling(self) -> None:
        """The coupling figure handed over, when there are figures and the run estimated the
        coupling of some connection (``coupling_figure``: its job, else False)."""
        summary, history = self.coupling or (None, None)
        if not (self.started["figures"] and history is not None and history.connections):
            self.coupling_figure = False
            return
        trace, bonds = history.residual_trace(), [b["name"] for b in history.bonds]
        self.coupling_figure = self.render("coupling_error", summary, trace, bonds, self.out / "coupling_error.png")


def _post(
    post: _PostWhenRecorded, result: RunResult, report: bool, phases: Phases
) -> tuple[RunResult, dict, dict | None]:
    """The figures drawn (the coupling figure from the run's estimate beside the scenario's), and
    the scenario's metrics into summary.json; with ``report``, the report's signals prepared while
    the figures draw (cosim/results/report.py's signal_data)."""
    if post.failure is not None:
        raise post.failure
    out, jobs = post.out, list(post.figures) + ([post.coupling_figure] if post.coupling_figure else [])
    signals = None
    if report:
        from ..results.report import signal_data

        signals = signal_data(out, post.system)
        phases.mark(REPORT_DATA)
    figs = collect(jobs)
    phases.mark(FIGURES)
    summary = {
        "scenario": post.scenario.name,
        **result.summary,
        "metrics": post.metrics,
        "figures": [str(Path(f).relative_to(out)) for f in figs],
        "post_time": time.perf_counter() - post.began,
        "phases": phases.seconds,
    }
    if isinstance(post.render, RenderPool):
        summary["rendering"] = post.render.report()
    if result.system.notes:  # what the system's reader read leniently (an SSP from another tool)
        summary["notes"] = list(result.system.notes)
    atomic_write_json(out / "summary.json", summary)
    result.summary = summary
    return result, summary, signals


def parse_value(text: str):
    """A command-line value as TOML would read it (number, bool, [list], "string"); bare text is a string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text
