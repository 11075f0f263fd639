"""A results folder on demand: what it holds, its report page, and CSV or MATLAB files written from
its recording.

    python -m cosim.results status results/draw_m          (also: mrobot-cosim results status ...)
    python -m cosim.results export results/draw_m --mat     signals.mat (MATLAB)
    python -m cosim.results export results/draw_m --csv     signals.csv again, from signals.npy
    python -m cosim.results compare results/Model Model_ref.csv [--rtol 1e-4] [--atol x=1e-6]
                                                            the run against a reference (compare.py);
                                                            exit 0 pass, 1 fail, 2 cannot compare
    python -m cosim.results show results/draw_m             report.html in the browser (written
                                                            first if the run left none)
    python -m cosim.results show results/draw_m --print-path    its path only (headless machines)
    python -m cosim.results overlay results/a results/b     a page of both runs' signals overlaid,
                                                            with their difference a - b

A run that died of a fatal signal (an FMU's SIGSEGV in process) is "died at t = ... (signal 11,
SIGSEGV)" in status, not "running": its crash handler saved the rows and wrote crash.json.

All read ``signals.npy`` (cosim/results/stream.py), which a run writes as it goes: they work on the
folder of a run that died as well (every row up to its last flush).
"""

from __future__ import annotations

import argparse
import json
import sys
import webbrowser
from pathlib import Path

from ..engine.checkpoint import CHECKPOINT, Checkpoint, ResumeError
from .compare import CompareInputError, compare_files
from .stream import SIGNALS, crash_report, read_signals, write_csv, write_mat
from .summary import REPORT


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


def system_of(folder: Path):
    """The System a folder's run ran (its summary's system file, with run.json's overrides), for
    the report's units and connections; None when it cannot be loaded here."""
    from ..model.system import SystemFileError, load_system

    try:
        summary = json.loads((folder / "summary.json").read_text())
        run = folder / "run.json"
        overrides = json.loads(run.read_text()).get("overrides") if run.is_file() else None
        return load_system(summary["file"], overrides or None)
    except (OSError, ValueError, KeyError, SystemFileError):
        return None


def _show(path: Path, print_path: bool) -> None:
    if print_path or not webbrowser.open(path.resolve().as_uri()):
        print(path)


def _page_or_error(write) -> Path | None:
    from .report import ReportUnavailable

    try:
        return write()
    except ReportUnavailable as exc:
        print(f"error: {exc}", file=sys.stderr)
        return None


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
    cmp.add_argument(
        "reference", type=Path, help="the reference: a CSV (time first) or .mat table, or a results folder"
    )
    tol_help = "for every signal (VALUE) or for one (NAME=VALUE, repeatable)"
    cmp.add_argument(
        "--atol", action="append", default=[], metavar="[NAME=]VALUE", help=f"absolute tolerance {tol_help}"
    )
    cmp.add_argument(
        "--rtol", action="append", default=[], metavar="[NAME=]VALUE", help=f"relative tolerance {tol_help}"
    )
    cmp.add_argument(
        "--held", action="append", default=[], metavar="NAME", help="compare this signal held, not interpolated"
    )
    cmp.add_argument("--json", action="store_true", help="the comparison as JSON instead of the text report")
    sh = sub.add_parser("show", help=f"open the run's {REPORT} (written first when the run left none)")
    sh.add_argument("folder", type=Path)
    sh.add_argument("--print-path", action="store_true", help="print the page's path instead of opening it")
    sh.add_argument("--rewrite", action="store_true", help=f"write {REPORT} anew from the folder first")
    ov = sub.add_parser("overlay", help="a page of two runs' signals overlaid, with their difference A - B")
    ov.add_argument("folder", type=Path, help="run A")
    ov.add_argument("other", type=Path, help="run B (interpolated to A's times for the difference)")
    ov.add_argument("--out", type=Path, help="the page (default: overlay-<B>.html in A's folder)")
    ov.add_argument("--print-path", action="store_true", help="print the page's path instead of opening it")
    args = p.parse_args(argv)
    if args.command == "compare":
        return compare_command(args)
    for folder in [args.folder, getattr(args, "other", None)]:
        if folder is not None and not (folder / SIGNALS).is_file():
            print(f"error: {folder} holds no {SIGNALS}", file=sys.stderr)
            return 2
    if args.command == "status":
        print(json.dumps(status(args.folder), indent=2))
        return 0
    if args.command in ("show", "overlay"):
        return _page_command(args)
    signals = args.folder / SIGNALS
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


def _page_command(args) -> int:
    from .report import write_overlay, write_report

    if args.command == "show":
        path = args.folder / REPORT
        if args.rewrite or not path.is_file():
            path = _page_or_error(lambda: write_report(args.folder, system_of(args.folder)))
    else:
        out = args.out or args.folder / f"overlay-{args.other.resolve().name}.html"
        path = _page_or_error(lambda: write_overlay(args.folder, args.other, out))
    if path is None:
        return 2
    _show(path, args.print_path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
