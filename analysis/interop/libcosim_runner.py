#!/usr/bin/env python3
"""Run a co-simulated system in libcosim (through libcosimpy): the second, independent FMI importer.

libcosim (Open Simulation Platform, DNV/SINTEF) is written by other people, loads FMUs through the
FMI Library and runs its own fixed-step master. The tests run our FMUs in it and compare with the
project's own master; a user can run the exported SSP the same way:

    python analysis/interop/libcosim_runner.py results/draw_m.ssp --stop-time 2 --record arm.q sup.phase --out q.csv
    python analysis/interop/libcosim_runner.py draw_m --compare     (export, run in libcosim and in the master, compare)

Two ways in, both returning ``{instance: {"time": t, variable: values}}`` sampled at every step
the instance completed (its own communication points):

- ``run_ssp(path, stop_time, record)``: libcosim's SSP loader reads the ``.ssp`` (components,
  connections, parameter sets, the OSP step-size annotations), i.e. the exported file is what is tested.
- ``run_fmus(components, connections, base_step, stop_time, record)``: FMU by FMU through the
  libcosimpy API (local slaves, initial values, ``connect_*_variables``), no SSP involved.
  libcosimc 0.11 exposes no step-size decimation factor, so on this path every FMU steps at the
  base step (a limitation of the C API, not of libcosim's algorithm).

Reals and Integers come from libcosim's time-series observer; Booleans, which it cannot observe,
by stepping one base step at a time with a last-value observer (their value at t = 0 is NaN).

Benchmarks pin libcosim to one CPU (``--cpu N`` = ``taskset -c N``), since it runs FMUs on a
thread pool; correctness does not depend on it.
"""

from __future__ import annotations

import ctypes
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from libcosimpy import CosimLogging
from libcosimpy._internal import libcosimc, wrap_function
from libcosimpy.CosimEnums import CosimVariableCausality, CosimVariableType
from libcosimpy.CosimExecution import CosimExecution
from libcosimpy.CosimObserver import CosimObserver
from libcosimpy.CosimSlave import CosimLocalSlave

if __package__ in (None, ""):
    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
from analysis.interop import compare
from analysis.interop.compare import Importer, expand, record_of, write_csv  # noqa: F401 (used by the tests)

NS = 1_000_000_000  # libcosim counts time in integer nanoseconds


def to_ns(seconds: float) -> int:
    """Seconds to libcosim's nanoseconds; refuses a time that is not a whole number of ns, because
    libcosim would silently round it and the two masters would then step at different times."""
    ns = round(seconds * NS)
    if abs(ns - seconds * NS) > 1e-6 * max(1.0, abs(seconds * NS)):
        raise ValueError(f"{seconds!r} s is not a whole number of nanoseconds")
    return int(ns)


@dataclass
class Component:
    """One FMU instance for ``run_fmus``: name, FMU file and start values by variable name."""

    name: str
    fmu: Path
    start_values: dict = field(default_factory=dict)


@dataclass
class Connection:
    """output ``src.var`` -> input ``dst.var`` (instance and variable names)."""

    src: str
    src_var: str
    dst: str
    dst_var: str


class LibcosimError(RuntimeError):
    """libcosim refused a set-up call or the simulation failed; the message carries libcosim's own."""


def _last_error() -> str:
    fn = wrap_function(lib=libcosimc(), funcname="cosim_last_error_message", restype=ctypes.c_char_p, argtypes=[])
    msg = fn()
    return msg.decode(errors="replace") if msg else "(no message)"


def set_log_level(level: str = "warning") -> None:
    """libcosim's own console log level (trace, debug, info, warning, error, fatal). FMU log lines
    arrive at trace (fmi2OK) up to error; 'trace' shows each FMU message with its thread id."""
    CosimLogging.log_output_level(CosimLogging.CosimLogLevel[level.upper()])


# libcosim's default level is debug: several lines per FMU load and per call on stderr.
set_log_level("warning")


class _Variables:
    """Name -> (reference, type, causality) of every slave in an execution."""

    def __init__(self, execution: CosimExecution):
        self.index = {info.name.decode(): info.index for info in execution.slave_infos()}
        self.vars = {}
        for name, idx in self.index.items():
            self.vars[name] = {
                v.name.decode(): (v.reference, CosimVariableType(v.type), CosimVariableCausality(v.causality))
                for v in execution.slave_variables(idx)
            }

    def expand(self, instance: str, variable: str) -> list[str]:
        return expand(self.vars.get(instance, {}), variable)

    def lookup(self, instance: str, variable: str):
        if instance not in self.vars:
            raise LibcosimError(f"no instance {instance!r} in the libcosim execution (has {sorted(self.vars)})")
        if variable not in self.vars[instance]:
            raise LibcosimError(f"instance {instance!r} has no variable {variable!r}")
        ref, vtype, causality = self.vars[instance][variable]
        return self.index[instance], ref, vtype, causality


def _samples(observer: CosimObserver, slave: int, ref: int, vtype: CosimVariableType, count: int):
    """All samples of one observed variable: (step numbers, times in ns, values).

    Calls libcosimc directly: libcosimpy 0.0.6's time_series_*_samples trims its result by counting
    step numbers equal to 0, so with from_step=0 it drops the last sample (step 0 is a real one)."""
    ctype, fname = (
        (ctypes.c_double, "cosim_observer_slave_get_real_samples")
        if vtype == CosimVariableType.REAL
        else (ctypes.c_int, "cosim_observer_slave_get_integer_samples")
    )
    values, steps, times = (ctype * count)(), (ctypes.c_int64 * count)(), (ctypes.c_int64 * count)()
    fn = wrap_function(
        lib=libcosimc(),
        funcname=fname,
        restype=ctypes.c_int64,
        argtypes=[
            ctypes.c_void_p,
            ctypes.c_int,
            ctypes.c_uint32,
            ctypes.c_int64,
            ctypes.c_size_t,
            ctype * count,
            ctypes.c_int64 * count,
            ctypes.c_int64 * count,
        ],
    )
    n = fn(ctypes.cast(observer.ptr(), ctypes.c_void_p), slave, ref, 0, count, values, steps, times)
    if n < 0:
        raise LibcosimError(f"reading samples failed: {_last_error()}")
    return np.array(steps[:n]), np.array(times[:n]), np.array(values[:n], dtype=float)


def _simulate(execution: CosimExecution, stop_time: float, base_step: float, booleans: list) -> dict:
    """Run to stop_time; returns {(slave, ref): {time_ns: value}} for the Booleans in ``booleans``.

    libcosim's time-series observer cannot record Booleans, so when some are wanted the run goes
    one base step at a time with a last-value observer read after each step (same algorithm,
    same results, slower). Their value at t = 0 is not observable that way: it is NaN."""
    if not booleans:
        if not execution.simulate_until(to_ns(stop_time)):
            raise LibcosimError(f"libcosim simulation failed: {_last_error()}")
        return {}
    last = CosimObserver.create_last_value()
    if not execution.add_observer(last):
        raise LibcosimError(f"add_observer: {_last_error()}")
    by_slave: dict[int, list[int]] = {}
    for slave, ref in booleans:
        by_slave.setdefault(slave, []).append(ref)
    seen: dict = {key: {} for key in booleans}
    for _ in range(int(round(stop_time / base_step))):
        if not execution.step(1):
            raise LibcosimError(f"libcosim step failed: {_last_error()}")
        now = execution.status().current_time
        for slave, refs in by_slave.items():
            for ref, value in zip(refs, last.last_boolean_values(slave, refs)):
                seen[(slave, ref)][now] = float(value)
    return seen


def _observe_and_run(
    execution: CosimExecution, stop_time: float, base_step: float, record: dict[str, list[str]]
) -> dict:
    names = _Variables(execution)
    n_steps = int(round(stop_time / base_step))
    # a buffer for every step plus the initial sample: the default buffer keeps only 10000
    observer = CosimObserver.create_time_series(buffer_size=n_steps + 2)
    if not execution.add_observer(observer):
        raise LibcosimError(f"add_observer: {_last_error()}")
    watched, booleans = [], []
    for instance, variables in record.items():
        for var in [v for name in variables for v in names.expand(instance, name)]:
            slave, ref, vtype, _ = names.lookup(instance, var)
            if vtype == CosimVariableType.BOOLEAN:
                booleans.append((slave, ref))
            elif vtype not in (CosimVariableType.REAL, CosimVariableType.INTEGER):
                raise LibcosimError(f"{instance}.{var}: {vtype.name} variables cannot be recorded")
            elif not observer.start_time_series(slave, ref, vtype):
                raise LibcosimError(f"observe {instance}.{var}: {_last_error()}")
            watched.append((instance, var, slave, ref, vtype))
    t0 = time.perf_counter()
    boolean_samples = _simulate(execution, stop_time, base_step, booleans)
    wall = time.perf_counter() - t0
    status = execution.status()
    if status.current_time != to_ns(stop_time):
        raise LibcosimError(f"libcosim stopped at {status.current_time} ns, not {to_ns(stop_time)} ns")
    out: dict = {}
    for instance, var, slave, ref, vtype in sorted(watched, key=lambda w: w[4] == CosimVariableType.BOOLEAN):
        if vtype == CosimVariableType.BOOLEAN:
            samples = boolean_samples[(slave, ref)]
            entry = out.setdefault(instance, {"time": np.array([0] + sorted(samples)) / NS})
            entry[var] = np.array([samples.get(int(round(t * NS)), np.nan) for t in entry["time"]])
            continue
        _, times, values = _samples(observer, slave, ref, vtype, n_steps + 2)
        entry = out.setdefault(instance, {"time": times / NS})
        if len(entry["time"]) != len(times) or np.any(entry["time"] != times / NS):
            raise LibcosimError(f"{instance}.{var} was sampled at other times than the instance's other variables")
        entry[var] = values
    out["_wall_time_s"] = wall
    return out


def run_ssp(ssp: Path | str, stop_time: float, record: dict[str, list[str]], base_step: float | None = None) -> dict:
    """Load an SSP (``.ssp`` archive or a folder with SystemStructure.ssd) with libcosim's SSP loader
    and simulate it to ``stop_time``. The base step comes from the SSP's OSP FixedStepAlgorithm
    annotation unless ``base_step`` overrides it (it must then be given, to size the observer)."""
    from cosim.interop import ssp as ssp_mod  # reads the base step back from the file itself

    ssp = Path(ssp).resolve()
    declared = ssp_mod.read_base_step(ssp)
    step = base_step if base_step is not None else declared
    if step is None:
        raise LibcosimError(f"{ssp}: no OSP FixedStepAlgorithm baseStepSize and no base_step given")
    try:
        execution = (
            CosimExecution.from_ssp_file(str(ssp))
            if base_step is None
            else CosimExecution.from_ssp_file(str(ssp), step_size=to_ns(base_step))
        )
    except AssertionError as exc:  # libcosimpy asserts on a null execution
        raise LibcosimError(f"libcosim could not load {ssp}: {_last_error()}") from exc
    return _observe_and_run(execution, stop_time, step, record)


def _set_start_value(execution: CosimExecution, names: _Variables, instance: str, var: str, value) -> None:
    slave, ref, vtype, _ = names.lookup(instance, var)
    setter = {
        CosimVariableType.REAL: lambda: execution.real_initial_value(slave, ref, float(value)),
        CosimVariableType.INTEGER: lambda: execution.integer_initial_value(slave, ref, int(value)),
        CosimVariableType.BOOLEAN: lambda: execution.boolean_initial_value(slave, ref, bool(value)),
        CosimVariableType.STRING: lambda: execution.string_initial_value(slave, ref, str(value)),
    }[vtype]
    if not setter():
        raise LibcosimError(f"start value {instance}.{var} = {value!r}: {_last_error()}")


def _connect(execution: CosimExecution, names: _Variables, c: Connection) -> None:
    s_slave, s_ref, s_type, s_caus = names.lookup(c.src, c.src_var)
    d_slave, d_ref, d_type, d_caus = names.lookup(c.dst, c.dst_var)
    where = f"{c.src}.{c.src_var} -> {c.dst}.{c.dst_var}"
    if s_type != d_type:
        raise LibcosimError(f"{where}: {s_type.name} output to {d_type.name} input")
    if s_caus != CosimVariableCausality.OUTPUT or d_caus != CosimVariableCausality.INPUT:
        raise LibcosimError(f"{where}: connects {s_caus.name} to {d_caus.name}, not output to input")
    connect = {
        CosimVariableType.REAL: execution.connect_real_variables,
        CosimVariableType.INTEGER: execution.connect_integer_variables,
        CosimVariableType.BOOLEAN: execution.connect_boolean_variables,
        CosimVariableType.STRING: execution.connect_string_variables,
    }[s_type]
    if connect(s_slave, s_ref, d_slave, d_ref) != 0:
        raise LibcosimError(f"connect {where}: {_last_error()}")


def run_fmus(
    components: list[Component],
    connections: list[Connection],
    base_step: float,
    stop_time: float,
    record: dict[str, list[str]],
) -> dict:
    """Build the system FMU by FMU through libcosimpy's API and simulate it at one common step."""
    execution = CosimExecution.from_step_size(to_ns(base_step))
    slaves = []  # keep the local slaves alive as long as the execution
    for comp in components:
        slave = CosimLocalSlave(str(Path(comp.fmu).resolve()), comp.name)
        slaves.append(slave)
        if execution.add_local_slave(slave) < 0:
            raise LibcosimError(f"add {comp.name} ({comp.fmu}): {_last_error()}")
    names = _Variables(execution)
    for comp in components:
        for var, value in comp.start_values.items():
            _set_start_value(execution, names, comp.name, var, value)
    for c in connections:
        _connect(execution, names, c)
    out = _observe_and_run(execution, stop_time, base_step, record)
    del slaves
    return out


# ------------------------------------------------------------------ from the master's system description
def run_system_ssp(system, ssp_path) -> dict:
    """Run an SSP exported from ``system`` to the system's stop time, recording its record list."""
    return run_ssp(ssp_path, system.stop_time, record_of(system))


def run_system_fmus(system) -> dict:
    """Build ``system`` FMU by FMU through the libcosimpy API (no SSP) and run it.

    libcosimc has no per-instance step size (decimation factor) in its C API, so every instance
    must have the same step; give the master the same steps (overrides {"steps": {"*": h}})."""
    steps = {system.step_size(n) for n in system.instances}
    if len(steps) != 1:
        raise LibcosimError(
            f"{system.name}: the libcosimpy API runs all FMUs at one step, but the steps are "
            f"{ {n: system.step_size(n) for n in system.instances} }"
        )
    components = [Component(name, inst.fmu.path, dict(inst.parameters)) for name, inst in system.instances.items()]
    connections = [Connection(c.src, c.src_var, c.dst, c.dst_var) for c in system.connections]
    return run_fmus(components, connections, steps.pop(), system.stop_time, record_of(system))


IMPORTER = Importer("libcosim", run_ssp)


def differences(system, master_table: dict, result: dict) -> dict[str, float]:
    """max |master - libcosim| of every recorded variable, at the master's record times."""
    return compare.differences(system, master_table, result, "libcosim")


def main(argv=None) -> int:
    ap = compare.argument_parser(__doc__)
    ap.add_argument(
        "--cpu", type=int, help="pin this process (and libcosim's worker threads) to one CPU, like taskset -c"
    )
    ap.add_argument("--log-level", default="warning", help="libcosim log level: trace, debug, info, warning, error")
    args = ap.parse_args(argv)
    if args.cpu is not None:
        os.sched_setaffinity(0, {args.cpu})  # before libcosim starts its thread pool, which inherits it
    set_log_level(args.log_level)
    return compare.run_command(IMPORTER, args)


if __name__ == "__main__":
    sys.exit(main())
