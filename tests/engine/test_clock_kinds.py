"""Scheduled Execution with every input clock kind: TestClocks (models_src/TestClocks) run by the
master, its activation times against the ones derived here from the clock definitions alone."""

from __future__ import annotations

import numpy as np
import pytest
from fmpy import extract, read_model_description

from cosim.fmi.base import OK
from cosim.fmi.fmi3_scheduled import ScheduledInstance
from cosim.model.system import SystemFileError, load_system
from helpers import FMUS

FMU = FMUS / "fmi3" / "scheduled" / "TestClocks.fmu"
STOP, STEP = 2.0, 0.125
T_PERIODIC, T_TUNABLE, SHIFT_TUNABLE, T_CHANGING, DELAY, EVERY = 0.125, 0.25, 0.0625, 0.0625, 0.3125, 4
TRIGGERS = [0.3, 0.55, 1.0]


def expected() -> dict[str, list[float]]:
    """Every clock's activations in [0, STOP), from variables.toml's definitions."""
    periodic = [k * T_PERIODIC for k in range(round(STOP / T_PERIODIC))]
    changing, n, t = [], 1, T_CHANGING  # tick n is n*(n+1)/2 * T_changing
    while t < STOP:
        changing.append(t)
        n += 1
        t = n * (n + 1) / 2 * T_CHANGING
    return {
        "periodic_clock": periodic,
        "tunable_clock": list(np.arange(SHIFT_TUNABLE, STOP, T_TUNABLE)),
        "changing_clock": changing,
        "countdown_clock": [t + DELAY for t in periodic[::EVERY] if t + DELAY < STOP],
        "trigger_clock": TRIGGERS,
    }


def write_system(tmp_path, triggers: str) -> object:
    path = tmp_path / "clocks.toml"
    path.write_text(
        f'base_tick = 0.0125\nstop_time = {STOP}\n[[instance]]\nname = "c"\nfmu = "{FMU}"\nstep = {STEP}\n'
        f"clock_triggers = {triggers}\n"
    )
    return path


def test_every_clock_kind_is_activated_at_its_derived_times(tmp_path):
    system = load_system(write_system(tmp_path, "{ trigger_clock = [0.3, 0.55, 1.0] }"))
    spec = system.instances["c"]
    assert np.allclose(spec.clock_triggers["trigger_clock"], TRIGGERS, rtol=0, atol=1e-15)
    unzip_dir = extract(str(FMU))
    inst = ScheduledInstance("c", unzip_dir, read_model_description(str(FMU)), clock_triggers=spec.clock_triggers)
    try:
        inst.setup_and_enter_initialization(STOP)
        inst.exit_initialization()
        for k in range(round(STOP / STEP)):
            assert inst.fn["DoStep"](inst.component, k * STEP, STEP, 1) == OK, inst.log_text()
        for clock, times in expected().items():
            assert np.allclose(np.frombuffer(inst.activations[clock]), times, rtol=0, atol=1e-12), clock
    finally:
        inst.free()


def test_a_trigger_of_no_triggered_clock_is_a_system_file_error(tmp_path):
    with pytest.raises(SystemFileError, match="periodic_clock.*not a triggered input clock"):
        load_system(write_system(tmp_path, "{ periodic_clock = [0.5] }"))
