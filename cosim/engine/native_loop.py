"""The master's compiled inner loop (cosim_loop.c), handed the FMUs exactly as they were loaded, and
the text of signals.csv (csv_text.c, ``csv_rows``).

The Python master (cosim/engine/master.py) builds, per run, a flat op table (cosim/model/schedule.py), value
buffers and get/set groups (cosim/engine/transfers.py) and samplers with their chunk buffers
(cosim/engine/observers.py), all allocated once. This module passes the *addresses* of those very
objects, plus the raw ``fmi2DoStep`` / ``fmi2Get*`` / ``fmi2Set*`` function pointers of each
instance and its component handle, to ``cosim_run_periods``, which walks the same table in C.
Because it is the same calls on the same memory in the same order, the results are
bit-identical to the Python loop (tests/engine/test_native.py checks it).

An FMI 3.0 instance (cosim/fmi/fmi3.py's Instance3) gives the Python loop FMI 2.0-shaped callables
that translate each call into fmi3 calls on whole array variables; here the loop gets those fmi3
functions themselves with the translation's own element buffers and element positions
(``Instance3.native_call``), so both loops hand the FMU the same elements. The elements of a set
not named by it hold what was last set: loaded from the translation before each call of the C
loop and kept by it after.

What stays in Python: loading, initialization, handing samples to the observers, error messages
(the C loop returns the failing op, instance, tick and status, and the master raises its usual
FmuError with the FMU's log lines), and Ctrl-C: the C loop returns to Python at least every
``max_wall`` seconds (the master's CHUNK_WALL), so a KeyboardInterrupt is raised between chunks.

The master uses this loop (``Master(engine=...)``) when build/lib/libcosimloop.so exists; see
``unusable_reason``. Extrapolation and the coupling defects work on the arrays of the run's
cosim.engine.coupling.History, which the Python loop would work on: the tables of cosim/model/extrapolation.py
say what to compute, and both loops compute it with the same operations in the same order.
"""

from __future__ import annotations

import contextlib
import ctypes
from ctypes import POINTER, Structure, c_char_p, c_double, c_int32, c_int64, c_void_p

import numpy as np

from ..fmi.description import FMI3_TYPE_OF, OBJECT_TYPES
from ..locations import NATIVE_LIBRARY as LIBRARY
from ..model.schedule import GET, SET, STEP  # the opcodes cosim_loop.h repeats (COSIM_GET ...)
from .python_loop import step_failed
from .run_state import RunState

# cosim_loop.h's kinds: the master's types as it holds them (KINDS), FMI 3.0's types as an FMU
# takes them (ELEMENT_KINDS: a Boolean is a one-byte bool there, an Enumeration an Int64)
KINDS = {
    "Real": 0,
    "Integer": 1,
    "Boolean": 2,
    "Float32": 3,
    "Int8": 4,
    "UInt8": 5,
    "Int16": 6,
    "UInt16": 7,
    "UInt32": 8,
    "Int64": 9,
    "UInt64": 10,
    "Enumeration": 9,
}
BOOL8, CALLBACK = 11, 12  # COSIM_BOOL8, COSIM_CALLBACK
ELEMENT_KINDS = {
    "Float64": KINDS["Real"],
    "Int32": KINDS["Integer"],
    "Boolean": BOOL8,
    **{t: KINDS[t] for t in ("Float32", "Int8", "UInt8", "Int16", "UInt16", "UInt32", "Int64", "UInt64")},
}
SAMPLE = 4  # COSIM_SAMPLE: a failure while sampling
PYTHON_CALL = ctypes.CFUNCTYPE(ctypes.c_int, c_int64)  # cosim_callback_fn
FMI2, FMI3 = 0, 1  # COSIM_FMI2, COSIM_FMI3: the calling conventions


class CosimTransfer(Structure):
    _fields_ = [
        ("fn", c_void_p),
        ("component", c_void_p),
        ("vr", c_void_p),
        ("n", c_int64),
        ("kind", c_int32),
        ("instance", c_int32),
        ("values", c_void_p),
        ("source", c_void_p),
        ("index", c_void_p),
        ("offset", c_int64),
        ("convention", c_int32),
        ("element_kind", c_int32),
        ("n_vr", c_int64),
        ("n_elements", c_int64),
        ("elements", c_void_p),
        ("pick", c_void_p),
    ]


class CosimHistory(Structure):
    _fields_ = [
        ("order", c_int32),
        ("defects", c_int32),
        ("depth", c_int64),
        ("n_real", c_int64),
        ("history", c_void_p),
        ("last_publication", c_void_p),
        ("publish_delay", c_void_p),
        ("levels", c_int64),
        ("slots", c_int64),
        ("op_slot", c_void_p),
        ("weights", c_void_p),
        ("defect_weights", c_void_p),
        ("defect_slots", c_void_p),
        ("defect_max", c_void_p),
        ("defect_sum_sq", c_void_p),
        ("defect_count", c_void_p),
        ("n_bonds", c_int64),
        ("trace_every", c_int64),
        ("bond_index", c_void_p),
        ("bond_step", c_void_p),
        ("bond_state", c_void_p),
        ("trace", c_void_p),
        ("trace_len", c_int64),
    ]


class CosimSampler(Structure):
    _fields_ = [
        ("interval_ticks", c_int64),
        ("next_tick", c_int64),
        ("last_tick", c_int64),
        ("groups", c_void_p),
        ("n_groups", c_int64),
        ("rows", c_void_p),
        ("capacity", c_int64),
        ("row_bytes", c_int64),
        ("filled", c_int64),
    ]


class CosimLoop(Structure):
    _fields_ = [
        ("dt", c_double),
        ("stop_ticks", c_int64),
        ("period", c_int64),
        ("n_offsets", c_int64),
        ("offsets", c_void_p),
        ("op_start", c_void_p),
        ("ops", c_void_p),
        ("n_instances", c_int64),
        ("components", c_void_p),
        ("do_step", c_void_p),
        ("convention", c_void_p),
        ("step_ticks", c_void_p),
        ("gets", c_void_p),
        ("sets", c_void_p),
        ("get_start", c_void_p),
        ("set_start", c_void_p),
        ("samplers", c_void_p),
        ("n_samplers", c_int64),
        ("history", c_void_p),
        ("start_time", c_double),
    ]


class CosimState(Structure):
    _fields_ = [
        ("tick", c_int64),
        ("status", c_int32),
        ("op", c_int32),
        ("instance", c_int32),
        ("group", c_int32),
        ("sampler", c_int32),
        ("ended", c_int32),
        ("end_time", c_double),
    ]


# The structs cosim_loop.h shares with this module, checked field by field against the library's
# cosim_struct_layout table when it is loaded (a field added to a struct is checked with no more than its
# line in _fields_ here and its row in cosim_loop.c's table).
MIRRORS = (CosimTransfer, CosimHistory, CosimSampler, CosimLoop, CosimState)


class CosimFieldLayout(Structure):
    _fields_ = [("structure", c_char_p), ("field", c_char_p), ("offset", c_int64), ("size", c_int64)]


Layout = dict[str, dict[str | None, tuple[int, int]]]  # struct -> field (None: the struct) -> (offset, size)


def library_layout(lib, table: str = "cosim_struct_layout") -> Layout:
    """The layout the library was compiled with (the table its function ``table`` gives)."""
    count = c_int64()
    function = getattr(lib, table)
    function.argtypes = [POINTER(c_int64)]
    function.restype = POINTER(CosimFieldLayout)
    rows = function(ctypes.byref(count))
    layout: Layout = {}
    for row in rows[: count.value]:
        field = row.field.decode() if row.field is not None else None
        layout.setdefault(row.structure.decode(), {})[field] = (row.offset, row.size)
    return layout


def mirror_layout(mirror: type[Structure]) -> dict[str | None, tuple[int, int]]:
    """The layout of a ctypes mirror, as ctypes lays out its _fields_."""
    fields = {name: (getattr(mirror, name).offset, getattr(mirror, name).size) for name, *_ in mirror._fields_}
    return {None: (0, ctypes.sizeof(mirror)), **fields}


def layout_mismatches(layout: Layout, mirrors=MIRRORS) -> list[str]:
    """Every struct and field where the mirrors and the library's layout differ, one line each."""

    def where(entry):
        return "none" if entry is None else f"offset {entry[0]}, {entry[1]} bytes"

    found = []
    for mirror in mirrors:
        name = mirror.__name__
        theirs, ours = layout.get(name, {}), mirror_layout(mirror)
        for field in [*ours, *(f for f in theirs if f not in ours)]:
            compiled, mirrored = theirs.get(field), ours.get(field)
            if compiled != mirrored:
                label = f"sizeof({name})" if field is None else f"{name}.{field}"
                found.append(f"{label}: {where(compiled)} in the library, {where(mirrored)} in native_loop.py")
    return found


def check_layout(lib, mirrors=MIRRORS) -> None:
    """Refuse a library whose structs are not laid out as this module's mirrors of them."""
    if not hasattr(lib, "cosim_struct_layout"):  # built before the layout table was part of it
        raise RuntimeError(f"{LIBRARY} has no cosim_struct_layout: rebuild it (make build)")
    found = layout_mismatches(library_layout(lib), mirrors)
    if found:
        raise RuntimeError(
            f"{LIBRARY} was compiled with other structs than cosim/engine/native_loop.py mirrors "
            f"({'; '.join(found)}): rebuild it (make build); if it is up to date, make the _fields_ "
            "in native_loop.py match cosim_loop.h"
        )


_lib_cache: dict = {}


def library():
    """The compiled loop, or None when it is not built (the master then runs its Python loop).
    Only a loaded library is kept: one built later in the same process is found then."""
    key = str(LIBRARY)
    if key not in _lib_cache:
        if not LIBRARY.is_file():
            return None
        lib = ctypes.CDLL(key)  # CDLL releases the GIL during the call; FMU log callbacks re-take it
        lib.cosim_run_periods.argtypes = [POINTER(CosimLoop), c_int64, c_int64, c_double, POINTER(CosimState)]
        lib.cosim_run_periods.restype = c_int64
        if not hasattr(lib, "cosim_csv_rows"):  # built before csv_text.c was part of it
            raise RuntimeError(f"{LIBRARY} has no cosim_csv_rows: rebuild it (make build)")
        lib.cosim_csv_rows.argtypes = [c_void_p, c_int64, c_int64, c_void_p, c_int64]
        lib.cosim_csv_rows.restype = c_int64
        check_layout(lib)  # once per process: a run's speed does not see it
        _lib_cache[key] = lib
    return _lib_cache[key]


CSV_VALUE_BYTES = 25  # csv_text.c's longest value, "-1.2345678901234567e-308", and its separator


def csv_rows(block: np.ndarray) -> memoryview | None:
    """The rows of a float64 block (rows, columns) as CSV lines, every value as "%.17g" (csv_text.c,
    the same bytes as Python's '%' formats), or None when the library is not built."""
    lib = library()
    if lib is None:
        return None
    block = np.ascontiguousarray(block, dtype=np.float64)
    rows, columns = block.shape
    out = np.empty(rows * columns * CSV_VALUE_BYTES, np.uint8)
    n = lib.cosim_csv_rows(block.ctypes.data, rows, columns, out.ctypes.data, out.size)
    if n < 0:
        raise RuntimeError(f"{LIBRARY}: cosim_csv_rows refused a buffer of {out.size} bytes")
    return memoryview(out)[:n]


def unusable_reason(system) -> str | None:
    """Why the compiled loop cannot run this system, or None when it can."""
    if library() is None:
        return f"the compiled loop {LIBRARY} is not built (make fmus)"
    versions = {str(inst.fmu.md.fmiVersion) for inst in system.instances.values()}
    unknown = sorted(v for v in versions if v[:2] not in ("2.", "3."))
    if unknown:
        return f"FMI version {', '.join(unknown)}: the compiled loop calls FMI 2.0 and 3.0 functions only"
    return None


def address(obj) -> int:
    """Address of a ctypes function, array or pointer (what C sees)."""
    return ctypes.cast(obj, c_void_p).value


def _is_fmi3(li) -> bool:
    """Whether a loaded instance calls FMI 3.0 functions (cosim/fmi/fmi3.py's Instance3)."""
    return li.fmi_version.startswith("3")


def _do_step(li) -> int:
    """The address of the instance's own fmi2DoStep or fmi3DoStep."""
    return li.native_do_step() if _is_fmi3(li) else address(li.raw.fmi2DoStep)


def _at(array: np.ndarray, start: int) -> int | None:
    """The address of ``array[start]`` (None for an object array: Python moves those)."""
    return None if array.dtype == object else array.ctypes.data + start * array.itemsize


def _i64(values) -> np.ndarray:
    return np.ascontiguousarray(np.asarray(values, dtype=np.int64))


def _table(rows: list[CosimTransfer]) -> ctypes.Array:
    arr = (CosimTransfer * max(1, len(rows)))()
    for k, r in enumerate(rows):
        arr[k] = r
    return arr


class NativeLoop:
    """The C loop's view of one run's RunState; keeps every array it points to alive. Runs like
    cosim.engine.python_loop.PythonLoop: ``run_periods(c0, c1, max_wall)``, the tick reached the
    state's."""

    def __init__(self, state: RunState):
        sch, sys_, tr = state.schedule, state.system, state.transfers
        self.run_state, self.li, self.schedule, self.system = state, state.instances, sch, sys_
        self.samplers = state.sampling.samplers
        self._keep = []  # numpy arrays and ctypes objects the C structs point into
        self.gets, self.sets = tr.all_gets(), tr.all_sets()
        self._inputs3 = []  # (translation, plan) of every FMI 3.0 set: loaded and kept around each call
        hist = state.history
        first_input = hist.first_input if hist is not None else np.zeros(len(self.li), dtype=np.int64)
        self._python_error: BaseException | None = None
        self._gets = _table(
            [
                self._transfer(
                    "Get",
                    g,
                    _at(tr.values[g.type], g.values.start),
                    offset=g.values.start,
                    python=self._python_get(g),
                )
                for g in self.gets
            ]
        )
        self._sets = _table(
            [
                self._transfer(
                    "Set",
                    g,
                    _at(g.inputs, 0),
                    _at(tr.values[g.type], 0),
                    self._hold(_i64(g.gather)).ctypes.data,
                    int(first_input[g.instance]),
                    python=self._python_set(g),
                )
                for g in self.sets
            ]
        )
        self._samplers = (CosimSampler * max(1, len(self.samplers)))()
        for k, s in enumerate(self.samplers):
            self._samplers[k] = self._sampler(s)
        arrays = {
            "offsets": _i64(sch.offsets),
            "op_start": _i64(sch.op_start),
            "ops": np.ascontiguousarray(sch.ops, dtype=np.int32),
            "components": np.array([li.component for li in self.li], dtype=np.uint64),
            "do_step": np.array([_do_step(li) for li in self.li], dtype=np.uint64),
            "convention": np.array([FMI3 if _is_fmi3(li) else FMI2 for li in self.li], dtype=np.int32),
            "step_ticks": _i64(sch.step_ticks),
            "get_start": _i64(np.searchsorted([g.instance for g in self.gets], range(len(self.li) + 1))),
            "set_start": _i64(np.searchsorted([g.instance for g in self.sets], range(len(self.li) + 1))),
        }
        for a in arrays.values():
            self._hold(a)
        self.loop = CosimLoop(
            dt=sys_.base_tick,
            stop_ticks=sys_.stop_ticks,
            period=sch.period,
            n_offsets=len(sch.offsets),
            offsets=arrays["offsets"].ctypes.data,
            op_start=arrays["op_start"].ctypes.data,
            ops=arrays["ops"].ctypes.data,
            n_instances=len(self.li),
            components=arrays["components"].ctypes.data,
            do_step=arrays["do_step"].ctypes.data,
            convention=arrays["convention"].ctypes.data,
            step_ticks=arrays["step_ticks"].ctypes.data,
            gets=address(self._gets),
            sets=address(self._sets),
            get_start=arrays["get_start"].ctypes.data,
            set_start=arrays["set_start"].ctypes.data,
            samplers=address(self._samplers),
            n_samplers=len(self.samplers),
            history=ctypes.addressof(self._history(hist)) if hist is not None else None,
            start_time=sys_.start_time,
        )
        self.state = CosimState()
        self.fn = library().cosim_run_periods

    def _hold(self, a):
        self._keep.append(a)
        return a

    def _transfer(
        self,
        direction: str,
        g,
        values: int,
        source: int | None = None,
        index: int | None = None,
        offset: int = 0,
        python=None,
    ) -> CosimTransfer:
        """One get, set or sample group in C terms: the instance's raw FMI 2.0 function, or for an
        FMI 3.0 instance the fmi3 call on the whole variables (``Instance3.native_call``); a
        String's or Binary's group the Python function ``python(row)`` (see ``_callback``)."""
        li = self.li[g.instance]
        if g.type in OBJECT_TYPES:
            return CosimTransfer(self._callback(python), li.component, None, g.n, CALLBACK, g.instance, None)
        own = getattr(g, "source_type", "") or g.type  # a converting get reads the outputs' own type
        if _is_fmi3(li):
            call = self._hold(li.native_call(direction, own, g.vrs, g.n))
            if direction == "Set":
                self._inputs3.append((li.functions, call.plan))
            plan = call.plan
            fn, vr = call.function, ctypes.addressof(plan.vrs)
            elements = dict(
                convention=FMI3,
                element_kind=ELEMENT_KINDS[FMI3_TYPE_OF[own]],
                n_vr=plan.n_vrs,
                n_elements=plan.n_values,
                elements=ctypes.addressof(plan.buffer),
                pick=call.pick.ctypes.data,
            )
        elif own != g.type:  # FMI 2.0, converted: into the group's scratch, then cast
            fn, vr = address(g.fn), address(g.vrs)
            elements = dict(
                element_kind=KINDS[own],
                n_vr=g.n,
                n_elements=g.n,
                elements=g.scratch.ctypes.data,
                pick=self._hold(np.arange(g.n, dtype=np.int64)).ctypes.data,
            )
        else:
            fn, vr, elements = address(g.fn), address(g.vrs), {}
        return CosimTransfer(
            fn, li.component, vr, g.n, KINDS[g.type], g.instance, values, source, index, offset, **elements
        )

    def _callback(self, python) -> int:
        """The address of a C function calling ``python(row)`` -> FMI status (with the GIL, which the
        compiled loop's call released); an exception it raises is kept for ``run_periods`` to raise
        once the loop has returned, the loop stopped by the status 3 (fmi2Error) the call returns."""

        def call(row: int) -> int:
            try:
                return python(row)
            except BaseException as exc:  # noqa: BLE001 - raised again when the C loop has returned
                self._python_error = self._python_error or exc
                return 3

        return address(self._hold(PYTHON_CALL(call)))

    def _python_get(self, g):
        comp = self.li[g.instance].component
        return lambda row: g.fn(comp, g.vrs, g.n, g.target)

    def _python_set(self, g):
        comp, buffer = self.li[g.instance].component, self.run_state.transfers.values[g.type]

        def put(row: int) -> int:
            np.take(buffer, g.gather, out=g.inputs)
            return g.fn(comp, g.vrs, g.n, g.target)

        return put

    def _python_sample(self, sampler, k: int):
        g = sampler.groups[k]
        comp = self.li[g.instance].component

        def sample(row: int) -> int:
            status = g.fn(comp, g.vrs, g.n, g.target)
            if status <= 1:
                sampler.write(k, row)
            return status

        return sample

    def _history(self, hist) -> CosimHistory:
        """The C view of the run's History: its very arrays, written in place by the loop."""
        tb = hist.tables
        for a in (
            hist.older,
            hist.last_publication,
            hist.defect_max,
            hist.defect_sum_sq,
            hist.defect_count,
            hist.bond_index,
            hist.bond_step,
            hist.bond_state,
            hist.trace,
        ):
            assert a.flags.c_contiguous
        tables = {
            "publish_delay": _i64(tb.publish_delay),
            "op_slot": _i64(tb.op_slot),
            "weights": np.ascontiguousarray(tb.weights, dtype=np.float64),
            "defect_weights": np.ascontiguousarray(tb.defect_weights, dtype=np.float64),
            "defect_slots": np.ascontiguousarray(tb.defect_slots, dtype=np.int32),
        }
        for a in tables.values():
            self._hold(a)
        return self._hold(
            CosimHistory(
                order=tb.order,
                defects=int(tb.defects),
                depth=tb.depth,
                n_real=len(hist.values),
                history=hist.older.ctypes.data,
                last_publication=hist.last_publication.ctypes.data,
                publish_delay=tables["publish_delay"].ctypes.data,
                levels=tb.levels,
                slots=tb.weights.shape[1],
                op_slot=tables["op_slot"].ctypes.data,
                weights=tables["weights"].ctypes.data,
                defect_weights=tables["defect_weights"].ctypes.data,
                defect_slots=tables["defect_slots"].ctypes.data,
                defect_max=hist.defect_max.ctypes.data,
                defect_sum_sq=hist.defect_sum_sq.ctypes.data,
                defect_count=hist.defect_count.ctypes.data,
                n_bonds=len(hist.bonds),
                trace_every=hist.trace_every,
                bond_index=hist.bond_index.ctypes.data,
                bond_step=hist.bond_step.ctypes.data,
                bond_state=hist.bond_state.ctypes.data,
                trace=hist.trace.ctypes.data,
                trace_len=hist.trace.shape[1],
            )
        )

    def _sampler(self, s) -> CosimSampler:
        """A sampler in C terms: each value written at its field's byte offset in the chunk's typed
        rows (a Boolean's as a one-byte bool), a String's or Binary's group by Python."""
        groups = self._hold(
            _table(
                [
                    self._transfer(
                        "Get",
                        g,
                        _at(g.scratch, 0),
                        None,
                        self._hold(_i64([s.dtype.fields[s.columns[c]][1] for c in g.columns])).ctypes.data,
                        BOOL8 if g.type == "Boolean" else KINDS.get(g.type, CALLBACK),
                        python=self._python_sample(s, k),
                    )
                    for k, g in enumerate(s.groups)
                ]
            )
        )
        assert s.chunk.flags.c_contiguous
        return CosimSampler(
            interval_ticks=s.interval_ticks,
            next_tick=s.next_tick,
            last_tick=s.last_tick,
            groups=address(groups),
            n_groups=len(s.groups),
            rows=s.chunk.ctypes.data,
            capacity=len(s.chunk),
            row_bytes=s.chunk.dtype.itemsize,
            filled=s.filled,
        )

    def run_periods(self, c0: int, c1: int, max_wall: float) -> int:
        """PythonLoop.run_periods in C: one call of at most max_wall s of wall time."""
        st = self.state
        for s, cs in zip(self.samplers, self._samplers):
            cs.next_tick, cs.filled = s.next_tick, s.filled
        for translation, plan in self._inputs3:
            translation.load(plan)
        try:
            c = self.fn(ctypes.byref(self.loop), c0, c1, max_wall, ctypes.byref(st))
        finally:  # a Ctrl-C raised as the call returns must not lose the samples it took
            for s, cs in zip(self.samplers, self._samplers):
                s.next_tick, s.filled = int(cs.next_tick), int(cs.filled)
            self.run_state.tick = int(st.tick)
            # after a failed set, what was set last is not known; a failed (or ending) step comes after
            # every set it made
            if st.status <= 1 or st.op == STEP:
                for translation, plan in self._inputs3:
                    translation.keep(plan)
        if self._python_error is not None:  # a String's or Binary's transfer raised (see _callback)
            error, self._python_error = self._python_error, None
            raise error
        if st.status > 1:
            self._raise(int(st.status))
        return int(c)

    def _raise(self, status: int) -> None:
        """The FmuError the Python loop would have raised for the same failing call, or RunEnded
        for a step that was the FMU's end of the simulation (the same function decides)."""
        st = self.state
        i, t = int(st.instance), self.system.time_at(int(st.tick))
        if i < 0:
            raise RuntimeError(
                f"the compiled loop refused its tables (op {st.op}, status {status}): a bug in "
                "cosim/engine/native or cosim/engine/observers.py"
            )
        li = self.li[i]
        if st.op == STEP:
            k = int(st.tick)
            step_failed(self.run_state, i, k, self.run_state.step_op(k, i), status, st.end_time if st.ended else None)
        if st.op == SET:
            li.fail(self.sets[st.group].function_name, t, status)
        if st.op == GET:
            li.fail(self.gets[st.group].function_name, t, status)
        group = self.samplers[st.sampler].groups[st.group]
        li.fail(f"fmi2Get{group.type} (sampling)", t, status)


# ------------------------------------------------------------------------ rows saved on a crash
class CosimCrashRows(Structure):
    """crash_rows.h's CosimCrashRows (every field 8 bytes: no padding to mirror)."""

    _fields_ = [
        ("fd", c_int64),
        ("marker", c_char_p),
        ("header", c_void_p),
        ("header_bytes", c_int64),
        ("count_at", c_int64),
        ("rows_in_file", c_void_p),
        ("sampler", c_void_p),
        ("n_fields", c_int64),
        ("chunk_offset", c_void_p),
        ("file_offset", c_void_p),
        ("field_bytes", c_void_p),
        ("file_row_bytes", c_int64),
        ("start_time", c_double),
        ("row_time", c_double),
        ("scratch", c_void_p),
        ("scratch_rows", c_int64),
        ("state", c_void_p),
        ("dt", c_double),
    ]


CRASH_SCRATCH_ROWS = 256  # rows the handler builds before each pwrite
_crash_layout_checked: list = []  # once per process


def _streamed(state: RunState):
    """(sampler index, its sampler, the CrashRows of its first observer that streams to a file) or None."""
    for k, sampler in enumerate(state.sampling.samplers):
        for observer, _, _ in sampler.clients:
            target = getattr(observer, "crash_rows", lambda: None)()
            if target is not None:
                return k, sampler, target
    return None


@contextlib.contextmanager
def saving_rows_on_crash(state: RunState, loop: NativeLoop | None):
    """While the body runs, a fatal signal (an FMU's SIGSEGV in this process) first saves the rows
    of the run's streamed recording (crash_rows.h) and writes crash.json beside it; then the
    process dies of the signal as before. ``loop``: the compiled loop running the run, whose chunk
    and tick the handler reads; None (the Python loop): the rows the stream holds are synced and
    counted, the chunk the Python loop holds (at most CHUNK_WALL of wall time) is lost, the tick
    not known. Nothing is armed without the library, a streamed recording, or when another run of
    this process has armed it."""
    lib, found = library(), _streamed(state)
    if lib is None or found is None or not hasattr(lib, "cosim_crash_layout"):  # built before crash_rows.c
        yield
        return
    if not _crash_layout_checked:
        found_wrong = layout_mismatches(library_layout(lib, "cosim_crash_layout"), [CosimCrashRows])
        if found_wrong:
            raise RuntimeError(
                f"{LIBRARY} was compiled with another CosimCrashRows ({'; '.join(found_wrong)}): rebuild it"
            )
        _crash_layout_checked.append(True)
    k, sampler, target = found
    with_chunk = loop is not None and not target.text
    fields = [sampler.dtype.fields[c] for c in target.columns]
    keep = {
        "header": ctypes.create_string_buffer(target.header, len(target.header)),
        "chunk_offset": _i64([offset for _, offset in fields]),
        "file_offset": _i64([target.dtype.fields[c][1] for c in target.columns]),
        "field_bytes": _i64([dtype.itemsize for dtype, _ in fields]),
        "scratch": np.zeros(CRASH_SCRATCH_ROWS * target.dtype.itemsize, np.uint8),
        "marker": str(target.marker).encode(),
    }
    rows = CosimCrashRows(
        fd=target.fd,
        marker=keep["marker"],
        header=ctypes.addressof(keep["header"]),
        header_bytes=len(target.header),
        count_at=target.count_at,
        rows_in_file=target.rows_in_file.ctypes.data,
        sampler=ctypes.addressof(loop._samplers[k]) if with_chunk else None,
        n_fields=len(fields),
        chunk_offset=keep["chunk_offset"].ctypes.data,
        file_offset=keep["file_offset"].ctypes.data,
        field_bytes=keep["field_bytes"].ctypes.data,
        file_row_bytes=target.dtype.itemsize,
        start_time=sampler.start_time,
        row_time=sampler.row_time,
        scratch=keep["scratch"].ctypes.data,
        scratch_rows=CRASH_SCRATCH_ROWS,
        state=ctypes.addressof(loop.state) if loop is not None else None,
        dt=state.system.base_tick,
    )
    lib.cosim_crash_arm.argtypes = [POINTER(CosimCrashRows)]
    lib.cosim_crash_arm.restype = ctypes.c_int
    lib.cosim_crash_disarm.argtypes = []
    lib.cosim_crash_disarm.restype = None
    if lib.cosim_crash_arm(ctypes.byref(rows)) != 0:  # another run of this process has it
        yield
        return
    try:
        yield
    finally:
        lib.cosim_crash_disarm()
        del keep, rows  # the handler no longer sees them
