"""The plan file of the bare C master (bare_c_master.c): the master's own schedule and transfers, as text.

``write_plan(system, path, unzip_dir)`` builds the very layout the Python master uses for a run
(its schedule, its value buffers and get/set groups, the sampler of its recorder: the master's
own classes, not a re-derivation) from an actually loaded system with zero-order hold (the floor
has no value history: extrapolation and the coupling estimate are the master's), and writes it with the
instances' parameters for bare_c_master.c to read. Doubles are written as hexadecimal floats, so every number
arrives bit for bit, and the floor's records can be compared exactly with the master's.

``run_floor(system, workdir)`` writes the plan, runs build/bin/bare_c_master on it and returns its
timing and the recorded table.
"""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np
from fmpy import extract

from cosim.engine.master import INIT_PASSES
from cosim.engine.observers import SamplingPlan
from cosim.engine.transfers import Transfers
from cosim.fmi.description import is_fmi3
from cosim.fmi.loading import LoadedSystem
from cosim.model.schedule import schedule_for
from cosim.results.recorder import Recorder

ROOT = Path(__file__).resolve().parents[2]
FLOOR = ROOT / "build" / "bin" / "bare_c_master"
TYPES = ("Real", "Integer", "Boolean")


def _hex(text: str) -> str:
    return text.encode().hex() or "-"


def _value(v, typ: str) -> str:
    return float(v).hex() if typ == "Real" else str(int(v))


def refuse_what_the_floor_cannot_run(system) -> None:
    """ValueError for a system the bare C master cannot run as the master does: extrapolation (it
    has no value history), FMI 3.0 instances (it calls FMI 2.0 functions only), inputs from files
    or Model Exchange instances (the master's solver integrates them)."""
    if system.extrapolation != "zoh":
        raise ValueError(
            f"{system.name}: extrapolation {system.extrapolation!r}: the bare C master runs "
            "zero-order hold only (it is the floor of the ZOH loop, without the value history)"
        )
    fmi3 = sorted(name for name, inst in system.instances.items() if is_fmi3(inst.fmu.md))
    if fmi3:
        raise ValueError(
            f"{system.name}: instance(s) {', '.join(fmi3)} use FMI 3.0 FMUs: the bare C master "
            "calls FMI 2.0 functions only (the master's compiled loop runs FMI 3.0 FMUs)"
        )
    if system.input_files:
        raise ValueError(
            f"{system.name}: inputs from {', '.join(f.path.name for f in system.input_files)}: the bare C "
            "master reads no input files (the master's loops set them, cosim/engine/file_inputs.py)"
        )
    integrated = sorted(name for name, inst in system.instances.items() if inst.model_exchange is not None)
    if integrated:
        raise ValueError(
            f"{system.name}: instance(s) {', '.join(integrated)} run as Model Exchange: the bare C "
            "master calls fmi2DoStep only (the master integrates them, cosim/fmi/model_exchange.py)"
        )


def _lines(system, loaded, unzip: dict) -> tuple[list[str], list[str]]:
    """The plan's lines and the recorded column names."""
    sch = schedule_for(system)
    names = list(sch.names)
    li = [loaded.instances[n] for n in names]
    transfers = Transfers(system, loaded.instances, names)
    recorder = Recorder.for_system(system)
    sampling = SamplingPlan([recorder], li, names, system, sch.period)
    out = [
        "cosim-floor-plan 1",
        f"dt {system.base_tick.hex()}",
        f"stop_ticks {system.stop_ticks}",
        f"stop_time {float(system.stop_time).hex()}",
        f"init_passes {INIT_PASSES}",
        f"instances {len(names)}",
    ]
    for k, name in enumerate(names):
        inst = system.instances[name]
        if any(c.isspace() for c in name):
            raise ValueError(f"instance name {name!r} contains white space: the floor plan cannot hold it")
        md = inst.fmu.md
        lib = Path(unzip[str(inst.fmu.path)]) / "binaries" / "linux64" / f"{md.coSimulation.modelIdentifier}.so"
        resources = (Path(unzip[str(inst.fmu.path)]) / "resources").as_uri()
        out.append(f"instance {name} {int(sch.step_ticks[k])} {_hex(str(lib))} {md.guid} {_hex(resources)}")
    for k, name in enumerate(names):  # in the master's order: LoadedSystem applies them instance by instance
        inst = system.instances[name]
        for var, value in inst.parameters.items():
            v = inst.fmu.variables[var]
            if v.type == "String":
                out.append(f"string {k} {v.valueReference} {_hex(str(value))}")
            else:
                out.append(f"param {k} {v.type} {v.valueReference} {_value(value, v.type)}")
    out.append("end_parameters")
    out.append("buffers " + " ".join(str(len(transfers.values.get(t, ()))) for t in TYPES))
    gets = transfers.all_gets()
    out.append(f"gets {len(gets)}")
    for g in gets:
        out.append(f"get {g.instance} {g.type} {g.values.start} {g.n} {_ints(g.vrs)}")
    sets = transfers.all_sets()
    out.append(f"sets {len(sets)}")
    for g in sets:
        if g.convert_at is not None:  # the floor measures the plain transfers only
            raise ValueError(f"{names[g.instance]}: inputs whose units convert: the bare C master does not convert")
        out.append(f"set {g.instance} {g.type} {g.n} {_ints(g.vrs)} {_ints(g.gather)}")
    out.append(f"samplers {len(sampling.samplers)}")
    for s in sampling.samplers:
        out.append(f"sampler {s.interval_ticks} {s.last_tick} {len(s.columns)} {len(s.groups)}")
        for g in s.groups:
            out.append(f"sample {g.instance} {g.type} {g.n} {_ints(g.vrs)} {_ints(g.columns)}")
    out.append(f"period {sch.period}")
    out.append(f"offsets {len(sch.offsets)} {_ints(sch.offsets)}")
    out.append(f"op_start {len(sch.op_start)} {_ints(sch.op_start)}")
    out.append(f"ops {len(sch.ops)} " + " ".join(f"{int(c)} {int(i)}" for c, i in sch.ops))
    out.append("end")
    return out, recorder.columns


def _ints(values) -> str:
    return " ".join(str(int(v)) for v in values)


def extract_fmus(system, folder: Path) -> dict:
    """Unzip every FMU of the system once into ``folder``; {fmu path: unzip dir}."""
    unzip = {}
    for inst in system.instances.values():
        key = str(inst.fmu.path)
        if key not in unzip:
            unzip[key] = extract(key, unzipdir=str(Path(folder) / f"{len(unzip)}-{inst.fmu.path.stem}"))
    return unzip


def write_plan(system, path: Path, unzip: dict) -> list[str]:
    """Write the floor plan of ``system``; returns the recorded column names."""
    refuse_what_the_floor_cannot_run(system)  # before loading: the refusal needs no instance
    with LoadedSystem(system) as loaded:
        lines, columns = _lines(system, loaded, unzip)
    Path(path).write_text("\n".join(lines) + "\n")
    return columns


def run_floor(system, workdir: Path, unzip: dict | None = None, pin_cpu: int | None = None) -> dict:
    """Run the floor on ``system``: {"loop_wall_s", "rows", "status", ..., "table": {...}}."""
    refuse_what_the_floor_cannot_run(system)  # before extracting anything
    workdir = Path(workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    if not FLOOR.is_file():
        raise FileNotFoundError(f"{FLOOR} is not built (make fmus)")
    unzip = unzip or extract_fmus(system, workdir / "fmus")
    plan, data = workdir / f"{system.name}.plan", workdir / f"{system.name}.rec"
    columns = write_plan(system, plan, unzip)
    cmd = (["taskset", "-c", str(pin_cpu)] if pin_cpu is not None else []) + [str(FLOOR), str(plan), str(data)]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode not in (0, 1):
        raise RuntimeError(f"bare_c_master failed ({proc.returncode}): {proc.stderr.strip()}")
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    rows = np.fromfile(data, dtype=np.float64).reshape(out["rows"], len(columns))
    table = {"time": np.arange(out["rows"]) * (system.record_ticks * system.base_tick)}
    table.update({c: rows[:, k] for k, c in enumerate(columns)})
    out["table"], out["stderr"] = table, proc.stderr
    return out
