"""A results folder on demand: what it holds, and CSV or MATLAB files written from its recording.

    python -m cosim.results status results/draw_m          (also: mrobot-cosim results status ...)
    python -m cosim.results export results/draw_m --mat     signals.mat (MATLAB)
    python -m cosim.results export results/draw_m --csv     signals.csv again, from signals.npy

A run that died of a fatal signal (an FMU's SIGSEGV in process) is "died at t = ... (signal 11,
SIGSEGV)" there, not "running": its crash handler saved the rows and wrote crash.json.

Both read ``signals.npy`` (cosim/results/stream.py), which a run writes as it goes: they work on the folder
of a run that died as well (every row up to its last flush).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from ..engine.checkpoint import CHECKPOINT, Checkpoint, ResumeError
from .stream import SIGNALS, crash_report, read_signals, write_csv, write_mat


def status(folder: Path) -> dict:
    """The folder's run status (summary.json), its recorded rows and time, and its last checkpoint."""
    folder = Path(folder)
    summary_path = folder / "summary.json"
    summary = json.loads(summary_path.read_text()) if summary_path.is_file() else {}
    out = {"folder": str(folder), "status": summary.get("status", "unknown (no summary.json)")}
    crash = crash_report(folder) if out["status"] == "running" else None
    if crash is not None:  # the process died of a signal: its handler said so (cosim/engine/native/crash_rows.h)
        out.update(status=crash["message"], died=crash)
    signals = folder / SIGNALS
    if signals.is_file():
        rec = read_signals(signals)
        out.update(
            rows=len(rec), columns=len(rec.dtype.names) - 1, recorded_until=float(rec["time"][-1]) if len(rec) else None
        )
    if (folder / CHECKPOINT).is_file():
        try:
            out["checkpoint_time"] = Checkpoint.load(folder).time
        except ResumeError as exc:
            out["checkpoint_time"] = f"unreadable: {exc}"
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m cosim.results", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    sub = p.add_subparsers(dest="command", required=True)
    st = sub.add_parser("status", help="the run's status, recorded rows and last checkpoint")
    st.add_argument("folder", type=Path)
    ex = sub.add_parser("export", help="write CSV and/or MATLAB .mat from signals.npy")
    ex.add_argument("folder", type=Path)
    ex.add_argument("--csv", action="store_true", help="signals.csv")
    ex.add_argument("--mat", action="store_true", help="signals.mat (the default when neither is given)")
    args = p.parse_args(argv)
    signals = args.folder / SIGNALS
    if not signals.is_file():
        print(f"error: {args.folder} holds no {SIGNALS}", file=sys.stderr)
        return 2
    if args.command == "status":
        print(json.dumps(status(args.folder), indent=2))
        return 0
    if args.csv:
        print(f"wrote {write_csv(signals, args.folder / 'signals.csv')} rows to {args.folder / 'signals.csv'}")
    if args.mat or not args.csv:
        print(f"wrote {write_mat(signals, args.folder / 'signals.mat')} rows to {args.folder / 'signals.mat'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
