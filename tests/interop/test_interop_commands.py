"""The README's "Using the FMUs in other tools" commands, run exactly as written, in order, from the
repository root (their outputs go to results/, which git ignores). The list below must appear
verbatim in the README section, so the documentation and the tested commands cannot drift apart."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from helpers import ROOT

pytestmark = pytest.mark.external  # libcosim, Ecos and fmpy's SSP runner

SECTION = "## Using the FMUs in other tools"
COMMANDS = [
    "python -m fmpy validate fmus/MRobotArm.fmu",
    "python -m fmpy validate fmus/Motor8526Drive.fmu",
    "python -m fmpy validate fmus/MRobotSupervisor.fmu",
    "python -m fmpy validate fmus/Pendulum.fmu",
    "python -m fmpy validate fmus/fmi3/MRobotArm.fmu",
    "mkdir -p results",
    "python -m fmpy simulate fmus/MRobotArm.fmu --stop-time 1 --output-interval 2e-4 --output-file results/MRobotArm_fmpy.csv",  # noqa: E501 (as in the README)
    "python -c \"from fmpy import simulate_fmu; r = simulate_fmu('fmus/MRobotArm.fmu', fmi_type='ModelExchange', solver='CVode', relative_tolerance=1e-10, stop_time=1.0); print(r[-1])\"",  # noqa: E501 (as in the README)
    "cp fmus/MRobotArm.fmu results/MRobotArm_src.fmu && zip -qd results/MRobotArm_src.fmu 'binaries/*'",
    "python -m fmpy compile results/MRobotArm_src.fmu",
    "python cosim/run.py draw_m --export-ssp results/draw_m.ssp",
    "python -m cosim.interop.ssp pendulum results/pendulum.ssp",
    "python -m cosim.interop.ssp draw_m results/draw_m_oms.ssp --flavour omsimulator",
    "python cosim/run.py results/pendulum.ssp --stop-time 1 --no-figures --out results/pendulum_from_ssp",
    "python analysis/interop/libcosim_runner.py results/draw_m.ssp --record arm.q sup.q_ref --out results/draw_m_libcosim.csv",  # noqa: E501 (as in the README)
    "python analysis/interop/libcosim_runner.py draw_m --compare",
    "taskset -c 0 python analysis/interop/libcosim_runner.py results/pendulum.ssp",
    "python analysis/interop/ecos_runner.py pendulum --compare --ssp results/pendulum_ecos.ssp",
    "python analysis/interop/fmpy_ssp_runner.py pendulum --compare --ssp results/pendulum_fmpy.ssp",
]


def documented_commands() -> list[str]:
    text = (ROOT / "README.md").read_text()
    if SECTION not in text:
        pytest.fail(f"no README section {SECTION!r}")
    section = text.split(SECTION, 1)[1].split("\n## ", 1)[0]
    blocks = re.findall(r"```sh\n(.*?)```", section, flags=re.S)
    return [line.strip() for b in blocks for line in b.splitlines() if line.strip()]


def test_the_documented_commands_are_the_tested_ones():
    assert documented_commands() == COMMANDS


def test_the_documented_commands_run():
    # `python` in the commands is the interpreter running the tests (the one with the packages)
    env = dict(os.environ, PATH=f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}")
    log = []
    for cmd in COMMANDS:
        r = subprocess.run(["bash", "-c", cmd], cwd=ROOT, capture_output=True, text=True, env=env)
        log.append(f"$ {cmd}\n{r.stdout[-1500:]}{r.stderr[-1500:]}")
        assert r.returncode == 0, "\n".join(log[-2:])
    for compared in [c for c in COMMANDS if "--compare" in c]:  # libcosim, Ecos and fmpy.ssp against the master
        assert "agree" in log[COMMANDS.index(compared)], compared
    assert (ROOT / "results" / "draw_m_libcosim.csv").stat().st_size > 0
