"""Every shipped FMU's modelDescription.xml is one a user can read in any FMI tool, and it tells the truth.

Read: fmpy validates it clean; every variable has a description; every Real a unit that is defined
in UnitDefinitions; angles (and angular rates/accelerations) display in degrees.
True: ModelStructure declares exactly the dependencies the binary has, measured, not read: each
input and parameter is moved and we see which outputs follow it (see
``test_outputs_declare_exactly_their_direct_feedthrough`` for what a dependency is). And with those
declarations the shipped systems have no algebraic loop an importer would have to solve.
"""

from __future__ import annotations

import ctypes
import graphlib
import itertools
import math
from dataclasses import dataclass, field
from types import SimpleNamespace

import pytest
from fmpy import read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi3 import FMU3Model, FMU3Slave
from fmpy.validation import validate_fmu

from cosim.fmi.base import extracted
from cosim.fmi.description import _element_name, _size, scalar_view, start_values
from cosim.model.system import load_system
from helpers import FMUS, ROOT, fmu_path, model_names
from helpers.fmi3 import validated_fmi3_fmu
from helpers.fmu_harness import Slave

# the models with an FMI 2.0 FMU (fmus/<Model>.fmu); every model has an FMI 3.0 one
ALL_MODELS = model_names(fmi_version=2)
# FMI 3.0 only (FMI 3.0's own types): held to FMI 3.0's rules below
FMI3_ONLY_MODELS = sorted(set(model_names()) - set(ALL_MODELS))
# Test* FMUs exist only for the master's tests: they are held to the FMI rules and to their
# declared dependencies, not to the presentation rules of the MRobot FMUs
MODELS = [m for m in ALL_MODELS if not m.startswith("Test")]
SYSTEMS = sorted((ROOT / "cosim" / "mrobot" / "systems").glob("*.toml"))
DEG = 180.0 / math.pi
ANGLE_DISPLAY = {"rad": "deg", "rad/s": "deg/s", "rad/s2": "deg/s2"}


def _read(name: str):
    path = fmu_path(name)
    return name, path, read_model_description(str(path))


@pytest.fixture(scope="module", params=MODELS)
def model(request):
    return _read(request.param)


@pytest.fixture(scope="module", params=ALL_MODELS)
def any_model(request):
    return _read(request.param)


def test_fmpy_validate_is_clean(any_model):
    name, path, _ = any_model
    assert validate_fmu(str(path)) == [], f"fmpy validate {path.name}"


@pytest.mark.parametrize("name", FMI3_ONLY_MODELS)
def test_an_fmi3_only_fmu_validates_against_the_schema_and_fmpy(name):
    """A model with FMI 3.0's own types has no FMI 2.0 FMU; its FMI 3.0 one is valid XML of the
    standard's schema and clean in fmpy's checks (its dependencies: tests/test_types_fmu.py, which
    moves knowns of every type; cosim.fmu3's view of an FMU, used below, has FMI 2.0's four)."""
    validated_fmi3_fmu(FMUS / "fmi3" / f"{name}.fmu", f"{name} ")
    assert not (FMUS / f"{name}.fmu").exists()


def test_every_variable_has_a_description_and_reals_a_defined_unit(model):
    _, _, md = model
    defined = {u.name for u in md.unitDefinitions}
    missing = [v.name for v in md.modelVariables if not (v.description or "").strip()]
    assert not missing, f"variables without a description: {missing}"
    no_unit = [v.name for v in md.modelVariables if v.type == "Real" and not v.unit]
    assert not no_unit, f"Reals without a unit: {no_unit}"
    undefined = sorted({v.unit for v in md.modelVariables if v.type == "Real"} - defined)
    assert not undefined, f"units used but not in UnitDefinitions: {undefined}"
    for u in md.unitDefinitions:
        assert u.baseUnit is not None, f"unit {u.name} has no BaseUnit (SI exponents)"


def test_angles_display_in_degrees(model):
    _, _, md = model
    units = {u.name: u for u in md.unitDefinitions}
    for v in md.modelVariables:
        if v.type == "Real" and v.unit in ANGLE_DISPLAY:
            assert v.displayUnit == ANGLE_DISPLAY[v.unit], f"{v.name} [{v.unit}] displays as {v.displayUnit}"
    for unit, display in ANGLE_DISPLAY.items():
        if unit in units:
            factors = {d.name: d.factor for d in units[unit].displayUnits}
            assert factors.get(display) == pytest.approx(DEG, rel=1e-15), f"{unit} -> {display}"


def states_of(md) -> set[str]:
    """The continuous states: the variables a <Derivatives> entry is the derivative of."""
    return {u.variable.derivative.name for u in md.derivatives}


def test_model_structure_lists_outputs_and_initial_unknowns(any_model):
    """FMI 2.0 section 2.2.8: <Outputs> is every output, <Derivatives> every state derivative (only
    in a Model Exchange FMU), <InitialUnknowns> every output, calculated parameter, state and state
    derivative computed at initialization, all in index order; each depends on knowns only: inputs
    and (Outputs and Derivatives, in Model Exchange) continuous states, inputs and parameters at
    initialization."""
    _, _, md = any_model
    index = {v.name: k for k, v in enumerate(md.modelVariables)}
    states = states_of(md)
    outputs = [v.name for v in md.modelVariables if v.causality == "output"]
    assert [u.variable.name for u in md.outputs] == outputs
    derivatives = {u.variable.name for u in md.derivatives}
    initial = [
        v.name
        for v in md.modelVariables
        if (
            (v.causality == "output" or v.name in states or v.name in derivatives)
            and v.initial in (None, "approx", "calculated")
        )
        or v.causality == "calculatedParameter"
    ]
    assert [u.variable.name for u in md.initialUnknowns] == initial
    assert bool(md.derivatives) == (md.modelExchange is not None), "states exactly in a Model Exchange FMU"
    assert [index[u.variable.name] for u in md.derivatives] == sorted(index[u.variable.name] for u in md.derivatives)
    for unknowns, knowns in (
        (md.outputs, ("input",)),
        (md.derivatives, ("input",)),
        (md.initialUnknowns, ("input", "parameter")),
    ):
        for u in unknowns:
            deps = u.dependencies or []
            bad = [
                d.name
                for d in deps
                if d.causality not in knowns and not (d.name in states and unknowns is not md.initialUnknowns)
            ]
            assert not bad, f"{u.variable.name} depends on {bad}, which are not knowns here"
            assert [index[d.name] for d in deps] == sorted(index[d.name] for d in deps), (
                f"{u.variable.name}: dependencies not in ascending index order"
            )


# ------------------------------------------------------------------------------------ measurement
@dataclass(frozen=True)
class Point:
    """An operating point to measure at: a start time and values set in initialization mode.

    A dependency is structural: a known a term multiplies by a variable that happens to be zero
    at the start values (E_kin through the inertias at dq0 = 0, a signal's amplitude before it
    starts) is still a dependency. So each FMU is measured at its start values and at points
    where every such factor is nonzero, and the measured dependencies are the union."""

    start_time: float = 0.0
    values: dict = field(default_factory=dict)


POINTS = {
    "MRobotArm": [
        Point(),
        Point(
            values={
                "q0[1]": 0.3,
                "q0[2]": 0.7,
                "q0[3]": -0.4,
                "dq0[1]": 0.3,
                "dq0[2]": -0.2,
                "dq0[3]": 0.4,
                "tau[1]": 1.5,
                "tau[2]": -2.0,
                "tau[3]": 0.7,
            }
        ),
    ],
    # the third home pose is near a singular one (sigma_min 3e-4 m/rad): there rounding that moves
    # with q_home[1] would show in sigma_min (7e-14 relative elsewhere, 1e-10 there), which its
    # symmetry about the base axis keeps from depending on q_home[1]
    "MRobotSupervisor": [
        Point(),
        Point(values={"q_home[1]": 0.3, "q_home[2]": 0.9, "q_home[3]": -0.4}),
        Point(values={"q_home[1]": 0.3, "q_home[2]": 0.0028, "q_home[3]": -0.95}),
    ],
    "Motor8526Drive": [
        Point(),
        Point(values={"q_ref": 0.2, "dq_ref": 0.1, "tau_ff": 0.3, "q_meas": 0.1, "dq_meas": 0.5}),
    ],
    "Pendulum": [Point(), Point(values={"q0": 0.4, "dq0": 0.5, "tau": 0.2})],
    # the signal is evaluated at the start time: inside the smooth step, inside the sine, after the step
    "TestSignal": [
        Point(),
        Point(start_time=0.5),
        Point(start_time=0.3, values={"kind": 2}),
        Point(start_time=0.5, values={"kind": 0}),
    ],
    "TestCounter": [Point(), Point(start_time=0.5, values={"x0": 0.3, "u": 0.7, "gain": 2.0, "k_in": 3, "b_in": True})],
    "TestCrash": [Point(), Point(start_time=0.5, values={"u": 0.7})],
    "TestUnits": [
        Point(),
        Point(start_time=0.5, values={"angle_in": 0.3, "length_in": 0.2, "temperature_in": 300.0, "torque_in": 0.7}),
    ],
    # before its t_end_request (1.25 s)
    "TestTerminate": [Point(), Point(start_time=0.5, values={"rate": 2.0})],
    "TestBouncingBall": [Point(), Point(start_time=0.2, values={"h0": 2.0, "g": 3.7, "e": 0.5})],
}
# Loop periods must stay whole multiples of each other: they double and quadruple instead. So do the
# IK's tolerance, damping and damping threshold: a small move of theirs hides in a converged solution.
SCALED_PERTURBATION = {"T_current", "T_velocity", "T_position", "ik_tol", "ik_damping", "ik_sigma_min"}
RELATIVE_PERTURBATION = 1e-3
ROUNDING = 1e-12


class Probe:
    """An instance whose knowns are set and unknowns read by name, whatever their type."""

    def __init__(self, path, md, model_exchange: bool = False):
        self.slave = Slave(path, model_exchange=model_exchange)
        self.var = {v.name: v for v in md.modelVariables}

    def get(self, names) -> dict:
        out = {}
        for vtype, getter in (
            ("Real", self.slave.fmu.getReal),
            ("Integer", self.slave.fmu.getInteger),
            ("Boolean", self.slave.fmu.getBoolean),
        ):
            typed = [n for n in names if self.var[n].type == vtype]
            if typed:
                out.update(zip(typed, getter([self.var[n].valueReference for n in typed])))
        return out

    def set(self, name: str, value) -> None:
        var = self.var[name]
        setter = {
            "Real": self.slave.fmu.setReal,
            "Integer": self.slave.fmu.setInteger,
            "Boolean": self.slave.fmu.setBoolean,
        }[var.type]
        setter([var.valueReference], [value])


class StateProbe(Probe):
    """A Model Exchange instance: a continuous state is set through fmi2SetContinuousStates (the
    other elements of the vector as they are), a state derivative read through fmi2GetDerivatives."""

    def __init__(self, path, md):
        super().__init__(path, md, model_exchange=True)
        self.states = [u.variable.derivative.name for u in md.derivatives]
        self.derivatives = [u.variable.name for u in md.derivatives]

    def _vector(self, read) -> list[float]:
        x = (ctypes.c_double * len(self.states))()
        read(x, len(self.states))
        return list(x)

    def get(self, names) -> dict:
        dx = dict(zip(self.derivatives, self._vector(self.slave.fmu.getDerivatives)))
        out = super().get([n for n in names if n not in dx])
        return out | {n: dx[n] for n in names if n in dx}

    def set(self, name: str, value) -> None:
        if name not in self.states:
            return super().set(name, value)
        x = self._vector(self.slave.fmu.getContinuousStates)
        x[self.states.index(name)] = value
        self.slave.fmu.setContinuousStates((ctypes.c_double * len(x))(*x), len(x))


def _perturbed(var, base) -> list:
    """Two values unlike ``base`` that the variable's min/max still allow; small relative moves keep
    physical parameters physical (a link's inertias stay those of a rigid body). ``var``: an FMI 2.0
    scalar (cosim.fmi.description.scalar_view gives an FMI 3.0 element as one)."""
    if var.type == "Boolean":
        return [not base]
    if var.name in SCALED_PERTURBATION:
        return [2.0 * base, 4.0 * base]
    lo = -math.inf if var.min is None else float(var.min)
    hi = math.inf if var.max is None else float(var.max)
    values = []
    for k in (1, 2):
        step = k if var.type == "Integer" else k * RELATIVE_PERTURBATION * (abs(base) or 1.0)
        x = base + step if base + step <= hi else base - step
        values.append(type(base)(max(lo, x)))
    return values


@dataclass
class Moves:
    """unknown -> known -> [(change of the known, change of the unknown)] for every move seen."""

    seen: dict = field(default_factory=dict)

    def add(self, unknown: str, known: str, dv, dy) -> None:
        self.seen.setdefault(unknown, {}).setdefault(known, []).append((dv, dy))

    def knowns_of(self, unknown: str) -> set[str]:
        return set(self.seen.get(unknown, {}))


def _difference(a, b):
    return float(a) - float(b) if isinstance(a, (int, float)) and not isinstance(a, bool) else None


def _moved(before, after) -> bool:
    """Rounding of a term that does not depend on the known moves a Real by a few ulp (measured up
    to 2e-16 relative: the arm's E_kin and ddq under q0[1], about which the arm is symmetric); a
    dependency moves it by more than 1e-7 relative under a 1e-3 relative move of the known (the
    smallest measured: E_kin under I3yy). The threshold sits between, far from both."""
    if isinstance(before, float):
        return abs(after - before) > ROUNDING * max(abs(before), abs(after))
    return after != before


def _measure(probe: Probe, knowns: list, unknowns: list[str], moves: Moves) -> None:
    """Move each known to two other values and back; record every unknown that follows."""
    before = probe.get(unknowns)
    for var in knowns:
        base = probe.get([var.name])[var.name]
        for value in _perturbed(var, base):
            try:
                probe.set(var.name, value)
                after = probe.get(unknowns)
            except FMICallException as exc:
                raise AssertionError(
                    f"{var.name} = {value!r} (from {base!r}) was refused: {exc}; {probe.slave.errors()}"
                ) from None
            for name, y in after.items():
                if _moved(before[name], y):
                    moves.add(name, var.name, _difference(value, base), _difference(y, before[name]))
        probe.set(var.name, base)
        assert probe.get(unknowns) == before, f"restoring {var.name} did not restore the unknowns"


def _knowns(md, *, initialization: bool) -> list:
    """What an importer may set at that moment (String parameters name files; they are not perturbed)."""

    def settable(v):
        if v.type == "String":
            return False
        if v.causality == "input":
            return True
        return v.causality == "parameter" and (initialization or v.variability == "tunable")

    return [v for v in md.modelVariables if settable(v)]


def _start(probe: Probe, point: Point) -> None:
    probe.slave.fmu.setupExperiment(startTime=point.start_time)
    probe.slave.fmu.enterInitializationMode()
    for name, value in point.values.items():
        probe.set(name, value)


def measure_initial_unknowns(name, path, md) -> Moves:
    moves = Moves()
    unknowns = [u.variable.name for u in md.initialUnknowns if u.variable.type != "String"]
    for point in POINTS[name]:
        probe = Probe(path, md)
        try:
            _start(probe, point)
            _measure(probe, _knowns(md, initialization=True), unknowns, moves)
        finally:
            probe.slave.close()
    return moves


def measure_outputs(name, path, md) -> Moves:
    """At the communication point after initialization and after a step."""
    moves = Moves()
    outputs = [u.variable.name for u in md.outputs if u.variable.type != "String"]
    step = md.defaultExperiment.stepSize if md.defaultExperiment and md.defaultExperiment.stepSize else 1e-3
    for point in POINTS[name]:
        probe = Probe(path, md)
        try:
            _start(probe, point)
            probe.slave.fmu.exitInitializationMode()
            _measure(probe, _knowns(md, initialization=False), outputs, moves)
            probe.slave.fmu.doStep(point.start_time, float(step))
            _measure(probe, _knowns(md, initialization=False), outputs, moves)
        finally:
            probe.slave.close()
    return moves


def declared(unknowns, knowns: list) -> dict[str, dict[str, str]]:
    """unknown -> {known: dependenciesKind} over ``knowns`` (the variables that are knowns where the
    unknowns are measured); no dependencies attribute means every known (FMI 2.0)."""
    names = {v.name for v in knowns}
    out = {}
    for u in unknowns:
        if u.variable.type == "String":
            continue
        if u.dependencies is None:
            out[u.variable.name] = dict.fromkeys(names, "dependent")
        else:
            kinds = u.dependenciesKind or ["dependent"] * len(u.dependencies)
            out[u.variable.name] = {d.name: k for d, k in zip(u.dependencies, kinds) if d.name in names}
    return out


def _compare(declared_deps: dict, moves: Moves, where: str) -> None:
    """Both directions: a hidden dependency makes an importer order calls wrongly, a false one makes
    it see loops that are not there."""
    hidden = {u: sorted(moves.knowns_of(u) - set(d)) for u, d in declared_deps.items() if moves.knowns_of(u) - set(d)}
    false = {u: sorted(set(d) - moves.knowns_of(u)) for u, d in declared_deps.items() if set(d) - moves.knowns_of(u)}
    assert not hidden and not false, (
        f"{where} (fix them in variables.toml): unknowns that follow knowns they do not declare: {hidden}; "
        f"declared dependencies that move nothing at any operating point: {false}"
    )


def _check_kinds(declared_deps: dict, moves: Moves, where: str) -> None:
    """A known declared as a constant factor (y = c*v + rest) moves the unknown by the same c*dv at
    every operating point; rounding of a 1e-3 relative move allows ~1e-12 relative scatter of c."""
    for unknown, deps in declared_deps.items():
        for known, kind in deps.items():
            if kind != "constant":
                continue
            factors = [dy / dv for dv, dy in moves.seen[unknown][known]]
            assert factors == pytest.approx([factors[0]] * len(factors), rel=1e-9), (
                f"{where}: {unknown} is declared to depend on {known} by a constant factor, measured {factors}"
            )


def test_initial_unknowns_declare_exactly_what_initialization_computes_them_from(any_model):
    """<InitialUnknowns>: in initialization mode an importer sets inputs and parameters (the knowns,
    FMI 2.0 section 2.2.8: inputs and variables with initial = exact) and reads the outputs. Each
    known is moved and the unknowns read again without leaving initialization mode."""
    name, path, md = any_model
    moves = measure_initial_unknowns(name, path, md)
    deps = declared(md.initialUnknowns, _knowns(md, initialization=True))
    _compare(deps, moves, f"{name} InitialUnknowns")
    _check_kinds(deps, moves, f"{name} InitialUnknowns")


def test_outputs_declare_exactly_their_direct_feedthrough(any_model):
    """<Outputs> in Co-Simulation: what an output depends on "at Communication Points" (FMI 2.0
    section 2.2.8 and the schema's fmi2VariableDependency), the knowns being the inputs (a CS FMU
    exposes no states, and none of these declares an independent variable). So a dependency is
    direct feedthrough: an input set at a communication point changes the output read at that same
    point, with no fmi2DoStep in between. That is what an importer needs to order the calls of one
    communication point and to find algebraic loops. An input held over a step and seen in the
    outputs after it (the drive's torque after its current loop ran on the new reference) is not a
    dependency in this sense: the step itself breaks the loop, and FMI 2.0 has no element for it.

    Measured at the communication point right after initialization and after one step. Tunable
    parameters, which an importer may also set there, are moved too: FMI 2.0 lets no output declare
    a dependency on a parameter, so one that moved an output before the next step would be a
    feedthrough no importer could know of."""
    name, path, md = any_model
    moves = measure_outputs(name, path, md)
    deps = declared(md.outputs, _knowns(md, initialization=False))
    for output, inputs in MODEL_EXCHANGE_ONLY_FEEDTHROUGH.get(name, {}).items():
        assert set(inputs) <= set(deps[output]), f"{name}: {output} no longer declares {inputs}; update the list"
        deps[output] = {k: v for k, v in deps[output].items() if k not in inputs}
    _compare(deps, moves, f"{name} Outputs")
    _check_kinds(deps, moves, f"{name} Outputs")


# One <Outputs> serves both interfaces of an FMU that has both (FMI 2.0 has no per-interface list),
# so it declares the Model Exchange dependencies, measured exactly by the test below. Co-Simulation
# has all of them but these: a plant's acceleration there is that of the end of the last step,
# under the torque held over it, so a torque set at a communication point reaches it only at the
# next step. For a Co-Simulation importer the declaration is conservative (no shipped system
# connects ddq, so it adds no loop: test_shipped_systems_have_no_algebraic_loop).
MODEL_EXCHANGE_ONLY_FEEDTHROUGH = {
    "MRobotArm": {f"ddq[{k}]": [f"tau[{j}]" for j in (1, 2, 3)] for k in (1, 2, 3)},
    "Pendulum": {"ddq": ["tau"]},
}
ME_MODELS = [m for m in ALL_MODELS if read_model_description(str(fmu_path(m))).modelExchange is not None]


def measure_model_exchange(name, path, md) -> Moves:
    """In continuous-time mode after initialization at each operating point."""
    moves = Moves()
    unknowns = [u.variable.name for u in md.outputs + md.derivatives if u.variable.type != "String"]
    for point in POINTS[name]:
        probe = StateProbe(path, md)
        try:
            _start(probe, point)
            probe.slave.fmu.exitInitializationMode()
            probe.slave.fmu.newDiscreteStates()
            probe.slave.fmu.enterContinuousTimeMode()
            _measure(probe, model_exchange_knowns(md), unknowns, moves)
        finally:
            probe.slave.close()
    return moves


def model_exchange_knowns(md) -> list:
    """FMI 2.0 section 2.2.8: in continuous-time mode, the continuous inputs and the continuous states."""
    states = {u.variable.derivative.name for u in md.derivatives}
    return [
        v for v in md.modelVariables if v.name in states or (v.causality == "input" and v.variability == "continuous")
    ]


@pytest.mark.parametrize("name", ME_MODELS)
def test_outputs_and_derivatives_declare_exactly_their_model_exchange_dependencies(name):
    """<Outputs> and <Derivatives> in Model Exchange: each input and each continuous state is moved in
    continuous-time mode (the states through fmi2SetContinuousStates) and the outputs and the
    derivatives (through fmi2GetDerivatives) are read again at the same time instant."""
    _, path, md = _read(name)
    moves = measure_model_exchange(name, path, md)
    deps = declared(md.outputs + md.derivatives, model_exchange_knowns(md))
    _compare(deps, moves, f"{name} Model Exchange Outputs and Derivatives")
    _check_kinds(deps, moves, f"{name} Model Exchange Outputs and Derivatives")


# ------------------------------------------------------------------ FMI 3.0: parameters and time
# FMI 3.0 section 2.4.8: the knowns of <Output> and <ContinuousStateDerivative> are the inputs, the
# states, the parameters and the independent variable; a known left out is one the unknown's
# partial derivative is identically zero in. Each FMI 3.0 FMU is measured with its own binary:
# Model Exchange where it has it (every known is a known there, so the measurement is exact both
# ways), Co-Simulation otherwise.
FMI3 = {m: FMUS / "fmi3" / f"{m}.fmu" for m in ALL_MODELS}
ME3_MODELS = [m for m in ALL_MODELS if read_model_description(str(FMI3[m])).modelExchange is not None]
CS3_MODELS = [m for m in ALL_MODELS if m not in ME3_MODELS]
TIME = "time"
# Model Exchange operating points: time, continuous states (in state order), inputs; away from
# rest and from symmetric poses, so no factor of a term vanishes (two points, their union counts).
ME3_POINTS = {
    "MRobotArm": [
        (0.7, [0.3, 0.7, -0.4, 0.3, -0.2, 0.4], {"tau[1]": 1.5, "tau[2]": -2.0, "tau[3]": 0.7}),
        (2.5, [-0.6, 1.1, 0.5, -0.4, 0.9, -0.3], {"tau[1]": -0.5, "tau[2]": 1.0, "tau[3]": -1.2}),
    ],
    "Pendulum": [(0.7, [0.4, 0.5], {"tau": 0.2}), (2.5, [-1.2, -0.8], {"tau": -0.1})],
    # in flight, away from the ground and the kick (no event between the probes)
    "TestBouncingBall": [(0.3, [0.6, -1.5], {}), (2.5, [1.2, 2.0], {})],
}
# Co-Simulation runs: start values set before initialization (FMI 2.0 scalar names), start time and
# the communication steps after it; the outputs are compared at every communication point. The
# supervisor's points lie in each phase of its plan (approach, dwell, letter, return, hold), with
# the straight strokes and with the spline (path_shape 1: v_max limits it, and a_max where it is
# the tighter limit), and with damping along the whole letter (ik_sigma_min above its sigma_min).
SUPERVISOR_STEPS = [0.8, 0.85, 1.5, 3.0, 4.5, 1.0, 0.75]
CS3_RUNS = {
    "MRobotSupervisor": [
        ({}, 0.0, SUPERVISOR_STEPS),
        ({"path_shape": 1, "q_home[1]": 0.3, "q_home[2]": 0.9, "q_home[3]": -0.4}, 0.0, SUPERVISOR_STEPS),
        ({"path_shape": 1, "a_max": 0.02}, 0.0, SUPERVISOR_STEPS + [8.0]),  # a slower letter: later return
        ({"ik_sigma_min": 0.2}, 0.0, SUPERVISOR_STEPS),
    ],
    "Motor8526Drive": [
        ({}, 0.0, [2e-4] * 5),
        ({"q_ref": 0.2, "dq_ref": 0.1, "tau_ff": 0.3, "q_meas": 0.1, "dq_meas": 0.5}, 0.0, [2e-4] * 5),
    ],
    "TestCounter": [({"x0": 0.3, "u": 0.7, "gain": 2.0, "k_in": 3, "b_in": True}, 0.0, [1e-3] * 3)],
    "TestCrash": [({"u": 0.7}, 0.0, [1e-3] * 3)],
    "TestUnits": [({"angle_in": 0.3, "length_in": 0.2, "temperature_in": 300.0, "torque_in": 0.7}, 0.0, [1e-3] * 3)],
    "TestSignal": [
        ({}, 0.0, [0.5, 0.25]),
        ({"kind": 2}, 0.0, [0.3, 0.4]),
        ({"kind": 0}, 0.0, [0.1, 0.5]),
    ],
    "TestTerminate": [({}, 0.0, [0.5, 0.25]), ({"rate": 2.0}, 0.0, [0.3, 0.4])],  # before t_end_request
}
# The start time moved by this much at the same steps: an output that moves with it depends on time.
START_SHIFT = 0.25
# Outputs whose value at a communication point is a function of time and the parameters only (no
# input, no hidden state: measured below, the same values reached in other steps); an output of
# theirs that changes from one communication point to the next depends on time even where the
# start time moves nothing (the supervisor's plan is laid from the start time).
PLANS_OF_TIME = {"MRobotSupervisor": 1e-8, "TestSignal": 0.0, "TestTerminate": 0.0}
# A discrete output of a plan that switches at instants the parameters set (the supervisor's phase:
# T_approach, dwell, the letter's duration, T_return): the runs also stop just before and just after
# each switch, found by bisection, where a parameter that moves the switch flips the output.
SWITCHING = {"MRobotSupervisor": "phase"}
SWITCH_RESOLUTION = 1e-7  # s
SWITCH_MARGIN = 1e-5  # s, less than any parameter's move shifts a switch (T_approach: 1.5e-3 s)
# Co-Simulation measures the whole effect of a parameter set before initialization, through the
# FMU's hidden states too; these reach an output only that way (not listed: its equation does not
# read them). Each entry must be measured, so the table cannot outgrow the model.
THROUGH_HIDDEN_STATES = {
    "TestCounter": {"x": ["x0", "gain"]},  # the integrator's state starts at x0, integrates gain*u
    # the current, the loops' integrators and references, over the first five communication steps
    "Motor8526Drive": {
        "tau": ["Ki_i", "Kp_i", "Kp_v", "L", "R", "T_current", "T_velocity", "mode"],
        "i": ["Ki_i", "Kp_i", "Kp_v", "Kt", "L", "N", "R", "T_current", "T_velocity", "eta", "mode"],
        "i_ref": ["Kp_v", "Kt", "N", "T_velocity", "eta", "mode"],
        "u": ["Ke", "Ki_i", "Kp_i", "Kp_v", "Kt", "L", "N", "R", "T_current", "T_velocity", "eta", "mode"],
    },
}


class Probe3:
    """An FMI 3.0 instance whose scalars are read and set by their FMI 2.0 names (an array element
    through its whole array), reset and brought back to its operating point with fmi3Reset."""

    def __init__(self, path, model_exchange: bool):
        unzip, md = extracted(path)
        interface = md.modelExchange if model_exchange else md.coSimulation
        kind = FMU3Model if model_exchange else FMU3Slave
        self.md = md
        self.fmu = kind(
            guid=md.instantiationToken,
            unzipDirectory=unzip,
            modelIdentifier=interface.modelIdentifier,
            instanceName="probe",
        )
        self.fmu.instantiate()
        scalars, where = scalar_view(md)
        self.var = scalars
        self.element = {name: where[(s.type, s.valueReference)] for name, s in scalars.items()}
        by_vr = {v.valueReference: v.name for v in md.modelVariables}
        self.variable_of = {name: by_vr[e.vr] for name, e in self.element.items()} | {TIME: TIME}
        self.starts = start_values(md)

    def _array(self, name: str) -> list:
        e = self.element[name]
        return list(getattr(self.fmu, f"get{e.type}")([e.vr], e.size))

    def get(self, names) -> dict:
        arrays: dict = {}
        out = {}
        for name in names:
            e = self.element[name]
            if e.vr not in arrays:
                arrays[e.vr] = self._array(name)
            out[name] = arrays[e.vr][e.index]
        return out

    def set(self, name: str, value) -> None:
        e = self.element[name]
        values = self._array(name)
        values[e.index] = value
        getattr(self.fmu, f"set{e.type}")([e.vr], values)

    def start_with(self, values: dict) -> None:
        """From a reset: these scalars set before initialization (where an FMU may not be read, so an
        array's other elements are set to their start values), the rest left at their starts."""
        self.fmu.reset()
        arrays: dict[int, list] = {}
        for name, value in values.items():
            e = self.element[name]
            arrays.setdefault(e.vr, list(self.starts[e.vr]))[e.index] = value
        for vr, array in arrays.items():
            e = next(e for e in self.element.values() if e.vr == vr)
            getattr(self.fmu, f"set{e.type}")([vr], array)

    def start_value(self, name: str):
        e = self.element[name]
        return self.starts[e.vr][e.index]

    def knowns(self, *causalities: str) -> list:
        """The scalars of these causalities an importer can move (Strings name files, not moved)."""
        return [s for s in self.var.values() if s.causality in causalities and s.type != "String"]

    def close(self) -> None:
        self.fmu.terminate()
        self.fmu.freeInstance()


class ModelExchangeProbe3(Probe3):
    """In continuous-time mode at an operating point (time, states, inputs) kept by the probe: a state
    is moved through fmi3SetContinuousStates, time through fmi3SetTime, a parameter by setting it
    before a new initialization (fmi3Reset) that returns to the same point; state derivatives are
    read through fmi3GetContinuousStateDerivatives."""

    def __init__(self, path, time: float, x: list[float], inputs: dict):
        super().__init__(path, model_exchange=True)
        self.derivatives = [
            _element_name(u.variable.name, str(k + 1)) if u.variable.dimensions else u.variable.name
            for u in self.md.derivatives
            for k in range(_size(u.variable))
        ]
        self.states = [d[4:-1] for d in self.derivatives]
        self.time, self.x, self.inputs, self.parameters = time, list(x), dict(inputs), {}
        self._restart()

    def _restart(self) -> None:
        self.start_with(self.parameters)
        self.fmu.enterInitializationMode(startTime=0.0)
        self.fmu.exitInitializationMode()
        self.fmu.updateDiscreteStates()
        self.fmu.enterContinuousTimeMode()
        self.fmu.setTime(self.time)
        self.fmu.setContinuousStates((ctypes.c_double * len(self.x))(*self.x), len(self.x))
        for name, value in self.inputs.items():
            super().set(name, value)

    def get(self, names) -> dict:
        dx = (ctypes.c_double * len(self.x))()
        self.fmu.getContinuousStateDerivatives(dx, len(self.x))
        derivatives = dict(zip(self.derivatives, dx))
        out = super().get([n for n in names if n not in derivatives and n != TIME])
        return (
            out | {n: derivatives[n] for n in names if n in derivatives} | ({TIME: self.time} if TIME in names else {})
        )

    def set(self, name: str, value) -> None:
        if name == TIME:
            self.time = value
            self.fmu.setTime(value)
        elif name in self.states:
            self.x[self.states.index(name)] = value
            self.fmu.setContinuousStates((ctypes.c_double * len(self.x))(*self.x), len(self.x))
        elif self.var[name].causality == "input":
            self.inputs[name] = value
            super().set(name, value)
        else:
            self.parameters[name] = value
            self._restart()


def _by_variable(probe: Probe3, moves: Moves) -> Moves:
    """Scalar moves as moves of the FMI 3.0 variables (an array known or unknown as a whole)."""
    merged = Moves()
    for unknown, knowns in moves.seen.items():
        for known, seen in knowns.items():
            for dv, dy in seen:
                merged.add(probe.variable_of.get(unknown, unknown), probe.variable_of[known], dv, dy)
    return merged


def declared3(unknowns, knowns: set[str]) -> dict[str, dict[str, str]]:
    """FMI 3.0 variable -> {known variable: dependenciesKind} over ``knowns``."""
    out = {}
    for u in unknowns:
        kinds = u.dependenciesKind or ["dependent"] * len(u.dependencies)
        out[u.variable.name] = {d.name: k for d, k in zip(u.dependencies, kinds) if d.name in knowns}
    return out


def measure_model_exchange3(name: str) -> tuple[Moves, set[str]]:
    """Every known moved in continuous-time mode at each operating point: (moves, the knowns)."""
    moves = Moves()
    time_known = SimpleNamespace(name=TIME, type="Real", min=None, max=None)
    for time, x, inputs in ME3_POINTS[name]:
        probe = ModelExchangeProbe3(FMI3[name], time, x, inputs)
        try:
            outputs = {u.variable.name for u in probe.md.outputs}
            unknowns = [n for n in probe.var if probe.variable_of[n] in outputs] + probe.derivatives
            knowns = [probe.var[n] for n in probe.states] + probe.knowns("input", "parameter") + [time_known]
            _measure(probe, knowns, unknowns, moves)
        finally:
            probe.close()
    return _by_variable(probe, moves), {probe.variable_of[v.name] for v in knowns}


@pytest.mark.parametrize("name", ME3_MODELS)
def test_fmi3_outputs_and_derivatives_declare_exactly_their_parameters_states_inputs_and_time(name):
    """<Output> and <ContinuousStateDerivative> of the FMI 3.0 Model Exchange FMU: each parameter,
    state, input and time moved in continuous-time mode at the same states, the rest unchanged; a
    known is declared iff some unknown's element moves with it (the end point p with the link
    lengths, the accelerations with the masses and inertias, nothing with time: the plants are
    autonomous)."""
    moves, knowns = measure_model_exchange3(name)
    md = read_model_description(str(FMI3[name]))
    deps = declared3(md.outputs + md.derivatives, knowns)
    _compare(deps, moves, f"{name} FMI 3.0 Outputs and ContinuousStateDerivatives")
    _check_kinds(deps, moves, f"{name} FMI 3.0 Outputs and ContinuousStateDerivatives")


def measure_initial_unknowns3(name: str) -> tuple[Moves, set[str]]:
    """Every input and parameter of the FMI 3.0 Co-Simulation FMU moved in Initialization Mode at
    each of the FMI 2.0 FMU's operating points (POINTS): (moves of the initial unknowns' elements
    by FMI 3.0 variable, the knowns)."""
    moves = Moves()
    for point in POINTS[name]:
        probe = Probe3(FMI3[name], model_exchange=False)
        try:
            probe.fmu.enterInitializationMode(startTime=point.start_time)
            for known, value in point.values.items():
                probe.set(known, value)
            initial = {u.variable.name for u in probe.md.initialUnknowns if u.variable.type != "String"}
            unknowns = [n for n in probe.var if probe.variable_of[n] in initial]
            knowns = probe.knowns("input", "parameter")
            _measure(probe, knowns, unknowns, moves)
        finally:
            probe.fmu.freeInstance()  # from Initialization Mode, which fmi3Terminate may not leave
    return _by_variable(probe, moves), {probe.variable_of[v.name] for v in knowns}


@pytest.mark.parametrize("name", ALL_MODELS)
def test_fmi3_initial_unknowns_declare_exactly_what_initialization_computes_them_from(name):
    """<InitialUnknown> of every FMI 3.0 FMU (by variable, with the calculated parameters): each
    input and parameter moved in Initialization Mode, the unknowns read again without leaving it; a
    known is declared iff some element of the unknown moves with it, as FMI 2.0's initial unknowns
    above (TestTypes, of FMI 3.0's own types: tests/fmu/test_types_fmu.py)."""
    moves, knowns = measure_initial_unknowns3(name)
    md = read_model_description(str(FMI3[name]))
    deps = declared3([u for u in md.initialUnknowns if u.variable.type != "String"], knowns)
    _compare(deps, moves, f"{name} FMI 3.0 InitialUnknowns")
    _check_kinds(deps, moves, f"{name} FMI 3.0 InitialUnknowns")


def _run(probe: Probe3, values: dict, start: float, steps: list[float]) -> list[dict]:
    """The outputs at each communication point of a run from a reset, ``values`` set before it."""
    outputs = [n for n, s in probe.var.items() if s.causality == "output" and s.type != "String"]
    probe.start_with(values)
    probe.fmu.enterInitializationMode(startTime=start)
    probe.fmu.exitInitializationMode()
    rows, t = [probe.get(outputs)], start
    for h in steps:
        probe.fmu.doStep(t, h)
        t += h
        rows.append(probe.get(outputs))
    return rows


def _record(moves: Moves, known: str, dv, base: list[dict], moved: list[dict]) -> None:
    for row, other in zip(base, moved):
        for output, y in row.items():
            if _moved(y, other[output]):
                moves.add(output, known, dv, _difference(other[output], y))


def measure_co_simulation3(name: str) -> Moves:
    """Each parameter moved before initialization and the start time moved, at the same inputs and
    steps; for a plan of time, also the change from one communication point to the next."""
    moves = Moves()
    probe = Probe3(FMI3[name], model_exchange=False)
    try:
        for values, start, steps in CS3_RUNS[name]:
            if name in SWITCHING:
                steps = _with_switches(probe, SWITCHING[name], values, start, steps)
            base = _run(probe, values, start, steps)
            for var in probe.knowns("parameter"):
                value = values.get(var.name, probe.start_value(var.name))
                for other in _perturbed(var, value):
                    _record(
                        moves,
                        var.name,
                        _difference(other, value),
                        base,
                        _run(probe, values | {var.name: other}, start, steps),
                    )
            _record(moves, TIME, START_SHIFT, base, _run(probe, values, start + START_SHIFT, steps))
            if name in PLANS_OF_TIME:
                _check_plan_of_time(probe, name, values, start, steps, base)
                for h, row, later in zip(steps, base, base[1:]):
                    _record(moves, TIME, h, [row], [later])
    finally:
        probe.close()
    return _by_variable(probe, moves)


def _with_switches(probe: Probe3, output: str, values: dict, start: float, steps: list[float]) -> list[float]:
    """``steps`` with communication points SWITCH_MARGIN before and after each switch of ``output``."""
    times = list(itertools.accumulate(steps, initial=start))
    values_at = [row[output] for row in _run(probe, values, start, steps)]
    points = set(times)
    for (t0, y0), (t1, y1) in zip(zip(times, values_at), zip(times[1:], values_at[1:])):
        if y0 == y1:
            continue
        while t1 - t0 > SWITCH_RESOLUTION:
            mid = 0.5 * (t0 + t1)
            if _run(probe, values, start, [mid - start])[-1][output] == y0:
                t0 = mid
            else:
                t1 = mid
        points |= {t1 - SWITCH_MARGIN, t1 + SWITCH_MARGIN}
    ordered = sorted(points)
    return [b - a for a, b in zip(ordered, ordered[1:])]


def _check_plan_of_time(probe: Probe3, name: str, values: dict, start: float, steps: list[float], base) -> None:
    """The Real outputs at each communication point are those a run straight to it in one step gives."""
    t = start
    for h, row in zip(steps, base[1:]):
        t += h
        straight = _run(probe, values, start, [t - start])[-1]
        worst = max(abs(float(straight[n]) - float(y)) for n, y in row.items() if probe.var[n].type == "Real")
        assert worst <= PLANS_OF_TIME[name], f"{name}: outputs at t = {t} s depend on the steps before ({worst:.3g})"


@pytest.mark.parametrize("name", CS3_MODELS)
def test_fmi3_co_simulation_outputs_declare_exactly_their_parameters_and_time(name):
    """<Output> of an FMI 3.0 Co-Simulation-only FMU, at communication points: each parameter and the
    start time moved (the inputs are FMI 2.0's, test_outputs_declare_exactly_their_direct_feedthrough).
    A hidden state (an integrator, a controller's memory, an input held over the step) is no known,
    so what reaches an output only through one is listed in THROUGH_HIDDEN_STATES instead; the rest
    of what moves an output must be declared, and everything declared must move a Real output. A
    discrete output (the supervisor's IK iteration count and status) moves only where a known
    carries some value across a threshold, which few operating points show: it may declare more
    than is measured (FMI 3.0 states "identically zero" for Real unknowns and knowns only)."""
    moves = measure_co_simulation3(name)
    md = read_model_description(str(FMI3[name]))
    knowns = {v.name for v in md.modelVariables if v.causality in ("parameter", "independent") and v.type != "String"}
    deps = declared3(md.outputs, knowns)
    for u in md.outputs:
        if u.variable.type not in ("Float64", "String"):
            deps[u.variable.name] = {
                k: v for k, v in deps[u.variable.name].items() if k in moves.knowns_of(u.variable.name)
            }
    hidden = THROUGH_HIDDEN_STATES.get(name, {})
    for output, through in hidden.items():
        assert not set(through) & set(deps[output]), f"{name}: {output} declares what reaches it through a state"
        assert set(through) <= moves.knowns_of(output), (
            f"{name}: {output} no longer follows {through}; update the table"
        )
        moves.seen[output] = {k: v for k, v in moves.seen[output].items() if k not in through}
    _compare(deps, moves, f"{name} FMI 3.0 Outputs")
    _check_kinds(deps, moves, f"{name} FMI 3.0 Outputs")


# ---------------------------------------------------------------------------------- system graphs
def dependency_graph(system, which: str, everything: bool = False) -> dict[str, set[str]]:
    """Variable -> the variables it is computed from, over the whole system: each connection, and
    inside each instance the dependencies of ``which`` ("initialUnknowns" or "outputs") on inputs.
    ``everything``: as if each output depended on every input (no dependency information)."""
    graph: dict[str, set[str]] = {}
    for c in system.connections:
        graph.setdefault(f"{c.dst}.{c.dst_var}", set()).add(f"{c.src}.{c.src_var}")
    for inst in system.instances.values():
        md = inst.fmu.md
        inputs = [v for v in md.modelVariables if v.causality == "input"]
        for u in getattr(md, which):
            deps = inputs if everything or u.dependencies is None else u.dependencies
            graph.setdefault(f"{inst.name}.{u.variable.name}", set()).update(
                f"{inst.name}.{d.name}" for d in deps if d.causality == "input"
            )
    return graph


def loop_connections(system, graph) -> list:
    """The connections that lie on a cycle of ``graph``: the source is computed, through some chain,
    from the very input the connection feeds."""

    def reaches(start: str) -> set[str]:
        seen, todo = set(), [start]
        while todo:
            for nxt in graph.get(todo.pop(), ()):
                if nxt not in seen:
                    seen.add(nxt)
                    todo.append(nxt)
        return seen

    return [c for c in system.connections if f"{c.dst}.{c.dst_var}" in reaches(f"{c.src}.{c.src_var}")]


@pytest.mark.parametrize("system_file", SYSTEMS, ids=lambda p: p.stem)
@pytest.mark.parametrize("which", ["initialUnknowns", "outputs"])
def test_shipped_systems_have_no_algebraic_loop(system_file, which):
    """An importer orders initialization by <InitialUnknowns> and each communication point by
    <Outputs>, plus the connections. With the declared dependencies both graphs are acyclic: the
    drives' torque at initialization is computed from nothing an importer sets (the current loop has
    not run yet), so no loop runs through drives and arm. Without dependency information (every
    output on every input) draw_m has the loop an importer reported, through 9 connections."""
    system = load_system(system_file)
    graph = dependency_graph(system, which)
    order = list(graphlib.TopologicalSorter(graph).static_order())  # CycleError names the loop
    assert len(order) == len(set(order))
    assert loop_connections(system, graph) == []
    if system.name == "draw_m":
        coarse = loop_connections(system, dependency_graph(system, which, everything=True))
        assert len(coarse) == 9, [f"{c.src}.{c.src_var} -> {c.dst}.{c.dst_var}" for c in coarse]
