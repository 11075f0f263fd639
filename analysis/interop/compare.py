"""What every SSP importer runner in analysis/interop shares: the variables to record, the comparison
with the project master, the CSV file and the command line.

A runner supplies one function, ``run_ssp(path, stop_time, record) -> result``, that loads the
``.ssp`` with its importer's own SSP loader and returns ``{instance: {"time": t, variable: values}}``
sampled at communication points of the instance (plus ``"_wall_time_s"``), and an ``Importer``
saying how the project master must run to use the same algorithm. ``main`` then gives it the two
commands every runner has:

    python analysis/interop/<tool>_runner.py results/draw_m.ssp --record arm.q --out q.csv
    python analysis/interop/<tool>_runner.py draw_m --compare      (export, run in the tool and the master, compare)
"""

from __future__ import annotations

import argparse
import io
import sys
import zipfile
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import reduce
from pathlib import Path

import numpy as np

NS = 1_000_000_000


class ComparisonError(RuntimeError):
    """An importer's samples do not line up with the master's record times."""


@dataclass
class Importer:
    """An SSP importer as the shared command line sees it.

    ``master`` is the project master's setting that runs the importer's algorithm (e.g. Jacobi with
    zero-order hold); ``system_overrides(system)`` returns further overrides applied to the system
    before it is exported and run by both, e.g. one step for every instance for a tool that cannot
    step instances at different rates."""

    name: str
    run_ssp: Callable[[Path, float, dict], dict]
    master: dict = field(default_factory=lambda: {"algorithm": "jacobi", "extrapolation": "zoh"})
    system_overrides: Callable = lambda system: {}


def one_step_for_all(system) -> dict:
    """System overrides for a tool that cannot step instances at different rates (or does so with
    another algorithm): every instance at the base tick, in the tool and the master alike."""
    return {"steps": {"*": system.base_tick}}


def record_of(system) -> dict[str, list[str]]:
    """The system's recorded variables as {instance: [variables]}."""
    record: dict[str, list[str]] = {}
    for inst, var in system.record:
        record.setdefault(inst, []).append(var)
    return record


def ssp_variables(ssp: Path) -> dict[str, dict]:
    """{component: {variable name: fmpy ScalarVariable}} from the FMUs inside an .ssp archive."""
    from fmpy import read_model_description
    from lxml import etree

    from cosim.interop import ssp as ssp_mod

    out = {}
    with zipfile.ZipFile(ssp) as z:
        root = etree.fromstring(z.read(ssp_mod.SSD_NAME))
        for comp in root.iterfind(".//ssd:Component", ssp_mod.NS):
            md = read_model_description(io.BytesIO(z.read(comp.get("source"))), validate=False)
            out[comp.get("name")] = {v.name: v for v in md.modelVariables}
    return out


def expand(variables, name: str) -> list[str]:
    """``q`` stands for ``q[1]``, ``q[2]`` ... when there is no scalar named ``q``."""
    if name in variables:
        return [name]
    elements = sorted(
        (int(n[len(name) + 1 : -1]), n)
        for n in variables
        if n.startswith(name + "[") and n.endswith("]") and n[len(name) + 1 : -1].isdigit()
    )
    return [n for _, n in elements] or [name]


def aligned(system, master_table: dict, result: dict, importer: str = "the importer") -> dict:
    """{"instance.variable": (master values, importer values)} at the master's record times.

    The importer samples each instance at communication points of its own; the master records at
    its record interval, always a multiple of the instance's step, so every master row has a
    sample at the same tick (matched by integer tick, not by float time)."""
    tick = system.base_tick
    master_ticks = np.round(np.asarray(master_table["time"]) / tick).astype(np.int64)
    out = {}
    for inst, variables in record_of(system).items():
        their_ticks = np.round(result[inst]["time"] / tick).astype(np.int64)
        idx = np.searchsorted(their_ticks, master_ticks)
        if np.any(idx >= len(their_ticks)) or np.any(
            their_ticks[np.minimum(idx, len(their_ticks) - 1)] != master_ticks
        ):
            raise ComparisonError(f"{inst}: {importer} has no sample at some of the master's record times")
        for var in variables:
            out[f"{inst}.{var}"] = (np.asarray(master_table[f"{inst}.{var}"], dtype=float), result[inst][var][idx])
    return out


def differences(system, master_table: dict, result: dict, importer: str = "the importer") -> dict[str, float]:
    """max |master - importer| of every recorded variable, at the master's record times."""
    out = {}
    for name, (a, b) in aligned(system, master_table, result, importer).items():
        known = ~np.isnan(b)  # a value an importer cannot observe at t = 0 is NaN
        if np.count_nonzero(~known) > 1:
            raise ComparisonError(f"{name}: {importer} has no value at {np.count_nonzero(~known)} record times")
        out[name] = float(np.max(np.abs(a[known] - b[known])))
    return out


def write_csv(result: dict, path: Path) -> None:
    """time and every recorded 'instance.variable', at the times where every recorded instance is at
    a communication point (with several step sizes: the multiples of their least common multiple)."""
    entries = {k: v for k, v in result.items() if not k.startswith("_")}
    ns = [np.round(e["time"] * NS).astype(np.int64) for e in entries.values()]
    common = reduce(np.intersect1d, ns) if ns else np.array([], dtype=np.int64)
    columns = []
    for (instance, entry), t in zip(entries.items(), ns):
        rows = np.searchsorted(t, common)
        columns += [(f"{instance}.{var}", values[rows]) for var, values in entry.items() if var != "time"]
    data = np.column_stack([common / NS] + [v for _, v in columns])
    header = ",".join(["time"] + [name for name, _ in columns])
    np.savetxt(path, data, delimiter=",", header=header, comments="", fmt="%.17g")


def parse_record(items: list[str]) -> dict[str, list[str]]:
    record: dict[str, list[str]] = {}
    for item in items:
        instance, sep, var = item.partition(".")
        if not sep:
            raise SystemExit(f"--record {item!r}: expected instance.variable")
        record.setdefault(instance, []).append(var)
    return record


def load_for(importer: Importer, name_or_path: str, overrides: dict | None = None):
    """The system as ``importer`` and the master both run it: the master in the importer's
    algorithm, with the importer's own restrictions (e.g. one step for all)."""
    from cosim.model.system import load_named_system

    settings = dict(importer.master, **(overrides or {}))
    system = load_named_system(name_or_path, settings)
    extra = importer.system_overrides(system)
    return load_named_system(name_or_path, dict(settings, **extra)) if extra else system


def compare_with_master(importer: Importer, system, ssp_path: Path) -> tuple[dict, dict, object]:
    """Run the exported SSP in the importer and the system in the master: (differences, importer
    result, master run)."""
    from cosim.api import run_system

    theirs = importer.run_ssp(ssp_path, system.stop_time, record_of(system))
    ours = run_system(system)
    return differences(system, ours.table, theirs, importer.name), theirs, ours


def _run_file(importer: Importer, args) -> int:
    from cosim.interop import ssp as ssp_mod

    exp = ssp_mod.read_experiment(args.target)
    stop = args.stop_time if args.stop_time is not None else exp["stop_time"]
    if stop is None:
        raise SystemExit(f"{args.target} has no DefaultExperiment stopTime: give --stop-time")
    result = importer.run_ssp(args.target, stop, parse_record(args.record) if args.record else exp["outputs"])
    print(f"{importer.name}: {args.target} to t = {stop} s in {result['_wall_time_s']:.3f} s wall time")
    if args.out:
        write_csv(result, args.out)
        print(f"wrote {args.out}")
    return 0


def _run_system(importer: Importer, args) -> int:
    """Export the system, run the SSP in the importer and, with --compare, the project master in the
    importer's algorithm; report the largest difference per variable."""
    from cosim.interop import ssp as ssp_mod

    system = load_for(importer, args.target, {"stop_time": args.stop_time} if args.stop_time is not None else None)
    path = args.ssp or Path("results") / f"{system.name}.ssp"
    ssp_mod.export_ssp(system, path)
    problems = ssp_mod.validate(path)
    if problems:
        print("\n".join(f"invalid SSP: {p}" for p in problems), file=sys.stderr)
        return 1
    if not args.compare:
        result = importer.run_ssp(path, system.stop_time, record_of(system))
    else:
        diffs, result, ours = compare_with_master(importer, system, path)
    print(f"{importer.name}: {path} to t = {system.stop_time:g} s in {result['_wall_time_s']:.3f} s wall time")
    if args.out:
        write_csv(result, args.out)
    if not args.compare:
        return 0
    setting = ", ".join(f"{k} {v}" for k, v in importer.master.items())
    print(f"master ({setting}): {ours.wall_time:.3f} s wall time; max |master - {importer.name}| per variable:")
    for name, d in diffs.items():
        print(f"  {name:24s} {d:.3e}{'  > tolerance' if d > args.tol else ''}")
    worst = max(diffs.values(), default=0.0)
    print(f"largest difference {worst:.3e} (tolerance {args.tol:g}): {'agree' if worst <= args.tol else 'DISAGREE'}")
    return 0 if worst <= args.tol else 1


def argument_parser(description: str) -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=description, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument(
        "target",
        help="an .ssp archive (or folder with SystemStructure.ssd), or a system name "
        "in cosim/mrobot/systems/ or a system .toml (exported to an .ssp first)",
    )
    ap.add_argument("--stop-time", type=float, help="simulated time [s] (default: the SSP's / system's)")
    ap.add_argument(
        "--record",
        nargs="+",
        default=[],
        metavar="INSTANCE.VAR",
        help="variables to record from an .ssp (default: every Real/Integer output connector)",
    )
    ap.add_argument("--out", type=Path, help="CSV file for the recorded variables")
    ap.add_argument("--ssp", type=Path, help="for a system: where to write its .ssp (default results/NAME.ssp)")
    ap.add_argument(
        "--compare",
        action="store_true",
        help="for a system: also run the project master in the importer's algorithm and compare "
        "every recorded variable",
    )
    ap.add_argument("--tol", type=float, default=1e-9, help="largest |master - importer| accepted by --compare")
    return ap


def run_command(importer: Importer, args) -> int:
    """An .ssp (or folder) is run as it is; anything else names a system, exported first."""
    target = Path(args.target)
    if target.suffix in (".ssp", ".ssd") or target.is_dir():
        args.target = target
        return _run_file(importer, args)
    return _run_system(importer, args)


def main(importer: Importer, description: str, argv=None) -> int:
    """The command of a runner whose importer takes no options of its own."""
    return run_command(importer, argument_parser(description).parse_args(argv))
