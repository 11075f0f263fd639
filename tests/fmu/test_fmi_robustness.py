"""Random FMI call sequences against every FMU, checked call by call against the FMI 2.0 standard.

hypothesis draws sequences of raw fmi2 calls (through ctypes, see tests/c/fmi2_raw.py): the
nominal life cycle, calls out of the allowed state order, unknown value references, NaN, +-Inf,
huge and negative values, zero and negative step sizes, a wrong currentCommunicationPoint, FMU
states and (corrupted) serialized states, status inquiries, unsupported functions, a NULL instance.
A small reference model (`Reference`) knows, for every call, what the standard prescribes:

  * which call is allowed in which state: FMI 2.0 section 4.2.4, the Co-Simulation state table
    (ALLOWED below; this FMU never has a step in progress, a failed or a cancelled step, so those
    columns are absent), and which variable may be set in which state (its footnotes); the layer's
    own copy of that table (models_src/common/fmi2_states.h) must equal ALLOWED row for row;
  * the project's documented policy for the rest (fmi2_layer.c's header comment): a refused
    argument returns fmi2Error with a log line and changes nothing; a failure during a step returns
    fmi2Error and enters the error state.

Every call must return exactly the prescribed status, every fmi2Error or fmi2Discard must come
with a log line, every Real read back after a successful call must be finite, and every parameter
or input read back must be the value last accepted. Where the outcome depends on the model's own
physics (a step after wild but admissible values), both OK and fmi2Error are accepted, with its log
line, and the test then checks which of the two documented outcomes happened: a refused step
changed nothing (time and every Real unchanged), or the instance is in the error state. While every
value set is sane (start values, small input changes) and the step is the default step, the model
has no excuse: the call must return fmi2OK.
"""

from __future__ import annotations

import ctypes as C
import faulthandler
import math
import re
from pathlib import Path

import pytest
from fmpy import read_model_description
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import fmi2_raw as R
from fmi2_raw import DISCARD, ERROR, OK, STATUS
from helpers.capabilities import build_of_fmu, refusal_line
from models_src.tools.fmugen.capabilities import refused

START, INST, INIT, STEP, TERM, ERR = (
    "start",
    "instantiated",
    "initializationMode",
    "stepComplete",
    "terminated",
    "error",
)
INSTANCE_STATES = {INST, INIT, STEP, TERM, ERR}
VALUE_TYPES = ("Real", "Integer", "Boolean", "String")
FMU_STATE_FUNCTIONS = (
    "fmi2GetFMUstate",
    "fmi2SetFMUstate",
    "fmi2FreeFMUstate",
    "fmi2SerializedFMUstateSize",
    "fmi2SerializeFMUstate",
    "fmi2DeSerializeFMUstate",
)
# FMI 2.0, section 4.2.4, the table of allowed calls for Co-Simulation (columns stepInProgress,
# stepFailed and stepCanceled never occur: fmi2DoStep is synchronous and never returns Discard).
ALLOWED = {
    "fmi2SetDebugLogging": INSTANCE_STATES,
    "fmi2SetupExperiment": {INST},
    "fmi2EnterInitializationMode": {INST},
    "fmi2ExitInitializationMode": {INIT},
    "fmi2Terminate": {STEP},
    "fmi2Reset": INSTANCE_STATES,
    **{f"fmi2Get{t}": {INIT, STEP, TERM, ERR} for t in VALUE_TYPES},
    **{f"fmi2Set{t}": {INST, INIT, STEP} for t in VALUE_TYPES},
    **{f: INSTANCE_STATES for f in FMU_STATE_FUNCTIONS},
    "fmi2DoStep": {STEP},
    **{f"fmi2Get{t}Status": {STEP, TERM} for t in ("", *VALUE_TYPES)},
}
EVENT, CONT = "eventMode", "continuousTimeMode"
ME_INSTANCE_STATES = {INST, INIT, EVENT, CONT, TERM, ERR}
# FMI 2.0, section 3.2.3, the table of allowed calls for Model Exchange (column fatal never occurs:
# no failure here is beyond fmi2Reset)
ALLOWED_ME = {
    "fmi2SetDebugLogging": ME_INSTANCE_STATES,
    "fmi2SetupExperiment": {INST},
    "fmi2EnterInitializationMode": {INST},
    "fmi2ExitInitializationMode": {INIT},
    "fmi2Terminate": {EVENT, CONT},
    "fmi2Reset": ME_INSTANCE_STATES,
    **{f"fmi2Get{t}": {INIT, EVENT, CONT, TERM, ERR} for t in VALUE_TYPES},
    **{f"fmi2Set{t}": {INST, INIT, EVENT, CONT} for t in VALUE_TYPES},
    **{f: ME_INSTANCE_STATES for f in FMU_STATE_FUNCTIONS},
    "fmi2SetTime": {EVENT, CONT},
    "fmi2SetContinuousStates": {CONT},
    "fmi2EnterEventMode": {EVENT, CONT},
    "fmi2NewDiscreteStates": {EVENT},
    "fmi2EnterContinuousTimeMode": {EVENT},
    "fmi2CompletedIntegratorStep": {CONT},
    "fmi2GetDerivatives": {EVENT, CONT, TERM, ERR},
    "fmi2GetEventIndicators": {INIT, EVENT, CONT, TERM, ERR},
    "fmi2GetContinuousStates": {INIT, EVENT, CONT, TERM, ERR},
    "fmi2GetNominalsOfContinuousStates": {INST, EVENT, CONT, TERM, ERR},
}
LAYER = Path(__file__).resolve().parents[2] / "models_src" / "common"
C_STATES = {
    "STATE_INSTANTIATED": INST,
    "STATE_INITIALIZATION": INIT,
    "STATE_STEP_COMPLETE": STEP,
    "STATE_TERMINATED": TERM,
    "STATE_ERROR": ERR,
    "STATE_EVENT_MODE": EVENT,
    "STATE_CONTINUOUS_TIME_MODE": CONT,
}
CALLS_PER_FMU = 10_000
BAD_GUID = "{00000000-0000-0000-0000-000000000000}"
SPECIAL_REALS = [math.nan, math.inf, -math.inf, 0.0, -0.0, -1.0, 1e308, -1e308, 5e-324, 1e20, -1e20, 1e-3]
INT32 = st.integers(-(2**31), 2**31 - 1)
# e.g. for a file-name parameter: endless files, a directory, format directives, a long name
NASTY_STRINGS = ["/dev/zero", "/dev/urandom", "/", "/proc/self/mem", "/dev/null", "%s%n%x%s", "x" * 5000, ""]

FMUS = R.model_fmus()
_ONE = R.vrs([0])
# the functions refused in every state (fmugen's capability table), with arguments that would be
# fine otherwise
UNSUPPORTED_ARGUMENTS = {
    "fmi2CancelStep": (),
    "fmi2GetDirectionalDerivative": (_ONE, 1, _ONE, 1, R.reals([1.0]), R.reals([0.0])),
    "fmi2SetRealInputDerivatives": (_ONE, 1, R.ints([1]), R.reals([1.0])),
    "fmi2GetRealOutputDerivatives": (_ONE, 1, R.ints([1]), R.reals([0.0])),
}
COVERAGE: dict[tuple[str, str, str], int] = {}  # (FMU, function, state) -> calls


def settable(var: R.Variable, state: str) -> bool:
    """FMI 2.0 table footnotes: which variable fmi2SetXXX may set in which state. Parameters are
    the only initial="exact" variables of these FMUs (nothing is initial="approx")."""
    if var.causality == "input":
        return state in (INST, INIT, STEP)
    if var.causality == "parameter":
        return state in (INST, INIT) or (state == STEP and var.variability == "tunable")
    return False


def admissible(var: R.Variable, value) -> bool:
    """The layer's value checks, from the model description (min/max) and variables.toml (positive)."""
    if var.type == "String":
        return value is not None
    if var.type == "Boolean":
        return True
    if var.type == "Real" and not math.isfinite(value):
        return False
    if value < var.min or value > var.max:
        return False
    return not (var.positive and not value > 0)


class Reference:
    """What the FMU's state must be after each call, and the life cycle driving it."""

    def __init__(self, fmu: R.FmuBinary):
        self.fmu, self.lib = fmu, fmu.lib
        self.by_vr = {(v.type, v.vr): v for v in fmu.variables}
        self.known = {t: [v for v in fmu.variables if v.type == t] for t in ("Real", "Integer", "Boolean", "String")}
        self.real_vrs = [v.vr for v in self.known["Real"]]
        self.comp = None
        self.state = START
        self.calls = 0
        self.snapshots: dict[int, tuple] = {}
        self.by_name = {v.name: v for v in fmu.variables}
        feedthrough = any(any(d.causality == "input" for d in (u.dependencies or [])) for u in fmu.md.outputs)
        self.computing_get_states = (INIT, STEP) if feedthrough else (INIT,)
        self.poison: dict[str, float] = {}  # parameters set after each instantiate/reset (see progress)
        self._reset_values()

    # ---------------------------------------------------------------------------- bookkeeping
    def _reset_values(self):
        self.poisoned = False
        self.values = {(v.type, v.vr): v.start for v in self.fmu.variables if v.causality in ("parameter", "input")}
        self.time = 0.0
        self.sane = True  # every value set so far is a start value or a small input change

    def snapshot(self):
        return (self.state, dict(self.values), self.time, self.sane)

    def restore(self, snap):
        self.state, values, self.time, self.sane = snap
        self.values = dict(values)

    def enter(self, name: str, calls: int = 1):
        """Book a call about to be made (count, coverage) and mark where its log lines begin."""
        self.calls += calls
        key = (self.fmu.identifier, name, self.state)
        COVERAGE[key] = COVERAGE.get(key, 0) + 1
        self.mark = len(self.fmu.log)

    def call(self, name: str, *args):
        self.enter(name)
        return getattr(self.lib, name)(*args)

    def check(self, name: str, status: int, expected, detail: str = "") -> int:
        allowed = expected if isinstance(expected, set) else {expected}
        assert status in allowed, (
            f"{self.fmu.identifier}: {name}({detail}) in state {self.state} returned "
            f"{STATUS[status]}; FMI 2.0 / the layer's policy require "
            f"{' or '.join(STATUS[s] for s in sorted(allowed))}. Log: {self.fmu.log[self.mark :]}"
        )
        if status in (ERROR, DISCARD) and self.comp is not None:
            lines = [entry for entry in self.fmu.log[self.mark :] if entry[1] == status and entry[3]]
            assert lines, f"{self.fmu.identifier}: {name}({detail}) returned {STATUS[status]} without a log line"
        return status

    def allowed(self, function: str) -> bool:
        return self.state in ALLOWED[function]

    def read_all_reals(self) -> list[float]:
        status, values = R.get_reals(self.lib, self.comp, self.real_vrs)
        self.calls += 1
        assert status == OK, f"fmi2GetReal of every Real in state {self.state} returned {STATUS[status]}"
        return values

    def assert_finite(self, where: str):
        if not self.real_vrs:
            return
        values = self.read_all_reals()
        bad = [(v.name, x) for v, x in zip(self.known["Real"], values) if not math.isfinite(x)]
        assert not bad, f"{self.fmu.identifier}: non-finite Reals after {where} returned OK: {bad}"

    def free_all_states(self):
        for ptr in list(self.snapshots):
            self.check("fmi2FreeFMUstate", self.call_free_state(ptr), OK)
        self.snapshots.clear()

    def call_free_state(self, ptr):
        self.enter("fmi2FreeFMUstate")
        return R.free_state(self.lib, self.comp, ptr)

    def close(self):
        if self.comp is not None:
            self.free_all_states()
            self.lib.fmi2FreeInstance(self.comp)
        self.comp, self.state = None, START

    # --------------------------------------------------------------------------- the calls
    def instantiate(self, name_ok=True, guid_ok=True, cs=True, logging_on=False, odd=None):
        """odd: a legal but unusual instance name or resource location (the standard allows any)."""
        name = ("inst" if odd is None or odd[0] != "name" else odd[1]) if name_ok else ""
        resource = odd[1].encode() if odd is not None and odd[0] == "resource" else None
        ok = name_ok and guid_ok and (cs or self.fmu.md.modelExchange is not None)
        self.enter("fmi2Instantiate")
        comp = self.fmu.instantiate(
            name, self.fmu.guid if guid_ok else BAD_GUID, R.CS if cs else R.ME, logging_on, resource
        )
        detail = f"name={name!r}, guid_ok={guid_ok}, cs={cs}, resource={resource!r}"
        assert (comp is not None) == ok, f"fmi2Instantiate({detail}) returned {comp}"
        if not ok:
            assert any(e[1] == ERROR for e in self.fmu.log[self.mark :]), f"fmi2Instantiate({detail}): no log line"
            return
        # a second instance (independent), or one of Model Exchange (its table is checked below):
        # freed at once
        if self.state != START or not cs:
            self.lib.fmi2FreeInstance(comp)
            return
        self.comp, self.state = comp, INST
        self._reset_values()

    def free(self):
        self.enter("fmi2FreeInstance")
        if self.comp is None:
            self.lib.fmi2FreeInstance(None)  # must be ignored
            return
        self.close()

    def setup(self, start, stop_defined, stop_delta, tol_defined, tol):
        stop = start + stop_delta
        status = self.call("fmi2SetupExperiment", self.comp, tol_defined, tol, start, stop_defined, stop)
        bad = not math.isfinite(start) or (stop_defined and not stop >= start)
        expected = OK if self.allowed("fmi2SetupExperiment") and not bad else ERROR
        if self.check("fmi2SetupExperiment", status, expected, f"start={start}, stop={stop}") == OK:
            self.time = start
            self.sane = self.sane and start in (0.0, 1.5)

    def simple(self, name):
        """Enter/Exit initialization mode, Terminate, Reset."""
        status = self.call(name, self.comp)
        if not self.allowed(name):
            self.check(name, status, ERROR)
            return
        if name == "fmi2ExitInitializationMode":
            if self.check(name, status, OK if self.sane else {OK, ERROR}) == OK:
                self.state = STEP
                self.assert_finite(name)
            return  # a refused exit stays in initialization mode (fmi2_layer.c)
        self.check(name, status, OK)
        if name == "fmi2EnterInitializationMode":
            self.state = INIT
        elif name == "fmi2Terminate":
            self.state = TERM
        else:
            self.state = INST
            self._reset_values()

    def set_values(self, vtype: str, pairs):
        refs, values, expected_ok, sane = [], [], self.allowed(f"fmi2Set{vtype}"), True
        for vr, value, is_sane in pairs:
            var = self.by_vr.get((vtype, vr))
            refs.append(vr)
            values.append(value)
            sane = sane and is_sane
            if var is None or not settable(var, self.state) or not admissible(var, value):
                expected_ok = False
        array = {
            "Real": R.reals,
            "Integer": R.ints,
            "Boolean": R.ints,
            "String": lambda v: R.strings([s.encode() if s is not None else None for s in v]),
        }[vtype](values)
        status = self.call(f"fmi2Set{vtype}", self.comp, R.vrs(refs), len(refs), array)
        if self.check(f"fmi2Set{vtype}", status, OK if expected_ok else ERROR, f"{list(zip(refs, values))}") == OK:
            for vr, value in zip(refs, values):
                self.values[(vtype, vr)] = bool(value) if vtype == "Boolean" else value
            self.sane = self.sane and sane

    def null_arrays(self, function: str, vtype: str, which: str):
        """fmi2Get/SetXXX with NULL arrays: refused (nvr > 0), or nothing to do (nvr = 0)."""
        one = {"Real": R.reals, "Integer": R.ints, "Boolean": R.ints, "String": R.strings}[vtype]
        refs = R.vrs([0, 0]) if which == "values" else None
        values = one([0, 0] if vtype != "String" else [b"", b""]) if which == "vrs" else None
        n = 0 if which == "both, nvr = 0" else 2
        name = f"fmi2{function}{vtype}"
        status = self.call(name, self.comp, None if n == 0 else refs, n, None if n == 0 else values)
        if n > 0 or not self.allowed(name):
            self.check(name, status, ERROR, f"NULL {which}")
        else:  # a get of nothing in initialization mode still computes the outputs
            lenient = not self.sane and self.state in self.computing_get_states and function == "Get"
            self.check(name, status, {OK, ERROR} if lenient else OK)

    def get_values(self, vtype: str, refs):
        known = all((vtype, vr) in self.by_vr for vr in refs)
        out = {"Real": R.reals, "Integer": R.ints, "Boolean": R.ints, "String": R.strings}[vtype](
            [0] * len(refs) if vtype != "String" else [None] * len(refs)
        )
        status = self.call(f"fmi2Get{vtype}", self.comp, R.vrs(refs), len(refs), out)
        if not self.allowed(f"fmi2Get{vtype}") or not known:
            self.check(f"fmi2Get{vtype}", status, ERROR, f"{refs}")
            return
        # in initialization mode a get computes the outputs from the values set, and between steps
        # the outputs with direct feedthrough (if the model provides model_outputs): wild values may fail
        expected = OK if self.sane or self.state not in self.computing_get_states else {OK, ERROR}
        if self.check(f"fmi2Get{vtype}", status, expected, f"{refs}") != OK:
            return
        for vr, got in zip(refs, out[: len(refs)]):
            var = self.by_vr[(vtype, vr)]
            if vtype == "Real":
                assert math.isfinite(got), f"{self.fmu.identifier}: fmi2GetReal returned {var.name} = {got}"
            if (vtype, vr) in self.values:
                want = self.values[(vtype, vr)]
                got = bool(got) if vtype == "Boolean" else got.decode() if vtype == "String" else got
                assert got == want, f"{self.fmu.identifier}: {var.name} reads {got!r}, last set {want!r}"

    def do_step(self, t_offset, h, no_set_prior):
        t = self.time + t_offset
        before = self.read_all_reals() if self.state == STEP and self.real_vrs else None
        status = self.call("fmi2DoStep", self.comp, t, h, no_set_prior)
        detail = f"t={t!r} (FMU at {self.time!r}), h={h!r}"
        if not self.allowed("fmi2DoStep"):
            self.check("fmi2DoStep", status, ERROR, detail)
            return
        tolerance = 1e-6 * abs(h) + 1e-12 * (1.0 + abs(t)) if math.isfinite(h) else 0.0
        bad = (
            not math.isfinite(t)
            or not math.isfinite(h)
            or not h > 0
            or not abs(t - self.time) <= tolerance
            or not math.isfinite(t + h)
            or not t + h > t
        )
        nominal = self.sane and t_offset == 0.0 and h == self.fmu.step_size
        expected = ERROR if bad else OK if nominal else {OK, ERROR}
        if self.check("fmi2DoStep", status, expected, detail) == OK:
            self.time = t + h
            self.assert_finite("fmi2DoStep")
            return
        # refused (nothing changed) or failed (error state): the documented outcomes, told apart
        # by fmi2GetRealStatus, which the error state does not allow
        value = C.c_double(math.nan)
        probe = self.call("fmi2GetRealStatus", self.comp, R.LAST_SUCCESSFUL_TIME, C.byref(value))
        assert probe in (OK, ERROR), f"fmi2GetRealStatus after a failed step returned {STATUS[probe]}"
        if probe == ERROR:
            assert not bad, f"a refused fmi2DoStep({detail}) put the instance into the error state"
            self.state = ERR
            return
        assert value.value == self.time, f"a refused fmi2DoStep({detail}) moved the time to {value.value!r}"
        if before is not None:
            after = self.read_all_reals()
            changed = [
                v.name for v, a, b in zip(self.known["Real"], after, before) if not (a == b or a != a and b != b)
            ]
            assert not changed, f"a refused fmi2DoStep({detail}) changed {changed}"

    def get_state(self, reuse_index):
        reuse = (
            sorted(self.snapshots)[reuse_index % len(self.snapshots)]
            if reuse_index is not None and self.snapshots
            else None
        )
        self.enter("fmi2GetFMUstate")
        status, ptr = R.get_state(self.lib, self.comp, reuse)
        if self.check("fmi2GetFMUstate", status, OK if self.allowed("fmi2GetFMUstate") else ERROR) == OK:
            self.snapshots.pop(reuse, None)
            self.snapshots[ptr] = self.snapshot()

    def pick(self, index):
        return sorted(self.snapshots)[index % len(self.snapshots)] if self.snapshots else None

    def set_state(self, index):
        ptr = self.pick(index)
        status = self.call("fmi2SetFMUstate", self.comp, ptr)
        expected = OK if self.allowed("fmi2SetFMUstate") and ptr is not None else ERROR
        if self.check("fmi2SetFMUstate", status, expected) == OK:
            self.restore(self.snapshots[ptr])
            if self.state in (STEP, TERM, ERR):
                self.assert_finite("fmi2SetFMUstate")

    def free_state(self, index):
        ptr = self.pick(index)
        status = self.call_free_state(ptr)
        if self.check("fmi2FreeFMUstate", status, OK if self.allowed("fmi2FreeFMUstate") else ERROR) == OK:
            self.snapshots.pop(ptr, None)

    def serialize(self, index, mutation, position, byte):
        ptr = self.pick(index)
        self.enter("fmi2SerializeFMUstate", 2)
        status, data = R.serialize(self.lib, self.comp, ptr)
        if not self.allowed("fmi2SerializeFMUstate") or ptr is None:
            self.check("fmi2SerializeFMUstate", status, ERROR)
            self.enter("fmi2DeSerializeFMUstate")  # bytes from elsewhere: refused here as well
            self.check("fmi2DeSerializeFMUstate", R.deserialize(self.lib, self.comp, bytes(64))[0], ERROR)
            return
        self.check("fmi2SerializeFMUstate", status, OK)
        if mutation == "small":
            buf = C.create_string_buffer(len(data))
            status = self.call("fmi2SerializeFMUstate", self.comp, ptr, buf, len(data) - 1)
            self.check("fmi2SerializeFMUstate", status, ERROR, "buffer one byte too small")
            return
        if mutation == "truncate":
            data = data[: position % len(data)]
        elif mutation == "flip":
            k = position % len(data)
            data = data[:k] + bytes([data[k] ^ (byte | 1)]) + data[k + 1 :]
        elif mutation == "garbage":
            data = bytes((position * 131 + 7 * k + byte) & 0xFF for k in range(len(data)))
        elif mutation == "extend":
            data = data + bytes([byte])
        self.enter("fmi2DeSerializeFMUstate")
        status, new = R.deserialize(self.lib, self.comp, data)
        if self.check("fmi2DeSerializeFMUstate", status, OK if mutation == "none" else ERROR, mutation) == OK:
            self.snapshots[new] = self.snapshots[ptr]

    def status_inquiry(self, kind_of_value, kind):
        name = f"fmi2Get{kind_of_value}Status"
        ctype = {"": C.c_int, "Real": C.c_double, "Integer": C.c_int, "Boolean": C.c_int, "String": C.c_char_p}[
            kind_of_value
        ]
        value = ctype()
        status = self.call(name, self.comp, kind, C.byref(value))
        if not self.allowed(name):
            self.check(name, status, ERROR, f"kind={kind}")
            return
        if (kind_of_value, kind) == ("Real", R.LAST_SUCCESSFUL_TIME):
            self.check(name, status, OK, f"kind={kind}")
            assert value.value == self.time, f"fmi2LastSuccessfulTime = {value.value!r}, the FMU is at {self.time!r}"
        elif (kind_of_value, kind) == ("Boolean", R.TERMINATED):
            self.check(name, status, OK, f"kind={kind}")
            assert value.value == 0, "the FMU never asks to terminate"
        else:
            self.check(name, status, DISCARD, f"kind={kind} (no such status here)")

    def unsupported(self, name):
        """Functions whose capability flag is false, and fmi2CancelStep (no step is ever pending)."""
        self.check(name, self.call(name, self.comp, *UNSUPPORTED_ARGUMENTS[name]), ERROR)

    def debug_logging(self, on, categories):
        if categories == "null":
            status = self.call("fmi2SetDebugLogging", self.comp, on, 2, None)
            ok = False
        else:
            status = self.call(
                "fmi2SetDebugLogging", self.comp, on, len(categories), R.strings([c.encode() for c in categories])
            )
            ok = all(c in R.LOG_CATEGORIES for c in categories)
        self.check(
            "fmi2SetDebugLogging", status, OK if ok and self.allowed("fmi2SetDebugLogging") else ERROR, f"{categories}"
        )

    def inquiry(self):
        self.calls += 2
        assert self.lib.fmi2GetVersion() == b"2.0"
        assert self.lib.fmi2GetTypesPlatform() == b"default"

    def progress(self, choice):
        """The next step of a nominal life cycle from the current state."""
        if self.state == START:
            self.instantiate()
        elif self.state == INST:
            self.setup(0.0, True, 10.0, False, 0.0) if choice % 2 else self.simple("fmi2EnterInitializationMode")
        elif self.state == INIT:
            self.simple("fmi2ExitInitializationMode")
        elif self.state == STEP:
            self.simple("fmi2Terminate") if choice % 7 == 6 else self.do_step(0.0, self.fmu.step_size, False)
        elif choice % 6 == 5:
            self.free()
        elif choice % 6 == 4:
            self.simple("fmi2Reset")
        else:  # stay a while in the terminated or error state: what may (not) be called there
            [
                lambda: self.get_values("Real", self.real_vrs[:3]),
                lambda: self.status_inquiry("Real", R.LAST_SUCCESSFUL_TIME),
                lambda: self.status_inquiry("", R.DO_STEP_STATUS),
                lambda: self.unsupported("fmi2CancelStep"),
                lambda: self.simple("fmi2ExitInitializationMode"),
                lambda: self.do_step(0.0, self.fmu.step_size, False),
            ][choice // 6 % 6]()
        self.apply_poison()

    def apply_poison(self):
        """Once per instantiation or reset, the `poison` parameters (e.g. a time past which a step fails)."""
        if self.poison and self.state == INST and self.comp is not None and not self.poisoned:
            self.poisoned = True
            self.set_values("Real", [(self.by_name[name].vr, value, False) for name, value in self.poison.items()])


# ------------------------------------------------------------------------------------ strategies
def real_value(var_start):
    """(value, sane) for a Real: a sane small change, a special value or any double."""
    return st.one_of(
        st.floats(-1.0, 1.0).map(lambda u: ("sane", u)),
        st.sampled_from(SPECIAL_REALS).map(lambda x: ("raw", x)),
        st.floats(allow_nan=True, allow_infinity=True).map(lambda x: ("raw", x)),
    )


def vr_choice():
    return st.one_of(
        st.integers(0, 10_000).map(lambda k: ("known", k)),
        st.integers(0, 2**32 - 1).map(lambda k: ("raw", k)),
        st.integers(-3, 3).map(lambda k: ("edge", k)),
    )


CALL = st.one_of(
    st.tuples(st.just("progress"), st.integers(0, 1000)),
    st.tuples(st.just("progress"), st.integers(0, 1000)),
    st.tuples(st.just("progress"), st.integers(0, 1000)),
    st.tuples(
        st.just("set"),
        st.sampled_from(["Real", "Real", "Real", "Integer", "Boolean", "String"]),
        st.lists(
            st.tuples(
                vr_choice(),
                real_value(0.0),
                INT32,
                st.one_of(st.none(), st.text(max_size=12), st.sampled_from(NASTY_STRINGS)),
            ),
            min_size=0,
            max_size=4,
        ),
    ),
    st.tuples(st.just("wild_input"), st.integers(0, 100), st.sampled_from([1e20, -1e20, 1e300, 1e10, -1e6, 1e3])),
    st.tuples(
        st.just("null_arrays"),
        st.sampled_from(["Get", "Set"]),
        st.sampled_from(["Real", "Integer", "Boolean", "String"]),
        st.sampled_from(["vrs", "values", "both, nvr = 0"]),
    ),
    st.tuples(
        st.just("get"),
        st.sampled_from(["Real", "Real", "Integer", "Boolean", "String"]),
        st.lists(vr_choice(), min_size=0, max_size=5),
    ),
    st.tuples(
        st.just("step"),
        st.sampled_from([0.0, 0.0, 0.0, 1e-3, -1e-3, 1.0, math.nan, math.inf, 1e300]),
        st.sampled_from(
            [
                "default",
                "default",
                "double",
                "half",
                0.0,
                -1e-4,
                -math.inf,
                math.nan,
                math.inf,
                1e300,
                1e-300,
                10.0,
                1e4,
                1e7,
            ]
        ),
        st.booleans(),
    ),
    st.tuples(
        st.just("simple"),
        st.sampled_from(["fmi2EnterInitializationMode", "fmi2ExitInitializationMode", "fmi2Terminate", "fmi2Reset"]),
    ),
    st.tuples(
        st.just("setup"),
        st.sampled_from([0.0, 1.5, -2.0, 1e9, math.nan, math.inf, -math.inf, 1e308]),
        st.booleans(),
        st.sampled_from([1.0, 0.0, -1.0, math.nan, math.inf]),
        st.booleans(),
        st.sampled_from([1e-6, 0.0, -1.0, math.nan]),
    ),
    st.tuples(
        st.just("instantiate"),
        st.booleans(),
        st.booleans(),
        st.booleans(),
        st.booleans(),
        st.one_of(
            st.none(),
            st.tuples(st.just("name"), st.sampled_from(["%s%n%x", "n" * 3000, "ä ü"])),
            st.tuples(st.just("resource"), st.sampled_from(["", "file:///nonexistent/", "%s%n", "x" * 3000])),
        ),
    ),
    st.tuples(
        st.just("free"),
    ),
    st.tuples(st.just("get_state"), st.one_of(st.none(), st.integers(0, 100))),
    st.tuples(st.just("set_state"), st.integers(0, 100)),
    st.tuples(st.just("free_state"), st.integers(0, 100)),
    st.tuples(
        st.just("serialize"),
        st.integers(0, 100),
        st.sampled_from(["none", "none", "truncate", "flip", "garbage", "extend", "small"]),
        st.integers(0, 2**20),
        st.integers(0, 255),
    ),
    st.tuples(
        st.just("status"),
        st.sampled_from(["", "Real", "Integer", "Boolean", "String"]),
        st.sampled_from([0, 1, 2, 3, 99]),
    ),
    st.tuples(
        st.just("unsupported"),
        st.sampled_from(
            [
                "fmi2CancelStep",
                "fmi2GetDirectionalDerivative",
                "fmi2SetRealInputDerivatives",
                "fmi2GetRealOutputDerivatives",
            ]
        ),
    ),
    st.tuples(
        st.just("logging"),
        st.booleans(),
        st.one_of(st.just("null"), st.lists(st.sampled_from(R.LOG_CATEGORIES[:3] + ["bogus", ""]), max_size=3)),
    ),
    st.tuples(
        st.just("inquiry"),
    ),
)


def resolve_vr(ref: Reference, vtype: str, choice) -> int:
    kind, k = choice
    known = ref.known[vtype]
    if kind == "known" and known:
        return known[k % len(known)].vr
    if kind == "edge":  # just past the last value reference of the type, or the largest one
        return (len(known) + k) % 2**32
    return k


def run_call(ref: Reference, call):
    kind, *args = call
    if kind == "progress":
        ref.progress(args[0])
    elif kind == "set":
        vtype, raw = args
        pairs = []
        for vr_c, (rkind, x), i, s in raw:
            vr = resolve_vr(ref, vtype, vr_c)
            var = ref.by_vr.get((vtype, vr))
            if vtype == "Real":
                if rkind == "sane" and var is not None:
                    start = var.start if var.start is not None else 0.0
                    value = start + 0.1 * x * max(1.0, abs(start)) if var.causality == "input" else start
                    pairs.append((vr, value, True))
                else:
                    pairs.append((vr, x, False))
            elif vtype == "String":
                is_start = rkind == "sane" and var is not None and var.start is not None
                pairs.append((vr, var.start if is_start else s, is_start))
            else:
                is_start = rkind == "sane" and var is not None and var.start is not None
                pairs.append((vr, int(var.start) if is_start else i, is_start))
        ref.set_values(vtype, pairs)
    elif kind == "wild_input":
        inputs = [v for v in ref.known["Real"] if v.causality == "input"]
        if inputs:
            index, value = args
            ref.set_values("Real", [(inputs[index % len(inputs)].vr, value, False)])
    elif kind == "null_arrays":
        ref.null_arrays(*args)
    elif kind == "get":
        vtype, choices = args
        ref.get_values(vtype, [resolve_vr(ref, vtype, c) for c in choices])
    elif kind == "step":
        t_offset, h, no_set = args
        step = ref.fmu.step_size
        h = {"default": step, "double": 2 * step, "half": step / 2}.get(h, h)
        ref.do_step(t_offset, h, no_set)
    elif kind == "simple":
        ref.simple(args[0])
    elif kind == "setup":
        ref.setup(*args)
    elif kind == "instantiate":
        ref.instantiate(*args)
    elif kind == "free":
        ref.free()
    elif kind == "get_state":
        ref.get_state(args[0])
    elif kind == "set_state":
        ref.set_state(args[0])
    elif kind == "free_state":
        ref.free_state(args[0])
    elif kind == "serialize":
        ref.serialize(*args)
    elif kind == "status":
        ref.status_inquiry(*args)
    elif kind == "unsupported":
        ref.unsupported(args[0])
    elif kind == "logging":
        ref.debug_logging(*args)
    elif kind == "inquiry":
        ref.inquiry()


fmu = R.fmu_fixture(FMUS, scope="module")


def run_sequences(fmu: R.FmuBinary, poison: dict | None = None) -> dict:
    """Run the random call sequences on one FMU; returns the call count and the (function, state)
    cells of the state table the sequences exercised."""
    assert fmu.step_size, f"{fmu.identifier} declares no DefaultExperiment stepSize"
    counter = {"calls": 0, "sequences": 0}
    faulthandler.dump_traceback_later(240, exit=True)  # a hang fails the run instead of stalling CI

    @settings(
        max_examples=150,
        derandomize=True,
        database=None,
        deadline=None,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
    )
    @given(st.lists(CALL, min_size=100, max_size=140))
    def run(calls):
        ref = Reference(fmu)
        ref.poison = poison or {}
        fmu.log.clear()
        try:
            for call in calls:
                run_call(ref, call)
        finally:
            ref.close()
            counter["calls"] += ref.calls
            counter["sequences"] += 1

    try:
        run()
    finally:
        faulthandler.cancel_dump_traceback_later()
    print(f"{fmu.identifier}: {counter['calls']} FMI calls in {counter['sequences']} sequences")
    counter["cells"] = {(f, state) for (name, f, state) in COVERAGE if name == fmu.identifier}
    return counter


# One call per function of the state table, as descriptors for run_call (the FMU-state functions
# need a state first, in the same instance state).
TABLE_CALLS = {
    "fmi2SetDebugLogging": [("logging", True, ["logEvents"])],
    "fmi2Instantiate": [("instantiate", True, True, True, False)],
    "fmi2FreeInstance": [("free",)],
    "fmi2SetupExperiment": [("setup", 0.0, True, 1.0, False, 0.0)],
    "fmi2EnterInitializationMode": [("simple", "fmi2EnterInitializationMode")],
    "fmi2ExitInitializationMode": [("simple", "fmi2ExitInitializationMode")],
    "fmi2Terminate": [("simple", "fmi2Terminate")],
    "fmi2Reset": [("simple", "fmi2Reset")],
    "fmi2GetReal": [("get", "Real", [("known", 0), ("known", 10**4 - 1)])],
    "fmi2SetReal (parameter)": [("set", "Real", [(("known", 0), ("sane", 0.0), 0, None)])],
    "fmi2SetReal (input)": [("wild_input", 0, 1e-3)],
    "fmi2GetFMUstate": [("get_state", None)],
    "fmi2SetFMUstate": [("get_state", None), ("set_state", 0)],
    "fmi2FreeFMUstate": [("get_state", None), ("free_state", 0)],
    "fmi2SerializeFMUstate + fmi2DeSerializeFMUstate": [("get_state", None), ("serialize", 0, "none", 0, 0)],
    "fmi2DoStep": [("step", 0.0, "default", True)],
    "fmi2GetStatus": [("status", "", R.DO_STEP_STATUS)],
    "fmi2GetRealStatus": [("status", "Real", R.LAST_SUCCESSFUL_TIME)],
    "fmi2GetBooleanStatus": [("status", "Boolean", R.TERMINATED)],
    "fmi2CancelStep": [("unsupported", "fmi2CancelStep")],
}
PATH_TO = {
    START: [],
    INST: ["fmi2Instantiate"],
    INIT: ["fmi2Instantiate", "fmi2EnterInitializationMode"],
    STEP: ["fmi2Instantiate", "fmi2EnterInitializationMode", "fmi2ExitInitializationMode"],
    TERM: ["fmi2Instantiate", "fmi2EnterInitializationMode", "fmi2ExitInitializationMode", "fmi2Terminate"],
}


def drive_to(ref: Reference, state: str) -> None:
    """From START into `state` by nominal calls (the error state: step until the step fails)."""
    for name in PATH_TO.get(state, PATH_TO[STEP]):
        for call in TABLE_CALLS[name]:
            run_call(ref, call)
        ref.apply_poison()
    for _ in range(100):
        if ref.state == state:
            return
        ref.do_step(0.0, ref.fmu.step_size, False)
    assert ref.state == state, f"{ref.fmu.identifier}: could not reach state {state}"


def check_table(fmu: R.FmuBinary, states, poison: dict | None = None) -> None:
    """Every function of the table in every state, from a fresh instance each time: the status
    the standard prescribes (the Reference's checks), whatever the random sequences happen to hit."""
    failures = []
    for state in states:
        for function, calls in TABLE_CALLS.items():
            ref = Reference(fmu)
            ref.poison = poison or {}
            try:
                drive_to(ref, state)
                for call in calls:
                    run_call(ref, call)
            except AssertionError as exc:
                failures.append(f"{function} in {state}: {str(exc).splitlines()[0]}")
            finally:
                ref.close()
    assert not failures, f"{fmu.identifier}:\n" + "\n".join(failures)


def layer_state_table() -> dict[str, set[str]]:
    """The layer's state table: each row `#define MASK_<function> <states>` of fmi2_states.h as the
    set of states it allows, with the header's named groups of states (ANY_STATE, ...) resolved."""
    text = (LAYER / "fmi2_states.h").read_text().replace("\\\n", " ")  # join continued lines
    macros = dict(re.findall(r"^#define (\w+) +(.+)$", text, re.M))

    def states(expression: str) -> set[str]:
        assert re.fullmatch(r"[\w\s|()]+", expression), f"not a union of states: {expression}"
        names = re.findall(r"\w+", expression)
        return set().union(*({C_STATES[n]} if n in C_STATES else states(macros[n]) for n in names))

    return {name.removeprefix("MASK_"): states(body) for name, body in macros.items() if name.startswith("MASK_")}


def test_the_layer_state_table_is_the_standard_table():
    """The table the layer's entry points check (fmi2_states.h) says, row for row, what the two
    standard tables together say: the union of a function's rows in ALLOWED and ALLOWED_ME (an
    instance is only ever in the states of its own interface and the states both share)."""
    table = layer_state_table()
    standard = {f: ALLOWED.get(f, set()) | ALLOWED_ME.get(f, set()) for f in set(ALLOWED) | set(ALLOWED_ME)}
    assert set(table) == set(standard), (
        f"rows only in fmi2_states.h: {sorted(set(table) - set(standard))}, "
        f"only in the standard: {sorted(set(standard) - set(table))}"
    )
    wrong = {f: (sorted(table[f]), sorted(standard[f])) for f in standard if table[f] != standard[f]}
    assert not wrong, f"fmi2_states.h rows (layer, standard) that differ: {wrong}"


def test_every_entry_point_checks_its_own_row():
    """Each fmi2 function of the table begins with BEGIN_FUNCTION(<its own name>), so it checks its own
    row and names itself in the log."""
    source = (LAYER / "fmi2_layer.c").read_text()
    bodies = dict(re.findall(r"^fmi2Status (fmi2\w+)\([^)]*\)\s*\{\n(.*?)^\}", source, re.M | re.S))
    table = layer_state_table()
    assert not set(table) - set(bodies), f"no entry point in fmi2_layer.c for {sorted(set(table) - set(bodies))}"
    first = {f: bodies[f].strip().splitlines()[0] for f in table}
    wrong = {f: line for f, line in first.items() if line != f"BEGIN_FUNCTION({f});"}
    assert not wrong, f"entry points that do not begin with their own BEGIN_FUNCTION: {wrong}"
    checks = re.findall(r"\bfmu_begin\(m, ([^,]+),", source)
    assert checks == ["MASK_##function"], f"state checks outside BEGIN_FUNCTION, with masks {checks}"


def test_a_call_refused_by_the_table_names_itself(fmu):
    """Each getter, setter and status inquiry refused in a state outside its row logs its own name."""
    refused_in = {
        INST: [f"fmi2Get{t}" for t in VALUE_TYPES] + [f"fmi2Get{t}Status" for t in ("", *VALUE_TYPES)],
        TERM: [f"fmi2Set{t}" for t in VALUE_TYPES],
    }
    for state, functions in refused_in.items():
        ref = Reference(fmu)
        try:
            drive_to(ref, state)
            for name in functions:
                assert state not in ALLOWED[name]
                mark = len(fmu.log)
                function = getattr(ref.lib, name)
                # NULL arrays and value pointers: the state is checked first, so the state refuses
                status = function(ref.comp, 0, None) if name.endswith("Status") else function(ref.comp, None, 0, None)
                assert status == ERROR, f"{name} in state {state} returned {STATUS[status]}"
                messages = [entry[3] for entry in fmu.log[mark:]]
                assert f"{name} may not be called in state {state} (FMI 2.0, section 4.2.4)" in messages, messages
        finally:
            ref.close()


def test_every_function_in_every_state_follows_the_table(fmu):
    check_table(fmu, [START, INST, INIT, STEP, TERM])


@pytest.mark.slow
def test_random_call_sequences_follow_the_standard(fmu):
    """>= 10,000 raw FMI calls per FMU, each with the status FMI 2.0 prescribes."""
    counter = run_sequences(fmu)
    print(f"{fmu.identifier}: {len(counter['cells'])} (function, state) cells exercised")
    assert counter["calls"] >= CALLS_PER_FMU


@pytest.fixture(scope="module")
def failing_fmu():
    """The test FMU that fails on purpose (TestCounter, fail_at): the project's FMUs are hard to make
    fail during a step (they saturate), but the error state belongs to the shared layer, the same
    for all of them."""
    path = R.fmu_dir() / "TestCounter.fmu"
    if not path.exists():
        pytest.skip("TestCounter.fmu is not built")
    fmu = R.FmuBinary(path)
    yield fmu, {"fail_at": 4.5 * fmu.step_size}
    fmu.close()


def test_every_function_in_the_error_state_follows_the_table(failing_fmu):
    fmu, poison = failing_fmu
    check_table(fmu, [ERR], poison)


@pytest.mark.slow
def test_random_call_sequences_in_the_error_state(failing_fmu):
    fmu, poison = failing_fmu
    counter = run_sequences(fmu, poison)
    assert counter["calls"] >= CALLS_PER_FMU
    assert sum(1 for (f, state) in counter["cells"] if state == ERR) >= 15, "the sequences rarely reach the error state"


def test_missing_callbacks_do_not_crash(fmu):
    """FMI 2.0 requires the callbacks; an importer that passes none (or no logger) must still get
    statuses, not a crash, also on the error paths that would log."""
    lib = fmu.lib
    empty = R.fmi2CallbackFunctions()
    for callbacks in (C.byref(empty), None):
        comp = lib.fmi2Instantiate(b"bare", R.CS, fmu.guid.encode(), b"", callbacks, 0, 1)
        assert comp, "fmi2Instantiate without callbacks"
        assert lib.fmi2GetReal(comp, R.vrs([0]), 1, R.reals([0.0])) == ERROR  # forbidden in instantiated
        assert lib.fmi2SetupExperiment(comp, 0, 0.0, 0.0, 0, 0.0) == OK
        assert lib.fmi2EnterInitializationMode(comp) == OK
        assert lib.fmi2ExitInitializationMode(comp) == OK
        assert lib.fmi2DoStep(comp, 0.0, -1.0, 1) == ERROR
        assert lib.fmi2DoStep(comp, 0.0, fmu.step_size, 1) == OK
        status, state = R.get_state(lib, comp)
        assert status == OK
        assert R.deserialize(lib, comp, b"garbage")[0] == ERROR
        assert R.free_state(lib, comp, state) == OK
        lib.fmi2FreeInstance(comp)
    assert lib.fmi2Instantiate(b"bare", R.CS, b"{wrong}", b"", None, 0, 0) is None


# ------------------------------------------------------------------------------------ Model Exchange
ME_FMUS = [
    name
    for name in FMUS
    if (R.fmu_dir() / f"{name}.fmu").exists()
    and read_model_description(str(R.fmu_dir() / f"{name}.fmu")).modelExchange is not None
]
ME_PATH_TO = {
    INST: [],
    INIT: ["fmi2EnterInitializationMode"],
    EVENT: ["fmi2EnterInitializationMode", "fmi2ExitInitializationMode"],
    CONT: ["fmi2EnterInitializationMode", "fmi2ExitInitializationMode", "fmi2EnterContinuousTimeMode"],
    TERM: ["fmi2EnterInitializationMode", "fmi2ExitInitializationMode", "fmi2Terminate"],
}


def me_calls(fmu: R.FmuBinary) -> dict:
    """One call with valid arguments per function of the Model Exchange table (and fmi2DoStep and a
    status inquiry, which no Model Exchange state allows): name -> call(lib, comp) -> status."""
    nx = fmu.md.numberOfContinuousStates
    tau = next(v for v in fmu.variables if v.causality == "input")
    vector = lambda: R.reals([0.0] * nx)  # noqa: E731 - the zero state is a valid one of every plant
    flag = lambda: C.pointer(C.c_int())  # noqa: E731
    return {
        "fmi2SetTime": lambda lib, c: lib.fmi2SetTime(c, 0.0),
        "fmi2SetContinuousStates": lambda lib, c: lib.fmi2SetContinuousStates(c, vector(), nx),
        "fmi2EnterEventMode": lambda lib, c: lib.fmi2EnterEventMode(c),
        "fmi2NewDiscreteStates": lambda lib, c: lib.fmi2NewDiscreteStates(
            c, C.cast(C.pointer((C.c_int * 8)()), C.c_void_p)
        ),
        "fmi2EnterContinuousTimeMode": lambda lib, c: lib.fmi2EnterContinuousTimeMode(c),
        "fmi2CompletedIntegratorStep": lambda lib, c: lib.fmi2CompletedIntegratorStep(c, 1, flag(), flag()),
        "fmi2GetDerivatives": lambda lib, c: lib.fmi2GetDerivatives(c, vector(), nx),
        "fmi2GetEventIndicators": lambda lib, c: lib.fmi2GetEventIndicators(c, None, 0),
        "fmi2GetContinuousStates": lambda lib, c: lib.fmi2GetContinuousStates(c, vector(), nx),
        "fmi2GetNominalsOfContinuousStates": lambda lib, c: lib.fmi2GetNominalsOfContinuousStates(c, vector(), nx),
        "fmi2Terminate": lambda lib, c: lib.fmi2Terminate(c),
        "fmi2GetReal": lambda lib, c: lib.fmi2GetReal(c, R.vrs([0]), 1, R.reals([0.0])),
        "fmi2SetReal": lambda lib, c: lib.fmi2SetReal(c, R.vrs([tau.vr]), 1, R.reals([0.25])),
        "fmi2DoStep": lambda lib, c: lib.fmi2DoStep(c, 0.0, fmu.step_size, 1),
        "fmi2GetRealStatus": lambda lib, c: lib.fmi2GetRealStatus(c, R.LAST_SUCCESSFUL_TIME, R.reals([0.0])),
    }


@pytest.mark.parametrize("name", ME_FMUS)
def test_every_model_exchange_function_in_every_state_follows_the_table(name):
    """A fresh Model Exchange instance per (function, state): fmi2OK where FMI 2.0 section 3.2.3
    allows the call (with valid arguments), otherwise fmi2Error with a log line naming the function."""
    fmu = R.FmuBinary(R.fmu_dir() / f"{name}.fmu")
    failures, cells = [], 0
    try:
        for state, path in ME_PATH_TO.items():
            for function, call in me_calls(fmu).items():
                comp = fmu.instantiate(fmu_type=R.ME)
                assert comp, f"{name}: fmi2Instantiate for Model Exchange"
                try:
                    assert fmu.lib.fmi2SetupExperiment(comp, 0, 0.0, 0.0, 0, 0.0) == OK
                    for step in path:
                        assert getattr(fmu.lib, step)(comp) == OK, f"{step} on the way to {state}"
                    mark = len(fmu.log)
                    status = call(fmu.lib, comp)
                    expected = OK if state in ALLOWED_ME.get(function, set()) else ERROR
                    logged = [entry[3] for entry in fmu.log[mark:] if entry[1] == ERROR]
                    if status != expected or (expected == ERROR and not any(function in m for m in logged)):
                        failures.append(f"{function} in {state}: {STATUS[status]}, log {logged}")
                    cells += 1
                finally:
                    fmu.lib.fmi2FreeInstance(comp)
    finally:
        fmu.close()
    assert not failures, f"{name}:\n" + "\n".join(failures)
    assert cells == len(ME_PATH_TO) * len(me_calls(fmu))


@pytest.mark.parametrize("name", ["Pendulum", "TestCounter"])
def test_the_refused_functions_are_the_capability_tables_with_its_lines(name):
    """Model Exchange and Co-Simulation (Pendulum) and Co-Simulation only (TestCounter): every function
    fmugen's table refuses is refused in every state with the table's line, and no other."""
    fmu = R.FmuBinary(R.fmu_dir() / f"{name}.fmu")
    build = build_of_fmu(fmu.path)
    assert set(refused(build)) == set(UNSUPPORTED_ARGUMENTS)
    try:
        for function, arguments in UNSUPPORTED_ARGUMENTS.items():
            comp = fmu.instantiate(function)
            getattr(fmu.lib, function).restype = C.c_int
            assert getattr(fmu.lib, function)(C.c_void_p(comp), *arguments) == ERROR
            assert fmu.log[-1][3] == refusal_line(build, function), fmu.log[-1]
            fmu.lib.fmi2FreeInstance(C.c_void_p(comp))
    finally:
        fmu.close()
