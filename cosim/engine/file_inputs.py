"""Inputs from files (cosim/model/input_files.py) as the loops set them: per instance and type one
Set<type> of the inputs one file drives, its value at each communication point of the instance
worked out from the file's rows.

Both loops evaluate the table themselves at the tick k of the SET, with the same floating-point
operations in the same order, so their results are bitwise equal: the row is the last whose tick
(InputFile.ticks, a float64) is at or before k; a held input takes its value, an interpolated one
``y0 + (y1 - y0) * ((k - x0) / (x1 - x0))`` with the next row (x the rows' ticks, y their values);
before the first row the first value, from the last row on the last value. The compiled loop
(native/cosim_loop.c, ``set_from_table``) does it in C with contraction into fused multiply-adds
off (native/CMakeLists.txt), numpy here. Evaluating at the tick rather than precomputing a value per
communication point keeps the memory the size of the file whatever the run's length, needs no
state (a checkpoint and a resume see nothing new) and costs a binary search per SET.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..fmi.base import Instance
from .transfers import buffer_dtype, pointer_to, value_array


@dataclass(frozen=True, eq=False)
class FileInputGroup:
    """One Set<type> of the inputs of one instance that one file drives (the shape of a
    transfers.SetGroup where the compiled loop's tables read it)."""

    instance: int  # index in the op table
    type: str
    vrs: object  # ctypes array of value references
    n: int
    ticks: np.ndarray  # float64 [rows]: each row's time in base ticks from the start time
    table: np.ndarray  # float64 [rows, n], C order
    interpolate: np.ndarray  # int32 [n]: 1 linear between rows, 0 held
    inputs: np.ndarray  # the values handed to Set<type>
    target: object  # ctypes pointer to ``inputs``
    fn: object  # the instance's raw Set<type>
    source: str  # the file, for error messages

    @property
    def function_name(self) -> str:
        return f"fmi2Set{self.type} (inputs from {self.source})"

    def values_at(self, tick: int) -> np.ndarray:
        """The inputs' values at base tick ``tick`` (float64), as cosim_loop.c's set_from_table."""
        k = float(tick)
        row = int(np.searchsorted(self.ticks, k, side="right")) - 1
        if row < 0:
            return self.table[0]
        y0 = self.table[row]
        if row + 1 >= len(self.ticks) or not self.interpolate.any():
            return y0
        x0, x1 = self.ticks[row], self.ticks[row + 1]
        fraction = (k - x0) / (x1 - x0)
        return np.where(self.interpolate, y0 + (self.table[row + 1] - y0) * fraction, y0)

    def set_at(self, component, tick: int) -> int:
        """The inputs at ``tick`` into ``inputs`` (cast as C casts) and one Set call; the FMI status."""
        np.copyto(self.inputs, self.values_at(tick), casting="unsafe")
        return self.fn(component, self.vrs, self.n, self.target)


def file_input_groups(system, instances: dict[str, Instance], names: list[str]) -> list[list[FileInputGroup]]:
    """Per instance of the op table (``names``), the groups of the system's input files."""
    index = {n: k for k, n in enumerate(names)}
    groups: list[list[FileInputGroup]] = [[] for _ in names]
    for f in system.input_files:
        ticks = np.ascontiguousarray(f.ticks(system.start_time, system.base_tick))
        targets = dict.fromkeys((c.instance, c.type) for c in f.columns)
        for name, t in targets:
            picked = [j for j, c in enumerate(f.columns) if (c.instance, c.type) == (name, t)]
            li, inputs = instances[name], np.zeros(len(picked), dtype=buffer_dtype(t))
            groups[index[name]].append(
                FileInputGroup(
                    instance=index[name],
                    type=t,
                    vrs=value_array(li.vrs([f.columns[j].variable for j in picked])),
                    n=len(picked),
                    ticks=ticks,
                    table=np.ascontiguousarray(f.values[:, picked]),
                    interpolate=np.array([f.columns[j].interpolate for j in picked], dtype=np.int32),
                    inputs=inputs,
                    target=pointer_to(inputs, 0, t),
                    fn=li.transfer_function("Set", t),
                    source=f.path.name,
                )
            )
    return groups
