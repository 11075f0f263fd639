"""The state of one run of a Master, in one object: what the loops (python_loop.py, native_loop.py)
walk and write, and what checkpoints (checkpoint.py) save and restore.

The Master (master.py) makes it once the FMUs are loaded and hands it to the loop of its engine and
to its checkpointing; nothing else of the Master is read by them. What a run is made of (the
schedule, the instances in its order, the value buffers, the samplers, the value history) is built
once and never replaced during the run; what moves is ``tick`` (the loop's, the base tick reached)
and the initialization's outcome.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..fmi.base import Instance
from ..model.schedule import STEP, Schedule
from ..model.system import System
from .coupling import History
from .observers import SamplingPlan
from .transfers import Transfers


class RunEnded(Exception):  # noqa: N818 - not an error: the FMU's own end of the run
    """An instance ended the simulation (FMI 2.0 fmi2Discard with fmi2Terminated, FMI 3.0
    terminateSimulation) at ``time``, in its step at ``tick``, op ``op`` of the op table. ``ran``:
    the other ops of that tick the compiled loop's pool already ran (independent tasks), each mapped
    to a call that does again what it did (nothing, or raise its own failure); empty serially."""

    def __init__(self, instance: int, tick: int, op: int, time: float):
        super().__init__(f"instance {instance} ended the simulation at t = {time:.9g} s")
        self.instance, self.tick, self.op, self.time = instance, tick, op, time
        self.ran: dict = {}


@dataclass(frozen=True)
class Ending:
    """Who ended a run before its stop time, and when (the FMU's time; the run's last row is the last
    communication point at or before it)."""

    instance: str
    time: float  # s

    def summary(self) -> dict:
        return {"instance": self.instance, "time": self.time}


@dataclass(eq=False)
class RunState:
    system: System
    schedule: Schedule  # the integer-tick op table (cosim/model/schedule.py)
    instances: list[Instance]  # the loaded instances, in the schedule's order (``schedule.names``)
    transfers: Transfers  # the held outputs and the get/set groups (transfers.py)
    sampling: SamplingPlan  # the samplers of the run's observers (observers.py)
    history: History | None  # the value history: extrapolation or the coupling estimate (coupling.py)
    coupling_estimate: bool  # whether the run estimates the coupling defects and energy residuals
    tick: int = 0  # the base tick the loop has reached
    init_passes: int = 0  # output -> input propagation passes made in initialization mode
    init_converged: bool = False  # whether the connected values settled within them
    ended: Ending | None = None  # an instance ended the run itself (FMI termination)
    # per instance, the Set calls of its inputs from files (file_inputs.py), made at its SET
    file_inputs: list = field(default_factory=list)

    @property
    def names(self) -> list[str]:
        return list(self.schedule.names)

    @property
    def time(self) -> float:
        """The time reached: that of the tick reached (ticks counted from the start time)."""
        return self.system.time_at(self.tick)

    def step_op(self, tick: int, instance: int) -> int:
        """The index in the op table of the STEP of ``instance`` at ``tick`` (one a tick at most)."""
        sch = self.schedule
        j = int(np.searchsorted(sch.offsets, tick % sch.period))
        ops = range(int(sch.op_start[j]), int(sch.op_start[j + 1]))
        return next(o for o in ops if int(sch.ops[o, 0]) == STEP and int(sch.ops[o, 1]) == instance)

    def arrays(self) -> dict[str, np.ndarray]:
        """The run's state between periods outside the FMUs, by name (what a checkpoint saves and a
        resume restores in place): the held outputs, the inputs last set, and with extrapolation or
        the coupling estimate their history (shared by both loops)."""
        out = {f"values.{t}": v for t, v in self.transfers.values.items()}
        # the inputs last set, which the energy residual of a power bond reads for the next step
        out.update({f"inputs.{k}": g.inputs for k, g in enumerate(self.transfers.all_sets())})
        if self.history is not None:
            out.update(self.history.state_arrays())
        return out
