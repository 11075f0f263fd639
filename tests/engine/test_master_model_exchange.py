"""Model Exchange instances in the master (cosim/fmi/model_exchange.py): the arm and the pendulum,
FMI 2.0 and 3.0, integrated by the master's CVODE between communication points, against their
Co-Simulation runs in the same systems and against independent references (Pinocchio for the arm,
the pendulum's one-line equation), both integrated by scipy's DOP853.

Tolerances (measured on this machine, printed by each test):
- driven by a TestSignal torque for 1 s (inputs held over each 10 ms step of the source, the plant
  stepped every 1 ms): ME (CVODE Adams, rtol 1e-12) within 3e-9 rad of the reference and of CS
  (measured 7.1e-10 for the arm, 4.8e-10 for the pendulum: the solver's error, restarted at each of
  the 100 torque changes; CS, RK4 on fine substeps, is within 6e-12 of the reference; BDF at the
  same rtol measured 2.4e-9);
- the pendulum system (cosim/mrobot/systems/pendulum.toml, drive and reference in Co-Simulation, the
  pendulum in Model Exchange, rtol 1e-10, closed loop, 4 s): ME to CS 2e-7 rad (measured 1.7e-8).
The event handling: TestBouncingBall (a state event at each bounce, a time event at its kick) run
as a Model Exchange instance, its bounces within the solver's tolerance of the analytic times
(tests/helpers/bouncing_ball.py), the kick at t_kick exactly, bitwise the same on both engines.
Step events (completedIntegratorStep asking for event mode): TestBouncingBall's below h_mark, each at
the first communication point after the analytic crossing, on both engines.
"""

from __future__ import annotations

import math
import re

import numpy as np
import pytest
from fmpy import read_model_description
from scipy.integrate import solve_ivp

from analysis.benchmarks.plan import run_floor
from analysis.mrobot_lib import default_parameters
from cosim.api import master_for
from cosim.engine.master import CosimError
from cosim.model.system import SYSTEMS_DIR, SystemFileError, load_system
from helpers import fmu_path
from helpers.bouncing_ball import analytic, analytic_state
from helpers.pinocchio_arm import PinocchioArm
from helpers.resume import interrupted, same_tables
from helpers.systems import connection, with_fmi3_fmus, write_system

FMI = ["fmi2", "fmi3"]
SOURCE_STEP, PLANT_STEP, STOP = 0.01, 1e-3, 1.0  # s
RTOL = 1e-12
SOLVER = "cvode-adams"
BOUND = 3e-9  # rad, ME against the independent reference and against the Co-Simulation FMU
ARM_TAU = [0.4, 1.5, -0.2]  # N m: tau[2] is the signal's offset, the other joints' torques constant
ARM_START = {"q0": [0.1, 0.5, -0.4], "dq0": [0.2, -0.1, 0.3]}
PENDULUM_START = {"q0": 2.0, "dq0": -1.0}


def _fmu(name: str, fmi: str):
    return fmu_path(name if fmi == "fmi2" else f"fmi3/{name}")


def _toml(value) -> str:
    if isinstance(value, list):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    if isinstance(value, bool):
        return str(value).lower()
    return f'"{value}"' if isinstance(value, str) else repr(value)


def _fields(fields: dict) -> str:
    return "".join(f"{k} = {_toml(v)}\n" for k, v in fields.items())


def _instance(name: str, fmu, step: float, parameters: dict, **fields) -> str:
    params = ", ".join(f"{k} = {_toml(v)}" for k, v in parameters.items())
    head = f'\n[[instance]]\nname = "{name}"\nfmu = "{fmu}"\nstep = {step!r}\n'
    return f"{head}{_fields(fields)}parameters = {{ {params} }}\n"


def driven_plant(tmp_path, plant: str, fmi: str, interface: str):
    """A TestSignal sine (1 Hz, amplitude 1 N m) as the plant's torque (the arm's second joint),
    Jacobi, so the plant holds the source's value at t over each of the source's steps."""
    arm = plant == "MRobotArm"
    fields = (
        {"interface": "ModelExchange", "solver": SOLVER, "relative_tolerance": RTOL}
        if interface == "ModelExchange"
        else {}
    )
    start = {**ARM_START, '"tau[1]"': ARM_TAU[0], '"tau[3]"': ARM_TAU[2]} if arm else dict(PENDULUM_START)
    body = (
        _instance("ref", _fmu("TestSignal", fmi), SOURCE_STEP, {"kind": 2, "amplitude": 1.0, "offset": ARM_TAU[1]})
        + _instance("plant", _fmu(plant, fmi), PLANT_STEP, start, **fields)
        + connection("ref.y", "plant.tau[2]" if arm else "plant.tau", units="ignore")  # rad into N.m
    )
    q = ["plant.q[1]", "plant.q[2]", "plant.q[3]"] if arm else ["plant.q"]
    path = write_system(
        tmp_path,
        body,
        stop_time=STOP,
        base_tick=PLANT_STEP,
        record=["ref.y", *q],
        interval=SOURCE_STEP,
        algorithm="jacobi",
        name=f"{plant}_{fmi}_{interface}",
    )
    return load_system(path), q


def pendulum_equation():
    md = read_model_description(fmu_path("Pendulum"))
    p = {v.name: float(v.start) for v in md.modelVariables if v.causality == "parameter"}
    inertia, mgl = p["Jr"] + p["mass"] * p["length"] ** 2, p["mass"] * p["g"] * p["length"]
    return lambda x, tau: np.array([x[1], (tau - p["b"] * x[1] - mgl * np.sin(x[0])) / inertia])


def reference_run(plant: str, torque: np.ndarray) -> np.ndarray:
    """The plant's states at every source step, the torque piecewise constant as the master holds
    it: DOP853 (rtol 1e-13) restarted at each of the source's steps."""
    if plant == "MRobotArm":
        pin = PinocchioArm(default_parameters())

        def rhs(t, x, tau):
            return np.concatenate([x[3:], pin.forward_dynamics(x[:3], x[3:], [ARM_TAU[0], tau, ARM_TAU[2]])])

        x = np.array(ARM_START["q0"] + ARM_START["dq0"])
    else:
        equation = pendulum_equation()

        def rhs(t, x, tau):
            return equation(x, tau)

        x = np.array([PENDULUM_START["q0"], PENDULUM_START["dq0"]])
    states = [x]
    for k, tau in enumerate(torque[:-1]):
        t0 = k * SOURCE_STEP
        sol = solve_ivp(rhs, (t0, t0 + SOURCE_STEP), x, method="DOP853", rtol=1e-13, atol=1e-13, args=(tau,))
        x = sol.y[:, -1]
        states.append(x)
    n = 3 if plant == "MRobotArm" else 1
    return np.array(states)[:, :n]


def _q(result, names) -> np.ndarray:
    return np.column_stack([result[n] for n in names])


@pytest.mark.parametrize("fmi", FMI)
@pytest.mark.parametrize("plant", ["MRobotArm", "Pendulum"])
def test_a_driven_plant_in_model_exchange_matches_co_simulation_and_the_reference(plant, fmi, tmp_path):
    me_system, q = driven_plant(tmp_path, plant, fmi, "ModelExchange")
    cs_system, _ = driven_plant(tmp_path, plant, fmi, "CoSimulation")
    me = master_for(me_system).run()
    cs = master_for(cs_system).run()
    reference = reference_run(plant, me["ref.y"])
    vs_reference = np.max(np.abs(_q(me, q) - reference))
    vs_cs = np.max(np.abs(_q(me, q) - _q(cs, q)))
    stats = me.summary["model_exchange"]["plant"]
    print(
        f"{plant} {fmi}, 1 s under a sine torque: |q_ME - q_reference| = {vs_reference:.3g} rad, "
        f"|q_ME - q_CS| = {vs_cs:.3g} rad, |q_CS - q_reference| = {np.max(np.abs(_q(cs, q) - reference)):.3g} rad; "
        f"{stats['steps']} CVODE steps, {stats['restarts']} restarts"
    )
    assert np.array_equal(me.time, cs.time) and len(me.time) == round(STOP / SOURCE_STEP) + 1
    assert vs_reference < BOUND and vs_cs < BOUND
    assert np.ptp(reference[:, -1]) > 0.1, "the torque must move the plant"
    # the solver starts again where the held torque changes (every source step), and only there
    assert stats["restarts"] == 1 + round(STOP / SOURCE_STEP) - 1
    assert stats["interface"] == "ModelExchange" and stats["relative_tolerance"] == RTOL


def pendulum_file(tmp_path, fmi: str):
    """cosim/mrobot/systems/pendulum.toml, or its copy on the FMI 3.0 FMUs (their paths resolve in fmus/)."""
    path = SYSTEMS_DIR / "pendulum.toml"
    return path if fmi == "fmi2" else with_fmi3_fmus(path, tmp_path / "fmi3")


def pendulum_system(tmp_path, fmi: str, **settings):
    """The pendulum system with the pendulum instance given ``settings`` (its interface, solver ...)."""
    text, n = re.subn(
        r'(\[\[instance\]\]\nname = "pendulum"\n)',
        lambda m: m[1] + _fields(settings),
        pendulum_file(tmp_path, fmi).read_text(),
    )
    assert n == 1
    out = tmp_path / f"pendulum_{fmi}_model_exchange.toml"
    out.write_text(text)
    return load_system(out)


@pytest.mark.parametrize("fmi", FMI)
def test_the_pendulum_system_with_the_pendulum_in_model_exchange(fmi, tmp_path):
    """A mixed system (reference and drive in Co-Simulation, the pendulum in Model Exchange) on both
    engines: the same results bit for bit, the closed loop within 2e-7 rad of its Co-Simulation run."""
    me_system = pendulum_system(tmp_path, fmi, interface="ModelExchange", relative_tolerance=1e-10)
    cs = master_for(load_system(pendulum_file(tmp_path, fmi))).run()
    runs = {engine: master_for(me_system, engine=engine).run() for engine in ("python", "native")}
    for name in cs.table:
        assert np.array_equal(runs["python"][name], runs["native"][name]), name
    assert runs["native"].summary["engine"] == "native" and runs["python"].summary["engine"] == "python"
    me = runs["native"]
    difference = np.max(np.abs(me["pendulum.q"] - cs["pendulum.q"]))
    print(f"pendulum system {fmi}, 4 s: |q_ME - q_CS| = {difference:.3g} rad; {me.summary['model_exchange']}")
    assert difference < 2e-7
    assert np.ptp(cs["pendulum.q"]) > 1.0, "the pendulum must swing"
    assert cs.summary["model_exchange"] == {}


def test_constant_inputs_let_the_solver_run_on_across_communication_points(tmp_path):
    """Inputs that never change (the arm's torques as start values, nothing connected): one start of
    the solver for the whole run, which steps past communication points and interpolates back."""
    body = _instance(
        "arm",
        fmu_path("MRobotArm"),
        PLANT_STEP,
        {**ARM_START, "tau": ARM_TAU},
        interface="ModelExchange",
        solver="cvode-adams",
        relative_tolerance=1e-10,
    )
    path = write_system(tmp_path, body, stop_time=0.5, base_tick=PLANT_STEP, record=["arm.q"], interval=PLANT_STEP)
    result = master_for(load_system(path)).run()
    stats = result.summary["model_exchange"]["arm"]
    assert stats["restarts"] == 1 and stats["solver"] == "cvode-adams"
    assert 0 < stats["steps"] < 500, "CVODE takes its own steps, not one per communication point at least"


def test_the_bare_c_master_refuses_a_model_exchange_instance(tmp_path):
    with pytest.raises(ValueError, match=r"instance\(s\) pendulum run as Model Exchange: the bare C master"):
        run_floor(pendulum_system(tmp_path, "fmi2", interface="ModelExchange"), tmp_path)
    assert not (tmp_path / "fmus").exists()  # refused before extracting anything


def test_bad_model_exchange_settings_are_named_in_one_pass(tmp_path):
    body = (
        _instance("a", fmu_path("MRobotArm"), 1e-3, {}, interface="Hybrid")
        + _instance("b", fmu_path("MRobotArm"), 1e-3, {}, interface="ModelExchange", solver="rk4")
        + _instance("c", fmu_path("MRobotArm"), 1e-3, {}, interface="ModelExchange", relative_tolerance=-1e-6)
        + _instance("d", fmu_path("MRobotArm"), 1e-3, {}, interface="ModelExchange", max_step=0.0)
        + _instance("e", fmu_path("Motor8526Drive"), 1e-3, {}, interface="ModelExchange")
        + _instance("f", fmu_path("MRobotArm"), 1e-3, {}, relative_tolerance=1e-6)
        + _instance("g", fmu_path("MRobotArm"), 1e-3, {}, interface="ModelExchange", isolate=True)
    )
    path = write_system(tmp_path, body, stop_time=0.01, base_tick=1e-3, record=[], interval=1e-3, name="bad")
    with pytest.raises(SystemFileError) as info:
        load_system(path)
    problems = info.value.problems
    expected = [
        "instance[0] (a) field 'interface': 'Hybrid' is not one of CoSimulation, ModelExchange",
        "instance[1] (b) field 'solver': 'rk4' is not one of cvode, cvode-adams",
        "instance[2] (c) field 'relative_tolerance': -1e-06 is not a number between 0 and 1",
        "instance[3] (d) field 'max_step': 0.0 is not a positive number of seconds",
        "instance[4] (e) field 'interface': 'ModelExchange': Motor8526Drive.fmu has no ModelExchange interface",
        "instance[5] (f) field 'relative_tolerance': 1e-06: a solver setting is for interface = 'ModelExchange' only",
        "instance[6] (g) field 'isolate': true: isolation is for Co-Simulation",
    ]
    for text in expected:
        assert any(f"bad.toml: {text}" in p for p in problems), (text, problems)
    assert len(problems) == len(expected), problems


@pytest.mark.parametrize("fmi", FMI)
def test_a_model_exchange_run_resumes_bitwise_from_a_checkpoint(fmi, tmp_path):
    """The FMU's state and the next time event are in the checkpoint; the solver starts again at
    each checkpoint in the run that writes it as in the resumed run, so both are one run."""
    system = load_system(
        pendulum_system(tmp_path, fmi, interface="ModelExchange").path, {"stop_time": 2.0, "checkpoint_interval": 0.5}
    )
    reference = master_for(system, tmp_path / "reference", progress=False).run()
    assert reference.summary["checkpoints"]["saved"] == 3
    checkpoint = interrupted(system, tmp_path / "out", "native", 1200)
    assert checkpoint.time == 1.0
    resumed = master_for(system, tmp_path / "out", progress=False, resume=checkpoint).run()
    same_tables(resumed.table, reference.table)


def test_a_solver_failure_is_reported_alike_by_both_engines(tmp_path):
    """CVODE giving up (a maximum step far below what the run needs: 1e5 steps reach 1e-4 s) ends
    the run with the solver's own message, the instance and the time it reached, never a traceback."""
    body = _instance("arm", fmu_path("MRobotArm"), 1e-3, {}, interface="ModelExchange", max_step=1e-9)
    path = write_system(tmp_path, body, stop_time=0.01, base_tick=1e-3, record=["arm.q"], interval=1e-3)
    messages = {}
    for engine in ("python", "native"):
        with pytest.raises(CosimError) as info:
            master_for(load_system(path), engine=engine).run()
        messages[engine] = str(info.value)
        assert info.value.result.status == "failed" and len(info.value.result.time) == 1
    assert messages["python"] == messages["native"]
    assert "instance 'arm': CVode (CVode returned CV_TOO_MUCH_WORK at t = 9.9999" in messages["native"]
    assert "returned fmi2Error at t = 9.9999" in messages["native"]


# --------------------------------------------------------------------------- events: the ball
BALL = dict(h0=1.0, g=9.81, e=0.7, t_kick=1.0, dv_kick=2.0, h_min=0.01)  # TestBouncingBall's start values
BALL_RTOL = 1e-8
# CVODE controls the local error to BALL_RTOL; the event times drift by up to about 20 times that
# per second of simulated time (tests/fmu/test_bouncing_ball.py measured it with fmpy's CVODE): 100 times
BALL_EVENT_TOLERANCE = 100 * BALL_RTOL  # [s per s of simulated time, plus 1 s]
# The states at the communication points against the free fall: a trajectory shifted in time by
# the events' drift dt moves v by g dt and h by |v| dt (|v| < g here): g dt, in m and m/s
BALL_STATE_TOLERANCE = BALL["g"] * BALL_EVENT_TOLERANCE  # [per s of simulated time, plus 1 s]


def ball_system(tmp_path, fmi: str, stop_time: float, **parameters):
    body = _instance(
        "ball",
        _fmu("TestBouncingBall", fmi),
        0.01,
        {**BALL, **parameters},
        interface="ModelExchange",
        relative_tolerance=BALL_RTOL,
    )
    path = write_system(
        tmp_path,
        body,
        stop_time=stop_time,
        base_tick=0.01,
        record=["ball.h", "ball.v", "ball.bounces"],
        interval=0.01,
        name=f"ball_{fmi}",
    )
    return load_system(path)


def run_with_instance(system, engine: str):
    """(the run's result, its ball instance: freed, its event times kept) on ``engine``."""
    master = master_for(system, engine=engine)
    return master.run(), master.state.instances[0]


@pytest.mark.parametrize("fmi", FMI)
def test_the_bouncing_ball_in_model_exchange_bounces_at_the_analytic_times(fmi, tmp_path):
    """State events (the bounces) within the solver's tolerance of the free fall's, the time event
    (the kick) at t_kick exactly, the states at every communication point on the analytic
    trajectory; the same on both engines, bit for bit. Stopped before the FMU ends the run itself
    at its last bounce (1.95 s)."""
    expected = analytic(**BALL)
    stop = 1.9
    system = ball_system(tmp_path, fmi, stop)
    runs = {engine: run_with_instance(system, engine) for engine in ("python", "native")}
    (python, ball_python), (native, ball) = runs["python"], runs["native"]
    for name in native.table:
        assert np.array_equal(python[name], native[name]), name
    for kind in ("state_events", "time_events", "step_events"):
        assert list(ball_python.event_times[kind]) == list(ball.event_times[kind]), kind
    bounces = list(ball.event_times["state_events"])
    due = [t for t in expected.bounces if t < stop]
    assert len(bounces) == len(due) == 5, (bounces, due)
    worst = max(abs(got - want) / (1.0 + want) for got, want in zip(bounces, due))
    print(f"TestBouncingBall {fmi} in ME: bounces {bounces}, worst drift {worst:.3g} s per (1 + t) s")
    assert worst <= BALL_EVENT_TOLERANCE
    assert list(ball.event_times["time_events"]) == [BALL["t_kick"]] and not ball.event_times["step_events"]
    stats = native.summary["model_exchange"]["ball"]
    assert (stats["state_events"], stats["time_events"], stats["step_events"]) == (5, 1, 0)
    states = np.array([analytic_state(BALL, float(t)) for t in native.time])
    assert np.array_equal(native["ball.bounces"], states[:, 2])
    off = np.abs(np.column_stack([native["ball.h"], native["ball.v"]]) - states[:, :2]).max(axis=1)
    print(f"  |(h, v) - analytic| at most {off.max():.3g} (m, m/s)")
    assert np.all(off <= BALL_STATE_TOLERANCE * (1.0 + native.time))


def falls_below(p: dict, height: float, stop: float) -> list[float]:
    """The first time of each fall (from one bounce to the next; the kick does not start one) that
    the ball is below ``height`` and falling, before ``stop``, from the analytic events: in each
    flight between two events, from its apex on (or its start, when already falling), at once when
    below, else where it passes ``height`` (the later root of h + v s - g s^2 / 2 = height)."""
    a = analytic(**p)
    events = sorted([(b, "bounce") for b in a.bounces] + ([(a.kick, "kick")] if a.kick is not None else []))
    t, h, v, g, marked, times = 0.0, p["h0"], 0.0, p["g"], False, []
    for when, kind in events:
        if when >= stop:
            break
        s0 = max(0.0, v / g)  # falling from here on
        h0 = h + v * s0 - g * s0 * s0 / 2.0
        disc = v * v + 2.0 * g * (h - height)
        s = s0 if h0 < height else ((v + math.sqrt(disc)) / g if disc >= 0.0 else math.inf)
        if not marked and s < when - t:
            times.append(t + s)
            marked = True
        s = when - t
        h, v, t = h + v * s - g * s * s / 2.0, v - g * s, when
        if kind == "kick":
            v += p["dv_kick"]
        else:
            h, v, marked = 0.0, -p["e"] * v, False
    return times


@pytest.mark.parametrize("fmi", FMI)
def test_a_step_event_comes_at_the_first_completed_step_below_h_mark(fmi, tmp_path):
    """Step events: TestBouncingBall's completedIntegratorStep asks for event mode at the first
    completed integrator step of each fall below h_mark and falling. The master calls it at each
    time the solver returns, here every communication point (10 ms), so each step event is at the
    first one after the fall goes below h_mark (derived from the free fall; those times are far
    from the grid points and the bounces, so the solver's tolerance cannot move them across one);
    the same on both engines, bit for bit."""
    h_mark, stop, step = 0.3, 1.9, 0.01
    below = falls_below(BALL, h_mark, stop)
    # the drop and the first rebound pass h_mark; the later falls, lower, from their apex on
    assert len(below) == 5, below
    for t in below:
        assert 1e-4 < t / step - math.floor(t / step) < 1.0 - 1e-4, t
    expected = [math.ceil(t / step) * step for t in below]
    system = ball_system(tmp_path, fmi, stop, h_mark=h_mark)
    runs = {engine: run_with_instance(system, engine) for engine in ("python", "native")}
    for engine, (result, ball) in runs.items():
        assert result.status == "complete", engine
        np.testing.assert_allclose(list(ball.event_times["step_events"]), expected, rtol=0, atol=1e-12)
        assert result.summary["model_exchange"]["ball"]["step_events"] == len(expected)
        assert len(ball.event_times["state_events"]) == 5  # the bounces still where they were
    (python, _), (native, _) = runs["python"], runs["native"]
    assert all(np.array_equal(python[k], native[k]) for k in python.table)
