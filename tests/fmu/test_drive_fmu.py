"""Motor8526Drive as an FMU: validation, refused inputs, loop schedule, FMU states, instances, limits."""

from __future__ import annotations

import numpy as np
import pytest
from fmpy.fmi1 import FMICallException
from fmpy.validation import validate_fmu

from analysis.drive import fmu_rig
from analysis.drive.fmu_rig import Instance
from analysis.drive.verify import Context
from helpers import fmu_path

OUTPUTS = ("tau", "i", "i_ref", "u", "omega_m")


@pytest.fixture(scope="module")
def ctx():
    return Context.default()


def fails(call, *args, **kwargs) -> bool:
    try:
        call(*args, **kwargs)
    except FMICallException:
        return True
    return False


def drive(**parameters) -> Instance:
    return Instance(fmu_path("Motor8526Drive"), "drive", parameters)


def test_validates_clean_and_describes_every_variable():
    path = fmu_path("Motor8526Drive")
    assert validate_fmu(str(path)) == []
    md = fmu_rig.read_model_description(path)
    names = {v.name: v for v in md.modelVariables}
    for name in ("q_ref", "dq_ref", "tau_ff", "q_meas", "dq_meas"):
        assert names[name].causality == "input"
    for name in OUTPUTS:
        assert names[name].causality == "output"
    assert names["mode"].type == "Integer"
    for v in md.modelVariables:
        assert v.description, v.name
        if v.type == "Real":
            assert v.unit, v.name


def test_defaults_come_from_the_parameter_files(ctx):
    d = drive()
    m, g = ctx.motor, ctx.gains
    names = ("R", "L", "Kt", "Ke", "N", "eta", "V_bus", "i_max", "Kp_i", "Ki_i", "Kp_v", "Ki_v", "Kp_q")
    expected = [m.R, m.L, m.Kt, m.Ke, m.N, m.eta, m.V_bus, m.i_max, g.Kp_i, g.Ki_i, g.Kp_v, g.Ki_v, g.Kp_q]
    assert d.get(*names) == pytest.approx(expected, rel=1e-15)
    assert d.get("T_current", "T_velocity", "T_position") == [5e-5, 2e-4, 1e-3]
    d.free()


def test_a_step_that_is_not_a_whole_number_of_ticks_runs_the_ticks_inside_it():
    """2.6 ticks then 1.4 ticks cover the same four ticks as one step of four: the current and the
    charge (mean torque times step) agree to rounding of the exact exponentials."""
    whole, cut = drive(mode=0), drive(mode=0)
    for d in (whole, cut):
        d.set(tau_ff=1.0)
    whole.step(2e-4)
    cut.step(1.3e-4)
    tau_first = cut.get("tau")[0]
    cut.step(0.7e-4)
    assert cut.get("i", "u") == pytest.approx(whole.get("i", "u"), rel=1e-14)
    charge_cut = tau_first * 1.3e-4 + cut.get("tau")[0] * 0.7e-4
    assert charge_cut == pytest.approx(whole.get("tau")[0] * 2e-4, rel=1e-14)
    whole.free()
    cut.free()


def test_a_step_of_too_many_ticks_is_refused_and_the_instance_stays_usable():
    d = drive(mode=0)
    d.set(tau_ff=1.0)
    before = d.get(*OUTPUTS)
    assert fails(d.fmu.doStep, currentCommunicationPoint=0.0, communicationStepSize=1e4)  # 2e8 ticks
    status, _, message = d.log[-1]
    assert status == "Error" and "sub-steps of T_current = 5e-05 s" in message
    assert d.get(*OUTPUTS) == before  # nothing changed
    d.step(1.3e-4)
    assert d.get("i")[0] > 0.0
    d.free()


@pytest.mark.parametrize("name, value", [("T_velocity", 1.2e-4), ("T_position", 7.7e-5)])
def test_loop_period_not_a_multiple_of_the_current_period_fails_initialization(name, value):
    d = Instance(fmu_path("Motor8526Drive"), "drive", initialize=False)
    d.fmu.setupExperiment(startTime=0.0)
    d.set(**{name: value})
    d.fmu.enterInitializationMode()
    assert fails(d.fmu.exitInitializationMode)
    assert any(name in text and "whole multiple of T_current" in text for _, _, text in d.log)
    d.set(**{name: 4e-4})  # fixed: initialization can finish
    d.fmu.exitInitializationMode()
    d.free()


@pytest.mark.parametrize(
    "name, value",
    [("q_meas", float("nan")), ("dq_ref", float("inf")), ("R", -0.1), ("eta", 1.5), ("T_current", 0.0), ("Kp_v", -1.0)],
)
def test_bad_real_is_refused_with_a_message(name, value):
    d = Instance(fmu_path("Motor8526Drive"), "drive", initialize=False)
    assert fails(d.fmu.setReal, d.vrs([name]), [value])
    assert d.log and name in d.log[-1].message
    d.free()


def test_bad_mode_is_refused_with_a_message():
    d = drive()
    assert fails(d.fmu.setInteger, d.vrs(["mode"]), [3])
    assert "mode" in d.log[-1].message
    d.free()


def test_schedule_does_not_depend_on_how_time_is_cut_into_steps():
    """Integer ticks: 4 steps of T_current, 1 of T_velocity or 1/5 of T_position give the same
    drive trajectory (encoder inputs held constant, so the partition is the only difference)."""
    inputs = dict(q_ref=0.01, dq_ref=0.2, tau_ff=0.3, q_meas=0.0, dq_meas=0.1)
    records = {}
    for h in (5e-5, 2e-4, 1e-3):
        d = drive(mode=2)
        d.set(**inputs)
        k = int(round(4e-2 / h))
        out = []
        for _ in range(k):
            d.step(h)
            out.append(d.get("i", "i_ref", "u"))
        records[h] = np.array(out)[int(round(1e-3 / h)) - 1 :: int(round(1e-3 / h))]
        d.free()
    assert np.abs(records[5e-5] - records[1e-3]).max() < 1e-12
    assert np.abs(records[2e-4] - records[1e-3]).max() < 1e-12


def test_fmu_state_round_trip_and_serialization():
    d = drive(mode=2)
    d.set(q_ref=0.002, q_meas=0.0, dq_meas=0.0)
    for _ in range(7):
        d.step(2e-4)
    state = d.fmu.getFMUstate()
    t_state = d.time

    def run(n):
        out = []
        for k in range(n):
            d.set(q_meas=1e-4 * k, dq_meas=0.05)
            d.step(2e-4)
            out.append(d.get(*OUTPUTS))
        return np.array(out)

    first = run(13)
    d.fmu.setFMUstate(state)
    d.time = t_state
    np.testing.assert_array_equal(run(13), first)
    blob = d.fmu.serializeFMUstate(state)
    d.fmu.freeFMUstate(state)
    restored = d.fmu.deSerializeFMUstate(blob)
    d.fmu.setFMUstate(restored)
    d.time = t_state
    np.testing.assert_array_equal(run(13), first)
    d.fmu.freeFMUstate(restored)
    d.free()


def test_instances_are_independent():
    """Two drives stepped interleaved give what each gives alone."""

    def alone(tau):
        d = drive(mode=0)
        d.set(tau_ff=tau, dq_meas=1.0)
        out = []
        for _ in range(50):
            d.step(2e-4)
            out.append(d.get("i", "u"))
        d.free()
        return np.array(out)

    a, b = drive(mode=0), drive(mode=0)
    a.set(tau_ff=1.0, dq_meas=1.0)
    b.set(tau_ff=-3.0, dq_meas=1.0)
    out_a, out_b = [], []
    for _ in range(50):
        a.step(2e-4)
        b.step(2e-4)
        out_a.append(a.get("i", "u"))
        out_b.append(b.get("i", "u"))
    a.free()
    b.free()
    np.testing.assert_array_equal(np.array(out_a), alone(1.0))
    np.testing.assert_array_equal(np.array(out_b), alone(-3.0))


def test_output_torque_is_the_exact_mean_over_the_step(ctx):
    """Torque mode, rotor held (dq_meas = 0). A second instance stepped at h = T_current reports
    the voltage of every tick; L di/dt + R i = u solved in closed form over each tick then gives
    i and the mean torque N*eta*Kt*mean(i) over each 4-tick step, independently of the FMU."""
    m, T = ctx.motor, ctx.periods.T_current
    coarse, fine = drive(mode=0), drive(mode=0)
    coarse.set(tau_ff=2.0)
    fine.set(tau_ff=2.0)
    taus = []
    for _ in range(5):
        coarse.step(4 * T)
        taus.append(coarse.get("tau")[0])
    a = np.exp(-m.R * T / m.L)
    i, charge, expected = 0.0, 0.0, []
    for k in range(20):
        fine.step(T)
        u = fine.get("u")[0]
        charge += (m.L / m.R) * (1 - a) * i + (T - (m.L / m.R) * (1 - a)) * u / m.R
        i = a * i + (1 - a) * u / m.R
        if k % 4 == 3:
            expected.append(m.k_tau * charge / (4 * T))
            charge = 0.0
    assert coarse.get("i")[0] == pytest.approx(i, rel=1e-12)
    np.testing.assert_allclose(taus, expected, rtol=1e-10)
    coarse.free()
    fine.free()


# ------------------------------------------------------------------------- limits and windup
def velocity_step_run(ctx, reference, duration):
    h = ctx.periods.T_velocity
    n = int(round(duration / h))
    ref = reference(np.arange(n) * h) if callable(reference) else reference
    return fmu_rig.run(h, n, {"dq_ref": ref}, {"mode": 1, **ctx.gains.as_dict()}, ctx.load_parameters())


def assert_within_limits(ctx, r):
    m = ctx.motor
    assert np.abs(r["i_ref"]).max() <= m.i_max
    assert np.abs(r["u"]).max() <= m.V_bus
    # the limit acts on the reference; the current loop follows it without overshoot, so the
    # actual current rides i_max within its tracking error (measured 0.04 %)
    assert np.abs(r["i"]).max() <= m.i_max * 1.01


def settle_time(t, y, target, band=0.01):
    outside = np.nonzero(np.abs(y - target) > band * abs(target))[0]
    return t[outside[-1] + 1] if outside.size else t[0]


def test_current_limited_speed_step_recovers_without_windup(ctx):
    """dq_ref 0 -> 10 rad/s needs more than i_max: the drive accelerates at the current limit and
    settles within 1 % at most 10 ms after a limit-bound move would (a wound-up integrator, about
    Ki_v * 0.2 rad = 2000 A here, would overshoot for far longer)."""
    m, load = ctx.motor, ctx.load
    r = velocity_step_run(ctx, 10.0, 0.2)
    assert_within_limits(ctx, r)
    assert np.abs(r["i_ref"]).max() == m.i_max  # it did saturate
    t_limit = 10.0 * load.J / (m.k_tau * m.i_max - load.b * 10.0)  # time at full torque, friction at 10 rad/s
    assert settle_time(r["t"], r["dq"], 10.0) < t_limit + 0.010
    assert r["dq"].max() < 10.0 * 1.02


def test_voltage_limited_overspeed_recovers_without_windup(ctx):
    """dq_ref 40 rad/s exceeds the no-load speed V_bus/(Ke N) = 27.9 rad/s: u sits at V_bus for
    0.25 s with both integrators asked to grow. Back to 10 rad/s, the drive brakes at the current
    limit and settles within 1 % at most 10 ms after the limit-bound deceleration would."""
    m, load = ctx.motor, ctx.load
    r = velocity_step_run(ctx, lambda t: np.where(t < 0.25, 40.0, 10.0), 0.45)
    assert_within_limits(ctx, r)
    assert np.abs(r["u"]).max() == m.V_bus
    k = int(round(0.25 / ctx.periods.T_velocity))
    speed = r["dq"][k]
    assert speed == pytest.approx(m.V_bus / (m.Ke * m.N), rel=0.05)
    t_limit = (speed - 10.0) * load.J / (m.k_tau * m.i_max)  # friction neglected: a conservative bound
    assert settle_time(r["t"][k:] - r["t"][k], r["dq"][k:], 10.0) < t_limit + 0.010
    assert r["dq"][k:].min() > 10.0 * 0.98


def test_torque_beyond_the_limit_is_clamped(ctx):
    m = ctx.motor
    h = ctx.periods.T_current
    r = fmu_rig.run(
        h,
        800,
        {"tau_ff": np.where(np.arange(800) < 400, 2 * m.k_tau * m.i_max, -20.0)},
        {"mode": 0},
        ctx.load_parameters(),
    )
    assert_within_limits(ctx, r)
    assert r["i"][399] == pytest.approx(m.i_max, rel=1e-3)
    assert r["i"][-1] == pytest.approx(-m.i_max, rel=1e-3)
    assert r["tau"][399] == pytest.approx(m.k_tau * m.i_max, rel=1e-3)


def test_a_position_tick_inside_a_step_extrapolates_the_encoder():
    """One 2 ms step (position ticks at 0 and 1 ms inside it) sees q_meas + dq_meas * 1 ms at the
    second tick: the same as two 1 ms steps with the encoder advanced by hand. The tick's output
    takes effect one position period later, so the comparison runs one more step."""
    inputs = dict(q_ref=0.0, dq_ref=0.0, tau_ff=0.0, dq_meas=0.005)  # small: no limit reached
    one, two = drive(mode=2), drive(mode=2)
    one.set(q_meas=0.0, **inputs)
    one.step(2e-3)
    two.set(q_meas=0.0, **inputs)
    two.step(1e-3)
    tau_first = two.get("tau")[0]
    two.set(q_meas=0.5e-5)
    two.step(1e-3)
    # tau is the mean over the step: over 2 ms, the mean of the two 1 ms means
    assert one.get("tau")[0] == pytest.approx(0.5 * (tau_first + two.get("tau")[0]), rel=1e-12)
    for d in (one, two):
        d.set(q_meas=1e-5)
        d.step(1e-3)
    assert one.get(*OUTPUTS) == pytest.approx(two.get(*OUTPUTS), rel=1e-12, abs=1e-15)
    without = drive(mode=2)  # what the FMU would give had it held q_meas at the tick instead
    without.set(q_meas=0.0, **inputs)
    without.step(1e-3)
    without.step(1e-3)
    without.set(q_meas=1e-5)
    without.step(1e-3)
    assert abs(without.get("i")[0] - one.get("i")[0]) > 1e-3
    for d in (one, two, without):
        d.free()


# ------------------------------------------------------- fine interpolation, feedforward, preset
def initialized_drive(**start) -> Instance:
    """A drive with `start` (parameters and inputs) set in initialization mode, as a master does."""
    d = Instance(fmu_path("Motor8526Drive"), "drive", initialize=False)
    d.fmu.setupExperiment(startTime=0.0)
    d.set(**start)
    d.fmu.enterInitializationMode()
    d.fmu.exitInitializationMode()
    return d


def test_current_is_preset_from_the_feedforward_at_initialization(ctx):
    """At t = 0 the torque already equals tau_ff, and with tau_ff held and the rotor at rest it
    stays there: no start-up sag."""
    m = ctx.motor
    d = initialized_drive(mode=2, tau_ff=-2.5)
    tau, i, u = d.get("tau", "i", "u")
    assert tau == pytest.approx(-2.5, rel=1e-15)
    assert i == pytest.approx(-2.5 / m.k_tau, rel=1e-15) and u == pytest.approx(m.R * i, rel=1e-15)
    for _ in range(50):
        d.step(2e-4)
        assert d.get("tau", "i") == pytest.approx([-2.5, i], rel=1e-12)
    d.free()


def test_bad_interpolation_is_refused_with_a_message():
    d = drive()
    assert fails(d.fmu.setInteger, d.vrs(["interpolation"]), [3])
    assert "interpolation" in d.log[-1][2]
    d.free()


def torque_ramp_run(interpolation: int, jump_at: float | None = None, duration: float = 0.01):
    """Torque mode, rotor at rest, steps of 0.2 ms; tau_ff = 0.5 + 100 t N.m (plus 1 N.m from
    jump_at) published every 1 ms, as a supervisor does. Returns the step ends, the current at
    them and the published law there."""
    h, T_ref = 2e-4, 1e-3
    law = lambda t: 0.5 + 100.0 * t + (1.0 if jump_at is not None and t >= jump_at - 1e-12 else 0.0)  # noqa: E731
    d = initialized_drive(mode=0, interpolation=interpolation, tau_ff=law(0.0))
    ends, current = [], []
    for k in range(int(round(duration / h))):
        t = k * h
        if k % int(round(T_ref / h)) == 0:
            d.set(tau_ff=law(t))
        d.step(h)
        ends.append(t + h)
        current.append(d.get("i")[0])
    d.free()
    return np.array(ends), np.array(current), law


def test_fine_interpolation_puts_the_feedforward_current_on_the_ramp(ctx):
    """With the ramp's rate trusted (from the second change on) the current at every step end is
    the ramp's value there: the reference carried to two ticks ahead and the dead-beat voltage
    feedforward leave no lag. Held samples (interpolation 0) lag by up to a reference period."""
    k_tau, Tc = ctx.motor.k_tau, ctx.periods.T_current
    t, i, law = torque_ramp_run(2)
    on_time = t >= 2e-3 + 2 * Tc
    exact = np.array([law(x) for x in t]) / k_tau
    assert np.abs(i - exact)[on_time].max() < 1e-12
    _, held, _ = torque_ramp_run(0)
    assert np.abs(held - exact)[on_time].max() > 0.9 * 100.0 * 1e-3 / k_tau


def test_a_jump_is_held_for_one_period_not_extrapolated(ctx):
    """A 1 N.m jump of tau_ff at 5 ms on the ramp: over that reference period the current holds
    the jumped sample (no overshoot from a rate of 1 N.m per ms); from the next sample it is back
    on the (jumped) ramp exactly."""
    k_tau, Tc = ctx.motor.k_tau, ctx.periods.T_current
    t, i, law = torque_ramp_run(2, jump_at=5e-3)
    held = (t >= 5e-3 + 2 * Tc) & (t <= 6e-3)
    assert np.abs(i[held] - law(5e-3) / k_tau).max() < 1e-12
    after = t >= 6e-3 + 2 * Tc
    assert np.abs(i[after] - np.array([law(x) for x in t[after]]) / k_tau).max() < 1e-12


def test_cubic_interpolation_of_one_ms_samples_tracks_like_references_at_every_velocity_tick(ctx):
    """Drive + inertia load in position mode on q_ref = A sin(w t) (with dq_ref, ddq_ref): samples
    every 1 ms carried forward by the cubic interpolation track as the exact reference handed over
    at every 0.2 ms step (each velocity and position tick); holding the 1 ms samples does not."""
    h, n, every = 2e-4, 2500, 5
    t = np.arange(n) * h
    A, w = 0.2, 2 * np.pi * 1.0
    exact = {"q_ref": A * np.sin(w * t), "dq_ref": A * w * np.cos(w * t), "ddq_ref": -A * w * w * np.sin(w * t)}
    sampled = {k: np.repeat(v[::every], every) for k, v in exact.items()}

    def error(references, interpolation):
        r = fmu_rig.run(
            h, n, references, {"mode": 2, "interpolation": interpolation, **ctx.gains.as_dict()}, ctx.load_parameters()
        )
        return (exact["q_ref"] - r["q"])[n // 2 :]

    fine, cubic, held = error(exact, 0), error(sampled, 2), error(sampled, 0)
    assert np.abs(cubic - fine).max() < 1e-3 * np.abs(held - fine).max()
