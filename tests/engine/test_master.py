"""The master's scheduling on its own: which instance steps when, when values transfer, and the
refusal of a rate that is not a whole multiple of the base tick. Pure schedule tables first, then
the same facts read back from real FMUs (TestCounter reports every step it takes)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cosim.api import run_system
from cosim.model.schedule import build_schedule, dependency_order, schedule_for
from cosim.model.system import SystemFileError, load_system
from helpers.systems import connection, counter_instance, discrete_transfer_system, write_system

MS = 1e-3


# ------------------------------------------------------------------------------ pure schedule
def test_steppers_follow_integer_ticks_and_the_pattern_repeats():
    sch = build_schedule({"a": 2, "b": 3}, ["a", "b"], "gauss-seidel", has_inputs={"a", "b"}, has_outputs={"a", "b"})
    assert sch.period == 6
    expected = {0: ["a", "b"], 1: [], 2: ["a"], 3: ["b"], 4: ["a"], 5: []}
    for tick in range(60):  # ten periods: no drift, the pattern is periodic by construction
        assert sch.steppers_at(tick) == expected[tick % 6], tick
    assert sch.ops_at(0) == [("SET", "a"), ("STEP", "a"), ("GET", "a"), ("SET", "b"), ("STEP", "b"), ("GET", "b")]


def test_jacobi_reads_all_outputs_before_any_step():
    sch = build_schedule({"a": 1, "b": 1}, ["a", "b"], "jacobi", {"a", "b"}, {"a", "b"})
    assert sch.ops_at(5) == [("GET", "a"), ("GET", "b"), ("SET", "a"), ("SET", "b"), ("STEP", "a"), ("STEP", "b")]


def test_only_connected_instances_get_and_set():
    sch = build_schedule({"src": 1, "dst": 1}, ["src", "dst"], "gauss-seidel", {"dst"}, {"src"})
    assert sch.ops_at(0) == [("STEP", "src"), ("GET", "src"), ("SET", "dst"), ("STEP", "dst")]


def test_dependency_order_supervisor_drives_arm_whatever_the_file_order():
    edges = {("sup", "d1"), ("sup", "d2"), ("d1", "arm"), ("d2", "arm"), ("arm", "d1"), ("arm", "d2")}
    for names in (["arm", "d1", "d2", "sup"], ["d2", "arm", "sup", "d1"]):
        order = dependency_order(names, edges)
        assert order[0] == "sup" and order[-1] == "arm", order
    # a monitoring edge back to the supervisor closes one big loop nobody feeds: it is entered at
    # the slowest instance, the supervisor, and the arm still goes last
    steps = {"sup": 5, "d1": 1, "d2": 1, "arm": 1}
    assert dependency_order(["arm", "d1", "d2", "sup"], edges | {("arm", "sup")}, steps=steps) == [
        "sup",
        "d1",
        "d2",
        "arm",
    ]
    # a loop with no source: broken at the first instance in file order; an explicit order wins
    assert dependency_order(["x", "y"], {("x", "y"), ("y", "x")}) == ["x", "y"]
    assert dependency_order(["x", "y"], {("x", "y")}, explicit=["y", "x"]) == ["y", "x"]


def test_schedule_refuses_a_fractional_rate():
    with pytest.raises(ValueError, match="not a positive whole number of base ticks"):
        build_schedule({"a": 1.5}, ["a"], "jacobi", None, set(), set())


# ------------------------------------------------------------------------- with real FMUs
def _ramp_into_counter(tmp_path, algorithm: str):
    """a: x = 0.5 + t (u = 1 from c, a constant), every 2 ms; b reads a.x every 3 ms. (a has a
    connected input, so Gauss-Seidel hands on its outputs right after its step.)"""
    body = (
        counter_instance("c", 2 * MS, x0=1.0, gain=0.0)
        + counter_instance("a", 2 * MS, x0=0.5, gain=1.0)
        + counter_instance("b", 3 * MS, gain=2.0)
        + connection("c.x", "a.u")
        + connection("a.x", "b.u")
    )
    return write_system(
        tmp_path,
        body,
        stop_time=0.06,
        base_tick=MS,
        algorithm=algorithm,
        interval=3 * MS,
        record=["b.u_used", "b.t_end", "b.h_last", "b.n_steps", "b.y"],
        name=f"ramp_{algorithm}",
    )


def test_each_instance_steps_at_its_own_rate_on_exact_tick_times(tmp_path):
    body = counter_instance("a", 2 * MS) + counter_instance("b", 3 * MS) + counter_instance("c", 6 * MS)
    path = write_system(
        tmp_path,
        body,
        stop_time=0.6,
        base_tick=MS,
        interval=6 * MS,
        record=["a.n_steps", "b.n_steps", "c.n_steps", "a.t_end", "b.t_end", "c.h_last"],
    )
    r = run_system(load_system(path))
    t = r.time
    np.testing.assert_array_equal(r["a.n_steps"], np.round(t / (2 * MS)))
    np.testing.assert_array_equal(r["b.n_steps"], np.round(t / (3 * MS)))
    np.testing.assert_array_equal(r["c.n_steps"], np.round(t / (6 * MS)))
    # communication points are tick * base_tick, never an accumulated sum: the FMU's own t + h
    # lands on the sample time to rounding (1e-15 relative; a sum of 300 steps drifts ~1e-14)
    np.testing.assert_allclose(r["a.t_end"], t, rtol=1e-15, atol=0)
    np.testing.assert_allclose(r["b.t_end"], t, rtol=1e-15, atol=0)
    assert np.all(r["c.h_last"][1:] == 6 * MS)


def test_jacobi_passes_the_sources_value_at_its_latest_point_not_after_the_step_start(tmp_path):
    r = run_system(load_system(_ramp_into_counter(tmp_path, "jacobi")))
    # row j: b's step that started at s = 3(j-1) ms used a.x at a's last point <= s
    s = np.arange(len(r.time) - 1) * 3
    a_point = (s // 2) * 2
    np.testing.assert_allclose(r["b.u_used"][1:], 0.5 + a_point * MS, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(r["b.h_last"][1:], 3 * MS)


def test_gauss_seidel_passes_the_value_the_source_just_published(tmp_path):
    r = run_system(load_system(_ramp_into_counter(tmp_path, "gauss-seidel")))
    # a goes first (b depends on it): at b's step start s, a has already stepped from its point
    # (s // 2) * 2 to 2 ms later and published x there
    s = np.arange(len(r.time) - 1) * 3
    np.testing.assert_allclose(r["b.u_used"][1:], 0.5 + ((s // 2) * 2 + 2) * MS, rtol=0, atol=1e-15)


def test_gauss_seidel_never_passes_a_value_from_beyond_the_targets_step(tmp_path):
    """A slow source (3 ms) feeding a fast target (1 ms), like the 1 kHz supervisor feeding the
    5 kHz drives: its new output, for 3 ms ahead, is passed on when time reaches it."""
    body = counter_instance("a", 3 * MS, x0=0.5, gain=1.0, u=1.0) + counter_instance("b", MS) + connection("a.x", "b.u")
    path = write_system(tmp_path, body, stop_time=0.06, base_tick=MS, interval=MS, record=["b.u_used"])
    system = load_system(path)
    sch = schedule_for(system)
    assert sch.ops_at(3) == [("GET", "a"), ("STEP", "a"), ("SET", "b"), ("STEP", "b")]
    assert sch.ops_at(1) == [("SET", "b"), ("STEP", "b")]
    r = run_system(system)
    s = np.arange(len(r.time) - 1)  # b's step start [ms] of row s + 1
    np.testing.assert_allclose(r["b.u_used"][1:], 0.5 + (s // 3) * 3 * MS, rtol=0, atol=1e-15)


def test_gauss_seidel_passes_a_pure_source_at_its_own_time(tmp_path):
    """A source with no input (a reference generator) at the target's rate: the target sees the
    source's value at the start of its step, as a sampling drive would, not one step early."""
    body = counter_instance("a", MS, x0=0.5, gain=1.0, u=1.0) + counter_instance("b", MS) + connection("a.x", "b.u")
    path = write_system(tmp_path, body, stop_time=0.02, base_tick=MS, interval=MS, record=["b.u_used"])
    r = run_system(load_system(path))
    np.testing.assert_allclose(r["b.u_used"][1:], 0.5 + r.time[:-1], rtol=0, atol=1e-15)


def test_initialization_passes_outputs_to_inputs_before_the_first_step(tmp_path):
    r = run_system(load_system(_ramp_into_counter(tmp_path, "jacobi")))
    # at t = 0, before any step: b's input is a's initial output, and b's feedthrough y = 2 u sees it
    assert r["b.u_used"][0] == 0.5
    assert r["b.y"][0] == 1.0
    assert r["b.n_steps"][0] == 0


def test_an_algebraic_chain_initializes_consistently_in_any_file_order(tmp_path):
    """c.u <- b.y <- b.u <- a.x: two feedthrough hops; the propagation passes settle them."""
    body = (
        counter_instance("c", MS, gain=3.0)
        + counter_instance("b", MS, gain=2.0)
        + counter_instance("a", MS, x0=0.25)
        + connection("b.y", "c.u", units="ignore")  # a rate (1/s) into a dimensionless input, on purpose
        + connection("a.x", "b.u")
    )
    path = write_system(tmp_path, body, stop_time=0.002, base_tick=MS, interval=MS, record=["c.y", "c.u_used", "b.y"])
    r = run_system(load_system(path))
    assert r["b.y"][0] == 0.5 and r["c.u_used"][0] == 0.5 and r["c.y"][0] == 1.5
    init = r.summary["initialization"]
    assert init["converged"] and init["passes"] == 2  # one pass propagates, the second confirms


@pytest.mark.parametrize("algorithm", ["jacobi", "gauss-seidel"])
def test_integer_and_boolean_values_transfer_like_reals(tmp_path, algorithm):
    """a's step counter (Integer) and a Boolean pass to b every 2 ms; b hands them on as k_out, b_out."""
    body = (
        counter_instance("a", 2 * MS, b_in=True)
        + counter_instance("b", 2 * MS)
        + connection("a.n_steps", "b.k_in")
        + connection("a.b_out", "b.b_in")
    )
    path = discrete_transfer_system(tmp_path, body, algorithm=algorithm, record=["a.n_steps", "b.k_out", "b.b_out"])
    r = run_system(load_system(path))
    n = r["a.n_steps"]
    assert r["b.b_out"].tolist() == [1.0] * len(n)  # initialization passed it on already
    # a is fed nothing, a pure source: b's step at row j-1 saw a's count then, in either algorithm
    np.testing.assert_array_equal(r["b.k_out"][1:], n[:-1])
    assert r["b.k_out"][0] == 0


def test_a_step_that_is_not_a_multiple_of_the_base_tick_is_refused_before_running(tmp_path):
    body = counter_instance("a", 2.5 * MS) + counter_instance("b", 2 * MS)
    path = write_system(tmp_path, body, stop_time=0.01, base_tick=MS, interval=2 * MS, record=["b.x"])
    with pytest.raises(SystemFileError) as info:
        load_system(path)
    (problem,) = info.value.problems
    assert path.name in problem and "instance[0] (a) field 'step'" in problem
    assert "0.0025" in problem and "base_tick = 0.001" in problem and "2.5 ticks" in problem


def test_step_override_is_validated_like_the_file(tmp_path):
    body = counter_instance("a", 2 * MS)
    path = write_system(tmp_path, body, stop_time=0.012, base_tick=MS, interval=2 * MS, record=["a.x"])
    assert load_system(path, {"steps": {"a": 4 * MS}, "record_interval": 4 * MS}).instances["a"].step_ticks == 4
    with pytest.raises(SystemFileError, match=r"field 'step': 0.0015 s is not a whole multiple"):
        load_system(path, {"steps": {"*": 1.5 * MS}})


def test_schedule_of_a_loaded_system_uses_dependency_order(tmp_path):
    body = counter_instance("b", MS) + counter_instance("a", MS) + connection("a.x", "b.u")
    path = write_system(tmp_path, body, stop_time=0.002, base_tick=MS, interval=MS, record=["b.x"])
    sch = schedule_for(load_system(path))
    assert sch.names == ("a", "b")
    assert math.isclose(sch.period, 1)
