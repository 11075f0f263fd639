"""fmi2GetFMUstate / fmi2SetFMUstate and serialization, for every FMU: bitwise round trips.

Stepping on from a restored state must reproduce the original continuation exactly (every Real,
bit for bit, under the same inputs); a serialized state must do the same after deserialization,
in the same instance or in another one; bytes that are not such a state (garbage, truncated,
extended, one flipped bit, another FMU's state) must be refused with fmi2Error and a log line, and
the instance must go on working.
"""

from __future__ import annotations

import pytest

import fmi2_raw as R
from fmi2_raw import ERROR, OK, Instance

FMUS = R.model_fmus()
WARMUP, CONTINUATION = 37, 60


fmu = R.fmu_fixture(FMUS, scope="module")


@pytest.fixture
def inst(fmu):
    instance = Instance(fmu, "original").initialize()
    yield instance
    instance.free()


def logged_error(fmu, mark: int) -> bool:
    return any(status == ERROR and text for _, status, _, text in fmu.log[mark:])


def test_continuation_from_a_restored_state_is_bitwise_identical(inst):
    inst.run(0, WARMUP)
    t = inst.time
    state = inst.get_state()
    first = inst.run(WARMUP, CONTINUATION)
    inst.set_state(state, t)
    assert inst.run(WARMUP, CONTINUATION) == first
    inst.set_state(state, t)  # a state can be restored more than once
    assert inst.run(WARMUP, CONTINUATION) == first
    inst.free_state(state)


def test_restored_state_undoes_different_inputs(inst, fmu):
    """Restoring after a continuation under *other* inputs still gives the original continuation:
    nothing of the discarded branch survives in the instance."""
    inst.run(0, WARMUP)
    t = inst.time
    state = inst.get_state()
    first = inst.run(WARMUP, CONTINUATION)
    inst.set_state(state, t)
    other = inst.run(WARMUP + 1000, CONTINUATION)
    if R.input_signal(fmu, 0)[0]:
        assert other != first, "the test's inputs do not reach the outputs"
    inst.set_state(state, t)
    assert inst.run(WARMUP, CONTINUATION) == first
    inst.free_state(state)


def test_get_state_overwrites_a_given_state(inst):
    """fmi2GetFMUstate with *state != NULL updates that state (FMI 2.0, 2.1.8)."""
    early = inst.get_state()
    t_early = inst.time
    inst.run(0, WARMUP)
    t = inst.time
    same = inst.get_state(early)
    first = inst.run(WARMUP, CONTINUATION)
    inst.set_state(same, t)
    assert inst.run(WARMUP, CONTINUATION) == first
    assert t != t_early
    inst.free_state(same)


def test_state_restores_across_terminate_and_reset(inst, fmu):
    inst.run(0, WARMUP)
    t = inst.time
    state = inst.get_state()
    first = inst.run(WARMUP, CONTINUATION)
    inst.ok(fmu.lib.fmi2Terminate(inst.comp), "fmi2Terminate")
    inst.set_state(state, t)
    assert inst.run(WARMUP, CONTINUATION) == first
    inst.ok(fmu.lib.fmi2Reset(inst.comp), "fmi2Reset")
    inst.set_state(state, t)
    assert inst.run(WARMUP, CONTINUATION) == first
    inst.free_state(state)


def test_serialized_state_continues_bitwise_in_the_same_and_in_another_instance(inst, fmu):
    inst.run(0, WARMUP)
    t = inst.time
    state = inst.get_state()
    status, data = R.serialize(fmu.lib, inst.comp, state)
    assert status == OK and data
    first = inst.run(WARMUP, CONTINUATION)

    status, copy = R.deserialize(fmu.lib, inst.comp, data)
    assert status == OK and copy
    inst.set_state(copy, t)
    assert inst.run(WARMUP, CONTINUATION) == first
    status, again = R.serialize(fmu.lib, inst.comp, copy)
    assert status == OK and again == data, "serialize(deserialize(bytes)) must give the same bytes"
    inst.free_state(copy)

    other = Instance(fmu, "other")  # freshly instantiated, never initialized
    try:
        status, foreign = R.deserialize(fmu.lib, other.comp, data)
        assert status == OK and foreign
        other.set_state(foreign, t)
        assert other.run(WARMUP, CONTINUATION) == first
        other.free_state(foreign)
    finally:
        other.free()
    inst.free_state(state)


def _mutations(data: bytes):
    n = len(data)
    yield "empty", b""
    yield "one byte", data[:1]
    yield "header only", data[:48]
    yield "truncated by one byte", data[:-1]
    yield "truncated to half", data[: n // 2]
    yield "one byte extra", data + b"\0"
    yield "zeros", bytes(n)
    yield "0xff", b"\xff" * n
    yield "text", (b"not an FMU state " * (n // 17 + 1))[:n]
    for k in sorted({0, 5, n // 4, n // 2, 3 * n // 4, n - 9, n - 1}):
        yield f"bit 0 of byte {k} flipped", data[:k] + bytes([data[k] ^ 1]) + data[k + 1 :]


def test_garbage_and_truncated_bytes_are_refused_with_a_log_line(inst, fmu):
    inst.run(0, 5)
    t = inst.time
    state = inst.get_state()
    status, data = R.serialize(fmu.lib, inst.comp, state)
    assert status == OK
    expected = inst.run(5, 10)
    for what, bad in _mutations(data):
        mark = len(fmu.log)
        status, new = R.deserialize(fmu.lib, inst.comp, bad)
        assert status == ERROR, f"{fmu.identifier}: deserializing {what} returned {R.STATUS[status]}"
        assert new is None, f"{what}: a refused deserialization handed out a state"
        assert logged_error(fmu, mark), f"{what}: refused without a log line"
    inst.set_state(state, t)  # the instance is still usable, and the good state still restores
    assert inst.run(5, 10) == expected
    inst.free_state(state)


def test_serialize_refuses_a_small_buffer_and_null_arguments(inst, fmu):
    import ctypes as C

    state = inst.get_state()
    size = C.c_size_t()
    assert fmu.lib.fmi2SerializedFMUstateSize(inst.comp, state, C.byref(size)) == OK
    buf = C.create_string_buffer(size.value)
    for what, args in [
        ("buffer one byte short", (state, buf, size.value - 1)),
        ("NULL buffer", (state, None, size.value)),
        ("NULL state", (None, buf, size.value)),
    ]:
        mark = len(fmu.log)
        assert fmu.lib.fmi2SerializeFMUstate(inst.comp, *args) == ERROR, what
        assert logged_error(fmu, mark), f"{what}: refused without a log line"
    mark = len(fmu.log)
    assert fmu.lib.fmi2SerializedFMUstateSize(inst.comp, state, None) == ERROR
    assert fmu.lib.fmi2SetFMUstate(inst.comp, None) == ERROR
    assert logged_error(fmu, mark)
    inst.free_state(state)


def test_a_state_of_another_fmu_is_refused(fmu):
    """A master that mixes up its handles gets fmi2Error, not a copy of foreign memory."""
    others = [name for name in FMUS if name != fmu.identifier]
    if not others:
        pytest.skip("only one FMU built: no other FMU's state to try")
    other_fmu = R.FmuBinary(R.fmu_dir() / f"{others[0]}.fmu")
    mine, theirs = Instance(fmu, "mine").initialize(), Instance(other_fmu, "theirs").initialize()
    try:
        foreign = theirs.get_state()
        for name, call in [
            ("fmi2SetFMUstate", lambda: fmu.lib.fmi2SetFMUstate(mine.comp, foreign)),
            (
                "fmi2SerializedFMUstateSize",
                lambda: fmu.lib.fmi2SerializedFMUstateSize(mine.comp, foreign, R.C.byref(R.C.c_size_t())),
            ),
        ]:
            mark = len(fmu.log)
            assert call() == ERROR, f"{fmu.identifier} accepted a state of {others[0]} in {name}"
            assert logged_error(fmu, mark)
        status, data = R.serialize(other_fmu.lib, theirs.comp, foreign)
        assert status == OK
        mark = len(fmu.log)
        assert R.deserialize(fmu.lib, mine.comp, data)[0] == ERROR, f"{fmu.identifier} deserialized {others[0]}'s bytes"
        assert logged_error(fmu, mark)
        mine.run(0, 3)  # still usable
        theirs.free_state(foreign)
    finally:
        mine.free()
        theirs.free()
        other_fmu.close()
