"""The package as a user installs it: a wheel built from the checkout (`pip wheel .`), installed
into a fresh virtual environment outside the checkout, runs the main job through its console
command from an unrelated folder, with nothing from the checkout on the path.

The environment sees the machine's site-packages (fmpy, numpy, ... are not downloaded again), but
the project itself comes from the wheel: the test checks where `cosim` is imported from.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from helpers import ROOT

pytestmark = [pytest.mark.slow, pytest.mark.external]  # a wheel built and installed in a fresh venv


def _run(cmd: list, cwd: Path, timeout: float = 300) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "MROBOT_FMU_DIR", "MROBOT_NATIVE_LIB")}
    result = subprocess.run([str(c) for c in cmd], cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    assert result.returncode == 0, f"{' '.join(map(str, cmd))}\n{result.stdout[-3000:]}\n{result.stderr[-3000:]}"
    return result


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """(bin folder of a fresh venv with the wheel installed, a working folder outside the checkout)."""
    base = tmp_path_factory.mktemp("install")
    _run([sys.executable, "-m", "pip", "wheel", ROOT, "--no-deps", "-q", "-w", base / "wheel"], cwd=base, timeout=600)
    (wheel,) = (base / "wheel").glob("mrobot_cosim-*.whl")
    assert wheel.name.endswith("-py3-none-linux_x86_64.whl"), wheel.name  # it carries linux binaries
    _run([sys.executable, "-m", "venv", "--system-site-packages", base / "venv"], cwd=base)
    bin_dir = base / "venv" / "bin"
    # --force-reinstall: the wheel, even where an editable install of the checkout is on the machine
    _run([bin_dir / "python", "-m", "pip", "install", "-q", "--no-deps", "--force-reinstall", wheel], cwd=base)
    work = base / "work"
    work.mkdir()
    return bin_dir, work


def test_the_package_comes_from_the_wheel_with_its_binaries(installed):
    bin_dir, work = installed
    probe = (
        "import cosim, cosim.engine.native_loop as n, cosim.locations as l; "
        "print(cosim.__file__); print(l.SOURCE_TREE); print(n.library() is not None); print(l.FMU_DIR)"
    )
    lines = _run([bin_dir / "python", "-c", probe], cwd=work).stdout.split("\n")
    site = Path(bin_dir).parent / "lib"
    assert Path(lines[0]).is_relative_to(site) and not Path(lines[0]).is_relative_to(ROOT), lines[0]
    assert lines[1] == "None"  # installed: nothing read from the checkout
    assert lines[2] == "True"  # the compiled loop shipped in the wheel
    assert {p.name for p in Path(lines[3]).glob("*.fmu")} >= {
        "MRobotArm.fmu",
        "Motor8526Drive.fmu",
        "MRobotSupervisor.fmu",
    }


def test_console_command_runs_the_main_job_from_any_folder(installed):
    bin_dir, work = installed
    r = _run([bin_dir / "mrobot-cosim", "draw_m", "--stop-time", "1", "--no-video", "--no-progress"], cwd=work)
    assert r.stdout.startswith("draw_m: complete\n") and "  time " in r.stdout and "1 s of 1 s" in r.stdout
    summary = json.loads((work / "results" / "draw_m" / "summary.json").read_text())
    assert summary["status"] == "complete" and summary["time_reached"] == 1.0
    assert all(Path(f["path"]).is_relative_to(Path(bin_dir).parent) for f in summary["fmus"].values())
    assert summary["metrics"]["targets"]["met"]
    assert (work / "results" / "draw_m" / "joint_tracking.png").is_file()


def test_python_dash_m_and_the_loops_scenario_find_their_data(installed):
    bin_dir, work = installed
    r = _run([bin_dir / "python", "-m", "cosim", "--help"], cwd=work)
    assert r.stdout.startswith("usage: python -m cosim") and "draw_m" in r.stdout
    out = work / "loops"
    _run([bin_dir / "mrobot-cosim", "loops", "--no-figures", "--no-progress", "--out", out], cwd=work)
    metrics = json.loads((out / "summary.json").read_text())["metrics"]
    assert "predicted" in metrics["current"], metrics["predicted_from"]  # the packaged closed loops
