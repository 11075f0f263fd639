"""An FMU that ends the simulation itself: TestTerminate (models_src/TestTerminate), the ramp
y = rate * t that asks to terminate at its parameter t_end_request, in FMI 2.0 and 3.0 Co-Simulation.

The standard's rules (FMI 2.0 section 4.2.3, FMI 3.0 section 4.2.1): in FMI 2.0 the step that reaches
the end returns fmi2Discard, fmi2GetBooleanStatus(fmi2Terminated) is then true and
fmi2GetRealStatus(fmi2LastSuccessfulTime) the time reached; in FMI 3.0 fmi3DoStep returns OK with
terminateSimulation true and lastSuccessfulTime the time reached. The outputs are those at that time
whatever the step sizes: y = rate * min(t, t_end_request) (derived here from the ramp's definition,
not from the FMU). A step after the end is refused; a state from before it steps on as before.
"""

from __future__ import annotations

import math

import pytest
from fmpy import extract, read_model_description, simulate_fmu
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave, fmi2Discard, fmi2LastSuccessfulTime, fmi2Terminated
from fmpy.fmi3 import FMU3Slave

from helpers import FMUS

FMI2_FMU = FMUS / "TestTerminate.fmu"
FMI3_FMU = FMUS / "fmi3" / "TestTerminate.fmu"


def expected_y(t: float, rate: float, t_end: float) -> float:
    return rate * min(t, t_end)


@pytest.mark.parametrize("path", [FMI2_FMU, FMI3_FMU], ids=["fmi2", "fmi3"])
@pytest.mark.parametrize(
    "step, rate, t_end",
    [(0.1, 1.0, 1.25), (0.25, 1.0, 1.25), (0.3, 2.0, 0.55), (0.001, -0.5, 1.9)],
    ids=["inside-a-step", "on-a-communication-point", "other-parameters", "small-steps"],
)
def test_fmpy_run_ends_at_t_end_request_with_the_ramp_there(path, step, rate, t_end):
    """fmpy's Co-Simulation loop ends the run normally when the FMU asks; FMI 2.0 records the row at
    fmi2LastSuccessfulTime, FMI 3.0 stops after the step that ended it."""
    result = simulate_fmu(
        str(path), stop_time=2.0, output_interval=step, start_values={"rate": rate, "t_end_request": t_end}
    )
    t, y = result["time"], result["y"]
    if path == FMI2_FMU:  # the last row at fmi2LastSuccessfulTime
        assert t[-1] == pytest.approx(t_end, abs=1e-12)
    else:  # fmpy records it at the communication point of the step that ended the run
        assert t[-1] == pytest.approx(math.ceil(t_end / step - 1e-9) * step, abs=1e-9)
    assert t[-1] < 2.0 - step / 2, "the run ended before the stop time"
    assert all(time < t_end for time in t[:-1]), "every row before the last is before the end"
    for time, value in zip(t, y):
        assert value == pytest.approx(expected_y(time, rate, t_end), rel=1e-12, abs=1e-15), time
    assert y[-1] == pytest.approx(rate * t_end, rel=1e-12)


def _slave2() -> FMU2Slave:
    md = read_model_description(str(FMI2_FMU))
    fmu = FMU2Slave(
        guid=md.guid, unzipDirectory=extract(str(FMI2_FMU)), modelIdentifier=md.coSimulation.modelIdentifier
    )
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    return fmu


def test_fmi2_the_step_reaching_the_end_is_a_discard_with_terminated_and_the_time_reached():
    fmu = _slave2()
    vr_y = {v.name: v.valueReference for v in read_model_description(str(FMI2_FMU)).modelVariables}["y"]
    try:
        t = 0.0
        for _ in range(2):  # 0 -> 0.5 -> 1.0, before t_end_request = 1.25
            fmu.doStep(t, 0.5)
            t += 0.5
            assert not fmu.getBooleanStatus(fmi2Terminated)
        state = fmu.getFMUstate()
        with pytest.raises(FMICallException) as discard:
            fmu.doStep(t, 0.5)
        assert discard.value.status == fmi2Discard
        assert fmu.getBooleanStatus(fmi2Terminated)
        assert fmu.getRealStatus(fmi2LastSuccessfulTime) == 1.25
        assert fmu.getReal([vr_y]) == [1.25]
        with pytest.raises(FMICallException):  # the FMU has ended: no step follows
            fmu.doStep(1.25, 0.5)
        # a state from before the end steps on as before, to the end again
        fmu.setFMUstate(state)
        assert not fmu.getBooleanStatus(fmi2Terminated)
        fmu.doStep(1.0, 0.125)
        assert fmu.getReal([vr_y]) == [1.125]
        with pytest.raises(FMICallException):
            fmu.doStep(1.125, 0.5)
        assert fmu.getRealStatus(fmi2LastSuccessfulTime) == 1.25
        fmu.freeFMUstate(state)
        fmu.terminate()
    finally:
        fmu.freeInstance()


def test_fmi3_do_step_sets_terminate_simulation_and_last_successful_time():
    md = read_model_description(str(FMI3_FMU))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    fmu = FMU3Slave(
        guid=md.guid, unzipDirectory=extract(str(FMI3_FMU)), modelIdentifier=md.coSimulation.modelIdentifier
    )
    fmu.instantiate()
    fmu.setFloat64([vr["t_end_request"]], [0.7])
    fmu.enterInitializationMode(startTime=0.0)
    fmu.exitInitializationMode()
    try:
        _, terminate, early, last = fmu.doStep(0.0, 0.5)
        assert (terminate, early, last) == (False, False, 0.5)
        _, terminate, early, last = fmu.doStep(0.5, 0.5)
        assert (terminate, early, last) == (True, False, 0.7)
        assert fmu.getFloat64([vr["y"]]) == [0.7]
        with pytest.raises(FMICallException):
            fmu.doStep(0.7, 0.5)
        fmu.terminate()
    finally:
        fmu.freeInstance()
