"""The one FMU layer over fmpy: the status table, the FMI 2.0 prototypes, the log callback, an
instantiated slave, and the loaded instances of a system for the master.

Everything that talks to an FMU binary goes through here: the master (``LoadedSystem``), the
drive's test rig (analysis/drive/fmu_rig.py), the test harnesses (tests/fmu_harness.py,
tests/c/fmi2_raw.py). fmpy extracts the FMU, reads its model description, loads its library and
offers checked calls (``Slave.fmu``: fmpy's FMU2Slave, raising on a failed call); the raw
functions of the same library, typed once from ``PROTOTYPES``, are ``Slave.raw`` (the bare status,
one foreign call each: what the master's loops call).
"""

from __future__ import annotations

import atexit
import ctypes
import shutil
import tempfile
from collections import deque
from collections.abc import Callable
from ctypes import POINTER, c_char_p, c_double, c_int, c_size_t, c_uint, c_void_p
from pathlib import Path
from typing import NamedTuple

import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi2 import (
    FMU2Model,
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
)

# fmi2Status, in the order of its enum values
STATUS_NAMES = ("fmi2OK", "fmi2Warning", "fmi2Discard", "fmi2Error", "fmi2Fatal", "fmi2Pending")
OK, WARNING, DISCARD, ERROR, FATAL, PENDING = range(len(STATUS_NAMES))
LOG_LINES = 20  # last lines of an instance's log quoted in an error


def status_name(status: int) -> str:
    """ "fmi2Error" for 3; the number itself for a value outside the enum."""
    return STATUS_NAMES[status] if 0 <= status < len(STATUS_NAMES) else str(status)


def short_status(status: int) -> str:
    """ "Error" for 3: the name without its "fmi2" prefix (how the test harnesses log it)."""
    return status_name(status).removeprefix("fmi2")


# Per FMI value type: the C element type of value arrays (the get/set function suffix is the type)
# and the numpy dtype of the same memory.
C_TYPES = {"Real": c_double, "Integer": c_int, "Boolean": c_int}
NP_TYPES = {"Real": np.float64, "Integer": np.int32, "Boolean": np.int32}

# The functions of both FMI versions that take the instance alone (fmi2X and fmi3X).
INSTANCE_ONLY_CALLS = ("ExitInitializationMode", "EnterEventMode", "EnterContinuousTimeMode", "Terminate", "Reset")
# The FMU state functions, the same in both FMI versions but for the spelling (fmi3 writes FMUState
# and Deserialize): their arguments after the instance.
FMU_STATE_ARGUMENTS = {
    "GetFMUstate": [POINTER(c_void_p)],
    "SetFMUstate": [c_void_p],
    "FreeFMUstate": [POINTER(c_void_p)],
    "SerializedFMUstateSize": [c_void_p, POINTER(c_size_t)],
    "SerializeFMUstate": [c_void_p, c_void_p, c_size_t],
    "DeSerializeFMUstate": [c_void_p, c_size_t, POINTER(c_void_p)],
}
_vr, _real, _int, _str, _comp = POINTER(c_uint), POINTER(c_double), POINTER(c_int), POINTER(c_char_p), c_void_p
PROTOTYPES = {  # name: (restype, argtypes), as in fmi2FunctionTypes.h
    "fmi2GetTypesPlatform": (c_char_p, []),
    "fmi2GetVersion": (c_char_p, []),
    "fmi2SetDebugLogging": (c_int, [_comp, c_int, c_size_t, _str]),
    "fmi2Instantiate": (c_void_p, [c_char_p, c_int, c_char_p, c_char_p, POINTER(fmi2CallbackFunctions), c_int, c_int]),
    "fmi2FreeInstance": (None, [_comp]),
    "fmi2SetupExperiment": (c_int, [_comp, c_int, c_double, c_double, c_int, c_double]),
    **{f"fmi2{name}": (c_int, [_comp]) for name in (*INSTANCE_ONLY_CALLS, "EnterInitializationMode", "CancelStep")},
    **{
        f"fmi2{direction}{t}": (c_int, [_comp, _vr, c_size_t, values])
        for direction in ("Get", "Set")
        for t, values in (("Real", _real), ("Integer", _int), ("Boolean", _int), ("String", _str))
    },
    **{f"fmi2{name}": (c_int, [_comp, *arguments]) for name, arguments in FMU_STATE_ARGUMENTS.items()},
    "fmi2GetDirectionalDerivative": (c_int, [_comp, _vr, c_size_t, _vr, c_size_t, _real, _real]),
    "fmi2SetRealInputDerivatives": (c_int, [_comp, _vr, c_size_t, _int, _real]),
    "fmi2GetRealOutputDerivatives": (c_int, [_comp, _vr, c_size_t, _int, _real]),
    "fmi2DoStep": (c_int, [_comp, c_double, c_double, c_int]),
    "fmi2GetStatus": (c_int, [_comp, c_int, _int]),
    "fmi2GetRealStatus": (c_int, [_comp, c_int, _real]),
    "fmi2GetIntegerStatus": (c_int, [_comp, c_int, _int]),
    "fmi2GetBooleanStatus": (c_int, [_comp, c_int, _int]),
    "fmi2GetStringStatus": (c_int, [_comp, c_int, _str]),
    # Model Exchange
    "fmi2SetTime": (c_int, [_comp, c_double]),
    "fmi2SetContinuousStates": (c_int, [_comp, _real, c_size_t]),
    "fmi2NewDiscreteStates": (c_int, [_comp, c_void_p]),
    "fmi2CompletedIntegratorStep": (c_int, [_comp, c_int, _int, _int]),
    "fmi2GetDerivatives": (c_int, [_comp, _real, c_size_t]),
    "fmi2GetEventIndicators": (c_int, [_comp, _real, c_size_t]),
    "fmi2GetContinuousStates": (c_int, [_comp, _real, c_size_t]),
    "fmi2GetNominalsOfContinuousStates": (c_int, [_comp, _real, c_size_t]),
}


def bind_library(dll: ctypes.CDLL) -> ctypes.CDLL:
    """Type every fmi2 function the library exports from PROTOTYPES (the same prototypes fmpy
    declares, so fmpy's own calls on the same function objects are unaffected); returns it."""
    for name, (restype, argtypes) in PROTOTYPES.items():
        f = getattr(dll, name, None)
        if f is not None:
            f.restype, f.argtypes = restype, argtypes
    return dll


def open_library(path: Path | str) -> ctypes.CDLL:
    """An FMU's shared library loaded on its own (no fmpy), its fmi2 functions typed."""
    return bind_library(ctypes.CDLL(str(path), mode=ctypes.RTLD_LOCAL))


# ------------------------------------------------------------------------------------ callbacks
_libc = ctypes.CDLL(None)
_libc.calloc.restype, _libc.calloc.argtypes = c_void_p, [c_size_t, c_size_t]
_libc.free.restype, _libc.free.argtypes = None, [c_void_p]

LogHandler = Callable[[str, int, str, str], None]  # (instance name, status, category, message)


def _text(raw: bytes | None) -> str:
    return (raw or b"").decode("utf-8", "replace")


def callbacks(on_log: LogHandler) -> fmi2CallbackFunctions:
    """The callback struct handed to fmi2Instantiate: log lines decoded and passed to ``on_log``;
    memory from libc's calloc/free themselves (cast, no Python thunk), so an FMU allocating from
    several threads never waits for the GIL and a preloaded sanitizer sees every allocation.
    Keep the returned struct alive as long as the instance (it holds the logger thunk)."""

    def logger(env, instance, status, category, message):
        # this project's FMUs put no format directives in messages ('%' is replaced), so the
        # message is taken as it is; a foreign FMU's arguments would simply not be substituted
        on_log(_text(instance), status, _text(category), _text(message))

    cb = fmi2CallbackFunctions()
    cb.logger = fmi2CallbackLoggerTYPE(logger)
    cb.allocateMemory = ctypes.cast(ctypes.cast(_libc.calloc, c_void_p), fmi2CallbackAllocateMemoryTYPE)
    cb.freeMemory = ctypes.cast(ctypes.cast(_libc.free, c_void_p), fmi2CallbackFreeMemoryTYPE)
    return cb


# ------------------------------------------------------------------------------------ extraction
_extracted: dict[tuple[Path, int], tuple[str, object]] = {}  # (fmu, mtime) -> (folder, model description)


def extracted(fmu: Path | str) -> tuple[str, object]:
    """The FMU unzipped once per process (again when the file changed) and its model description;
    the folder is removed at exit."""
    fmu = Path(fmu).resolve()
    key = (fmu, fmu.stat().st_mtime_ns)
    if key not in _extracted:
        _extracted[key] = (extract(str(fmu)), read_model_description(str(fmu)))
        atexit.register(shutil.rmtree, _extracted[key][0], True)
    return _extracted[key]


# ---------------------------------------------------------------------------------------- slave
class LogLine(NamedTuple):
    status: str  # "OK" .. "Pending" (short_status)
    category: str
    message: str

    def __str__(self) -> str:
        return f"[fmi2{self.status}] [{self.category}] {self.message}"


class FmuError(RuntimeError):
    """An FMI call failed: names the instance, the call, the time, the status and the FMU's log."""

    def __init__(self, instance: str, function: str, time: float, status: int, log: list[str], what: str = ""):
        self.instance, self.function, self.time, self.status, self.log = instance, function, time, status, log
        lines = "\n".join(f"    {line}" for line in log) or "    (the FMU logged nothing)"
        detail = f" ({what})" if what else ""
        status_text = status_name(status)
        if function.startswith("fmi3"):  # an FMI 3.0 call: its status has the same values, named fmi3
            status_text = status_text.replace("fmi2", "fmi3", 1)
        super().__init__(
            f"instance {instance!r}: {function}{detail} returned {status_text} "
            f"at t = {time:.9g} s; the FMU's last log lines:\n{lines}"
        )


class Slave:
    """One instantiated FMU: fmpy's checked calls (``fmu``: an FMU2Slave, or with ``model_exchange``
    an FMU2Model), the raw typed functions of the same library (``raw``), the component handle, and
    the instance's log lines (``log``, the last ``log_lines`` of them, or all)."""

    fmi_version = "2.0"  # the raw functions' calling convention (cosim/fmu3.py's Instance3: "3.0")

    def __init__(
        self,
        unzip_dir: str,
        md,
        name: str,
        logging_on: bool = False,
        log_lines: int | None = None,
        model_exchange: bool = False,
    ):
        self.md, self.name = md, name
        self.variables = {v.name: v for v in md.modelVariables}
        self.log: deque[LogLine] = deque(maxlen=log_lines)
        self.log_count = 0
        self._callbacks = callbacks(self._on_log)
        interface, kind = (md.modelExchange, FMU2Model) if model_exchange else (md.coSimulation, FMU2Slave)
        self.fmu = kind(
            guid=md.guid, unzipDirectory=unzip_dir, modelIdentifier=interface.modelIdentifier, instanceName=name
        )
        self.raw = bind_library(self.fmu.dll)
        try:
            self.fmu.instantiate(callbacks=self._callbacks, loggingOn=logging_on)
        except Exception:  # noqa: BLE001 - fmpy says only "Failed to instantiate model"
            raise FmuError(name, "fmi2Instantiate", 0.0, ERROR, self.log_text()) from None
        self.component = self.fmu.component
        self.freed = False

    @classmethod
    def open(cls, fmu: Path | str, name: str = "instance", **options) -> Slave:
        """An instance of the FMU file, extracted once per process (see ``extracted``)."""
        unzip_dir, md = extracted(fmu)
        return cls(unzip_dir, md, name, **options)

    def _on_log(self, instance: str, status: int, category: str, message: str) -> None:
        self.log.append(LogLine(short_status(status), category, message))
        self.log_count += 1

    def log_text(self) -> list[str]:
        return [str(line) for line in self.log]

    def value_reference(self, name: str) -> int:
        return self.variables[name].valueReference

    def vrs(self, names) -> list[int]:
        return [self.variables[n].valueReference for n in names]

    def type_of(self, name: str) -> str:
        return self.variables[name].type

    def free(self) -> None:
        """Terminate (when the state allows) and free; never raises, so a run's own error or a
        test's assertion is what is reported."""
        if self.freed:
            return
        self.freed = True
        self.raw.fmi2Terminate(self.component)  # refused with fmi2Error before initialization: fine
        self.raw.fmi2FreeInstance(self.component)
        self.fmu.freeLibrary()


# ------------------------------------------------------------------------ the master's instances
class LoadedInstance(Slave):
    """One instance of a system for the master: failures raise FmuError with the FMU's last log lines."""

    def __init__(self, name: str, unzip_dir: str, md):
        super().__init__(unzip_dir, md, name, log_lines=LOG_LINES)

    def fail(self, function: str, time: float, status: int, what: str = "") -> None:
        raise FmuError(self.name, function, time, status, self.log_text(), what)

    def check(self, status: int, function: str, time: float, what: str = "") -> None:
        if status > WARNING:  # fmi2Discard, fmi2Error, fmi2Fatal, fmi2Pending: the run cannot go on
            self.fail(function, time, status, what)

    def set_value(self, name: str, value, time: float = 0.0) -> None:
        """Set one scalar by its type (parameters, start values); failure quotes the FMU's log."""
        t = self.type_of(name)
        vr = (c_uint * 1)(self.value_reference(name))
        if t == "String":
            status = self.raw.fmi2SetString(self.component, vr, 1, (c_char_p * 1)(str(value).encode()))
        else:
            ct = C_TYPES[t]
            status = getattr(self.raw, f"fmi2Set{t}")(self.component, vr, 1, (ct * 1)(ct(value)))
        self.check(status, f"fmi2Set{t}", time, f"{name} = {value!r}")

    def apply_parameters(self, parameters: dict) -> None:
        for name, value in parameters.items():
            self.set_value(name, value)

    def setup_and_enter_initialization(self, stop_time: float) -> None:
        self.check(self.raw.fmi2SetupExperiment(self.component, 0, 0.0, 0.0, 1, stop_time), "fmi2SetupExperiment", 0.0)
        self.check(self.raw.fmi2EnterInitializationMode(self.component), "fmi2EnterInitializationMode", 0.0)

    def exit_initialization(self) -> None:
        self.check(self.raw.fmi2ExitInitializationMode(self.component), "fmi2ExitInitializationMode", 0.0)

    def reset(self) -> None:
        """fmi2Reset: every value back to its start value, the instance instantiated again."""
        self.check(self.raw.fmi2Reset(self.component), "fmi2Reset", 0.0)

    def serialized_state(self, time: float) -> bytes:
        """The instance's whole state as bytes (fmi2GetFMUstate, fmi2SerializeFMUstate), e.g. for a
        checkpoint; ``time`` is the simulated time, for the error message of a failed call."""
        return serialized_fmu_state(self, lambda name: (getattr(self.raw, f"fmi2{name}"), f"fmi2{name}"), time)

    def restore_serialized_state(self, data: bytes, time: float) -> None:
        """Put the instance into a state ``serialized_state`` gave (fmi2DeSerializeFMUstate,
        fmi2SetFMUstate); the FMU refuses bytes that are not a state of its build."""
        restore_fmu_state(self, lambda name: (getattr(self.raw, f"fmi2{name}"), f"fmi2{name}"), data, time)


# The FMU state calls of either FMI version, for an instance with ``component`` and ``check(status,
# function, time, what)``; ``function(name)`` gives the FMI 2.0-named function (``GetFMUstate``) of
# the instance's version and its own name, for the error message.
def serialized_fmu_state(instance, function, time: float) -> bytes:
    state = c_void_p()

    def call(name: str, *args, what: str = "") -> None:
        fn, label = function(name)
        instance.check(fn(instance.component, *args), label, time, what)

    call("GetFMUstate", ctypes.byref(state))
    try:
        size = c_size_t()
        call("SerializedFMUstateSize", state, ctypes.byref(size))
        buf = ctypes.create_string_buffer(size.value)
        call("SerializeFMUstate", state, buf, size.value)
        return buf.raw
    finally:
        function("FreeFMUstate")[0](instance.component, ctypes.byref(state))


def restore_fmu_state(instance, function, data: bytes, time: float) -> None:
    state = c_void_p()
    buf = ctypes.create_string_buffer(data, len(data))
    deserialize, label = function("DeSerializeFMUstate")
    instance.check(
        deserialize(instance.component, buf, len(data), ctypes.byref(state)), label, time, f"{len(data)} bytes"
    )
    try:
        set_state, label = function("SetFMUstate")
        instance.check(set_state(instance.component, state), label, time)
    finally:
        function("FreeFMUstate")[0](instance.component, ctypes.byref(state))


class LoadedSystem:
    """Every instance of a System, instantiated with its parameters applied; frees everything on close."""

    def __init__(self, system):
        self.system = system
        self._tmp = tempfile.mkdtemp(prefix="mrobot-cosim-")
        self.instances: dict[str, LoadedInstance] = {}
        try:
            unzip = {}
            for inst in system.instances.values():
                key = str(inst.fmu.path)
                if key not in unzip:
                    unzip[key] = extract(key, unzipdir=f"{self._tmp}/{len(unzip)}-{inst.fmu.path.stem}")
                li = self._instance(inst, unzip[key])
                self.instances[inst.name] = li
                li.apply_parameters(inst.parameters)
        except BaseException:
            self.close()
            raise

    def _instance(self, inst, unzip_dir: str):
        """An FMI 2.0 instance, or for an FMI 3.0 FMU its translation to the same interface (fmu3.py;
        a Scheduled Execution FMU's with its scheduler, scheduled.py)."""
        from .fmu3 import is_fmi3
        from .scheduled import instance_for

        if inst.model_exchange is not None:  # integrated by the master (isolation refused for it alike)
            from .fmi.model_exchange import model_exchange_instance

            return model_exchange_instance(inst.name, unzip_dir, inst.fmu.md, inst.model_exchange, LOG_LINES, FmuError)
        if is_fmi3(inst.fmu.md):  # (isolate = true is refused for it by the system's check)
            return instance_for(inst.name, unzip_dir, inst.fmu.md, LOG_LINES, FmuError)
        return LoadedInstance(inst.name, self._unzip_dir_for(inst, unzip_dir), inst.fmu.md)

    def _unzip_dir_for(self, inst, unzip_dir: str) -> str:
        """The unzipped FMU an instance loads: its own, or for ``isolate = true`` a copy whose binary
        forwards every call to a worker process (cosim/isolation.py)."""
        if not inst.isolate:
            return unzip_dir
        from .isolation import isolated_copy

        into = Path(self._tmp) / f"isolated-{inst.name}"
        return str(isolated_copy(unzip_dir, inst.fmu.md.coSimulation.modelIdentifier, into))

    def close(self) -> None:
        for li in self.instances.values():
            li.free()
        shutil.rmtree(self._tmp, ignore_errors=True)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
