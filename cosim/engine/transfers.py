"""The master's value buffers and its per-instance, per-type get/set calls, as named data.

Every connected output of an instance lives in one master-side numpy buffer per value type
(``Transfers.values[type]``, the sources sorted by instance index, then variable name), the type
of the inputs it drives (cosim/fmi/description.py's VALUE_TYPES). A GET of instance k is one
Get<type> per type straight into its slice of that buffer; an output that drives an input of a
wider type (Float32 -> Float64, Int8 -> Int32: cosim/model/system.py allows only conversions
without loss) is read into a scratch array of its own type and converted into the buffer, by
numpy's cast here and C's in the compiled loop, which for these conversions are exact. A SET is,
per type, a gather from the buffer into a pre-allocated array and one Set<type>; an input whose
connection converts its units (cosim/model/units.py: Real and Float32 only) is given
factor * value + offset after the gather (and after any extrapolation), in float64, by numpy here
and by C in the compiled loop with the same two roundings; a group with no such input does
nothing more. String and Binary values are Python bytes in numpy object arrays, moved by Python
in either engine.
Everything is allocated once per run; the Python loop, the compiled loop (cosim/engine/native) and
the plan of the bare C master (analysis/benchmarks/plan.py) all read these very groups.
"""

from __future__ import annotations

import ctypes
from ctypes import POINTER, c_uint
from dataclasses import dataclass

import numpy as np

from ..fmi.base import C_TYPES, NP_TYPES, TRANSFERABLE, Instance
from ..fmi.description import OBJECT_TYPES

# the buffers every run has, connected or not (the coupling's History reads "Real")
ALWAYS = ("Real", "Integer", "Boolean")


def buffer_dtype(t: str):
    return object if t in OBJECT_TYPES else NP_TYPES[t]


def pointer_to(array: np.ndarray, start: int, t: str):
    """What a raw function of type ``t`` writes to or reads from, at ``array[start:]``: a ctypes
    pointer, or for String and Binary the numpy view itself."""
    if t in OBJECT_TYPES:
        return array[start:]
    return ctypes.cast(array.ctypes.data + start * array.itemsize, POINTER(C_TYPES[t]))


@dataclass(frozen=True, eq=False)
class GetGroup:
    """One Get<type> of one instance's connected outputs into the master's value buffer."""

    instance: int  # index in the op table
    type: str  # the buffer's type: "Real", "Integer", "Boolean", "Float32", ...
    vrs: ctypes.Array  # value references (c_uint)
    n: int
    values: slice  # where the values go in Transfers.values[type]
    target: object  # what the raw function writes: a ctypes pointer (C writes there), or an object array
    fn: object  # the instance's raw Get<source_type>
    source_type: str = ""  # the outputs' own type, when it is not ``type`` (converted)
    scratch: np.ndarray | None = None  # converted: the outputs as read, before the cast into the buffer
    into: np.ndarray | None = None  # converted: the buffer's slice (a view) the cast fills

    @property
    def function_name(self) -> str:
        return f"fmi2Get{self.source_type or self.type}"


@dataclass(frozen=True, eq=False)
class SetGroup:
    """One Set<type> of one instance's connected inputs, gathered from the value buffer."""

    instance: int
    type: str
    vrs: ctypes.Array
    n: int
    gather: np.ndarray  # intp: position of each input's source in Transfers.values[type]
    sources: np.ndarray  # intp: the source instance of each input (linear extrapolation)
    inputs: np.ndarray  # the gathered values, handed to Set<type>
    target: object  # ctypes pointer to ``inputs`` (String, Binary: ``inputs`` itself)
    fn: object  # the instance's raw Set<type>
    # the inputs whose units convert (None: none): positions in ``inputs``, y = scale * x + shift,
    # and scratch arrays for x (the inputs' type) and y (float64)
    convert_at: np.ndarray | None = None
    scale: np.ndarray | None = None
    shift: np.ndarray | None = None
    unconverted: np.ndarray | None = None
    converted: np.ndarray | None = None

    @property
    def function_name(self) -> str:
        return f"fmi2Set{self.type}"

    def convert_units(self) -> None:
        """The converted inputs, in place: x * scale in float64, then + shift, then into ``inputs``
        (a Float32 input rounded once, there), as the compiled loop computes them."""
        if self.convert_at is None:
            return
        np.take(self.inputs, self.convert_at, out=self.unconverted)
        np.multiply(self.unconverted, self.scale, out=self.converted)
        np.add(self.converted, self.shift, out=self.converted)
        self.inputs[self.convert_at] = self.converted


def value_array(vrs: list[int]) -> ctypes.Array:
    return (c_uint * len(vrs))(*vrs)


class Transfers:
    """Value buffers of every connected output and the get/set groups of each instance."""

    def __init__(self, system, instances: dict[str, Instance], names: list[str]):
        index = {n: k for k, n in enumerate(names)}
        self.values: dict[str, np.ndarray] = {}
        self.gets: list[list[GetGroup]] = [[] for _ in names]
        self.sets: list[list[SetGroup]] = [[] for _ in names]
        used = {c.type for c in system.connections}
        for t in [t for t in TRANSFERABLE if t in ALWAYS or t in used]:
            conns = [c for c in system.connections if c.type == t]
            kind = {(c.src, c.src_var): c.source_type for c in conns}
            # by instance, those of the buffer's own type first, then the converted ones by type
            sources = sorted(kind, key=lambda sv: (index[sv[0]], kind[sv] != t, kind[sv], sv[1]))
            position = {sv: k for k, sv in enumerate(sources)}
            self.values[t] = np.zeros(len(sources), dtype=buffer_dtype(t))
            if t in OBJECT_TYPES:
                self.values[t][:] = b""
            for name in names:
                li, k = instances[name], index[name]
                mine = [sv for sv in sources if sv[0] == name]
                for source_type in dict.fromkeys(kind[sv] for sv in mine):
                    variables = [v for s, v in mine if kind[(s, v)] == source_type]
                    self.gets[k].append(
                        self._get_group(k, li, t, source_type, variables, position[(name, variables[0])])
                    )
                ins = [c for c in conns if c.dst == name]
                if ins:
                    self.sets[k].append(self._set_group(k, li, t, ins, position, index))

    def _get_group(self, k: int, li: Instance, t: str, source_type: str, variables: list[str], start: int) -> GetGroup:
        buf = self.values[t]
        converted = {}
        if source_type != t:  # read as the outputs' own type, then cast into the buffer
            scratch = np.zeros(len(variables), dtype=NP_TYPES[source_type])
            converted = dict(
                source_type=source_type,
                scratch=scratch,
                into=buf[start : start + len(variables)],
            )
            target = pointer_to(scratch, 0, source_type)
        else:
            target = pointer_to(buf, start, t)
        return GetGroup(
            instance=k,
            type=t,
            vrs=value_array(li.vrs(variables)),
            n=len(variables),
            values=slice(start, start + len(variables)),
            target=target,
            fn=li.transfer_function("Get", source_type),
            **converted,
        )

    @staticmethod
    def _set_group(k: int, li: Instance, t: str, conns: list, position: dict, index: dict) -> SetGroup:
        inputs = np.zeros(len(conns), dtype=buffer_dtype(t))
        return SetGroup(
            **_conversions(conns, inputs),
            instance=k,
            type=t,
            vrs=value_array(li.vrs([c.dst_var for c in conns])),
            n=len(conns),
            gather=np.array([position[(c.src, c.src_var)] for c in conns], dtype=np.intp),
            sources=np.array([index[c.src] for c in conns], dtype=np.intp),
            inputs=inputs,
            target=pointer_to(inputs, 0, t),
            fn=li.transfer_function("Set", t),
        )

    def all_gets(self) -> list[GetGroup]:
        """Every get group, instance by instance (the order of the compiled loop's table)."""
        return [g for groups in self.gets for g in groups]

    def all_sets(self) -> list[SetGroup]:
        return [s for groups in self.sets for s in groups]

    def snapshot(self) -> dict[str, np.ndarray]:
        return {t: v.copy() for t, v in self.values.items()}

    def same_as(self, snap: dict[str, np.ndarray]) -> bool:
        return all(np.array_equal(snap[t], v) for t, v in self.values.items())


def _conversions(conns: list, inputs: np.ndarray) -> dict:
    """A set group's unit conversions (SetGroup's convert_at .. converted), none when no connection
    converts. A zero offset is added as -0.0, which leaves every x * scale as it is (+0.0 would
    turn -0.0 into +0.0)."""
    at = [j for j, c in enumerate(conns) if c.converts]
    if not at:
        return {}
    return dict(
        convert_at=np.array(at, dtype=np.intp),
        scale=np.array([conns[j].factor for j in at], dtype=np.float64),
        shift=np.array([conns[j].offset or -0.0 for j in at], dtype=np.float64),
        unconverted=np.zeros(len(at), dtype=inputs.dtype),
        converted=np.zeros(len(at), dtype=np.float64),
    )


# ------------------------------------------------------------------- object arrays in checkpoints
def pack_objects(values: np.ndarray) -> np.ndarray:
    """A String's or Binary's values (bytes in an object array) as one uint8 array that a
    checkpoint stores without pickling: per value its length (8 bytes, little-endian), then its bytes."""
    parts = [b for v in values for b in (len(v).to_bytes(8, "little"), bytes(v))]
    return np.frombuffer(b"".join(parts), dtype=np.uint8).copy()


def unpack_objects(packed: np.ndarray, n: int) -> np.ndarray:
    """``pack_objects``' values back, as an object array of ``n`` bytes (ValueError when they are not)."""
    data, out, at = packed.tobytes(), np.empty(n, dtype=object), 0
    for k in range(n):
        size = int.from_bytes(data[at : at + 8], "little")
        out[k], at = data[at + 8 : at + 8 + size], at + 8 + size
    if at != len(data):
        raise ValueError(f"{len(data)} bytes are not {n} packed values")
    return out
