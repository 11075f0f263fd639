"""The coupling estimate (cosim/engine/coupling.py, cosim/model/extrapolation.py): weights, defects, power
bonds, and whether the estimate tracks the true coupling error against the monolithic reference.
"""

from __future__ import annotations

import json
from fractions import Fraction

import numpy as np
import pytest

from analysis import coupling_check
from analysis.monolithic.reference import PROGRAM
from cosim.api import master_for
from cosim.engine.coupling import power_bonds
from cosim.model.extrapolation import mean_weights, newest_first_weights, point_weights
from cosim.model.system import load_system
from cosim.mrobot.scenarios import run_scenario
from helpers import ROOT, require_built
from helpers.systems import connection, counter_instance, write_system

MS = 1e-3


def test_weights_are_the_exact_polynomial_rounded_once():
    # linear through publications at ticks 0 and -5, mean over [0, 1]: the value at 0.5 -> w1 = 0.1
    assert mean_weights([0, -5], 1, 0, 1) == (0.1, 0.0)
    # quadratic through 0, -1, -2, mean over [0, 1]: L = (23/12, -16/12, 5/12) (Adams-Bashforth 3)
    assert mean_weights([0, -1, -2], 2, 0, 1) == newest_first_weights(
        [Fraction(23, 12), Fraction(-16, 12), Fraction(5, 12)]
    )
    assert mean_weights([0, -1, -2], 2, 0, 1) == (float(Fraction(11, 12)), float(Fraction(-5, 12)))
    # a source that has published for the step's end already: interpolation, -0.5 = the middle
    assert mean_weights([1, 0], 1, 0, 1) == (-0.5, 0.0)
    # one publication only: held
    assert mean_weights([0], 2, 0, 1) == (0.0, 0.0)
    # the line through -1 and -2 at 0 is 2 a - b
    assert point_weights([-1, -2], 1, 0) == (1.0, 0.0)


def _chain(tmp_path, extrapolation: str = "zoh", algorithm: str = "gauss-seidel"):
    """a integrates u = 1 (x_a = t); b reads x_a. b before a in the order, so b extrapolates."""
    body = counter_instance("b", MS, gain=0.0) + counter_instance("a", MS, gain=1.0, u=1.0) + connection("a.x", "b.u")
    path = write_system(
        tmp_path,
        body,
        stop_time=0.1,
        base_tick=MS,
        interval=MS,
        record=["a.x", "b.u"],
        algorithm=algorithm,
        extrapolation=extrapolation,
        name=f"chain_{extrapolation}",
    )
    return load_system(path)


@pytest.mark.parametrize("engine", ["python", "native"])
def test_the_defect_of_a_held_ramp_is_one_step_of_it(tmp_path, engine):
    """x_a = t held over b's step of 1 ms: at every step's end the held value is 1 ms behind."""
    system = _chain(tmp_path)
    result = master_for(system, engine=engine, coupling_estimate=True).run()
    c = result.summary["coupling"]["connections"]["a.x -> b.u"]
    assert c["steps"] == 99  # every step but the first, which has no previous one
    assert c["defect_max"] == pytest.approx(1e-3, rel=1e-9)
    assert c["defect_rms"] == pytest.approx(1e-3, rel=1e-9)


@pytest.mark.parametrize("extrapolation", ["linear", "quadratic"])
def test_a_ramp_extrapolated_has_no_defect_once_two_values_are_known(tmp_path, extrapolation):
    """A line is what linear (and quadratic) extrapolation reproduces. Only the second step has a
    defect: its prediction was made when a had published once (its initial value), so it held."""
    result = master_for(_chain(tmp_path, extrapolation), coupling_estimate=True).run()
    c = result.summary["coupling"]["connections"]["a.x -> b.u"]
    assert c["steps"] == 99 and c["defect_max"] == pytest.approx(1e-3, rel=1e-9)
    assert c["defect_rms"] == pytest.approx(1e-3 / np.sqrt(99), rel=1e-9)


def test_what_gauss_seidel_passes_for_the_same_step_has_no_defect():
    system = load_system(ROOT / "cosim" / "mrobot" / "systems" / "draw_m.toml", {"stop_time": 0.5})
    connections = master_for(system, coupling_estimate=True).run().summary["coupling"]["connections"]
    for k in (1, 2, 3):
        assert connections[f"drive{k}.tau -> arm.tau[{k}]"]["defect_max"] == 0.0
        assert connections[f"arm.dq[{k}] -> drive{k}.dq_meas"]["defect_max"] > 0.0


def test_power_bonds_are_found_by_their_units():
    system = load_system(ROOT / "cosim" / "mrobot" / "systems" / "draw_m.toml")
    bonds = power_bonds(system)
    assert [b["name"] for b in bonds] == [f"drive{k}.tau <-> arm.tau[{k}]" for k in (1, 2, 3)]
    assert bonds[0]["flow"] == (("arm", "dq[1]"), ("drive1", "dq_meas"))
    # the supervisor's torque feedforward (N.m) has no flow coming back: no bond
    assert not power_bonds(load_system(ROOT / "cosim" / "mrobot" / "systems" / "energy.toml"))


def test_the_energy_residual_shrinks_with_the_step():
    """Zero-order hold of the joint rate makes the residual first order in the step (up to the
    drive's 200 us velocity-loop period; beyond it the loop runs on an encoder held over several
    of its ticks, and the residual jumps: measured 3.4e-2 J at 400 us)."""
    residual = []
    for h in (2e-4, 1e-4):
        system = load_system(
            ROOT / "cosim" / "mrobot" / "systems" / "pendulum.toml",
            {"stop_time": 2.0, "base_tick": 1e-4, "steps": {"drive": h, "pendulum": h}, "record_interval": 2e-3},
        )
        bonds = master_for(system, coupling_estimate=True).run().summary["coupling"]["power_bonds"]
        bond = bonds["drive.tau <-> pendulum.tau"]
        assert bond["energy_delivered_J"] > 0.5
        residual.append(abs(bond["energy_residual_J"]))
    # measured: 1.44e-4 and 7.2e-5 J (1.3e-4 of the 1.09 J delivered at 0.2 ms)
    assert 1.7 < residual[0] / residual[1] < 2.3, residual


def test_no_estimate_when_switched_off_and_by_default_only_in_the_compiled_loop():
    system = load_system(ROOT / "cosim" / "mrobot" / "systems" / "pendulum.toml", {"stop_time": 0.2})
    m = master_for(system, coupling_estimate=False)
    result = m.run()
    assert result.summary["coupling"] == {"estimated": False} and m.state.history is None and result.coupling is None
    assert master_for(system, engine="native").run().summary["coupling"]["estimated"]
    assert not master_for(system, engine="python").run().summary["coupling"]["estimated"]


def test_the_scenario_writes_the_coupling_section_and_figure(tmp_path):
    _, summary = run_scenario("pendulum", tmp_path, {"stop_time": 1.0}, progress=False, video=False)
    written = json.loads((tmp_path / "summary.json").read_text())
    assert written["coupling"]["estimated"] and "pendulum.dq -> drive.dq_meas" in written["coupling"]["connections"]
    assert (tmp_path / "coupling_error.png").stat().st_size > 10_000
    assert "coupling_error.png" in summary["figures"]


def test_a_large_systems_figure_shows_its_largest_defects_and_says_so(tmp_path):
    """Of 60 connections (every tenth without steps), the figure shows the MOST_BARS of the largest
    maximum defect, in the system's order, and its axis says how many there are; its PNG is drawn."""
    from cosim.mrobot import plots
    from cosim.mrobot.plots.figures import MOST_BARS, shown_connections

    worst = [(k * 37) % 61 * 1e-5 for k in range(60)]  # distinct, not in order
    connections = {
        f"src{k}.y -> dst{k}.u": {"steps": 0 if k % 10 == 0 else 100, "defect_rms": d / 3, "defect_max": d}
        for k, d in enumerate(worst)
    }
    shown = shown_connections(connections)
    stepped = [n for n, c in connections.items() if c["steps"]]
    want = sorted(stepped, key=lambda n: -connections[n]["defect_max"])[:MOST_BARS]
    assert len(shown) == MOST_BARS and set(shown) == set(want)
    assert shown == [n for n in connections if n in shown]  # the system's order
    assert shown_connections(dict(list(connections.items())[:5])) == stepped[:4]  # few: all that stepped
    t = np.linspace(0.0, 1.0, 11)
    path = plots.coupling_error({"connections": connections}, (t, np.zeros((11, 0))), [], tmp_path / "c.png")
    assert path.stat().st_size > 10_000


def test_the_estimate_tracks_the_true_error_within_a_factor_of_three():
    """analysis/coupling_check.py's sweep (see its notes for what is compared), 1.5 s of draw_m."""
    require_built(PROGRAM)
    rows = coupling_check.sweep(1.5)
    ratios = np.array([[c["ratio"] for c in r["connections"].values()] for r in rows])
    # measured (3 s runs): 2.0 .. 2.3 at 0.1 ms (h / (h - 50 us) = 2), 0.95 .. 1.4 from 0.2 to
    # 1 ms, 0.81 .. 0.90 at 2 ms, where the co-simulation's own error starts to count
    assert np.all((ratios > 1 / coupling_check.FACTOR) & (ratios < coupling_check.FACTOR)), ratios
    true = np.array([[c["true_rms"] for c in r["connections"].values()] for r in rows])
    assert np.all(true[-1] > 10 * true[0])  # a sweep over more than a decade of true error
