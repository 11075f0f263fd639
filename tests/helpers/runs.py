"""Runs of ``python cosim/run.py`` in a process of their own, to be killed with SIGKILL mid-run.

What a test reads back from the folder of a killed run is only what the dead process had written:
nothing of the test's own process is involved.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from numpy.lib import format as npy

from . import ROOT

RUN = ROOT / "cosim" / "run.py"


def command(*args: str) -> list[str]:
    return [sys.executable, str(RUN), *args]


def run(*args: str, env: dict | None = None, timeout: float = 600) -> subprocess.CompletedProcess:
    """The command line to its end; stdout and stderr captured."""
    return subprocess.run(
        command(*args), cwd=ROOT, capture_output=True, text=True, timeout=timeout, env=dict(os.environ, **(env or {}))
    )


def start(*args: str, env: dict | None = None) -> subprocess.Popen:
    return subprocess.Popen(
        command(*args), cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=dict(os.environ, **(env or {}))
    )


def wait_for(condition, proc: subprocess.Popen, what: str, timeout: float = 120.0) -> bool:
    """Poll ``condition()`` every 2 ms until it holds (True) or the process has ended (False)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if condition():
            return True
        if proc.poll() is not None:
            return False
        time.sleep(0.002)
    proc.kill()
    raise AssertionError(f"timed out waiting for {what}")


def with_ctrl_c(cmd: list[str]) -> list[str]:
    """``cmd`` (a Python command line) with SIGINT at its default when it starts, as from a terminal,
    whatever the test runner inherited: a runner started with SIGINT ignored (a background job of a
    non-interactive shell) would pass the ignore on, and Python installs its KeyboardInterrupt
    handler only over the default. A small exec wrapper rather than preexec_fn, which is unsafe in
    a process with threads."""
    reset = "import os, signal, sys; signal.signal(signal.SIGINT, signal.SIG_DFL); os.execv(sys.argv[1], sys.argv[1:])"
    return [sys.executable, "-c", reset, *cmd]


def rows_written(folder: Path, rows: int):
    """A condition: signals.npy holds at least ``rows`` rows (written by the running loop, whether or
    not its header counts them yet)."""
    path = Path(folder) / "signals.npy"

    def holds() -> bool:
        try:
            with open(path, "rb") as f:
                version = npy.read_magic(f)
                read_header = npy.read_array_header_1_0 if version == (1, 0) else npy.read_array_header_2_0
                _, _, dtype = read_header(f)
                return path.stat().st_size - f.tell() >= rows * dtype.itemsize
        except (OSError, ValueError):  # not there yet, or its header being written
            return False

    return holds


def signals_written(folder: Path, header_bytes: int = 4096):
    """A condition: signals.npy holds rows (it is larger than any header of these systems)."""
    path = Path(folder) / "signals.npy"
    return lambda: path.is_file() and path.stat().st_size > header_bytes


def kill_9(proc: subprocess.Popen, after: float) -> bool:
    """SIGKILL ``after`` seconds from now; True if the process was still running (killed mid-run)."""
    time.sleep(after)
    alive = proc.poll() is None
    if alive:
        os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=60)
    if proc.stderr is not None:
        proc.stderr.close()
    return alive and proc.returncode == -signal.SIGKILL


def status(folder: Path) -> str:
    return json.loads((Path(folder) / "summary.json").read_text())["status"]


def bits(column) -> np.ndarray:
    """A float64 column as its bit patterns: equal iff bitwise equal (NaN, -0.0 included)."""
    return np.ascontiguousarray(column, dtype=np.float64).view(np.uint64)


def assert_rows_equal(table: dict, reference: dict, rows: int) -> None:
    """The first ``rows`` rows of every column of ``table`` are bitwise those of ``reference``."""
    assert list(table) == list(reference)
    for name, column in table.items():
        assert len(column) == rows, name
        np.testing.assert_array_equal(bits(column), bits(reference[name][:rows]), err_msg=name)
