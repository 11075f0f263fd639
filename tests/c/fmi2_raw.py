"""Raw FMI 2.0 calls into an FMU binary through ctypes, for the robustness tests.

fmpy's FMU2Slave raises on every non-OK status and never calls a function out of order; the
robustness tests need the bare status, calls in any order (also with a NULL instance) and every
log line the FMU emits. This module loads binaries/linux64/<id>.so of an extracted FMU with the
project's FMU layer (cosim/fmi/fmi2.py: every fmi2 prototype of fmi2Functions.h, the status table, the
callbacks with libc's own calloc/free) and captures log lines per instance.
"""

from __future__ import annotations

import ctypes as C
import glob
import math
import shutil
import threading
from dataclasses import dataclass
from pathlib import Path

import pytest
from fmpy import extract, read_model_description
from fmpy.fmi2 import fmi2CallbackFunctions  # noqa: F401 - the tests build an empty one

from cosim.fmi.base import DISCARD, ERROR, FATAL, OK, PENDING, STATUS_NAMES, WARNING, short_status  # noqa: F401
from cosim.fmi.fmi2 import PROTOTYPES, callbacks, open_library  # noqa: F401
from models_src.tools.fmugen.capabilities import LOG_CATEGORY_NAMES

ROOT = Path(__file__).resolve().parents[2]
STATUS = [short_status(s) for s in range(len(STATUS_NAMES))]  # "OK" .. "Pending", for messages
ME, CS = 0, 1
DO_STEP_STATUS, PENDING_STATUS, LAST_SUCCESSFUL_TIME, TERMINATED = range(4)
# the log categories of fmugen's capability table, from which the FMUs' XML and C take theirs
LOG_CATEGORIES = list(LOG_CATEGORY_NAMES)

_libc = C.CDLL(None)
_libc.malloc.restype, _libc.malloc.argtypes = C.c_void_p, [C.c_size_t]
_libc.free.restype, _libc.free.argtypes = None, [C.c_void_p]


def fmu_dir() -> Path:
    """The FMU folder the session tests (MROBOT_FMU_DIR or the checkout's fmus/)."""
    from helpers import FMUS

    return FMUS


def model_fmus() -> list[str]:
    """Every FMU of the project, without the test-only FMUs named Test*: those in the FMU folder
    and those the sources describe (models_src/*/variables.toml; the session builds them after
    collection, so a model added since the last build is covered, and fails if it does not build)."""
    built = {Path(p).stem for p in glob.glob(str(fmu_dir() / "*.fmu"))}
    sources = {p.parent.name for p in (ROOT / "models_src").glob("*/variables.toml")}
    return sorted(n for n in built | sources if not n.startswith("Test"))


@dataclass
class Variable:
    name: str
    type: str  # Real, Integer, Boolean, String (Enumeration counts as Integer)
    vr: int
    causality: str
    variability: str
    start: object
    min: float
    max: float
    positive: bool  # refused at <= 0 (variables.toml `positive`; the XML can only say min = 0)


class FmuBinary:
    """One FMU, extracted and dlopened once; instances log into ``self.log[name]``."""

    def __init__(self, fmu: Path):
        self.path = Path(fmu)
        self.md = read_model_description(str(fmu))
        self.guid = self.md.guid
        self.identifier = self.md.coSimulation.modelIdentifier
        de = self.md.defaultExperiment
        self.step_size = float(de.stepSize) if de is not None and de.stepSize is not None else None
        self.dir = extract(str(fmu))
        self.so = Path(self.dir) / "binaries" / "linux64" / f"{self.identifier}.so"
        self.lib = open_library(self.so)
        missing = [name for name in PROTOTYPES if not hasattr(self.lib, name)]
        assert not missing, f"{self.so} does not export {', '.join(missing)}"
        self.variables = self._variables()
        self.log: list[tuple[str, int, str, str]] = []  # (instance, status, category, message)
        self._lock = threading.Lock()
        self.callbacks = callbacks(self._on_log)

    def _variables(self) -> list[Variable]:
        positive = _positive_names(self.md.modelName)
        out = []
        for v in self.md.modelVariables:
            vtype = "Integer" if v.type == "Enumeration" else v.type
            start = v.start
            if start is not None and vtype == "Real":
                start = float(start)
            elif start is not None and vtype == "Integer":
                start = int(start)
            elif start is not None and vtype == "Boolean":
                start = start in (True, "true", "1", 1)
            out.append(
                Variable(
                    v.name,
                    vtype,
                    v.valueReference,
                    v.causality,
                    v.variability,
                    start,
                    float(v.min) if v.min is not None else -math.inf,
                    float(v.max) if v.max is not None else math.inf,
                    v.name in positive,
                )
            )
        return out

    def _on_log(self, name: str, status: int, category: str, message: str):
        with self._lock:
            self.log.append((name, status, category, message))

    def instantiate(
        self,
        name: str = "instance",
        guid: str | None = None,
        fmu_type: int = CS,
        logging_on: bool = False,
        resource: bytes | None = None,
    ):
        """Raw fmi2Instantiate: the component pointer (an int) or None."""
        res = resource if resource is not None else (Path(self.dir) / "resources").as_uri().encode()
        return self.lib.fmi2Instantiate(
            name.encode() if name is not None else None,
            fmu_type,
            (guid if guid is not None else self.guid).encode(),
            res,
            C.byref(self.callbacks),
            0,
            int(logging_on),
        )

    def by_type(self, vtype: str) -> list[Variable]:
        return [v for v in self.variables if v.type == vtype]

    def close(self):
        shutil.rmtree(self.dir, ignore_errors=True)


def _positive_names(model: str) -> set[str]:
    """Names declared `positive = true` in the model's variables.toml (strictly > 0 at set time)."""
    from models_src.tools.fmugen import spec

    folder = ROOT / "models_src" / model
    if not (folder / "variables.toml").exists():
        return set()
    return {s.name for s in spec.load_model(folder).scalars if s.positive}


# ---------------------------------------------------------------------------------- array helpers
def vrs(values) -> C.Array:
    return (C.c_uint * max(len(values), 1))(*values)


def reals(values) -> C.Array:
    return (C.c_double * max(len(values), 1))(*values)


def ints(values) -> C.Array:
    return (C.c_int * max(len(values), 1))(*values)


def strings(values) -> C.Array:
    return (C.c_char_p * max(len(values), 1))(*values)


def get_reals(lib, comp, refs) -> tuple[int, list[float]]:
    out = reals([0.0] * len(refs))
    status = lib.fmi2GetReal(comp, vrs(refs), len(refs), out)
    return status, list(out[: len(refs)])


def c_buffer(data: bytes) -> int:
    """A malloc'ed copy of ``data`` of exactly its length (a sanitizer catches a read past it).
    Free it with free_buffer."""
    p = _libc.malloc(max(len(data), 1))
    C.memmove(p, data, len(data))
    return p


def free_buffer(p: int) -> None:
    _libc.free(p)


def serialize(lib, comp, state) -> tuple[int, bytes]:
    """fmi2SerializedFMUstateSize + fmi2SerializeFMUstate: (status, bytes)."""
    size = C.c_size_t(0)
    status = lib.fmi2SerializedFMUstateSize(comp, state, C.byref(size))
    if status != OK:
        return status, b""
    buf = C.create_string_buffer(size.value)
    status = lib.fmi2SerializeFMUstate(comp, state, buf, size.value)
    return status, buf.raw[: size.value]


def deserialize(lib, comp, data: bytes) -> tuple[int, int | None]:
    """fmi2DeSerializeFMUstate from an exact-size C buffer: (status, new state pointer)."""
    p = c_buffer(data)
    state = C.c_void_p(None)
    try:
        status = lib.fmi2DeSerializeFMUstate(comp, p, len(data), C.byref(state))
    finally:
        free_buffer(p)
    return status, state.value


def get_state(lib, comp, reuse: int | None = None) -> tuple[int, int | None]:
    state = C.c_void_p(reuse)
    status = lib.fmi2GetFMUstate(comp, C.byref(state))
    return status, state.value


def free_state(lib, comp, state: int | None) -> int:
    s = C.c_void_p(state)
    return lib.fmi2FreeFMUstate(comp, C.byref(s))


# ------------------------------------------------------------------------- a driven instance
def input_signal(fmu: FmuBinary, step: int) -> tuple[list[int], list[float]]:
    """A deterministic, smooth, small excitation of every Real input around its start value."""
    inputs = [v for v in fmu.by_type("Real") if v.causality == "input"]
    refs = [v.vr for v in inputs]
    values = [
        (v.start or 0.0) + 0.05 * max(1.0, abs(v.start or 0.0)) * math.sin(0.37 * step + 1.3 * j)
        for j, v in enumerate(inputs)
    ]
    return refs, values


class Instance:
    """One instance driven through its nominal life cycle; every call must return OK."""

    def __init__(self, fmu: FmuBinary, name: str = "instance"):
        self.fmu, self.lib, self.name = fmu, fmu.lib, name
        self.comp = fmu.instantiate(name)
        assert self.comp, f"{fmu.identifier}: fmi2Instantiate failed: {fmu.log[-3:]}"
        self.real_vrs = [v.vr for v in fmu.by_type("Real")]
        self.time = 0.0

    def ok(self, status: int, what: str):
        assert status == OK, f"{self.fmu.identifier} {self.name}: {what} returned {STATUS[status]}: {self.fmu.log[-3:]}"

    def initialize(self, start: float = 0.0):
        self.ok(self.lib.fmi2SetupExperiment(self.comp, 0, 0.0, start, 0, 0.0), "fmi2SetupExperiment")
        self.ok(self.lib.fmi2EnterInitializationMode(self.comp), "fmi2EnterInitializationMode")
        self.ok(self.lib.fmi2ExitInitializationMode(self.comp), "fmi2ExitInitializationMode")
        self.time = start
        return self

    def reals(self) -> bytes:
        """Every Real, as the bytes of the doubles: a bitwise fingerprint of the outputs."""
        out = (C.c_double * len(self.real_vrs))()
        self.ok(self.lib.fmi2GetReal(self.comp, vrs(self.real_vrs), len(self.real_vrs), out), "fmi2GetReal")
        return bytes(out)

    def step(self, k: int, h: float | None = None) -> bytes:
        """Set the inputs of step k, do one step, return the Reals' fingerprint after it."""
        h = h or self.fmu.step_size
        refs, values = input_signal(self.fmu, k)
        if refs:
            self.ok(self.lib.fmi2SetReal(self.comp, vrs(refs), len(refs), reals(values)), "fmi2SetReal")
        self.ok(self.lib.fmi2DoStep(self.comp, self.time, h, 1), f"fmi2DoStep at t = {self.time}")
        self.time += h
        return self.reals()

    def run(self, first: int, n: int) -> list[bytes]:
        return [self.step(k) for k in range(first, first + n)]

    def get_state(self, reuse=None):
        status, state = get_state(self.lib, self.comp, reuse)
        self.ok(status, "fmi2GetFMUstate")
        return state

    def set_state(self, state, time: float):
        self.ok(self.lib.fmi2SetFMUstate(self.comp, state), "fmi2SetFMUstate")
        self.time = time

    def free_state(self, state):
        self.ok(free_state(self.lib, self.comp, state), "fmi2FreeFMUstate")

    def free(self):
        self.lib.fmi2FreeInstance(self.comp)
        self.comp = None


# ------------------------------------------------------------------------------- C harnesses
HARNESS_DIR = Path(__file__).resolve().parent


def fmi_headers() -> Path:
    """fmpy ships the FMI 2.0 headers in fmpy/c-code (the FMUs are built against the same ones)."""
    import fmpy

    return Path(fmpy.__file__).parent / "c-code"


def compile_harness(name: str, out_dir: Path, extra: tuple[str, ...] = ()) -> Path:
    """gcc tests/c/<name>.c into out_dir/<name>; -Werror, so a harness with a warning fails the test."""
    import subprocess

    exe = Path(out_dir) / name
    cmd = [
        "gcc",
        "-std=gnu99",
        "-O1",
        "-g",
        "-Wall",
        "-Wextra",
        "-Werror",
        f"-I{fmi_headers()}",
        str(HARNESS_DIR / f"{name}.c"),
        "-o",
        str(exe),
        "-ldl",
        "-lm",
        "-lpthread",
        *extra,
    ]
    result = subprocess.run(cmd, capture_output=True, text=True)
    assert result.returncode == 0, f"{' '.join(cmd)}\n{result.stderr}"
    return exe


def harness_arguments(fmu: FmuBinary) -> list[str]:
    """<binary> <guid> <step size> ... <number of Reals> [vr:start ...], as the harnesses take them.
    The harnesses read every Real as value references 0..n-1: fmugen numbers each type from 0."""
    real_vrs = sorted(v.vr for v in fmu.by_type("Real"))
    assert real_vrs == list(range(len(real_vrs))), f"{fmu.identifier}: Real value references are not 0..n-1"
    inputs = [f"{v.vr}:{v.start!r}" for v in fmu.by_type("Real") if v.causality == "input"]
    return [str(fmu.so), fmu.guid, repr(fmu.step_size), str(len(real_vrs))] + inputs


def fmi3_run_arguments(md, binary: str, steps: int) -> list[str]:
    """<binary> <token> <step size> <steps> <vr:n,...> [vr:start,... ...], as tests/c/fmi3_run.c takes
    them from an FMI 3.0 model description: every Float64 printed (arrays whole), every Float64 input
    driven around its start values."""
    from cosim.fmi.description import dimensions, start_values

    floats = [v for v in md.modelVariables if v.type == "Float64" and v.causality != "independent"]
    # every element of an array (of any dimension, or sized by a structural parameter's start)
    size = {v.valueReference: math.prod(dimensions(md, v)) for v in floats}
    starts = start_values(md)
    args = [
        str(binary),
        md.instantiationToken,
        repr(float(md.defaultExperiment.stepSize)),
        str(steps),
        ",".join(f"{v.valueReference}:{size[v.valueReference]}" for v in floats),
    ]
    for v in floats:
        if v.causality == "input":
            args.append(f"{v.valueReference}:" + ",".join(repr(float(x)) for x in starts[v.valueReference]))
    return args


def opened(identifier: str):
    """Generator for a pytest fixture: the built FMU of that name, loaded, closed afterwards."""
    binary = FmuBinary(fmu_dir() / f"{identifier}.fmu")
    yield binary
    binary.close()


def fmu_fixture(identifiers: list[str], scope: str = "function"):
    """A pytest fixture over the built FMUs of these names, each loaded and closed afterwards (bind it
    to a module-level name, e.g. ``fmu = R.fmu_fixture(FMUS)``)."""

    @pytest.fixture(scope=scope, params=identifiers)
    def fmu(request):
        yield from opened(request.param)

    return fmu


def harness_fixture(name: str):
    """A module-scoped pytest fixture: the C harness tests/c/<name>.c compiled once (compile_harness)."""

    @pytest.fixture(scope="module")
    def harness(tmp_path_factory):
        return compile_harness(name, tmp_path_factory.mktemp(name))

    return harness
