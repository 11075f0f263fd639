"""Plant and loop models of the Motor8526Drive, as python-control discrete-time systems.

The one model of the drive that the design script, the notebook and the tests share. Every block
is the exact sampled-data counterpart of what the FMU and its load do in a co-simulation:

- the electrical plant L di/dt + R i = u - Ke*N*dq, discretized exactly (zero-order hold on u and
  on the encoder rate dq) at the current-loop period, with the exact integral of i over the tick;
- each loop's controller at its own period followed by a one-sample delay z^-1 (the FMU applies a
  loop's new output at the loop's next tick);
- an inner loop seen from the outer loop's period by *lifting*: the inner loop runs M = T_outer /
  T_inner ticks with the outer command held, and the outer loop samples at its own ticks;
- the joint mechanics J ddq = tau - b dq (the inertia load: Pendulum with g = 0) at the
  communication step h, driven by the drive's mean torque over the step, held (zero-order hold);
- the encoder rate held over the step for the back-EMF and its feedforward.

Co-simulation ordering assumed (the one fmu_rig uses): at each communication point the drive
steps first with the load's q, dq, then the load steps with the drive's new mean torque. For the
velocity and position loops the communication step is h = T_velocity.

Signal convention for measured responses: an input u[n] holds over [t_n, t_n + h); an output y[n]
is the FMU output at t_n, read before the step. The models below are strictly proper in that
sense, so measured and predicted sequences line up sample by sample.
"""

from __future__ import annotations

import tomllib
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import control as ct
import numpy as np
from scipy.linalg import expm

from models_src.tools.fmugen import spec  # the one reader of the parameter files and the variable tables

ROOT = Path(__file__).resolve().parents[2]
PARAMS = ROOT / "models_src" / "params"


# ------------------------------------------------------------------------------------ parameters
def _fields_from_toml(cls, path: Path):
    """A dataclass of floats filled from the same-named keys of a parameter file."""
    with open(path, "rb") as f:
        values = tomllib.load(f)
    return cls(**{k.name: float(values[k.name]) for k in fields(cls)})


@dataclass(frozen=True)
class Motor:
    """The motor set of models_src/params/motor.toml (SI units)."""

    R: float
    L: float
    Kt: float
    Ke: float
    Jm: float
    Bm: float
    N: float
    eta: float
    V_bus: float
    i_max: float

    @classmethod
    def from_toml(cls, path: Path = PARAMS / "motor.toml") -> Motor:
        return _fields_from_toml(cls, path)

    @property
    def k_tau(self) -> float:
        """Joint torque per ampere N*eta*Kt [N.m/A]."""
        return self.N * self.eta * self.Kt

    @property
    def Jr(self) -> float:
        """Rotor inertia reflected to the joint N^2*Jm [kg.m2]."""
        return self.N**2 * self.Jm


@dataclass(frozen=True)
class Gains:
    """Loop gains, named as the FMU parameters (units there)."""

    Kp_i: float
    Ki_i: float
    Kp_v: float
    Ki_v: float
    Kp_q: float

    @classmethod
    def from_toml(cls, path: Path = PARAMS / "drive_gains.toml") -> Gains:
        return _fields_from_toml(cls, path)

    def as_dict(self) -> dict[str, float]:
        return asdict(self)


@dataclass(frozen=True)
class Periods:
    """Loop periods [s]; defaults are the FMU's (read from its variables.toml)."""

    T_current: float
    T_velocity: float
    T_position: float

    @classmethod
    def default(cls) -> Periods:
        starts = fmu_defaults("Motor8526Drive")
        return cls(starts["T_current"], starts["T_velocity"], starts["T_position"])

    def ticks(self, period: float, base: float | None = None) -> int:
        """Whole number of `base` periods (default T_current) in `period`."""
        base = self.T_current if base is None else base
        n = round(period / base)
        if n < 1 or abs(period / base - n) > 1e-9 * n:
            raise ValueError(f"{period} s is not a whole multiple of {base} s")
        return n


@dataclass(frozen=True)
class Load:
    """Joint-side load of one drive: total inertia J (with the reflected rotor) and viscous b."""

    J: float
    b: float

    @classmethod
    def pendulum_default(cls) -> Load:
        """The Pendulum FMU's defaults: J = Jr + mass*length^2, b."""
        s = fmu_defaults("Pendulum")
        return cls(J=s["Jr"] + s["mass"] * s["length"] ** 2, b=s["b"])


def fmu_defaults(model: str) -> dict[str, float]:
    """Start values of a model's scalar variables, exactly as its FMU gets them."""
    return spec.model_defaults(ROOT / "models_src" / model)


# --------------------------------------------------------------------------- sampled-data blocks
def delay(dt: float, name: str, inp: str, out: str) -> ct.StateSpace:
    """One-sample computation delay z^-1."""
    return ct.ss([[0.0]], [[1.0]], [[1.0]], [[0.0]], dt, inputs=[inp], outputs=[out], name=name)


def gain(k: float, dt: float, name: str, inp: str, out: str) -> ct.StateSpace:
    """Static gain (a discrete system so interconnect keeps the sampling period)."""
    return ct.ss(
        np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), [[k]], dt, inputs=[inp], outputs=[out], name=name
    )


def pi_controller(kp: float, ki: float, dt: float, name: str, inp: str, out: str) -> ct.StateSpace:
    """Discrete PI as the FMU runs it: integral += ki*dt*e; output = kp*e + integral, i.e.
    C(z) = kp + ki*dt*z/(z - 1) (backward-Euler integrator)."""
    return ct.ss(ct.tf([kp + ki * dt, -kp], [1.0, -1.0], dt), inputs=[inp], outputs=[out], name=name)


def electrical(motor: Motor, T: float) -> ct.StateSpace:
    """Exact ZOH discretization of L di/dt = u - R i - Ke*N*dq over one current tick.

    Inputs u [V], dq [rad/s] (joint rate, held); state i; outputs i [A] at the tick start and
    Q [A.s], the exact integral of i over the tick (from the augmented state dQ/dt = i)."""
    a = np.array([[-motor.R / motor.L, 0.0], [1.0, 0.0]])
    b = np.array([[1.0 / motor.L, -motor.Ke * motor.N / motor.L], [0.0, 0.0]])
    phi = expm(np.block([[a, b], [np.zeros((2, 4))]]) * T)
    ad, bd = phi[:2, :2], phi[:2, 2:]
    return ct.ss(
        ad[:1, :1],
        bd[:1, :],
        [[1.0], [ad[1, 0]]],
        [[0.0, 0.0], bd[1, :]],
        T,
        inputs=["u", "dq"],
        outputs=["i", "Q"],
        states=["i"],
        name="electrical",
    )


def mechanics(load: Load, h: float) -> ct.StateSpace:
    """Joint J ddq = tau - b dq with tau held over the communication step h (exact ZOH)."""
    sysc = ct.ss([[0.0, 1.0], [0.0, -load.b / load.J]], [[0.0], [1.0 / load.J]], np.eye(2), np.zeros((2, 1)))
    sysd = ct.c2d(sysc, h, method="zoh")
    return ct.ss(
        sysd.A, sysd.B, sysd.C, sysd.D, h, inputs=["tau"], outputs=["q", "dq"], states=["q", "dq"], name="load"
    )


def lift(sys: ct.StateSpace, m: int, mean: tuple[str, ...] = (), name: str | None = None) -> ct.StateSpace:
    """`sys` run for m of its samples with its inputs held, seen at m times its period.

    Outputs named in `mean` become their average over the m fast samples (with feedthrough from
    the held inputs); the others are sampled at the slow instants (they must be state outputs)."""
    A, B, C, D = (np.asarray(x) for x in (sys.A, sys.B, sys.C, sys.D))
    n = A.shape[0]
    powers = [np.linalg.matrix_power(A, k) for k in range(m + 1)]
    gamma = [sum((powers[j] for j in range(k)), np.zeros((n, n))) @ B for k in range(m + 1)]
    Cl, Dl = C.copy(), D.copy()
    for row, out in enumerate(sys.output_labels):
        if out in mean:
            Cl[row] = sum(C[row] @ powers[k] for k in range(m)) / m
            Dl[row] = sum(C[row] @ gamma[k] + D[row] for k in range(m)) / m
        elif np.any(D[row]):
            raise ValueError(f"lift: output {out} has feedthrough; sample only state outputs")
    return ct.ss(
        powers[m],
        gamma[m],
        Cl,
        Dl,
        sys.dt * m,
        inputs=sys.input_labels,
        outputs=sys.output_labels,
        states=sys.state_labels,
        name=name or f"{sys.name}_lifted",
    )


def _connect(systems, connections, inputs, outputs, name):
    return ct.interconnect(
        systems,
        connections=connections,
        inplist=[s for s, _ in inputs],
        inputs=[n for _, n in inputs],
        outlist=[s for s, _ in outputs],
        outputs=[n for _, n in outputs],
        name=name,
    )


# ------------------------------------------------------------------------------------- the loops
def current_plant(motor: Motor, periods: Periods) -> ct.StateSpace:
    """Design plant of the current loop: computed voltage to current with the rotor blocked,
    z^-1 * ZOH{1/(L s + R)} at T_current."""
    T = periods.T_current
    return ct.interconnect(
        [delay(T, "dly_i", "u_cmd", "u"), electrical(motor, T)],
        connections=[["electrical.u", "dly_i.u"]],
        inplist=["dly_i.u_cmd"],
        inputs=["u_cmd"],
        outlist=["electrical.i"],
        outputs=["i"],
        name="current_plant",
        check_unused=False,
    )


def current_loop(motor: Motor, gains: Gains, periods: Periods) -> ct.StateSpace:
    """Closed current loop at T_current as the FMU runs it (no limit active):
    e = i_ref - i; u_cmd = PI(e) + Ke*N*dq (back-EMF feedforward); u = z^-1 u_cmd.

    Inputs i_ref [A], dq [rad/s] (encoder rate, held); outputs i [A] (at the tick start),
    Q [A.s] (integral of i over the tick), u [V] (voltage applied during the tick)."""
    T = periods.T_current
    ff = gain(motor.Ke * motor.N, T, "emf_ff", "dq", "u_ff")
    return ct.interconnect(
        [
            pi_controller(gains.Kp_i, gains.Ki_i, T, "pi_i", "e", "v"),
            delay(T, "dly_i", "u_cmd", "u"),
            electrical(motor, T),
            ff,
        ],
        connections=[
            ["pi_i.e", "-electrical.i"],
            ["dly_i.u_cmd", "pi_i.v", "emf_ff.u_ff"],
            ["electrical.u", "dly_i.u"],
        ],
        inplist=[["pi_i.e"], ["electrical.dq", "emf_ff.dq"]],
        inputs=["i_ref", "dq"],
        outlist=["electrical.i", "electrical.Q", "dly_i.u"],
        outputs=["i", "Q", "u"],
        name="current_loop",
    )


def feedforward_model(motor: Motor, periods: Periods) -> ct.StateSpace:
    """The drive's voltage feedforward at T_current: the model current i_m that the feedforward
    voltages v produce in the exact electrical step (i_m+ = a i_m + b v), and the voltage computed at
    a tick, applied from the next, that brings i_m to the target i_t two ticks ahead:
    v+ = (i_t - a (a i_m + b v)) / b. Input i_t [A] (the feedforward current carried to two ticks
    ahead); outputs i_m [A] (the PI's reference) and v [V] (applied now), states i_m, v."""
    T = periods.T_current
    step = electrical(motor, T)
    a, b = float(step.A[0, 0]), float(step.B[0, 0])
    return ct.ss(
        [[a, b], [-a * a / b, -a]],
        [[0.0], [1.0 / b]],
        np.eye(2),
        np.zeros((2, 1)),
        T,
        inputs=["i_t"],
        outputs=["i_m", "v"],
        states=["i_m", "v"],
        name="feedforward",
    )


def current_loop_with_feedforward(motor: Motor, gains: Gains, periods: Periods) -> ct.StateSpace:
    """The closed current loop with the voltage feedforward (torque mode): the PI follows the model
    current i_m, u = z^-1 (PI(i_m - i) + Ke*N*dq) + v. Inputs i_t [A] (target two ticks ahead),
    dq [rad/s]; outputs i, Q, u as current_loop."""
    T = periods.T_current
    ff = gain(motor.Ke * motor.N, T, "emf_ff", "dq", "u_ff")
    return ct.interconnect(
        [
            feedforward_model(motor, periods),
            pi_controller(gains.Kp_i, gains.Ki_i, T, "pi_i", "e", "v"),
            delay(T, "dly_i", "u_cmd", "u"),
            electrical(motor, T),
            ff,
        ],
        connections=[
            ["pi_i.e", "feedforward.i_m", "-electrical.i"],
            ["dly_i.u_cmd", "pi_i.v", "emf_ff.u_ff"],
            ["electrical.u", "dly_i.u", "feedforward.v"],
        ],
        inplist=[["feedforward.i_t"], ["electrical.dq", "emf_ff.dq"]],
        inputs=["i_t", "dq"],
        outlist=["electrical.i", "electrical.Q", ["dly_i.u", "feedforward.v"]],
        outputs=["i", "Q", "u"],
        name="current_loop",
        check_unused=False,
    )


def _mean_current_gain(motor: Motor, periods: Periods) -> float:
    """Joint torque per unit of the lifted Q output (mean tick integral): N*eta*Kt / T_current."""
    return motor.k_tau / periods.T_current


def torque_mode(
    motor: Motor, gains: Gains, periods: Periods, load: Load, h: float, voltage_feedforward: bool = False
) -> ct.StateSpace:
    """Drive in mode 0 (torque) with the inertia load at communication step h (a multiple of
    T_current): input tau_ff [N.m] (i_ref = tau_ff/(N*eta*Kt); with the voltage feedforward, the
    target of the feedforward model, tau_ff held); outputs i [A], q [rad], dq [rad/s]."""
    loop = current_loop_with_feedforward if voltage_feedforward else current_loop
    inner = lift(
        _relabel(loop(motor, gains, periods), ["i_ref", "dq"], ["i", "Q", "u"], "current_loop"),
        periods.ticks(h),
        mean=("Q",),
        name="current_loop",
    )
    return ct.interconnect(
        [inner, mechanics(load, h), gain(1.0 / motor.k_tau, h, "i_ff", "tau_ff", "i_ff")],
        connections=[
            ["current_loop.dq", "load.dq"],
            ["current_loop.i_ref", "i_ff.i_ff"],
            ["load.tau", ("current_loop", "Q", _mean_current_gain(motor, periods))],
        ],
        inplist=["i_ff.tau_ff"],
        inputs=["tau_ff"],
        outlist=["current_loop.i", "load.q", "load.dq"],
        outputs=["i", "q", "dq"],
        name="torque_mode",
        check_unused=False,
    )


def velocity_plant(motor: Motor, gains: Gains, periods: Periods, load: Load) -> ct.StateSpace:
    """Velocity-loop plant at T_velocity (= the communication step): the applied velocity-loop
    output i_v [A] and tau_ff [N.m] (i_ref = i_v + tau_ff/(N*eta*Kt)) through the lifted closed
    current loop, the mean torque and the load; outputs dq [rad/s], q [rad], i [A]."""
    h = periods.T_velocity
    inner = lift(current_loop(motor, gains, periods), periods.ticks(h), mean=("Q",), name="current_loop")
    return ct.interconnect(
        [inner, mechanics(load, h), gain(1.0 / motor.k_tau, h, "i_ff", "tau_ff", "i_ff")],
        connections=[
            ["current_loop.dq", "load.dq"],
            ["current_loop.i_ref", "i_ff.i_ff"],
            ["load.tau", ("current_loop", "Q", _mean_current_gain(motor, periods))],
        ],
        inplist=["current_loop.i_ref", "i_ff.tau_ff"],
        inputs=["i_v", "tau_ff"],
        outlist=["load.dq", "load.q", "current_loop.i"],
        outputs=["dq", "q", "i"],
        name="velocity_plant",
        check_unused=False,
    )


def velocity_loop(motor: Motor, gains: Gains, periods: Periods, load: Load) -> ct.StateSpace:
    """Closed velocity loop at T_velocity (mode 1): inputs dq_cmd [rad/s], tau_ff [N.m];
    outputs dq, q, i. e = dq_cmd - dq; i_v = z^-1 PI(e)."""
    T = periods.T_velocity
    return ct.interconnect(
        [
            pi_controller(gains.Kp_v, gains.Ki_v, T, "pi_v", "e", "i_cmd"),
            delay(T, "dly_v", "i_cmd", "i_v"),
            velocity_plant(motor, gains, periods, load),
        ],
        connections=[
            ["pi_v.e", "-velocity_plant.dq"],
            ["dly_v.i_cmd", "pi_v.i_cmd"],
            ["velocity_plant.i_v", "dly_v.i_v"],
        ],
        inplist=["pi_v.e", "velocity_plant.tau_ff"],
        inputs=["dq_cmd", "tau_ff"],
        outlist=["velocity_plant.dq", "velocity_plant.q", "velocity_plant.i"],
        outputs=["dq", "q", "i"],
        name="velocity_loop",
    )


def position_plant(motor: Motor, gains: Gains, periods: Periods, load: Load) -> ct.StateSpace:
    """Position-loop plant at T_position: the closed velocity loop lifted (its command held over
    T_position / T_velocity steps); inputs v_q [rad/s] (applied position-loop output), tau_ff;
    outputs q, dq, i."""
    m = periods.ticks(periods.T_position, periods.T_velocity)
    inner = lift(velocity_loop(motor, gains, periods, load), m)
    return _relabel(inner, ["v_q", "tau_ff"], ["dq", "q", "i"], "position_plant")


def _relabel(sys: ct.StateSpace, inputs, outputs, name) -> ct.StateSpace:
    return ct.ss(sys.A, sys.B, sys.C, sys.D, sys.dt, inputs=inputs, outputs=outputs, name=name)


def position_loop(motor: Motor, gains: Gains, periods: Periods, load: Load) -> ct.StateSpace:
    """Closed position loop at T_position (mode 2, dq_ref = 0): inputs q_ref [rad], tau_ff;
    outputs q, dq, i. v_q = z^-1 Kp_q (q_ref - q)."""
    T = periods.T_position
    kp = gain(gains.Kp_q, T, "p_q", "e", "v_cmd")
    return ct.interconnect(
        [kp, delay(T, "dly_q", "v_cmd", "v_q"), position_plant(motor, gains, periods, load)],
        connections=[["p_q.e", "-position_plant.q"], ["dly_q.v_cmd", "p_q.v_cmd"], ["position_plant.v_q", "dly_q.v_q"]],
        inplist=["p_q.e", "position_plant.tau_ff"],
        inputs=["q_ref", "tau_ff"],
        outlist=["position_plant.q", "position_plant.dq", "position_plant.i"],
        outputs=["q", "dq", "i"],
        name="position_loop",
    )
