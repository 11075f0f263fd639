"""Model Exchange events and a terminating FMU: TestBouncingBall (models_src/TestBouncingBall), a ball
dropped from h0 at rest in gravity g, bouncing with restitution e (a state event where h reaches 0,
its event indicator), kicked by dv_kick at t_kick (a time event), and ending the simulation at the
first bounce that rebounds lower than h_min. FMI 2.0 and 3.0, Model Exchange and Co-Simulation.

The expected events are derived here from the free fall: between events h(s) = h + v s - g s^2 / 2,
the next bounce the later root of h(s) = 0 unless the kick comes first. fmpy's Model Exchange loop
(CVODE with root finding) must land each bounce within its tolerance of those times, the kick at
t_kick exactly and the end where the analytic bounce ends it; the Co-Simulation build solves the
fall exactly, so it equals the analytic trajectory at every communication point, whatever the steps.
"""

from __future__ import annotations

import ctypes as C
import math
import zipfile
from dataclasses import dataclass

import pytest
from fmpy import extract, read_model_description, simulate_fmu
from fmpy.fmi2 import FMU2Model, FMU2Slave, fmi2LastSuccessfulTime, fmi2Terminated
from fmpy.fmi3 import FMU3Model, FMU3Slave

from helpers import FMUS

FMI2_FMU = FMUS / "TestBouncingBall.fmu"
FMI3_FMU = FMUS / "fmi3" / "TestBouncingBall.fmu"
PARAMETERS = dict(h0=1.0, g=9.81, e=0.7, t_kick=1.0, dv_kick=2.0, h_min=0.01)  # the FMU's start values
OTHER = dict(h0=2.5, g=3.7, e=0.55, t_kick=0.4, dv_kick=-1.5, h_min=0.05)  # a kick downwards, falling
RELATIVE_TOLERANCE = 1e-8
# CVODE controls the local error to RELATIVE_TOLERANCE; over a run of a few bounces the event times
# drift by up to about 20 times that per second (measured: 1.7e-7 s by 1.85 s): allowed, 100 times.
EVENT_TIME_TOLERANCE = 100 * RELATIVE_TOLERANCE  # [s per s of simulated time, plus 1 s]


@dataclass
class Analytic:
    bounces: list[float]  # [s] every bounce, the last one ending the simulation
    kick: float | None  # [s] the kick, if it comes before the end

    @property
    def end(self) -> float:
        return self.bounces[-1]


def analytic(h0, g, e, t_kick, dv_kick, h_min) -> Analytic:
    t, h, v, kick, bounces = 0.0, h0, 0.0, None, []
    while True:
        fall = (v + math.sqrt(v * v + 2.0 * g * h)) / g
        if kick is None and t_kick < t + fall:
            s = t_kick - t
            h, v, t, kick = h + v * s - g * s * s / 2.0, v - g * s + dv_kick, t_kick, t_kick
            continue
        t, h, v = t + fall, 0.0, -e * (v - g * fall)
        bounces.append(t)
        if v * v / (2.0 * g) < h_min:
            return Analytic(bounces, kick)


def analytic_state(p: dict, time: float) -> tuple[float, float, int]:
    """(h, v, bounces) at ``time`` (before the end), from the event times and the free fall."""
    a = analytic(**p)
    events = sorted([(b, "bounce") for b in a.bounces] + ([(a.kick, "kick")] if a.kick is not None else []))
    t, h, v, n = 0.0, p["h0"], 0.0, 0
    for when, kind in events:
        if when > time:
            break
        s = when - t
        h, v, t = max(0.0, h + v * s - p["g"] * s * s / 2.0), v - p["g"] * s, when
        if kind == "kick":
            v += p["dv_kick"]
        else:
            h, v, n = 0.0, -p["e"] * v, n + 1
    s = time - t
    return h + v * s - p["g"] * s * s / 2.0, v - p["g"] * s, n


def test_the_analytic_events_have_a_kick_mid_flight_and_several_bounces():
    """The test's own reference: the default parameters exercise both event kinds before the end."""
    a = analytic(**PARAMETERS)
    assert a.bounces[0] == pytest.approx(math.sqrt(2.0 * 1.0 / 9.81), rel=1e-15)
    assert a.bounces[0] < a.kick < a.bounces[1] and len(a.bounces) >= 5
    assert analytic(**OTHER).kick == OTHER["t_kick"]


def _event_rows(result) -> tuple[list[float], list[tuple[float, float]]]:
    """Bounce times (v jumps from falling to rising) and (time, jump of v) of the other events."""
    t, v = result["time"], result["v"]
    bounces, jumps = [], []
    for k in range(1, len(t)):
        if t[k] == t[k - 1] and v[k] != v[k - 1]:
            if v[k - 1] <= 0.0 <= v[k] and result["bounces"][k] == result["bounces"][k - 1] + 1:
                bounces.append(t[k])
            else:
                jumps.append((t[k], v[k] - v[k - 1]))
    return bounces, jumps


@pytest.mark.parametrize("path", [FMI2_FMU, FMI3_FMU], ids=["fmi2", "fmi3"])
@pytest.mark.parametrize("p", [PARAMETERS, OTHER], ids=["default", "other"])
def test_model_exchange_events_land_on_the_analytic_times_and_the_run_ends_at_the_last_bounce(path, p):
    result = simulate_fmu(
        str(path),
        fmi_type="ModelExchange",
        stop_time=10.0,
        output_interval=0.01,
        record_events=True,
        relative_tolerance=RELATIVE_TOLERANCE,
        start_values=p,
    )
    a = analytic(**p)
    bounces, jumps = _event_rows(result)
    # the bounce that ends the run is not recorded after its event: fmpy stops at it
    assert len(bounces) == len(a.bounces) - 1, (bounces, a.bounces)
    for got, expected in zip([*bounces, result["time"][-1]], a.bounces):
        assert abs(got - expected) <= EVENT_TIME_TOLERANCE * (1.0 + expected), (got, expected)
    assert jumps == [(p["t_kick"], pytest.approx(p["dv_kick"], rel=1e-12))]  # the kick exactly at t_kick
    assert result["time"][-1] < 10.0 - 1.0


@pytest.mark.parametrize("path", [FMI2_FMU, FMI3_FMU], ids=["fmi2", "fmi3"])
@pytest.mark.parametrize("step", [0.01, 0.137])
@pytest.mark.parametrize("p", [PARAMETERS, OTHER], ids=["default", "other"])
def test_co_simulation_is_the_analytic_trajectory_at_every_communication_point(path, step, p):
    result = simulate_fmu(str(path), stop_time=10.0, output_interval=step, start_values=p)
    a = analytic(**p)
    for row in result[:-1]:
        h, v, n = analytic_state(p, row["time"])
        assert (row["h"], row["v"], row["bounces"]) == (pytest.approx(h, abs=1e-9), pytest.approx(v, abs=1e-9), n)
    last = result[-1]
    assert last["bounces"] == len(a.bounces) and last["h"] == 0.0
    if path == FMI2_FMU:  # fmi2LastSuccessfulTime: the time of the bounce that ended it
        assert last["time"] == pytest.approx(a.end, abs=1e-12)
    else:  # fmpy records it at the communication point of the step that ended the run
        assert a.end <= last["time"] < a.end + step


def _instantiated(path, model_class):
    md = read_model_description(str(path))
    fmu = model_class(guid=md.guid, unzipDirectory=extract(str(path)), modelIdentifier=md.modelExchange.modelIdentifier)
    fmu.instantiate()
    return md, fmu


def test_fmi2_model_exchange_protocol_announces_the_kick_and_reports_h_as_its_indicator():
    md, fmu = _instantiated(FMI2_FMU, FMU2Model)
    assert md.numberOfEventIndicators == 1
    try:
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        info = fmu.newDiscreteStates()
        assert (info[0], info[1], info[4], info[5]) == (False, False, True, 1.0)  # needed, terminate, next
        fmu.enterContinuousTimeMode()
        z, x = (C.c_double * 1)(), (C.c_double * 2)()
        fmu.getEventIndicators(z, 1)
        assert list(z) == [1.0]  # h = h0
        fmu.setTime(0.2)
        fmu.setContinuousStates((C.c_double * 2)(-1e-9, -4.0), 2)  # just below the ground, falling
        fmu.getEventIndicators(z, 1)
        assert list(z) == [-1e-9]
        fmu.enterEventMode()
        info = fmu.newDiscreteStates()
        fmu.getContinuousStates(x, 2)
        assert info[3] and list(x) == [0.0, pytest.approx(2.8, rel=1e-15)]  # states changed: v = -e v
        fmu.terminate()
    finally:
        fmu.freeInstance()


def test_fmi2_co_simulation_discards_the_step_of_the_last_bounce_with_terminated():
    md = read_model_description(str(FMI2_FMU))
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(FMI2_FMU)), modelIdentifier="TestBouncingBall")
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    try:
        t = 0.0
        with pytest.raises(Exception) as discard:
            while t < 10.0:
                fmu.doStep(t, 0.5)
                t += 0.5
        assert "discard" in str(discard.value)
        assert fmu.getBooleanStatus(fmi2Terminated)
        assert fmu.getRealStatus(fmi2LastSuccessfulTime) == pytest.approx(analytic(**PARAMETERS).end, abs=1e-12)
    finally:
        fmu.freeInstance()


def test_fmi3_model_exchange_and_co_simulation_report_the_events_and_the_end():
    md, me = _instantiated(FMI3_FMU, FMU3Model)
    try:
        assert me.getNumberOfEventIndicators() == 1
        me.enterInitializationMode(startTime=0.0)
        me.exitInitializationMode()
        need, terminate, _, _, defined, next_time = me.updateDiscreteStates()
        assert (need, terminate, defined, next_time) == (False, False, True, 1.0)
    finally:
        me.freeInstance()
    vr = {v.name: v.valueReference for v in md.modelVariables}
    cs = FMU3Slave(guid=md.guid, unzipDirectory=extract(str(FMI3_FMU)), modelIdentifier="TestBouncingBall")
    cs.instantiate()
    cs.enterInitializationMode(startTime=0.0)
    cs.exitInitializationMode()
    try:
        _, terminate, early, last = cs.doStep(0.0, 10.0)
        assert (terminate, early) == (True, False)
        assert last == pytest.approx(analytic(**PARAMETERS).end, abs=1e-12)
        assert cs.getFloat64([vr["h"]]) == [0.0]
    finally:
        cs.freeInstance()


def test_event_indicators_in_the_model_description():
    with zipfile.ZipFile(FMI3_FMU) as z:
        text = z.read("modelDescription.xml").decode()
    md = read_model_description(str(FMI3_FMU))
    h = next(v for v in md.modelVariables if v.name == "h")
    assert f'<EventIndicator valueReference="{h.valueReference}" />' in text
    assert read_model_description(str(FMI2_FMU)).numberOfEventIndicators == 1
