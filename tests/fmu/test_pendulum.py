"""Pendulum FMU: validation, physics against closed forms, refused inputs, FMU states, instances."""

from __future__ import annotations

import math

import numpy as np
import pytest
from fmpy.fmi1 import FMICallException
from fmpy.validation import validate_fmu

from analysis.drive.fmu_rig import Instance
from analysis.drive.model import Motor, fmu_defaults
from helpers import fmu_path

H = 2e-4


def pendulum(**parameters) -> Instance:
    return Instance(fmu_path("Pendulum"), "pendulum", parameters)


def simulate(p: Instance, n: int, tau: float = 0.0, h: float = H) -> np.ndarray:
    p.set(tau=tau)
    out = [p.get("q", "dq", "ddq")]
    for _ in range(n):
        p.step(h)
        out.append(p.get("q", "dq", "ddq"))
    return np.array(out)


def inertia(s: dict) -> float:
    return s["Jr"] + s["mass"] * s["length"] ** 2


def test_validates_clean_with_units_and_descriptions():
    path = fmu_path("Pendulum")
    assert validate_fmu(str(path)) == []
    p = pendulum()
    for v in p.md.modelVariables:
        assert v.description, v.name
        assert v.unit, v.name
    p.free()


def test_defaults_reflect_the_motor_and_present_the_design_load():
    s = fmu_defaults("Pendulum")
    motor = Motor.from_toml()
    assert s["Jr"] == pytest.approx(motor.N**2 * motor.Jm, rel=1e-15)
    assert inertia(s) == pytest.approx(0.05, rel=1e-3)


def test_pure_inertia_under_constant_torque_is_exact():
    """g = 0, b = 0: q = tau t^2 / (2 J); RK4 is exact on this polynomial."""
    s = fmu_defaults("Pendulum")
    p = pendulum(g=0.0, b=0.0)
    r = simulate(p, 500, tau=0.8)
    t = np.arange(501) * H
    J = inertia(s)
    np.testing.assert_allclose(r[:, 0], 0.8 * t**2 / (2 * J), rtol=1e-12, atol=1e-15)
    # ddq is computed at the end of each step with the torque then applied (row 0 is before the
    # first step, when the torque was still the start value 0)
    np.testing.assert_allclose(r[1:, 2], 0.8 / J, rtol=1e-12)
    p.free()


def test_viscous_friction_decays_exponentially():
    s = fmu_defaults("Pendulum")
    p = pendulum(g=0.0, dq0=1.0)
    r = simulate(p, 2000)
    t = np.arange(2001) * H
    np.testing.assert_allclose(r[:, 1], np.exp(-s["b"] * t / inertia(s)), rtol=1e-9)
    p.free()


def test_small_oscillation_period():
    """Zero crossings of q(t) from q0 = 0.01 rad: period 2 pi sqrt(J / (m g l)) (1 + q0^2/16)."""
    s = fmu_defaults("Pendulum")
    p = pendulum(b=0.0, q0=0.01)
    r = simulate(p, 10000)
    q = r[:, 0]
    k = np.nonzero((q[:-1] > 0) & (q[1:] <= 0))[0]
    crossings = (k + q[k] / (q[k] - q[k + 1])) * H
    period = np.mean(np.diff(crossings))
    expected = 2 * math.pi * math.sqrt(inertia(s) / (s["mass"] * s["g"] * s["length"])) * (1 + 0.01**2 / 16)
    assert period == pytest.approx(expected, rel=1e-5)
    p.free()


def test_energy_is_conserved_without_friction():
    s = fmu_defaults("Pendulum")
    p = pendulum(b=0.0, q0=2.0)
    r = simulate(p, 10000)
    mgl = s["mass"] * s["g"] * s["length"]
    E = 0.5 * inertia(s) * r[:, 1] ** 2 + mgl * (1 - np.cos(r[:, 0]))
    assert np.abs(E - E[0]).max() < 1e-9 * E[0]
    p.free()


@pytest.mark.parametrize("name, value", [("tau", float("nan")), ("length", -0.1), ("h_int", 0.0), ("g", -9.81)])
def test_bad_input_is_refused_with_a_message(name, value):
    p = Instance(fmu_path("Pendulum"), "pendulum", initialize=False)
    with pytest.raises(FMICallException):
        p.fmu.setReal(p.vrs([name]), [value])
    assert p.log and p.log[-1][0] == "Error" and name in p.log[-1].message
    p.free()


def test_zero_inertia_fails_initialization_with_a_message():
    p = Instance(fmu_path("Pendulum"), "pendulum", initialize=False)
    p.fmu.setupExperiment(startTime=0.0)
    p.set(Jr=0.0, mass=0.0)
    p.fmu.enterInitializationMode()
    with pytest.raises(FMICallException):
        p.fmu.exitInitializationMode()
    assert "inertia" in p.log[-1].message
    p.free()


def test_oversized_step_is_refused_and_the_instance_stays_usable():
    p = pendulum(q0=0.3)
    with pytest.raises(FMICallException):
        p.fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=5e3)
    assert "sub-steps" in p.log[-1].message
    assert p.get("q")[0] == 0.3
    p.step(H)
    assert p.get("q")[0] < 0.3
    p.free()


def test_fmu_state_round_trip_and_independent_instances():
    a, b = pendulum(q0=0.5), pendulum(q0=-1.0)
    simulate(a, 10, tau=0.2)
    state = a.fmu.getFMUstate()
    t = a.time
    first = simulate(a, 50, tau=-0.4)
    other = simulate(b, 50, tau=1.0)
    a.fmu.setFMUstate(state)
    a.time = t
    np.testing.assert_array_equal(simulate(a, 50, tau=-0.4), first)
    c = pendulum(q0=-1.0)
    np.testing.assert_array_equal(simulate(c, 50, tau=1.0), other)
    a.fmu.freeFMUstate(state)
    for p in (a, b, c):
        p.free()
