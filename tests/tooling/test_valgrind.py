"""10,000 life cycles of every FMU leak nothing: under valgrind memcheck, and counted natively.

tests/c/fmu_cycles.c dlopens the FMU binary (nothing else: GUID, step size and value references
come as arguments) and runs 10,000 cycles of instantiate / setup / enter + exit initialization /
a few doSteps / fmi2GetFMUstate + SetFMUstate + free / serialize + deserialize / two refused calls
(their log paths) / every 10th cycle a reset / terminate / free.

* Under valgrind: no error and no definitely or indirectly lost block (exit code 3 otherwise).
  Cycles are never reduced; the step count per cycle is already small. The supervisor runs with a
  tiny letter (LIGHT_INITIALIZATION): its initialization solves the IK along the whole path, and
  the default letter costs ~55 ms per cycle under valgrind. An FMU whose 10,000 cycles would still
  take longer than BUDGET_S under valgrind (measured on a short calibration run) runs only with
  MROBOT_VALGRIND_FULL=1, and the skip message says so.
* Natively, for every FMU: the harness's memory callbacks count the blocks the FMU holds, which
  must be 0 after every cycle (everything the layer allocates goes through the callbacks).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import time
from pathlib import Path

import pytest

import fmi2_raw as R

pytestmark = pytest.mark.sanitizer

CYCLES = 10_000
STEPS = 5  # doSteps per cycle, besides the state round trip and the reset cycle's step
CALIBRATION = 60  # cycles timed under valgrind to predict the full run
BUDGET_S = 90.0  # per FMU under valgrind
FMUS = R.model_fmus()
VALGRIND = ["valgrind", "--leak-check=full", "--error-exitcode=3", "--errors-for-leak-kinds=definite,indirect"]


harness = R.harness_fixture("fmu_cycles")
fmu = R.fmu_fixture(FMUS)


# Parameters that make an FMU's initialization lighter without changing which calls a cycle makes
# or what they allocate: the supervisor checks its whole path by IK at initialization (~55 ms per
# cycle under valgrind with the default letter); a tiny letter drawn fast, with short approach and
# return, has the same phases, the same IK code and the same fixed-size data, and measured
# ~9.5 ms per cycle under valgrind (95 s for 10,000 cycles on a loaded 2-core machine).
LIGHT_INITIALIZATION = {
    "MRobotSupervisor": {
        "letter_height": 0.005,
        "letter_width": 0.005,
        "draw_speed": 1.0,
        "T_approach": 0.1,
        "T_return": 0.1,
        "dwell": 0.01,
    }
}


def cycles_command(harness: Path, fmu: R.FmuBinary, cycles: int) -> list[str]:
    args = R.harness_arguments(fmu)
    vrs = {v.name: v.vr for v in fmu.by_type("Real")}
    light = [f"p{vrs[name]}:{value!r}" for name, value in LIGHT_INITIALIZATION.get(fmu.identifier, {}).items()]
    return [str(harness), *args[:3], str(cycles), str(STEPS), *args[3:], *light]


def run(cmd: list[str], timeout: float) -> tuple[subprocess.CompletedProcess, float]:
    start = time.monotonic()
    result = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    return result, time.monotonic() - start


def test_10000_cycles_free_every_block_natively(harness, fmu):
    result, elapsed = run(cycles_command(harness, fmu, CYCLES), 300)
    print(f"{fmu.identifier}: {CYCLES} cycles natively in {elapsed:.1f} s")
    assert result.returncode == 0, (
        f"{fmu.identifier}: exit {result.returncode}\n{result.stdout}\n{result.stderr[-3000:]}"
    )
    assert f"{CYCLES} cycles of {STEPS} steps: OK" in result.stdout


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("valgrind") is None, reason="valgrind is not installed")
def test_10000_cycles_under_valgrind_leak_nothing(harness, fmu):
    start_up = run(VALGRIND + cycles_command(harness, fmu, 1), 300)[1]  # valgrind's own start
    probe, elapsed = run(VALGRIND + cycles_command(harness, fmu, CALIBRATION), 300)
    assert probe.returncode == 0, f"{fmu.identifier}: valgrind exit {probe.returncode}\n{probe.stderr[-4000:]}"
    predicted = start_up + max(elapsed - start_up, 0.0) / (CALIBRATION - 1) * CYCLES
    if predicted > BUDGET_S and not os.environ.get("MROBOT_VALGRIND_FULL"):
        pytest.skip(
            f"{fmu.identifier}: {CYCLES} cycles would take ~{predicted:.0f} s under valgrind "
            f"(budget {BUDGET_S:.0f} s; {CALIBRATION} cycles were clean); MROBOT_VALGRIND_FULL=1 runs them"
        )
    result, elapsed = run(VALGRIND + cycles_command(harness, fmu, CYCLES), 3600)
    report = result.stderr[-4000:]
    print(f"{fmu.identifier}: {CYCLES} cycles x {STEPS} steps under valgrind in {elapsed:.1f} s")
    assert result.returncode == 0, f"{fmu.identifier}: valgrind exit {result.returncode}\n{result.stdout}\n{report}"
    assert f"{CYCLES} cycles of {STEPS} steps: OK" in result.stdout
    assert "ERROR SUMMARY: 0 errors" in result.stderr, report
    assert "definitely lost" not in result.stderr or "definitely lost: 0 bytes" in result.stderr, report
