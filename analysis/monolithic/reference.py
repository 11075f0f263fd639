#!/usr/bin/env python3
"""The monolithic reference of a co-simulated system: its model code in one program, no FMI.

    python analysis/monolithic/reference.py draw_m [--h 5e-5] [--stop-time T] [--compare] [--out DIR]

``run_monolithic(system)`` writes a plan for build/bin/mrobot_monolithic (monolithic.c) from the very
system file the co-simulation runs: the same instances with the same parameters (each model's
start values from its modelDescription.xml, then the system file's values), the same
connections and recorded variables, the parts in the master's Gauss-Seidel dependency order, and
one step size h for every part: by default the fastest rate in the system, the drive's
current-loop period (``T_current``) or the smallest communication step if that is smaller.
``keep`` names parts that keep their own step instead (e.g. the supervisor's 1 kHz reference,
as in the seed's design: then only the coupling of drives and arm is refined).

``compare(cosim, mono, system)`` gives the co-simulation's error against it: every common column,
and for the arm the joint-angle error (max over joints and time) and the end-point error (max
Euclidean distance over time).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from cosim.engine.master import INIT_PASSES  # noqa: E402
from cosim.model.schedule import dependency_order, late_publishers  # noqa: E402

PROGRAM = ROOT / "build" / "bin" / "mrobot_monolithic"
ARM_FMU = "MRobotArm"


def _hex(text: str) -> str:
    return text.encode().hex() or "-"


def _start_value(var):
    if var.type == "Real":
        return float(var.start)
    if var.type == "Integer":
        return int(var.start)
    if var.type == "Boolean":
        return int(str(var.start).lower() in ("true", "1"))
    return str(var.start)


def _value_line(k: int, var, value) -> str:
    if var.type == "Real":
        return f"Real {k} {var.valueReference} {float(value).hex()}"
    if var.type == "String":
        return f"String {k} {var.valueReference} {_hex(str(value))}"
    return f"{var.type} {k} {var.valueReference} {int(value)}"


def fastest_rate(system) -> float:
    """The drive's current-loop period (any instance's T_current) or the smallest step if smaller."""
    rates = [system.step_size(n) for n in system.instances]
    for inst in system.instances.values():
        var = inst.fmu.variables.get("T_current")
        if var is not None:
            rates.append(float(inst.parameters.get("T_current", var.start)))
    return min(rates)


def whole(x: float, what: str) -> int:
    n = round(x)
    if n < 1 or abs(x - n) > 1e-9 * max(1.0, x):
        raise ValueError(f"{what} = {x!r} is not a whole number")
    return int(n)


def part_order(system) -> list[str]:
    """The instances in the master's Gauss-Seidel dependency order: the order of the parts."""
    names = list(system.instances)
    steps = {n: system.instances[n].step_ticks for n in names}
    return dependency_order(names, {(c.src, c.dst) for c in system.connections}, system.order, steps)


def plan_lines(system, h: float, keep: tuple = ()) -> list[str]:
    order = part_order(system)
    unknown = set(keep) - set(order)
    if unknown:
        raise ValueError(f"keep: no instance {', '.join(sorted(unknown))} (instances: {', '.join(order)})")
    every = {n: whole(system.step_size(n) / h, f"step of {n} / h") if n in keep else 1 for n in order}
    # the master's own rule for which sources publish at their next point, at these rates
    late = late_publishers(every, {(c.src, c.dst) for c in system.connections})
    index = {n: k for k, n in enumerate(order)}
    interval = system.record_ticks * system.base_tick
    lines = [
        "mono-plan 1",
        f"h {float(h).hex()}",
        f"steps {whole(system.stop_time / h, 'stop_time / h')}",
        f"record_every {whole(interval / h, 'record interval / h')}",
        f"init_passes {INIT_PASSES}",
        f"parts {len(order)}",
    ]
    for name in order:
        if any(c.isspace() for c in name):
            raise ValueError(f"instance name {name!r} contains white space")
        lines.append(f"part {system.instances[name].fmu.md.modelName} {name} {every[name]} {int(name in late)}")
    lines.append("values")
    for name in order:
        inst, k = system.instances[name], index[name]
        for var in inst.fmu.md.modelVariables:  # the FMU's start values, as fmi2Instantiate sets them
            if var.start is not None and var.type in ("Real", "Integer", "Boolean", "String"):
                lines.append(_value_line(k, var, _start_value(var)))
        for vname, value in inst.parameters.items():  # then the system file's values
            lines.append(_value_line(k, inst.fmu.variables[vname], value))
    lines.append("end_values")
    conns = sorted(system.connections, key=lambda c: index[c.dst])
    lines.append(f"connections {len(conns)}")
    for c in conns:
        sv = system.instances[c.src].fmu.variables[c.src_var]
        dv = system.instances[c.dst].fmu.variables[c.dst_var]
        lines.append(f"conn {c.type} {index[c.src]} {sv.valueReference} {index[c.dst]} {dv.valueReference}")
    lines.append(f"records {len(system.record)}")
    for inst, var in system.record:
        v = system.instances[inst].fmu.variables[var]
        lines.append(f"rec {v.type} {index[inst]} {v.valueReference}")
    lines.append("end")
    return lines


def run_monolithic(system, workdir: Path | None = None, h: float | None = None, keep: tuple = ()) -> dict:
    """Run the monolithic reference of ``system``: {"table", "wall_s", "h", "status", ...}.

    ``keep``: instances that keep their own communication step of the system file instead of h:
    sampled-data controllers whose rate is part of their design (the supervisor's 1 kHz
    reference). They publish their outputs when time reaches them, as the master does for an
    instance slower than its targets."""
    if not PROGRAM.is_file():
        raise FileNotFoundError(f"{PROGRAM} is not built (make fmus)")
    h = fastest_rate(system) if h is None else h
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(workdir or tmp)
        folder.mkdir(parents=True, exist_ok=True)
        plan, data = folder / f"{system.name}.mono", folder / f"{system.name}.mono.rec"
        plan.write_text("\n".join(plan_lines(system, h, tuple(keep))) + "\n")
        proc = subprocess.run([str(PROGRAM), str(plan), str(data)], capture_output=True, text=True)
        if proc.returncode not in (0, 1):
            raise RuntimeError(f"mrobot_monolithic failed ({proc.returncode}): {proc.stderr.strip()}")
        out = json.loads(proc.stdout.strip().splitlines()[-1])
        columns = [f"{i}.{v}" for i, v in system.record]
        rows = np.fromfile(data, dtype=np.float64).reshape(out["rows"], len(columns))
    table = {"time": np.arange(out["rows"]) * (system.record_ticks * system.base_tick)}
    table.update({c: rows[:, k] for k, c in enumerate(columns)})
    out.update(table=table, h=h, keep=list(keep), stderr=proc.stderr, simulated_s=system.stop_time)
    if out["status"] > 1:  # the model code refused or failed: its own log line says why
        failed = part_order(system)[out["failed_part"]]
        out["error"] = (
            f"part {failed!r} failed with status {out['status']} at step {out['failed_step']} "
            f"(h = {h:g} s): {proc.stderr.strip()}"
        )
    return out


def compare(cosim: dict, mono: dict, system) -> dict:
    """Co-simulation minus monolithic reference: max |error| per common column, and for the arm
    (the instance of MRobotArm) the joint error and the end-point distance (max over time)."""
    n = len(cosim["time"])
    if n == 0 or len(mono["time"]) != n or not np.allclose(cosim["time"], mono["time"], rtol=0, atol=1e-12):
        raise ValueError(
            f"the tables are not sampled at the same times ({n} and {len(mono['time'])} rows): "
            "did one of the runs stop early?"
        )
    common = [c for c in cosim if c != "time" and c in mono]
    out = {"rows": n, "columns": {c: float(np.max(np.abs(cosim[c][:n] - mono[c][:n]))) for c in common}}
    arms = [i for i, inst in system.instances.items() if inst.fmu.md.modelName == ARM_FMU]
    for arm in arms[:1]:
        q = [f"{arm}.q[{k}]" for k in (1, 2, 3)]
        p = [f"{arm}.p[{k}]" for k in (1, 2, 3)]
        if all(c in common for c in q):
            err = np.column_stack([cosim[c][:n] - mono[c][:n] for c in q])
            out["joint_error_max_rad"] = float(np.max(np.abs(err)))
            out["joint_error_rms_rad"] = float(np.sqrt(np.mean(err**2)))
        if all(c in common for c in p):
            d = np.linalg.norm(np.column_stack([cosim[c][:n] - mono[c][:n] for c in p]), axis=1)
            out["endpoint_error_max_m"] = float(np.max(d))
            out["endpoint_error_rms_m"] = float(np.sqrt(np.mean(d**2)))
    return out


def main(argv=None) -> int:
    from cosim.api import run_system
    from cosim.model.system import load_named_system

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("system", help="a system name in cosim/mrobot/systems/ or a .toml path")
    ap.add_argument("--h", type=float, help="the one step size of every part [s] (default: the fastest rate)")
    ap.add_argument("--stop-time", type=float, help="simulated time [s]")
    ap.add_argument(
        "--keep",
        nargs="*",
        default=[],
        metavar="INSTANCE",
        help="instances that keep their own step (e.g. sup: references held at 1 kHz)",
    )
    ap.add_argument("--compare", action="store_true", help="also run the co-simulation and report its error")
    ap.add_argument("--out", type=Path, help="folder for reference.csv and comparison.json")
    args = ap.parse_args(argv)
    system = load_named_system(args.system, {"stop_time": args.stop_time})
    mono = run_monolithic(system, h=args.h, keep=tuple(args.keep))
    if "error" in mono:
        print(f"monolithic {system.name}: {mono['error']}", file=sys.stderr)
        return 1
    print(
        f"monolithic {system.name}: h = {mono['h']:g} s, {mono['simulated_s']:g} s simulated in "
        f"{mono['wall_s']:.3f} s, status {mono['status']}"
    )
    report = {"h": mono["h"], "wall_s": mono["wall_s"], "status": mono["status"]}
    if args.compare:
        err = compare(run_system(system).table, mono["table"], system)
        report["comparison"] = err
        for key in ("joint_error_max_rad", "endpoint_error_max_m"):
            if key in err:
                print(f"co-simulation vs monolithic: {key} = {err[key]:.3g}")
    if args.out:
        args.out.mkdir(parents=True, exist_ok=True)
        cols = list(mono["table"])
        np.savetxt(
            args.out / "reference.csv",
            np.column_stack([mono["table"][c] for c in cols]),
            delimiter=",",
            header=",".join(cols),
            comments="",
            fmt="%.17g",
        )
        (args.out / "comparison.json").write_text(json.dumps(report, indent=2) + "\n")
    return 0 if mono["status"] <= 1 else 1


if __name__ == "__main__":
    sys.exit(main())
