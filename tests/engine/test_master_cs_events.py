"""FMI 3.0 Co-Simulation with events in the master (cosim/fmi/fmi3_events.py): TestBouncingBall's FMI 3.0
Co-Simulation offers event mode, early return and intermediate update (its variables.toml's
co_simulation_events); the master instantiates it with eventModeUsed and earlyReturnAllowed, steps
on to the communication point after each early return, and handles each event in Event Mode.

Expected, derived here and not from the master: the event times and the ball's state from the free
fall solved by hand (tests/helpers/bouncing_ball.py), a kick inside a communication step (a time
event, an early return) and the bounces (state events, early returns); fmpy's simulate_fmu with
use_event_mode and early_return_allowed, whose rows at the communication points the master's must
equal; both engines bit for bit; the FMU's own end in an event update ending the run there.
"""

from __future__ import annotations

import numpy as np
import pytest
from fmpy import simulate_fmu

import cosim.engine.native_loop as native
from cosim.api import master_for
from cosim.fmi.fmi3_events import EventModeInstance
from cosim.fmi.loading import LoadedSystem
from cosim.model.system import load_system
from helpers import fmu_path
from helpers.bouncing_ball import analytic, analytic_state
from helpers.systems import write_system

ENGINES = ["python"] + (["native"] if native.library() is not None else [])
FMU = fmu_path("fmi3/TestBouncingBall")
STEP = 0.01  # s: every bounce falls inside a communication step
BALL = dict(h0=1.0, g=9.81, e=0.7, t_kick=1.005, dv_kick=2.0, h_min=0.01)  # the kick inside a step too
PARAMETERS = "t_kick = 1.005"


class Capturing(LoadedSystem):
    """The master's loader, keeping the instances for the test to read after the run."""

    last: dict = {}

    def __init__(self, system):
        super().__init__(system)
        Capturing.last = dict(self.instances)


def ball_system(tmp_path, stop: float, fmu=FMU):
    body = f'\n[[instance]]\nname = "ball"\nfmu = "{fmu}"\nstep = {STEP!r}\nparameters = {{ {PARAMETERS} }}\n'
    path = write_system(
        tmp_path, body, stop_time=stop, base_tick=STEP, record=["ball.h", "ball.v", "ball.bounces"], interval=STEP
    )
    return load_system(path)


def run(system, engine: str):
    master = master_for(system, engine=engine)
    master.loader = Capturing
    result = master.run()
    return result, Capturing.last["ball"]


@pytest.fixture(scope="module")
def before_the_end(tmp_path_factory):
    """Both engines up to 1.9 s, before the ball's last bounce (fmpy in event mode does not end at an
    FMU's termination from an event update: it steps on, which the FMU refuses)."""
    system = ball_system(tmp_path_factory.mktemp("ball"), 1.9)
    return {engine: run(system, engine) for engine in ENGINES}


def test_the_instance_is_in_event_mode_with_early_return_and_intermediate_update(before_the_end):
    result, ball = before_the_end["python"]
    assert isinstance(ball, EventModeInstance)
    summary = result.summary["co_simulation_events"]["ball"]
    assert summary["early_return_allowed"] and summary["intermediate_update"]


def test_events_land_at_the_analytic_times_and_the_grid_values_are_the_free_fall(before_the_end):
    a = analytic(**BALL)
    expected = sorted([t for t in a.bounces if t < 1.9] + [a.kick])
    for engine, (result, ball) in before_the_end.items():
        assert result.status == "complete", engine
        times = np.frombuffer(ball.event_times)
        assert len(times) == len(expected), (engine, times, expected)
        np.testing.assert_allclose(times, expected, rtol=0, atol=1e-12)
        # each event inside a step: an early return there, and the FMU told the master of it first
        summary = result.summary["co_simulation_events"]["ball"]
        assert summary["events"] == summary["early_returns"] == summary["intermediate_updates"] == len(expected)
        np.testing.assert_allclose(np.frombuffer(ball.intermediate_updates), expected, rtol=0, atol=1e-12)
        assert np.allclose(result.time, np.arange(len(result.time)) * STEP, rtol=0, atol=1e-12)
        state = np.array([analytic_state(BALL, t) for t in result.time])
        np.testing.assert_allclose(result["ball.h"], state[:, 0], rtol=0, atol=1e-9)
        np.testing.assert_allclose(result["ball.v"], state[:, 1], rtol=0, atol=1e-9)
        assert np.array_equal(result["ball.bounces"], state[:, 2])


def test_both_engines_give_the_same_bits(before_the_end):
    python, _ = before_the_end["python"]
    for engine, (result, _) in before_the_end.items():
        assert all(np.array_equal(result[k], python[k]) for k in python.table), engine


def test_the_grid_values_equal_fmpys_event_mode_run(before_the_end):
    """fmpy records a row at each early return and after each event as well: its last row at each
    communication point is the master's row. Not bitwise: fmpy's communication points are (n + 1) *
    step, the end of the master's step t + h, and the FMU's free fall from its last event to the
    step's end differs in the last bits with it (measured: 4e-14 m/s at most)."""
    result, _ = before_the_end["python"]
    fmpy = simulate_fmu(
        str(FMU),
        stop_time=1.9,
        output_interval=STEP,
        output=["h", "v", "bounces"],
        start_values={"t_kick": BALL["t_kick"]},
        use_event_mode=True,
        early_return_allowed=True,
    )
    _, last = np.unique(fmpy["time"][::-1], return_index=True)
    rows = fmpy[::-1][last]
    on_grid = rows[np.isin(rows["time"], result.time)]
    assert np.array_equal(on_grid["time"], result.time)
    assert len(rows) > len(on_grid)  # fmpy's rows at the early returns
    for name in ("h", "v"):
        np.testing.assert_allclose(result[f"ball.{name}"], on_grid[name], rtol=0, atol=1e-12)
    assert np.array_equal(result["ball.bounces"], on_grid["bounces"])


def test_event_mode_gives_what_the_fmus_own_event_handling_gives(before_the_end, tmp_path):
    """The FMI 2.0 build of the same model handles every event inside its step (no event mode): the
    same free fall, so the same values at the communication points but for the last bits of the
    steps' ends after an early return (lastSuccessfulTime + (t + h - lastSuccessfulTime))."""
    result, _ = before_the_end["python"]
    internal, _ = run(ball_system(tmp_path, 1.9, fmu_path("TestBouncingBall")), "python")
    assert internal.summary["co_simulation_events"] == {}
    for name in ("h", "v"):
        np.testing.assert_allclose(result[f"ball.{name}"], internal[f"ball.{name}"], rtol=0, atol=1e-12)
    assert np.array_equal(result["ball.bounces"], internal["ball.bounces"])


@pytest.mark.parametrize("engine", ENGINES)
def test_the_fmus_end_in_an_event_update_ends_the_run_there(engine, tmp_path):
    end = analytic(**BALL).end
    result, ball = run(ball_system(tmp_path, 3.0), engine)
    assert result.status == "complete"
    assert result.summary["ended_by"]["instance"] == "ball"
    assert abs(result.summary["ended_by"]["time"] - end) <= 1e-12
    assert result.time[-1] <= end < result.time[-1] + STEP
    assert abs(np.frombuffer(ball.event_times)[-1] - end) <= 1e-12
