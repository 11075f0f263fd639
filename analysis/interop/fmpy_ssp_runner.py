#!/usr/bin/env python3
"""Run an exported SSP with fmpy's SSP support (fmpy.ssp): its reader, its instantiation and its
parameter application, with the same fixed-step loop as its ``simulate_ssp``.

    python analysis/interop/fmpy_ssp_runner.py results/pendulum.ssp --record pendulum.q --out q.csv
    python analysis/interop/fmpy_ssp_runner.py pendulum --compare     (export, run here and in the master, compare)

What fmpy does with the file, and so what is tested here:

- ``fmpy.ssp.ssd.read_ssd`` reads the SSD (components, connectors, connections and the system's
  parameter binding);
- ``fmpy.ssp.simulation.instantiate_fmu`` extracts and instantiates each FMU and applies the
  parameter set with fmpy's ``set_parameters``, which takes every parameter named
  "component.variable": the system-level set of our export, the one that carries every instance;
- ``do_step`` sets each input connector, steps, reads each output connector.

``simulate_ssp`` itself steps every component at one step size, Jacobi with zero-order hold (all
step, then every connection is copied), with the time summed in doubles (t += h). It initializes
every FMU on its own (``instantiate_fmu`` enters and leaves initialization mode at once, every input
at its start value) and starts every input at 0 instead of at its source's initial output, so it
cannot reproduce a system whose outputs start elsewhere (the arm starts at q0 != 0) or whose
initial outputs follow their inputs (a drive presets its current from ``tau_ff``). This runner
instantiates with fmpy's calls and fmpy's ``set_parameters`` as ``instantiate_fmu`` does, but
passes the outputs to the connected inputs in initialization mode until nothing changes, like
every co-simulation master (the project's too), and otherwise runs ``simulate_ssp``'s loop. One
step for all instances, so the master runs every instance at the base tick too.
"""

from __future__ import annotations

import shutil
import sys
import time
from pathlib import Path

import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
from fmpy.ssp.simulation import (
    add_path,
    do_step,
    find_components,
    free_fmu,
    get_connections,
    get_value,
    read_ssd,
    set_parameters,
    set_value,
)

if __package__ in (None, ""):
    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
from analysis.interop import compare
from analysis.interop.compare import Importer
from cosim.engine.master import INIT_PASSES


class FmpySspError(RuntimeError):
    """fmpy could not read or run the SSP."""


def _system_parameter_set(ssd):
    """The parameter set bound on the system (names "component.variable"), or None."""
    sets = [s for b in ssd.system.parameterBindings for s in b.parameterValues]
    if len(sets) > 1:
        raise FmpySspError(f"fmpy applies one parameter set, the system binds {[s.name for s in sets]}")
    return sets[0] if sets else None


def _instantiate_into_initialization(component, unzipdir: str, parameters) -> None:
    """fmpy.ssp's instantiate_fmu for an FMI 2.0 FMU, up to initialization mode (left open)."""
    fmu_file = str(Path(unzipdir) / component.source)
    component.unzipdir = extract(fmu_file)
    md = read_model_description(fmu_file, validate=False)
    if md.coSimulation is None:
        raise FmpySspError(f"{component.source} does not support co-simulation")
    component.variables = {v.name: v for v in md.modelVariables}
    component.fmu = FMU2Slave(
        guid=md.guid,
        unzipDirectory=component.unzipdir,
        modelIdentifier=md.coSimulation.modelIdentifier,
        instanceName=component.name,
    )
    component.fmu.instantiate()
    component.fmu.setupExperiment(startTime=0.0)
    if parameters is not None:
        set_parameters(component, parameters)
    component.fmu.enterInitializationMode()


def _initialize(components: dict, connections) -> None:
    """Outputs to connected inputs in initialization mode until nothing changes, then leave it."""
    for _ in range(INIT_PASSES):
        before = [(end.value, start.value) for start, end in connections]
        for c in components.values():
            for conn in c.connectors:
                if conn.kind == "output":
                    conn.value = get_value(c, conn.name)
        for start, end in connections:
            end.value = start.value
        for c in components.values():
            for conn in c.connectors:
                if conn.kind == "input":
                    set_value(c, conn.name, conn.value)
        if [(end.value, start.value) for start, end in connections] == before:
            break
    for c in components.values():
        c.fmu.exitInitializationMode()


def run_ssp(ssp: Path | str, stop_time: float, record: dict[str, list[str]]) -> dict:
    """Read and instantiate the .ssp with fmpy.ssp and run it at its base step to stop_time;
    returns {instance: {"time": t, variable: values}} at every step (and "_wall_time_s")."""
    from cosim.interop import ssp as ssp_mod

    ssp = Path(ssp).resolve()
    step = ssp_mod.read_base_step(ssp)
    if step is None:
        raise FmpySspError(f"{ssp}: no base step (OSP FixedStepAlgorithm baseStepSize)")
    hints = set(ssp_mod.read_step_hints(ssp).values())
    if any(round(h / step) != 1 for h in hints):
        raise FmpySspError(f"{ssp}: fmpy.ssp steps every component at one step, the file asks for {sorted(hints)} s")
    ssd = read_ssd(str(ssp))
    add_path(ssd.system)
    components = {c.name: c for c in find_components(ssd.system)}
    connections = get_connections(ssd.system)
    unzipdir = extract(str(ssp))
    parameters = _system_parameter_set(ssd)
    for c in components.values():
        _instantiate_into_initialization(c, unzipdir, parameters)
    for c in components.values():
        for conn in c.connectors:
            if conn.kind in ("input", "output"):
                conn.value = get_value(c, conn.name)
    _initialize(components, connections)
    watched = {}
    for inst, names in record.items():
        if inst not in components:
            raise FmpySspError(f"no instance {inst!r} in {ssp} (has {sorted(components)})")
        watched[inst] = [n for v in names for n in compare.expand(components[inst].variables, v)]
    rows = {inst: [] for inst in watched}

    def sample() -> None:
        for inst, names in watched.items():
            rows[inst].append([float(get_value(components[inst], n)) for n in names])

    def exchange() -> None:
        for start, end in connections:
            end.value = start.value

    t0 = time.perf_counter()
    sample()
    for c in components.values():  # outputs after initialization, inputs at their start values
        for conn in c.connectors:
            if conn.kind in ("input", "output"):
                conn.value = get_value(c, conn.name)
    exchange()
    n_steps = round(stop_time / step)
    t = 0.0
    for _ in range(n_steps):
        for c in components.values():
            do_step(c, t, step)
        exchange()
        sample()
        t += step  # as simulate_ssp
    wall = time.perf_counter() - t0
    for c in components.values():
        free_fmu(c)
    shutil.rmtree(unzipdir, ignore_errors=True)
    times = np.arange(n_steps + 1) * step
    out: dict = {
        inst: {"time": times, **dict(zip(watched[inst], np.array(r, dtype=float).T))} for inst, r in rows.items()
    }
    out["_wall_time_s"] = wall
    return out


IMPORTER = Importer("fmpy.ssp", run_ssp, system_overrides=compare.one_step_for_all)


if __name__ == "__main__":
    sys.exit(compare.main(IMPORTER, __doc__))
