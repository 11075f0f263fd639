"""The parameter files (``models_src/params/*.toml``) and the start values they give variables.

A Real start given as a string is an expression over the parameter files (for example
``"arm.L1"`` or ``"motor.N**2 * motor.Jm"``), so FMU defaults and design scripts read the same
numbers. This is the lowest module of the generator: it also holds the paths and the one error
type, which the evaluator raises too.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path
from types import SimpleNamespace

MODELS_SRC = Path(__file__).resolve().parents[2]
PARAMS_DIR = MODELS_SRC / "params"


class SpecError(ValueError):
    """A variables.toml that cannot describe a valid FMU; the message names file, variable and field."""


def load_params() -> SimpleNamespace:
    """Every parameter file as a namespace: ``arm.L1``, ``motor.Kt`` ..."""
    spaces = {}
    for path in sorted(PARAMS_DIR.glob("*.toml")):
        with open(path, "rb") as f:
            spaces[path.stem] = SimpleNamespace(**tomllib.load(f))
    return SimpleNamespace(**spaces)


def evaluate(expr: str, params: SimpleNamespace, where: str):
    """The value of a start expression over ``params`` (load_params); ``where`` names the variable."""
    try:
        return eval(expr, {"__builtins__": {}, "sqrt": math.sqrt, "pi": math.pi}, vars(params))
    except Exception as exc:  # noqa: BLE001 - reported with the variable it belongs to
        raise SpecError(f"{where}: start expression {expr!r} cannot be evaluated: {exc}") from exc


def start_values(spec: dict, size: int, vtype: str, params: SimpleNamespace, where: str) -> list:
    """The start value of each of the ``size`` elements of the variable ``spec`` (a ``[[variable]]``
    table) of type ``vtype``: None without a start; a Real's expression evaluated, a list one value
    per element, one value for every element."""
    start = spec.get("start")
    if start is None:
        return [None] * size
    if vtype == "Real" and isinstance(start, str):
        start = evaluate(start, params, where)
    if isinstance(start, list):
        if len(start) != size:
            raise SpecError(f"{where}: start has {len(start)} values for size {size}")
        values = start
    else:
        values = [start] * size
    if vtype == "Real":
        values = [float(v) for v in values]
        if not all(math.isfinite(v) for v in values):
            raise SpecError(f"{where}: start {values} is not finite")
    return values
