"""The state of one run of a Master, in one object: what the loops (python_loop.py, native_loop.py)
walk and write, and what checkpoints (checkpoint.py) save and restore.

The Master (master.py) makes it once the FMUs are loaded and hands it to the loop of its engine and
to its checkpointing; nothing else of the Master is read by them. What a run is made of (the
schedule, the instances in its order, the value buffers, the samplers, the value history) is built
once and never replaced during the run; what moves is ``tick`` (the loop's, the base tick reached)
and the initialization's outcome.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..fmi.base import Instance
from ..model.schedule import Schedule
from ..model.system import System
from .coupling import History
from .observers import SamplingPlan
from .transfers import Transfers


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

    @property
    def names(self) -> list[str]:
        return list(self.schedule.names)

    @property
    def time(self) -> float:
        """The time reached: the start of the tick reached (ticks counted from 0)."""
        return self.tick * self.system.base_tick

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
