"""MRobot co-simulation on fmpy: system files, the multi-rate master, scenarios.

    from cosim import load_system, run_system
    result = run_system(load_system("cosim/mrobot/systems/draw_m.toml"), out_dir="results/draw_m")
    result["arm.q[1]"], result.summary["real_time_factor"]

Packages, each importing only those below it (tests/tooling/test_dependency_direction.py): mrobot (the
MRobot application: scenarios, figures and video, the render pool, sweeps, system files, paths),
api (run_system), interop (SSP export), results (atomic IO, recorders, the results command),
engine (the master, transfers, observers, coupling, checkpoints, the Python and compiled loops),
model (system files, the schedule, extrapolation), fmi (the FMU bindings over fmpy); cli and
locations (where the FMUs, the compiled loop and the results are, checked out or installed).
"""

# Exported lazily (PEP 562): ``python cosim/run.py`` imports cosim.cli, which starts the render pool
# before the master and fmpy are imported, so that matplotlib's import in the pool overlaps theirs.
_EXPORTS = {
    "CosimError": "engine.master",
    "Master": "engine.master",
    "RunResult": "engine.master",
    "run_system": "api",
    "System": "model.system",
    "SystemFileError": "model.system",
    "load_named_system": "model.system",
    "load_system": "model.system",
}


def __getattr__(name: str):
    if name not in _EXPORTS:
        raise AttributeError(f"module 'cosim' has no attribute {name!r}")
    import importlib

    return getattr(importlib.import_module(f".{_EXPORTS[name]}", __name__), name)


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_EXPORTS))


__all__ = sorted(_EXPORTS)
