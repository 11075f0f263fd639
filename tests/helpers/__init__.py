"""What the tests share: the checkout, the session's build, the built FMUs (no tests here).

``systems`` writes small system files around the TestCounter FMU for the master's tests.
``fmi3`` checks an FMI 3.0 FMU's XML against the standard's schema and brings instances into states.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
# MROBOT_FMU_DIR points the FMU tests at another build of the same sources (e.g. the sanitizer
# build); that build is then made by whoever set it, not by the session.
FMUS = Path(os.environ.get("MROBOT_FMU_DIR", ROOT / "fmus")).resolve()
BUILD = ROOT / "build"


def build_all() -> subprocess.CompletedProcess:
    """Build every FMU and C program with the Makefile's one build command (quick when up to date).

    The build keeps going past a target that fails, so one broken model fails its own tests (its
    .fmu is missing, or stale: an older build's) rather than the whole session; tests/tooling/test_build.py
    fails the session for it, so that no green run rests on a stale FMU."""
    result = subprocess.run(
        ["make", "-s", "build", f"BUILD={BUILD}", f"PYTHON={sys.executable}", "KEEP_GOING=1"],
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    if result.returncode != 0:
        print(f"\nwarning: the FMU build failed for some target:\n{result.stderr[-3000:]}", file=sys.stderr)
    return result


def model_names(fmi_version: int | None = None) -> list[str]:
    """The models under models_src/ (each folder with a variables.toml), sorted; with ``fmi_version``
    only those built for that FMI version (``[model] fmi_versions``: TestTypes has FMI 3.0's own types
    and no FMI 2.0 FMU)."""
    from models_src.tools.fmugen import spec

    dirs = sorted(p.parent for p in (ROOT / "models_src").glob("*/variables.toml"))
    return [d.name for d in dirs if fmi_version is None or fmi_version in spec.load_model(d).fmi_versions]


def fmu_path(name: str) -> Path:
    path = FMUS / f"{name}.fmu"
    assert path.exists(), f"{path} was not built"
    return path


def require_built(path: Path) -> None:
    """Fail the calling test when the session's build did not produce ``path``. Called from a test or
    fixture, after the build: a skip decided at collection would look before the build ran."""
    if not Path(path).is_file():
        pytest.fail(f"{path} was not built (see `make build`)")
