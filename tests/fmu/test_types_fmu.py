"""TestTypes (fmus/fmi3/TestTypes.fmu): every FMI 3.0 variable type through fmpy's FMU3Slave, each
output derived here on its own from the rule variables.toml states for its type.

For every type T the FMU has an input u_T, a tunable parameter k_T and an output y_T. The rules,
written out below independently of the C: an integer sum wraps modulo 2^bits (two's complement for
the signed types), a Float32 product is rounded to single precision (NumPy's float32), a Boolean is
u xor k, a String k followed by u, a Binary u's bytes xored with k's (cyclically), an Enumeration
the item after u (after the last, k). Every value is compared exactly: each rule is exact in its
type, so any difference is a translation bug in the core or the FMI 3.0 layer.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from fmpy import read_model_description

from helpers import FMUS, require_built
from helpers.fmi3 import fmpy_slave3, validated_fmi3_fmu

PATH = FMUS / "fmi3" / "TestTypes.fmu"
INTEGERS = {  # type: (bits, signed)
    "Int8": (8, True),
    "UInt8": (8, False),
    "Int16": (16, True),
    "UInt16": (16, False),
    "Int32": (32, True),
    "UInt32": (32, False),
    "Int64": (64, True),
    "UInt64": (64, False),
}
TYPES = ("Float32", "Float64", *INTEGERS, "Boolean", "String", "Binary", "Enumeration")
GEAR = [("park", 1), ("reverse", 2), ("neutral", 3), ("drive", 5)]  # the declaration order of variables.toml


def limits(t: str) -> tuple[int, int]:
    bits, signed = INTEGERS[t]
    return (-(2 ** (bits - 1)), 2 ** (bits - 1) - 1) if signed else (0, 2**bits - 1)


def wrapped(x: int, t: str) -> int:
    bits, signed = INTEGERS[t]
    x %= 2**bits
    return x - 2**bits if signed and x >= 2 ** (bits - 1) else x


def expected(t: str, u, k):
    """y_T from u_T and k_T, by the rule of variables.toml."""
    if t in INTEGERS:
        return wrapped(u + k, t)
    if t == "Float32":
        return float(np.float32(u) * np.float32(k))
    if t == "Float64":
        return u * k
    if t == "Boolean":
        return u != k
    if t == "String":
        return k + u
    if t == "Binary":
        return bytes(b ^ k[j % len(k)] for j, b in enumerate(u)) if k else u
    values = [v for _, v in GEAR]
    j = values.index(u)
    return values[j + 1] if j + 1 < len(values) else k


def cases(t: str) -> list[tuple]:
    """(u, k) pairs of type t: its extremes (where a sum wraps), zero and everyday values."""
    if t in INTEGERS:
        low, high = limits(t)
        return [(high, 1), (low, -1 if low else high), (high, high), (low, low), (0, 0), (high // 3, -(low // 5))]
    return {
        "Float32": [(1.1, 3.3), (1e-30, 1e-10), (-2.5, 0.1), (3.0e38, 1.1), (0.0, -7.0)],
        "Float64": [(1.1, 3.3), (1e-300, 1e-20), (-2.5, 0.1), (1.7e308, 0.5), (0.0, -7.0)],
        "Boolean": [(False, False), (True, False), (False, True), (True, True), (True, True)],
        "String": [("world", "hello, "), ("", "k"), ("u", ""), ("äö", "€ "), ("", "")],
        "Binary": [(b"\x01\x02\xa0", b"\xff\x0f"), (b"", b"\x01"), (b"\x00\xff", b""), (bytes(range(256)), b"\x5a")],
        "Enumeration": [(1, 3), (3, 1), (5, 2), (5, 5), (2, 1)],
    }[t]


class Instance:
    """One FMU3Slave of TestTypes; get and set by variable name, in the type of the variable."""

    def __init__(self, name: str = "types"):
        require_built(PATH)
        self.log: list[str] = []
        self.md, self.var, self.fmu = fmpy_slave3(
            PATH, name, logMessage=lambda env, status, category, message: self.log.append(message.decode())
        )

    def _accessor(self, kind: str, name: str):
        vtype = self.var[name].type
        return getattr(self.fmu, f"{kind}{'Int64' if vtype == 'Enumeration' else vtype}")

    def size(self, name: str) -> int | None:
        """The number of elements of an array (a structural dimension read from the FMU); None: a scalar."""
        dims = self.var[name].dimensions
        if not dims:
            return None
        return math.prod(
            int(d.start) if d.start is not None else self.fmu.getUInt64([d.valueReference])[0] for d in dims
        )

    def get(self, name: str):
        """A scalar's value, an array's elements as a list."""
        size = self.size(name)
        values = self._accessor("get", name)([self.var[name].valueReference], size or 1)
        return values if size else values[0]

    def set(self, name: str, value) -> None:
        self._accessor("set", name)([self.var[name].valueReference], value if self.size(name) else [value])

    def close(self) -> None:
        self.fmu.terminate()
        self.fmu.freeInstance()


@pytest.fixture
def instance():
    inst = Instance()
    yield inst
    inst.close()


def test_the_fmu_validates_and_declares_every_type():
    """The FMI 3.0 schema and fmpy's checks; u_T, k_T, y_T of every type, the enumeration's items."""
    require_built(PATH)
    validated_fmi3_fmu(PATH, "TestTypes ")
    md = read_model_description(str(PATH))
    types = {v.name: v.type for v in md.modelVariables}
    for t in TYPES:
        assert [types[f"{p}_{t}"] for p in "uky"] == [t] * 3, t
    [gear] = md.typeDefinitions
    assert [(item.name, int(item.value)) for item in gear.items] == GEAR
    assert {v.declaredType.name for v in md.modelVariables if v.type == "Enumeration"} == {"Gear"}
    assert not (FMUS / "TestTypes.fmu").exists(), "FMI 2.0 has not these types: no FMI 2.0 build"


def test_start_values_give_the_rules_results(instance):
    instance.fmu.enterInitializationMode()
    instance.fmu.exitInitializationMode()
    md_start = {v.name: v.start for v in instance.md.modelVariables}
    for t in TYPES:
        u, k = instance.get(f"u_{t}"), instance.get(f"k_{t}")
        assert instance.get(f"y_{t}") == expected(t, u, k), t
        if t not in ("Binary", "String", "Boolean"):
            assert u == type(u)(md_start[f"u_{t}"]), t
    assert instance.get("u_Binary") == bytes.fromhex("0102a0")
    assert instance.get("n_steps") == 0


def test_every_type_at_its_extremes_through_steps(instance):
    """Each case set (the first in Initialization Mode, the others in Step Mode, k_T tunable), a
    step, then every y_T read and derived here; n_steps counts the steps."""
    n = max(len(cases(t)) for t in TYPES)
    instance.fmu.enterInitializationMode()
    for case in range(n):
        for t in TYPES:
            u, k = cases(t)[case % len(cases(t))]
            instance.set(f"u_{t}", u)
            instance.set(f"k_{t}", k)
        if case == 0:
            instance.fmu.exitInitializationMode()
        instance.fmu.doStep(case * 1e-3, 1e-3)
        for t in TYPES:
            u, k = cases(t)[case % len(cases(t))]
            want = expected(t, u, k)
            got = instance.get(f"y_{t}")
            assert got == want and type(got) is type(want), f"{t}: u={u!r} k={k!r}: {got!r}, not {want!r}"
        assert instance.get("n_steps") == case + 1


def test_outputs_follow_inputs_at_once(instance):
    """Direct feedthrough, as declared: a set moves the output before the next step."""
    instance.fmu.enterInitializationMode()
    instance.fmu.exitInitializationMode()
    instance.set("u_Int16", -32768)
    instance.set("k_Int16", -1)
    assert instance.get("y_Int16") == 32767
    instance.set("u_String", "!")
    assert instance.get("y_String") == "hello, !"
    instance.set("u_Enumeration", 5)
    assert instance.get("y_Enumeration") == instance.get("k_Enumeration") == 3


@pytest.mark.parametrize(
    ("name", "value", "why"),
    [
        ("u_Enumeration", 4, "not an item of its enumeration"),
        ("k_Enumeration", 0, "not an item of its enumeration"),
        ("u_Float32", float("nan"), "is not finite"),
        ("k_Float32", float("inf"), "is not finite"),
    ],
)
def test_a_value_outside_its_type_is_refused_and_changes_nothing(instance, name, value, why):
    """fmi3Error (fmpy raises) with a line naming the call, the variable and why; the value kept."""
    instance.fmu.enterInitializationMode()
    instance.fmu.exitInitializationMode()
    before = instance.get(name)
    with pytest.raises(Exception, match="failed with status 3"):
        instance.set(name, value)
    assert instance.log[-1].startswith(f"fmi3Set{instance.var[name].type.replace('Enumeration', 'Int64')}: {name} = ")
    assert why in instance.log[-1]
    assert instance.get(name) == before


def test_a_float32_product_beyond_its_range_is_refused_not_handed_out(instance):
    """3e38 * 10 is beyond Float32: the output would be inf, so the get is refused (the instance
    stays usable: a smaller input gives a finite output again)."""
    instance.fmu.enterInitializationMode()
    instance.fmu.exitInitializationMode()
    instance.set("u_Float32", 3.0e38)
    instance.set("k_Float32", 10.0)
    with pytest.raises(Exception, match="failed with status 3"):
        instance.get("y_Float32")
    instance.set("k_Float32", 0.5)
    assert instance.get("y_Float32") == expected("Float32", 3.0e38, 0.5)


def test_fmu_state_round_trip_keeps_every_type(instance):
    """A state taken with values of every type, serialized and set in a fresh instance: every
    input, parameter and output as it was, the Binary's and String's bytes too."""
    instance.fmu.enterInitializationMode()
    instance.fmu.exitInitializationMode()
    for t in TYPES:
        u, k = cases(t)[1]
        instance.set(f"u_{t}", u)
        instance.set(f"k_{t}", k)
    instance.fmu.doStep(0.0, 1e-3)
    names = [f"{p}_{t}" for t in TYPES for p in "uky"] + ["n_steps"]
    before = {n: instance.get(n) for n in names}
    data = instance.fmu.serializeFMUState(instance.fmu.getFMUState())
    other = Instance("restored")
    try:
        other.fmu.enterInitializationMode()
        other.fmu.exitInitializationMode()
        other.fmu.setFMUState(other.fmu.deserializeFMUState(data))
        assert {n: other.get(n) for n in names} == before
    finally:
        other.close()


def test_a_matrix_input_gives_its_transpose():
    """u_matrix (2 x 3) and y_matrix (3 x 2): <Dimension>s of their shapes, elements row-major, y the
    transpose of u, set whole and read whole (fmpy's flat lists), at the start and after a step."""
    inst = Instance()
    try:
        u, y = inst.var["u_matrix"], inst.var["y_matrix"]
        assert [int(d.start) for d in u.dimensions] == [2, 3] and [int(d.start) for d in y.dimensions] == [3, 2]
        inst.fmu.enterInitializationMode()
        inst.fmu.exitInitializationMode()
        start = np.array([float(x) for x in u.start.split()]).reshape(2, 3)
        got = np.array(inst.fmu.getFloat64([y.valueReference], 6)).reshape(3, 2)
        assert np.array_equal(got, start.T)
        value = np.array([[0.5, -1.0, 2.0], [1e-300, 7.0, -3.25]])
        inst.fmu.setFloat64([u.valueReference], list(value.ravel()))
        inst.fmu.doStep(0.0, 1e-3)
        assert np.array_equal(np.array(inst.fmu.getFloat64([y.valueReference], 6)).reshape(3, 2), value.T)
        assert inst.fmu.getFloat64([u.valueReference], 6) == list(value.ravel())
    finally:
        inst.close()


def moved(t: str, value):
    """Another value of type t."""
    if t == "Boolean":
        return not value
    if t in ("String", "Binary"):
        return value + (b"\x07" if t == "Binary" else "x")
    if isinstance(value, list):
        return [x + 1.0 for x in value]
    if t == "Enumeration":
        return 2 if value != 2 else 3
    if t in INTEGERS:
        return value - 1 if value == limits(t)[1] else value + 1
    return value * 1.5 + 1.0


def time_dependent(outputs: list[str]) -> list[str]:
    """The outputs that move with the start time moved, at the same step (the counter does not: it
    counts steps, a hidden state)."""
    rows = []
    for start in (0.0, 0.25):
        inst = Instance(f"start {start}")
        try:
            inst.fmu.enterInitializationMode(startTime=start)
            inst.fmu.exitInitializationMode()
            inst.fmu.doStep(start, 1e-3)
            rows.append({y: inst.get(y) for y in outputs})
        finally:
            inst.close()
    return [y for y in outputs if rows[0][y] != rows[1][y]]


def test_outputs_declare_exactly_what_moves_them(instance):
    """<Output> dependencies of every y_T against a measurement: each input and parameter of every
    type moved (and put back) at two points (the starts, and u_Enumeration at its last item, where
    y follows k), the outputs that change seen, and time (the start time moved); declared and
    measured agree both ways."""
    instance.fmu.enterInitializationMode()
    instance.fmu.exitInitializationMode()
    knowns = [f"{p}_{t}" for t in TYPES for p in "uk"] + ["u_matrix"]
    outputs = [v.name for v in instance.md.modelVariables if v.causality == "output"]
    seen: dict[str, set[str]] = {y: set() for y in outputs}
    for point in ({}, {"u_Enumeration": 5}):
        for name, value in point.items():
            instance.set(name, value)
        base = {y: instance.get(y) for y in outputs}
        for known in knowns:
            value = instance.get(known)
            instance.set(
                known, moved(instance.var[known].type if known == "u_matrix" else known.split("_", 1)[1], value)
            )
            seen.update({y: seen[y] | {known} for y in outputs if instance.get(y) != base[y]})
            instance.set(known, value)
    for y in time_dependent(outputs):
        seen[y].add("time")
    declared = {u.variable.name: {d.name for d in u.dependencies} for u in instance.md.outputs}
    assert declared == seen
    assert declared["n_steps"] == set() and declared["y_Enumeration"] == {"u_Enumeration", "k_Enumeration"}


# ------------------------------------------------------------------------ structural parameters
@pytest.mark.parametrize("n", [None, 5, 16])
def test_the_structural_parameter_sizes_ramp(n):
    """n (default 3; 5; its max, 16) set in Configuration Mode sizes ramp: ramp[i] = i * t at the
    start time and after each step, n elements exactly (fewer or more are refused)."""
    inst = Instance()
    try:
        ramp = inst.var["ramp"]
        assert [d.valueReference for d in ramp.dimensions] == [inst.var["n"].valueReference]
        if n is not None:
            inst.fmu.enterConfigurationMode()
            inst.set("n", n)
            assert inst.get("n") == n
            inst.fmu.exitConfigurationMode()
        size = n or 3
        t, h = 0.5, 0.125
        inst.fmu.enterInitializationMode(startTime=t)
        inst.fmu.exitInitializationMode()
        for _ in range(3):
            assert inst.get("ramp") == [(i + 1) * t for i in range(size)]
            inst.fmu.doStep(t, h)
            t += h
        for wrong in (size - 1, size + 1):
            with pytest.raises(Exception, match="failed with status 3"):
                inst.fmu.getFloat64([ramp.valueReference], wrong)
            assert f"not nValues = {wrong}" in inst.log[-1]
    finally:
        inst.close()


def test_the_structural_parameter_is_set_in_configuration_mode_only():
    """n is refused before Configuration Mode, in Initialization Mode, in Step Mode and (being fixed)
    in Reconfiguration Mode, each with a line naming it; beyond its max too. Reconfiguration Mode
    leads back to Step Mode, where steps go on."""
    inst = Instance()
    try:
        refused = []

        def set_n(value):
            with pytest.raises(Exception, match="failed with status 3"):
                inst.set("n", value)
            refused.append(inst.log[-1])

        set_n(4)  # Instantiated
        inst.fmu.enterConfigurationMode()
        set_n(17)  # beyond max
        inst.fmu.exitConfigurationMode()
        inst.fmu.enterInitializationMode()
        set_n(4)
        inst.fmu.exitInitializationMode()
        set_n(4)  # Step Mode
        inst.fmu.enterConfigurationMode()  # Reconfiguration Mode
        set_n(4)
        inst.fmu.exitConfigurationMode()
        inst.fmu.doStep(0.0, 1e-3)
        assert inst.get("n") == 3 and inst.get("n_steps") == 1
        assert all(line.startswith("fmi3SetUInt64: n ") for line in refused), refused
        assert "out of range (1 .. 16)" in refused[1] and "in state reconfigurationMode" in refused[4]
    finally:
        inst.close()


def test_configuration_mode_functions_in_every_state():
    """fmi3EnterConfigurationMode in Instantiated and Step Mode, fmi3ExitConfigurationMode in
    (Re)Configuration Mode: fmi3OK there, fmi3Error with a line naming the function elsewhere."""
    import ctypes

    rows = {"enter": {"Instantiated", "StepMode"}, "exit": {"ConfigurationMode", "ReconfigurationMode"}}
    paths = {  # how to reach each state from a fresh instance
        "Instantiated": [],
        "ConfigurationMode": ["enter"],
        "InitializationMode": ["init"],
        "StepMode": ["init", "exit_init"],
        "ReconfigurationMode": ["init", "exit_init", "enter"],
        "Terminated": ["init", "exit_init", "terminate"],
    }
    for state, path in paths.items():
        for call in ("enter", "exit"):
            inst = Instance(state)
            fmu, c = inst.fmu, ctypes.c_void_p(inst.fmu.component)
            steps = {
                "enter": fmu.enterConfigurationMode,
                "init": fmu.enterInitializationMode,
                "exit_init": fmu.exitInitializationMode,
                "terminate": fmu.terminate,
            }
            for step in path:
                steps[step]()
            function = getattr(fmu.dll, f"fmi3{call.capitalize()}ConfigurationMode")
            status = function(c)
            if state in rows[call]:
                assert status == 0, (call, state, inst.log[-1:])
            else:
                assert status == 3 and inst.log[-1].startswith(f"{function.__name__} may not be called in "), (
                    call,
                    state,
                    inst.log[-1:],
                )
            fmu.freeInstance()
