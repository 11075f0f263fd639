#!/usr/bin/env python3
"""Does the master's online coupling-defect estimate track the true coupling error? A sweep of the
drive-arm communication step of draw_m against the monolithic reference.

    python analysis/coupling_check.py [--stop-time 3] [--out results/coupling]

writes estimate_vs_true.png and estimate_vs_true.json.

What is compared, and why. The estimate (cosim/model/extrapolation.py) is, per connection and step, the
error of the value the master gave a target for the step, measured at the step's end against
what the source then published: for zero-order hold, the held value minus the source's output at
the step's end. It is computed from the co-simulation alone. The true error of the same coupled
signal is the difference between the input the target had over that step in the co-simulation
and the input it had at the same instant in the monolithic reference (every part at 50 us, each
part reading its sources as they are at that moment, the supervisor kept at its own 1 kHz so that
only the drive-arm coupling differs): recorded at the same instants, cosim minus reference. The
signals are the ones the master extrapolates in draw_m, the arm's joint angles and rates that
reach the drives (q_meas, dq_meas); the drives' torques reach the arm after the drives have
stepped over the same interval (Gauss-Seidel), so nothing is extrapolated there and the estimate
is zero by construction.

"Tracks within a factor of 3": for every extrapolated connection and every communication step
of the sweep (0.1 to 2 ms), the RMS of the estimate over the run is between 1/3 and 3 times the
RMS of the true error over the recorded instants. For zero-order hold the two differ in a known
way: the estimate sees the whole step h held, the true error the step minus the reference's own
50 us (h / (h - 50 us): 2 at 0.1 ms, 1.03 at 2 ms), plus the co-simulation's own state error,
which is small against a step's change while the step is fine enough to be useful. With linear
or quadratic extrapolation the input held over a step is the extrapolated mean over the step,
which differs from the reference's instantaneous input by about half a step's change whatever
the extrapolation: the instantaneous comparison is then no measure of the extrapolation's error,
and the check is made for zero-order hold (the default) only.

The joint error against the reference and each bond's energy residual are written alongside.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from analysis.monolithic.reference import compare, run_monolithic  # noqa: E402
from cosim.api import master_for  # noqa: E402
from cosim.model.system import SYSTEMS_DIR, load_system  # noqa: E402

STEPS = (1e-4, 2e-4, 5e-4, 1e-3, 2e-3)  # drive and arm communication steps [s]
REFERENCE_STEP = 5e-5  # the monolithic reference: the drive's current-loop period
FACTOR = 3.0
EXTRAPOLATED = ("q", "dq")  # arm.q[k] -> drivek.q_meas, arm.dq[k] -> drivek.dq_meas


def draw_m_at(h: float, stop_time: float, extrapolation: str = "zoh"):
    """draw_m with drives and arm at step h, the supervisor at its 1 kHz, recording the drives'
    measured inputs as well."""
    system = load_system(
        SYSTEMS_DIR / "draw_m.toml",
        {
            "stop_time": stop_time,
            "base_tick": 1e-4,
            "extrapolation": extrapolation,
            "record_interval": 2e-3,
            "steps": {"drive1": h, "drive2": h, "drive3": h, "arm": h},
        },
    )
    extra = [(f"drive{k}", f"{v}_meas") for k in (1, 2, 3) for v in EXTRAPOLATED]
    return dataclasses.replace(system, record=list(system.record) + [x for x in extra if x not in system.record])


def rms(x) -> float:
    return float(np.sqrt(np.mean(np.square(x))))


def check_step(h: float, stop_time: float, extrapolation: str = "zoh") -> dict:
    """Estimate and true error of each extrapolated connection at one communication step."""
    system = draw_m_at(h, stop_time, extrapolation)
    result = master_for(system, coupling_estimate=True).run()
    mono = run_monolithic(system, h=REFERENCE_STEP, keep=("sup",))
    if "error" in mono:
        raise RuntimeError(mono["error"])
    ref = mono["table"]
    connections = result.summary["coupling"]["connections"]
    out = {
        "step": h,
        "extrapolation": extrapolation,
        "connections": {},
        "joint_error_rms_rad": compare(result.table, ref, system)["joint_error_rms_rad"],
        "power_bonds": result.summary["coupling"]["power_bonds"],
    }
    for k in (1, 2, 3):
        for v in EXTRAPOLATED:
            dst = f"drive{k}.{v}_meas"
            true = result.table[dst][1:] - ref[dst][1:]  # row 0: both hold the initial value
            estimate = connections[f"arm.{v}[{k}] -> {dst}"]["defect_rms"]
            out["connections"][dst] = {"estimate_rms": estimate, "true_rms": rms(true), "ratio": estimate / rms(true)}
    return out


def sweep(stop_time: float, steps=STEPS, extrapolation: str = "zoh") -> list[dict]:
    return [check_step(h, stop_time, extrapolation) for h in steps]


def figure(rows: list[dict], path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    h = np.array([r["step"] for r in rows]) * 1e3
    fig, (ax, ax_ratio) = plt.subplots(1, 2, figsize=(11, 4.2))
    for v, unit, marker in (("q", "rad", "o"), ("dq", "rad/s", "s")):
        for k in (1, 2, 3):
            dst = f"drive{k}.{v}_meas"
            est = [r["connections"][dst]["estimate_rms"] for r in rows]
            true = [r["connections"][dst]["true_rms"] for r in rows]
            (line,) = ax.loglog(h, true, marker, ls="-", label=f"{dst} true [{unit}]")
            ax.loglog(h, est, marker, ls="--", mfc="none", color=line.get_color(), label=f"{dst} estimate")
            ax_ratio.semilogx(h, np.array(est) / np.array(true), marker, ls="-", color=line.get_color(), label=dst)
    ax.set_xlabel("drive/arm communication step [ms]")
    ax.set_ylabel("RMS coupling error of the signal")
    ax.set_title("online estimate (dashed) vs against the monolithic reference")
    ax.legend(fontsize=6, ncol=2)
    ax.grid(True, which="both", alpha=0.3)
    for y in (FACTOR, 1 / FACTOR):
        ax_ratio.axhline(y, color="k", ls=":", lw=1)
    ax_ratio.axhline(1.0, color="k", lw=0.5)
    ax_ratio.set_yscale("log")
    ax_ratio.set_xlabel("drive/arm communication step [ms]")
    ax_ratio.set_ylabel("estimate / true")
    ax_ratio.set_title(f"within a factor of {FACTOR:g} (dotted)")
    ax_ratio.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--stop-time", type=float, default=3.0, help="simulated time of each run [s]")
    ap.add_argument("--out", type=Path, default=ROOT / "results" / "coupling")
    args = ap.parse_args(argv)
    rows = sweep(args.stop_time)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "estimate_vs_true.json").write_text(json.dumps(rows, indent=2) + "\n")
    figure(rows, args.out / "estimate_vs_true.png")
    worst = max(max(c["ratio"], 1 / c["ratio"]) for r in rows for c in r["connections"].values())
    for r in rows:
        ratios = [c["ratio"] for c in r["connections"].values()]
        print(
            f"h = {r['step'] * 1e3:.1f} ms: estimate/true {min(ratios):.2f} .. {max(ratios):.2f}, "
            f"joint error RMS {r['joint_error_rms_rad']:.3g} rad"
        )
    print(f"worst factor {worst:.2f} (target {FACTOR:g}); {args.out / 'estimate_vs_true.png'}")
    return 0 if worst <= FACTOR else 1


if __name__ == "__main__":
    sys.exit(main())
