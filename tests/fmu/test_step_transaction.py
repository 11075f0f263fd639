"""The one step transaction of the FMU core (models_src/common/fmu_core.c), through every FMI path
that takes it: fmi2DoStep, fmi3DoStep and the Scheduled Execution build's fmi3ActivateModelPartition.

TestCounter warns on purpose in a step (or activation) that ends after its parameter warn_at, and
fails on purpose after fail_at. The core's contract, the same for a step and a partition:
  - a warning of the model is a success: the call returns Warning with the model's log line, the
    time moves on, the outputs are those the model computed, and the instance goes on stepping;
  - a failure returns Error, rolls the values back to the last successful point and enters the
    error state.
Until the core existed, the FMI 2.0 step accepted a warning and the Scheduled Execution activation
turned it into an error state; these tests hold all three paths to one answer.
"""

from __future__ import annotations

import ctypes as C
from pathlib import Path

import pytest
from fmpy import extract, read_model_description
from fmpy.fmi3 import fmi3LogMessageCallback

from cosim.fmi.fmi2 import callbacks, open_library
from cosim.fmi.fmi3 import open_library3
from cosim.fmi.fmi3_scheduled import PROTOTYPES_SE, input_clocks
from helpers import FMUS

OK, WARNING, ERROR = 0, 1, 3
H = 1e-3  # s: TestCounter's T_count, the interval of its clock, and the step size here
WARN_AT = 2.5e-3  # s: the third step (ending at 3 ms) warns
FAIL_AT = 4.5e-3  # s: the fifth step (ending at 5 ms) fails


class Counter:
    """One TestCounter binary (FMI 2.0, FMI 3.0 Co-Simulation or Scheduled Execution) driven through
    raw calls: instantiate with warn_at and fail_at set, advance to a time, read x and t_end."""

    def __init__(self, fmu: Path, version: int, scheduled: bool = False):
        assert fmu.exists(), f"{fmu} was not built"
        self.version, self.scheduled = version, scheduled
        self.md = read_model_description(str(fmu))
        self.dir = Path(extract(str(fmu)))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.log: list[str] = []
        if version == 2:
            self.dll = open_library(self.dir / "binaries" / "linux64" / "TestCounter.so")
            self.cb = callbacks(lambda instance, status, category, message: self.log.append(message))
        else:
            self.dll = open_library3(self.dir / "binaries" / "x86_64-linux" / "TestCounter.so")
            for name, (restype, argtypes) in PROTOTYPES_SE.items():
                getattr(self.dll, name).restype, getattr(self.dll, name).argtypes = restype, argtypes
            self.logger = fmi3LogMessageCallback(lambda env, status, category, msg: self.log.append(msg.decode()))

    def start(self):
        """An instance in Step Mode (or Clock Activation Mode) at t = 0 with warn_at and fail_at set."""
        token = self.md.guid.encode() if self.version == 2 else self.md.instantiationToken.encode()
        d = self.dll
        if self.version == 2:
            c = d.fmi2Instantiate(b"counter", 1, token, b"", C.byref(self.cb), False, False)
            assert c, self.log[-3:]
            assert d.fmi2SetupExperiment(c, False, 0.0, 0.0, False, 0.0) == OK
            assert d.fmi2EnterInitializationMode(c) == OK
        else:
            if self.scheduled:
                args = (None, self.logger, None, None, None)
                c = d.fmi3InstantiateScheduledExecution(b"counter", token, b"", False, False, *args)
            else:
                args = (False, False, None, 0, None, self.logger, None)
                c = d.fmi3InstantiateCoSimulation(b"counter", token, b"", False, False, *args)
            assert c, self.log[-3:]
            assert d.fmi3EnterInitializationMode(c, False, 0.0, 0.0, False, 0.0) == OK
        assert self.set(c, {"warn_at": WARN_AT, "fail_at": FAIL_AT, "u": 1.0}) == OK, self.log[-3:]
        assert (d.fmi2ExitInitializationMode(c) if self.version == 2 else d.fmi3ExitInitializationMode(c)) == OK
        return c

    def set(self, c, values: dict) -> int:
        n = len(values)
        vrs = (C.c_uint32 * n)(*(self.vr[name] for name in values))
        reals = (C.c_double * n)(*values.values())
        if self.version == 2:
            return self.dll.fmi2SetReal(c, vrs, n, reals)
        return self.dll.fmi3SetFloat64(c, vrs, n, reals, n)

    def reals(self, c, names: list[str]) -> list[float]:
        n = len(names)
        vrs, out = (C.c_uint32 * n)(*(self.vr[name] for name in names)), (C.c_double * n)()
        status = (
            self.dll.fmi2GetReal(c, vrs, n, out) if self.version == 2 else self.dll.fmi3GetFloat64(c, vrs, n, out, n)
        )
        assert status == OK, self.log[-3:]
        return list(out)

    def advance(self, c, t: float, h: float) -> int:
        """The step from t to t + h: doStep, or the activation of count_clock at t + h."""
        d = self.dll
        if self.version == 2:
            return d.fmi2DoStep(c, t, h, True)
        if self.scheduled:
            (clock,) = input_clocks(str(self.dir))
            return d.fmi3ActivateModelPartition(C.c_void_p(c), clock.vr, t + h)
        flags, last = [C.c_bool() for _ in range(3)], C.c_double()
        return d.fmi3DoStep(c, t, h, True, *(C.byref(f) for f in flags), C.byref(last))

    def free(self, c) -> None:
        (self.dll.fmi2FreeInstance if self.version == 2 else self.dll.fmi3FreeInstance)(c)


PATHS = {
    "fmi2DoStep": (FMUS / "TestCounter.fmu", 2, False),
    "fmi3DoStep": (FMUS / "fmi3" / "TestCounter.fmu", 3, False),
    "fmi3ActivateModelPartition": (FMUS / "fmi3" / "scheduled" / "TestCounter.fmu", 3, True),
}


@pytest.fixture(scope="module", params=sorted(PATHS))
def counter(request):
    fmu, version, scheduled = PATHS[request.param]
    return request.param, Counter(fmu, version, scheduled)


def test_a_step_that_warns_is_taken_and_returns_warning(counter):
    function, b = counter
    c = b.start()
    try:
        statuses = []
        for k in range(4):  # steps ending at 1, 2, 3 and 4 ms: the last two pass warn_at
            statuses.append(b.advance(c, k * H, H))
            x, t_end = b.reals(c, ["x", "t_end"])
            assert t_end == pytest.approx((k + 1) * H, rel=1e-12), f"{function}: the step was not taken"
            assert x == pytest.approx((k + 1) * H, rel=1e-12), f"{function}: x = gain * u * t, u = 1"
        assert statuses == [OK, OK, WARNING, WARNING], f"{function}: {statuses}, log {b.log[-3:]}"
        assert any("warn_at" in line for line in b.log), b.log[-3:]
    finally:
        b.free(c)


def test_a_step_that_fails_rolls_back_and_enters_the_error_state(counter):
    function, b = counter
    c = b.start()
    try:
        for k in range(4):
            assert b.advance(c, k * H, H) in (OK, WARNING), b.log[-3:]
        before = b.reals(c, ["x", "t_end"])
        assert b.advance(c, 4 * H, H) == ERROR, f"{function}: the step past fail_at did not fail"
        assert any("failing on purpose" in line for line in b.log), b.log[-3:]
        assert b.reals(c, ["x", "t_end"]) == before, f"{function}: the failed step left a trace"
        assert b.advance(c, 4 * H, H) == ERROR, f"{function}: an instance in the error state stepped on"
    finally:
        b.free(c)
