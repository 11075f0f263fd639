"""The FMI 3.0 Co-Simulation FMUs (fmus/fmi3/<Model>.fmu): valid, run by fmpy's FMI 3.0 API, by a
plain C importer (tests/c/fmi3_run.c) and by the master, and equal to the FMI 2.0 FMUs.

Equality is asserted BITWISE (np.array_equal on the doubles), stronger than the 1e-12 asked of
them: both FMUs run the same model code on the same core (fmu_core.c under fmi2_layer.c or fmi3_layer.c),
built by the same compiler with the same flags, so any difference at all is a translation bug in
the FMI 3.0 layer or its importer-side mapping, not rounding.

Misuse: the FMI 3.0 state table (models_src/common/fmi3_states.h) equals the standard's
(CS_ALLOWED below, section 4.2.5, and ME_ALLOWED, sections 2.3 and 3.2.1, each restricted to the
states these FMUs have), and every function of an interface is called in every state of an
instance of it, for every FMI 3.0 FMU and each of its interfaces: OK inside its row, fmi3Error with
a log line naming the function outside it. Start values read in Instantiated are the model
description's, for every FMI 3.0 FMU (the Scheduled Execution builds too) and every type.
Every function of a capability the FMUs lack is refused with a line naming it. Bad values are
refused and change nothing; FMU states round-trip, also serialized; two instances on two threads
compute bit for bit what serial runs do.
"""

from __future__ import annotations

import ctypes as C
import functools
import math
import re
import subprocess
import sys
import threading
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
from fmpy.fmi3 import FMU3Slave, fmi3LogMessageCallback

from helpers import FMUS, ROOT, model_names
from helpers.capabilities import build_of_fmu, refusal_line
from helpers.fmi3 import initialize_into, validated_fmi3_fmu
from helpers.systems import with_fmi3_fmus

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "c"))
import fmi2_raw as R  # noqa: E402
from cosim.fmi.base import ERROR, OK  # noqa: E402
from cosim.fmi.description import PLATFORM, scalar_view, start_values  # noqa: E402
from cosim.fmi.fmi3 import ScalarFunctions, library_path, open_library3  # noqa: E402
from cosim.fmi.fmi3_scheduled import PROTOTYPES_SE  # noqa: E402
from models_src.tools.fmugen.capabilities import refused  # noqa: E402
from models_src.tools.fmugen.spec import load_model  # noqa: E402

# every model has an FMI 3.0 FMU; those compared with their FMI 2.0 FMU have one of those too
# (TestTypes, of FMI 3.0's own types, has not: tests/test_types_fmu.py)
FMI3_MODELS = model_names(fmi_version=3)
MODELS = model_names(fmi_version=2)
FMI3_FMUS = FMUS / "fmi3"
HEADERS = Path(__import__("fmpy").__file__).parent / "c-code"
STEPS = 400  # per comparison run: every loop rate of the drive and the supervisor's 1 ms
LAYER = ROOT / "models_src" / "common"

INST, INIT, STEP, TERM, ERR = "Instantiated", "InitializationMode", "StepMode", "Terminated", "Error"
EVENT, CT = "EventMode", "ContinuousTimeMode"
CONFIG, RECONFIG = "ConfigurationMode", "ReconfigurationMode"  # a model with structural parameters
CONFIGURATION = {CONFIG, RECONFIG}
STATES = (INST, INIT, STEP, TERM, ERR)  # of a Co-Simulation instance
ME_STATES = (INST, INIT, EVENT, CT, TERM)  # of a Model Exchange instance (no step fails there)
EVERY_STATE = set(STATES) | set(ME_STATES) | CONFIGURATION
VALUE_TYPES = ("Float64", "Int32", "Boolean", "String")
# FMI 3.0's own types: the same rows (TestCounter and Pendulum have none: empty calls)
FMI3_OWN_TYPES = ("Float32", "Int8", "UInt8", "Int16", "UInt16", "UInt32", "Int64", "UInt64", "Binary")
EVERY_VALUE_TYPE = VALUE_TYPES + FMI3_OWN_TYPES
FMU_STATE_FUNCTIONS = (
    "fmi3GetFMUState",
    "fmi3SetFMUState",
    "fmi3FreeFMUState",
    "fmi3SerializedFMUStateSize",
    "fmi3SerializeFMUState",
    "fmi3DeserializeFMUState",
)
# FMI 3.0 section 4.2.5 (Co-Simulation state machine), for the states these FMUs can be in (no
# event mode, no intermediate update, no clocks; (Re)Configuration Mode only with structural
# parameters, TestTypes: tests/test_types_fmu.py), from the "Allowed Function Calls" of each state
# in v3.0.2 (section 2.3: the super state FMU State Settable lets SetDebugLogging, Reset and the FMU
# state functions be called in every state; Instantiated the gets, the start values of
# modelDescription.xml, and the sets; Initialization Mode the gets and sets; Terminated the gets
# only). An fmi3Error there enters Terminated, whose row the error state has (the core keeps the
# state apart to name it in its log lines).
CS_ALLOWED = {
    "fmi3SetDebugLogging": set(STATES) | CONFIGURATION,
    "fmi3EnterInitializationMode": {INST},
    "fmi3ExitInitializationMode": {INIT},
    "fmi3Terminate": {STEP},
    "fmi3Reset": set(STATES) | CONFIGURATION,
    **{f"fmi3Get{t}": set(STATES) | CONFIGURATION for t in EVERY_VALUE_TYPE},
    **{f"fmi3Set{t}": {INST, INIT, STEP} | CONFIGURATION for t in EVERY_VALUE_TYPE},
    **{f: set(STATES) | CONFIGURATION for f in FMU_STATE_FUNCTIONS},
    "fmi3DoStep": {STEP},
    "fmi3EnterConfigurationMode": {INST, STEP},
    "fmi3ExitConfigurationMode": CONFIGURATION,
}
# refused in every state by an FMU without structural parameters (REFUSED below), so not called here
CONFIGURATION_FUNCTIONS = ("fmi3EnterConfigurationMode", "fmi3ExitConfigurationMode")
# FMI 3.0 (v3.0.2) sections 2.3 (common states: Instantiated, Initialization Mode, the super state
# Initialized, Event Mode, Terminated) and 3.2.1 (Continuous-Time Mode), for a Model Exchange
# instance without event indicators, clocks or configuration mode; values as in Co-Simulation.
STATE_VECTOR = {INIT, EVENT, CT, TERM}
ME_ALLOWED = {
    "fmi3SetDebugLogging": set(ME_STATES) | CONFIGURATION,
    "fmi3EnterInitializationMode": {INST},
    "fmi3ExitInitializationMode": {INIT},
    "fmi3Terminate": {EVENT, CT},
    "fmi3Reset": set(ME_STATES) | CONFIGURATION,
    **{f"fmi3Get{t}": set(ME_STATES) | CONFIGURATION for t in EVERY_VALUE_TYPE},
    **{f"fmi3Set{t}": {INST, INIT, EVENT, CT} | CONFIGURATION for t in EVERY_VALUE_TYPE},
    **{f: set(ME_STATES) | CONFIGURATION for f in FMU_STATE_FUNCTIONS},
    "fmi3EnterConfigurationMode": {INST, EVENT},
    "fmi3ExitConfigurationMode": CONFIGURATION,
    # the standard lists Instantiated and Event Mode; the counts are constants of these FMUs, so
    # they answer in every state after instantiation, as the Reference FMUs do (the row holds the
    # states of both interfaces: the functions check the interface, a Co-Simulation one is refused)
    **{f"fmi3GetNumberOf{n}": EVERY_STATE for n in ("ContinuousStates", "EventIndicators")},
    **{
        f"fmi3Get{v}": STATE_VECTOR
        for v in ("ContinuousStates", "ContinuousStateDerivatives", "NominalsOfContinuousStates", "EventIndicators")
    },
    "fmi3UpdateDiscreteStates": {EVENT},
    "fmi3EnterContinuousTimeMode": {EVENT},
    "fmi3SetTime": {CT},
    "fmi3SetContinuousStates": {CT},
    "fmi3CompletedIntegratorStep": {CT},
    "fmi3EnterEventMode": {CT},
}
ME_ONLY = sorted(set(ME_ALLOWED) - set(CS_ALLOWED))
# FMI 3.0 section 4.2.5 with event mode (hasEventMode: TestBouncingBall, [model] co_simulation_events):
# an event is handled from Step Mode in Event Mode and back; the other rows are CS_ALLOWED's with
# Event Mode (values, FMU states, fmi3Terminate), which Model Exchange's rows above hold already
CS_EVENT_ALLOWED = {"fmi3EnterEventMode": {STEP}, "fmi3UpdateDiscreteStates": {EVENT}, "fmi3EnterStepMode": {EVENT}}
# Clocks in Co-Simulation with event mode (FMI 3.0 section 2.2.9's table of clock types, section 2.3's
# states; TestCsClocks, [[co_simulation_clock]]): the intervals of time-based input clocks are read
# in Initialization Mode and Event Mode, their shifts in Initialization Mode
CS_CLOCK_ALLOWED = {"fmi3GetIntervalDecimal": {INIT, EVENT}, "fmi3GetShiftDecimal": {INIT}}
ALL_ROWS = (CS_ALLOWED, ME_ALLOWED, CS_EVENT_ALLOWED, CS_CLOCK_ALLOWED)
C_STATES = {
    "FMI3_INSTANTIATED": INST,
    "FMI3_INITIALIZATION_MODE": INIT,
    "FMI3_STEP_MODE": STEP,
    "FMI3_TERMINATED": TERM,
    "FMI3_ERROR": ERR,
    "FMI3_EVENT_MODE": EVENT,
    "FMI3_CONTINUOUS_TIME_MODE": CT,
    "FMI3_CONFIGURATION_MODE": CONFIG,
    "FMI3_RECONFIGURATION_MODE": RECONFIG,
}


# -------------------------------------------------------------------------------------- binaries
class Binary3:
    """One FMI 3.0 FMU, extracted and dlopened; every log line into ``log`` (status, category, message)."""

    def __init__(self, model: str, folder: Path = FMI3_FMUS):
        self.path = folder / f"{model}.fmu"
        assert self.path.exists(), f"{self.path} was not built"
        self.md = read_model_description(str(self.path))
        self.dir = extract(str(self.path))
        self.dll = open_library3(library_path(self.dir, self.md))
        self.scalars, self.where = scalar_view(self.md)
        self.step_size = float(self.md.defaultExperiment.stepSize)
        self.log: list[tuple[int, str, str]] = []
        self._lock = threading.Lock()
        self.logger = fmi3LogMessageCallback(self._on_log)
        self.by_name = {v.name: v for v in self.md.modelVariables}

    def _on_log(self, env, status, category, message):
        with self._lock:
            self.log.append((status, (category or b"").decode(), (message or b"").decode()))

    def instantiate(
        self, name: str = "instance", token: str | None = None, event_mode: bool = False, early_return: bool = False
    ):
        return self.dll.fmi3InstantiateCoSimulation(
            name.encode(),
            (token or self.md.instantiationToken).encode(),
            b"",
            False,
            False,
            event_mode,
            early_return,
            None,
            0,
            None,
            self.logger,
            None,
        )

    def messages(self) -> list[str]:
        return [m for _, _, m in self.log]


@pytest.fixture(scope="module", params=MODELS)
def pair(request):
    """(FMI 2.0 binary, FMI 3.0 binary) of one model."""
    fmu2 = R.FmuBinary(FMUS / f"{request.param}.fmu")
    yield fmu2, Binary3(request.param)
    fmu2.close()


def floats(values) -> C.Array:
    return (C.c_double * max(len(values), 1))(*values)


def vrs3(values) -> C.Array:
    return (C.c_uint32 * max(len(values), 1))(*values)


class Run3:
    """An FMI 3.0 instance driven like fmi2_raw.Instance: the FMI 2.0 FMU's scalar value references
    (the scalar view gives the same ones), through cosim.fmi.fmi3's translation to whole arrays."""

    def __init__(self, fmu2: R.FmuBinary, b: Binary3, name: str = "instance"):
        self.fmu2, self.b = fmu2, b
        self.comp = b.instantiate(name)
        assert self.comp, b.log[-3:]
        self.fn = ScalarFunctions(b.dll, b.where, start_values(b.md)).functions
        self.real_vrs = compared_real_vrs(fmu2)
        self.time = 0.0

    def ok(self, status, what):
        assert status == OK, f"{self.b.md.modelName}: {what} returned {status}: {self.b.log[-3:]}"

    def initialize(self):
        self.ok(self.b.dll.fmi3EnterInitializationMode(self.comp, False, 0.0, 0.0, False, 0.0), "enter init")
        self.ok(self.b.dll.fmi3ExitInitializationMode(self.comp), "exit init")
        return self

    def reals(self) -> bytes:
        out = (C.c_double * len(self.real_vrs))()
        self.ok(self.fn["GetReal"](self.comp, R.vrs(self.real_vrs), len(self.real_vrs), out), "GetReal")
        return bytes(out)

    def step(self, k: int) -> bytes:
        refs, values = R.input_signal(self.fmu2, k)
        if refs:
            self.ok(self.fn["SetReal"](self.comp, R.vrs(refs), len(refs), R.reals(values)), "SetReal")
        self.ok(self.fn["DoStep"](self.comp, self.time, self.fmu2.step_size, 1), f"DoStep at {self.time}")
        self.time += self.fmu2.step_size
        return self.reals()

    def run(self, first: int, n: int) -> list[bytes]:
        return [self.step(k) for k in range(first, first + n)]

    def free(self):
        self.b.dll.fmi3FreeInstance(self.comp)


def compared_real_vrs(fmu2: R.FmuBinary) -> list[int]:
    """Every Real of the FMI 2.0 FMU (the FMI 3.0 FMU has them all, the Model Exchange state
    derivatives der(x) as the arrays der(q), ...)."""
    return [v.vr for v in fmu2.by_type("Real")]


def fmi2_run(fmu2: R.FmuBinary, n: int, first: int = 0) -> list[bytes]:
    inst = R.Instance(fmu2)
    inst.real_vrs = compared_real_vrs(fmu2)
    inst.initialize()
    try:
        return inst.run(first, n)
    finally:
        inst.free()


def as_array(rows: list[bytes]) -> np.ndarray:
    return np.array([np.frombuffer(r, dtype=np.float64) for r in rows])


# ------------------------------------------------------------------------------ model descriptions
def test_every_model_has_an_fmi3_fmu():
    assert sorted(p.stem for p in FMI3_FMUS.glob("*.fmu")) == FMI3_MODELS == model_names()


@pytest.mark.parametrize("model", FMI3_MODELS)
def test_model_and_build_descriptions_validate_against_the_fmi3_schema(model):
    _, build, names = validated_fmi3_fmu(FMI3_FMUS / f"{model}.fmu", f"{model} ")
    assert f"binaries/{PLATFORM}/{model}.so" in names
    for f in build.iter("SourceFile"):
        assert f"sources/{f.get('name')}" in names
    assert {"sources/fmu_core.c", "sources/fmi3_layer.c", "sources/fmi3_variable_table.inc"} <= names
    assert "sources/fmi2_layer.c" not in names, "the FMI 3.0 FMU builds without the FMI 2.0 layer"


def test_the_fmi3_binary_exports_every_fmi3_function_and_no_fmi2_one():
    declared = set(re.findall(r"FMI3_Export \w+TYPE\s+(fmi3\w+);", (HEADERS / "fmi3Functions.h").read_text()))
    for model in FMI3_MODELS:
        path = FMI3_FMUS / f"{model}.fmu"
        library = library_path(extract(str(path)), read_model_description(str(path)))
        exported = subprocess.run(
            ["nm", "-D", "--defined-only", str(library)], capture_output=True, text=True, check=True
        ).stdout.split()
        assert declared <= set(exported), f"{model}: missing {sorted(declared - set(exported))}"
        assert not [s for s in exported if "fmi2" in s], f"{model} exports FMI 2.0 symbols"


def test_scalar_view_of_the_fmi3_fmu_is_the_fmi2_fmus_variables(pair):
    """Arrays, types, value references, causality, variability, units, starts: the FMI 3.0 FMU says
    what the FMI 2.0 FMU says, per element (the Model Exchange state derivatives der(q[1]) .. as the
    elements of der(q), which names the value reference of q as its `derivative`)."""
    fmu2, b = pair
    v2 = {v.name: v for v in fmu2.md.modelVariables}
    assert list(b.scalars) == list(v2)
    for name, s in b.scalars.items():
        v = v2[name]
        assert (s.type, s.valueReference, s.causality, s.variability, s.unit) == (
            v.type,
            v.valueReference,
            v.causality,
            v.variability,
            v.unit,
        ), name
        assert v.description.startswith(s.description), name
        if v.start is not None:
            assert str(s.start) == str(v.start) or float(s.start) == float(v.start), name
    arrays = [v for v in b.md.modelVariables if v.dimensions]
    assert all(len(v.dimensions) == 1 for v in arrays)
    assert sum(int(v.dimensions[0].start) for v in arrays) == sum(1 for n in v2 if "[" in n)
    time = b.md.modelVariables[0]
    assert (time.name, time.valueReference, time.causality, time.unit) == ("time", 0, "independent", "s")
    for v in b.md.modelVariables:
        state = v.name[4:-1] if v.name.startswith("der(") else None
        assert (v.derivative.name if v.derivative else None) == state, v.name


def _by_variable(unknowns, base_of) -> dict:
    """ModelStructure list -> {variable: set of (known variable)} with FMI 2.0 elements merged."""
    out: dict = {}
    for u in unknowns:
        deps = None if u.dependencies is None else {base_of(d.name) for d in u.dependencies}
        key = base_of(u.variable.name)
        out[key] = None if deps is None or out.get(key, set()) is None else out.get(key, set()) | deps
    return out


def test_model_structure_is_the_fmi2_one_by_variable_with_parameters_and_time(pair):
    """FMI 3.0's lists by variable are FMI 2.0's, but that an <Output> or <ContinuousStateDerivative>
    also lists parameters and time, knowns FMI 3.0 has there and FMI 2.0 has not (section 2.4.8 and
    2.2.8; test_model_description measures them)."""
    fmu2, b = pair
    md2 = fmu2.md
    base = {s.name: re.sub(r"\[[\d,]+\]", "", s.name) for s in b.scalars.values()}  # der(q[1]) -> der(q)
    fmi3_only = {v.name for v in b.md.modelVariables if v.causality in ("parameter", "independent")}
    for name in ("outputs", "derivatives", "initialUnknowns"):
        want = _by_variable(getattr(md2, name), base.get)
        got = _by_variable(getattr(b.md, name), lambda n: n)
        if name != "initialUnknowns":
            assert not {v for deps in want.values() for v in deps} & fmi3_only, f"FMI 2.0 {name} list parameters"
            got = {unknown: deps - fmi3_only for unknown, deps in got.items()}
        assert got == want, name
    assert [u.variable.name for u in b.md.derivatives] == list(
        dict.fromkeys(base[u.variable.name] for u in md2.derivatives)
    ), "the state order differs"


# --------------------------------------------------------------------------- runs against FMI 2.0
def test_fmpy_fmi3_api_runs_it_and_equals_fmi2(pair):
    """fmpy's FMU3Slave (whole arrays: setFloat64 / getFloat64 by FMI 3.0 value reference) against
    its FMU2Slave, the same inputs at every step, every output after every step."""
    fmu2, b = pair
    s2 = FMU2Slave(guid=fmu2.md.guid, unzipDirectory=fmu2.dir, modelIdentifier=fmu2.identifier, instanceName="a")
    s3 = FMU3Slave(guid=b.md.instantiationToken, unzipDirectory=b.dir, modelIdentifier=b.md.modelName, instanceName="b")
    inputs = [v for v in b.md.modelVariables if v.causality == "input" and v.type == "Float64"]
    outputs = [v for v in b.md.modelVariables if v.causality == "output" and v.type == "Float64"]
    out2 = [s.valueReference for s in b.scalars.values() if s.causality == "output" and s.type == "Real"]
    n_out = len(out2)
    s2.instantiate()
    s3.instantiate()
    s2.setupExperiment(startTime=0.0)
    s2.enterInitializationMode()
    s2.exitInitializationMode()
    s3.enterInitializationMode(startTime=0.0)
    s3.exitInitializationMode()
    h, rows2, rows3 = fmu2.step_size, [], []
    for k in range(STEPS):
        refs, values = R.input_signal(fmu2, k)
        if refs:
            s2.setReal(refs, values)
            s3.setFloat64([v.valueReference for v in inputs], values)
        s2.doStep(k * h, h)
        s3.doStep(k * h, h)
        rows2.append(s2.getReal(out2))
        rows3.append(s3.getFloat64([v.valueReference for v in outputs], n_out))
    for s in (s2, s3):
        s.terminate()
        s.freeInstance()
    assert np.array_equal(np.array(rows2), np.array(rows3)), np.max(np.abs(np.array(rows2) - np.array(rows3)))


fmi3_run = R.harness_fixture("fmi3_run")


def test_plain_c_importer_runs_it_and_equals_fmi2(pair, fmi3_run):
    fmu2, b = pair
    assert float(b.md.defaultExperiment.stepSize) == fmu2.step_size
    args = [str(fmi3_run), *R.fmi3_run_arguments(b.md, library_path(b.dir, b.md), STEPS)]
    result = subprocess.run(args, capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr[-2000:]
    c_rows = np.array([[float(x) for x in line.split()] for line in result.stdout.splitlines()])
    fmi2_rows = as_array(fmi2_run(fmu2, STEPS))
    assert c_rows.shape == fmi2_rows.shape
    assert np.array_equal(c_rows, fmi2_rows), np.max(np.abs(c_rows - fmi2_rows))


def test_fmi3_run_through_the_masters_translation_equals_fmi2(pair):
    fmu2, b = pair
    run = Run3(fmu2, b).initialize()
    try:
        rows3 = run.run(0, STEPS)
    finally:
        run.free()
    assert rows3 == fmi2_run(fmu2, STEPS)


@pytest.mark.slow
def test_draw_m_with_fmi3_fmus_equals_draw_m_with_fmi2_fmus(tmp_path):
    """The whole main job (12 s, supervisor + 3 drives + arm) with the FMI 3.0 FMUs through the
    master; every recorded signal bitwise equal (reported: the largest difference)."""
    from cosim.api import master_for
    from cosim.model.system import load_system

    fmi3_path = with_fmi3_fmus(ROOT / "cosim" / "mrobot" / "systems" / "draw_m.toml", tmp_path)
    tables = []
    for path in (ROOT / "cosim" / "mrobot" / "systems" / "draw_m.toml", fmi3_path):
        master = master_for(load_system(path))
        master.engine = "python"  # the translation of cosim/fmi/fmi3.py (compiled loop: tests/engine/test_native.py)
        result = master.run()
        assert result.status == "complete"
        tables.append(result.table)
    assert [f.md.fmiVersion for f in load_system(fmi3_path).fmus.values()] == ["3.0"] * 3
    # (as float64: a Boolean column is a bool array, an Integer's int32)
    worst = max(float(np.max(np.abs(np.subtract(tables[0][k], tables[1][k], dtype=float)))) for k in tables[0])
    assert worst <= 1e-12
    assert all(np.array_equal(tables[0][k], tables[1][k]) for k in tables[0]), worst


def test_a_partial_array_set_keeps_the_other_elements():
    """In Instantiated (no reading there) and in Step Mode: the elements not named keep their start
    values, then the values last set."""
    fmu2, b = R.FmuBinary(FMUS / "MRobotArm.fmu"), Binary3("MRobotArm")
    run = Run3(fmu2, b)

    def array(name: str) -> list[float]:
        out = (C.c_double * 3)()
        run.ok(b.dll.fmi3GetFloat64(run.comp, vrs3([b.by_name[name].valueReference]), 1, out, 3), "GetFloat64")
        return list(out)

    tau = [b.scalars[f"tau[{i}]"].valueReference for i in (1, 2, 3)]
    q0 = [b.scalars[f"q0[{i}]"].valueReference for i in (1, 2, 3)]
    run.ok(run.fn["SetReal"](run.comp, R.vrs(q0[2:]), 1, R.reals([0.25])), "SetReal q0[3]")
    run.ok(run.fn["SetReal"](run.comp, R.vrs(tau), 3, R.reals([1.0, 2.0, 3.0])), "SetReal tau")
    run.ok(run.fn["SetReal"](run.comp, R.vrs(tau[1:2]), 1, R.reals([-5.0])), "SetReal tau[2]")
    run.initialize()
    assert array("q0") == [float(x) for x in b.by_name["q0"].start.split()[:2]] + [0.25]
    assert array("tau") == [1.0, -5.0, 3.0]
    run.ok(run.fn["SetReal"](run.comp, R.vrs(tau[:1]), 1, R.reals([7.0])), "SetReal tau[1]")
    assert array("tau") == [7.0, -5.0, 3.0]
    run.free()
    fmu2.close()


def test_gets_and_sets_longer_than_the_layers_stack_array_give_what_short_ones_give():
    """A call of more than 64 elements (the layer keeps up to SMALL_ARRAY = 64 on the stack) takes its
    element list, and for Booleans its converted copy, from the heap: the values are those of the
    one-variable calls, and a set of a variable named again and again leaves the last value."""

    def initialized(b: Binary3):
        comp = b.instantiate()
        assert b.dll.fmi3EnterInitializationMode(comp, False, 0.0, 0.0, False, 0.0) == OK
        assert b.dll.fmi3ExitInitializationMode(comp) == OK, b.messages()[-3:]
        return comp

    b = Binary3("TestCounter")
    comp = initialized(b)
    d, vr = b.dll, {v.name: v.valueReference for v in b.md.modelVariables}
    n = 70
    for last in (True, False):
        values = (C.c_bool * n)(*[k % 2 == 0 for k in range(n - 1)], last)
        assert d.fmi3SetBoolean(comp, vrs3([vr["b_in"]] * n), n, values, n) == OK, b.messages()[-3:]
        out = (C.c_bool * n)()
        assert d.fmi3GetBoolean(comp, vrs3([vr["b_in"]] * n), n, out, n) == OK, b.messages()[-3:]
        assert list(out) == [last] * n
    arm = Binary3("MRobotArm")
    comp3 = initialized(arm)
    q0 = arm.by_name["q0"].valueReference
    one, many = (C.c_double * 3)(), (C.c_double * (3 * n))()
    assert arm.dll.fmi3GetFloat64(comp3, vrs3([q0]), 1, one, 3) == OK, arm.messages()[-3:]
    assert arm.dll.fmi3GetFloat64(comp3, vrs3([q0] * n), n, many, 3 * n) == OK, arm.messages()[-3:]
    assert list(many) == list(one) * n
    arm.dll.fmi3FreeInstance(comp3)
    d.fmi3FreeInstance(comp)


def test_remembered_translations_follow_the_value_references_asked():
    """The layer remembers the element lists of its last few gets and sets (fmu_core.h
    FmuTranslation, FMU_MEMO_ENTRIES = 4): more lists than that, asked in turn through one reused
    buffer whose contents change, each give the values of one-variable gets; a remembered list
    asked with another nValues or through another type's function is refused with a log line."""
    arm = Binary3("MRobotArm")
    comp = arm.instantiate()
    assert arm.dll.fmi3EnterInitializationMode(comp, False, 0.0, 0.0, False, 0.0) == OK
    assert arm.dll.fmi3ExitInitializationMode(comp) == OK, arm.messages()[-3:]
    d = arm.dll

    def one(name: str) -> list[float]:
        v = arm.by_name[name]
        n = len(v.start.split()) if v.start else 1
        out = (C.c_double * n)()
        assert d.fmi3GetFloat64(comp, vrs3([v.valueReference]), 1, out, n) == OK, arm.messages()[-3:]
        return list(out)

    lists = [["L1", "L2"], ["L1", "L3"], ["m1", "q0"], ["q0", "m1"], ["Jr", "g", "b"], ["L2", "L1"], ["g"]]
    expected = {tuple(names): [x for name in names for x in one(name)] for names in lists}
    buffer = (C.c_uint32 * 3)()
    for _ in range(3):
        for names in lists:
            buffer[: len(names)] = [arm.by_name[name].valueReference for name in names]
            n = len(expected[tuple(names)])
            out = (C.c_double * n)()
            assert d.fmi3GetFloat64(comp, buffer, len(names), out, n) == OK, arm.messages()[-3:]
            assert list(out) == expected[tuple(names)], names
    buffer[:2] = [arm.by_name["L1"].valueReference, arm.by_name["L2"].valueReference]
    mark = len(arm.messages())
    assert d.fmi3GetFloat64(comp, buffer, 2, (C.c_double * 3)(), 3) == ERROR
    ints = (C.c_int32 * 2)()
    assert d.fmi3GetInt32(comp, buffer, 2, ints, 2) == ERROR
    assert len(arm.messages()) >= mark + 2, "each refusal has its log line"
    d.fmi3FreeInstance(comp)


# ------------------------------------------------------------------------------------ state table
def c_table() -> dict[str, set[str]]:
    """fmi3_states.h's rows: function -> states, the groups of states (FMI3_..._STATES) expanded."""
    text = (LAYER / "fmi3_states.h").read_text().replace("\\\n", " ")
    defines = dict(re.findall(r"^#define (\w+)[ \t]+(.+)$", text, re.M))

    def states(name: str) -> set[str]:
        if name in C_STATES:
            return {C_STATES[name]}
        return set().union(*(states(s.strip()) for s in defines[name].strip("() ").split("|")))

    return {name[len("MASK_") :]: states(name) for name in defines if name.startswith("MASK_")}


def test_the_layers_state_table_is_the_standards():
    """One table for both interfaces: each row the union of the function's Co-Simulation (with and
    without event mode) and Model Exchange rows (Step Mode belongs to Co-Simulation, Continuous-Time
    Mode to Model Exchange, Event Mode to both)."""
    functions = set().union(*ALL_ROWS)
    assert c_table() == {f: set().union(*(rows.get(f, set()) for rows in ALL_ROWS)) for f in functions}


def test_every_fmi3_entry_point_with_an_instance_has_a_row_or_is_always_refused():
    source = (LAYER / "fmi3_layer.c").read_text() + (LAYER / "fmi3_scheduled.c").read_text()
    defined = set(re.findall(r"^fmi3Status (fmi3\w+)\(fmi3Instance", source, re.M))
    defined |= {
        f"fmi3{k}{t}"
        for k in ("Get", "Set")
        for t in re.findall(r"^(?:NO_VARIABLES_OF_TYPE|FORWARDED_TYPE)\((\w+),", source, re.M)
    }
    if re.search(r"^FMU_FMI3_NUMBERS\(FORWARDED_NUMBER\)", source, re.M):  # the types listed in fmu_core.h
        core = (LAYER / "fmu_core.h").read_text()
        numbers = core[core.index("#define FMU_FMI3_NUMBERS(X)") :].split("\n\n", 1)[0]
        defined |= {f"fmi3{k}{t}" for k in ("Get", "Set") for t in re.findall(r"^\s*X\((\w+),", numbers, re.M)}
    defined |= set(re.findall(r"^FMU_REFUSED_FUNCTION\(fmi3Status, (fmi3\w+),", source, re.M))
    tabled = set().union(*ALL_ROWS)
    refused = set(REFUSED)
    assert defined == tabled | refused, sorted(defined ^ (tabled | refused))


class StateDriver:
    """Instances of one interface of one FMU brought into each of its states, and a call of each
    of its functions that the standard allows to succeed where the table allows it: the gets of
    every variable of each type, the sets of its inputs (Values), the rest with arguments made from
    the model description. An interface's subclass names its states, its table and the state a
    donor of a serialized FMU state is taken in."""

    interface: str
    allowed: dict[str, set[str]]
    donor_state: str

    def __init__(self, b: Binary3):
        self.b, self.dll = b, b.dll
        self.vr = {v.name: v.valueReference for v in b.md.modelVariables}
        self.values = Values(b.md)

    def states(self) -> tuple[str, ...]:
        raise NotImplementedError

    def instance_in(self, state: str):
        raise NotImplementedError

    def call(self, function: str, c, state: str) -> int:
        """A call that the standard allows to succeed where the table allows it."""
        d = self.dll
        count, state_p = C.c_size_t(0), C.c_void_p(None)
        calls = {
            "fmi3SetDebugLogging": lambda: d.fmi3SetDebugLogging(c, True, 0, None),
            "fmi3EnterInitializationMode": lambda: d.fmi3EnterInitializationMode(c, False, 0.0, 0.0, False, 0.0),
            "fmi3ExitInitializationMode": lambda: d.fmi3ExitInitializationMode(c),
            "fmi3Terminate": lambda: d.fmi3Terminate(c),
            "fmi3Reset": lambda: d.fmi3Reset(c),
            "fmi3GetFMUState": lambda: d.fmi3GetFMUState(c, C.byref(state_p)),
            **self.interface_calls(c, state, count),
        }
        if function in calls:
            return calls[function]()
        if function[len("fmi3Get") :] in EVERY_VALUE_TYPE:
            return self.values.call(d, function, c, continuous_only=state == CT)
        # the other FMU state functions work on a state, made first (allowed in every state)
        assert d.fmi3GetFMUState(c, C.byref(state_p)) == OK
        return getattr(d, function)(c, *FMU_STATE_ARGUMENTS[function](state_p, count))

    def interface_calls(self, c, state: str, count: C.c_size_t) -> dict:
        """function -> a call of it, for the functions only this interface has."""
        raise NotImplementedError

    def refusals(self) -> list[str]:
        """Every function of the interface called in every state of a fresh instance of this FMU:
        what answered otherwise than its row says (fmi3OK inside, fmi3Error with a line naming the
        function outside)."""
        wrong = []
        for state in self.states():
            for function in sorted(set(self.allowed) - set(CONFIGURATION_FUNCTIONS)):
                c = self.instance_in(state)
                try:
                    self.b.log.clear()
                    if function == "fmi3DeserializeFMUState":
                        status = _deserialize_state_of(self.dll, self.instance_in(self.donor_state), c, self.b)
                    else:
                        status = self.call(function, c, state)
                    refused = any(m.startswith(f"{function} may not be called in ") for m in self.b.messages())
                    expected = state in self.allowed[function]
                    if (status, refused) != ((OK, False) if expected else (ERROR, True)):
                        wrong.append(f"{function} in {state}: status {status}, {self.b.messages()[-2:]}")
                finally:
                    self.dll.fmi3FreeInstance(c)
        return wrong


# How a Co-Simulation instance of a model reaches the error state: a variable set in a state, then
# steps until one fails. The other models have no input or parameter that makes a step fail (their
# values are checked when set), so their instances are driven through the other states.
ERROR_ROUTES = {
    "TestCounter": (INST, "fail_at", 0.0015),  # its parameter: the step past 1.5 ms fails
    "Motor8526Drive": (STEP, "dq_meas", 1e308),  # a back-EMF that overflows
}


class CsDriver(StateDriver):
    """Co-Simulation instances (TestCounter's fail_at parameter makes a step fail)."""

    interface, allowed, donor_state = "CoSimulation", CS_ALLOWED, STEP

    def states(self) -> tuple[str, ...]:
        return STATES if self.b.md.modelName in ERROR_ROUTES else tuple(s for s in STATES if s != ERR)

    def instance_in(self, state: str):
        c = self.b.instantiate(state)
        assert c, self.b.messages()[-3:]
        route = ERROR_ROUTES.get(self.b.md.modelName) if state == ERR else None
        if route and route[0] == INST:
            assert self.set_float(c, route[1], route[2]) == OK
        initialize_into(self.dll, c, state, (STEP, TERM, ERR))
        if route:
            assert route[0] == INST or self.set_float(c, route[1], route[2]) == OK
            statuses = [self.do_step(c, k * self.b.step_size) for k in range(3)]
            assert ERROR in statuses and set(statuses[: statuses.index(ERROR)]) <= {OK}, self.b.messages()[-3:]
        return c

    def set_float(self, c, name: str, value: float) -> int:
        return self.dll.fmi3SetFloat64(c, vrs3([self.vr[name]]), 1, floats([value]), 1)

    def do_step(self, c, t: float) -> int:
        flags = [C.c_bool() for _ in range(3)] + [C.c_double()]
        return self.dll.fmi3DoStep(c, t, self.b.step_size, True, *[C.byref(f) for f in flags])

    def interface_calls(self, c, state: str, count: C.c_size_t) -> dict:
        return {"fmi3DoStep": lambda: self.do_step(c, 0.0)}


BUFFERS = {
    "Int32": C.c_int32,
    "Boolean": C.c_bool,
    "String": C.c_char_p,
    "Float32": C.c_float,
    "Int8": C.c_int8,
    "UInt8": C.c_uint8,
    "Int16": C.c_int16,
    "UInt16": C.c_uint16,
    "UInt32": C.c_uint32,
    "Int64": C.c_int64,
    "UInt64": C.c_uint64,
}


class Values:
    """Every variable of one FMI 3.0 FMU by the fmi3Get/Set type it takes (an Enumeration as an
    Int64; not time, which is read-only, nor clocks), with its element count and start values:
    gets of all of them, and sets of its inputs (in Continuous-Time Mode its continuous ones) to
    their start values, which every state that takes inputs takes."""

    def __init__(self, md):
        sizes = {v.valueReference: int(v.start) for v in md.modelVariables if v.causality == "structuralParameter"}
        self.variables: dict[str, list] = {}
        for v in md.modelVariables:
            if v.causality == "independent" or v.type == "Clock":
                continue
            self.variables.setdefault("Int64" if v.type == "Enumeration" else v.type, []).append(v)
        self.count = {
            id(v): math.prod(d.start if d.valueReference is None else sizes[d.valueReference] for d in v.dimensions)
            for vs in self.variables.values()
            for v in vs
        }

    def of(self, type_: str, inputs: bool, continuous_only: bool = False) -> list:
        return [
            v
            for v in self.variables.get(type_, [])
            if not inputs or (v.causality == "input" and (v.variability == "continuous" or not continuous_only))
        ]

    def call(self, dll, function: str, c, continuous_only: bool) -> int:
        """fmi3Get<T> of every variable of type T, or fmi3Set<T> of every input of type T (an empty
        call when there is none)."""
        setting, type_ = function.startswith("fmi3Set"), function[len("fmi3Get") :]
        return self.transfer(dll, c, type_, self.of(type_, setting, continuous_only), setting)[0]

    def transfer(self, dll, c, type_: str, chosen: list, setting: bool) -> tuple[int, list]:
        """fmi3Set<T> of the start values of `chosen` (variables of type T), or fmi3Get<T> of them:
        the status and the values, one per element (a String's and a Binary's as bytes)."""
        n = sum(self.count[id(v)] for v in chosen)
        vrs = vrs3([v.valueReference for v in chosen])
        starts = [s for v in chosen for s in start_elements(v, self.count[id(v)])]
        instance, nvr, nvalues = C.c_void_p(c), C.c_size_t(len(chosen)), C.c_size_t(n)
        function = getattr(dll, f"fmi3{'Set' if setting else 'Get'}{type_}")
        if type_ == "Binary":
            data = [C.create_string_buffer(s, max(len(s), 1)) for s in starts] if setting else []
            sizes = (C.c_size_t * max(n, 1))(*(len(s) for s in starts) if setting else ())
            pointers = (C.c_void_p * max(n, 1))(*(C.cast(b, C.c_void_p) for b in data))
            status = function(instance, vrs, nvr, sizes, pointers, nvalues)
            return status, [C.string_at(pointers[k], sizes[k]) for k in range(n)]
        buffer = (VALUE_CTYPES[type_] * max(n, 1))(*(starts if setting else ()))
        status = function(instance, vrs, nvr, buffer, nvalues)
        return status, list(buffer)[:n]


VALUE_CTYPES = {"Float64": C.c_double, **{t: C.c_int32 if t == "Int32" else BUFFERS[t] for t in BUFFERS}}


def start_elements(v, n: int) -> list:
    """The start values of the variable's n elements, as its C type takes them (None: no start)."""
    if v.start is None:
        return [None] * n
    if v.type == "String":
        return [v.start.encode()] * n
    if v.type == "Binary":
        return [bytes.fromhex(v.start)] * n
    words = v.start.split()
    if v.type == "Boolean":
        return [w in ("true", "1") for w in words]
    return [float(w) if v.type.startswith("Float") else int(w) for w in words]


SERIALIZED_ROOM = 1 << 20  # bytes, more than any of these FMUs' serialized state (the supervisor's: 46 kB)


def _serialized(state_p, size):
    return [state_p, C.create_string_buffer(SERIALIZED_ROOM), SERIALIZED_ROOM]


FMU_STATE_ARGUMENTS = {
    "fmi3SetFMUState": lambda s, n: [s],
    "fmi3FreeFMUState": lambda s, n: [C.byref(s)],
    "fmi3SerializedFMUStateSize": lambda s, n: [s, C.byref(n)],
    "fmi3SerializeFMUState": _serialized,
}


class MeDriver(StateDriver):
    """Model Exchange instances."""

    interface, allowed, donor_state = "ModelExchange", ME_ALLOWED, EVENT

    def __init__(self, b: Binary3):
        super().__init__(b)
        self.nx, self.nz = b.md.numberOfContinuousStates, b.md.numberOfEventIndicators

    def states(self) -> tuple[str, ...]:
        return ME_STATES

    def instantiate(self, name: str = "me"):
        return self.dll.fmi3InstantiateModelExchange(
            name.encode(), self.b.md.instantiationToken.encode(), b"", False, False, None, self.b.logger
        )

    def instance_in(self, state: str):
        c = self.instantiate(state)
        assert c, self.b.messages()[-3:]
        initialize_into(self.dll, c, state, (EVENT, CT, TERM))
        if state == CT:
            assert self.dll.fmi3EnterContinuousTimeMode(c) == OK
        return c

    def interface_calls(self, c, state: str, count: C.c_size_t) -> dict:
        d, nx = self.dll, self.nx
        flags, time = [C.c_bool() for _ in range(5)], C.c_double()
        return {
            "fmi3GetNumberOfContinuousStates": lambda: d.fmi3GetNumberOfContinuousStates(c, C.byref(count)),
            "fmi3GetNumberOfEventIndicators": lambda: d.fmi3GetNumberOfEventIndicators(c, C.byref(count)),
            **{
                f"fmi3Get{v}": self._vector(f"fmi3Get{v}", c, nx)
                for v in ("ContinuousStates", "ContinuousStateDerivatives", "NominalsOfContinuousStates")
            },
            "fmi3GetEventIndicators": self._vector("fmi3GetEventIndicators", c, self.nz),
            "fmi3UpdateDiscreteStates": lambda: d.fmi3UpdateDiscreteStates(c, *map(C.byref, flags), C.byref(time)),
            "fmi3EnterContinuousTimeMode": lambda: d.fmi3EnterContinuousTimeMode(c),
            "fmi3SetTime": lambda: d.fmi3SetTime(c, 0.0),
            "fmi3SetContinuousStates": lambda: d.fmi3SetContinuousStates(c, floats([0.1] * nx), nx),
            "fmi3CompletedIntegratorStep": lambda: d.fmi3CompletedIntegratorStep(c, True, *map(C.byref, flags[:2])),
            "fmi3EnterEventMode": lambda: d.fmi3EnterEventMode(c),
        }

    def _vector(self, function: str, c, n: int):
        return lambda: getattr(self.dll, function)(c, floats([0.0] * n) if n else None, n)


class SeDriver(CsDriver):
    """Scheduled Execution instances (fmus/fmi3/scheduled/): the rows of Co-Simulation, Clock
    Activation Mode in Step Mode's place, but fmi3DoStep (refused in every state: the capability
    test); the functions of its own, in every state, are tests/engine/test_scheduled_execution.py's."""

    interface = "ScheduledExecution"
    allowed = {f: states for f, states in CS_ALLOWED.items() if f != "fmi3DoStep"}

    def states(self) -> tuple[str, ...]:
        return tuple(s for s in STATES if s != ERR)  # an activation fails: test_scheduled_execution.py

    def __init__(self, b: Binary3):
        super().__init__(b)
        for name, (restype, argtypes) in PROTOTYPES_SE.items():
            getattr(self.dll, name).restype, getattr(self.dll, name).argtypes = restype, argtypes

    def instance_in(self, state: str):
        head = (state.encode(), self.b.md.instantiationToken.encode(), b"", False, False, None, self.b.logger)
        c = self.dll.fmi3InstantiateScheduledExecution(*head, None, None, None)
        assert c, self.b.messages()[-3:]
        initialize_into(self.dll, c, state, (STEP, TERM))
        return c

    def interface_calls(self, c, state: str, count: C.c_size_t) -> dict:
        return {}


SE_MODELS = sorted(p.stem for p in (FMI3_FMUS / "scheduled").glob("*.fmu"))


@functools.cache
def binary3(model: str, folder: Path = FMI3_FMUS) -> Binary3:
    return Binary3(model, folder)


@pytest.fixture(scope="module")
def counter():
    return binary3("TestCounter")


@pytest.fixture(scope="module")
def pendulum3():
    return binary3("Pendulum")


@pytest.fixture(scope="module")
def ball3():
    return binary3("TestBouncingBall")


CS_EVENT_STATES = (INST, INIT, EVENT, STEP, TERM)


def _cs_event_instance(b: Binary3, state: str, t_kick: float = 1.0):
    """A TestBouncingBall Co-Simulation instance with event mode in ``state``: initialization ends in
    Event Mode (eventModeUsed), the initial event iteration and fmi3EnterStepMode lead to Step Mode."""
    c = b.instantiate(state, event_mode=True, early_return=True)
    assert c, b.messages()[-3:]
    assert b.dll.fmi3SetFloat64(c, vrs3([b.by_name["t_kick"].valueReference]), 1, floats([t_kick]), 1) == OK
    initialize_into(b.dll, c, state, (EVENT, STEP, TERM))
    if state == STEP:
        assert _update(b.dll, c) == OK and b.dll.fmi3EnterStepMode(c) == OK
    return c


def _update(dll, c) -> int:
    flags, time = [C.c_bool() for _ in range(5)], C.c_double()
    return dll.fmi3UpdateDiscreteStates(c, *map(C.byref, flags), C.byref(time))


def _step(dll, c, t: float, h: float) -> tuple[int, bool, bool, bool, float]:
    """fmi3DoStep: (status, eventHandlingNeeded, terminateSimulation, earlyReturn, lastSuccessfulTime)."""
    flags, last = [C.c_bool() for _ in range(3)], C.c_double()
    status = dll.fmi3DoStep(c, t, h, True, *map(C.byref, flags), C.byref(last))
    return (status, *(f.value for f in flags), last.value)


@pytest.mark.parametrize("state", CS_EVENT_STATES)
@pytest.mark.parametrize("function", sorted({*CS_EVENT_ALLOWED, "fmi3DoStep"}))
def test_co_simulation_event_mode_functions_in_every_state(ball3, function, state):
    """fmi3EnterEventMode, fmi3UpdateDiscreteStates, fmi3EnterStepMode and fmi3DoStep of a
    Co-Simulation instance with event mode: fmi3OK inside their rows, fmi3Error with a line naming
    the function outside them."""
    c = _cs_event_instance(ball3, state)
    try:
        ball3.log.clear()
        d = ball3.dll
        status = {
            "fmi3EnterEventMode": lambda: d.fmi3EnterEventMode(c),
            "fmi3UpdateDiscreteStates": lambda: _update(d, c),
            "fmi3EnterStepMode": lambda: d.fmi3EnterStepMode(c),
            "fmi3DoStep": lambda: _step(d, c, 0.0, 1e-3)[0],
        }[function]()
        allowed = (CS_EVENT_ALLOWED | {"fmi3DoStep": CS_ALLOWED["fmi3DoStep"]})[function]
        if state in allowed:
            assert status == OK, (function, state, ball3.messages()[-3:])
        else:
            assert status == ERROR, (function, state, status)
            assert any(m.startswith(f"{function} may not be called in ") for m in ball3.messages())
    finally:
        ball3.dll.fmi3FreeInstance(c)


def _cs_clocks_instance(b: Binary3, state: str):
    """A TestCsClocks Co-Simulation instance with event mode in ``state`` (as _cs_event_instance)."""
    c = b.instantiate(state, event_mode=True, early_return=True)
    assert c, b.messages()[-3:]
    initialize_into(b.dll, c, state, (EVENT, STEP, TERM))
    if state == STEP:
        assert _update(b.dll, c) == OK and b.dll.fmi3EnterStepMode(c) == OK
    return c


def _intervals(b: Binary3, c, names: list[str]) -> tuple[int, list[float], list[int]]:
    """fmi3GetIntervalDecimal of the clocks ``names``: (status, intervals, qualifiers)."""
    n = len(names)
    vrs, intervals, qualifiers = vrs3([b.by_name[x].valueReference for x in names]), floats([0.0] * n), (C.c_int * n)()
    b.dll.fmi3GetIntervalDecimal.restype = C.c_int  # (no prototype: the instance as a pointer)
    status = b.dll.fmi3GetIntervalDecimal(C.c_void_p(c), vrs, C.c_size_t(n), intervals, qualifiers)
    return status, list(intervals), list(qualifiers)


def _shifts(b: Binary3, c, names: list[str]) -> tuple[int, list[float]]:
    n = len(names)
    shifts = floats([0.0] * n)
    b.dll.fmi3GetShiftDecimal.restype = C.c_int
    vrs = vrs3([b.by_name[x].valueReference for x in names])
    return b.dll.fmi3GetShiftDecimal(C.c_void_p(c), vrs, C.c_size_t(n), shifts), list(shifts)


@pytest.mark.parametrize("state", CS_EVENT_STATES)
@pytest.mark.parametrize("function", sorted(CS_CLOCK_ALLOWED))
def test_co_simulation_clock_functions_in_every_state(function, state):
    """fmi3GetIntervalDecimal and fmi3GetShiftDecimal of an FMU with clocks in Co-Simulation: fmi3OK
    inside their rows, fmi3Error with a line naming the function outside them."""
    b = binary3("TestCsClocks")
    c = _cs_clocks_instance(b, state)
    try:
        b.log.clear()
        if function == "fmi3GetIntervalDecimal":
            status = _intervals(b, c, ["fixed_clock", "changing_clock"])[0]
        else:
            status = _shifts(b, c, ["fixed_clock", "tunable_clock"])[0]
        if state in CS_CLOCK_ALLOWED[function]:
            assert status == OK, (function, state, b.messages()[-3:])
        else:
            assert status == ERROR, (function, state, status)
            assert any(m.startswith(f"{function} may not be called in ") for m in b.messages()), b.messages()
    finally:
        b.dll.fmi3FreeInstance(c)


def test_co_simulation_clock_intervals_follow_the_parameters_and_the_events():
    """FMI 3.0 section 2.2.9: in Initialization Mode the fixed, tunable and changing clocks' intervals
    are their parameters' (fmi3IntervalChanged), a countdown's not yet known; once told, unchanged; a
    triggered clock has none, a constant one is unchanged; shifts are those of variables.toml."""
    b = binary3("TestCsClocks")
    c = _cs_clocks_instance(b, INIT)
    asked = ["fixed_clock", "tunable_clock", "changing_clock", "countdown_clock", "sample_clock"]
    changed, unchanged, unknown = 2, 1, 0
    try:
        assert b.dll.fmi3SetFloat64(c, vrs3([b.by_name["T_fixed"].valueReference]), 1, floats([0.75]), 1) == OK
        status, intervals, qualifiers = _intervals(b, c, asked)
        assert status == OK, b.messages()[-3:]
        assert intervals[:3] == [0.75, 0.25, 0.125] and intervals[4] == 0.375
        assert qualifiers == [changed, changed, changed, unknown, unchanged]
        assert _intervals(b, c, asked)[2] == [unchanged, unchanged, unchanged, unknown, unchanged]
        assert _shifts(b, c, ["fixed_clock", "tunable_clock", "sample_clock"]) == (OK, [0.125, 0.0, 0.0])
        b.log.clear()
        assert _intervals(b, c, ["trigger_clock"])[0] == ERROR
        assert any("trigger_clock is a triggered clock: it has no interval" in m for m in b.messages()), b.messages()
        # after initialization, in Event Mode: told again; the changing clock's activation tells its next
        assert b.dll.fmi3ExitInitializationMode(c) == OK
        assert _intervals(b, c, asked)[2] == [changed, changed, changed, unknown, unchanged]
        assert _update(b.dll, c) == OK and b.dll.fmi3EnterStepMode(c) == OK
        assert _step(b.dll, c, 0.0, 0.125)[0] == OK and b.dll.fmi3EnterEventMode(c) == OK
        changing = vrs3([b.by_name["changing_clock"].valueReference])
        assert b.dll.fmi3SetClock(c, changing, 1, (C.c_bool * 1)(True)) == OK, b.messages()[-3:]
        assert _update(b.dll, c) == OK
        assert _intervals(b, c, ["changing_clock", "countdown_clock"])[1:] == ([0.25, 0.0], [changed, unknown])
    finally:
        b.dll.fmi3FreeInstance(c)


def test_without_event_mode_used_the_instance_steps_through_its_events_and_has_no_event_mode(ball3):
    c = ball3.instantiate("internal")
    try:
        initialize_into(ball3.dll, c, STEP, (STEP,))
        status, event, terminate, early, last = _step(ball3.dll, c, 0.0, 1.0)  # the first bounce inside
        assert (status, event, terminate, early, last) == (OK, False, False, False, 1.0)
        ball3.log.clear()
        assert ball3.dll.fmi3EnterEventMode(c) == ERROR
        assert ball3.messages() == ["fmi3EnterEventMode: the instance was instantiated with eventModeUsed = false"]
    finally:
        ball3.dll.fmi3FreeInstance(c)


def test_a_step_returns_early_at_the_bounce_for_the_importers_event_mode(ball3):
    """From h0 = 1 m at rest: the step of 1 s ends at the first bounce, sqrt(2 h0 / g), before it
    (h = 0, falling at sqrt(2 g h0)); the event update makes the ball rebound at e times that; a step
    ending exactly at an event asks for event handling without an early return (the kick later)."""
    d, g, e = ball3.dll, 9.81, 0.7
    bounce, impact = (2.0 / g) ** 0.5, (2.0 * g) ** 0.5
    c = _cs_event_instance(ball3, STEP, t_kick=5.0)
    vr = ball3.by_name
    h_v = vrs3([vr["h"].valueReference, vr["v"].valueReference])
    try:
        status, event, terminate, early, last = _step(d, c, 0.0, 1.0)
        assert (status, event, terminate, early) == (OK, True, False, True) and abs(last - bounce) <= 1e-15
        values = floats([0.0, 0.0])
        assert d.fmi3GetFloat64(c, h_v, 2, values, 2) == OK
        assert values[0] == 0.0 and abs(values[1] + impact) <= 1e-12
        assert d.fmi3EnterEventMode(c) == OK and _update(d, c) == OK and d.fmi3EnterStepMode(c) == OK
        assert d.fmi3GetFloat64(c, h_v, 2, values, 2) == OK
        assert values[0] == 0.0 and abs(values[1] - e * impact) <= 1e-12
        # the next bounce 2 e impact / g later: a step ending exactly there
        flight = 2.0 * values[1] / g
        status, event, terminate, early, at = _step(d, c, last, flight)
        assert (status, event, terminate, early, at) == (OK, True, False, False, last + flight)
    finally:
        d.fmi3FreeInstance(c)


ME_MODELS = [m for m in FMI3_MODELS if "ModelExchange" in load_model(ROOT / "models_src" / m).interfaces]


START_VALUE_FMUS = sorted(FMI3_FMUS.glob("*.fmu")) + sorted((FMI3_FMUS / "scheduled").glob("*.fmu"))


def instantiated(path: Path):
    """(dll, instance, model description, its log) of an FMI 3.0 FMU just instantiated, for
    Co-Simulation or, a Scheduled Execution build, for that."""
    md, unzipped, log = read_model_description(str(path)), extract(str(path)), []
    dll = open_library3(library_path(unzipped, md))
    logger = fmi3LogMessageCallback(lambda env, status, category, message: log.append(message.decode()))
    head = (b"start", md.instantiationToken.encode(), b"", False, False)
    if md.coSimulation:
        c = dll.fmi3InstantiateCoSimulation(*head, False, False, None, 0, None, logger, None)
    else:
        dll.fmi3InstantiateScheduledExecution.restype = C.c_void_p
        c = dll.fmi3InstantiateScheduledExecution(*head, None, logger, None, None, None)
    assert c, log
    return dll, c, md, log, logger


@pytest.mark.parametrize("path", START_VALUE_FMUS, ids=lambda p: f"{p.parent.name}/{p.stem}")
def test_start_values_read_in_instantiated_are_the_model_descriptions(path):
    """FMI 3.0 section 2.3.2: in Instantiated an importer reads the start values; every variable of
    every type (time is read-only, clocks are no values) answers, and each one with a start gives
    it, element by element, as modelDescription.xml writes it."""
    dll, c, md, log, _logger = instantiated(path)
    values, wrong = Values(md), []
    try:
        for type_, variables in values.variables.items():
            status, got = values.transfer(dll, c, type_, variables, setting=False)
            assert status == OK, f"fmi3Get{type_} in Instantiated: {log[-2:]}"
            expected = [e for v in variables for e in start_elements(v, values.count[id(v)])]
            if type_ == "Float32":
                expected = [None if e is None else float(np.float32(e)) for e in expected]
            names = [v.name for v in variables for _ in range(values.count[id(v)])]
            wrong += [(name, g, e) for name, g, e in zip(names, got, expected, strict=True) if e is not None and g != e]
        assert wrong == [], wrong
    finally:
        dll.fmi3FreeInstance(c)


@pytest.mark.parametrize(
    ("driver_type", "model"),
    [(CsDriver, m) for m in FMI3_MODELS] + [(MeDriver, m) for m in ME_MODELS] + [(SeDriver, m) for m in SE_MODELS],
    ids=lambda x: x if isinstance(x, str) else x.interface,
)
def test_every_function_in_every_state(driver_type, model):
    """Every function of each interface of every FMI 3.0 FMU in every state of an instance of it
    (the error state where a step can be made to fail: TestCounter, the drive): fmi3OK inside the
    table's row, fmi3Error with a line naming the function outside it. A get reads every variable of
    its type, a set writes every input of its type (Values)."""
    driver = driver_type(binary3(model, FMI3_FMUS / "scheduled" if driver_type is SeDriver else FMI3_FMUS))
    assert driver.refusals() == []


@pytest.mark.parametrize("function", ME_ONLY)
def test_a_model_exchange_function_on_a_co_simulation_instance_is_refused(pendulum3, function):
    """In every state of a Co-Simulation instance (of the FMU that offers both interfaces), with a
    line naming the function: its row holds no state of that instance, or the function checks the
    interface (the state-vector functions in Initialization Mode, Terminated, ...)."""
    driver, me = CsDriver(pendulum3), MeDriver(pendulum3)
    for state in (INST, INIT, STEP, TERM):
        c = driver.instance_in(state)
        try:
            pendulum3.log.clear()
            assert me.call(function, c, state) == ERROR, f"{function} on a Co-Simulation instance in {state}"
            assert any(m.startswith(function) for m in pendulum3.messages()), pendulum3.messages()
        finally:
            pendulum3.dll.fmi3FreeInstance(c)


def test_do_step_on_a_model_exchange_instance_is_refused(pendulum3):
    me = MeDriver(pendulum3)
    c = me.instance_in(CT)
    try:
        pendulum3.log.clear()
        assert CsDriver(pendulum3).do_step(c, 0.0) == ERROR
        assert pendulum3.messages()[-1].startswith("fmi3DoStep may not be called in Continuous-Time Mode")
    finally:
        pendulum3.dll.fmi3FreeInstance(c)


def test_model_exchange_refuses_bad_state_vectors_and_null_results(pendulum3):
    """Wrong lengths, NaN states and NULL result pointers: fmi3Error, a line naming the function,
    and the states unchanged."""
    me = MeDriver(pendulum3)
    d, nx = me.dll, me.nx
    c = me.instance_in(CT)
    try:
        before = floats([0.0] * nx)
        assert d.fmi3GetContinuousStates(c, before, nx) == OK
        for function, args in (
            ("fmi3SetContinuousStates", (floats([0.1] * (nx + 1)), nx + 1)),
            ("fmi3SetContinuousStates", (floats([math.nan] * nx), nx)),
            ("fmi3GetContinuousStateDerivatives", (floats([0.0] * nx), nx - 1)),
            ("fmi3GetNominalsOfContinuousStates", (None, nx)),
            ("fmi3GetEventIndicators", (floats([0.0]), 1)),
        ):
            pendulum3.log.clear()
            assert getattr(d, function)(c, *args) == ERROR, function
            assert pendulum3.messages()[-1].startswith(f"{function}: "), pendulum3.messages()
        assert d.fmi3SetTime(c, math.inf) == ERROR
        assert d.fmi3CompletedIntegratorStep(c, True, None, None) == ERROR
        after = floats([0.0] * nx)
        assert d.fmi3GetContinuousStates(c, after, nx) == OK and list(after) == list(before)
    finally:
        d.fmi3FreeInstance(c)


def _deserialize_state_of(d, donor, c, b: Binary3) -> int:
    state, size = C.c_void_p(None), C.c_size_t(0)
    assert d.fmi3GetFMUState(donor, C.byref(state)) == OK
    assert d.fmi3SerializedFMUStateSize(donor, state, C.byref(size)) == OK
    buf = C.create_string_buffer(size.value)
    assert d.fmi3SerializeFMUState(donor, state, buf, size.value) == OK
    d.fmi3FreeFMUState(donor, C.byref(state))
    d.fmi3FreeInstance(donor)
    b.log.clear()
    out = C.c_void_p(None)
    return d.fmi3DeserializeFMUState(c, buf, size.value, C.byref(out))


# functions refused in every state (their capability flag is false), with arguments that would be
# fine otherwise; a value type without variables takes an empty call and refuses any value reference
REFUSED = {
    "fmi3EnterStepMode": [],
    "fmi3EvaluateDiscreteStates": [],
    "fmi3EnterConfigurationMode": [],
    "fmi3ExitConfigurationMode": [],
    "fmi3GetNumberOfVariableDependencies": [1, None],
    "fmi3GetVariableDependencies": [1, None, None, None, None, 0],
    "fmi3GetDirectionalDerivative": [None, 0, None, 0, None, 0, None, 0],
    "fmi3GetAdjointDerivative": [None, 0, None, 0, None, 0, None, 0],
    "fmi3GetOutputDerivatives": [None, 0, None, None, 0],
    **{f"fmi3{k}IntervalDecimal": [None, 0, None, None][: 4 if k == "Get" else 3] for k in ("Get", "Set")},
    **{f"fmi3{k}IntervalFraction": [None, 0, None, None, None][: 5 if k == "Get" else 4] for k in ("Get", "Set")},
    **{f"fmi3{k}ShiftDecimal": [None, 0, None] for k in ("Get", "Set")},
    **{f"fmi3{k}ShiftFraction": [None, 0, None, None] for k in ("Get", "Set")},
    "fmi3ActivateModelPartition": [1, C.c_double(0.0)],
    **{f"fmi3{k}Clock": [None, 0, None] for k in ("Get", "Set")},
}
# FMI 3.0's own types TestCounter has no variables of, in Step Mode (inside their rows): like a Clock,
# an empty call is fine and any value reference is unknown
NO_VARIABLES_OF = {
    **{f"fmi3{k}{t}": [None, 0, None, 0] for k in ("Get", "Set") for t in FMI3_OWN_TYPES if t != "Binary"},
    **{f"fmi3{k}Binary": [None, 0, None, None, 0] for k in ("Get", "Set")},
}
REFUSED_OR_EMPTY = REFUSED | NO_VARIABLES_OF
NO_VARIABLES = {
    f for f in REFUSED_OR_EMPTY if re.match(r"fmi3(Get|Set)(Float32|U?Int(8|16|64)|UInt32|Binary|Clock)$", f)
}


@pytest.mark.parametrize("function", sorted(REFUSED_OR_EMPTY))
def test_a_missing_capability_is_refused_with_a_line_naming_the_function(counter, function):
    c = CsDriver(counter).instance_in(STEP)
    try:
        f = getattr(counter.dll, function)
        f.restype = C.c_int
        counter.log.clear()
        args = REFUSED_OR_EMPTY[function]
        instance = C.c_void_p(c)  # untyped foreign function: a pointer, not a C int
        if function in NO_VARIABLES:  # an empty call is fine; any value reference is unknown
            assert f(instance, *args) == OK
            args = [vrs3([1]), 1] + args[2:]
        assert f(instance, *args) == ERROR
        if function in NO_VARIABLES:
            assert any(m.startswith(f"{function}: ") for m in counter.messages()), counter.messages()
        else:  # the line of fmugen's capability table, from which the XML's flags come too
            assert refusal_line(build_of_fmu(counter.path), function) in counter.messages(), counter.messages()
    finally:
        counter.dll.fmi3FreeInstance(c)


def test_the_functions_refused_are_those_the_capability_table_refuses(counter):
    """The table's refusals of the Co-Simulation build, but the instantiations (and their arguments),
    which the test below calls: every one is among those called above."""
    table = {k for k in refused(build_of_fmu(counter.path)) if "Instantiate" not in k and "_" not in k}
    assert table == set(REFUSED) - NO_VARIABLES


def test_instantiation_refuses_a_wrong_token_event_mode_and_model_exchange(counter):
    counter.log.clear()
    assert not counter.instantiate("bad", token="{00000000-0000-0000-0000-000000000000}")
    assert any(m.startswith("fmi3InstantiateCoSimulation: GUID") for m in counter.messages()), counter.messages()
    assert not counter.dll.fmi3InstantiateCoSimulation(
        b"e",
        counter.md.instantiationToken.encode(),
        b"",
        False,
        False,
        True,
        False,
        None,
        0,
        None,
        counter.logger,
        None,
    )
    assert counter.messages()[-1] == refusal_line(
        build_of_fmu(counter.path), "fmi3InstantiateCoSimulation_eventModeUsed"
    )
    assert not counter.dll.fmi3InstantiateModelExchange(
        b"m", counter.md.instantiationToken.encode(), b"", False, False, None, counter.logger
    )
    assert counter.messages()[-1] == (
        "fmi3InstantiateModelExchange: TestCounter offers Co-Simulation only: its "
        "modelDescription.xml has no <ModelExchange>"
    )


# --------------------------------------------------------------------------------------- values
def test_bad_values_are_refused_and_change_nothing(pair):
    """NaN and +-Inf into every Float64 parameter and input, a value reference of another type,
    time, an unknown one, a wrong nValues: fmi3Error, a log line naming fmi3SetFloat64 (and the
    variable), and the start values still in place after initialization."""
    fmu2, b = pair
    c = b.instantiate()
    d = b.dll
    settable = [v for v in b.md.modelVariables if v.type == "Float64" and v.causality in ("parameter", "input")]
    try:
        for v in settable:
            n = int(v.dimensions[0].start) if v.dimensions else 1
            for bad in (math.nan, math.inf, -math.inf):
                b.log.clear()
                assert d.fmi3SetFloat64(c, vrs3([v.valueReference]), 1, floats([bad] * n), n) == ERROR
                assert b.messages() and b.messages()[-1].startswith(f"fmi3SetFloat64: {v.name}"), b.messages()[-1:]
            assert d.fmi3SetFloat64(c, vrs3([v.valueReference]), 1, floats([0.0] * (n + 1)), n + 1) == ERROR
            assert "nValues" in b.messages()[-1]
        others = [v.valueReference for v in b.md.modelVariables if v.type != "Float64"]
        for vr in others[:1] + [0, 10_000]:
            assert d.fmi3SetFloat64(c, vrs3([vr]), 1, floats([1.0]), 1) == ERROR
            assert b.messages()[-1].startswith(f"fmi3SetFloat64: value reference {vr} ")
        assert d.fmi3EnterInitializationMode(c, False, 0.0, 0.0, False, 0.0) == OK
        assert d.fmi3ExitInitializationMode(c) == OK
        for v in settable:
            n = int(v.dimensions[0].start) if v.dimensions else 1
            out = (C.c_double * n)()
            assert d.fmi3GetFloat64(c, vrs3([v.valueReference]), 1, out, n) == OK
            assert list(out) == [float(x) for x in v.start.split()] * (n // len(v.start.split())), v.name
        out = (C.c_double * 1)()
        assert d.fmi3GetFloat64(c, vrs3([0]), 1, out, 1) == OK and out[0] == 0.0  # time
    finally:
        d.fmi3FreeInstance(c)


# ------------------------------------------------------------------------------------ FMU states
def _serialize(d, c, state) -> bytes:
    size = C.c_size_t(0)
    assert d.fmi3SerializedFMUStateSize(c, state, C.byref(size)) == OK
    buf = C.create_string_buffer(size.value)
    assert d.fmi3SerializeFMUState(c, state, buf, size.value) == OK
    return buf.raw


def test_fmu_state_round_trip_and_serialization(pair):
    """Get a state after 50 steps, run 50 more; set the state and run them again; deserialize it
    into a fresh instance and run them there: the same bits three times. A corrupted or FMI 2.0
    serialized state is refused with a line naming fmi3DeserializeFMUState."""
    fmu2, b = pair
    d = b.dll
    run = Run3(fmu2, b).initialize()
    fresh = Run3(fmu2, b, "fresh").initialize()
    try:
        run.run(0, 50)
        state = C.c_void_p(None)
        assert d.fmi3GetFMUState(run.comp, C.byref(state)) == OK
        t_state = run.time  # the same communication points again (the supervisor's path is a function of t)
        first = run.run(50, 50)
        assert d.fmi3SetFMUState(run.comp, state) == OK
        run.time = t_state
        assert run.run(50, 50) == first
        data = _serialize(d, run.comp, state)
        restored = C.c_void_p(None)
        assert d.fmi3DeserializeFMUState(fresh.comp, data, len(data), C.byref(restored)) == OK
        assert d.fmi3SetFMUState(fresh.comp, restored) == OK
        fresh.time = t_state
        assert fresh.run(50, 50) == first
        corrupted = bytearray(data)
        corrupted[len(data) // 2] ^= 0x10
        b.log.clear()
        assert d.fmi3DeserializeFMUState(fresh.comp, bytes(corrupted), len(data), C.byref(restored)) == ERROR
        assert b.messages()[-1].startswith("fmi3DeserializeFMUState: ")
        fmi2_state = _fmi2_serialized_state(fmu2)
        assert d.fmi3DeserializeFMUState(fresh.comp, fmi2_state, len(fmi2_state), C.byref(restored)) == ERROR
        for s in (state, restored):
            assert d.fmi3FreeFMUState(run.comp, C.byref(s)) == OK
    finally:
        run.free()
        fresh.free()


def _fmi2_serialized_state(fmu2: R.FmuBinary) -> bytes:
    inst = R.Instance(fmu2).initialize()
    state = inst.get_state()
    status, data = R.serialize(fmu2.lib, inst.comp, state)
    assert status == OK
    inst.free_state(state)
    inst.free()
    return data


# --------------------------------------------------------------------------------------- threads
def test_two_instances_on_two_threads_are_bitwise_serial_runs(pair):
    fmu2, b = pair
    serial = [Run3(fmu2, b, f"serial{i}").initialize() for i in range(2)]
    expected = [serial[i].run(1000 * i, 300) for i in range(2)]
    for r in serial:
        r.free()
    runs = [Run3(fmu2, b, f"thread{i}").initialize() for i in range(2)]
    results, errors = [None, None], []

    def work(i):
        try:
            results[i] = runs[i].run(1000 * i, 300)
        except BaseException as exc:  # noqa: BLE001 - re-raised below
            errors.append(exc)

    threads = [threading.Thread(target=work, args=(i,)) for i in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for r in runs:
        r.free()
    assert not errors, errors
    assert results == expected


# ---------------------------------------------------------------------------------- source build
@pytest.mark.skipif(
    "MROBOT_FMU_DIR" in __import__("os").environ,
    reason="compares with the default build's binary (fmpy compiles with its own flags)",
)
@pytest.mark.slow
def test_the_source_fmu_rebuilt_by_fmpy_gives_bitwise_the_shipped_results(tmp_path):
    """sources/ with buildDescription.xml is enough: `python -m fmpy compile` on the FMU without
    binaries/ builds a binary that simulates bit for bit like the shipped one (see
    tests/fmu/test_source_fmu.py for why bitwise holds on x86-64)."""
    from fmpy import simulate_fmu

    shipped = FMI3_FMUS / "MRobotArm.fmu"
    rebuilt = tmp_path / shipped.name
    with zipfile.ZipFile(shipped) as zin, zipfile.ZipFile(rebuilt, "w", zipfile.ZIP_DEFLATED) as zout:
        for item in zin.infolist():
            if not item.filename.startswith("binaries/"):
                zout.writestr(item, zin.read(item.filename))
    result = subprocess.run(
        [sys.executable, "-m", "fmpy", "compile", str(rebuilt)], capture_output=True, text=True, timeout=600
    )
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-2000:]
    assert f"binaries/{PLATFORM}/MRobotArm.so" in zipfile.ZipFile(rebuilt).namelist()
    a, b = (simulate_fmu(str(p), stop_time=0.05) for p in (shipped, rebuilt))
    assert all(np.array_equal(a[n], b[n]) for n in a.dtype.names)
