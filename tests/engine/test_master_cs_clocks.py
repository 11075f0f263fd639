"""Clocks in FMI 3.0 Co-Simulation in the master (cosim/fmi/fmi3_cs_clocks.py), on TestCsClocks
(models_src/TestCsClocks/variables.toml): its output clock alarm_clock, which the FMU ticks itself at
k*T_alarm; its constant input clock sample_clock, every 0.375 s from the start, sampling the input u;
its triggered input clock trigger_clock, adding up its clocked input trigger_u; and its fixed,
tunable, changing and countdown input clocks, whose intervals the FMU tells (fmi3GetIntervalDecimal),
each counting its activations.

Expected, derived here from those definitions and the master's documented rules, not from the
master: a Clock's recorded value is the number of its activations handled so far (an output clock's
include the ticks of the step ending at the row, an input clock's exclude an activation at the row's
time, handled by the next step after the inputs of that time are set); an input value is held over
the step it was set for; a connection from an output clock activates the input clock at the first
communication point at or after the tick. Instance ``a`` ticks, ``b`` (never ticking: T_alarm far
beyond the stop) is driven by a's clock, a's alarm_time (its clocked input) and a's ramp (its u). The
times are binary fractions (0.125 s base tick) wherever the values are compared for equality.

fmpy's simulate_fmu (0.3.x) reads no clock and activates no input clock (nor does it keep clocked
outputs from Step Mode): what it runs of this FMU is the output clock the FMU ticks on its own, in
event mode with early return, and the master's rows equal its rows at the communication points.
The compiled loop calls back into the instance for what moves in Event Mode: both engines give the
same bits.
"""

from __future__ import annotations

import math
import re
import zipfile
from collections import deque
from ctypes import c_double, c_uint32
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description, simulate_fmu

import cosim.engine.native_loop as native
from cosim.api import master_for, run_system
from cosim.engine.master import CosimError
from cosim.fmi.fmi3_cs_clocks import ClockedInstance
from cosim.fmi.fmi3_scheduled import instance_for
from cosim.fmi.loading import LoadedSystem
from cosim.model.system import SystemFileError, load_system
from helpers import fmu_path

FMU = fmu_path("fmi3/TestCsClocks")
DT, STEP, STOP = 0.125, 0.25, 2.0  # s
SAMPLE_INTERVAL, RATE, TRIGGER_U_START = 0.375, 2.0, 1.0  # s, V/s, s: the FMU's (variables.toml)
RECORDED = [
    "a.alarm_clock",
    "a.alarm_count",
    "a.alarm_time",
    "a.ramp",
    "b.trigger_clock",
    "b.n_triggers",
    "b.trigger_sum",
    "b.sample_clock",
    "b.n_samples",
    "b.sampled",
    "a.n_fixed",
    "a.n_tunable",
    "a.n_changing",
    "a.n_countdown",
    "b.fixed_clock",
    "b.tunable_clock",
    "b.changing_clock",
    "b.countdown_clock",
]
# the FMU's (variables.toml): fixed_clock's interval and shift, tunable_clock's interval (no shift),
# changing_clock's first interval (its n-th is n times it), the countdowns' delay [s]
T_FIXED, SHIFT_FIXED, T_TUNABLE, T_CHANGING, COUNTDOWN_DELAY = 0.5, 0.125, 0.25, 0.125, 0.125


def time_based_ticks(stop: float = STOP) -> dict[str, list[float]]:
    """The activations before ``stop`` of the clocks whose times the FMU tells, from their
    definitions: fixed every T_FIXED from SHIFT_FIXED, tunable every T_TUNABLE from 0, changing's
    n-th at n(n+1)/2 T_CHANGING, a countdown COUNTDOWN_DELAY after sample_clock's 1st, 3rd, ...
    activation (at 2j * SAMPLE_INTERVAL)."""

    def below(times):
        return [t for t in times if t < stop]

    n = range(round(stop / min(T_FIXED, T_TUNABLE, T_CHANGING, SAMPLE_INTERVAL)) + 1)
    return {
        "fixed_clock": below(SHIFT_FIXED + j * T_FIXED for j in n),
        "tunable_clock": below(j * T_TUNABLE for j in n),
        "changing_clock": below(k * (k + 1) / 2 * T_CHANGING for k in n if k > 0),
        "countdown_clock": below(2 * j * SAMPLE_INTERVAL + COUNTDOWN_DELAY for j in n),
    }


OUTSIDE = "which is not active: outside its activation"  # TestCsClocks' line (logEvents) of such an access


class Capturing(LoadedSystem):
    """The master's loader, keeping the instances for the test to read after the run, each with its
    FMU's logging on and every line kept: TestCsClocks tells of an access to a clocked variable
    outside its clock's activation."""

    last: dict = {}

    def __init__(self, system):
        super().__init__(system)
        for li in self.instances.values():
            li.log = deque()
            assert li.dll.fmi3SetDebugLogging(li.component, True, 0, None) == 0
        Capturing.last = dict(self.instances)


def system_text(t_alarm: float, triggers: list[float], extra: str = "", base_tick: float = DT) -> str:
    return f"""name = "cs_clocks"
stop_time = {STOP!r}
base_tick = {base_tick!r}

[[instance]]
name = "a"
fmu = "{FMU}"
step = {STEP!r}
parameters = {{ T_alarm = {t_alarm!r} }}

[[instance]]
name = "b"
fmu = "{FMU}"
step = {STEP!r}
parameters = {{ T_alarm = 1000.0 }}
clock_triggers = {{ trigger_clock = {triggers!r} }}

[[connection]]
from = "a.alarm_clock"
to = "b.trigger_clock"

[[connection]]
from = "a.alarm_time"
to = "b.trigger_u"

[[connection]]
from = "a.ramp"
to = "b.u"
{extra}
[record]
interval = {STEP!r}
variables = {RECORDED!r}
""".replace("'", '"')


def run(tmp_path, t_alarm: float, triggers: list[float], engine: str = "python"):
    path = tmp_path / f"cs_clocks_{engine}.toml"
    path.write_text(system_text(t_alarm, triggers))
    master = master_for(load_system(path), engine=engine)
    master.loader = Capturing
    result = master.run()
    return result, Capturing.last, master


def expected(t_alarm: float, triggers: list[float]) -> dict[str, np.ndarray]:
    """Every recorded column from the definitions (module doc), at the rows n*STEP."""
    rows = np.arange(round(STOP / STEP) + 1) * STEP
    ticks = [k * t_alarm for k in range(1, math.floor(STOP / t_alarm) + 2) if k * t_alarm <= STOP]
    count = np.array([sum(tk <= t for tk in ticks) for t in rows])
    points = rows[1:][count[1:] > count[:-1]]  # a's points where its count moved: b activated there
    activations = sorted(set(points) | set(triggers))

    def given_at(tau: float) -> float:  # b's trigger_u: a's alarm_time at b's last point at or before tau
        last = np.flatnonzero(rows <= tau)[-1]
        return count[last] * t_alarm

    samples = [j * SAMPLE_INTERVAL for j in range(math.floor(STOP / SAMPLE_INTERVAL) + 1)]

    def sample_value(s: float) -> float:  # u held over b's step: a's ramp at the step's start
        return RATE * (math.floor(s / STEP) * STEP)

    def before(times, t):
        return [x for x in times if x < t]

    told = {clock: np.array([len(before(ts, t)) for t in rows]) for clock, ts in time_based_ticks().items()}
    return {
        **{f"a.n_{clock.removesuffix('_clock')}": counts for clock, counts in told.items()},
        **{f"b.{clock}": counts for clock, counts in told.items()},
        "a.alarm_clock": count,
        "a.alarm_count": count,
        "a.alarm_time": count * t_alarm,
        "a.ramp": RATE * rows,
        "b.trigger_clock": np.array([len(before(activations, t)) for t in rows]),
        "b.n_triggers": np.array([len(before(activations, t)) for t in rows]),
        "b.trigger_sum": np.array([sum(given_at(x) for x in before(activations, t)) for t in rows]),
        "b.sample_clock": np.array([len(before(samples, t)) for t in rows]),
        "b.n_samples": np.array([len(before(samples, t)) for t in rows]),
        "b.sampled": np.array([sample_value(before(samples, t)[-1]) if before(samples, t) else 0.0 for t in rows]),
    }


@pytest.fixture(scope="module")
def on_the_grid(tmp_path_factory):
    """a ticks at every communication point (T_alarm = STEP); b is also triggered inside a step
    (0.625 s) and at a point where a ticks too (1.0 s: one activation)."""
    triggers = [0.625, 1.0, 1.875]
    return run(tmp_path_factory.mktemp("grid"), STEP, triggers, engine="python"), triggers


def test_the_instances_have_clocks(on_the_grid):
    (result, instances, _), _ = on_the_grid
    assert result.status == "complete"
    assert all(isinstance(li, ClockedInstance) for li in instances.values())
    assert result.table["a.alarm_clock"].dtype == np.int64  # a count


def test_no_clocked_variable_is_touched_outside_its_clocks_activation(on_the_grid, tmp_path):
    """Not in Step Mode, nor in an Event Mode where its clock is not active, by either loop; the
    FMU does tell of such an access (here a get of alarm_time in Step Mode, made on purpose)."""
    (_, instances, _), _ = on_the_grid
    compiled = run(tmp_path, STEP, [0.625], engine="native")[1] if native.library() is not None else {}
    for name, li in [*instances.items(), *compiled.items()]:
        assert li.log_count > 0  # logging was on: the FMU's events
        assert not [line for line in li.log if OUTSIDE in line.message], name
    unzipped = extract(str(FMU), unzipdir=str(tmp_path / "probe"))
    li = instance_for("probe", unzipped, read_model_description(FMU), None, base_tick=DT)
    try:
        assert li.dll.fmi3SetDebugLogging(li.component, True, 0, None) == 0
        li.setup_and_enter_initialization(1.0)
        li.exit_initialization()
        vr = (c_uint32 * 1)(li.value_reference("alarm_time"))
        assert li._plain["GetReal"](li.component, vr, 1, (c_double * 1)()) == 0
        assert [line for line in li.log if OUTSIDE in line.message]
    finally:
        li.free()


def test_every_column_is_the_closed_form(on_the_grid):
    (result, _, _), triggers = on_the_grid
    want = expected(STEP, triggers)
    assert np.array_equal(result.time, np.arange(len(result.time)) * STEP)
    for name, values in want.items():
        assert np.array_equal(result[name], values), (name, result[name], values)


def test_activation_times_are_exact_on_the_tick(on_the_grid):
    (_, instances, _), triggers = on_the_grid
    a, b = instances["a"], instances["b"]
    assert list(a.activations["alarm_clock"]) == [k * STEP for k in range(1, round(STOP / STEP) + 1)]
    # b: at every point a ticked (0.25 .. 1.75 s, before the stop) and at the triggers (1.0 s once)
    points = [k * STEP for k in range(1, round(STOP / STEP))]
    assert list(b.activations["trigger_clock"]) == sorted(set(points) | set(triggers))
    samples = [j * SAMPLE_INTERVAL for j in range(math.floor(STOP / SAMPLE_INTERVAL) + 1) if j * SAMPLE_INTERVAL < STOP]
    assert list(a.activations["sample_clock"]) == list(b.activations["sample_clock"]) == samples
    assert list(b.activations["alarm_clock"]) == []
    for clock, times in time_based_ticks().items():  # both instances: the FMU's intervals, on the tick
        assert list(a.activations[clock]) == list(b.activations[clock]) == times, clock


def test_a_new_tunable_interval_spaces_the_ticks_from_the_latest_one_on(tmp_path):
    """T_tunable set to 0.375 s in Step Mode at 0.5 s: the event there (tunable_clock's own tick, of
    the old interval) tells the new interval, and the ticks go on 0.375 s apart from 0.5 s."""
    new_interval, at = 0.375, 0.5
    unzipped = extract(str(FMU), unzipdir=str(tmp_path / "tunable"))
    li = instance_for("tunable", unzipped, read_model_description(FMU), None, base_tick=DT)
    try:
        li.setup_and_enter_initialization(STOP)
        li.exit_initialization()
        points = [k * DT for k in range(round(STOP / DT))]
        for t in points:
            if t == at:
                li.set_value("T_tunable", new_interval, t)
            assert li.do_step(li.component, t, DT) == 0, li.log_text()
        before = [j * T_TUNABLE for j in range(round(at / T_TUNABLE) + 1)]  # up to and with the one at 0.5 s
        after = [at + j * new_interval for j in range(1, 5) if at + j * new_interval < STOP]
        assert list(li.activations["tunable_clock"]) == before + after
    finally:
        li.free()


def test_an_interval_the_fmu_tells_off_the_base_tick_stops_the_run_naming_it(tmp_path):
    """T_changing = 0.1 s: the FMU tells changing_clock's first interval in Initialization Mode, and
    0.1 s is no whole number of 0.125 s ticks; T_fixed = 0.3 s, the same, at the fixed clock."""
    for parameter, value, clock, what in (
        ("T_changing", 0.1, "changing_clock", "next activation 0.1 s"),
        ("T_fixed", 0.3, "fixed_clock", "interval 0.3 s"),
    ):
        path = tmp_path / f"{parameter}.toml"
        path.write_text(system_text(STEP, []).replace("T_alarm = 1000.0", f"T_alarm = 1000.0, {parameter} = {value}"))
        for engine in ("python", "native") if native.library() is not None else ("python",):
            with pytest.raises(CosimError) as error:
                master_for(load_system(path), engine=engine).run()
            message = str(error.value)
            assert "stopped. instance 'b': fmi3GetIntervalDecimal (clock" in message, message
            assert f"clock {clock}'s {what} (from the start time), told by the FMU" in message, message
            assert "is not a whole multiple of base_tick = 0.125 s" in message, message


def test_an_output_clock_between_points_ticks_at_its_time_and_drives_the_next_point(tmp_path):
    """T_alarm = 0.3 s: a returns early at 0.3, 0.6, ... (each tick at its own time, k*T_alarm);
    b's trigger_clock is activated at the point after each, with a's alarm_time of that point."""
    result, instances, _ = run(tmp_path, 0.3, [])
    a = instances["a"]
    ticks = [k * 0.3 for k in range(1, 7)]
    assert list(a.activations["alarm_clock"]) == ticks
    assert a.events_summary()["early_returns"] == len(ticks) - 1  # 1.5 s is a point: the step's end
    want = expected(0.3, [])
    for name, values in want.items():
        np.testing.assert_allclose(result[name], values, rtol=0, atol=1e-12, err_msg=name)
    # b's activations: the point at or after each tick (the one after 1.8 s is the stop: none there)
    assert list(instances["b"].activations["trigger_clock"]) == [0.5, 0.75, 1.0, 1.25, 1.5]


ECHO_T_ALARM, ECHO_DELAY = 0.3125, 0.03125  # s: 5/16 and 1/32, on a base tick of ECHO_DELAY


def echo_run(tmp_path, engine: str):
    """a alone, ticking at k * ECHO_T_ALARM, in steps of STEP, each alarm starting echo_clock's
    countdown of ECHO_DELAY. The step's stretches end at its input clocks' ticks; three alarms lie
    inside one (0.3125 s in 0.25-0.375 s, 0.9375 s in 0.875-1 s, 1.5625 s in 1.5-1.625 s: early
    returns), and their echoes inside the rest of it."""
    path = tmp_path / f"echo_{engine}.toml"
    path.write_text(
        f'name = "echo"\nstop_time = {STOP!r}\nbase_tick = {ECHO_DELAY!r}\n\n[[instance]]\nname = "a"\n'
        f'fmu = "{FMU}"\nstep = {STEP!r}\n'
        f"parameters = {{ T_alarm = {ECHO_T_ALARM!r}, echo_delay = {ECHO_DELAY!r} }}\n\n"
        f'[record]\ninterval = {STEP!r}\nvariables = ["a.echo_clock", "a.n_echo", "a.alarm_count"]\n'
    )
    master = master_for(load_system(path), engine=engine)
    master.loader = Capturing
    return master.run(), Capturing.last["a"], master


@pytest.mark.parametrize("engine", ["python", "native"])
def test_a_tick_the_fmu_tells_at_an_early_return_is_activated_inside_the_same_step(engine, tmp_path):
    """FMI 3.0 section 4.1.3: an FMU may tell a countdown clock's next tick in the Event Mode of its
    own early return. The rest of that stretch then stops at the tick, Event Mode activates the
    clock there, and the step goes on (before, the master stepped past the tick and stopped the
    run); every echo at its exact time, the counts at the rows those before them."""
    if engine == "native" and native.library() is None:
        pytest.skip("the compiled loop is not built (make build)")
    result, a, master = echo_run(tmp_path, engine)
    assert result.status == "complete", result.error
    alarms = [k * ECHO_T_ALARM for k in range(1, 7)]
    echoes = [t + ECHO_DELAY for t in alarms]
    assert list(a.activations["alarm_clock"]) == alarms
    assert list(a.activations["echo_clock"]) == echoes
    assert a.events_summary()["early_returns"] == 3  # the three alarms inside a stretch (echo_run)
    rows = np.arange(round(STOP / STEP) + 1) * STEP
    counts = np.array([sum(t < row for t in echoes) for row in rows])
    assert np.array_equal(result["a.echo_clock"], counts) and np.array_equal(result["a.n_echo"], counts)
    if engine == "native":
        assert master.engine_used == "native"
        python = echo_run(tmp_path, "python")[0]
        for name in python.table:
            assert np.array_equal(result[name], python[name]), name


def test_the_output_clock_equals_fmpys_event_mode_run(tmp_path):
    """fmpy steps on to the next regular point after an early return, as the master does: its last
    row at each communication point is the master's."""
    path = tmp_path / "alone.toml"
    path.write_text(
        f'name = "alone"\nstop_time = {STOP!r}\nbase_tick = {DT!r}\n\n[[instance]]\nname = "a"\n'
        f'fmu = "{FMU}"\nstep = {STEP!r}\nparameters = {{ T_alarm = 0.3 }}\n\n'
        f'[record]\ninterval = {STEP!r}\nvariables = ["a.alarm_count", "a.alarm_time", "a.ramp"]\n'
    )
    result = master_for(load_system(path), engine="python").run()
    fmpy = simulate_fmu(
        str(FMU),
        stop_time=STOP,
        output_interval=STEP,
        output=["alarm_count", "alarm_time", "ramp"],
        start_values={"T_alarm": 0.3},
        use_event_mode=True,
        early_return_allowed=True,
    )
    _, last = np.unique(fmpy["time"][::-1], return_index=True)
    rows = fmpy[::-1][last]
    on_grid = rows[np.isin(rows["time"], result.time)]
    assert np.array_equal(on_grid["time"], result.time)
    assert len(rows) > len(on_grid)  # fmpy's rows at the early returns
    for name in ("alarm_count", "alarm_time", "ramp"):
        assert np.array_equal(result[f"a.{name}"], on_grid[name]), name


@pytest.mark.skipif(native.library() is None, reason="the compiled loop is not built")
@pytest.mark.parametrize("t_alarm", [STEP, 0.3])
def test_the_compiled_loop_gives_the_same_bits(t_alarm, tmp_path):
    """The compiled loop calls back into the instance for its step and for each transfer of a Clock
    or a clocked variable; everything else it moves itself."""
    python, instances, _ = run(tmp_path, t_alarm, [0.625], engine="python")
    compiled, native_instances, master = run(tmp_path, t_alarm, [0.625], engine="native")
    assert master.engine_used == "native" and compiled.status == "complete"
    for name in python.table:
        assert np.array_equal(compiled[name], python[name]), name
    for name in ("a", "b"):
        for clock, times in instances[name].activations.items():
            assert list(native_instances[name].activations[clock]) == list(times), (name, clock)


def test_a_lone_fmu_records_its_output_clock_by_default(tmp_path):
    """Over its default experiment (2 s in steps of 0.125 s, T_alarm = 0.25 s): every output, the
    output clock's count among them, ticking every second step."""
    result = run_system(FMU, report=False)
    ticks = np.floor(result.time / 0.25 + 1e-9).astype(np.int64)
    assert np.array_equal(result["TestCsClocks.alarm_clock"], ticks)
    assert np.array_equal(result["TestCsClocks.alarm_count"], ticks)


# ------------------------------------------------------------------------------ refused at load
def refused(tmp_path, text: str) -> str:
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(SystemFileError) as error:
        load_system(path)
    return str(error.value)


def test_what_the_master_cannot_do_with_clocks_is_named_at_load_in_one_pass(tmp_path):
    extra = (
        '\n[[connection]]\nfrom = "a.alarm_clock"\nto = "b.u"\n'
        '\n[[connection]]\nfrom = "a.alarm_count"\nto = "b.trigger_clock"\n'
        "\n[checkpoint]\ninterval = 0.5\n"
    )
    text = system_text(STEP, [0.3], extra).replace(
        "{ trigger_clock = [0.3] }", "{ trigger_clock = [0.3], sample_clock = [0.5] }"
    )
    text = text.replace("parameters = { T_alarm = 1000.0 }", "parameters = { T_alarm = 1000.0, trigger_clock = 1 }")
    message = refused(tmp_path, text)
    for part in (
        "'clock_triggers' 'trigger_clock': 0.3 s is not a whole multiple of base_tick = 0.125 s",  # off the tick
        "'clock_triggers' 'sample_clock': not a triggered input clock of TestCsClocks.fmu",
        "b.trigger_clock is a Clock (value 1): a clock is no parameter",
        "a.alarm_clock is Clock but b.u is Real: a Clock connects to a Clock only",
        "a.alarm_count is Integer but b.trigger_clock is Clock: a Clock connects to a Clock only",
        "checkpoint field 'interval': instance a has clocks in Co-Simulation, whose state in the master",
    ):
        assert part in message, (part, message)
    assert "Traceback" not in message


def test_a_constant_clock_off_the_base_tick_is_refused_naming_it(tmp_path):
    message = refused(tmp_path, system_text(STEP, [], base_tick=0.25))
    assert "instance[0] (a) clock sample_clock: its interval 0.375 s (TestCsClocks.fmu)" in message
    assert "not a whole multiple of base_tick = 0.25 s" in message
    assert "instance[1] (b) clock sample_clock" in message


def edited_fmu(tmp_path, *replacements: tuple[str, str]):
    """A copy of TestCsClocks.fmu whose modelDescription.xml has the replacements made."""
    tmp_path.mkdir(parents=True, exist_ok=True)
    copy = tmp_path / "TestCsClocks.fmu"
    with zipfile.ZipFile(FMU) as src, zipfile.ZipFile(copy, "w") as dst:
        for item in src.infolist():
            data = src.read(item.filename)
            if item.filename == "modelDescription.xml":
                text = data.decode()
                for old, new in replacements:
                    assert old in text, old
                    text = text.replace(old, new)
                data = text.encode()
            dst.writestr(item, data)
    return copy


def test_an_output_clock_that_is_not_triggered_is_refused_by_name(tmp_path):
    """FMI 3.0 section 2.2.9: an output clock's intervalVariability is triggered."""
    fmu = edited_fmu(
        tmp_path,
        (
            'causality="output" variability="discrete" intervalVariability="triggered"',
            'causality="output" variability="discrete" intervalVariability="countdown"',
        ),
    )
    text = system_text(STEP, []).replace(str(FMU), str(fmu))
    message = refused(tmp_path, text)
    assert "output clock alarm_clock is countdown: an output clock is triggered" in message


FIXED_CLOCK_XML = 'intervalVariability="fixed"'


def test_a_fixed_clock_with_an_interval_in_its_model_description_ticks_by_it(tmp_path):
    """FMI 3.0 section 2.2.9: a fixed clock with intervalDecimal ticks by it (the importer's to set,
    not the FMU's to tell): every 0.25 s from its shiftDecimal, whatever T_fixed says; one off the
    base tick is refused at load, naming it."""
    fmu = edited_fmu(tmp_path, (FIXED_CLOCK_XML, FIXED_CLOCK_XML + ' intervalDecimal="0.25" shiftDecimal="0.125"'))
    path = tmp_path / "xml_interval.toml"
    path.write_text(system_text(STEP, []).replace(str(FMU), str(fmu)))
    master = master_for(load_system(path), engine="python")
    master.loader = Capturing
    master.run()
    want = [0.125 + j * 0.25 for j in range(round(STOP / 0.25)) if 0.125 + j * 0.25 < STOP]
    assert list(Capturing.last["a"].activations["fixed_clock"]) == want
    off = edited_fmu(tmp_path / "off", (FIXED_CLOCK_XML, FIXED_CLOCK_XML + ' intervalDecimal="0.3"'))
    message = refused(tmp_path, system_text(STEP, []).replace(str(FMU), str(off)))
    assert "instance[0] (a) clock fixed_clock: its interval 0.3 s (TestCsClocks.fmu)" in message, message


def test_clocks_without_event_mode_are_refused(tmp_path):
    fmu = edited_fmu(tmp_path, ('hasEventMode="true"', 'hasEventMode="false"'))
    message = refused(tmp_path, system_text(STEP, []).replace(str(FMU), str(fmu)))
    clocks = "alarm_clock, sample_clock, trigger_clock, fixed_clock, tunable_clock, changing_clock, countdown_clock"
    clocks += ", echo_clock"
    assert f"it has Clocks ({clocks}) but no Co-Simulation event mode" in message


# ------------------------------------------------------------------------ fmugen's clock tables
TOML = Path(__file__).parents[2] / "models_src" / "TestCsClocks" / "variables.toml"


@pytest.mark.parametrize(
    "old, new, why",
    [
        (
            'name = "alarm_clock"\ncausality = "output"',
            'name = "alarm_clock"\ncausality = "output"\ninterval_variability = "countdown"',
            "or a triggered output clock (FMI 3.0 section 2.2.9)",
        ),
        ('interval_variability = "changing"', 'interval_variability = "sometimes"', "'sometimes': an input clock"),
        ('period = "T_fixed"', 'period = "u"', "period 'u' is not a fixed Real parameter"),
        ('period = "T_tunable"', 'period = "T_fixed"', "period 'T_fixed' is not a tunable Real parameter"),
        (
            'interval_variability = "countdown"',
            'interval_variability = "countdown"\nperiod = "T_fixed"',
            "a countdown clock has no period",
        ),
        (
            'period = "T_changing"',
            'period = "T_changing"\nshift = 0.125',
            "shift 0.125 is not a non-negative float of a periodic clock",
        ),
    ],
)
def test_fmugen_refuses_a_co_simulation_clock_table_it_cannot_build(tmp_path, old, new, why):
    from models_src.tools.fmugen import spec

    text = TOML.read_text()
    assert old in text, old
    (tmp_path / "variables.toml").write_text(text.replace(old, new, 1))
    with pytest.raises(spec.SpecError, match=re.escape(why)):
        spec.load_model(tmp_path)


def test_fmugen_reads_every_input_clock_kind_with_its_period():
    from models_src.tools.fmugen import spec

    clocks = {c.name: c for c in spec.load_model(TOML.parent).cs_clocks}
    assert {name: (c.kind, c.period, c.interval, c.shift) for name, c in clocks.items() if c.period} == {
        "fixed_clock": ("fixed", "T_fixed", T_FIXED, SHIFT_FIXED),
        "tunable_clock": ("tunable", "T_tunable", T_TUNABLE, 0.0),
        "changing_clock": ("changing", "T_changing", T_CHANGING, 0.0),
    }
    assert (clocks["countdown_clock"].kind, clocks["countdown_clock"].period) == ("countdown", None)
