"""The arm's C mechanics (build/lib/libmrobot.so, the code the FMUs run) called from Python.

For tests, design scripts and the monolithic reference: one place that knows the C signatures.
Parameters come from models_src/params/ exactly as the FMU defaults do (via fmugen.spec.group_defaults).
"""

from __future__ import annotations

import ctypes
from pathlib import Path

import numpy as np

from models_src.tools.fmugen import spec  # the one reader of the parameter files and the variable group

ROOT = Path(__file__).resolve().parents[1]
LIBRARY = ROOT / "build" / "lib" / "libmrobot.so"

_D3 = ctypes.c_double * 3
_D9 = ctypes.c_double * 9


ARM_PARAMETERS = "mrobot/arm_parameters.toml"  # the variable group, under models_src/


def parameter_names() -> list[str]:
    """Scalar names of the arm parameter group in C layout order (Jr[1] .. b[3] expanded)."""
    return list(default_parameters())


def default_parameters() -> dict[str, float]:
    """The arm group's start values, as the FMUs get them, in C layout order."""
    return spec.group_defaults(ARM_PARAMETERS)


class MRobotLib:
    """ctypes binding of mrobot_*: every function takes numpy arrays and returns numpy arrays."""

    def __init__(self, parameters: dict[str, float] | None = None, library: Path = LIBRARY):
        self.lib = ctypes.CDLL(str(library))
        values = default_parameters()
        values.update(parameters or {})
        unknown = set(values) - set(parameter_names())
        if unknown:
            raise KeyError(f"unknown arm parameters: {sorted(unknown)}")
        self.values = values
        self._array = (ctypes.c_double * len(values))(*[values[n] for n in parameter_names()])
        # MRobotParams is a struct of doubles in exactly this order
        self._p = ctypes.create_string_buffer(ctypes.sizeof(self._array))
        self.lib.mrobot_params_from_array(self._p, self._array)

    def _call3(self, name, *vectors, out=3):
        args = [_D3(*np.asarray(v, float)) for v in vectors]
        result = (ctypes.c_double * out)()
        getattr(self.lib, name)(self._p, *args, result)
        return np.array(result[:])

    def fk(self, q):
        return self._call3("mrobot_fk", q)

    def jacobian(self, q):
        return self._call3("mrobot_jacobian", q, out=9).reshape(3, 3)

    def jdot_dq(self, q, dq):
        return self._call3("mrobot_jdot_dq", q, dq)

    def mass_matrix(self, q):
        return self._call3("mrobot_mass_matrix", q, out=9).reshape(3, 3)

    def coriolis(self, q, dq):
        return self._call3("mrobot_coriolis", q, dq)

    def gravity(self, q):
        return self._call3("mrobot_gravity", q)

    def energy(self, q, dq):
        return self._call3("mrobot_energy", q, dq, out=2)

    def forward_dynamics(self, q, dq, tau):
        ddq = _D3()
        ok = self.lib.mrobot_forward_dynamics(self._p, _D3(*q), _D3(*dq), _D3(*tau), ddq)
        if not ok:
            raise ValueError(f"M(q) is not positive definite at q = {list(q)}")
        return np.array(ddq[:])

    def inverse_dynamics(self, q, dq, ddq):
        return self._call3("mrobot_inverse_dynamics", q, dq, ddq)

    def check(self):
        """None if physical, else (reason, parameter name)."""
        bad = ctypes.c_int(-1)
        self.lib.mrobot_check_params.restype = ctypes.c_char_p
        why = self.lib.mrobot_check_params(self._p, ctypes.byref(bad))
        return None if why is None else (why.decode(), parameter_names()[bad.value])
