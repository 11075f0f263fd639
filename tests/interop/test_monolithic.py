"""The monolithic reference (analysis/monolithic): the FMUs' model code in one program without FMI.

Where the co-simulation has nothing to approximate, it must agree with the monolithic program
bit for bit: a single FMU at its own step, and the full draw_m system with every instance at the
monolithic step (then the master's Gauss-Seidel order passes every value on exactly as the
monolithic program does). Any difference there would be a difference in the model code, the
parameters or the data flow, not a coupling error, so the comparisons are exact.
"""

from __future__ import annotations

import numpy as np
import pytest

from analysis.monolithic.reference import PROGRAM, compare, fastest_rate, run_monolithic
from cosim.api import run_system
from cosim.model.system import load_system
from helpers import ROOT, require_built


@pytest.fixture(autouse=True)
def _monolithic_program_built(built_fmus):
    require_built(PROGRAM)


SYSTEMS = ROOT / "cosim" / "mrobot" / "systems"


def _exact(a: dict, b: dict) -> None:
    assert len(a["time"]) == len(b["time"])
    for k in b:
        assert np.array_equal(a[k], b[k]), (k, np.max(np.abs(a[k] - b[k])))


def test_a_single_fmu_is_the_same_program(tmp_path):
    system = load_system(SYSTEMS / "energy.toml", {"stop_time": 2.0})
    mono = run_monolithic(system, tmp_path)
    assert mono["status"] == 0 and mono["h"] == system.step_size("arm")
    _exact(run_system(system).table, mono["table"])


def test_draw_m_at_the_monolithic_step_everywhere_is_bit_identical():
    system = load_system(SYSTEMS / "draw_m.toml", {"stop_time": 1.0, "base_tick": 5e-5, "steps": {"*": 5e-5}})
    mono = run_monolithic(system)
    assert mono["h"] == 5e-5 == fastest_rate(system)  # the drive's current-loop period
    cosim = run_system(system).table
    _exact(cosim, mono["table"])
    err = compare(cosim, mono["table"], system)
    assert err["joint_error_max_rad"] == 0.0 and err["endpoint_error_max_m"] == 0.0


def test_draw_m_with_every_part_kept_at_its_own_rate_is_bit_identical():
    """Kept parts publish when time reaches them, as the master's late GET does: with h = the base
    tick and every part at its system-file step, the monolithic program is the co-simulation."""
    system = load_system(SYSTEMS / "draw_m.toml", {"stop_time": 1.0})
    mono = run_monolithic(system, h=system.base_tick, keep=tuple(system.instances))
    _exact(run_system(system).table, mono["table"])


def test_draw_m_default_rates_differ_from_the_reference_by_a_coupling_error():
    """At the default rates the co-simulation is close to, but not equal to, the reference."""
    system = load_system(SYSTEMS / "draw_m.toml", {"stop_time": 3.0})
    mono = run_monolithic(system)
    err = compare(run_system(system).table, mono["table"], system)
    # a bound, not the target: the measured error (about 8e-5 rad, from the 1 kHz reference hold)
    # is reported by the benchmark; this checks the comparison sees a real, small difference
    assert 0 < err["joint_error_max_rad"] < 1e-3
    assert 0 < err["endpoint_error_max_m"] < 1e-3
    # with the supervisor's references held at its own 1 kHz in the reference too, what is left is
    # the drive-arm coupling at 5 kHz instead of 20 kHz: measured 7e-8 rad; bound 1e-6 (14x)
    kept = compare(run_system(system).table, run_monolithic(system, keep=("sup",))["table"], system)
    assert 0 < kept["joint_error_max_rad"] < 1e-6


def test_a_refused_step_names_the_part_and_keeps_the_rows():
    system = load_system(SYSTEMS / "pendulum.toml", {"stop_time": 0.1})
    # an internal step so short that one step of 2.5e-5 s needs more sub-steps than a step may take
    too_fine = load_system(SYSTEMS / "pendulum.toml", {"stop_time": 0.1, "parameters": {"pendulum": {"h_int": 1e-13}}})
    mono = run_monolithic(too_fine, h=2.5e-5)
    assert mono["status"] > 1 and "part 'pendulum'" in mono["error"] and "sub-steps" in mono["error"]
    assert mono["rows"] == 1  # the initial row was recorded
    with pytest.raises(ValueError, match="stop early"):
        compare(run_system(system).table, mono["table"], system)
