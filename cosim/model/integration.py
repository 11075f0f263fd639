"""How an instance is run: through its FMU's Co-Simulation interface, or through its Model Exchange
interface with the master's solver (cosim/fmi/model_exchange.py), and that solver's settings.

ctypes-free: cosim/model/system.py reads and checks these fields of an ``[[instance]]`` here, in the one
pass that names every problem of a system file::

    interface = "ModelExchange"   # or "CoSimulation"; default: Co-Simulation when the FMU has it
    solver = "cvode"              # CVODE's BDF (as fmpy's simulate_fmu), or "cvode-adams"
    relative_tolerance = 1e-8     # the solver's; absolute tolerance = it times each state's nominal
    max_step = 1e-3               # s, the longest internal step (default: CVODE's own choice)
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from ..fmi.description import CO_SIMULATION, MODEL_EXCHANGE, interfaces_of

INTERFACES = (CO_SIMULATION, MODEL_EXCHANGE)
# CVODE's linear multistep methods: BDF (orders 1-5, for stiff and non-stiff models alike: what
# fmpy's simulate_fmu uses) and Adams-Moulton (orders 1-12, fewer derivative calls on smooth
# non-stiff models such as the arm), both with Newton iteration on a dense Jacobian.
SOLVERS = ("cvode", "cvode-adams")
SOLVER_KEYS = ("solver", "relative_tolerance", "max_step")
INSTANCE_KEYS = ("interface", *SOLVER_KEYS)
DEFAULT_SOLVER = "cvode"
DEFAULT_RELATIVE_TOLERANCE = 1e-6


@dataclass(frozen=True)
class SolverSettings:
    """The integration of one Model Exchange instance between its communication points."""

    solver: str = DEFAULT_SOLVER
    relative_tolerance: float = DEFAULT_RELATIVE_TOLERANCE
    max_step: float | None = None  # s; None: no bound but CVODE's own

    def summary(self) -> dict:
        return {"solver": self.solver, "relative_tolerance": self.relative_tolerance, "max_step": self.max_step}


def _positive_seconds(value) -> bool:
    return not isinstance(value, bool) and isinstance(value, (int, float)) and value > 0 and math.isfinite(value)


def read_interface(spec: dict, md, fmu_name: str, error: Callable[[str, str], None]) -> SolverSettings | None:
    """The instance's solver settings when it runs as Model Exchange, None for Co-Simulation.
    ``error(field, message)`` records a problem (the field's name, e.g. "relative_tolerance")."""
    available = interfaces_of(md)
    interface = spec.get("interface", available[0] if available else CO_SIMULATION)
    if interface not in INTERFACES:
        error("interface", f"{interface!r} is not one of {', '.join(INTERFACES)}")
        return None
    if interface not in available:
        error("interface", f"{interface!r}: {fmu_name} has no {interface} interface (it has {', '.join(available)})")
        return None
    if interface == CO_SIMULATION:
        for key in SOLVER_KEYS:
            if key in spec:
                error(key, f"{spec[key]!r}: a solver setting is for interface = {MODEL_EXCHANGE!r} only")
        return None
    solver = spec.get("solver", DEFAULT_SOLVER)
    if solver not in SOLVERS:
        error("solver", f"{solver!r} is not one of {', '.join(SOLVERS)}")
    rtol = spec.get("relative_tolerance", DEFAULT_RELATIVE_TOLERANCE)
    if not _positive_seconds(rtol) or not rtol < 1:
        error("relative_tolerance", f"{rtol!r} is not a number between 0 and 1")
    max_step = spec.get("max_step")
    if max_step is not None and not _positive_seconds(max_step):
        error("max_step", f"{max_step!r} is not a positive number of seconds")
    if spec.get("isolate") is True:  # the worker process (cosim/fmi/isolation.py) runs Co-Simulation
        error("isolate", f"true: isolation is for Co-Simulation; {fmu_name} runs as {MODEL_EXCHANGE}")
    return SolverSettings(str(solver), float(rtol) if _positive_seconds(rtol) else 0.0, max_step)
