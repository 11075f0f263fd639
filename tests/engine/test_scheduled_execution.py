"""The drive's loops as FMI 3.0 clocks: the Scheduled Execution drive (fmus/fmi3/scheduled/
Motor8526Drive.fmu) run by the master's scheduled-execution mode (cosim/fmi/fmi3_scheduled.py).

- It validates against the FMI 3.0 schema and fmpy's checks: three constant periodic input clocks
  with the intervals T_current, T_velocity, T_position and rate-monotonic priorities; each variable
  on one clock at most (section 5.2.1): the outputs on the current loop's, the inputs on none, and
  the outputs depend on the current loop's clock and the inputs it reads. An instance logs that it
  was instantiated for Scheduled Execution.
- On the pendulum scenario it equals the Co-Simulation drive to 1e-12 (measured: bitwise), every
  partition activated exactly at its clock's ticks (counted, and every time compared), the clocks of
  one instant in priority order; any order of them at one instant gives the same bits.
- Misuse: the Scheduled Execution rows of fmi3_states.h equal the standard's (section 5.2), every
  such function called in every state is fmi3OK inside its row and fmi3Error with a log line outside;
  what the build does not offer is refused with a line naming the function; an activation at no
  tick of its clock, repeated, skipping ticks or ahead of another clock's tick is refused, with a
  line, and changes nothing; a period parameter set away from its clock's interval is refused.
- FMU states round-trip.
"""

from __future__ import annotations

import ctypes as C
import re
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi3 import FMU3ScheduledExecution, fmi3LogMessageCallback

from cosim.api import master_for
from cosim.fmi.base import ERROR, OK, FmuError
from cosim.fmi.description import scalar_view
from cosim.fmi.fmi3 import open_library3
from cosim.fmi.fmi3_scheduled import PROTOTYPES_SE, ScheduledInstance, Scheduler, input_clocks
from cosim.fmi.loading import LoadedSystem
from cosim.model.system import load_system
from helpers import FMUS, ROOT
from helpers.capabilities import build_of_fmu, refusal_line
from helpers.fmi3 import initialize_into, validated_fmi3_fmu

SE_FMU = FMUS / "fmi3" / "scheduled" / "Motor8526Drive.fmu"
CS_FMU = FMUS / "Motor8526Drive.fmu"
LAYER = ROOT / "models_src" / "common"
PERIODS = {"current_clock": "T_current", "velocity_clock": "T_velocity", "position_clock": "T_position"}
# the drive's [[clock]] tables: each variable on one clock at most (FMI 3.0 section 5.2.1 strongly
# recommends it), the outputs on the current loop's, which writes them all; the inputs on none (the
# drive takes them at the first activation after they were set, whichever loop's)
PARTITION_VARIABLES = {"current_clock": {"tau", "i", "i_ref", "u", "omega_m"}}
INPUTS = {"q_ref", "dq_ref", "ddq_ref", "tau_ff", "q_meas", "dq_meas"}
# what each partition reads of them: its outputs depend on those
PARTITION_READS = {"current_clock": {"tau_ff", "dq_meas"}}

INST, INIT, ACT, TERM, ERR = "Instantiated", "InitializationMode", "ClockActivationMode", "Terminated", "Error"
STATES = (INST, INIT, ACT, TERM, ERR)
# FMI 3.0 section 5.2 and 2.2.9 (the functions Co-Simulation refuses), for the states these FMUs can
# be in: intervals and shifts of time-based clocks in Initialization and Clock Activation Mode.
SE_ALLOWED = {
    "fmi3ActivateModelPartition": {ACT},
    "fmi3GetIntervalDecimal": {INIT, ACT},
    "fmi3GetShiftDecimal": {INIT, ACT},
}
C_STATES = {
    "FMI3_INSTANTIATED": INST,
    "FMI3_INITIALIZATION_MODE": INIT,
    "FMI3_CLOCK_ACTIVATION_MODE": ACT,
    "FMI3_TERMINATED": TERM,
    "FMI3_ERROR": ERR,
}


# ----------------------------------------------------------------------------------- the binary
class SE:
    """The Scheduled Execution drive extracted and dlopened; every log line into ``log``."""

    def __init__(self):
        assert SE_FMU.exists(), f"{SE_FMU} was not built"
        self.md = read_model_description(str(SE_FMU))
        self.dir = extract(str(SE_FMU))
        self.dll = open_library3(Path(self.dir) / "binaries" / "x86_64-linux" / "Motor8526Drive.so")
        for name, (restype, argtypes) in PROTOTYPES_SE.items():
            getattr(self.dll, name).restype, getattr(self.dll, name).argtypes = restype, argtypes
        self.clocks = {c.name: c for c in input_clocks(self.dir)}
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.log: list[str] = []
        self.logger = fmi3LogMessageCallback(lambda env, status, category, message: self.log.append(message.decode()))

    def instantiate(self, name: str = "se"):
        c = self.dll.fmi3InstantiateScheduledExecution(
            name.encode(), self.md.instantiationToken.encode(), b"", False, False, None, self.logger, None, None, None
        )
        assert c, self.log[-3:]
        return c

    def set_reals(self, c, values: dict) -> int:
        vrs = (C.c_uint32 * len(values))(*(self.vr[n] for n in values))
        return self.dll.fmi3SetFloat64(c, vrs, len(values), (C.c_double * len(values))(*values.values()), len(values))

    def reals(self, c, names) -> list[float]:
        out = (C.c_double * len(names))()
        vrs = (C.c_uint32 * len(names))(*(self.vr[n] for n in names))
        assert self.dll.fmi3GetFloat64(c, vrs, len(names), out, len(names)) == OK, self.log[-3:]
        return list(out)

    def activate(self, c, clock: str, t: float) -> int:
        return self.dll.fmi3ActivateModelPartition(c, self.clocks[clock].vr, t)

    def initialized(self, name: str = "se"):
        c = self.instantiate(name)
        assert self.dll.fmi3EnterInitializationMode(c, False, 0.0, 0.0, False, 0.0) == OK
        assert self.dll.fmi3ExitInitializationMode(c) == OK, self.log[-3:]
        return c

    def messages_since(self, n: int) -> list[str]:
        return self.log[n:]


@pytest.fixture(scope="module")
def se():
    return SE()


OUTPUTS = ["tau", "i", "i_ref", "u", "omega_m"]


def drive_inputs(k: int) -> dict:
    """A swing in position mode seen through a rigid joint, as at communication point k (0.2 ms)."""
    t = 2e-4 * k
    return {
        "q_ref": 0.3 * np.sin(3.0 * t),
        "dq_ref": 0.9 * np.cos(3.0 * t),
        "ddq_ref": -2.7 * np.sin(3.0 * t),
        "tau_ff": 0.2 * np.sin(3.0 * t),
        "q_meas": 0.29 * np.sin(3.0 * t - 0.01),
        "dq_meas": 0.88 * np.cos(3.0 * t - 0.01),
    }


def run_standalone(se: SE, clocks: list, steps: int) -> np.ndarray:
    """The drive alone through the scheduler with `clocks` in that order at one instant; the outputs
    at every communication point."""
    inst = ScheduledInstance("alone", se.dir, se.md)
    inst.scheduler = Scheduler(inst, clocks)
    try:
        inst.setup_and_enter_initialization(1.0)
        inst.exit_initialization()
        rows = []
        for k in range(steps):
            assert se.set_reals(inst.component, drive_inputs(k)) == OK
            assert inst.scheduler.step(inst.component, 2e-4 * k, 2e-4) == OK, inst.log_text()
            rows.append(se.reals(inst.component, OUTPUTS))
        return np.array(rows)
    finally:
        inst.free()


# ------------------------------------------------------------------------------ model description
def test_the_scheduled_execution_fmu_validates_against_the_fmi3_schema():
    md, _, names = validated_fmi3_fmu(SE_FMU)
    assert {
        "binaries/x86_64-linux/Motor8526Drive.so",
        "sources/fmi3_scheduled.c",
        "sources/fmi3_clock_table.inc",
    } <= names
    assert md.find("ScheduledExecution") is not None and md.find("CoSimulation") is None


def test_three_constant_periodic_clocks_at_the_loop_periods_each_variable_on_one_clock_at_most(se):
    starts = {v.name: float(v.start) for v in se.md.modelVariables if v.name in PERIODS.values()}
    clocks = input_clocks(se.dir)
    assert [c.name for c in clocks] == list(PERIODS)  # priority order: the fastest loop first
    assert [c.priority for c in clocks] == [0, 1, 2]
    assert {c.name: c.interval for c in clocks} == {name: starts[p] for name, p in PERIODS.items()}
    assert {c.interval for c in clocks} == {5e-5, 2e-4, 1e-3} and all(c.shift == 0.0 for c in clocks)
    clocked: dict[str, set] = {}
    for v in se.md.modelVariables:
        if v.clocks:
            assert v.variability == "discrete" and v.causality in ("input", "output"), v.name
            for clock in v.clocks:  # fmpy gives the clock variables themselves
                clocked.setdefault(clock.name, set()).add(v.name)
    assert clocked == PARTITION_VARIABLES
    assert {v.name for v in se.md.modelVariables if v.causality == "input" and v.type != "Clock"} == INPUTS
    for output in se.md.outputs:
        knowns = {v.name for v in output.dependencies}
        assert knowns & (INPUTS | set(PERIODS)) == PARTITION_READS["current_clock"] | {"current_clock"}, knowns


def test_an_instance_logs_that_it_is_for_scheduled_execution(se):
    n = len(se.log)
    c = se.dll.fmi3InstantiateScheduledExecution(
        b"logged", se.md.instantiationToken.encode(), b"", False, True, None, se.logger, None, None, None
    )
    try:
        assert c and any(
            m.startswith("instantiated Motor8526Drive ") and m.endswith(" for Scheduled Execution")
            for m in se.messages_since(n)
        ), se.messages_since(n)
    finally:
        se.dll.fmi3FreeInstance(c)
    # the variables and their value references are the Co-Simulation FMU's
    cs3 = read_model_description(str(FMUS / "fmi3" / "Motor8526Drive.fmu"))
    assert scalar_view(se.md)[0].keys() == scalar_view(cs3)[0].keys()
    assert {v.name: v.valueReference for v in cs3.modelVariables} == {
        v.name: v.valueReference for v in se.md.modelVariables if v.type != "Clock"
    }


# ----------------------------------------------------------------------------- pendulum scenario
class Capturing(LoadedSystem):
    """The master's instances, kept for the test after the run (the master frees them)."""

    last: dict = {}

    def __init__(self, system):
        super().__init__(system)
        Capturing.last = dict(self.instances)
        drive = self.instances["drive"]
        if isinstance(drive, ScheduledInstance):  # every activation in order, (clock, time)
            activate, sequence = drive.scheduler.activate, []
            Capturing.sequence = sequence

            def recorded(component, vr, t):
                sequence.append((vr, t))
                return activate(component, vr, t)

            drive.scheduler.activate = recorded


def pendulum_system(tmp_path: Path, drive_fmu: Path):
    """cosim/mrobot/systems/pendulum.toml with the given drive FMU, recording every communication point."""
    text = (ROOT / "cosim" / "mrobot" / "systems" / "pendulum.toml").read_text()
    text = text.replace('path = "Motor8526Drive.fmu"', f'path = "{drive_fmu}"')
    # every communication point of the drive and the pendulum (the reference's are at 1 ms)
    text = text.replace("interval = 1e-3", "interval = 2e-4").replace('"ref.y", "ref.dy", ', "")
    assert '"drive.tau"' in text and "2e-4" in text
    path = tmp_path / f"pendulum_{drive_fmu.parent.name}.toml"
    path.write_text(text)
    return load_system(path)


def run_pendulum(tmp_path: Path, drive_fmu: Path):
    master = master_for(pendulum_system(tmp_path, drive_fmu), engine="python")
    master.loader = Capturing
    return master.run(), Capturing.last["drive"]


@pytest.fixture(scope="module")
def pendulum_runs(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("pendulum")
    cs, _ = run_pendulum(tmp, CS_FMU)
    se_result, se_drive = run_pendulum(tmp, SE_FMU)
    return cs, se_result, se_drive, list(Capturing.sequence)


def test_the_scheduled_execution_drive_equals_the_co_simulation_drive_on_the_pendulum(pendulum_runs):
    cs, se_result, _, _ = pendulum_runs
    assert se_result.status == cs.status == "complete"
    assert np.array_equal(se_result.time, cs.time) and len(cs.time) == 20001
    worst = {k: float(np.max(np.abs(se_result[k] - cs[k]))) for k in cs.table if k != "time"}
    assert max(worst.values()) <= 1e-12, worst
    # measured: bitwise (the partitions run the tick functions doStep runs, in the same arithmetic)
    assert all(np.array_equal(se_result[k], cs[k]) for k in worst), worst
    assert np.ptp(cs["pendulum.q"]) > 1.0  # the swing happened


def test_each_partition_is_activated_exactly_at_its_clock_ticks(pendulum_runs, se):
    cs, _, drive, sequence = pendulum_runs
    stop = cs.system.stop_time
    for clock in input_clocks(se.dir):
        times = np.frombuffer(drive.activations[clock.name], dtype=np.float64)
        n = round(stop / clock.interval)
        assert len(times) == n, (clock.name, len(times), n)  # 80000, 20000, 4000 in 4 s
        ticks = np.arange(n) * clock.interval
        assert np.max(np.abs(times - ticks)) <= 4 * np.spacing(stop), clock.name
        assert np.all(np.diff(times) > 0.0)
    # one instant's clocks in priority order: current, velocity, position
    order = {c.vr: c.priority for c in input_clocks(se.dir)}
    for (vr_a, t_a), (vr_b, t_b) in zip(sequence, sequence[1:]):
        assert t_b > t_a or (t_b == t_a and order[vr_b] > order[vr_a]), (vr_a, t_a, vr_b, t_b)
    assert len(sequence) == 80000 + 20000 + 4000


def test_any_order_of_the_clocks_of_one_instant_gives_the_same_bits(se):
    clocks = input_clocks(se.dir)
    by_priority = run_standalone(se, clocks, 100)
    reversed_ = run_standalone(se, clocks[::-1], 100)
    assert np.array_equal(by_priority, reversed_)
    assert np.ptp(by_priority[:, 0]) > 0.0


# ------------------------------------------------------------------------------------ state table
def se_c_table() -> dict[str, set[str]]:
    text = (LAYER / "fmi3_states.h").read_text()
    rows = {}
    for name, body in re.findall(r"#define SE_MASK_(fmi3\w+)\s+(\(?[\w |]+\)?)", text):
        rows[name] = {C_STATES[s.strip()] for s in body.strip("()").split("|")}
    return rows


def test_the_scheduled_execution_rows_are_the_standards():
    assert se_c_table() == SE_ALLOWED


def instance_in(se: SE, state: str):
    c = se.instantiate(state)
    initialize_into(se.dll, c, state, (ACT, TERM, ERR))
    if state == ERR:  # a back-EMF that overflows: the activation fails, the instance is in error
        assert se.set_reals(c, {"dq_meas": 1e308}) == OK
        assert se.activate(c, "current_clock", 0.0) == ERROR
        assert any("became inf" in m for m in se.log[-2:]), se.log[-2:]
    return c


def se_call(se: SE, function: str, c) -> int:
    clocks = (C.c_uint32 * 3)(*(clock.vr for clock in se.clocks.values()))
    values = (C.c_double * 3)()
    if function == "fmi3ActivateModelPartition":
        return se.activate(c, "current_clock", 0.0)
    if function == "fmi3GetIntervalDecimal":
        return se.dll.fmi3GetIntervalDecimal(C.c_void_p(c), clocks, C.c_size_t(3), values, (C.c_int * 3)())
    return se.dll.fmi3GetShiftDecimal(C.c_void_p(c), clocks, C.c_size_t(3), values)


@pytest.mark.parametrize("function", sorted(SE_ALLOWED))
@pytest.mark.parametrize("state", STATES)
def test_every_scheduled_execution_function_in_every_state(se, function, state):
    for name in ("fmi3GetIntervalDecimal", "fmi3GetShiftDecimal"):
        getattr(se.dll, name).restype = C.c_int
    c = instance_in(se, state)
    try:
        n = len(se.log)
        status = se_call(se, function, c)
        if state in SE_ALLOWED[function]:
            assert status == OK, se.log[-3:]
        else:
            assert status == ERROR
            assert any(m.startswith(f"{function} may not be called in ") for m in se.messages_since(n)), se.log[-3:]
    finally:
        se.dll.fmi3FreeInstance(c)


def test_intervals_and_shifts_are_the_clocks_own(se):
    c = se.initialized()
    try:
        clocks = list(se.clocks.values())
        vrs = (C.c_uint32 * 3)(*(clock.vr for clock in clocks))
        intervals, qualifiers, shifts = (C.c_double * 3)(), (C.c_int * 3)(), (C.c_double * 3)()
        se.dll.fmi3GetIntervalDecimal.restype = se.dll.fmi3GetShiftDecimal.restype = C.c_int
        assert se.dll.fmi3GetIntervalDecimal(C.c_void_p(c), vrs, C.c_size_t(3), intervals, qualifiers) == OK
        assert list(intervals) == [clock.interval for clock in clocks]
        assert list(qualifiers) == [1] * 3  # fmi3IntervalUnchanged: a constant clock's interval
        assert se.dll.fmi3GetShiftDecimal(C.c_void_p(c), vrs, C.c_size_t(3), shifts) == OK
        assert list(shifts) == [0.0] * 3
        n = len(se.log)
        bad = (C.c_uint32 * 1)(se.vr["tau"])
        assert se.dll.fmi3GetShiftDecimal(C.c_void_p(c), bad, C.c_size_t(1), shifts) == ERROR
        assert se.messages_since(n)[-1].startswith("fmi3GetShiftDecimal: value reference ")
    finally:
        se.dll.fmi3FreeInstance(c)


# functions this build refuses in every state, with arguments that would be fine otherwise
REFUSED_SE = {
    "fmi3DoStep": [C.c_double(0.0), C.c_double(2e-4), True, None, None, None, None],
    "fmi3SetClock": [None, 0, None],
    "fmi3GetClock": [None, 0, None],
    "fmi3SetIntervalDecimal": [None, 0, None],
    "fmi3SetIntervalFraction": [None, 0, None, None],
    "fmi3SetShiftDecimal": [None, 0, None],
    "fmi3SetShiftFraction": [None, 0, None, None],
    "fmi3GetIntervalFraction": [None, 0, None, None, None],
    "fmi3GetShiftFraction": [None, 0, None, None],
}


@pytest.mark.parametrize("function", sorted(REFUSED_SE))
def test_what_the_scheduled_execution_build_does_not_offer_is_refused_with_a_line(se, function):
    c = se.initialized()
    try:
        f = getattr(se.dll, function)
        f.restype = C.c_int
        n = len(se.log)
        assert f(C.c_void_p(c), *REFUSED_SE[function]) == ERROR
        # the line of fmugen's capability table for this build, from which its XML's flags come too
        assert refusal_line(build_of_fmu(SE_FMU), function) in se.messages_since(n), se.log[-3:]
    finally:
        se.dll.fmi3FreeInstance(c)


def test_co_simulation_instantiation_is_refused(se):
    n = len(se.log)
    assert not se.dll.fmi3InstantiateCoSimulation(
        b"cs", se.md.instantiationToken.encode(), b"", False, False, False, False, None, 0, None, se.logger, None
    )
    assert se.messages_since(n)[-1] == refusal_line(build_of_fmu(SE_FMU), "fmi3InstantiateCoSimulation")


# ------------------------------------------------------------------------------ bad activations
def test_bad_activations_are_refused_with_a_line_and_change_nothing(se):
    """Each refused activation leaves the instance as it was: run on, it computes what an instance
    never misused computes."""
    good, misused = se.initialized("good"), se.initialized("misused")
    Tc = se.clocks["current_clock"].interval
    try:
        for c in (good, misused):
            for name in ("current_clock", "velocity_clock", "position_clock"):
                assert se.activate(c, name, 0.0) == OK
            assert se.activate(c, "current_clock", Tc) == OK
        bad = [
            ("current_clock", 1.5 * Tc, "is no tick of the current loop"),
            ("current_clock", Tc, "it ran already"),
            ("current_clock", 3 * Tc, "ticks were left out"),
            ("velocity_clock", 3 * Tc, "is no tick of the velocity loop"),
            ("velocity_clock", 4 * Tc, "before the current loop's tick"),
            ("current_clock", float("nan"), "is not finite"),
        ]
        for clock, t, why in bad:
            n = len(se.log)
            assert se.activate(misused, clock, t) == ERROR, (clock, t)
            assert any(why in m and m.startswith("fmi3ActivateModelPartition: ") for m in se.messages_since(n)), (
                why,
                se.messages_since(n),
            )
        n = len(se.log)
        assert se.dll.fmi3ActivateModelPartition(misused, se.vr["tau"], 2 * Tc) == ERROR
        assert "is not an input clock" in se.messages_since(n)[-1]
        for c in (good, misused):
            for k in range(2, 40):
                assert se.set_reals(c, drive_inputs(k)) == OK
                for name, every in (("current_clock", 1), ("velocity_clock", 4), ("position_clock", 20)):
                    if k % every == 0:
                        assert se.activate(c, name, k * Tc) == OK, se.log[-2:]
        assert se.reals(misused, OUTPUTS) == se.reals(good, OUTPUTS)
    finally:
        se.dll.fmi3FreeInstance(good)
        se.dll.fmi3FreeInstance(misused)


def test_a_period_parameter_away_from_its_clocks_interval_is_refused(se):
    c = se.instantiate("period")
    try:
        assert se.set_reals(c, {"T_current": 1e-4}) == OK
        assert se.dll.fmi3EnterInitializationMode(c, False, 0.0, 0.0, False, 0.0) == OK
        n = len(se.log)
        assert se.dll.fmi3ExitInitializationMode(c) == ERROR
        assert se.messages_since(n)[-1].startswith("fmi3ExitInitializationMode: T_current = 0.0001 s is not allowed")
    finally:
        se.dll.fmi3FreeInstance(c)


def test_a_failed_activation_in_the_master_names_the_function(tmp_path):
    system = pendulum_system(tmp_path, SE_FMU)
    inst = ScheduledInstance(
        "drive",
        extract(str(SE_FMU)),
        system.fmus["Motor8526Drive"].md,
    )
    try:
        inst.setup_and_enter_initialization(1.0)
        inst.exit_initialization()
        assert inst.scheduler.step(inst.component, 0.0, 2e-4) == OK
        for ticks in inst.scheduler.ticks:  # a scheduler that would run the same ticks again
            ticks.index = 0
        status = inst.scheduler.step(inst.component, 0.0, 2e-4)
        assert status == ERROR and "it ran already" in inst.log_text()[-1]
        with pytest.raises(FmuError, match="fmi3ActivateModelPartition"):
            inst.fail("fmi2DoStep", 0.0, status, "step 0.0002 s")
    finally:
        inst.free()


# ------------------------------------------------------------------------------------ FMU states
def test_fmu_state_round_trip(se):
    c = se.initialized("state")
    Tc = se.clocks["current_clock"].interval

    def run(first: int, n: int) -> list[list[float]]:
        rows = []
        for k in range(first, first + n):
            assert se.set_reals(c, drive_inputs(k)) == OK
            for name, every in (("current_clock", 1), ("velocity_clock", 4), ("position_clock", 20)):
                if k % every == 0:
                    assert se.activate(c, name, k * Tc) == OK, se.log[-2:]
            rows.append(se.reals(c, OUTPUTS))
        return rows

    try:
        run(0, 50)
        state = C.c_void_p(None)
        assert se.dll.fmi3GetFMUState(c, C.byref(state)) == OK
        first = run(50, 50)
        assert se.dll.fmi3SetFMUState(c, state) == OK
        assert run(50, 50) == first
        assert se.dll.fmi3FreeFMUState(c, C.byref(state)) == OK
    finally:
        se.dll.fmi3FreeInstance(c)


# ------------------------------------------------------------------------- another importer, fmugen
def test_fmpys_scheduled_execution_api_runs_it_and_equals_the_masters_scheduler(se):
    """fmpy's FMU3ScheduledExecution, activating by hand (priority order), computes the bits the
    master's scheduler does."""
    fmu = FMU3ScheduledExecution(
        guid=se.md.instantiationToken,
        unzipDirectory=se.dir,
        modelIdentifier=se.md.scheduledExecution.modelIdentifier,
        instanceName="fmpy",
    )
    fmu.instantiate()
    try:
        fmu.enterInitializationMode(startTime=0.0)
        fmu.exitInitializationMode()
        rows = []
        for k in range(100):
            inputs = drive_inputs(k)
            fmu.setFloat64([se.vr[n] for n in inputs], list(inputs.values()))
            for j in range(4 * k, 4 * k + 4):  # the current ticks of the communication step
                for clock, every in (("current_clock", 1), ("velocity_clock", 4), ("position_clock", 20)):
                    if j % every == 0:
                        fmu.activateModelPartition(se.clocks[clock].vr, 2e-4 * k if j == 4 * k else j * 5e-5)
            rows.append(fmu.getFloat64([se.vr[n] for n in OUTPUTS]))
        assert np.array_equal(np.array(rows), run_standalone(se, input_clocks(se.dir), 100))
    finally:
        fmu.terminate()
        fmu.freeInstance()


CLOCK = {"name": "c", "period": "T", "priority": 0, "description": "a clock", "variables": ["u", "y"]}


@pytest.mark.parametrize(
    "change, why",
    [
        ({"period": "u"}, "is not a fixed Real parameter"),
        ({"variables": ["u", "nowhere"]}, "'nowhere' is not an input or output"),
        ({"variables": ["T"]}, "'T' is not an input or output"),
        ({"name": "u"}, "is not an identifier of its own"),
        ({"priority": -1}, "is not a non-negative integer"),
        ({"extra": 1}, "and may have"),
        ({"reads": ["y"]}, "reads: 'y' is not an input"),
        ({"reads": ["u"]}, "reads: 'u' is on a clock"),
    ],
)
def test_fmugen_refuses_a_clock_table_that_cannot_describe_a_partition(tmp_path, change, why):
    from models_src.tools.fmugen import pack, spec

    clock = {**CLOCK, **change}
    lines = clock_model(tmp_path, [clock])
    with pytest.raises(spec.SpecError, match=re.escape(why)):
        spec.load_model(tmp_path)
    (tmp_path / "variables.toml").write_text("\n".join(lines[: -len(clock) - 1]) + "\n")
    with pytest.raises(spec.SpecError, match="needs \\[\\[clock\\]\\] tables"):
        pack.generate3(tmp_path, tmp_path / "gen", "", scheduled=True)


def test_fmugen_refuses_a_variable_on_two_clocks(tmp_path):
    """FMI 3.0 section 5.2.1 strongly recommends one partition per variable."""
    from models_src.tools.fmugen import spec

    clock_model(tmp_path, [CLOCK, {**CLOCK, "name": "c2", "priority": 1, "variables": ["u"]}])
    with pytest.raises(spec.SpecError, match=re.escape("variables: 'u' is on clock c ")):
        spec.load_model(tmp_path)


def clock_model(tmp_path: Path, clocks: list[dict]) -> list[str]:
    """A model with a fixed period T, an input u and an output y, and the [[clock]] tables
    `clocks`, written to tmp_path/variables.toml; its lines."""
    lines = [
        "[model]",
        'name = "M"',
        'description = "d"',
        "[[variable]]",
        'name = "T"',
        'causality = "parameter"',
        'variability = "fixed"',
        'unit = "s"',
        "start = 1e-3",
        'description = "period"',
        "[[variable]]",
        'name = "u"',
        'causality = "input"',
        'unit = "1"',
        "start = 0.0",
        'description = "in"',
        "[[variable]]",
        'name = "y"',
        'causality = "output"',
        'unit = "1"',
        'description = "out"',
    ]
    for clock in clocks:
        lines += ["[[clock]]"] + [f"{k} = {v!r}".replace("'", '"') for k, v in clock.items()]
    (tmp_path / "variables.toml").write_text("\n".join(lines) + "\n")
    return lines
