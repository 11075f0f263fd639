"""Files written atomically, used for every result, checkpoint and summary of the project: to a
temporary file in the same folder, forced to the disk, then ``os.replace``, so a reader (or a run
interrupted while writing) never sees a half-written CSV, JSON or checkpoint. SIGINT is held back
while a file is written.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import threading
from pathlib import Path

import numpy as np


@contextlib.contextmanager
def sigint_deferred():
    """Hold a Ctrl-C until the block is done (only possible in the main thread)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    pending = []
    old = signal.signal(signal.SIGINT, lambda *a: pending.append(a))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)
        if pending and callable(old):
            old(*pending[0])


@contextlib.contextmanager
def atomic_open(path: Path, mode: str = "w"):
    """A file to write that appears at ``path`` whole or not at all: written to a temporary file in
    the same folder, forced to the disk, then renamed over ``path``; removed if the block fails."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with sigint_deferred():
        try:
            with open(tmp, mode, **({} if "b" in mode else {"newline": ""})) as f:
                yield f
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, path)
        finally:
            if tmp.exists():
                tmp.unlink()


def atomic_write_text(path: Path, text: str) -> None:
    with atomic_open(path, "w") as f:
        f.write(text)


def atomic_write_json(path: Path, data: dict) -> None:
    atomic_write_text(path, json.dumps(data, indent=2, sort_keys=False, default=_json_default) + "\n")


def _json_default(x):
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, Path):
        return str(x)
    raise TypeError(f"{type(x).__name__} is not JSON serializable")
