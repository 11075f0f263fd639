"""The master's value buffers and its per-instance, per-type get/set calls, as named data.

Every connected output of an instance lives in one master-side numpy buffer per value type
(``Transfers.values[type]``, the sources sorted by instance index, then variable name). A GET of
instance k is one fmi2Get<type> per type straight into its slice of that buffer; a SET is, per
type, a gather from the buffer into a pre-allocated array and one fmi2Set<type>. Everything is
allocated once per run; the Python loop, the compiled loop (cosim/engine/native) and the plan of the
bare C master (analysis/benchmarks/plan.py) all read these very groups.
"""

from __future__ import annotations

import ctypes
from ctypes import POINTER, c_uint
from dataclasses import dataclass

import numpy as np

from ..fmi.base import C_TYPES, NP_TYPES, Instance


@dataclass(frozen=True, eq=False)
class GetGroup:
    """One fmi2Get<type> of one instance's connected outputs into the master's value buffer."""

    instance: int  # index in the op table
    type: str  # "Real", "Integer" or "Boolean"
    vrs: ctypes.Array  # value references (c_uint)
    n: int
    values: slice  # where the values go in Transfers.values[type]
    target: object  # ctypes pointer to values.start in that buffer (what C writes to)
    fn: object  # the instance's raw fmi2Get<type>

    @property
    def function_name(self) -> str:
        return f"fmi2Get{self.type}"


@dataclass(frozen=True, eq=False)
class SetGroup:
    """One fmi2Set<type> of one instance's connected inputs, gathered from the value buffer."""

    instance: int
    type: str
    vrs: ctypes.Array
    n: int
    gather: np.ndarray  # intp: position of each input's source in Transfers.values[type]
    sources: np.ndarray  # intp: the source instance of each input (linear extrapolation)
    inputs: np.ndarray  # the gathered values, handed to fmi2Set<type>
    target: object  # ctypes pointer to ``inputs``
    fn: object  # the instance's raw fmi2Set<type>

    @property
    def function_name(self) -> str:
        return f"fmi2Set{self.type}"


def value_array(vrs: list[int]) -> ctypes.Array:
    return (c_uint * len(vrs))(*vrs)


class Transfers:
    """Value buffers of every connected output and the get/set groups of each instance."""

    def __init__(self, system, instances: dict[str, Instance], names: list[str]):
        index = {n: k for k, n in enumerate(names)}
        self.values: dict[str, np.ndarray] = {}
        self.gets: list[list[GetGroup]] = [[] for _ in names]
        self.sets: list[list[SetGroup]] = [[] for _ in names]
        for t in C_TYPES:
            conns = [c for c in system.connections if c.type == t]
            sources = sorted({(c.src, c.src_var) for c in conns}, key=lambda sv: (index[sv[0]], sv[1]))
            position = {sv: k for k, sv in enumerate(sources)}
            self.values[t] = np.zeros(len(sources), dtype=NP_TYPES[t])
            for name in names:
                li, k = instances[name], index[name]
                mine = [v for s, v in sources if s == name]
                if mine:
                    self.gets[k].append(self._get_group(k, li, t, mine, position[(name, mine[0])]))
                ins = [c for c in conns if c.dst == name]
                if ins:
                    self.sets[k].append(self._set_group(k, li, t, ins, position, index))

    def _get_group(self, k: int, li: Instance, t: str, variables: list[str], start: int) -> GetGroup:
        buf = self.values[t]
        target = ctypes.cast(buf.ctypes.data + start * buf.itemsize, POINTER(C_TYPES[t]))
        return GetGroup(
            instance=k,
            type=t,
            vrs=value_array(li.vrs(variables)),
            n=len(variables),
            values=slice(start, start + len(variables)),
            target=target,
            fn=getattr(li.raw, f"fmi2Get{t}"),
        )

    @staticmethod
    def _set_group(k: int, li: Instance, t: str, conns: list, position: dict, index: dict) -> SetGroup:
        inputs = np.zeros(len(conns), dtype=NP_TYPES[t])
        return SetGroup(
            instance=k,
            type=t,
            vrs=value_array(li.vrs([c.dst_var for c in conns])),
            n=len(conns),
            gather=np.array([position[(c.src, c.src_var)] for c in conns], dtype=np.intp),
            sources=np.array([index[c.src] for c in conns], dtype=np.intp),
            inputs=inputs,
            target=inputs.ctypes.data_as(POINTER(C_TYPES[t])),
            fn=getattr(li.raw, f"fmi2Set{t}"),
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
