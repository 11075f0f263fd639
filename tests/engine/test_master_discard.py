"""A discard without termination: the FMU cannot take a step (fmi2Discard / fmi3Discard, the FMU not
ending the simulation). The standard (FMI 2.0 section 4.2.3, FMI 3.0 section 4.2.1) lets the
importer take the interval in shorter steps where the FMU can take variable steps
(canHandleVariableCommunicationStepSize): the master does, in both engines (python_loop.step_failed;
the compiled loop stops at the step, the Python loop takes it again and runs the rest of that
period, then the compiled loop goes on), halving the piece while the FMU discards it; at
SHORTEST_PIECE of the step it gives up with a clear error.

TestCounter with max_step discards every step longer than it (nothing changed, still at t): a
communication step of 10 ms with max_step = 4 ms is taken as four pieces of 2.5 ms (5 ms is
discarded, 2.5 ms is not), so n_steps, h_last and the exact integral x = x0 + gain * u * t are known
beforehand.
"""

from __future__ import annotations

import numpy as np
import pytest

import cosim.engine.native_loop as native
from cosim.api import master_for
from cosim.engine.master import CosimError
from cosim.engine.python_loop import SHORTEST_PIECE
from cosim.model.system import load_system
from helpers import fmu_path
from helpers.systems import write_system

ENGINES = ["python"] + (["native"] if native.library() is not None else [])
STEP, STOP, GAIN, U = 0.01, 0.2, 3.0, 0.5


def counter_system(tmp_path, fmi: str, max_step: float):
    fmu = fmu_path("TestCounter" if fmi == "fmi2" else "fmi3/TestCounter")
    body = (
        f'\n[[instance]]\nname = "c"\nfmu = "{fmu}"\nstep = {STEP!r}\n'
        f"parameters = {{ max_step = {max_step!r}, gain = {GAIN!r}, u = {U!r} }}\n"
        # a second instance that never discards, stepped beside it: its steps are untouched
        f'\n[[instance]]\nname = "d"\nfmu = "{fmu}"\nstep = {STEP!r}\nparameters = {{ gain = {GAIN!r}, u = {U!r} }}\n'
    )
    path = write_system(
        tmp_path,
        body,
        stop_time=STOP,
        base_tick=STEP,
        record=["c.x", "c.n_steps", "c.h_last", "d.x", "d.n_steps"],
        interval=STEP,
        name=f"discard_{fmi}",
    )
    return load_system(path)


@pytest.mark.parametrize("fmi", ["fmi2", "fmi3"])
def test_a_discarded_step_is_taken_in_shorter_steps_on_either_engine(fmi, tmp_path):
    system = counter_system(tmp_path, fmi, 0.004)
    results = {e: master_for(system, engine=e).run() for e in ENGINES}
    python = results["python"]
    steps = np.arange(len(python.time))
    assert python.status == "complete" and len(python.time) == round(STOP / STEP) + 1
    assert np.array_equal(python["c.n_steps"], 4 * steps)  # each 10 ms step as four of 2.5 ms
    # the last piece of each step is the rest up to t + h: 2.5 ms but for rounding
    np.testing.assert_allclose(python["c.h_last"][1:], STEP / 4, rtol=1e-12, atol=0)
    np.testing.assert_allclose(python["c.x"], GAIN * U * python.time, rtol=1e-12, atol=1e-15)
    assert np.array_equal(python["d.n_steps"], steps)  # the other instance: one step each
    np.testing.assert_allclose(python["d.x"], python["c.x"], rtol=1e-12, atol=1e-15)
    assert python.summary["discard_retries"] == {"c": 4 * (len(steps) - 1)}
    for engine, result in results.items():
        assert result.status == "complete", engine
        assert all(np.array_equal(result[k], python[k]) for k in python.table), engine
        assert result.summary["discard_retries"] == python.summary["discard_retries"], engine


@pytest.mark.parametrize("engine", ENGINES)
def test_a_step_discarded_down_to_the_shortest_piece_is_a_clear_error(engine, tmp_path):
    too_short = STEP * SHORTEST_PIECE / 4
    with pytest.raises(CosimError) as failure:
        master_for(counter_system(tmp_path, "fmi2", too_short), engine=engine).run()
    message = str(failure.value)
    assert "instance 'c'" in message and "fmi2DoStep" in message and "at t = 0 s" in message
    assert "discarded it and every shorter step" in message
    assert "longer than max_step" in message  # the FMU's own line, quoted
    assert failure.value.result.status == "failed"
