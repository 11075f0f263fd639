"""FMI 3.0 Model Exchange of the continuous plants (fmus/fmi3/MRobotArm.fmu, Pendulum.fmu) against
their FMI 2.0 Model Exchange: the same states in the same order, bit for bit the same derivatives,
and the same trajectories when fmpy's CVODE integrates them.

Equality is asserted BITWISE, stronger than the 1e-12 the FMI 3.0 FMUs are held to: both layers
run on one core (fmu_core.c), so both binaries compute the derivatives with the same C code built with the
same flags, and CVODE is deterministic. A difference at all would be a translation bug (a state
order, a value reference, an array mapped onto the wrong elements), not rounding. The largest
difference is printed either way. How close CVODE at rtol 1e-14 comes to Pinocchio and to the
Co-Simulation FMU is measured in tests/fmu/test_model_exchange.py for the FMI 2.0 FMU, so it holds for
this one too.
"""

from __future__ import annotations

import ctypes
import re

import numpy as np
import pytest
from fmpy import extract, read_model_description, simulate_fmu
from fmpy.fmi2 import FMU2Model
from fmpy.fmi3 import FMU3Model
from fmpy.validation import validate_fmu

from helpers import FMUS

PLANTS = ["MRobotArm", "Pendulum"]
RTOL = 1e-14
STOP_TIME = 2.0
# start values and torques away from rest, FMI 2.0 scalar names; FMI 3.0 takes each array whole
START = {
    "MRobotArm": {"q0": [0.1, 0.5, -0.4], "dq0": [0.2, -0.1, 0.3], "tau": [0.4, 1.5, -0.2]},
    "Pendulum": {"q0": [0.7], "dq0": [-0.3], "tau": [0.05]},
}
RANDOM_STATES = 200
REALS = ctypes.POINTER(ctypes.c_double)
RNG = np.random.default_rng(20261216)


def fmi2_names(values: dict) -> dict:
    return {name if len(v) == 1 else f"{name}[{k + 1}]": x for name, v in values.items() for k, x in enumerate(v)}


def fmi3_names(values: dict) -> dict:
    return {name: v[0] if len(v) == 1 else v for name, v in values.items()}


def fmu(model: str, version: int) -> str:
    return str(FMUS / f"{model}.fmu" if version == 2 else FMUS / "fmi3" / f"{model}.fmu")


def as_scalars(result, names: list[str]) -> np.ndarray:
    """The columns of a result: FMI 2.0 scalars, or FMI 3.0 arrays unrolled, one row per time."""
    return np.column_stack([np.asarray(result[n]).reshape(len(result), -1) for n in names])


@pytest.mark.parametrize("model", PLANTS)
def test_the_fmi3_model_exchange_description_has_the_fmi2_states_in_their_order(model):
    md2, md3 = read_model_description(fmu(model, 2)), read_model_description(fmu(model, 3), validate=True)
    assert validate_fmu(fmu(model, 3)) == []
    assert md3.modelExchange.modelIdentifier == md3.coSimulation.modelIdentifier == model
    assert not md3.modelExchange.needsCompletedIntegratorStep
    assert md3.numberOfContinuousStates == md2.numberOfContinuousStates
    assert md3.numberOfEventIndicators == 0
    by_array = list(dict.fromkeys(re.sub(r"\[\d+\]", "", u.variable.derivative.name) for u in md2.derivatives))
    assert [u.variable.derivative.name for u in md3.derivatives] == by_array
    assert [u.variable.name for u in md3.derivatives] == [f"der({s})" for s in by_array]


@pytest.mark.parametrize("model", PLANTS)
def test_fmpy_cvode_on_fmi3_model_exchange_equals_fmi2_bitwise(model):
    """2 s under constant torque from a moving start, CVODE at rtol 1e-14: every state at every
    output point."""
    states = ["q", "dq"] if model == "Pendulum" else [f"{v}[{k}]" for v in ("q", "dq") for k in (1, 2, 3)]
    runs = {}
    for version, names, start in ((2, states, fmi2_names(START[model])), (3, ["q", "dq"], fmi3_names(START[model]))):
        result = simulate_fmu(
            fmu(model, version),
            fmi_type="ModelExchange",
            solver="CVode",
            relative_tolerance=RTOL,
            stop_time=STOP_TIME,
            output_interval=0.01,
            start_values=start,
            output=names,
        )
        runs[version] = (result["time"], as_scalars(result, names))
    (t2, x2), (t3, x3) = runs[2], runs[3]
    assert x2.shape == (len(t2), 2 * len(START[model]["q0"])) and len(t2) == 201
    worst = float(np.max(np.abs(x2 - x3)))
    print(f"{model}: CVODE on FMI 3.0 vs FMI 2.0 Model Exchange, 2 s: max |difference| = {worst:.3g}")
    assert np.array_equal(t2, t3)
    assert worst <= 1e-12
    assert np.array_equal(x2, x3), worst
    assert np.max(np.abs(x2[-1] - x2[0])) > 0.1, "the states moved"


class Plant:
    """One Model Exchange instance of either FMI version in continuous-time mode."""

    def __init__(self, model: str, version: int):
        path = fmu(model, version)
        self.md = read_model_description(path)
        self.version = version
        kind = FMU2Model if version == 2 else FMU3Model
        token = self.md.guid if version == 2 else self.md.instantiationToken
        self.fmu = kind(guid=token, unzipDirectory=extract(path), modelIdentifier=model, instanceName=f"fmi{version}")
        self.fmu.instantiate()
        self.nx = self.md.numberOfContinuousStates
        self.vrs = {v.name: v.valueReference for v in self.md.modelVariables}
        if version == 2:
            self.fmu.setupExperiment(startTime=0.0)
            self.fmu.enterInitializationMode()
            self.fmu.exitInitializationMode()
            self.fmu.newDiscreteStates()
        else:
            self.fmu.enterInitializationMode(startTime=0.0)
            self.fmu.exitInitializationMode()
            self.fmu.updateDiscreteStates()
        self.fmu.enterContinuousTimeMode()

    def set_torque(self, tau: np.ndarray) -> None:
        if self.version == 2:
            names = ["tau"] if len(tau) == 1 else [f"tau[{k + 1}]" for k in range(len(tau))]
            self.fmu.setReal([self.vrs[n] for n in names], list(tau))
        else:
            self.fmu.setFloat64([self.vrs["tau"]], list(tau))

    def derivatives(self, t: float, x: np.ndarray) -> np.ndarray:
        x = np.ascontiguousarray(x, dtype=float)
        dx = np.zeros(self.nx)
        self.fmu.setTime(t)
        self.fmu.setContinuousStates(x.ctypes.data_as(REALS), self.nx)
        pointer = dx.ctypes.data_as(REALS)
        if self.version == 2:
            self.fmu.getDerivatives(pointer, self.nx)
        else:
            self.fmu.getContinuousStateDerivatives(pointer, self.nx)
        return dx

    def free(self) -> None:
        self.fmu.terminate()
        self.fmu.freeInstance()


@pytest.mark.parametrize("model", PLANTS)
def test_fmi3_derivatives_equal_fmi2_bitwise_on_random_states(model):
    """200 random states (angles in [-pi, pi], rates in [-5, 5] rad/s), torques and times."""
    plants = [Plant(model, 2), Plant(model, 3)]
    n_joints = plants[0].nx // 2
    try:
        worst = 0.0
        for _ in range(RANDOM_STATES):
            x = np.concatenate([RNG.uniform(-np.pi, np.pi, n_joints), RNG.uniform(-5.0, 5.0, n_joints)])
            tau, t = RNG.uniform(-3.0, 3.0, n_joints), RNG.uniform(0.0, 10.0)
            for p in plants:
                p.set_torque(tau)
            dx2, dx3 = (p.derivatives(t, x) for p in plants)
            worst = max(worst, float(np.max(np.abs(dx2 - dx3))))
            assert np.array_equal(dx2, dx3), (x, tau, dx2, dx3)
            assert np.array_equal(dx2[:n_joints], x[n_joints:]), "der(q) is dq"
        print(f"{model}: {RANDOM_STATES} random states, max |der FMI 3.0 - der FMI 2.0| = {worst:.3g}")
    finally:
        for p in plants:
            p.free()
