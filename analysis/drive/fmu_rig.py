"""A small co-simulation test rig for one Motor8526Drive on one Pendulum, on the FMU layer (cosim/fmi/).

One loop in Python, fixed communication step h, Gauss-Seidel order (the order analysis.drive.model
predicts): at t_n the drive reads the load's q, dq as its encoder and steps; then the load steps
with the drive's new tau, the exact mean joint torque over [t_n, t_n + h], held.

Recorded samples follow the model's convention: row n holds the inputs applied over
[t_n, t_n + h) and the outputs at t_n, read before the step.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from pathlib import Path

import numpy as np
from fmpy import read_model_description

from cosim.fmi.base import extracted
from cosim.fmi.fmi2 import Slave

ROOT = Path(__file__).resolve().parents[2]
FMUS = ROOT / "fmus"

DRIVE_REFERENCES = ("q_ref", "dq_ref", "ddq_ref", "tau_ff")
DRIVE_OUTPUTS = ("tau", "i", "i_ref", "u", "omega_m")
LOAD_OUTPUTS = ("q", "dq")


class Instance(Slave):
    """An instantiated, initialized FMU addressed by variable name (fmpy's checked calls: a failed
    call raises); log lines (status, category, message) in `log`."""

    def __init__(
        self,
        fmu: str | Path,
        name: str,
        parameters: Mapping[str, float] | None = None,
        start_time: float = 0.0,
        initialize: bool = True,
    ):
        fmu = Path(fmu) if Path(fmu).suffix == ".fmu" else FMUS / f"{fmu}.fmu"
        super().__init__(*extracted(fmu), name)
        self.time = start_time
        if initialize:
            self.fmu.setupExperiment(startTime=start_time)
            self.set(**(parameters or {}))
            self.fmu.enterInitializationMode()
            self.fmu.exitInitializationMode()

    def set(self, **values) -> None:
        """Set variables by name (Integer variables take ints, Boolean ones bools)."""
        for vtype, setter, cast in (
            ("Real", self.fmu.setReal, float),
            ("Integer", self.fmu.setInteger, int),
            ("Boolean", self.fmu.setBoolean, bool),
        ):
            typed = {k: v for k, v in values.items() if self.variables[k].type == vtype}
            if typed:
                setter(self.vrs(typed), [cast(v) for v in typed.values()])
        unknown = [k for k in values if self.variables[k].type not in ("Real", "Integer", "Boolean")]
        if unknown:
            raise TypeError(f"cannot set {unknown}: only Real, Integer and Boolean variables")

    def get(self, *names) -> list[float]:
        return self.fmu.getReal(self.vrs(names))

    def step(self, h: float) -> None:
        self.fmu.doStep(currentCommunicationPoint=self.time, communicationStepSize=h)
        self.time += h


Signal = Callable[[np.ndarray], np.ndarray] | np.ndarray | float


def run(
    h: float,
    n: int,
    references: Mapping[str, Signal],
    drive_parameters: Mapping[str, float] | None = None,
    load_parameters: Mapping[str, float] | None = None,
) -> dict[str, np.ndarray]:
    """Co-simulate drive + pendulum for n steps of h seconds from t = 0.

    `references` maps q_ref, dq_ref, ddq_ref, tau_ff to arrays of n values, functions of the time array, or
    constants (missing ones are 0). Returns t and every reference, drive output and load output."""
    t = np.arange(n) * h
    refs = {}
    for name in DRIVE_REFERENCES:
        value = references.get(name, 0.0)
        value = value(t) if callable(value) else value
        refs[name] = np.broadcast_to(np.asarray(value, float), (n,))
    drive = Instance("Motor8526Drive", "drive", drive_parameters)
    load = Instance("Pendulum", "load", load_parameters)
    out = {k: np.empty(n) for k in DRIVE_OUTPUTS + LOAD_OUTPUTS}
    try:
        vr_in = drive.vrs(DRIVE_REFERENCES + ("q_meas", "dq_meas"))
        vr_out, vr_tau = drive.vrs(DRIVE_OUTPUTS), load.vrs(("tau",))
        vr_load = load.vrs(LOAD_OUTPUTS)
        ref_rows = np.column_stack([refs[k] for k in DRIVE_REFERENCES])
        q, dq = load.fmu.getReal(vr_load)
        for k in range(n):
            y = drive.fmu.getReal(vr_out)
            for name, value in zip(DRIVE_OUTPUTS, y):
                out[name][k] = value
            out["q"][k], out["dq"][k] = q, dq
            drive.fmu.setReal(vr_in, [*ref_rows[k], q, dq])
            drive.step(h)
            load.fmu.setReal(vr_tau, drive.fmu.getReal(vr_out[:1]))
            load.step(h)
            q, dq = load.fmu.getReal(vr_load)
    finally:
        drive.free()
        load.free()
    return {"t": t, **refs, **out}


def inertia_load(J: float, b: float, Jr: float | None = None) -> dict[str, float]:
    """Pendulum parameters that make it the pure inertia load J, b (g = 0, unit length)."""
    starts = {v.name: v.start for v in read_model_description(FMUS / "Pendulum.fmu").modelVariables}
    Jr = float(starts["Jr"]) if Jr is None else Jr
    if Jr > J:
        raise ValueError(f"load inertia {J} is below the reflected rotor inertia {Jr}")
    return {"g": 0.0, "length": 1.0, "mass": J - Jr, "Jr": Jr, "b": b}
