#!/usr/bin/env python3
"""One source of truth per FMU: ``variables.toml`` -> C header, C table, modelDescription.xml, .fmu.

    fmugen.py generate MODEL_DIR OUT_DIR [--salt TEXT]   write variables.h, variable_table.inc,
                                                          modelDescription.xml into OUT_DIR
    fmugen.py sources MODEL_DIR                          print the C sources (';'-separated, for CMake)
    fmugen.py pack MODEL_DIR OUT_DIR LIBRARY FMU_PATH [--extra-binary PLATFORM=PATH ...]
                                                          zip modelDescription.xml, the linux64 binary,
                                                          other platforms' binaries and sources/
    fmugen.py generate3 | sources3 | pack3 ...           the same for the FMI 3.0 FMU (see "FMI 3.0" below);
                                                          with --scheduled, the FMI 3.0 Scheduled
                                                          Execution FMU of a model with clocks

A ``variables.toml`` has a ``[model]`` table and a list of ``[[variable]]`` tables. A Real start
given as a string is an expression over the parameter files in ``models_src/params`` (for
example ``"arm.L1"`` or ``"motor.N**2 * motor.Jm"``), so FMU defaults and design scripts read the
same numbers. A variable with ``size = n`` expands to the structured names ``x[1]`` .. ``x[n]``.

An output states what it is computed from, for ``<ModelStructure>``:

    depends_on = ["u", "L1", "time"]     what its value at a communication point (Model Exchange: at any
                                         instant) is computed from directly (<Outputs>): the inputs
                                         that reach it at that point (direct feedthrough), the
                                         parameters and the independent variable ``time`` its equation
                                         reads there; none when absent. A hidden state carries no
                                         dependency (an integrator's x is no function of its x0).
    initial_depends_on = ["q0", "tau"]   inputs and parameters its value at the end of initialization
                                         is computed from (<InitialUnknowns>); when absent, all of them

Each FMI version writes the knowns it has (FMI2_OUTPUT_KNOWNS below): FMI 2.0's <Outputs> and
<Derivatives> take inputs and continuous states only (section 2.2.8: parameters are no knowns
there, and with no independent variable declared every unknown is taken to depend on time), so
parameters and ``time`` are left out of them; FMI 3.0 (section 2.4.8) lists every one, ``time`` as
the independent variable's value reference 0.

An entry is a variable (every element of an array), one element (``"q0[2]"``), or a table that also
names how the known enters, ``{ name = "q0[2]", kind = "constant" }`` (FMI dependenciesKind: a
constant factor; ``fixed``, ``tunable`` and ``discrete`` factors only in ``depends_on``). For an
array the value is either one list for every element or one list per element (``[[...], [...]]``).
Entries several variables share are named once in a ``[knowns]`` table (``plan = ["time", "L1"]``)
and written ``"@plan"`` in a list.

Model Exchange: ``[model] interfaces = ["CoSimulation", "ModelExchange"]`` (the default is Co-Simulation
only) and, for every continuous state, a ``[variable.derivative]`` table under the state's variable
(a continuous Real output) with the derivative's ``description``, ``unit``, ``depends_on`` (the
inputs, states, parameters and ``time`` it is computed from, <Derivatives>) and
``initial_depends_on``. fmugen appends a local variable ``der(x[i])`` per state element after all
declared variables (so the value references of the declared ones do not depend on the
interfaces); the states are numbered in that order. An output of such a model may name states in
its ``depends_on`` too: in Model Exchange the continuous states are knowns of <Outputs>.

Clocks (FMI 3.0 Scheduled Execution): a ``[[clock]]`` table per constant periodic input clock, with
``name``, ``period`` (a fixed Real parameter whose start value is the interval), ``priority``
(distinct, smallest first), ``description`` and ``variables`` (the inputs and outputs of its model
partition). A model with clocks gets a Scheduled Execution FMU beside its Co-Simulation ones.
"""

from __future__ import annotations

import argparse
import hashlib
import math
import re
import sys
import tomllib
import uuid
import xml.etree.ElementTree as ET
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace

MODELS_SRC = Path(__file__).resolve().parents[1]
PARAMS_DIR = MODELS_SRC / "params"
COMMON_DIR = MODELS_SRC / "common"
# Each FMI layer's own files (the rest of common/ is the version-neutral core, fmu_core.[ch]): an
# FMI 2.0 build holds no FMI 3.0 file and the reverse (see fmi3_source_files).
FMI2_ONLY = ("fmi2_layer.c", "fmi2_states.h")
FMI3_ONLY = ("fmi3_layer.c", "fmi3_layer.h", "fmi3_states.h", "fmi3_scheduled.c", "fmi3_refusals.h")
# The standard's headers of each version, vendored (their BSD license is in each file): the FMUs
# build against them and ship them in sources/.
FMI_HEADER_DIRS = {2: COMMON_DIR / "include" / "fmi2", 3: COMMON_DIR / "include" / "fmi3"}
TYPES = ("Real", "Integer", "Boolean", "String")

# SI base-unit exponents of every unit a model may name; display units for angles.
UNITS = {
    "1": {},
    "m": {"m": 1},
    "kg": {"kg": 1},
    "s": {"s": 1},
    "rad": {"rad": 1},
    "A": {"A": 1},
    "V": {"kg": 1, "m": 2, "s": -3, "A": -1},
    "Ohm": {"kg": 1, "m": 2, "s": -3, "A": -2},
    "H": {"kg": 1, "m": 2, "s": -2, "A": -2},
    "Hz": {"s": -1},
    "W": {"kg": 1, "m": 2, "s": -3},
    "J": {"kg": 1, "m": 2, "s": -2},
    "N.m": {"kg": 1, "m": 2, "s": -2},
    "kg.m2": {"kg": 1, "m": 2},
    "m/s": {"m": 1, "s": -1},
    "m/s2": {"m": 1, "s": -2},
    "rad/s": {"rad": 1, "s": -1},
    "rad/s2": {"rad": 1, "s": -2},
    "N.m/A": {"kg": 1, "m": 2, "s": -2, "A": -1},
    "V.s/rad": {"kg": 1, "m": 2, "s": -2, "A": -1, "rad": -1},
    "N.m.s/rad": {"kg": 1, "m": 2, "s": -1, "rad": -1},
    "N.m/rad": {"kg": 1, "m": 2, "s": -2, "rad": -1},
    "A/rad": {"A": 1, "rad": -1},
    "V/A": {"kg": 1, "m": 2, "s": -3, "A": -2},
    "A/(rad/s)": {"A": 1, "s": 1, "rad": -1},
    "V/(A.s)": {"kg": 1, "m": 2, "s": -4, "A": -2},
    "1/s": {"s": -1},
    "rad/(rad.s)": {"s": -1},
    "m/rad": {"m": 1, "rad": -1},
}
DEG = 180.0 / math.pi
DISPLAY_UNITS = {
    "rad": [("deg", DEG)],
    "rad/s": [("deg/s", DEG), ("rpm", 30.0 / math.pi)],
    "rad/s2": [("deg/s2", DEG)],
    "m": [("mm", 1000.0)],
}

CAUSALITIES = ("parameter", "calculatedParameter", "input", "output", "local")
INTERFACES = ("CoSimulation", "ModelExchange")
# The independent variable: FMI 3.0 declares it (value reference 0), FMI 2.0 FMUs here do not.
INDEPENDENT = "time"
# What an unknown of each ModelStructure list may depend on, and how: FMI 3.0 section 2.4.8 for
# depends_on (FMI 2.0 keeps FMI2_OUTPUT_KNOWNS of them), FMI 2.0 section 2.2.8 and FMI 3.0 alike for
# initial_depends_on. "state" stands for a continuous state (a variable with a derivative table),
# whatever its causality; INDEPENDENT for the independent variable.
DEPENDENCY_FIELDS = {
    "depends_on": {
        "unknowns": ("output",),
        "knowns": ("input", "state", "parameter", INDEPENDENT),
        "kinds": ("dependent", "constant", "fixed", "tunable", "discrete"),
    },
    "initial_depends_on": {
        "unknowns": ("output", "calculatedParameter"),
        "knowns": ("input", "parameter"),
        "kinds": ("dependent", "constant"),
    },
}
# FMI 2.0 section 2.2.8: the knowns of <Outputs> and <Derivatives> (the independent variable too, but
# none is declared, so every unknown depends on it without saying so).
FMI2_OUTPUT_KNOWNS = ("input", "state")
VARIABILITIES = ("constant", "fixed", "tunable", "discrete", "continuous")


class SpecError(ValueError):
    """A variables.toml that cannot describe a valid FMU; the message names file, variable and field."""


@dataclass
class Scalar:
    name: str  # structured name, e.g. "q[2]"
    base: str  # name of the (array) variable, e.g. "q"
    index: int  # 0-based element index
    type: str
    vr: int
    causality: str
    variability: str
    description: str
    unit: str | None
    start: object  # float/int/bool/str or None
    min: float | None
    max: float | None
    positive: bool
    base_description: str  # the variable's description; `description` adds the element for an array
    # (scalar name, dependenciesKind) of <Outputs> and <InitialUnknowns>; None: every known
    depends_on: list[tuple[str, str]] = field(default_factory=list)
    initial_depends_on: list[tuple[str, str]] | None = None
    is_state: bool = False
    derivative_of: str | None = None  # a state derivative: the name of its state


@dataclass
class Clock:
    """A constant periodic input clock of the Scheduled Execution FMU and its model partition."""

    name: str
    period: str  # the fixed Real parameter whose start value is the interval
    interval: float  # [s]
    priority: int
    description: str
    variables: list[str]  # base names of the partition's inputs and outputs


@dataclass
class Model:
    name: str
    description: str
    directory: Path
    uses: list[str]
    default_experiment: dict
    scalars: list[Scalar]
    arrays: dict  # base name -> (type, first vr, size)
    interfaces: tuple[str, ...] = ("CoSimulation",)
    clocks: list[Clock] = field(default_factory=list)

    @property
    def derivatives(self) -> list[Scalar]:
        """The state derivatives in the order of <Derivatives>, which numbers the continuous states."""
        return [s for s in self.scalars if s.derivative_of is not None]


def load_params() -> SimpleNamespace:
    """Every parameter file as a namespace: ``arm.L1``, ``motor.Kt`` ..."""
    spaces = {}
    for path in sorted(PARAMS_DIR.glob("*.toml")):
        with open(path, "rb") as f:
            spaces[path.stem] = SimpleNamespace(**tomllib.load(f))
    return SimpleNamespace(**spaces)


def evaluate(expr: str, params: SimpleNamespace, where: str):
    try:
        return eval(expr, {"__builtins__": {}, "sqrt": math.sqrt, "pi": math.pi}, vars(params))
    except Exception as exc:  # noqa: BLE001 - reported with the variable it belongs to
        raise SpecError(f"{where}: start expression {expr!r} cannot be evaluated: {exc}") from exc


def _starts(spec: dict, size: int, vtype: str, params, where: str) -> list:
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


def _check_rules(spec: dict, where: str) -> None:
    causality, variability = spec["causality"], spec["variability"]
    if causality not in CAUSALITIES:
        raise SpecError(f"{where}: causality {causality!r} is not one of {CAUSALITIES}")
    if variability not in VARIABILITIES:
        raise SpecError(f"{where}: variability {variability!r} is not one of {VARIABILITIES}")
    has_start = "start" in spec
    if causality in ("parameter", "input") and not has_start:
        raise SpecError(f"{where}: a {causality} needs a start value")
    if causality in ("output", "local", "calculatedParameter") and has_start:
        raise SpecError(f"{where}: a {causality} is calculated and takes no start value")
    if causality == "parameter" and variability not in ("fixed", "tunable"):
        raise SpecError(f"{where}: a parameter is fixed or tunable, not {variability}")
    if spec.get("type", "Real") == "Real" and "unit" not in spec:
        raise SpecError(f'{where}: every Real names its unit (use "1" for dimensionless)')
    unit = spec.get("unit")
    if unit is not None and unit not in UNITS:
        raise SpecError(f"{where}: unit {unit!r} is not in fmugen.UNITS")
    if not spec.get("description"):
        raise SpecError(f"{where}: every variable has a description")


def expand_includes(toml_path: Path, variables: list) -> list[tuple[Path, dict]]:
    """``[[variable]] include = "mrobot/arm_parameters.toml"`` stands for that file's variables, in
    order: one definition of a variable group shared by several FMUs, with one layout in C."""
    out = []
    for var in variables:
        if "include" in var:
            path = MODELS_SRC / var["include"]
            with open(path, "rb") as f:
                out += expand_includes(path, tomllib.load(f).get("variable", []))
        else:
            out.append((toml_path, dict(var)))
    return out


def _dependency_entry(entry, where: str) -> tuple[str, str]:
    if isinstance(entry, str):
        return entry, "dependent"
    if isinstance(entry, dict) and set(entry) <= {"name", "kind"} and isinstance(entry.get("name"), str):
        return entry["name"], entry.get("kind", "dependent")
    raise SpecError(f"{where}: dependency {entry!r} is neither a variable name nor {{ name = ..., kind = ... }}")


def _known_scalars(name: str, arrays: dict, by_name: dict, where: str) -> list[str]:
    """The scalar names a dependency entry stands for: an element, or every element of a variable."""
    if name in by_name and name not in arrays:
        return [name]
    if name in arrays:
        _, _, size = arrays[name]
        return [name] if name in by_name else [f"{name}[{i + 1}]" for i in range(size)]
    raise SpecError(f"{where}: names unknown variable {name!r}")


def _per_element(value, size: int, where: str) -> list[list]:
    if not isinstance(value, list):
        raise SpecError(f"{where}: expected a list of variable names, got {value!r}")
    if value and all(isinstance(v, list) for v in value):
        if len(value) != size:
            raise SpecError(f"{where}: {len(value)} lists for the {size} elements")
        return value
    return [value] * size


def _check_known(here: str, rule: dict, element: Scalar, known: Scalar, kind: str) -> None:
    if known.causality not in rule["knowns"] and not (known.is_state and "state" in rule["knowns"]):
        causalities = " and ".join(k for k in rule["knowns"] if k not in ("state", INDEPENDENT))
        states = " and continuous states" if "state" in rule["knowns"] else ""
        independent = f" and {INDEPENDENT}" if INDEPENDENT in rule["knowns"] else ""
        raise SpecError(
            f"{here}: {known.name} has causality {known.causality}; only {causalities} variables{states}"
            f"{independent} are knowns here (FMI ModelStructure)"
        )
    if kind != "dependent" and (known.type, element.type) != ("Real", "Real"):
        raise SpecError(f"{here}: kind {kind!r} ({known.name}) is for Real variables only")


def _element_dependencies(
    here: str, rule: dict, element: Scalar, entries: list, arrays: dict, by_name: dict
) -> list[tuple[str, str]]:
    resolved = {}
    for entry in entries:
        name, kind = _dependency_entry(entry, here)
        if kind not in rule["kinds"]:
            raise SpecError(f"{here}: kind {kind!r} of {name!r} is not one of {rule['kinds']}")
        if name == INDEPENDENT and INDEPENDENT in rule["knowns"]:
            if kind != "dependent" and element.type != "Real":
                raise SpecError(f"{here}: kind {kind!r} ({INDEPENDENT}) is for Real variables only")
            if INDEPENDENT in resolved:
                raise SpecError(f"{here}: {INDEPENDENT} is listed twice for {element.name}")
            resolved[INDEPENDENT] = kind
            continue
        for known in _known_scalars(name, arrays, by_name, here):
            _check_known(here, rule, element, by_name[known], kind)
            if known in resolved:
                raise SpecError(f"{here}: {known} is listed twice for {element.name}")
            resolved[known] = kind
    return list(resolved.items())


GROUP_MARK = "@"  # "@plan" in a dependency list: every name of the [knowns] table's list "plan"


def _knowns_groups(spec: dict, toml_path: Path) -> dict[str, list]:
    """The [knowns] table: named lists of dependency entries that several variables share."""
    groups = spec.get("knowns", {})
    for name, entries in groups.items():
        if not isinstance(entries, list) or any(isinstance(e, str) and e.startswith(GROUP_MARK) for e in entries):
            raise SpecError(f"{toml_path}: [knowns] {name} must be a list of variable names (no {GROUP_MARK}group)")
    return groups


def _expand_groups(value, groups: dict, where: str):
    """A dependency list with each "@name" entry replaced by the entries of [knowns] ``name``."""
    if not isinstance(value, list):
        return value
    out = []
    for entry in value:
        if isinstance(entry, str) and entry.startswith(GROUP_MARK):
            if entry[1:] not in groups:
                raise SpecError(f"{where}: {entry!r} names no list of the [knowns] table {sorted(groups)}")
            out.extend(groups[entry[1:]])
        else:
            out.append(_expand_groups(entry, groups, where))
    return out


def _resolve_dependencies(
    where: str, var: dict, elements: list[Scalar], arrays: dict, by_name: dict, groups: dict
) -> None:
    """Check a variable's depends_on / initial_depends_on against DEPENDENCY_FIELDS and store them per element."""
    for key, rule in DEPENDENCY_FIELDS.items():
        if key not in var:
            continue
        here = f"{where}: {key}"
        if var["causality"] not in rule["unknowns"] and not elements[0].derivative_of:
            raise SpecError(f"{here}: only a variable of causality {' or '.join(rule['unknowns'])} declares it")
        entries_per_element = _per_element(_expand_groups(var[key], groups, here), len(elements), here)
        for element, entries in zip(elements, entries_per_element):
            setattr(element, key, _element_dependencies(here, rule, element, entries, arrays, by_name))


def load_model(model_dir: Path) -> Model:
    toml_path = model_dir / "variables.toml"
    with open(toml_path, "rb") as f:
        spec = tomllib.load(f)
    params = load_params()
    head = spec["model"]
    groups = _knowns_groups(spec, toml_path)
    scalars, arrays, names, declared = [], {}, set(), []
    next_vr = {t: 0 for t in TYPES}
    for k, (source, var) in enumerate(expand_includes(toml_path, spec.get("variable", []))):
        where = f"{source}: variable #{k + 1} ({var.get('name', '?')})"
        var.setdefault("type", "Real")
        if var["type"] not in TYPES:
            raise SpecError(f"{where}: type {var['type']!r} is not one of {TYPES}")
        var.setdefault("variability", "continuous" if var["type"] == "Real" else "discrete")
        _check_rules(var, where)
        size = int(var.get("size", 1))
        is_array = "size" in var
        starts = _starts(var, size, var["type"], params, where)
        base, vtype = var["name"], var["type"]
        if base in names:
            raise SpecError(f"{where}: name {base!r} is used twice")
        if base == INDEPENDENT:
            raise SpecError(f"{where}: name {base!r} is the independent variable's (FMI 3.0 value reference 0)")
        names.add(base)
        arrays[base] = (vtype, next_vr[vtype], size)
        for i in range(size):
            scalars.append(
                Scalar(
                    name=f"{base}[{i + 1}]" if is_array else base,
                    base=base,
                    index=i,
                    type=vtype,
                    vr=next_vr[vtype],
                    causality=var["causality"],
                    variability=var["variability"],
                    description=var["description"] + (f" (joint/axis {i + 1})" if is_array and size > 1 else ""),
                    unit=var.get("unit"),
                    start=starts[i],
                    min=var.get("min"),
                    max=var.get("max"),
                    positive=bool(var.get("positive", False)),
                    base_description=var["description"],
                )
            )
            next_vr[vtype] += 1
        declared.append((where, var, len(scalars) - size))
    interfaces = _interfaces(head, toml_path)
    declared += _append_derivatives(declared, scalars, arrays, names, next_vr, interfaces)
    by_name = {s.name: s for s in scalars}
    for where, var, first in declared:
        _resolve_dependencies(where, var, scalars[first : first + int(var.get("size", 1))], arrays, by_name, groups)
    return Model(
        name=head["name"],
        description=head["description"],
        directory=model_dir,
        uses=list(head.get("uses", [])),
        default_experiment=head.get("default_experiment", {}),
        scalars=scalars,
        arrays=arrays,
        interfaces=interfaces,
        clocks=_load_clocks(toml_path, spec.get("clock", []), by_name, arrays),
    )


CLOCK_KEYS = {"name", "period", "priority", "description", "variables"}


def _load_clocks(toml_path: Path, specs: list, by_name: dict, arrays: dict) -> list[Clock]:
    """The [[clock]] tables, checked: a fixed positive Real parameter as period, distinct names and
    priorities, and the partition's variables inputs or outputs of the model."""
    clocks = []
    for k, spec in enumerate(specs):
        where = f"{toml_path}: clock #{k + 1} ({spec.get('name', '?')})"
        if set(spec) != CLOCK_KEYS:
            raise SpecError(f"{where}: needs exactly the keys {sorted(CLOCK_KEYS)}, has {sorted(spec)}")
        name, period, priority = spec["name"], spec["period"], spec["priority"]
        if not str(name).isidentifier() or name in arrays or name in [c.name for c in clocks]:
            raise SpecError(f"{where}: name {name!r} is not an identifier of its own")
        parameter = by_name.get(period)
        if (
            parameter is None
            or (parameter.type, parameter.causality, parameter.variability) != ("Real", "parameter", "fixed")
            or not (parameter.start > 0.0)
        ):
            raise SpecError(f"{where}: period {period!r} is not a fixed Real parameter with a positive start")
        if not isinstance(priority, int) or priority < 0 or priority in [c.priority for c in clocks]:
            raise SpecError(f"{where}: priority {priority!r} is not a non-negative integer of its own")
        for v in spec["variables"]:
            if v not in arrays or by_name[_known_scalars(v, arrays, by_name, where)[0]].causality not in (
                "input",
                "output",
            ):
                raise SpecError(f"{where}: variables: {v!r} is not an input or output of the model")
        clocks.append(
            Clock(
                name=name,
                period=period,
                interval=parameter.start,
                priority=priority,
                description=spec["description"],
                variables=list(spec["variables"]),
            )
        )
    return clocks


def _interfaces(head: dict, toml_path: Path) -> tuple[str, ...]:
    interfaces = tuple(head.get("interfaces", ["CoSimulation"]))
    if not interfaces or any(i not in INTERFACES for i in interfaces) or len(set(interfaces)) != len(interfaces):
        raise SpecError(f"{toml_path}: [model] interfaces {list(interfaces)} must be distinct entries of {INTERFACES}")
    return interfaces


def _append_derivatives(
    declared: list, scalars: list[Scalar], arrays: dict, names: set, next_vr: dict, interfaces: tuple[str, ...]
) -> list:
    """A local ``der(x[i])`` for every element of every variable with a ``derivative`` table, after all
    declared variables; marks the states. Returns the (where, spec, first index) of each new variable."""
    added = []
    for where, var, first in list(declared):
        if "derivative" not in var:
            continue
        spec = dict(var["derivative"])
        here = f"{where}: derivative"
        if "ModelExchange" not in interfaces:
            raise SpecError(f'{here}: a continuous state needs interfaces = [..., "ModelExchange"] in [model]')
        if (var["type"], var["variability"]) != ("Real", "continuous"):
            raise SpecError(f"{here}: a continuous state is a continuous Real")
        unknown = set(spec) - {"description", "unit", "depends_on", "initial_depends_on"}
        if unknown or "unit" not in spec or not spec.get("description"):
            raise SpecError(
                f"{here}: needs description and unit (and may have depends_on, initial_depends_on);"
                f" unknown keys {sorted(unknown)}"
            )
        if spec["unit"] not in UNITS:
            raise SpecError(f"{here}: unit {spec['unit']!r} is not in fmugen.UNITS")
        states = scalars[first : first + int(var.get("size", 1))]
        base = f"der({var['name']})"
        names.add(base)
        arrays[base] = ("Real", next_vr["Real"], len(states))
        for state in states:
            state.is_state = True
            scalars.append(
                Scalar(
                    name=f"der({state.name})",
                    base=base,
                    index=state.index,
                    type="Real",
                    vr=next_vr["Real"],
                    causality="local",
                    variability="continuous",
                    description=spec["description"] + (f" (joint/axis {state.index + 1})" if len(states) > 1 else ""),
                    unit=spec["unit"],
                    start=None,
                    min=None,
                    max=None,
                    positive=False,
                    derivative_of=state.name,
                    base_description=spec["description"],
                )
            )
            next_vr["Real"] += 1
        spec["causality"], spec["size"] = "local", len(states)
        added.append((here, spec, len(scalars) - len(states)))
    if "ModelExchange" in interfaces and not added:
        raise SpecError("a Model Exchange model declares its continuous states (a [variable.derivative] table)")
    return added


# ---------------------------------------------------------------------------------------- sources
def _model_files(model: Model, pattern: str, version: int) -> list[Path]:
    """The files of common/ (the core and the layer of FMI ``version``), the model's folder and the
    libraries it uses that match ``pattern``."""
    other_layer = FMI3_ONLY if version == 2 else FMI2_ONLY
    dirs = [COMMON_DIR, model.directory] + [MODELS_SRC / lib for lib in model.uses]
    return [p for d in dirs for p in sorted(d.glob(pattern)) if p.name not in other_layer]


def source_files(model: Model) -> list[Path]:
    """C sources of the FMI 2.0 FMU: the core and the FMI 2.0 layer, the model's folder and the
    libraries it uses."""
    return _model_files(model, "*.c", 2)


def header_files(model: Model) -> list[Path]:
    """Everything the FMI 2.0 sources include: their headers and the standard's FMI 2.0 headers."""
    return _model_files(model, "*.h", 2) + sorted(FMI_HEADER_DIRS[2].glob("*.h"))


def instantiation_token(model: Model, salt: str) -> str:
    """A GUID that changes whenever anything that goes into the binary changes (sources, variables,
    parameter files, build flags), so importers that cache unpacked FMUs by GUID never run a stale one."""
    h = hashlib.sha256(salt.encode())
    inputs = [
        model.directory / "variables.toml",
        *sorted(PARAMS_DIR.glob("*.toml")),
        *sorted(p for lib in model.uses for p in (MODELS_SRC / lib).glob("*.toml")),
        *source_files(model),
        *header_files(model),
        Path(__file__),
    ]
    for p in inputs:
        h.update(p.name.encode())
        h.update(p.read_bytes())
    return "{" + str(uuid.UUID(bytes=h.digest()[:16], version=4)) + "}"


# ----------------------------------------------------------------------------------------- C code
def c_ident(name: str) -> str:
    """``q[2]`` -> ``q_2``, ``der(q)`` -> ``der_q``."""
    return name.replace("[", "_").replace("]", "").replace(".", "_").replace("(", "_").replace(")", "")


def c_number(x: float | None) -> str:
    if x is None:
        return "0.0"
    return repr(float(x)) if math.isfinite(x) else ("INFINITY" if x > 0 else "-INFINITY")


def write_header(model: Model, token: str, out: Path) -> None:
    counts = {t: sum(1 for s in model.scalars if s.type == t) for t in TYPES}
    lines = [
        f"/* Generated by models_src/tools/fmugen.py from {model.name}/variables.toml. Do not edit. */",
        "#ifndef VARIABLES_H",
        "#define VARIABLES_H",
        "",
        f"#define MODEL_IDENTIFIER {model.name}",
        f'#define MODEL_NAME "{model.name}"',
        f'#define INSTANTIATION_TOKEN "{token}"',
        "",
    ]
    for t in TYPES:
        lines.append(f"#define NUM_{t.upper()} {counts[t]}")
    lines.append("")
    if "ModelExchange" in model.interfaces:
        lines += [
            "/* Model Exchange: the continuous states, numbered as the <Derivatives> list them: "
            + ", ".join(d.derivative_of for d in model.derivatives)
            + " */",
            "#define MODEL_EXCHANGE 1",
            f"#define NUM_STATES {len(model.derivatives)}",
            "",
        ]
    else:
        lines += ["#define NUM_STATES 0", ""]
    lines.append("/* Value references (one space per type). An array's VR is that of its first element. */")
    for base, (vtype, vr, size) in model.arrays.items():
        suffix = f"  /* {vtype} {base}[1..{size}] */" if size > 1 else f"  /* {vtype} */"
        lines.append(f"#define VR_{c_ident(base)} {vr}{suffix}")
    lines += ["", "#endif", ""]
    (out / "variables.h").write_text("\n".join(lines))


def write_table(model: Model, out: Path) -> None:
    """Per-type tables the FMI layer uses to check access and to reset start values."""
    lines = [f"/* Generated by fmugen.py from {model.name}/variables.toml. Included by fmu_core.c only. */"]
    for t in TYPES:
        rows = [s for s in model.scalars if s.type == t]
        lines.append(f"static const VariableInfo {t.upper()}_VARIABLES[] = {{")
        for s in rows:
            start_real = c_number(float(s.start)) if (s.start is not None and t != "String") else "0.0"
            start_str = "NULL"
            if t == "String" and s.start is not None:
                start_str = '"' + str(s.start).replace("\\", "\\\\").replace('"', '\\"') + '"'
            flags = (
                " | ".join(
                    f
                    for f, on in (
                        ("CHECK_MIN", s.min is not None),
                        ("CHECK_MAX", s.max is not None),
                        ("CHECK_POSITIVE", s.positive),
                    )
                    if on
                )
                or "0"
            )
            lines.append(
                f'    {{"{s.name}", {s.vr}u, CAUSALITY_{s.causality.upper()}, '
                f"VARIABILITY_{s.variability.upper()}, {start_real}, {start_str}, "
                f'{c_number(s.min)}, {c_number(s.max)}, {flags}, "{s.unit or ""}"}},'
            )
        if not rows:
            lines.append('    {"", 0u, CAUSALITY_LOCAL, VARIABILITY_CONSTANT, 0.0, NULL, 0.0, 0.0, 0, ""},')
        lines.append("};")
    vrs = ", ".join(f"{d.vr}u" for d in model.derivatives) or "0u"
    lines.append("/* The Real value reference of the derivative of each continuous state, in state order. */")
    lines.append(f"static const unsigned DERIVATIVE_VRS[] = {{{vrs}}};")
    (out / "variable_table.inc").write_text("\n".join(lines) + "\n")


# ------------------------------------------------------------------------------ modelDescription
LOG_CATEGORIES = [
    ("logStatusError", "Errors: a call that returned fmi2Error or fmi2Discard, and why"),
    ("logStatusWarning", "Warnings: a call that returned fmi2Warning"),
    ("logEvents", "Mode changes and notable model events"),
    ("logCalls", "Every FMI call with its arguments (verbose)"),
]


def _fmt(x) -> str:
    if isinstance(x, bool):
        return "true" if x else "false"
    if isinstance(x, float):
        return repr(x)
    return str(x)


def _element(parent: ET.Element, tag: str, **attrs) -> ET.Element:
    """A child element; attributes keep the order given, None values are left out."""
    return ET.SubElement(parent, tag, {k: _fmt(v) for k, v in attrs.items() if v is not None})


def _initial(s: Scalar) -> str | None:
    """The initial attribute to write: parameters are exact, which is the default FMI 2.0 gives them."""
    if s.causality in ("output", "local", "calculatedParameter"):
        return "calculated"
    return None


def _index_of(model: Model) -> dict:
    return {s.name: k + 1 for k, s in enumerate(model.scalars)}


def _source_files(parent: ET.Element, model: Model) -> None:
    files = _element(parent, "SourceFiles")
    for path in source_files(model):
        _element(files, "File", name=path.name)


# What the interface elements of these FMUs say alike in both FMI versions (FMI 3.0 spells it
# FMUState): no tool needed beside the binary, any number of instances in a process, states got,
# set and serialized.
INTERFACE_CAPABILITIES = dict(
    needsExecutionTool=False,
    canBeInstantiatedOnlyOncePerProcess=False,
    canGetAndSetFMUstate=True,
    canSerializeFMUstate=True,
)
# FMI 2.0: those and the importer's memory functions used; what each interface element says beyond
# them (Model Exchange: no events and nothing to do after an integrator step, so any importer's
# solver integrates it).
FMI2_INTERFACE_CAPABILITIES = dict(INTERFACE_CAPABILITIES, canNotUseMemoryManagementFunctions=False)
FMI2_INTERFACES = {
    "ModelExchange": dict(completedIntegratorStepNotNeeded=True, providesDirectionalDerivative=False),
    "CoSimulation": dict(canHandleVariableCommunicationStepSize=True, canInterpolateInputs=False),
}


def _interface_elements(root: ET.Element, model: Model, common: dict, interfaces: dict) -> list[ET.Element]:
    """The interface elements of those in ``interfaces`` (tag: its own attributes) that the model offers."""
    return [
        _element(root, tag, modelIdentifier=model.name, **common, **own)
        for tag, own in interfaces.items()
        if tag in model.interfaces
    ]


def _unit_definitions(root: ET.Element, model: Model, extra_units: tuple[str, ...] = ()) -> None:
    units = _element(root, "UnitDefinitions")
    for name in sorted({s.unit for s in model.scalars if s.unit} | set(extra_units)):
        unit = _element(units, "Unit", name=name)
        _element(unit, "BaseUnit", **UNITS[name])
        for display, factor in DISPLAY_UNITS.get(name, []):
            _element(unit, "DisplayUnit", name=display, factor=factor)


def _bound(s: Scalar, x):
    return int(x) if s.type == "Integer" else x


def _scalar_variable(parent: ET.Element, k: int, s: Scalar, index_of: dict) -> None:
    parent.append(ET.Comment(f" index {k} "))
    sv = _element(
        parent,
        "ScalarVariable",
        name=s.name,
        valueReference=s.vr,
        causality=s.causality,
        variability=s.variability,
        initial=_initial(s),
        description=s.description,
    )
    is_real_with_unit = s.type == "Real" and bool(s.unit)
    display = DISPLAY_UNITS.get(s.unit or "") if is_real_with_unit else None
    low = _bound(s, s.min) if s.min is not None else (0.0 if s.positive else None)
    _element(
        sv,
        s.type,
        unit=s.unit if is_real_with_unit else None,
        displayUnit=display[0][0] if display else None,
        min=low,
        max=_bound(s, s.max) if s.max is not None else None,
        start=s.start,
        derivative=index_of[s.derivative_of] if s.derivative_of else None,
    )


def model_description(model: Model, token: str) -> str:
    root = ET.Element(
        "fmiModelDescription",
        {
            "fmiVersion": "2.0",
            "modelName": model.name,
            "guid": token,
            "description": model.description,
            "generationTool": "MRobot models_src/tools/fmugen.py",
            "variableNamingConvention": "structured",
            "numberOfEventIndicators": "0",
        },
    )
    for interface in _interface_elements(root, model, FMI2_INTERFACE_CAPABILITIES, FMI2_INTERFACES):
        _source_files(interface, model)
    _unit_definitions(root, model)
    categories = _element(root, "LogCategories")
    for name, description in LOG_CATEGORIES:
        _element(categories, "Category", name=name, description=description)
    if model.default_experiment:
        _element(root, "DefaultExperiment", **{k: float(v) for k, v in model.default_experiment.items()})
    variables = _element(root, "ModelVariables")
    index_of = _index_of(model)
    for k, s in enumerate(model.scalars):
        _scalar_variable(variables, k + 1, s, index_of)
    model_structure(root, model)
    ET.indent(root, space="  ")
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


def _unknown(parent: ET.Element, index: int, dependencies: list[tuple[str, str]] | None, index_of: dict) -> None:
    """One <Unknown>: dependencies in ascending index order (FMI 2.0), dependenciesKind only where a known
    enters in a particular way; no dependencies attribute at all means "every known"."""
    attrs = {"index": index}
    if dependencies is not None:
        ordered = sorted(dependencies, key=lambda d: index_of[d[0]])
        attrs["dependencies"] = " ".join(str(index_of[name]) for name, _ in ordered)
        if any(kind != "dependent" for _, kind in ordered):
            attrs["dependenciesKind"] = " ".join(kind for _, kind in ordered)
    _element(parent, "Unknown", **attrs)


def _is_initial_unknown(s: Scalar) -> bool:
    """FMI 2.0 section 2.2.8 and FMI 3.0 section 2.4.8: outputs and continuous states and their
    derivatives that are calculated at initialization, and every calculated parameter."""
    if s.causality == "calculatedParameter":
        return True
    return (s.causality == "output" or s.is_state or s.derivative_of is not None) and _initial(s) == "calculated"


def fmi2_depends_on(s: Scalar, by_name: dict) -> list[tuple[str, str]]:
    """The knowns of ``depends_on`` that FMI 2.0 has (FMI2_OUTPUT_KNOWNS): no parameter, no time."""
    return [
        (name, kind)
        for name, kind in s.depends_on
        if name != INDEPENDENT and (by_name[name].causality in FMI2_OUTPUT_KNOWNS or by_name[name].is_state)
    ]


def model_structure(root: ET.Element, model: Model) -> None:
    """<Outputs>: every output with its direct feedthrough (``depends_on``: inputs, and in Model
    Exchange the states). <Derivatives>: every state derivative with the inputs and states it is
    computed from. <InitialUnknowns>: see _is_initial_unknown, in index order, with the inputs and
    parameters its initial value is computed from (``initial_depends_on``)."""
    index_of = _index_of(model)
    by_name = {s.name: s for s in model.scalars}
    structure = _element(root, "ModelStructure")
    outputs = _element(structure, "Outputs")
    for s in model.scalars:
        if s.causality == "output":
            _unknown(outputs, index_of[s.name], fmi2_depends_on(s, by_name), index_of)
    if model.derivatives:
        derivatives = _element(structure, "Derivatives")
        for s in model.derivatives:
            _unknown(derivatives, index_of[s.name], fmi2_depends_on(s, by_name), index_of)
    initial = _element(structure, "InitialUnknowns")
    for s in model.scalars:
        if _is_initial_unknown(s):
            _unknown(initial, index_of[s.name], s.initial_depends_on, index_of)


# ------------------------------------------------------------------------------------------- main
def generate(model_dir: Path, out_dir: Path, salt: str) -> None:
    model = load_model(model_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    token = instantiation_token(model, salt)
    write_header(model, token, out_dir)
    write_table(model, out_dir)
    (out_dir / "modelDescription.xml").write_text(model_description(model, token))


def pack(
    model_dir: Path, gen_dir: Path, library: Path, fmu_path: Path, extra_binaries: dict[str, Path] | None = None
) -> None:
    """Write the .fmu atomically: a reader never sees a half-written archive. ``extra_binaries``
    maps a platform folder (``win64``, ``aarch64-linux``, ..) to that platform's library, packed as
    ``binaries/<folder>/<model identifier><the library's suffix>``."""
    model = load_model(model_dir)
    tmp = fmu_path.with_suffix(".fmu.part")
    fmu_path.parent.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
        z.write(gen_dir / "modelDescription.xml", "modelDescription.xml")
        z.write(library, f"binaries/linux64/{model.name}.so")
        for folder, path in (extra_binaries or {}).items():
            z.write(path, f"binaries/{folder}/{model.name}{Path(path).suffix}")
        for p in source_files(model) + header_files(model):
            z.write(p, f"sources/{p.name}")
        for name in ("variables.h", "variable_table.inc"):
            z.write(gen_dir / name, f"sources/{name}")
    tmp.replace(fmu_path)


def _platform_binary(text: str) -> tuple[str, Path]:
    folder, sep, path = text.partition("=")
    if not sep or not folder or not path or "/" in folder or folder == "linux64":
        raise argparse.ArgumentTypeError(f"{text!r}: want PLATFORM=PATH with a platform folder other than linux64")
    if not Path(path).is_file():
        raise argparse.ArgumentTypeError(f"{text!r}: {path} is not a file")
    return folder, Path(path)


# ---------------------------------------------------------------------------------------- FMI 3.0
# The FMI 3.0 FMU of the same model, with the same interfaces: the same variables.toml, model code
# and core (common/fmu_core.c under common/fmi3_layer.c), in its own build and .fmu. What differs:
#  - a variable declared with `size` is one array variable with one value reference and a
#    <Dimension>; value references are unique over all types: 0 is the independent variable
#    `time` (FMI 3.0 wants one), then 1, 2, ... in declaration order; the C side keeps one
#    value reference per element, and fmi3_variable_table.inc maps FMI 3.0's to its element range;
#  - the source files are listed in sources/buildDescription.xml, not in modelDescription.xml;
#  - the binary sits under the FMI 3.0 platform name (FMI3_PLATFORM).
FMI3_TYPES = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean", "String": "String"}
# Where `pack3` puts the binary. Another platform (aarch64-linux, x86_64-windows, aarch64-darwin,
# ...) is another `pack3 --platform` with that platform's build of the same sources.
FMI3_PLATFORM = "x86_64-linux"


@dataclass
class Fmi3Variable:
    vr: int
    elements: list[Scalar]  # one for a scalar; in index order for an array
    is_array: bool

    @property
    def first(self) -> Scalar:
        return self.elements[0]


def fmi3_variables(model: Model) -> list[Fmi3Variable]:
    """The FMI 3.0 variables in the order of the FMI 2.0 scalars, numbered from 1 (0 is time): the
    declared ones, then the state derivatives of Model Exchange (``der(q)``, one array per state
    array), so the value references of the declared variables do not depend on the interfaces."""
    grouped: dict[str, list[Scalar]] = {}
    for s in model.scalars:
        grouped.setdefault(s.base, []).append(s)
    return [
        Fmi3Variable(vr=k + 1, elements=elements, is_array=elements[0].name != elements[0].base)
        for k, elements in enumerate(grouped.values())
    ]


def fmi3_source_files(model: Model) -> list[Path]:
    """C sources compiled into the FMI 3.0 FMU: the core and the FMI 3.0 layer (fmi3_scheduled.c, the
    clocks, among it in every build), the model's folder and the libraries it uses."""
    return _model_files(model, "*.c", 3)


def fmi3_header_files(model: Model, scheduled: bool = False) -> list[Path]:
    """Everything the FMI 3.0 sources include: their headers and the standard's FMI 3.0 headers (the
    same for the Scheduled Execution build, ``scheduled``)."""
    return _model_files(model, "*.h", 3) + sorted(FMI_HEADER_DIRS[3].glob("*.h"))


def fmi3_instantiation_token(model: Model, salt: str) -> str:
    """The FMI 2.0 token's inputs, the FMI 3.0 layer's own files, and the version: an FMI 3.0 build
    never shares a token (nor, so, a serialized FMU state) with the FMI 2.0 build."""
    h = hashlib.sha256(f"{instantiation_token(model, salt)} FMI 3.0".encode())
    for p in (COMMON_DIR / name for name in FMI3_ONLY):
        h.update(p.name.encode())
        h.update(p.read_bytes())
    return "{" + str(uuid.UUID(bytes=h.digest()[:16], version=4)) + "}"


def write_fmi3_table(model: Model, out: Path) -> None:
    """fmi3_variable_table.inc: per FMI 3.0 value reference, its type and element range in the C table."""
    lines = [
        f"/* Generated by fmugen.py from {model.name}/variables.toml. Included by fmi3_layer.c only. */",
        "static const Fmi3Variable FMI3_VARIABLES[] = {",
        "    {FMI3_FLOAT64, 0u, 1u}, /* 0: time, the independent variable (kept in m->data.time) */",
    ]
    for var in fmi3_variables(model):
        lines.append(
            f"    {{FMI3_{FMI3_TYPES[var.first.type].upper()}, {var.first.vr}u, {len(var.elements)}u}}, "
            f"/* {var.vr}: {var.first.base} */"
        )
    lines += ["};", "enum { NUM_FMI3_VARIABLES = sizeof FMI3_VARIABLES / sizeof FMI3_VARIABLES[0] };", ""]
    (out / "fmi3_variable_table.inc").write_text("\n".join(lines))


# FMI 3.0: those and no derivatives or per-element dependencies, in every interface element (the
# Scheduled Execution one too); what Model Exchange and Co-Simulation each say beyond them.
FMI3_INTERFACE_CAPABILITIES = {
    **{name.replace("FMUstate", "FMUState"): value for name, value in INTERFACE_CAPABILITIES.items()},
    **dict.fromkeys(
        ("providesDirectionalDerivatives", "providesAdjointDerivatives", "providesPerElementDependencies"), False
    ),
}
FMI3_INTERFACES = {
    "ModelExchange": dict(needsCompletedIntegratorStep=False, providesEvaluateDiscreteStates=False),
    "CoSimulation": dict(
        canHandleVariableCommunicationStepSize=True,
        maxOutputDerivativeOrder=0,
        providesEvaluateDiscreteStates=False,
        # none of FMI 3.0 Co-Simulation's intermediate update, early return and event mode
        **dict.fromkeys(
            (
                "providesIntermediateUpdate",
                "mightReturnEarlyFromDoStep",
                "canReturnEarlyAfterIntermediateUpdate",
                "hasEventMode",
            ),
            False,
        ),
    ),
}


def _fmi3_start(var: Fmi3Variable) -> str | None:
    starts = [s.start for s in var.elements]
    if starts[0] is None:
        return None
    return " ".join(_fmt(_bound(var.first, x) if var.first.type == "Integer" else x) for x in starts)


def _fmi3_variable(parent: ET.Element, var: Fmi3Variable, vr_of: dict, clocks: list[int] | None = None) -> None:
    """One FMI 3.0 variable; `vr_of`: FMI 2.0 scalar name -> FMI 3.0 value reference (for a state
    derivative's `derivative`); `clocks`: the value references of the clocks whose partitions it
    belongs to (a clocked variable is discrete)."""
    s = var.first
    has_unit = s.type == "Real" and bool(s.unit)
    display = DISPLAY_UNITS.get(s.unit or "") if has_unit else None
    low = _bound(s, s.min) if s.min is not None else (0.0 if s.positive else None)
    start = _fmi3_start(var)
    element = _element(
        parent,
        FMI3_TYPES[s.type],
        name=s.base,
        valueReference=var.vr,
        description=s.base_description,
        causality=s.causality,
        variability="discrete" if clocks else s.variability,
        clocks=" ".join(str(vr) for vr in clocks) if clocks else None,
        initial=_initial(s),
        unit=s.unit if has_unit else None,
        displayUnit=display[0][0] if display else None,
        min=low,
        max=_bound(s, s.max) if s.max is not None else None,
        start=start if s.type != "String" else None,
        derivative=vr_of[s.derivative_of] if s.derivative_of else None,
    )
    if var.is_array:
        _element(element, "Dimension", start=len(var.elements))
    if s.type == "String" and start is not None:
        _element(element, "Start", value=str(s.start))


def _fmi3_dependencies(var: Fmi3Variable, key: str, vr_of: dict) -> list[tuple[int, str]] | None:
    """The knowns of an FMI 3.0 variable, the union over its elements, by value reference; a known
    that enters the elements in different ways is "dependent". None: every known."""
    merged: dict[int, str] = {}
    for element in var.elements:
        dependencies = getattr(element, key)
        if dependencies is None:
            return None
        for name, kind in dependencies:
            vr = vr_of[name]
            merged[vr] = kind if merged.get(vr, kind) == kind else "dependent"
    return sorted(merged.items())


def _fmi3_unknown(parent: ET.Element, tag: str, var: Fmi3Variable, key: str, vr_of: dict) -> None:
    dependencies = _fmi3_dependencies(var, key, vr_of)
    attrs: dict = {"valueReference": var.vr}
    if dependencies is not None:
        attrs["dependencies"] = " ".join(str(vr) for vr, _ in dependencies)
        if any(kind != "dependent" for _, kind in dependencies):
            attrs["dependenciesKind"] = " ".join(kind for _, kind in dependencies)
    _element(parent, tag, **attrs)


def _fmi3_value_references(variables: list[Fmi3Variable]) -> dict[str, int]:
    """FMI 2.0 scalar name -> the value reference of its FMI 3.0 variable; INDEPENDENT -> 0."""
    return {INDEPENDENT: 0} | {s.name: var.vr for var in variables for s in var.elements}


def fmi3_model_structure(
    root: ET.Element, model: Model, variables: list[Fmi3Variable], clocks_of: dict[int, list[int]] | None = None
) -> None:
    """FMI 2.0's lists by variable (FMI 3.0 section 2.4.8): <Output>s with their direct feedthrough
    and the parameters and time they are computed from, <ContinuousStateDerivative>s (Model
    Exchange) with the inputs, states, parameters and time they are computed from, in the order of
    the state vector, then <InitialUnknown>s (outputs, calculated parameters,
    states and state derivatives calculated at initialization, each once) with what their initial
    values are computed from. With clocks (``clocks_of``: variable vr -> its clocks' vrs), an output
    of a model partition depends on the partition's clocks and inputs, which the activation takes at
    its time, and on the parameters and time it declares, and is no initial unknown."""
    vr_of = _fmi3_value_references(variables)
    structure = _element(root, "ModelStructure")
    for var in variables:
        if var.first.causality == "output" and clocks_of and var.vr in clocks_of:
            _partition_output(structure, var, variables, clocks_of, vr_of)
        elif var.first.causality == "output":
            _fmi3_unknown(structure, "Output", var, "depends_on", vr_of)
    for var in variables:
        if var.first.derivative_of is not None:
            _fmi3_unknown(structure, "ContinuousStateDerivative", var, "depends_on", vr_of)
    for var in variables:
        # a clocked output is not declared an initial unknown (optional, section 2.2.9; fmpy's check
        # expects none), though these FMUs compute it in initialization mode as the others
        if _is_initial_unknown(var.first) and var.vr not in (clocks_of or {}):
            _fmi3_unknown(structure, "InitialUnknown", var, "initial_depends_on", vr_of)


def _partition_output(
    structure: ET.Element,
    var: Fmi3Variable,
    variables: list[Fmi3Variable],
    clocks_of: dict[int, list[int]],
    vr_of: dict[str, int],
) -> None:
    clocks = set(clocks_of[var.vr])
    inputs = {v.vr for v in variables if v.first.causality == "input" and clocks & set(clocks_of.get(v.vr, ()))}
    declared = {vr for vr, _ in _fmi3_dependencies(var, "depends_on", vr_of)}
    knowns = sorted(inputs | clocks | declared)
    _element(structure, "Output", valueReference=var.vr, dependencies=" ".join(str(vr) for vr in knowns))


def clock_value_references(model: Model) -> dict[str, int]:
    """Clock name -> FMI 3.0 value reference: after every variable, in declaration order."""
    first = len(fmi3_variables(model)) + 1
    return {c.name: first + k for k, c in enumerate(model.clocks)}


def _fmi3_scheduled_execution(root: ET.Element, model: Model) -> None:
    _element(
        root,
        "ScheduledExecution",
        modelIdentifier=model.name,
        **FMI3_INTERFACE_CAPABILITIES,
    )


def _clock_variables(parent: ET.Element, model: Model) -> None:
    for clock, vr in zip(model.clocks, clock_value_references(model).values()):
        _element(
            parent,
            "Clock",
            name=clock.name,
            valueReference=vr,
            description=clock.description,
            causality="input",
            variability="discrete",
            intervalVariability="constant",
            intervalDecimal=clock.interval,
            priority=clock.priority,
        )


def fmi3_model_description(model: Model, token: str, scheduled: bool = False) -> str:
    """The FMI 3.0 modelDescription.xml: of the Co-Simulation FMU, or (``scheduled``) of the Scheduled
    Execution FMU, whose partitions' variables are clocked and whose clocks follow the variables."""
    root = ET.Element(
        "fmiModelDescription",
        {
            "fmiVersion": "3.0",
            "modelName": model.name,
            "instantiationToken": token,
            "description": model.description,
            "generationTool": "MRobot models_src/tools/fmugen.py",
            "variableNamingConvention": "structured",
        },
    )
    if scheduled:
        _fmi3_scheduled_execution(root, model)
    else:
        _interface_elements(root, model, FMI3_INTERFACE_CAPABILITIES, FMI3_INTERFACES)
    _unit_definitions(root, model, extra_units=("s",))
    categories = _element(root, "LogCategories")
    for name, description in LOG_CATEGORIES:
        _element(categories, "Category", name=name, description=description.replace("fmi2", "fmi3"))
    if model.default_experiment:
        _element(root, "DefaultExperiment", **{k: float(v) for k, v in model.default_experiment.items()})
    variables = fmi3_variables(model)
    model_variables = _element(root, "ModelVariables")
    _element(
        model_variables,
        "Float64",
        name="time",
        valueReference=0,
        description="Simulation time",
        causality="independent",
        variability="continuous",
        unit="s",
    )
    vr_of = _fmi3_value_references(variables)
    clocks_of = partition_clocks(model, variables) if scheduled else {}
    for var in variables:
        _fmi3_variable(model_variables, var, vr_of, clocks_of.get(var.vr))
    if scheduled:
        _clock_variables(model_variables, model)
    fmi3_model_structure(root, model, variables, clocks_of)
    ET.indent(root, space="  ")
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


def partition_clocks(model: Model, variables: list[Fmi3Variable]) -> dict[int, list[int]]:
    """Variable vr -> the vrs of the clocks whose partitions list it."""
    clock_vr = clock_value_references(model)
    vr_of = {var.first.base: var.vr for var in variables}
    out: dict[int, list[int]] = {}
    for clock in model.clocks:
        for name in clock.variables:
            out.setdefault(vr_of[name], []).append(clock_vr[clock.name])
    return out


def write_scheduled_header(model: Model, out: Path) -> None:
    """The Scheduled Execution build's part of variables.h: FMI3_SCHEDULED_EXECUTION and CLOCK_<name>."""
    header = out / "variables.h"
    names = ", ".join(f"CLOCK_{c.name} = {k}" for k, c in enumerate(model.clocks))
    block = [
        "/* FMI 3.0 Scheduled Execution: the input clocks, in declaration order (fmi3_clock_table.inc) */",
        "#define FMI3_SCHEDULED_EXECUTION 1",
        f"#define NUM_CLOCKS {len(model.clocks)}",
        f"enum {{ {names} }};",
        "",
    ]
    text = header.read_text()
    cut = text.rindex("#endif")
    header.write_text(text[:cut] + "\n".join(block) + "\n" + text[cut:])


def write_fmi3_clock_table(model: Model, out: Path) -> None:
    """fmi3_clock_table.inc: per clock its FMI 3.0 value reference, name, interval, period parameter
    and priority, in the order of CLOCK_<name>."""
    lines = [
        f"/* Generated by fmugen.py from {model.name}/variables.toml. Included by fmi3_scheduled.c only. */",
        "static const Fmi3Clock FMI3_CLOCKS[] = {",
    ]
    for clock, vr in zip(model.clocks, clock_value_references(model).values()):
        row = f'{vr}u, "{clock.name}", {clock.interval!r}, VR_{c_ident(clock.period)}, {clock.priority}'
        lines.append(f"    {{{row}}},")
    lines += ["};", ""]
    (out / "fmi3_clock_table.inc").write_text("\n".join(lines))


def fmi3_build_description(model: Model) -> str:
    """sources/buildDescription.xml: the C99 files to compile (the rest are included) and libm."""
    root = ET.Element("fmiBuildDescription", {"fmiVersion": "3.0"})
    config = _element(root, "BuildConfiguration", modelIdentifier=model.name)
    files = _element(config, "SourceFileSet", language="C99")
    for path in fmi3_source_files(model):
        _element(files, "SourceFile", name=path.name)
    _element(config, "Library", name="m")
    ET.indent(root, space="  ")
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


# generated files of the FMI 3.0 build that go into sources/ (modelDescription.xml goes to the top)
FMI3_GENERATED_SOURCES = ("variables.h", "variable_table.inc", "fmi3_variable_table.inc", "buildDescription.xml")
SCHEDULED_GENERATED_SOURCES = FMI3_GENERATED_SOURCES + ("fmi3_clock_table.inc",)


def _scheduled_model(model_dir: Path) -> Model:
    model = load_model(model_dir)
    if not model.clocks:
        raise SpecError(f"{model_dir / 'variables.toml'}: a Scheduled Execution FMU needs [[clock]] tables")
    return model


def generate3(model_dir: Path, out_dir: Path, salt: str, scheduled: bool = False) -> None:
    """The FMI 3.0 build's generated files (FMI3_GENERATED_SOURCES, modelDescription.xml) into out_dir;
    ``scheduled``: the Scheduled Execution build's (SCHEDULED_GENERATED_SOURCES)."""
    model = _scheduled_model(model_dir) if scheduled else load_model(model_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    token = fmi3_instantiation_token(model, salt + (" ScheduledExecution" if scheduled else ""))
    write_header(model, token, out_dir)
    write_table(model, out_dir)
    write_fmi3_table(model, out_dir)
    if scheduled:
        write_scheduled_header(model, out_dir)
        write_fmi3_clock_table(model, out_dir)
    (out_dir / "modelDescription.xml").write_text(fmi3_model_description(model, token, scheduled))
    (out_dir / "buildDescription.xml").write_text(fmi3_build_description(model))


def pack3(
    model_dir: Path,
    gen_dir: Path,
    library: Path,
    fmu_path: Path,
    platform: str = FMI3_PLATFORM,
    extra_binaries: dict[str, Path] | None = None,
    scheduled: bool = False,
) -> None:
    """Write the FMI 3.0 .fmu atomically: modelDescription.xml, binaries/<platform>/, sources/.
    ``extra_binaries`` maps further FMI 3.0 platform tuples (``x86_64-windows``, ``aarch64-darwin``,
    ..) to that platform's build of the same sources, packed beside it; ``scheduled``: the
    Scheduled Execution FMU."""
    model = load_model(model_dir)
    binaries = {platform: Path(library), **(extra_binaries or {})}
    tmp = fmu_path.with_suffix(".fmu.part")
    fmu_path.parent.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
        z.write(gen_dir / "modelDescription.xml", "modelDescription.xml")
        for folder, path in binaries.items():
            z.write(path, f"binaries/{folder}/{model.name}{path.suffix}")
        for p in fmi3_source_files(model) + fmi3_header_files(model, scheduled):
            z.write(p, f"sources/{p.name}")
        for name in SCHEDULED_GENERATED_SOURCES if scheduled else FMI3_GENERATED_SOURCES:
            z.write(gen_dir / name, f"sources/{name}")
    tmp.replace(fmu_path)


def add_fmi3_commands(sub) -> None:
    g = sub.add_parser("generate3", help="the FMI 3.0 build's generated files")
    g.add_argument("model_dir", type=Path)
    g.add_argument("out_dir", type=Path)
    g.add_argument("--salt", default="")
    s = sub.add_parser("sources3", help="the FMI 3.0 build's C sources and headers (';'-separated)")
    s.add_argument("model_dir", type=Path)
    p = sub.add_parser("pack3", help="zip the FMI 3.0 .fmu")
    for name in ("model_dir", "gen_dir", "library", "fmu_path"):
        p.add_argument(name, type=Path)
    p.add_argument("--platform", default=FMI3_PLATFORM, help="FMI 3.0 platform tuple of the binary")
    p.add_argument(
        "--extra-binary",
        action="append",
        default=[],
        type=_fmi3_platform_binary,
        metavar="PLATFORM=PATH",
        help="another platform's library, e.g. x86_64-windows=build/platforms/fmi3/x86_64-windows/"
        "Model.dll (repeatable)",
    )
    for command in (g, s, p):
        command.add_argument("--scheduled", action="store_true", help="the Scheduled Execution FMU (needs clocks)")


def _fmi3_platform_binary(text: str) -> tuple[str, Path]:
    folder, sep, path = text.partition("=")
    if not sep or not re.fullmatch(r"[a-z0-9_]+-[a-z0-9]+", folder):
        raise argparse.ArgumentTypeError(f"{text!r}: want PLATFORM=PATH with an FMI 3.0 platform tuple <arch>-<system>")
    if not Path(path).is_file():
        raise argparse.ArgumentTypeError(f"{text!r}: {path} is not a file")
    return folder, Path(path)


def run_fmi3_command(args) -> bool:
    """Run an FMI 3.0 command; False if args.cmd is none of them."""
    if args.cmd == "generate3":
        generate3(args.model_dir, args.out_dir, args.salt, args.scheduled)
    elif args.cmd == "sources3":
        model = _scheduled_model(args.model_dir) if args.scheduled else load_model(args.model_dir)
        files = fmi3_source_files(model) + fmi3_header_files(model, args.scheduled)
        print(";".join(p.as_posix() for p in files), end="")
    elif args.cmd == "pack3":
        extra = dict(args.extra_binary)
        if args.platform in extra:
            raise SpecError(f"pack3: --extra-binary names {args.platform}, the platform of the main library")
        pack3(args.model_dir, args.gen_dir, args.library, args.fmu_path, args.platform, extra, args.scheduled)
    else:
        return False
    return True


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    g = sub.add_parser("generate")
    g.add_argument("model_dir", type=Path)
    g.add_argument("out_dir", type=Path)
    g.add_argument("--salt", default="", help="build flags, so that another build kind gets another GUID")
    s = sub.add_parser("sources")
    s.add_argument("model_dir", type=Path)
    p = sub.add_parser("pack")
    for name in ("model_dir", "gen_dir", "library", "fmu_path"):
        p.add_argument(name, type=Path)
    p.add_argument(
        "--extra-binary",
        action="append",
        default=[],
        type=_platform_binary,
        metavar="PLATFORM=PATH",
        help="another platform's library, e.g. win64=build/platforms/win64/Model.dll (repeatable)",
    )
    add_fmi3_commands(sub)
    args = ap.parse_args(argv)
    try:
        if run_fmi3_command(args):
            pass
        elif args.cmd == "generate":
            generate(args.model_dir, args.out_dir, args.salt)
        elif args.cmd == "sources":
            model = load_model(args.model_dir)
            print(";".join(p.as_posix() for p in source_files(model) + header_files(model)), end="")
        else:
            pack(args.model_dir, args.gen_dir, args.library, args.fmu_path, dict(args.extra_binary))
    except SpecError as exc:
        print(f"fmugen: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
