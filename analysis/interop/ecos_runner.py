#!/usr/bin/env python3
"""Run an exported SSP in Ecos (ecospy, Ecos-platform): a third FMI importer with its own SSP loader.

Ecos (Lars Ivar Hatledal, NTNU) reads the ``.ssp`` itself (``ecos_simulation_create_from_ssp``):
components, connections, the OSP step-size hints and the parameter sets, which it applies by
name at initialization. Our export binds every instance's values in sets of one name
(cosim.interop.ssp.PARAMETER_SET), so naming that set applies all of them.

    python analysis/interop/ecos_runner.py results/pendulum.ssp --record pendulum.q --out q.csv
    python analysis/interop/ecos_runner.py pendulum --compare     (export, run in Ecos and in the master, compare)

Ecos's fixed-step algorithm is Jacobi with zero-order hold: every instance due at a base step
steps from the values its sources had after the previous base step, a slower instance every
ceil(hint / base) base steps. That is the project master with algorithm = "jacobi",
extrapolation = "zoh". Ecos keeps its time as a double summed step by step (t += h); the samples
here are labelled with the exact k * base instead, the time the master uses.

Needs ``pip install ecospy`` and the TBB runtime its library links (Debian: ``apt-get install libtbb12``).
"""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path

import numpy as np

if __package__ in (None, ""):
    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
from analysis.interop import compare
from analysis.interop.compare import Importer


class EcosError(RuntimeError):
    """Ecos refused the SSP or a call; the message carries Ecos's own."""


def _ecos():
    """ecospy, imported on first use: its import loads libecosc.so, which needs libtbb12."""
    try:
        import ecospy
    except OSError as exc:
        raise EcosError(f"ecospy's library does not load ({exc}); on Debian: apt-get install libtbb12") from exc
    ecospy.EcosLib.set_log_level("warn")  # its default, debug, prints every load and init
    return ecospy


def _getter(sim, var):
    """A function returning ``var``'s current value as a float, by Ecos's "instance::variable" name."""
    get = {
        "Real": sim.get_real,
        "Integer": sim.get_integer,
        "Enumeration": sim.get_integer,
        "Boolean": sim.get_bool,
    }.get(var.type)
    if get is None:
        raise EcosError(f"{var.name}: {var.type} variables cannot be recorded")
    return get


def _decimation(hints: dict[str, float], base: float) -> dict[str, int]:
    """Ecos's step count per instance step: ceil(hint / base), at least 1 (fixed_step_algorithm.cpp)."""
    return {name: max(1, math.ceil(hint / base)) for name, hint in hints.items()}


def _as_used(values: np.ndarray) -> np.ndarray:
    """An input's samples relabelled to the end of the step that used them.

    Ecos hands outputs on to inputs right after every step, so an input read at a communication
    point already holds the value for the step that starts there; the master records an input at
    a point as the value used by the step that ended there, as libcosim's observer does. Each
    sample moves one communication point on; at t = 0 an input has none (NaN)."""
    return np.concatenate([[np.nan], values[:-1]])


def run_ssp(ssp: Path | str, stop_time: float, record: dict[str, list[str]]) -> dict:
    """Load an .ssp with Ecos's SSP loader, apply its parameter set by name and run it to stop_time
    at the OSP base step; returns {instance: {"time": t, variable: values}} sampled at each of the
    instance's communication points (and "_wall_time_s")."""
    from cosim.interop import ssp as ssp_mod

    ssp = Path(ssp).resolve()
    ecospy = _ecos()
    base = ssp_mod.read_base_step(ssp)
    if base is None:
        raise EcosError(f"{ssp}: no OSP FixedStepAlgorithm baseStepSize")
    sets = ssp_mod.read_parameter_set_names(ssp)
    if len(sets) > 1:
        raise EcosError(f"{ssp}: Ecos applies one parameter set by name, the file has {sorted(sets)}")
    variables = compare.ssp_variables(ssp)
    factor = _decimation(ssp_mod.read_step_hints(ssp), base)
    try:
        sim = ecospy.EcosSimulation(ssp_path=str(ssp), step_size=base)
    except Exception as exc:  # ecospy raises a bare Exception carrying Ecos's last error
        raise EcosError(f"Ecos could not load {ssp}: {exc}") from exc
    if not sim.init(0.0, next(iter(sets), None)):
        raise EcosError(f"Ecos could not initialize {ssp}: {ecospy.EcosLib.get_last_error()}")
    watched = {}
    for instance, names in record.items():
        if instance not in variables:
            raise EcosError(f"no instance {instance!r} in {ssp} (has {sorted(variables)})")
        for name in (n for v in names for n in compare.expand(variables[instance], v)):
            if name not in variables[instance]:
                raise EcosError(f"instance {instance!r} has no variable {name!r}")
            get = _getter(sim, variables[instance][name])
            watched.setdefault(instance, []).append((name, get, f"{instance}::{name}"))
    n_steps = round(stop_time / base)
    samples = {inst: {"step": [], **{name: [] for name, _, _ in ws}} for inst, ws in watched.items()}

    def sample(k: int) -> None:
        for inst, ws in watched.items():
            if k % factor.get(inst, 1) == 0:
                samples[inst]["step"].append(k)
                for name, get, ident in ws:
                    samples[inst][name].append(float(get(ident)))

    t0 = time.perf_counter()
    sample(0)
    for k in range(1, n_steps + 1):
        sim.step(1)
        sample(k)
    wall = time.perf_counter() - t0
    sim.terminate()
    if abs(sim.get_time() - n_steps * base) > 1e-9 * max(1.0, stop_time):
        raise EcosError(f"Ecos stopped at {sim.get_time()!r} s, not {n_steps * base!r} s")
    sim.free()
    out: dict = {}
    for inst, columns in samples.items():
        steps = columns.pop("step")
        out[inst] = {"time": np.array(steps) * base}
        for name, values in columns.items():
            is_input = variables[inst][name].causality == "input"
            out[inst][name] = _as_used(np.array(values)) if is_input else np.array(values)
    out["_wall_time_s"] = wall
    return out


# Ecos steps a slower instance every ceil(hint/base) base steps but hands its outputs on right
# after the base step in which it stepped, i.e. a reference for t + H reaches the faster instances
# from t + h on; the master's Jacobi hands them on at t + H. No master setting does what Ecos
# does, so Ecos and the master both run every instance at the base step (measured with the
# declared rates: pendulum 4e-5 rad apart, by that one effect).
IMPORTER = Importer("Ecos", run_ssp, system_overrides=compare.one_step_for_all)


if __name__ == "__main__":
    sys.exit(compare.main(IMPORTER, __doc__))
