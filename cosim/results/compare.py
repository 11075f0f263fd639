"""A run's signals compared with a reference: the numbers behind ``python -m cosim.results compare``
and a function for a user's own regression tests.

    from cosim.results.compare import compare_files
    comparison = compare_files("results/TestCounter", "TestCounter_ref.csv", rtol=1e-6)
    assert comparison.passed, comparison.report()

Time alignment: the run is interpolated onto the reference's time points (linearly, as the FMI
cross-check rules interpolate a continuous signal; a discrete signal, an Integer or Boolean column
of a results folder or one named as held, at the last run row at or before the point), so every reference value is checked and the reference may be coarser than the
run. A time the reference gives twice is a discontinuity: its left and its right limit each pass
when the run's value matches either of them (the run has one value at the event's time). Points
of the reference outside the run's time span fail, as not covered (a run that ended early).

Tolerance: a point passes when |run - reference| <= atol + rtol * |reference| (numpy's isclose);
defaults atol = 1e-9, rtol = 1e-6, or the AbsTol and RelTol of the cross-check's ``_ref.opt``
beside the reference when there is one; per signal overrides on top.

Matching: a reference column names a run column exactly, or, where the run has no such column, the
one run column "instance.<name>" (the cross-check's names are the FMU's own, the run's are
prefixed with the instance).

``compare_signals`` takes tables in memory (the HTML report may overlay two runs with it);
``compare_files`` reads a results folder (signals.npy), a CSV file or a .mat file for either side.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from ..model.input_files import TableError, read_mat_columns, read_table
from .stream import SIGNALS, signals_table

DEFAULT_ATOL = 1e-9
DEFAULT_RTOL = 1e-6
Table = dict[str, np.ndarray]  # {"time": [rows], "name": [rows], ...}


class CompareInputError(ValueError):
    """Inputs that cannot be compared (unreadable, no such signal, bad tolerance): exit status 2."""


@dataclass(frozen=True)
class Tolerance:
    atol: float = DEFAULT_ATOL
    rtol: float = DEFAULT_RTOL

    def allowed(self, reference: np.ndarray) -> np.ndarray:
        return self.atol + self.rtol * np.abs(reference)


@dataclass
class SignalResult:
    """One signal: how many reference points failed and the worst one (largest error over allowed)."""

    name: str  # the reference's column
    run_name: str  # the run's column it was compared with
    points: int
    failed: int
    tolerance: Tolerance
    held: bool  # compared as a discrete signal (the run held, not interpolated)
    max_error: float  # largest |run - reference| over the points
    worst_time: float | None = None  # where the worst point is (largest error / allowed)
    worst_run: float | None = None
    worst_reference: float | None = None
    worst_allowed: float | None = None
    not_covered: int = 0  # reference points outside the run's time span (counted as failed)

    @property
    def passed(self) -> bool:
        return self.failed == 0


@dataclass
class Comparison:
    run: str
    reference: str
    signals: list[SignalResult] = field(default_factory=list)
    tolerance_source: str = "defaults"

    @property
    def passed(self) -> bool:
        return all(s.passed for s in self.signals)

    @property
    def failed(self) -> list[SignalResult]:
        return [s for s in self.signals if not s.passed]

    def as_dict(self) -> dict:
        return {
            "run": self.run,
            "reference": self.reference,
            "passed": self.passed,
            "tolerance_source": self.tolerance_source,
            "alignment": "the run interpolated onto the reference's times (held for discrete signals)",
            "signals": [{**asdict(s), "passed": s.passed} for s in self.signals],
        }

    def report(self) -> str:
        """The comparison as text: one line per signal, each failure with where and by how much."""
        width = max((len(s.name) for s in self.signals), default=4)
        lines = [
            f"run {self.run}",
            f"reference {self.reference}",
            "the run interpolated linearly onto the reference's times (discrete signals held); "
            f"a point passes when |run - reference| <= atol + rtol * |reference| (tolerances: {self.tolerance_source})",
        ]
        for s in self.signals:
            lines.append(f"  {'PASS' if s.passed else 'FAIL'}  {s.name:<{width}}  {_signal_line(s)}")
        failed = len(self.failed)
        verdict = "PASS" if not failed else f"FAIL ({failed} of {len(self.signals)} signals)"
        lines.append(f"{verdict}: {len(self.signals)} signals compared")
        return "\n".join(lines)


def _signal_line(s: SignalResult) -> str:
    tol = f"atol {s.tolerance.atol:g}, rtol {s.tolerance.rtol:g}"
    name = "" if s.run_name == s.name else f" (run column {s.run_name})"
    how = ", held" if s.held else ""
    if s.passed:
        return f"max |error| {s.max_error:.3g} over {s.points} points ({tol}{how}){name}"
    covered = f", {s.not_covered} outside the run's time span" if s.not_covered else ""
    worst = (
        f"worst at t = {s.worst_time:.9g} s: run {s.worst_run:.9g}, reference {s.worst_reference:.9g}, "
        f"|error| {abs(s.worst_run - s.worst_reference):.3g} > allowed {s.worst_allowed:.3g}"
        if s.worst_run is not None and math.isfinite(s.worst_run)
        else f"first at t = {s.worst_time:.9g} s"
    )
    return f"{s.failed} of {s.points} points out of tolerance{covered}; {worst} ({tol}{how}){name}"


def _matching_column(name: str, run: Table) -> str | None:
    if name in run:
        return name
    found = [c for c in run if c != "time" and c.partition(".")[2] == name]
    return found[0] if len(found) == 1 else None


def _run_at(times: np.ndarray, run_time: np.ndarray, values: np.ndarray, held: bool) -> np.ndarray:
    """The run's values at the reference's times, interpolated or held (the last row at or before)."""
    values = values.astype(np.float64)
    if held:
        rows = np.clip(np.searchsorted(run_time, times, side="right") - 1, 0, len(run_time) - 1)
        return values[rows]
    return np.interp(times, run_time, values)


def _limits_pass(ok: np.ndarray, times: np.ndarray, run: np.ndarray, ref: np.ndarray, allowed: np.ndarray):
    """At a time given twice (a discontinuity), each limit passes when the run matches either one."""
    for r in np.flatnonzero(times[1:] == times[:-1]):
        either = abs(run[r] - ref[r]) <= allowed[r] or abs(run[r] - ref[r + 1]) <= allowed[r + 1]
        ok[r] = ok[r + 1] = either
    return ok


def compare_signals(
    run: Table,
    reference: Table,
    tolerance: Tolerance = Tolerance(),
    per_signal: dict[str, Tolerance] | None = None,
    run_label: str = "run",
    reference_label: str = "reference",
    held_names: frozenset[str] | set[str] = frozenset(),
) -> Comparison:
    """Every column of ``reference`` (but time) against the run (see the module's notes): a run
    column of integers or Booleans (a results folder's typed columns) held, and those named in
    ``held_names`` (a CSV's numbers are all floats). CompareInputError when a column has no match
    in the run or a time column decreases."""
    per_signal = per_signal or {}
    _check_time(run, run_label)
    _check_time(reference, reference_label)
    names = [n for n in reference if n != "time"]
    unknown = sorted((set(per_signal) | set(held_names)) - set(names))
    if unknown:
        raise CompareInputError(f"{unknown} given on the command line: no such column in {reference_label}")
    missing = [n for n in names if _matching_column(n, run) is None]
    if missing:
        columns = ", ".join(c for c in run if c != "time")
        raise CompareInputError(f"{reference_label}: column(s) {missing} not in {run_label} (its columns: {columns})")
    out = Comparison(run_label, reference_label)
    t_ref, t_run = np.asarray(reference["time"], np.float64), np.asarray(run["time"], np.float64)
    span = 1e-9 * max(1.0, abs(t_run[-1]), abs(t_run[0]))
    covered = (t_ref >= t_run[0] - span) & (t_ref <= t_run[-1] + span)
    for name in names:
        column = _matching_column(name, run)
        values = np.asarray(run[column])
        if values.dtype == object:
            raise CompareInputError(f"{run_label}: column {column} holds text, not numbers")
        held = values.dtype.kind in "biu" or name in held_names  # integers and Booleans are held
        tol = per_signal.get(name, tolerance)
        ref = np.asarray(reference[name], np.float64)
        got = _run_at(t_ref, t_run, values, held)
        allowed = tol.allowed(ref)
        error = np.abs(got - ref)
        ok = _limits_pass(error <= allowed, t_ref, got, ref, allowed) & covered
        out.signals.append(_result(name, column, t_ref, got, ref, error, allowed, ok, covered, tol, held))
    return out


def _result(name, column, t_ref, got, ref, error, allowed, ok, covered, tol, held) -> SignalResult:
    result = SignalResult(
        name=name,
        run_name=column,
        points=len(t_ref),
        failed=int(np.count_nonzero(~ok)),
        tolerance=tol,
        held=held,
        max_error=float(np.max(np.where(covered, error, 0.0))) if len(error) else 0.0,
        not_covered=int(np.count_nonzero(~covered)),
    )
    if result.failed:
        badness = np.where(ok, -np.inf, np.where(covered, error / np.maximum(allowed, np.finfo(float).tiny), np.inf))
        r = int(np.argmax(badness))
        result.worst_time = float(t_ref[r])
        if covered[r]:
            result.worst_run, result.worst_reference = float(got[r]), float(ref[r])
            result.worst_allowed = float(allowed[r])
    return result


def _check_time(table: Table, label: str) -> None:
    time = np.asarray(table.get("time", []), np.float64)
    if len(time) == 0:
        raise CompareInputError(f"{label}: no rows (or no 'time' column)")
    if not np.all(np.isfinite(time)):
        raise CompareInputError(f"{label}: a time that is not finite")
    back = np.flatnonzero(np.diff(time) < 0)
    if len(back):
        r = int(back[0])
        raise CompareInputError(
            f"{label}: time {float(time[r + 1])!r} s in data row {r + 2} is before {float(time[r])!r} s in row {r + 1}"
        )


def read_signals_table(path: Path | str) -> Table:
    """A results folder's signals.npy, or a CSV or .mat table (the time first): {"time": ..., name: ...}."""
    path = Path(path)
    if path.is_dir():
        if not (path / SIGNALS).is_file():
            raise CompareInputError(f"{path}: a folder without {SIGNALS} (not a results folder)")
        return dict(signals_table(path / SIGNALS))
    if not path.is_file():
        raise CompareInputError(f"{path}: no such file or results folder")
    try:
        if path.suffix.lower() == ".mat":  # its columns in their own classes: integers held
            return read_mat_columns(path)
        names, data = read_table(path)
    except (OSError, UnicodeDecodeError, TableError) as exc:
        raise CompareInputError(str(exc)) from None
    return {"time": data[:, 0], **{n: data[:, k + 1] for k, n in enumerate(names)}}


def cross_check_tolerance(reference: Path) -> Tolerance | None:
    """The tolerances of the cross-check's ``<Model>_ref.opt`` beside ``<Model>_ref.csv`` (RelTol,
    AbsTol when it gives it), or None without one."""
    opt = reference.with_suffix(".opt")
    if not opt.is_file():
        return None
    values = {}
    for line in opt.read_text(encoding="utf-8", errors="replace").splitlines():
        key, sep, value = line.partition(",")
        try:
            values[key.strip()] = float(value.split("//")[0])
        except ValueError:
            continue
    if "RelTol" not in values:
        return None
    return Tolerance(values.get("AbsTol", DEFAULT_ATOL), values["RelTol"])


def compare_files(
    run: Path | str,
    reference: Path | str,
    atol: float | None = None,
    rtol: float | None = None,
    atols: dict[str, float] | None = None,
    rtols: dict[str, float] | None = None,
    held_names: frozenset[str] | set[str] = frozenset(),
) -> Comparison:
    """A run (results folder, CSV, .mat) against a reference (CSV, .mat, results folder). The
    tolerance of every signal: ``atol`` and ``rtol`` given, else the reference's _ref.opt, else
    the defaults; ``atols`` / ``rtols`` {reference column: value} override them per signal."""
    run, reference = Path(run), Path(reference)
    atols, rtols = atols or {}, rtols or {}
    opt = cross_check_tolerance(reference) if reference.is_file() else None
    base = opt or Tolerance()
    source = reference.with_suffix(".opt").name if opt else "defaults"
    if atol is not None or rtol is not None:
        source = "command line" if opt is None else f"command line over {source}"
    tolerance = Tolerance(base.atol if atol is None else atol, base.rtol if rtol is None else rtol)
    per_signal = {n: Tolerance(atols.get(n, tolerance.atol), rtols.get(n, tolerance.rtol)) for n in {*atols, *rtols}}
    for tol in [tolerance, *per_signal.values()]:
        if not (tol.atol >= 0 and tol.rtol >= 0 and math.isfinite(tol.atol) and math.isfinite(tol.rtol)):
            raise CompareInputError(f"tolerance atol = {tol.atol!r}, rtol = {tol.rtol!r}: not finite and >= 0")
    comparison = compare_signals(
        read_signals_table(run), read_signals_table(reference), tolerance, per_signal, str(run), str(reference), held_names
    )
    comparison.tolerance_source = source
    return comparison
