"""A results folder on demand: what it holds, and CSV or MATLAB files written from its recording.

    python -m cosim.results status results/draw_m          (also: mrobot-cosim results status ...)
    python -m cosim.results export results/draw_m --mat     signals.mat (MATLAB)
    python -m cosim.results export results/draw_m --csv     signals.csv again, from signals.npy
    python -m cosim.results compare results/Model Model_ref.csv [--rtol 1e-4] [--atol x=1e-6]
                                                            the run against a reference (compare.py);
                                                            exit 0 pass, 1 fail, 2 cannot compare

Both read ``signals.npy`` (cosim/results/stream.py), which a run writes as it goes: they work on the folder
of a run that died as well (every row up to its last flush).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from ..engine.checkpoint import CHECKPOINT, Checkpoint, ResumeError
from .compare import CompareInputError, compare_files
from .stream import SIGNALS, read_signals, write_csv, write_mat


def status(folder: Path) -> dict:
    """The folder's run status (summary.json), its recorded rows and time, and its last checkpoint."""
    folder = Path(folder)
    summary_path = folder / "summary.json"
    summary = json.loads(summary_path.read_text()) if summary_path.is_file() else {}
    out = {"folder": str(folder), "status": summary.get("status", "unknown (no summary.json)")}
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
    cmp = sub.add_parser(
        "compare",
        help="compare a run's signals with a reference CSV: exit 0 pass, 1 fail, 2 cannot compare",
        description="Every column of the reference against the run interpolated onto the reference's "
        "times (Integer and Boolean columns of a results folder, and --held ones, held). A point passes "
        "when |run - reference| <= atol + rtol * |reference|; the tolerances: given here, else the "
        "AbsTol and RelTol of the cross-check's <Model>_ref.opt beside the reference, else "
        "atol 1e-9, rtol 1e-6.",
    )
    cmp.add_argument("run", type=Path, help="a results folder (signals.npy), or a CSV or .mat table")
    cmp.add_argument("reference", type=Path, help="the reference: a CSV (time first) or .mat table, or a results folder")
    tol_help = "for every signal (VALUE) or for one (NAME=VALUE, repeatable)"
    cmp.add_argument("--atol", action="append", default=[], metavar="[NAME=]VALUE", help=f"absolute tolerance {tol_help}")
    cmp.add_argument("--rtol", action="append", default=[], metavar="[NAME=]VALUE", help=f"relative tolerance {tol_help}")
    cmp.add_argument("--held", action="append", default=[], metavar="NAME", help="compare this signal held, not interpolated")
    cmp.add_argument("--json", action="store_true", help="the comparison as JSON instead of the text report")
    args = p.parse_args(argv)
    if args.command == "compare":
        return compare_command(args)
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


def _tolerances(given: list[str], option: str) -> tuple[float | None, dict[str, float]]:
    """--atol / --rtol values: the one for every signal (or None) and those per signal name."""
    default, named = None, {}
    for item in given:
        name, sep, text = item.rpartition("=")
        try:
            value = float(text)
        except ValueError:
            raise CompareInputError(f"{option} {item!r}: {text!r} is not a number") from None
        if sep:
            named[name] = value
        else:
            default = value
    return default, named


def compare_command(args) -> int:
    """``compare``: the report (or JSON) on stdout; 0 pass, 1 fail, 2 the inputs cannot be compared."""
    try:
        atol, atols = _tolerances(args.atol, "--atol")
        rtol, rtols = _tolerances(args.rtol, "--rtol")
        comparison = compare_files(args.run, args.reference, atol, rtol, atols, rtols, set(args.held))
    except CompareInputError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(json.dumps(comparison.as_dict(), indent=2) if args.json else comparison.report())
    return 0 if comparison.passed else 1


if __name__ == "__main__":
    sys.exit(main())
