"""FMI 2.0 over fmpy: the FMI 2.0 prototypes, the log callback, an instantiated slave, and the
master's FMI 2.0 instances (on cosim/fmi/base.py's Instance).

Everything that talks to an FMI 2.0 binary goes through here: the master (cosim/fmi/loading.py), the
drive's test rig (analysis/drive/fmu_rig.py), the test harnesses (tests/helpers/fmu_harness.py,
tests/c/fmi2_raw.py). fmpy extracts the FMU, reads its model description, loads its library and
offers checked calls (``Slave.fmu``: fmpy's FMU2Slave, raising on a failed call); the raw
functions of the same library, typed once from ``PROTOTYPES``, are ``Slave.raw`` (the bare status,
one foreign call each: what the master's loops call).
"""

from __future__ import annotations

import ctypes
from collections import deque
from collections.abc import Callable
from ctypes import POINTER, c_char_p, c_double, c_int, c_size_t, c_uint, c_void_p
from pathlib import Path

from fmpy.fmi2 import (
    FMU2Model,
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
)

from .base import (
    DISCARD,
    ERROR,
    FMU_STATE_ARGUMENTS,
    INSTANCE_ONLY_CALLS,
    LOG_LINES,
    WARNING,
    FmuError,
    Instance,
    LogLine,
    extracted,
    short_status,
)
from .description import fmi2_variables

# fmi2StatusKind: what fmi2GetBooleanStatus / fmi2GetRealStatus are asked
LAST_SUCCESSFUL_TIME, TERMINATED = 2, 3  # fmi2LastSuccessfulTime, fmi2Terminated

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


# ---------------------------------------------------------------------------------------- slave
class Slave(Instance):
    """One instantiated FMU: fmpy's checked calls (``fmu``: an FMU2Slave, or with ``model_exchange``
    an FMU2Model), the raw typed functions of the same library (``raw``), the component handle, and
    the instance's log lines (``log``, the last ``log_lines`` of them, or all)."""

    fmi_version = "2.0"  # the raw functions' calling convention (cosim/fmi/fmi3.py's Instance3: "3.0")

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
        self.variables = fmi2_variables(md)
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

    def _release(self) -> None:
        self.raw.fmi2Terminate(self.component)  # refused with fmi2Error before initialization: fine
        self.raw.fmi2FreeInstance(self.component)
        self.fmu.freeLibrary()

    def _state_call(self, name: str):
        return getattr(self.raw, f"fmi2{name}"), f"fmi2{name}"

    def transfer_function(self, direction: str, stype: str):
        """As Instance's; String's on numpy object arrays of bytes (fmi2GetString's pointers are
        copied at once: they are valid until the instance's next call only)."""
        if stype != "String":
            return super().transfer_function(direction, stype)
        raw = getattr(self.raw, f"fmi2{direction}String")
        if direction == "Get":

            def get_strings(component, vrs, n, values) -> int:
                texts = (c_char_p * max(n, 1))()
                status = raw(component, vrs, n, texts)
                if status <= WARNING:
                    values[:n] = [t or b"" for t in texts[:n]]
                return status

            return get_strings

        def set_strings(component, vrs, n, values) -> int:
            return raw(component, vrs, n, (c_char_p * max(n, 1))(*values[:n]))

        return set_strings


# ------------------------------------------------------------------------ the master's instances
class LoadedInstance(Slave):
    """One instance of a system for the master: failures raise FmuError with the FMU's last log lines."""

    def __init__(self, name: str, unzip_dir: str, md):
        super().__init__(unzip_dir, md, name, log_lines=LOG_LINES)

    def setup_and_enter_initialization(self, stop_time: float, start_time: float = 0.0) -> None:
        self.start_time = start_time
        self.check(
            self.raw.fmi2SetupExperiment(self.component, 0, 0.0, start_time, 1, stop_time),
            "fmi2SetupExperiment",
            start_time,
        )
        self.check(self.raw.fmi2EnterInitializationMode(self.component), "fmi2EnterInitializationMode", start_time)

    def exit_initialization(self) -> None:
        self.check(self.raw.fmi2ExitInitializationMode(self.component), "fmi2ExitInitializationMode", self.start_time)

    def discarded_at(self, t: float) -> float:
        """fmi2LastSuccessfulTime (FMI 2.0 section 4.2.3), or ``t`` when the FMU cannot say."""
        time = c_double()
        if self.raw.fmi2GetRealStatus(self.component, LAST_SUCCESSFUL_TIME, ctypes.byref(time)) > WARNING:
            return t
        return time.value

    def ended_at(self, status: int, reported: float | None = None) -> float | None:
        """fmi2Discard with fmi2Terminated true: the FMU ended the simulation, at
        fmi2LastSuccessfulTime (FMI 2.0 section 4.2.3)."""
        if status != DISCARD:
            return None
        terminated, time = c_int(), c_double()
        if self.raw.fmi2GetBooleanStatus(self.component, TERMINATED, ctypes.byref(terminated)) > WARNING:
            return None  # it cannot say: the discard stands as a failure
        if not terminated.value:
            return None
        if self.raw.fmi2GetRealStatus(self.component, LAST_SUCCESSFUL_TIME, ctypes.byref(time)) > WARNING:
            return None
        return time.value

    def reset(self) -> None:
        """fmi2Reset: every value back to its start value, the instance instantiated again."""
        self.check(self.raw.fmi2Reset(self.component), "fmi2Reset", 0.0)
