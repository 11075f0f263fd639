"""FMI 3.0 Co-Simulation FMUs for the master, behind the same instance interface as FMI 2.0's.

The master and its system files think in scalars of four types: ``arm.q[2]`` is a Real with a
value reference of its own. An FMI 3.0 FMU has array variables (``q``, one value reference, a
<Dimension>) and other type names (Float64, Int32). This module gives an FMI 3.0 FMU that scalar
view:

* ``scalar_variables(md)``: every element of every variable as a scalar in FMI 2.0 terms (``q[2]``,
  type Real, a value reference counted per type over the elements in declaration order), for
  cosim/system.py's checks and the master's value-reference arrays;
* ``Instance3``: one instantiated FMI 3.0 FMU with the FMI 2.0 instance's methods and raw
  functions (``fn["GetReal"]``, ``fn["DoStep"]``, ... and the same under ``raw.fmi2GetReal``),
  taking scalar value references and translating each call into FMI 3.0 calls on whole arrays
  (a set of some elements of an array sends the others as last set through it, or as their start
  values: parameters and inputs change only when the importer sets them, and FMI 3.0 reads no
  values in Instantiated, where parameters are set).

The raw functions are Python callables; the master's compiled loop (cosim/native) calls the fmi3
functions themselves instead, on the same element buffers (``Instance3.native_call``).
"""

from __future__ import annotations

import ctypes
from collections import deque
from ctypes import POINTER, byref, c_bool, c_char_p, c_double, c_int, c_int32, c_size_t, c_uint32, c_void_p
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace

import numpy as np
from fmpy.fmi3 import fmi3LogMessageCallback
from fmpy.model_description import ScalarVariable

from .fmu import FMU_STATE_ARGUMENTS, INSTANCE_ONLY_CALLS, restore_fmu_state, serialized_fmu_state

FMI3_STATUS_NAMES = ("fmi3OK", "fmi3Warning", "fmi3Discard", "fmi3Error", "fmi3Fatal")
OK, WARNING, DISCARD, ERROR, FATAL = range(len(FMI3_STATUS_NAMES))
# FMI 3.0 type of each scalar type the master knows, and the C element type of its value arrays
FMI3_TYPE_OF = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean", "String": "String"}
SCALAR_TYPE_OF = {v: k for k, v in FMI3_TYPE_OF.items()}
# the FMI 3.0 call behind each raw function the master calls by its FMI 2.0 name (for error reports)
FMI3_CALL_OF = {
    "fmi2DoStep": "fmi3DoStep",
    **{f"fmi2{d}{s}": f"fmi3{d}{t}" for d in ("Get", "Set") for s, t in FMI3_TYPE_OF.items()},
}
C_TYPES3 = {"Float64": c_double, "Int32": c_int32, "Boolean": c_bool, "String": c_char_p}
PLATFORM = "x86_64-linux"

_vr, _inst = POINTER(c_uint32), c_void_p


def fmi3_state_call(name: str) -> str:
    """The FMI 3.0 name of an FMU state call named as in FMI 2.0: fmi3GetFMUState for GetFMUstate."""
    return "fmi3" + name.replace("FMUstate", "FMUState").replace("DeSerialize", "Deserialize")


PROTOTYPES3 = {  # name: (restype, argtypes), as in fmi3FunctionTypes.h (the functions used here and in the tests)
    "fmi3GetVersion": (c_char_p, []),
    "fmi3SetDebugLogging": (c_int, [_inst, c_bool, c_size_t, POINTER(c_char_p)]),
    "fmi3InstantiateCoSimulation": (
        c_void_p,
        [
            c_char_p,
            c_char_p,
            c_char_p,
            c_bool,
            c_bool,
            c_bool,
            c_bool,
            _vr,
            c_size_t,
            c_void_p,
            fmi3LogMessageCallback,
            c_void_p,
        ],
    ),
    "fmi3InstantiateModelExchange": (
        c_void_p,
        [c_char_p, c_char_p, c_char_p, c_bool, c_bool, c_void_p, fmi3LogMessageCallback],
    ),
    "fmi3FreeInstance": (None, [_inst]),
    "fmi3EnterInitializationMode": (c_int, [_inst, c_bool, c_double, c_double, c_bool, c_double]),
    **{f"fmi3{name}": (c_int, [_inst]) for name in (*INSTANCE_ONLY_CALLS, "EnterStepMode")},
    **{f"fmi3Get{t}": (c_int, [_inst, _vr, c_size_t, POINTER(ct), c_size_t]) for t, ct in C_TYPES3.items()},
    **{f"fmi3Set{t}": (c_int, [_inst, _vr, c_size_t, POINTER(ct), c_size_t]) for t, ct in C_TYPES3.items()},
    "fmi3GetInt8": (c_int, [_inst, _vr, c_size_t, POINTER(ctypes.c_int8), c_size_t]),
    **{fmi3_state_call(name): (c_int, [_inst, *arguments]) for name, arguments in FMU_STATE_ARGUMENTS.items()},
    "fmi3DoStep": (
        c_int,
        [_inst, c_double, c_double, c_bool, POINTER(c_bool), POINTER(c_bool), POINTER(c_bool), POINTER(c_double)],
    ),
    # Model Exchange
    "fmi3GetNumberOfContinuousStates": (c_int, [_inst, POINTER(c_size_t)]),
    "fmi3GetNumberOfEventIndicators": (c_int, [_inst, POINTER(c_size_t)]),
    **{
        f"fmi3{name}": (c_int, [_inst, POINTER(c_double), c_size_t])
        for name in (
            "GetContinuousStates",
            "GetContinuousStateDerivatives",
            "GetNominalsOfContinuousStates",
            "GetEventIndicators",
            "SetContinuousStates",
        )
    },
    "fmi3SetTime": (c_int, [_inst, c_double]),
    "fmi3CompletedIntegratorStep": (c_int, [_inst, c_bool, POINTER(c_bool), POINTER(c_bool)]),
    "fmi3UpdateDiscreteStates": (c_int, [_inst, *[POINTER(c_bool)] * 5, POINTER(c_double)]),
}


def fmi3_status_name(status: int) -> str:
    return FMI3_STATUS_NAMES[status] if 0 <= status < len(FMI3_STATUS_NAMES) else str(status)


def is_fmi3(md) -> bool:
    return str(md.fmiVersion).startswith("3")


def open_library3(path: Path | str) -> ctypes.CDLL:
    """An FMI 3.0 FMU's shared library on its own, its fmi3 functions typed from PROTOTYPES3."""
    dll = ctypes.CDLL(str(path), mode=ctypes.RTLD_LOCAL)
    for name, (restype, argtypes) in PROTOTYPES3.items():
        f = getattr(dll, name, None)
        if f is not None:
            f.restype, f.argtypes = restype, argtypes
    return dll


def library_path(unzip_dir: str | Path, md, interface=None) -> Path:
    """The binary of ``interface`` (by default the FMU's Co-Simulation or Scheduled Execution one)."""
    interface = interface or md.coSimulation or md.scheduledExecution
    return Path(unzip_dir) / "binaries" / PLATFORM / f"{interface.modelIdentifier}.so"


# ----------------------------------------------------------------------------------- scalar view
@dataclass(frozen=True)
class Element:
    """Where a scalar of the view lives in the FMU: a variable's value reference and element index."""

    vr: int
    index: int
    size: int  # the variable's number of elements
    type: str  # FMI 3.0 type name


def _size(variable) -> int:
    size = 1
    for d in variable.dimensions:
        if d.start is None:
            raise ValueError(f"{variable.name}: an array whose size is a structural parameter is not supported")
        size *= int(d.start)
    return size


def _starts(variable, size: int) -> list:
    start = variable.start
    if start is None:
        return [None] * size
    values = start.split() if isinstance(start, str) and variable.type != "String" else [start]
    return values * size if len(values) == 1 else values


def scalar_view(md) -> tuple[dict[str, ScalarVariable], dict[tuple[str, int], Element]]:
    """(scalar name -> fmpy ScalarVariable in FMI 2.0 terms, (scalar type, scalar vr) -> Element).

    Names: ``q[1]`` .. ``q[n]`` for an array (row-major for more dimensions: ``A[1,2]``; ``der(q[1])``
    .. for a state derivative ``der(q)``), the name itself for a scalar. Value references: per scalar
    type, 0, 1, ... over the elements in the order of the FMI 3.0 value references. Variables of
    other FMI 3.0 types (and the independent variable)
    are left out."""
    scalars, where = {}, {}
    counters = {t: 0 for t in FMI3_TYPE_OF}
    for v in sorted(md.modelVariables, key=lambda v: v.valueReference):
        if v.type not in SCALAR_TYPE_OF or v.causality == "independent":
            continue
        stype, size = SCALAR_TYPE_OF[v.type], _size(v)
        dims = [int(d.start) for d in v.dimensions]
        for k, start in enumerate(_starts(v, size)):
            name = v.name if not dims else _element_name(v.name, ",".join(str(i + 1) for i in _unravel(k, dims)))
            s = ScalarVariable(name=name, valueReference=counters[stype])
            s.type, s.causality, s.variability, s.initial = stype, v.causality, v.variability, v.initial
            s.description, s.unit, s.min, s.max, s.start = v.description, v.unit, v.min, v.max, start
            scalars[name] = s
            where[(stype, counters[stype])] = Element(v.valueReference, k, size, v.type)
            counters[stype] += 1
    return scalars, where


def _element_name(array: str, index: str) -> str:
    """``q[2]``; the element of a state derivative array ``der(q)`` is ``der(q[2])``, the name FMI 2.0
    gives it."""
    if array.startswith("der(") and array.endswith(")"):
        return f"der({array[4:-1]}[{index}])"
    return f"{array}[{index}]"


def _unravel(k: int, dims: list[int]) -> list[int]:
    out = []
    for d in reversed(dims):
        out.append(k % d)
        k //= d
    return out[::-1]


def scalar_variables(md) -> dict[str, ScalarVariable]:
    return scalar_view(md)[0]


def _parse(ftype: str, text):
    if ftype == "Float64":
        return float(text)
    if ftype == "Int32":
        return int(text)
    if ftype == "Boolean":
        return text in (True, "true", "1", 1)
    return str(text).encode()


def start_values(md) -> dict[int, list]:
    """Per value reference of a parameter or input: its elements' start values."""
    return {
        v.valueReference: [_parse(v.type, x) for x in _starts(v, _size(v))]
        for v in md.modelVariables
        if v.type in SCALAR_TYPE_OF and v.causality in ("parameter", "input") and v.start is not None
    }


# --------------------------------------------------------------------------------- raw functions
class _Plan:
    """The FMI 3.0 calls for one list of scalar value references of one type: the variables
    touched (in order), the element buffer, and for each scalar its position in the buffer."""

    def __init__(self, elements: list[Element], ctype):
        order: dict[int, int] = {}  # variable vr -> offset in the buffer
        self.sizes: dict[int, int] = {}
        for e in elements:
            if e.vr not in order:
                order[e.vr] = sum(self.sizes.values())
                self.sizes[e.vr] = e.size
        self.vrs = (c_uint32 * max(len(order), 1))(*order)
        self.n_vrs, self.n_values = len(order), sum(self.sizes.values())
        self.buffer = (ctype * max(self.n_values, 1))()
        self.positions = [order[e.vr] + e.index for e in elements]
        self.offsets = order


class ScalarFunctions:
    """FMI 2.0-style raw functions over an FMI 3.0 library: ``GetReal(instance, vrs, n, values)``,
    ``SetReal(...)``, ... and ``DoStep(instance, t, h, noSetFMUStatePriorToCurrentPoint)``, each
    returning the FMI status. A plan is made once per direction and distinct list of value
    references: a set's elements stay in its buffer, which cosim/native hands to C."""

    def __init__(self, dll: ctypes.CDLL, where: dict[tuple[str, int], Element], starts: dict[int, list]):
        self.dll, self.where, self.starts = dll, where, starts
        self._plans: dict[tuple, _Plan] = {}
        self.reset()
        self._flags = (c_bool(), c_bool(), c_bool(), c_double())
        self.functions = {"DoStep": self.do_step}
        for stype, t in FMI3_TYPE_OF.items():
            self.functions[f"Get{stype}"] = self._getter(t)
            self.functions[f"Set{stype}"] = self._setter(t)

    def reset(self) -> None:
        """Back to the start values (after fmi3Reset)."""
        self.last_set = {vr: list(values) for vr, values in self.starts.items()}

    def plan(self, direction: str, stype: str, vrs, n: int) -> _Plan:
        """The plan of a ``direction`` ("Get" or "Set") of the scalars ``vrs[:n]`` of type ``stype``."""
        key = (direction, stype, tuple(vrs[:n]))
        plan = self._plans.get(key)
        if plan is None:
            plan = _Plan([self.where[(stype, vr)] for vr in key[2]], C_TYPES3[FMI3_TYPE_OF[stype]])
            self._plans[key] = plan
        return plan

    def load(self, plan: _Plan) -> None:
        """The plan's elements as last set (or their start values), before some of them are set."""
        for vr, offset in plan.offsets.items():
            for k, x in enumerate(self.last_set.get(vr, ())):
                plan.buffer[offset + k] = x

    def keep(self, plan: _Plan) -> None:
        """The plan's elements taken as last set, after the FMU accepted them."""
        for vr, offset in plan.offsets.items():
            self.last_set[vr] = plan.buffer[offset : offset + plan.sizes[vr]]

    def _getter(self, ftype: str):
        get, stype = getattr(self.dll, f"fmi3Get{ftype}"), SCALAR_TYPE_OF[ftype]

        def get_scalars(instance, vrs, n, values) -> int:
            p = self.plan("Get", stype, vrs, n)
            status = get(instance, p.vrs, p.n_vrs, p.buffer, p.n_values)
            if status <= WARNING:
                for k, pos in enumerate(p.positions):
                    values[k] = p.buffer[pos]
            return status

        return get_scalars

    def _setter(self, ftype: str):
        set_, stype = getattr(self.dll, f"fmi3Set{ftype}"), SCALAR_TYPE_OF[ftype]

        def set_scalars(instance, vrs, n, values) -> int:
            p = self.plan("Set", stype, vrs, n)
            self.load(p)  # the elements not named keep their values
            for k, pos in enumerate(p.positions):
                p.buffer[pos] = values[k]
            status = set_(instance, p.vrs, p.n_vrs, p.buffer, p.n_values)
            if status <= WARNING:
                self.keep(p)
            return status

        return set_scalars

    def do_step(self, instance, t: float, h: float, no_set_prior: int) -> int:
        event, terminate, early, last = self._flags
        return self.dll.fmi3DoStep(
            instance, t, h, bool(no_set_prior), byref(event), byref(terminate), byref(early), byref(last)
        )


@dataclass(frozen=True, eq=False)
class NativeCall:
    """One Get or Set of some scalars as the compiled loop makes it (cosim_loop.h, CosimTransfer
    with COSIM_FMI3): ``function(instance, vrs, n_vrs, elements, n_elements)`` on the whole
    variables, scalar j at ``elements[pick[j]]``. The elements are the plan's own buffer, shared
    with the Python translation; a set's are loaded and kept around each run of the loop."""

    plan: _Plan
    function: int  # address of fmi3Get<type> / fmi3Set<type>
    pick: np.ndarray  # int64: the element of each scalar


# -------------------------------------------------------------------------------------- instance
class FmuError3(RuntimeError):
    pass


class Instance3:
    """One FMI 3.0 Co-Simulation instance with the FMI 2.0 instance's interface (see the module doc).

    ``log`` keeps the last ``log_lines`` lines "[fmi3Error] [category] message"; ``fail`` raises
    ``error_type(instance, function, time, status, log, what)`` (the master passes its FmuError)."""

    fmi_version = "3.0"

    def __init__(
        self, name: str, unzip_dir: str, md, log_lines: int | None = 20, error_type=None, logging_on: bool = False
    ):
        self.name, self.md = name, md
        self.variables, where = scalar_view(md)
        self.error_type = error_type
        self.log: deque[str] = deque(maxlen=log_lines)
        self.log_count = 0
        self.dll = open_library3(self._library(unzip_dir, md))
        self._logger = fmi3LogMessageCallback(self._on_log)
        resources = (Path(unzip_dir) / "resources").as_posix() + "/"
        self.component = self._instantiate(resources.encode(), logging_on)
        if not self.component:
            self.fail(self.instantiate_function, 0.0, ERROR)
        self.functions = ScalarFunctions(self.dll, where, start_values(md))
        self.fn = self.functions.functions
        self.raw = SimpleNamespace(**{f"fmi2{k}": f for k, f in self.fn.items()})
        self.freed = False

    instantiate_function = "fmi3InstantiateCoSimulation"

    def _library(self, unzip_dir: str, md) -> Path:
        """The binary this instance loads (another interface's subclass: that interface's)."""
        return library_path(unzip_dir, md)

    def _instantiate(self, resources: bytes, logging_on: bool):
        """The instance handle (NULL if refused); another interface's subclass instantiates for it.
        No event mode, no early return, no intermediate variables, no intermediate update callback."""
        return self.dll.fmi3InstantiateCoSimulation(
            *self._instantiation_arguments(resources, logging_on), False, False, None, 0, None, self._logger, None
        )

    def _instantiation_arguments(self, resources: bytes, logging_on: bool) -> tuple:
        """What every fmi3Instantiate function takes first: instance name, instantiation token,
        resource path, visible (never: the master has no user interface) and loggingOn."""
        return self.name.encode(), self.md.instantiationToken.encode(), resources, False, logging_on

    def _on_log(self, environment, status, category, message) -> None:
        self.log.append(
            f"[{fmi3_status_name(status)}] [{(category or b'').decode()}] {(message or b'').decode('utf-8', 'replace')}"
        )
        self.log_count += 1

    def log_text(self) -> list[str]:
        return list(self.log)

    # ------------------------------------------------------------------------- names and types
    def vr(self, name: str) -> int:
        return self.variables[name].valueReference

    value_reference = vr

    def vrs(self, names) -> list[int]:
        return [self.vr(n) for n in names]

    def type_of(self, name: str) -> str:
        return self.variables[name].type

    # ------------------------------------------------------------------------------------ calls
    def fail(self, function: str, time: float, status: int, what: str = "") -> None:
        """Raise the error of a failed call; a call the master names in FMI 2.0 terms ("fmi2GetReal
        (sampling)") is reported by the FMI 3.0 function it made ("fmi3GetFloat64 (sampling)")."""
        call, space, rest = function.partition(" ")
        function = FMI3_CALL_OF.get(call, call) + space + rest
        if self.error_type is not None:
            raise self.error_type(self.name, function, time, status, self.log_text(), what)
        raise FmuError3(
            f"instance {self.name!r}: {function} ({what}) returned {fmi3_status_name(status)} at "
            f"t = {time:.9g} s; the FMU's last log lines:\n" + "\n".join(self.log)
        )

    def check(self, status: int, function: str, time: float, what: str = "") -> None:
        if status > WARNING:
            self.fail(function, time, status, what)

    def set_value(self, name: str, value, time: float = 0.0) -> None:
        """Set one scalar (an element of an array alike) by its type; failure quotes the FMU's log."""
        t = self.type_of(name)
        vrs = (ctypes.c_uint * 1)(self.vr(name))
        if t == "String":
            values = (c_char_p * 1)(str(value).encode())
        elif t == "Real":
            values = (c_double * 1)(float(value))
        else:
            values = (c_int * 1)(int(value))
        self.check(
            self.fn[f"Set{t}"](self.component, vrs, 1, values), f"fmi3Set{FMI3_TYPE_OF[t]}", time, f"{name} = {value!r}"
        )

    def apply_parameters(self, parameters: dict) -> None:
        for name, value in parameters.items():
            self.set_value(name, value)

    def setup_and_enter_initialization(self, stop_time: float) -> None:
        self.check(
            self.dll.fmi3EnterInitializationMode(self.component, False, 0.0, 0.0, True, stop_time),
            "fmi3EnterInitializationMode",
            0.0,
        )

    def exit_initialization(self) -> None:
        self.check(self.dll.fmi3ExitInitializationMode(self.component), "fmi3ExitInitializationMode", 0.0)

    def reset(self) -> None:
        self.check(self.dll.fmi3Reset(self.component), "fmi3Reset", 0.0)
        self.functions.reset()

    # ---------------------------------------------------------------------------- FMU state
    # The FMU's state alone: the element values the translation last set (``ScalarFunctions``)
    # need no saving, as a resumed run's new instance has its parameters applied again and the
    # master sets every connected element from its restored buffers before the next step.
    def serialized_state(self, time: float) -> bytes:
        """The FMU's state as bytes (fmi3GetFMUState, fmi3SerializeFMUState), e.g. for a checkpoint."""
        return serialized_fmu_state(self, self._state_call, time)

    def restore_serialized_state(self, data: bytes, time: float) -> None:
        """Put the FMU into a state ``serialized_state`` gave (fmi3DeserializeFMUState, fmi3SetFMUState)."""
        restore_fmu_state(self, self._state_call, data, time)

    def _state_call(self, name: str):
        call = fmi3_state_call(name)
        return getattr(self.dll, call), call

    # ------------------------------------------------------------------- for the compiled loop
    def native_call(self, direction: str, stype: str, vrs, n: int) -> NativeCall:
        """The raw fmi3 call behind ``fn[direction + stype](component, vrs, n, ...)`` (cosim/native)."""
        plan = self.functions.plan(direction, stype, vrs, n)
        function = getattr(self.dll, f"fmi3{direction}{FMI3_TYPE_OF[stype]}")
        return NativeCall(plan, ctypes.cast(function, c_void_p).value, np.array(plan.positions, dtype=np.int64))

    def native_do_step(self) -> int:
        """The address of the library's fmi3DoStep."""
        return ctypes.cast(self.dll.fmi3DoStep, c_void_p).value

    def free(self) -> None:
        """Terminate (when the state allows) and free; never raises."""
        if self.freed or not self.component:
            return
        self.freed = True
        self.dll.fmi3Terminate(self.component)  # refused before initialization: fine
        self.dll.fmi3FreeInstance(self.component)
