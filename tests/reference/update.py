#!/usr/bin/env python3
"""Regenerate the stored regression references of the scenarios (tests/reference/<scenario>.json).

    python tests/reference/update.py [scenario ...]

Run it only after checking that a change in the results is intended (a retuned drive, a new
default path ...), and commit the JSON files with the change that caused it. Each file holds the
scenario's metrics and a small trace (N_TRACE evenly spaced rows of the key signals) of a run at the
scenario's default settings, plus the versions of the FMUs it came from, for the record.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from cosim.mrobot.scenarios import SCENARIOS, evaluate  # noqa: E402

HERE = Path(__file__).resolve().parent
N_TRACE = 40
TRACE = {
    "energy": ["arm.q[1]", "arm.q[2]", "arm.q[3]", "arm.E_total"],
    "pendulum": ["ref.y", "pendulum.q", "drive.i"],
    "loops": ["drive_i.i", "load_v.dq", "load_q.q"],
    "draw_m": [
        "sup.q_ref[1]",
        "sup.q_ref[2]",
        "sup.q_ref[3]",
        "arm.q[1]",
        "arm.q[2]",
        "arm.q[3]",
        "arm.p[1]",
        "arm.p[2]",
        "arm.p[3]",
        "drive2.i",
    ],
}


def trace_rows(n_rows: int) -> list[int]:
    return np.unique(np.linspace(0, n_rows - 1, N_TRACE).round().astype(int)).tolist()


def reference(name: str) -> dict:
    result, metrics = evaluate(name)
    rows = trace_rows(len(result.time))
    fmus = {i.fmu.name: i.fmu.md.guid for i in result.system.instances.values()}
    return {
        "scenario": name,
        "stop_time": result.system.stop_time,
        "fmu_guids": fmus,
        "metrics": metrics,
        "trace_rows": rows,
        "trace": {c: result[c][rows].tolist() for c in ["time"] + TRACE[name]},
    }


def main(names: list[str]) -> int:
    for name in names or list(SCENARIOS):
        data = reference(name)
        path = HERE / f"{name}.json"
        path.write_text(json.dumps(data, indent=1) + "\n")
        print(f"wrote {path.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
