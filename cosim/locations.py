"""Where the product finds what it runs on, the same in a checkout and in an installed package.

From a checkout (``python cosim/run.py``, the tests) the FMUs and the compiled loop are the ones
``make build`` writes (``fmus/``, ``build/lib/``) and results go to the checkout's ``results/``.
An installed package (``pip install .``) carries its own, built when its wheel was made
(``cosim/fmus/``, ``cosim/engine/native/libcosimloop.so``, ``cosim/params/``), and writes results to
``./results`` in the working folder. ``MROBOT_FMU_DIR`` and ``MROBOT_NATIVE_LIB`` select another
build of the same sources (e.g. with sanitizers) in both cases.
"""

from __future__ import annotations

import os
from pathlib import Path

PACKAGE_DIR = Path(__file__).resolve().parent
# Names in system files and on the command line such as "cosim/mrobot/paths/Z.csv" are relative to the
# folder that holds the package: the checkout, or site-packages for an installed package.
PACKAGE_PARENT = PACKAGE_DIR.parent
# The checkout this package runs from, or None when it is installed.
SOURCE_TREE: Path | None = PACKAGE_PARENT if (PACKAGE_PARENT / "models_src" / "tools").is_dir() else None


def _built(checkout_path: str, package_path: str) -> Path:
    return SOURCE_TREE / checkout_path if SOURCE_TREE is not None else PACKAGE_DIR / package_path


FMU_DIR = Path(os.environ.get("MROBOT_FMU_DIR", _built("fmus", "fmus"))).resolve()
NATIVE_LIBRARY = Path(
    os.environ.get("MROBOT_NATIVE_LIB", _built("build/lib/libcosimloop.so", "engine/native/libcosimloop.so"))
)
# Crash isolation (cosim/fmi/isolation.py): the proxy binary and the worker program.
FMI2_PROXY = Path(
    os.environ.get("MROBOT_FMI2_PROXY", _built("build/lib/libfmi2proxy.so", "fmi/isolation/libfmi2proxy.so"))
)
FMI2_WORKER = Path(os.environ.get("MROBOT_FMI2_WORKER", _built("build/bin/fmi2_worker", "fmi/isolation/fmi2_worker")))
# The system files that commands and load_named_system know by name ("draw_m").
SYSTEMS_DIR = PACKAGE_DIR / "mrobot" / "systems"
# The drive's closed loops as designed (written by analysis/drive_design.py), for the loops scenario.
CLOSED_LOOPS = _built("models_src/params/drive_closed_loops.toml", "params/drive_closed_loops.toml")


def results_dir() -> Path:
    """The default folder for results: the checkout's results/, or ./results when installed."""
    return SOURCE_TREE / "results" if SOURCE_TREE is not None else Path.cwd() / "results"
