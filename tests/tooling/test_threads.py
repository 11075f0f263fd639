"""Three instances of each FMU on three threads at once compute, bit for bit, what serial runs do.

* C harness (tests/c/fmu_threads.c, pthreads): three instances step concurrently (started
  together at a barrier), and three are instantiated + initialized on one thread and stepped +
  freed on another; each instance has its own input signal; every Real after every step is
  compared bytewise with three serial runs. Several rounds, to give a race a chance.
* The same from Python threads through ctypes (which releases the GIL during each call), as a
  Python master with a thread pool would drive the FMUs.
* helgrind (valgrind's race detector) on the C harness: no data race at all, also none that
  happens not to change a result (e.g. a static counter).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import threading
from pathlib import Path

import pytest

import fmi2_raw as R
from fmi2_raw import Instance

FMUS = R.model_fmus()
C_STEPS = 3000
HELGRIND_STEPS = 150
PY_STEPS = 600


harness = R.harness_fixture("fmu_threads")
fmu = R.fmu_fixture(FMUS)


def threads_command(harness: Path, fmu: R.FmuBinary, steps: int) -> list[str]:
    args = R.harness_arguments(fmu)
    return [str(harness), *args[:3], str(steps), *args[3:]]


def test_three_threads_in_c_match_serial_runs_bitwise(harness, fmu):
    result = subprocess.run(threads_command(harness, fmu, C_STEPS), capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, f"{fmu.identifier}: {result.stdout}\n{result.stderr[-3000:]}"
    assert "bitwise identical to serial runs" in result.stdout


@pytest.mark.skipif(shutil.which("valgrind") is None, reason="valgrind is not installed")
@pytest.mark.skipif("libasan" in os.environ.get("LD_PRELOAD", ""), reason="valgrind cannot run a sanitizer build")
@pytest.mark.sanitizer
def test_no_data_race_under_helgrind(harness, fmu):
    cmd = ["valgrind", "--tool=helgrind", "--error-exitcode=4"] + threads_command(harness, fmu, HELGRIND_STEPS)
    result = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, f"{fmu.identifier}: helgrind exit {result.returncode}\n{result.stderr[-4000:]}"
    assert "ERROR SUMMARY: 0 errors" in result.stderr


def _run(fmu: R.FmuBinary, index: int, instance: Instance | None = None) -> list[bytes]:
    instance = instance or Instance(fmu, f"py{index}").initialize()
    try:
        return instance.run(1000 * index, PY_STEPS)  # each instance its own stretch of the input signal
    finally:
        instance.free()


def _in_threads(target, args_list) -> list:
    results, errors = [None] * len(args_list), []

    def work(k, args):
        try:
            results[k] = target(*args)
        except BaseException as exc:  # noqa: BLE001 - re-raised in the main thread
            errors.append(exc)

    threads = [threading.Thread(target=work, args=(k, a)) for k, a in enumerate(args_list)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=300)
    if errors:
        raise errors[0]
    return results


def test_three_python_threads_match_serial_runs_bitwise(fmu):
    serial = [_run(fmu, i) for i in range(3)]
    if R.input_signal(fmu, 0)[0]:
        assert serial[0] != serial[1], "the instances' inputs do not reach the outputs"
    assert _in_threads(_run, [(fmu, i) for i in range(3)]) == serial
    # instantiated and initialized here, stepped and freed on other threads
    handed = [Instance(fmu, f"handed{i}").initialize() for i in range(3)]
    assert _in_threads(_run, [(fmu, i, handed[i]) for i in range(3)]) == serial
