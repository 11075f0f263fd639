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
(``Instance3.native_call``), so both loops hand the FMU the same elements (a get whose elements
are its scalars, in order and of the values' type, takes them straight into the values). The
elements of a set not named by it hold what was last set: loaded from the translation before each
call of the C loop and kept by it after.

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
import time
import weakref
from ctypes import POINTER, Structure, c_char_p, c_double, c_int32, c_int64, c_void_p

import numpy as np

from ..fmi.description import FMI3_TYPE_OF, OBJECT_TYPES
from ..locations import NATIVE_LIBRARY as LIBRARY
from ..model.schedule import GET, SET, STEP, Tasks, independent_tasks  # the opcodes cosim_loop.h repeats
from .python_loop import PythonLoop, step_failed
from .run_state import Ending, RunEnded, RunState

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
    "Clock": 9,  # a count (cosim/fmi/fmi3_cs_clocks.py), moved by the instance's own callback
}
BOOL8, CALLBACK = 11, 12  # COSIM_BOOL8, COSIM_CALLBACK
ELEMENT_KINDS = {
    "Float64": KINDS["Real"],
    "Int32": KINDS["Integer"],
    "Boolean": BOOL8,
    **{t: KINDS[t] for t in ("Float32", "Int8", "UInt8", "Int16", "UInt16", "UInt32", "Int64", "UInt64")},
    "Clock": KINDS["Int64"],
}
SAMPLE, SET_FROM_FILE = 4, 5  # COSIM_SAMPLE, COSIM_SET_FROM_FILE: a failure while sampling, setting from a file
RUNNING_POOL = -1000000  # COSIM_RUNNING_POOL: CosimState.running_op while the pool runs an offset's tasks
RUNNING_GROUPS = -1000001  # COSIM_RUNNING_GROUPS: while groups of instances run on the pool
PYTHON_CALL = ctypes.CFUNCTYPE(ctypes.c_int, c_int64)  # cosim_callback_fn
FMI2, FMI3 = 0, 1  # COSIM_FMI2, COSIM_FMI3: the calling conventions
MAX_THREADS = 64  # COSIM_MAX_WORKERS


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
        ("n_convert", c_int64),
        ("convert_at", c_void_p),
        ("scale", c_void_p),
        ("shift", c_void_p),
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
        ("bond_start", c_void_p),
        ("bond_list", c_void_p),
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


class CosimInputTable(Structure):
    _fields_ = [
        ("set", CosimTransfer),
        ("n_rows", c_int64),
        ("ticks", c_void_p),
        ("table", c_void_p),
        ("interpolate", c_void_p),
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
        ("input_tables", c_void_p),
        ("input_start", c_void_p),
        ("parallel", c_void_p),
        ("groups", c_void_p),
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
        ("running_op", c_int64),  # the call in progress (cosim_loop.h), read by cosim/engine/isolated_run.py
        ("running_group", c_int64),
    ]


class CosimParallel(Structure):
    _fields_ = [
        ("pool", c_void_p),
        ("task_start", c_void_p),
        ("task_op_start", c_void_p),
        ("task_ops", c_void_p),
        ("task_worker", c_void_p),
        ("parallel_offset", c_void_p),
        ("task_state", c_void_p),
        ("failed_op", c_void_p),
    ]


class CosimGroupRun(Structure):
    _fields_ = [
        ("period", c_int64),
        ("resume_tick", c_int64),
        ("resume_op", c_int64),
        ("cursor", c_void_p),
        ("done", c_int32),
        ("failed", c_int32),
        ("failed_at", c_int64),
        ("failed_op", c_int64),
        ("state", CosimState),
        ("claimed", c_int32),
        ("thread", c_int64),
        ("pad", c_int64 * 8),
    ]


class CosimGroups(Structure):
    _fields_ = [
        ("pool", c_void_p),
        ("n_groups", c_int64),
        ("group_worker", c_void_p),
        ("op_start", c_void_p),
        ("ops", c_void_p),
        ("sample_start", c_void_p),
        ("samples", c_void_p),
        ("runs", c_void_p),
        ("ended", c_void_p),
        ("stop_tick", c_int64),
        ("keep_positions", c_int32),
    ]


# The structs cosim_loop.h shares with this module, checked field by field against the library's
# cosim_struct_layout table when it is loaded (a field added to a struct is checked with no more than its
# line in _fields_ here and its row in cosim_loop.c's table).
MIRRORS = (
    CosimTransfer,
    CosimHistory,
    CosimSampler,
    CosimInputTable,
    CosimLoop,
    CosimState,
    CosimParallel,
    CosimGroupRun,
    CosimGroups,
)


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
        lib.cosim_pool_create.argtypes = [c_int32]
        lib.cosim_pool_create.restype = c_void_p
        lib.cosim_pool_free.argtypes = [c_void_p]
        lib.cosim_pool_free.restype = None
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


def _pick(pick: np.ndarray, n_elements: int) -> int | None:
    """The address of a transfer's element positions, or None (C's NULL, a plain copy) when scalar
    j is element j of as many elements: the usual case, scalars and whole arrays in order."""
    identity = len(pick) == n_elements and np.array_equal(pick, np.arange(n_elements))
    return None if identity else pick.ctypes.data


def _i64(values) -> np.ndarray:
    return np.ascontiguousarray(np.asarray(values, dtype=np.int64))


def _table(rows: list[CosimTransfer]) -> ctypes.Array:
    arr = (CosimTransfer * max(1, len(rows)))()
    for k, r in enumerate(rows):
        arr[k] = r
    return arr


def assign_workers(tasks: Tasks, workers: int, on_caller: set[int]) -> tuple[np.ndarray, np.ndarray]:
    """Each task's worker and, per offset, whether its tasks go to the pool (1) or run serially (0).
    At each offset a task stepping an instance of ``on_caller`` (one whose calls are Python code)
    goes to worker 0, the calling thread, which holds Python's thread state; the others, largest
    first, each to the worker with the fewest ops so far (ties: the lowest), so that equal tasks
    spread evenly and keep their worker from one offset to the next. An offset all of whose tasks
    landed on one worker runs serially (a wake-up would buy nothing)."""
    n_offsets = len(tasks.task_start) - 1
    worker = np.zeros(max(1, len(tasks.task_instances)), dtype=np.int32)
    parallel = np.zeros(max(1, n_offsets), dtype=np.int32)
    size = np.diff(tasks.task_op_start)
    for j in range(n_offsets):
        here = range(int(tasks.task_start[j]), int(tasks.task_start[j + 1]))
        load = [0] * workers
        for k in here:
            if tasks.task_instances[k] & on_caller:
                load[0] += int(size[k])
        for k in sorted((k for k in here if not tasks.task_instances[k] & on_caller), key=lambda k: -size[k]):
            w = min(range(workers), key=load.__getitem__)
            worker[k], load[w] = w, load[w] + int(size[k])
        parallel[j] = len({int(worker[k]) for k in here}) > 1
    return worker, parallel


def instance_groups(n_instances: int, pairs) -> list[list[int]]:
    """The instances that share nothing, as groups: the connected components of the pairs (the
    connections, the power bonds), each group's instances in ascending order, groups by their first."""
    root = list(range(n_instances))

    def find(k: int) -> int:
        while root[k] != k:
            root[k] = root[root[k]]
            k = root[k]
        return k

    for a, b in pairs:
        ra, rb = find(a), find(b)
        root[max(ra, rb)] = min(ra, rb)
    groups: dict[int, list[int]] = {}
    for k in range(n_instances):
        groups.setdefault(find(k), []).append(k)
    return list(groups.values())


def group_workers(on_caller: list[bool]) -> np.ndarray:
    """The worker each group may run on: a group with an instance called through Python worker 0
    alone (the calling thread, which holds Python's thread state), the others any (-1)."""
    return np.array([0 if python else -1 for python in on_caller] or [0], dtype=np.int32)


class PoolOrSerial:
    """Whether the next call of the loop steps on the pool or serially: the faster of the two on
    this run, measured as it goes. The results are the same either way, so only the wall time
    decides; and it depends on what the pool's wake-up costs against the work of a tick (in
    groups, of a whole call), which on a machine whose cores other processes hold can grow from
    microseconds to a scheduler's time slice, and on whether a second core is there at all. So
    every PROBE_EVERY calls (the first two included) one runs on the pool and one serially, each
    measured per period and for PROBE_SHARE of a call's wall time only (the slower one costs little
    more than the measurement), and the calls between take the faster."""

    PROBE_EVERY = 32
    PROBE_SHARE = 0.1

    def __init__(self):
        self.per_period: dict[bool, float] = {}  # on the pool? -> s of wall time per period, last measured
        self.calls = 0
        self.pool_periods = self.periods = 0
        self.probing = False  # the last choice was a probe

    def on_pool(self) -> bool:
        k, self.calls = self.calls % self.PROBE_EVERY, self.calls + 1
        self.probing = k < 2
        if k < 2:
            return k == 0
        return self.per_period.get(True, 0.0) <= self.per_period.get(False, 0.0)

    def took(self, on_pool: bool, periods: int, wall: float) -> None:
        if periods > 0:
            self.per_period[on_pool] = wall / periods
            self.periods += periods
            self.pool_periods += periods * on_pool

    def summary(self) -> dict:
        return {"periods_on_pool": self.pool_periods, "periods": self.periods}


class NativeLoop:
    """The C loop's view of one run's RunState; keeps every array it points to alive. Runs like
    cosim.engine.python_loop.PythonLoop: ``run_periods(c0, c1, max_wall)``, the tick reached the
    state's. With ``threads`` > 1 the instances that do not exchange values at a tick step at once
    on a pool of that many native threads (``_parallel``), with the serial loop's results."""

    def __init__(self, state: RunState, threads: int = 1):
        sch, sys_, tr = state.schedule, state.system, state.transfers
        self.run_state, self.li, self.schedule, self.system = state, state.instances, sch, sys_
        self.samplers = state.sampling.samplers
        self._keep = []  # numpy arrays and ctypes objects the C structs point into
        self.gets, self.sets = tr.all_gets(), tr.all_sets()
        self._inputs3 = []  # (translation, plan) of every FMI 3.0 set: loaded and kept around each call
        hist = state.history
        first_input = hist.first_input if hist is not None else np.zeros(len(self.li), dtype=np.int64)
        self._python_error: BaseException | None = None
        self._python = PythonLoop(state)  # the rest of a period after a discarded step taken again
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
                self._converting(
                    self._transfer(
                        "Set",
                        g,
                        _at(g.inputs, 0),
                        _at(tr.values[g.type], 0),
                        self._hold(_i64(g.gather)).ctypes.data,
                        int(first_input[g.instance]),
                        python=self._python_set(g),
                    ),
                    g,
                )
                for g in self.sets
            ]
        )
        self.file_sets = [g for groups in state.file_inputs for g in groups]
        self._input_tables = self._file_tables(self.file_sets)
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
            "input_start": _i64(np.searchsorted([g.instance for g in self.file_sets], range(len(self.li) + 1))),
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
            input_tables=address(self._input_tables) if self.file_sets else None,
            input_start=arrays["input_start"].ctypes.data,
        )
        self.state = CosimState()
        self.fn = library().cosim_run_periods
        self.parallel, self.tasks, self.mode = None, None, PoolOrSerial()
        self.groups = None  # CosimGroups, when the instances form groups that share nothing
        self.n_groups = self.group_calls = 0  # the groups (none: 0) and the calls of the loop on them
        if threads > 1:
            self._parallel(threads)

    def _parallel(self, threads: int) -> None:
        """Parallel stepping on ``threads`` workers: each offset's independent tasks
        (cosim/model/schedule.py's independent_tasks) given to the workers (``assign_workers``), and
        the pool started, freed with this loop (``close``). Nothing when no offset has two tasks."""
        if not 1 <= threads <= MAX_THREADS:
            raise ValueError(f"threads = {threads!r}: the compiled loop runs 1 .. {MAX_THREADS} threads")
        sch = self.schedule
        index = {n: k for k, n in enumerate(sch.names)}
        pairs = {(index[c.src], index[c.dst]) for c in self.system.connections}
        on_caller = {k for k, li in enumerate(self.li) if li.steps_in_python}
        on_caller |= {g.instance for g in (*self.gets, *self.sets) if g.type in OBJECT_TYPES}
        on_caller |= {g.instance for s in self.samplers for g in s.groups if g.type in OBJECT_TYPES}
        hist = self.run_state.history
        if hist is not None and len(hist.bonds):
            pairs |= {(int(a), int(b)) for a, b in np.asarray(hist.bond_index).reshape(-1, 6)[:, :2]}
        groups = instance_groups(len(self.li), pairs)
        group_worker = group_workers([bool(on_caller.intersection(m)) for m in groups])
        if len(groups) > 1 and (group_worker < 0).any():
            self._groups(groups, group_worker, self._start_pool(threads))
            return
        tasks = independent_tasks(sch, pairs)
        worker, parallel_offset = assign_workers(tasks, threads, on_caller)
        if not parallel_offset.any():
            return
        pool = self._start_pool(threads)
        n = max(1, len(tasks.task_instances))
        self.task_state = self._hold((CosimState * n)())
        self.failed_op = self._hold(np.full(n, -1, dtype=np.int64))
        held = [self._hold(a) for a in (tasks.task_start, tasks.task_op_start, _i64(tasks.task_ops), worker)]
        self.parallel_offset = self._hold(parallel_offset)
        self.tasks, self.task_worker = tasks, worker
        self.parallel = self._hold(
            CosimParallel(
                pool,
                *(a.ctypes.data for a in held),
                parallel_offset.ctypes.data,
                ctypes.addressof(self.task_state),
                self.failed_op.ctypes.data,
            )
        )

    def _start_pool(self, threads: int) -> int:
        """The pool of ``threads`` workers, freed with this loop (``close``)."""
        lib = library()
        pool = lib.cosim_pool_create(threads)
        if not pool:
            raise RuntimeError(f"the compiled loop could not start {threads - 1} threads")
        self._free_pool = weakref.finalize(self, lib.cosim_pool_free, pool)
        return pool

    def _groups(self, groups: list[list[int]], group_worker: np.ndarray, pool: int) -> None:
        """The groups of instances that share nothing (``instance_groups``) in C terms (cosim_loop.h's
        CosimGroups): each group's ops at each offset and its groups of each sampler, and its run
        state with its own copy of the samplers' cursors, each on cache lines of its own."""
        sch, n_off, n_samplers = self.schedule, len(self.schedule.offsets), len(self.samplers)
        member = np.zeros(len(self.li), dtype=np.int64)
        for g, m in enumerate(groups):
            member[m] = g
        ops, op_start = [], [0]
        for g in range(len(groups)):
            for j in range(n_off):
                here = range(int(sch.op_start[j]), int(sch.op_start[j + 1]))
                ops += [o for o in here if member[sch.ops[o, 1]] == g]
                op_start.append(len(ops))
        samples, sample_start = [], [0]
        for g in range(len(groups)):
            for sampler in self.samplers:
                samples += [k for k, r in enumerate(sampler.groups) if member[r.instance] == g]
                sample_start.append(len(samples))
        stride = 8 * (-(-2 * n_samplers // 8) + 1)  # int64s: a cache line at least between two groups
        self.cursors = self._hold(np.zeros((len(groups), stride), dtype=np.int64))
        self.runs = self._hold((CosimGroupRun * len(groups))())
        for g in range(len(groups)):
            self.runs[g].cursor = self.cursors[g].ctypes.data
        self.ended = self._hold(np.zeros(len(self.li), dtype=np.int32))
        held = [self._hold(_i64(a)) for a in (op_start, ops or [0], sample_start, samples or [0])]
        self.group_of, self.group_worker, self.n_groups = member, self._hold(group_worker), len(groups)
        self.groups = self._hold(
            CosimGroups(
                pool,
                len(groups),
                group_worker.ctypes.data,
                *(a.ctypes.data for a in held),
                ctypes.addressof(self.runs),
                self.ended.ctypes.data,
                self.system.stop_ticks,
                0,
            )
        )

    def close(self) -> None:
        """Stop the pool's threads (the loop runs serially from then on)."""
        if self.parallel is not None or self.groups is not None:
            self.loop.parallel, self.parallel, self.loop.groups, self.groups = None, None, None, None
            self._free_pool()

    def threads_summary(self) -> dict | None:
        """How the run used its threads (the periods stepped on the pool), or None without a pool."""
        if self.n_groups:  # a wake-up (or two) per call of the loop on the groups
            return {"groups": self.n_groups, **self.mode.summary(), "calls": self.group_calls}
        return self.mode.summary() if self.tasks is not None else None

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
            pick, kind = _pick(call.pick, plan.n_values), ELEMENT_KINDS[FMI3_TYPE_OF[own]]
            # a get whose elements are its scalars, in order and of the values' kind, takes them
            # straight into the values (no elements); a set's stay in the plan's buffer (see above)
            direct = direction == "Get" and pick is None and kind == KINDS[g.type]
            elements = dict(
                convention=FMI3,
                element_kind=kind,
                n_vr=plan.n_vrs,
                n_elements=plan.n_values,
                elements=None if direct else ctypes.addressof(plan.buffer),
                pick=pick,
            )
        elif own != g.type:  # FMI 2.0, converted: into the group's scratch, then cast
            fn, vr = address(g.fn), address(g.vrs)
            elements = dict(
                element_kind=KINDS[own],
                n_vr=g.n,
                n_elements=g.n,
                elements=g.scratch.ctypes.data,
                pick=None,  # scalar j is element j
            )
        else:
            fn, vr, elements = address(g.fn), address(g.vrs), {}
        return CosimTransfer(
            fn, li.component, vr, g.n, KINDS[g.type], g.instance, values, source, index, offset, **elements
        )

    def _converting(self, transfer: CosimTransfer, g) -> CosimTransfer:
        """A set's transfer with the unit conversions of its group (cosim/engine/transfers.py), if any."""
        if g.convert_at is not None:
            transfer.n_convert = len(g.convert_at)
            transfer.convert_at = self._hold(_i64(g.convert_at)).ctypes.data
            transfer.scale, transfer.shift = g.scale.ctypes.data, g.shift.ctypes.data
        return transfer

    def _file_tables(self, groups) -> ctypes.Array:
        """The inputs from files (cosim/engine/file_inputs.py) in C terms: their very arrays."""
        tables = (CosimInputTable * max(1, len(groups)))()
        for k, g in enumerate(groups):
            for a in (g.ticks, g.table, g.interpolate, g.inputs):
                assert a.flags.c_contiguous
            tables[k] = CosimInputTable(
                set=self._transfer("Set", g, _at(g.inputs, 0)),
                n_rows=len(g.ticks),
                ticks=g.ticks.ctypes.data,
                table=g.table.ctypes.data,
                interpolate=g.interpolate.ctypes.data,
            )
        return tables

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
            "bond_start": _i64(np.cumsum([0] + [len(b) for b in hist.bonds_of])),
            "bond_list": _i64([n for b in hist.bonds_of for n in b] or [0]),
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
                bond_start=tables["bond_start"].ctypes.data,
                bond_list=tables["bond_list"].ctypes.data,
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
        """PythonLoop.run_periods in C: one call of at most max_wall s of wall time, on the pool (its
        groups, or its per-tick tasks) or serially, whichever PoolOrSerial finds faster. In groups,
        a discarded step taken again in shorter ones lets its group go on from the op after it, in
        C, up to where the other groups are (they share nothing with it)."""
        pooled = (self.parallel is not None or self.groups is not None) and self.mode.on_pool()
        self.loop.parallel = ctypes.addressof(self.parallel) if pooled and self.parallel is not None else None
        self.loop.groups = ctypes.addressof(self.groups) if pooled and self.groups is not None else None
        if self.loop.groups:
            self.groups.keep_positions = 0
        if self.mode.probing and max_wall > 0.0:
            max_wall *= self.mode.PROBE_SHARE
        t0 = time.perf_counter()
        c = self._call(c0, c1, max_wall)
        while self.state.status > 1:
            c = self._raise(int(self.state.status))
            if not self.loop.groups or not self.groups.keep_positions:
                break
            c = self._call(c, c1, 0.0)  # the group that took its step again, on to the others
        if self.parallel is not None or self.groups is not None:
            self.mode.took(pooled, int(c) - c0, time.perf_counter() - t0)
            self.group_calls += bool(self.loop.groups)
        return int(c)

    def _call(self, c0: int, c1: int, max_wall: float) -> int:
        """One call of the compiled loop, the samplers' cursors handed over and back."""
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
            st.running_op = -1  # no call of the loop's in progress until the next call of it
            # after a failed set, what was set last is not known; a failed (or ending) step comes after
            # every set it made
            if st.status <= 1 or st.op == STEP:
                for translation, plan in self._inputs3:
                    translation.keep(plan)
        if self._python_error is not None:  # a String's or Binary's transfer raised (see _callback)
            error, self._python_error = self._python_error, None
            raise error
        return int(c)

    def _raise(self, status: int) -> int:
        """The FmuError the Python loop would have raised for the same failing call, or RunEnded
        for a step that was the FMU's end of the simulation (the same function decides); a RunEnded
        at a tick run on the pool carries what the other tasks did there (``_ran_beside``). A
        discarded step taken again in shorter ones (step_failed returns) is no failure: the rest of
        its period then runs in the Python loop, the same ops in the same order but those the pool
        ran beside the step, and the period to go on from is returned; in groups, its group goes on
        in C (``_resume``)."""
        try:
            return self._raise_for(self.state, status)
        except RunEnded as end:
            end.ran = self._ran_beside(end.tick, end.op)
            end.in_groups = bool(self.loop.groups)
            raise

    def _resume(self, i: int, k: int, o: int) -> None:
        """Instance i's group goes on at tick k from op o (its samples at k taken), the other groups
        where they are, at the next call (keep_positions)."""
        run = self.runs[int(self.group_of[i])]
        run.failed, run.period, run.resume_tick, run.resume_op = 0, k // self.schedule.period, k, o
        self.groups.keep_positions = 1

    def run_after_end(self, end: RunEnded):
        """PythonLoop.run_after_end; an end met in the groups is run there instead, in C: the
        ending group from the op after the step, the others from where they are (at most on from
        the periods they ran past it), each up to the end tick and its samples up to it taken, the
        steps and sets of the instances that ended skipped; an end on the way moves the end tick."""
        if not getattr(end, "in_groups", False):
            return self._python.run_after_end(end)
        first, end_tick = end, self._python._last_tick_at(end.time, end.tick)
        n_periods = -(-self.system.stop_ticks // self.schedule.period)
        self._ended(end)
        while True:
            self.groups.stop_tick = end_tick
            self._call(min((int(r.period) for r in self.runs if not (r.done or r.failed)), default=0), n_periods, 0.0)
            if self.state.status <= 1:
                break
            try:  # an FmuError stops the run as it stops the Python loop; a step taken again goes on
                self._raise_for(self.state, int(self.state.status))
            except RunEnded as other:
                first = other if other.time < first.time else first
                end_tick = min(end_tick, self._python._last_tick_at(other.time, other.tick))
                self._ended(other)
        self.run_state.tick = end_tick
        return Ending(self.li[first.instance].name, first.time)

    def _ended(self, end: RunEnded) -> None:
        """The instance that ended takes no more steps and sets; its group goes on after the step."""
        self.ended[end.instance] = 1
        self._resume(end.instance, end.tick, end.op + 1)

    def _ran_beside(self, tick: int, op: int) -> dict:
        """The ops of ``tick`` that the pool ran beside the failing step ``op``, each mapped to what
        it did as a call: nothing, or raise its own failure (an FmuError, RunEnded for another FMU
        ending there, or its own discarded step taken again). The ops after a task's failure did
        not run and are not named."""
        if not self.loop.parallel:  # the tick ran serially
            return {}
        sch, tasks = self.schedule, self.tasks
        j = int(np.searchsorted(sch.offsets, tick % sch.period))
        if not self.parallel_offset[j]:
            return {}
        ran: dict = {}
        for k in range(int(tasks.task_start[j]), int(tasks.task_start[j + 1])):
            failed = int(self.failed_op[k])
            for o in tasks.task_ops[tasks.task_op_start[k] : tasks.task_op_start[k + 1]]:
                if 0 <= failed < o:
                    break
                ran[int(o)] = self._failure(k) if o == failed else _nothing
        ran.pop(op, None)
        return ran

    def _failure(self, k: int):
        state = self.task_state[k]
        return lambda: self._raise_for(state, int(state.status), beside=True)

    def _raise_for(self, st: CosimState, status: int, beside: bool = False) -> int | None:
        """The error of the failure ``st`` describes (see ``_raise``). ``beside``: a step the pool
        ran beside another's failure, its outcome asked for as the rest of the tick runs; taken
        again, it returns None (that rest is already running)."""
        i, t = int(st.instance), self.system.time_at(int(st.tick))
        if i < 0:
            raise RuntimeError(
                f"the compiled loop refused its tables (op {st.op}, status {status}): a bug in "
                "cosim/engine/native or cosim/engine/observers.py"
            )
        li = self.li[i]
        if st.op == STEP:
            k = int(st.tick)
            o = self.run_state.step_op(k, i)
            step_failed(self.run_state, i, k, o, status, st.end_time if st.ended else None)
            if self.loop.groups:  # its group goes on from the next op (run_periods)
                self._resume(i, k, o + 1)
                return k // self.schedule.period
            if beside:
                return None
            return self._python.finish_period(k, o + 1, self._ran_beside(k, o))
        if st.op == SET:
            li.fail(self.sets[st.group].function_name, t, status)
        if st.op == GET:
            li.fail(self.gets[st.group].function_name, t, status)
        if st.op == SET_FROM_FILE:
            li.fail(self.file_sets[st.group].function_name, t, status)
        group = self.samplers[st.sampler].groups[st.group]
        li.fail(f"fmi2Get{group.type} (sampling)", t, status)


def _nothing() -> None:
    """What an op that ran without failing does when its outcome is asked for again."""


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
        ("loop", c_void_p),
        ("sampler_index", c_int64),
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
        loop=ctypes.addressof(loop.loop) if with_chunk else None,
        sampler_index=k,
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
