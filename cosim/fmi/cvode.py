"""SUNDIALS CVODE for the master's Model Exchange instances, on the libraries fmpy ships
(fmpy.sundials: the solver of fmpy's own simulate_fmu, SUNDIALS 7).

fmpy's CVodeSolver is a simulation loop's helper; the master needs the solver alone, so this binds
the few CVODE functions it calls, each as a function object of its own (``lib[name]``: fmpy's
prototypes on the same libraries stay as they are). The right-hand side and root functions are
Python callbacks taking the *addresses* of the state, derivative and root arrays, which the caller
hands straight to the FMU's fmi2/fmi3 functions: no numpy or ctypes object is made per call.
"""

from __future__ import annotations

from collections.abc import Callable
from ctypes import CFUNCTYPE, POINTER, byref, c_char_p, c_double, c_int, c_int64, c_long, c_void_p

import numpy as np
from fmpy.sundials import libraries

CV_ADAMS, CV_BDF = 1, 2
CV_NORMAL = 1
CV_SUCCESS, CV_TSTOP_RETURN, CV_ROOT_RETURN = 0, 1, 2
METHODS = {"cvode": CV_BDF, "cvode-adams": CV_ADAMS}  # the solver names of cosim/model/integration.py
# internal steps CVODE may take in one call (to one communication point or event) before it gives up
MAX_INTERNAL_STEPS = 100_000

# CVRhsFn and CVRootFn with every vector and array as its address (the same C signatures)
RHS_FUNCTION = CFUNCTYPE(c_int, c_double, c_void_p, c_void_p, c_void_p)
ROOT_FUNCTION = CFUNCTYPE(c_int, c_double, c_void_p, c_void_p, c_void_p)
ERROR_HANDLER = CFUNCTYPE(None, c_int, c_char_p, c_char_p, c_char_p, c_int, c_void_p, c_void_p)
# (t, address of x, address of the output array) -> 0, > 0 (recoverable: CVODE retries a smaller
# step) or < 0 (the integration stops)
Callback = Callable[[float, int, int], int]


def _bind(lib, name: str, restype, *argtypes):
    function = lib[name]
    function.restype, function.argtypes = restype, list(argtypes)
    return function


_core, _cvode = libraries.sundials_core, libraries.sundials_cvode
_p, _i = c_void_p, c_int
_context_create = _bind(_core, "SUNContext_Create", _i, _i, POINTER(c_void_p))  # SUNComm: int (no MPI)
_context_free = _bind(_core, "SUNContext_Free", _i, POINTER(c_void_p))
_clear_error_handlers = _bind(_core, "SUNContext_ClearErrHandlers", _i, _p)
_push_error_handler = _bind(_core, "SUNContext_PushErrHandler", _i, _p, ERROR_HANDLER, _p)
_new_vector = _bind(libraries.sundials_nvecserial, "N_VNew_Serial", _p, c_int64, _p)
_vector_data = _bind(_core, "N_VGetArrayPointer", _p, _p)
_destroy_vector = _bind(_core, "N_VDestroy", None, _p)
_dense_matrix = _bind(libraries.sundials_sunmatrixdense, "SUNDenseMatrix", _p, c_int64, c_int64, _p)
_destroy_matrix = _bind(_core, "SUNMatDestroy", None, _p)
_dense_solver = _bind(libraries.sundials_sunlinsoldense, "SUNLinSol_Dense", _p, _p, _p, _p)
_free_linear_solver = _bind(_core, "SUNLinSolFree", _i, _p)
_create = _bind(_cvode, "CVodeCreate", _p, _i, _p)
_init = _bind(_cvode, "CVodeInit", _i, _p, RHS_FUNCTION, c_double, _p)
_reinit = _bind(_cvode, "CVodeReInit", _i, _p, c_double, _p)
_tolerances = _bind(_cvode, "CVodeSVtolerances", _i, _p, c_double, _p)
_root_init = _bind(_cvode, "CVodeRootInit", _i, _p, _i, ROOT_FUNCTION)
_set_linear_solver = _bind(_cvode, "CVodeSetLinearSolver", _i, _p, _p, _p)
_set_max_step = _bind(_cvode, "CVodeSetMaxStep", _i, _p, c_double)
_set_max_steps = _bind(_cvode, "CVodeSetMaxNumSteps", _i, _p, c_long)
_no_inactive_root_warning = _bind(_cvode, "CVodeSetNoInactiveRootWarn", _i, _p)
_set_stop_time = _bind(_cvode, "CVodeSetStopTime", _i, _p, c_double)
_clear_stop_time = _bind(_cvode, "CVodeClearStopTime", _i, _p)
_advance = _bind(_cvode, "CVode", _i, _p, c_double, _p, POINTER(c_double), _i)
_root_info = _bind(_cvode, "CVodeGetRootInfo", _i, _p, _p)
_steps = _bind(_cvode, "CVodeGetNumSteps", _i, _p, POINTER(c_long))
_rhs_evaluations = _bind(_cvode, "CVodeGetNumRhsEvals", _i, _p, POINTER(c_long))
_free = _bind(_cvode, "CVodeFree", None, POINTER(c_void_p))
# the names of CVODE's failure flags (CVodeGetReturnFlagName returns memory of its own to free)
FLAG_NAMES = {
    -1: "CV_TOO_MUCH_WORK",
    -2: "CV_TOO_MUCH_ACC",
    -3: "CV_ERR_FAILURE",
    -4: "CV_CONV_FAILURE",
    -5: "CV_LINIT_FAIL",
    -6: "CV_LSETUP_FAIL",
    -7: "CV_LSOLVE_FAIL",
    -8: "CV_RHSFUNC_FAIL",
    -9: "CV_FIRST_RHSFUNC_ERR",
    -10: "CV_REPTD_RHSFUNC_ERR",
    -11: "CV_UNREC_RHSFUNC_ERR",
    -12: "CV_RTFUNC_FAIL",
    -22: "CV_ILL_INPUT",
    -27: "CV_TOO_CLOSE",
}


class CvodeError(RuntimeError):
    """CVODE stopped: its flag's name and the message of its error handler."""


class Cvode:
    """CVODE with a dense Newton solver on n states and n_roots root functions.

    ``x``: the state vector's own memory as numpy (``x_address`` for C): the caller puts the states
    there before ``restart`` and reads the solution there after ``advance``. Absolute tolerance
    per state: ``relative_tolerance`` times |nominal| (what fmpy's simulate_fmu uses); the caller
    writes the nominals into ``nominals`` (at ``nominals_address``), see ``set_tolerances``.
    """

    def __init__(
        self,
        method: str,
        n: int,
        n_roots: int,
        rhs: Callback,
        roots: Callback,
        relative_tolerance: float,
        max_step: float | None,
    ):
        self.n, self.n_roots, self.rtol = n, n_roots, relative_tolerance
        self._data_of: dict[int, int] = {}  # N_Vector -> its data: CVODE's vectors live as long as it
        self.message = ""
        self._stop_time_set = False
        self._context = c_void_p()
        self._memory = None
        self._check(_context_create(0, byref(self._context)), "SUNContext_Create")
        self._vector = _new_vector(n, self._context)
        self._abstol = _new_vector(n, self._context)
        self.x_address = _vector_data(self._vector)
        self.x = np.ctypeslib.as_array((c_double * n).from_address(self.x_address))
        self.nominals_address = _vector_data(self._abstol)
        self.nominals = np.ctypeslib.as_array((c_double * n).from_address(self.nominals_address))
        self.x[:], self.nominals[:] = 0.0, 1.0
        self._roots_found = np.zeros(max(n_roots, 1), dtype=np.int32)
        self._rhs = RHS_FUNCTION(self._callback(rhs, derivative_vector=True))  # alive as long as the solver
        self._roots = ROOT_FUNCTION(self._callback(roots, derivative_vector=False))
        self._on_error = ERROR_HANDLER(self._error)
        self._check(_clear_error_handlers(self._context), "SUNContext_ClearErrHandlers")  # no printing
        self._check(_push_error_handler(self._context, self._on_error, None), "SUNContext_PushErrHandler")
        self._memory = _create(METHODS[method], self._context)
        self._matrix = _dense_matrix(n, n, self._context)
        self._linear_solver = _dense_solver(self._vector, self._matrix, self._context)
        self._time = c_double()
        self._count = c_long()
        self._initialized = False
        self._totals = {"steps": 0, "rhs_evaluations": 0}
        self._max_step = max_step
        self.exception: BaseException | None = None  # raised in a callback (which must return)

    def _callback(self, function: Callback, derivative_vector: bool):
        """A CVODE callback calling ``function`` with addresses: of the state vector's data and of
        the derivative vector's data (rhs) or of the root array itself (roots)."""
        data_of, data = self._data_of, self._data

        def callback(t, y, out, user_data):
            try:
                x = data_of.get(y) or data(y)
                return function(t, x, (data_of.get(out) or data(out)) if derivative_vector else out)
            except BaseException as exc:  # noqa: BLE001 - a C callback must return; advance() raises it
                self.exception = exc
                return -1

        return callback

    def _data(self, vector: int) -> int:
        self._data_of[vector] = _vector_data(vector)
        return self._data_of[vector]

    def _error(self, line, function, file, message, code, user_data, context) -> None:
        self.message = f"{(function or b'').decode()}: {(message or b'').decode()}"

    def _check(self, flag: int, function: str) -> None:
        if flag < 0:
            raise CvodeError(f"{function} returned {FLAG_NAMES.get(flag, flag)}: {self.message}")

    def restart(self, t: float) -> None:
        """Start (again) from the states in ``x`` at t: order 1, a new first step (after an event
        or a change of the inputs, whose discontinuity no multistep history may cross). The first
        start takes its absolute tolerances from ``nominals``."""
        if not self._initialized:
            m = self._memory
            self._check(_init(m, self._rhs, t, self._vector), "CVodeInit")
            self._check(_set_linear_solver(m, self._linear_solver, self._matrix), "CVodeSetLinearSolver")
            self._check(_set_max_steps(m, MAX_INTERNAL_STEPS), "CVodeSetMaxNumSteps")
            if self._max_step is not None:
                self._check(_set_max_step(m, self._max_step), "CVodeSetMaxStep")
            if self.n_roots:
                self._check(_root_init(m, self.n_roots, self._roots), "CVodeRootInit")
                self._check(_no_inactive_root_warning(m), "CVodeSetNoInactiveRootWarn")
            self._initialized = True
            self.set_tolerances()
        else:
            self._totals = self.statistics()  # CVodeReInit counts from zero again
            self._check(_reinit(self._memory, t, self._vector), "CVodeReInit")

    def set_tolerances(self) -> None:
        """The nominals the caller wrote into ``nominals`` made the absolute tolerances, in place:
        rtol * |nominal| (after the first start: when the FMU says its nominals changed)."""
        np.multiply(np.abs(self.nominals), self.rtol, out=self.nominals)
        self._check(_tolerances(self._memory, self.rtol, self._abstol), "CVodeSVtolerances")

    def advance(self, t_out: float, stop_time: float | None) -> tuple[int, float]:
        """Integrate towards t_out, never past ``stop_time`` (an input or a time event changes the
        model there); with none CVODE may step beyond t_out and interpolate back, as an integrator
        over a smooth model does. The solution at the time reached is in ``x``. Returns
        (CV_SUCCESS, CV_TSTOP_RETURN or CV_ROOT_RETURN, the time reached)."""
        m = self._memory
        if stop_time is not None:
            self._check(_set_stop_time(m, stop_time), "CVodeSetStopTime")
        elif self._stop_time_set:
            self._check(_clear_stop_time(m), "CVodeClearStopTime")
        self._stop_time_set = stop_time is not None
        flag = _advance(m, t_out, self._vector, byref(self._time), CV_NORMAL)
        if self.exception is not None:
            exc, self.exception = self.exception, None
            raise exc
        if flag < 0:
            raise CvodeError(
                f"CVode returned {FLAG_NAMES.get(flag, flag)} at t = {self._time.value:.9g} s: {self.message}"
            )
        return flag, self._time.value

    @property
    def time_reached(self) -> float:
        """Where the last ``advance`` got to (also when it failed)."""
        return self._time.value

    def roots_found(self) -> np.ndarray:
        """Per root function after a CV_ROOT_RETURN: +1 / -1 where it crossed zero rising / falling."""
        self._check(_root_info(self._memory, self._roots_found.ctypes.data), "CVodeGetRootInfo")
        return self._roots_found[: self.n_roots]

    def statistics(self) -> dict[str, int]:
        """Internal steps and right-hand side evaluations since the first start."""
        if not self._initialized:
            return dict(self._totals)
        _steps(self._memory, byref(self._count))
        steps = self._count.value
        _rhs_evaluations(self._memory, byref(self._count))
        return {
            "steps": self._totals["steps"] + steps,
            "rhs_evaluations": self._totals["rhs_evaluations"] + self._count.value,
        }

    def free(self) -> None:
        if self._memory is None:
            return
        memory, self._memory = c_void_p(self._memory), None
        _free(byref(memory))
        _free_linear_solver(self._linear_solver)
        _destroy_matrix(self._matrix)
        _destroy_vector(self._vector)
        _destroy_vector(self._abstol)
        _context_free(byref(self._context))
        self.x = self.nominals = None
