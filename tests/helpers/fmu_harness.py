"""Open an FMU on the project's FMU layer (cosim/fmi/fmi2.py) and capture its log lines: the small
harness the FMU tests share."""

from __future__ import annotations

from pathlib import Path

from fmpy.fmi1 import FMICallException

from cosim.fmi.base import STATUS_NAMES, extracted, short_status
from cosim.fmi.fmi2 import Slave as _Slave

STATUS = [short_status(s) for s in range(len(STATUS_NAMES))]  # "OK" .. "Pending", as the log has them


class Slave(_Slave):
    """An instantiated FMU whose log lines land in ``self.log`` as (status, category, text)."""

    def __init__(self, fmu: Path, name: str = "instance", logging_on: bool = True, model_exchange: bool = False):
        super().__init__(*extracted(fmu), name, logging_on=logging_on, model_exchange=model_exchange)
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.var = self.variables

    def set(self, **values):
        """Set Reals by structured name; ``q0_1`` stands for ``q0[1]``."""
        for key, value in values.items():
            name = self._name(key)
            self.fmu.setReal([self.vr[name]], [float(value)])

    def get(self, *names) -> list[float]:
        return self.fmu.getReal([self.vr[self._name(n)] for n in names])

    def _name(self, key: str) -> str:
        if key in self.vr:
            return key
        base, _, index = key.rpartition("_")
        return f"{base}[{index}]"

    def initialize(self, start: float = 0.0):
        self.fmu.setupExperiment(startTime=start)
        self.fmu.enterInitializationMode()
        self.fmu.exitInitializationMode()

    def status_of(self, call, *args) -> str:
        """Run an fmpy call and return the FMI status it ended with."""
        try:
            call(*args)
            return "OK"
        except FMICallException as exc:
            return STATUS[exc.status]

    def errors(self) -> list[str]:
        return [text for status, _, text in self.log if status == "Error"]

    def close(self):
        self.free()
