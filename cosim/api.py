"""The co-simulation from Python: ``run_system`` runs a validated System with its recorder and any
other observers (cosim/engine/observers.py) and writes its results folder.

    from cosim import load_system, run_system
    result = run_system(load_system("cosim/mrobot/systems/energy.toml"), out_dir="results/energy")
"""

from __future__ import annotations

import os

from .engine.checkpoint import Checkpoint
from .engine.master import Master, RunResult
from .engine.observers import Observer
from .model.system import PathLike, System


def run_system(
    system: System,
    out_dir: PathLike | None = None,
    progress: bool | None = None,
    engine: str | None = None,
    coupling_estimate: bool | None = None,
    resume: Checkpoint | None = None,
    observers: tuple[Observer, ...] = (),
) -> RunResult:
    """Run a validated System; write signals.npy, signals.csv and summary.json to out_dir if given.
    ``engine`` (see Master) defaults to the MROBOT_ENGINE environment variable, else "auto";
    ``resume``: continue from this checkpoint of a run of the same system into out_dir;
    ``observers``: more observers of the run, after its recorder (cosim/engine/observers.py)."""
    master = Master(
        system,
        out_dir,
        progress,
        engine or os.environ.get("MROBOT_ENGINE", "auto"),
        coupling_estimate=coupling_estimate,
        resume=resume,
    )
    for observer in observers:
        master.add_observer(observer)
    return master.run()
