"""The co-simulation from Python: ``run_system`` runs a validated System with its recording and any
other observers (cosim/engine/observers.py) and writes its results folder; ``master_for`` gives the
Master of such a run before it runs (to add observers, or to look at it afterwards).

    from cosim import load_system, run_system
    result = run_system(load_system("cosim/mrobot/systems/energy.toml"), out_dir="results/energy")

The Master (cosim/engine/master.py) writes no results of its own: they are observers of the run
(cosim/results/folder.py), attached here.
"""

from __future__ import annotations

import os

from .engine.checkpoint import Checkpoint
from .engine.master import Master, RunResult
from .engine.observers import Observer
from .model.system import PathLike, System
from .results.folder import results_for


def master_for(
    system: System,
    out_dir: PathLike | None = None,
    progress: bool | None = None,
    engine: str = "auto",
    record: bool = True,
    coupling_estimate: bool | None = None,
    resume: Checkpoint | None = None,
    report: bool = True,
) -> Master:
    """The Master of one run of ``system`` with its results attached: the system's [record] streamed
    to out_dir (with summary.json, signals.csv and, unless ``report`` is False, report.html), else
    recorded in memory; ``record`` False: not recorded (other observers take its place).
    ``engine`` and the rest: see Master."""
    results = results_for(system, out_dir, record, resume.rows if resume is not None else None, report)
    return Master(system, progress, engine, coupling_estimate=coupling_estimate, resume=resume, results=results)


def run_system(
    system: System,
    out_dir: PathLike | None = None,
    progress: bool | None = None,
    engine: str | None = None,
    coupling_estimate: bool | None = None,
    resume: Checkpoint | None = None,
    observers: tuple[Observer, ...] = (),
    report: bool = True,
) -> RunResult:
    """Run a validated System; write signals.npy, signals.csv, summary.json and report.html (unless
    ``report`` is False: cosim/results/report.py) to out_dir if given.
    ``engine`` (see Master) defaults to the MROBOT_ENGINE environment variable, else "auto";
    ``resume``: continue from this checkpoint of a run of the same system into out_dir;
    ``observers``: more observers of the run, after its recording (cosim/engine/observers.py)."""
    master = master_for(
        system,
        out_dir,
        progress,
        engine or os.environ.get("MROBOT_ENGINE", "auto"),
        coupling_estimate=coupling_estimate,
        resume=resume,
        report=report,
    )
    for observer in observers:
        master.add_observer(observer)
    return master.run()
