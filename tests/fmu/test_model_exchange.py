"""Model Exchange (FMI 2.0) of the continuous plants, MRobotArm and Pendulum: the importer's solver
integrates the states q, dq from the derivatives the FMU computes with the same C dynamics its
Co-Simulation RK4 steps use.

References: the same FMU in Co-Simulation, Pinocchio (an independent rigid-body library, see
tests/helpers/pinocchio_arm.py) integrated by scipy's DOP853, and for the pendulum its one-line equation.

Tolerances. fmpy's CVODE is BDF with absolute tolerance = nominal (1.0) * rtol. Its global error
on the arm over 2 s, measured against Pinocchio: 3.7e-8 rad at rtol 1e-12, 8.6e-9 at 1e-13,
6.2e-10 at 1e-14; so the 1e-8 rad bound needs rtol 1e-14, and holds with a margin of ~16 there.
"""

from __future__ import annotations

import ctypes

import numpy as np
import pytest
from fmpy import extract, read_model_description, simulate_fmu
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Model, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE
from fmpy.validation import validate_fmu
from scipy.integrate import solve_ivp

from analysis.mrobot_lib import MRobotLib, default_parameters
from helpers import fmu_path
from helpers.fmu_harness import Slave
from helpers.pinocchio_arm import PinocchioArm

PLANTS = ["MRobotArm", "Pendulum"]
RTOL = 1e-14
JOINT_BOUND = 1e-8  # rad, over 2 s
ARM_Q = ["q[1]", "q[2]", "q[3]"]
REALS = ctypes.POINTER(ctypes.c_double)
RNG = np.random.default_rng(20261215)
ERROR, LAST_SUCCESSFUL_TIME = 3, 2  # fmi2Error, fmi2LastSuccessfulTime


def me(name: str, **kwargs):
    return simulate_fmu(fmu_path(name), fmi_type="ModelExchange", solver="CVode", relative_tolerance=RTOL, **kwargs)


def cs(name: str, **kwargs):
    return simulate_fmu(fmu_path(name), fmi_type="CoSimulation", **kwargs)


def columns(result, names) -> np.ndarray:
    return np.column_stack([result[n] for n in names])


def vector(values) -> tuple[np.ndarray, REALS]:
    array = np.ascontiguousarray(values, dtype=float)
    return array, array.ctypes.data_as(REALS)


class Model(Slave):
    """A Model Exchange instance in continuous-time mode, with the state vector as numpy arrays."""

    def __init__(self, name: str, **start):
        super().__init__(fmu_path(name), model_exchange=True)
        self.nx = self.md.numberOfContinuousStates
        self.fmu.setupExperiment(startTime=0.0)
        self.fmu.enterInitializationMode()
        self.set(**start)
        self.fmu.exitInitializationMode()
        assert self.fmu.newDiscreteStates()[0] is False  # no discrete states: one event iteration
        self.fmu.enterContinuousTimeMode()

    def states(self) -> np.ndarray:
        x, pointer = vector(np.zeros(self.nx))
        self.fmu.getContinuousStates(pointer, self.nx)
        return x

    def set_states(self, x) -> None:
        x, pointer = vector(x)
        self.fmu.setContinuousStates(pointer, len(x))

    def derivatives(self) -> np.ndarray:
        dx, pointer = vector(np.zeros(self.nx))
        self.fmu.getDerivatives(pointer, self.nx)
        return dx


# --------------------------------------------------------------------------------- description
@pytest.mark.parametrize("name", PLANTS)
def test_one_fmu_carries_both_interfaces_and_validates(name):
    md = read_model_description(fmu_path(name))
    assert md.modelExchange.modelIdentifier == md.coSimulation.modelIdentifier == name
    assert md.numberOfEventIndicators == 0
    assert not md.modelExchange.needsCompletedIntegratorStep
    states = [u.variable.derivative.name for u in md.derivatives]
    expected = ARM_Q + ["dq[1]", "dq[2]", "dq[3]"] if name == "MRobotArm" else ["q", "dq"]
    assert states == expected, "the state vector is q, then dq"
    assert [u.variable.name for u in md.derivatives] == [f"der({s})" for s in expected]
    assert validate_fmu(str(fmu_path(name))) == []


# --------------------------------------------------------------------------------- trajectories
ARM_START = {"q0": [0.1, 0.5, -0.4], "dq0": [0.2, -0.1, 0.3], "tau": [0.4, 1.5, -0.2]}


def arm_start_values() -> dict:
    return {f"{name}[{k + 1}]": value for name, values in ARM_START.items() for k, value in enumerate(values)}


def test_arm_under_torque_in_cvode_matches_co_simulation_and_pinocchio():
    """2 s under constant joint torques: ME integrated by CVODE (rtol 1e-14), the CS FMU (RK4 with
    h_int = 1e-4 s), and solve_ivp (DOP853, rtol 1e-14) on Pinocchio's forward dynamics."""
    start = arm_start_values()
    in_me = me("MRobotArm", stop_time=2.0, output_interval=0.01, start_values=start, output=ARM_Q)
    in_cs = cs("MRobotArm", stop_time=2.0, output_interval=0.01, start_values=start, output=ARM_Q)
    pin = PinocchioArm(default_parameters())
    tau = np.array(ARM_START["tau"])
    with pytest.warns(UserWarning, match="rtol"):  # scipy raises rtol to 2.2e-14, its floor
        sol = solve_ivp(
            lambda t, x: np.concatenate([x[3:], pin.forward_dynamics(x[:3], x[3:], tau)]),
            (0.0, 2.0),
            np.array(ARM_START["q0"] + ARM_START["dq0"]),
            method="DOP853",
            rtol=1e-14,
            atol=1e-14,
            t_eval=in_me["time"],
        )
    q_me, q_cs, q_pin = columns(in_me, ARM_Q), columns(in_cs, ARM_Q), sol.y[:3].T
    vs_pin, vs_cs = np.max(np.abs(q_me - q_pin)), np.max(np.abs(q_me - q_cs))
    print(
        f"arm, 2 s: |q_ME - q_Pinocchio| = {vs_pin:.3g} rad, |q_ME - q_CS| = {vs_cs:.3g} rad, "
        f"|q_CS - q_Pinocchio| = {np.max(np.abs(q_cs - q_pin)):.3g} rad"
    )
    assert np.array_equal(in_me["time"], in_cs["time"])
    assert vs_pin < JOINT_BOUND and vs_cs < JOINT_BOUND
    assert np.max(np.abs(q_pin[-1] - q_pin[0])) > 0.1, "the torque must move the arm"


def test_pendulum_in_cvode_matches_co_simulation_and_its_equation():
    md = read_model_description(fmu_path("Pendulum"))
    p = {v.name: float(v.start) for v in md.modelVariables if v.causality == "parameter"}
    start = {"q0": 2.0, "dq0": -1.0, "tau": 0.3}
    J, mgl = p["Jr"] + p["mass"] * p["length"] ** 2, p["mass"] * p["g"] * p["length"]
    in_me = me("Pendulum", stop_time=2.0, output_interval=0.01, start_values=start, output=["q"])
    in_cs = cs("Pendulum", stop_time=2.0, output_interval=0.01, start_values=start, output=["q"])
    with pytest.warns(UserWarning, match="rtol"):
        sol = solve_ivp(
            lambda t, x: [x[1], (start["tau"] - p["b"] * x[1] - mgl * np.sin(x[0])) / J],
            (0.0, 2.0),
            [start["q0"], start["dq0"]],
            method="DOP853",
            rtol=1e-14,
            atol=1e-14,
            t_eval=in_me["time"],
        )
    vs_ode, vs_cs = np.max(np.abs(in_me["q"] - sol.y[0])), np.max(np.abs(in_me["q"] - in_cs["q"]))
    print(f"pendulum, 2 s: |q_ME - q_ODE| = {vs_ode:.3g} rad, |q_ME - q_CS| = {vs_cs:.3g} rad")
    assert vs_ode < JOINT_BOUND and vs_cs < JOINT_BOUND
    assert np.ptp(sol.y[0]) > 1.0, "the pendulum must swing"


FREE_FALL = {"q0[1]": 0.3, "q0[2]": 1.0, "q0[3]": -0.8, "dq0[1]": 1.0, "b[1]": 0.0, "b[2]": 0.0, "b[3]": 0.0}
ENERGY_DRIFT_BOUND = 1e-10  # relative, over 10 s at rtol 1e-14; measured 5.8e-12


def test_zero_torque_frictionless_arm_keeps_its_energy_in_cvode():
    """The drift of E_total is the importer's integration error alone: the FMU's derivatives are
    those of a conservative system (checked against Pinocchio below)."""
    result = me("MRobotArm", stop_time=10.0, output_interval=1e-3, start_values=FREE_FALL, output=["E_total", "E_kin"])
    E = result["E_total"]
    drift = np.max(np.abs(E - E[0])) / abs(E[0])
    print(f"zero-torque arm, 10 s in CVODE (rtol {RTOL:g}): relative energy drift {drift:.3g} (E = {E[0]:.6g} J)")
    assert drift < ENERGY_DRIFT_BOUND
    assert np.ptp(result["E_kin"]) > 0.1 * abs(E[0]), "the arm must actually swing (energy exchanged)"


# --------------------------------------------------------------------------------- derivatives
def test_derivatives_are_pinocchio_forward_dynamics_on_random_states():
    """Random states and torques set through fmi2SetContinuousStates and fmi2SetReal in continuous-
    time mode; fmi2GetDerivatives returns (dq, ddq) with ddq Pinocchio's ABA to 1e-12 rad/s^2
    (measured 1.1e-13 at |ddq| up to ~150 rad/s^2), and bit for bit the C library's forward dynamics."""
    pin, lib = PinocchioArm(default_parameters()), MRobotLib()
    model = Model("MRobotArm")
    worst = 0.0
    try:
        for _ in range(200):
            q, dq, tau = RNG.uniform(-np.pi, np.pi, 3), RNG.uniform(-4, 4, 3), RNG.uniform(-5, 5, 3)
            model.set(**{f"tau_{k + 1}": tau[k] for k in range(3)})
            model.set_states(np.concatenate([q, dq]))
            dx = model.derivatives()
            assert np.array_equal(model.states(), np.concatenate([q, dq]))
            assert np.array_equal(dx[:3], dq)
            assert np.array_equal(dx[3:], lib.forward_dynamics(q, dq, tau))
            assert model.get("ddq[1]", "ddq[2]", "ddq[3]") == list(dx[3:]), "the output ddq is der(dq)"
            worst = max(worst, np.max(np.abs(dx[3:] - pin.forward_dynamics(q, dq, tau))))
    finally:
        model.close()
    print(f"max |der(dq) - Pinocchio ABA| over 200 random states: {worst:.3g} rad/s^2")
    assert worst < 1e-12


def test_pendulum_derivatives_follow_states_time_and_torque():
    model = Model("Pendulum")
    p = {v.name: float(v.start) for v in model.md.modelVariables if v.causality == "parameter"}
    J, mgl = p["Jr"] + p["mass"] * p["length"] ** 2, p["mass"] * p["g"] * p["length"]
    try:
        for q, dq, tau in RNG.uniform(-4, 4, (50, 3)):
            model.fmu.setTime(float(abs(q)))
            model.set(tau=tau)
            model.set_states([q, dq])
            assert model.derivatives()[0] == dq
            assert model.derivatives()[1] == pytest.approx((tau - p["b"] * dq - mgl * np.sin(q)) / J, rel=1e-14)
    finally:
        model.close()


# ------------------------------------------------------------------------------ calls and misuse
def test_start_values_reach_the_state_vector_in_initialization_mode():
    s = Slave(fmu_path("MRobotArm"), model_exchange=True)
    try:
        s.fmu.setupExperiment(startTime=0.0)
        s.fmu.enterInitializationMode()
        s.set(q0_2=0.9, dq0_3=-0.25)
        x, pointer = vector(np.zeros(6))
        s.fmu.getContinuousStates(pointer, 6)
        assert x[1] == 0.9 and x[5] == -0.25
    finally:
        s.close()


@pytest.mark.parametrize(
    "bad, message",
    [
        ("nan", "state 4 (whose derivative is der(dq[2])) = nan is not finite"),
        ("length", "fmi2SetContinuousStates: 5 values where the FMU has 6"),
    ],
)
def test_a_bad_state_vector_is_refused_and_changes_nothing(bad, message):
    model = Model("MRobotArm")
    try:
        before, derivatives = model.states(), model.derivatives()
        x = before.copy()
        if bad == "nan":
            x[4] = np.nan
        else:
            x = x[:5]
        with pytest.raises(FMICallException):
            model.set_states(x)
        assert any(message in line for line in model.errors()), model.log
        assert np.array_equal(model.states(), before) and np.array_equal(model.derivatives(), derivatives)
    finally:
        model.close()


def test_the_functions_of_one_interface_refuse_an_instance_of_the_other():
    """The state-vector getters share states (initializationMode, terminated) with Co-Simulation, the
    status inquiries share terminated with Model Exchange: each also checks the interface."""
    slave = Slave(fmu_path("MRobotArm"))
    model = Model("MRobotArm")
    try:
        slave.fmu.setupExperiment(startTime=0.0)
        slave.fmu.enterInitializationMode()
        x, pointer = vector(np.zeros(6))
        get_states = slave.fmu.dll.fmi2GetContinuousStates
        get_states.argtypes, get_states.restype = [ctypes.c_void_p, REALS, ctypes.c_size_t], ctypes.c_int
        assert get_states(slave.fmu.component, pointer, 6) == ERROR
        assert (
            "fmi2GetContinuousStates is a Model Exchange function; this instance was instantiated for "
            "Co-Simulation" in slave.errors()
        )
        model.fmu.terminate()
        real_status = model.fmu.dll.fmi2GetRealStatus
        real_status.argtypes, real_status.restype = [ctypes.c_void_p, ctypes.c_int, REALS], ctypes.c_int
        value = ctypes.c_double()
        assert real_status(model.fmu.component, LAST_SUCCESSFUL_TIME, ctypes.pointer(value)) == ERROR
        assert any("fmi2GetRealStatus is a Co-Simulation function" in line for line in model.errors())
    finally:
        slave.fmu.freeInstance()
        model.fmu.freeInstance()


def test_an_fmu_state_moves_only_between_instances_of_one_interface():
    model, slave = Model("MRobotArm"), Slave(fmu_path("MRobotArm"))
    try:
        slave.initialize()
        state = model.fmu.getFMUState()
        before = model.states()
        model.set_states(before + 0.1)
        model.fmu.setFMUState(state)
        assert np.array_equal(model.states(), before), "the ME state comes back with the FMU state"
        with pytest.raises(FMICallException):
            slave.fmu.setFMUState(state)
        assert any("is one of an instance of the other interface" in line for line in slave.errors())
        model.fmu.freeFMUState(state)
    finally:
        model.close()
        slave.close()


def test_a_co_simulation_only_fmu_refuses_model_exchange():
    md = read_model_description(fmu_path("Motor8526Drive"))
    assert md.modelExchange is None
    fmu = FMU2Model(
        guid=md.guid,
        unzipDirectory=extract(fmu_path("Motor8526Drive")),
        modelIdentifier=md.coSimulation.modelIdentifier,
        instanceName="me",
    )
    log = []
    callbacks = fmi2CallbackFunctions()
    callbacks.logger = fmi2CallbackLoggerTYPE(lambda env, name, status, cat, msg: log.append(msg.decode()))
    with pytest.raises(Exception, match="Failed to instantiate"):
        fmu.instantiate(callbacks=callbacks)
    assert any("supports Co-Simulation only" in line for line in log), log
