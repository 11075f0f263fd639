"""What the model description of an FMU says, without loading its binary (no ctypes here): the
FMI version, the FMI 2.0 scalar view of an FMI 3.0 FMU, its interfaces (whether it runs by
Co-Simulation, Model Exchange or Scheduled Execution), and the platform whose binaries this process loads.

The master and its system files think in scalars of four types: ``arm.q[2]`` is a Real with a
value reference of its own. An FMI 3.0 FMU has array variables (``q``, one value reference, a
<Dimension>) and other type names (Float64, Int32). ``scalar_variables(md)`` gives every element of
every variable as a scalar in FMI 2.0 terms (``q[2]``, type Real, a value reference counted per
type over the elements in declaration order), for cosim/model/system.py's checks and the master's
value-reference arrays; cosim/fmi/fmi3.py translates calls on those scalars into FMI 3.0 calls.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
import zipfile
from dataclasses import dataclass
from pathlib import Path

import fmpy
from fmpy.model_description import ScalarVariable

# The platform tuple of FMI 3.0 binaries this process can load (binaries/<PLATFORM>/), as fmpy
# names it: "x86_64-linux", "aarch64-linux", ...
PLATFORM = fmpy.platform_tuple

# FMI 3.0 type of each scalar type the master knows
FMI3_TYPE_OF = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean", "String": "String"}
SCALAR_TYPE_OF = {v: k for k, v in FMI3_TYPE_OF.items()}


def is_fmi3(md) -> bool:
    return str(md.fmiVersion).startswith("3")


# The interfaces the master runs an FMU through (cosim/model/integration.py chooses per instance)
CO_SIMULATION, MODEL_EXCHANGE = "CoSimulation", "ModelExchange"


def interfaces_of(md) -> list[str]:
    """The interfaces of an FMU the master can run it through (Scheduled Execution counts as
    Co-Simulation: it is stepped by the master alike)."""
    out = []
    if md.coSimulation is not None or getattr(md, "scheduledExecution", None) is not None:
        out.append(CO_SIMULATION)
    if md.modelExchange is not None:
        out.append(MODEL_EXCHANGE)
    return out


def is_scheduled(md) -> bool:
    """A Scheduled Execution FMU: the master runs it through cosim/fmi/fmi3_scheduled.py."""
    return getattr(md, "scheduledExecution", None) is not None and md.coSimulation is None


# ----------------------------------------------------------------------------------- scalar view
@dataclass(frozen=True)
class Element:
    """Where a scalar of the view lives in the FMU: a variable's value reference and element index."""

    vr: int
    index: int
    size: int  # the variable's number of elements
    type: str  # FMI 3.0 type name


def _size(variable) -> int:
    size = 1
    for d in variable.dimensions:
        if d.start is None:
            raise ValueError(f"{variable.name}: an array whose size is a structural parameter is not supported")
        size *= int(d.start)
    return size


def _starts(variable, size: int) -> list:
    start = variable.start
    if start is None:
        return [None] * size
    values = start.split() if isinstance(start, str) and variable.type != "String" else [start]
    return values * size if len(values) == 1 else values


def scalar_view(md) -> tuple[dict[str, ScalarVariable], dict[tuple[str, int], Element]]:
    """(scalar name -> fmpy ScalarVariable in FMI 2.0 terms, (scalar type, scalar vr) -> Element).

    Names: ``q[1]`` .. ``q[n]`` for an array (row-major for more dimensions: ``A[1,2]``; ``der(q[1])``
    .. for a state derivative ``der(q)``), the name itself for a scalar. Value references: per scalar
    type, 0, 1, ... over the elements in the order of the FMI 3.0 value references. Variables of
    other FMI 3.0 types (and the independent variable)
    are left out."""
    scalars, where = {}, {}
    counters = {t: 0 for t in FMI3_TYPE_OF}
    for v in sorted(md.modelVariables, key=lambda v: v.valueReference):
        if v.type not in SCALAR_TYPE_OF or v.causality == "independent":
            continue
        stype, size = SCALAR_TYPE_OF[v.type], _size(v)
        dims = [int(d.start) for d in v.dimensions]
        for k, start in enumerate(_starts(v, size)):
            name = v.name if not dims else _element_name(v.name, ",".join(str(i + 1) for i in _unravel(k, dims)))
            s = ScalarVariable(name=name, valueReference=counters[stype])
            s.type, s.causality, s.variability, s.initial = stype, v.causality, v.variability, v.initial
            s.description, s.unit, s.min, s.max, s.start = v.description, v.unit, v.min, v.max, start
            scalars[name] = s
            where[(stype, counters[stype])] = Element(v.valueReference, k, size, v.type)
            counters[stype] += 1
    return scalars, where


def _element_name(array: str, index: str) -> str:
    """``q[2]``; the element of a state derivative array ``der(q)`` is ``der(q[2])``, the name FMI 2.0
    gives it."""
    if array.startswith("der(") and array.endswith(")"):
        return f"der({array[4:-1]}[{index}])"
    return f"{array}[{index}]"


def _unravel(k: int, dims: list[int]) -> list[int]:
    out = []
    for d in reversed(dims):
        out.append(k % d)
        k //= d
    return out[::-1]


def scalar_variables(md) -> dict[str, ScalarVariable]:
    return scalar_view(md)[0]


def _parse(ftype: str, text):
    if ftype == "Float64":
        return float(text)
    if ftype == "Int32":
        return int(text)
    if ftype == "Boolean":
        return text in (True, "true", "1", 1)
    return str(text).encode()


def start_values(md) -> dict[int, list]:
    """Per value reference of a parameter or input: its elements' start values."""
    return {
        v.valueReference: [_parse(v.type, x) for x in _starts(v, _size(v))]
        for v in md.modelVariables
        if v.type in SCALAR_TYPE_OF and v.causality in ("parameter", "input") and v.start is not None
    }


# ------------------------------------------------------------------------------ input clocks (SE)
# The clock kinds (FMI 3.0 intervalVariability) the master schedules, and which the FMU tells the
# importer the intervals of with fmi3GetIntervalDecimal (the others: modelDescription.xml, or none)
PERIODIC_CLOCKS = ("constant", "fixed", "tunable")
CLOCK_KINDS = PERIODIC_CLOCKS + ("changing", "countdown", "triggered")
ASKED_CLOCKS = ("fixed", "tunable", "changing", "countdown")


@dataclass(frozen=True)
class InputClock:
    """An input clock of a Scheduled Execution FMU, as its modelDescription.xml declares it."""

    name: str
    vr: int
    kind: str  # intervalVariability
    interval: float  # [s] of modelDescription.xml (constant clocks; 0 where not given)
    shift: float  # [s] after the start time (periodic clocks)
    priority: int

    @property
    def periodic(self) -> bool:
        return self.kind in PERIODIC_CLOCKS


def _model_description_root(fmu_path):
    path = Path(fmu_path)
    if path.is_dir():
        return ET.parse(path / "modelDescription.xml").getroot()
    with zipfile.ZipFile(path) as z:
        return ET.fromstring(z.read("modelDescription.xml"))


def _input_clock(a: dict) -> InputClock:
    """One <Clock>'s attributes as a clock the master schedules; ValueError saying why not."""
    name, kind = a.get("name"), a.get("intervalVariability")
    if a.get("causality") != "input":
        raise ValueError(
            f"clock {name}: a clock of causality {a.get('causality')!r} is not scheduled (input clocks only)"
        )
    if kind not in CLOCK_KINDS:
        raise ValueError(f"clock {name}: intervalVariability {kind!r} is not one of {', '.join(CLOCK_KINDS)}")
    if "priority" not in a:
        raise ValueError(f"clock {name}: no priority, which Scheduled Execution needs to order activations")
    if kind == "constant" and "intervalDecimal" not in a:
        raise ValueError(f"clock {name}: a constant clock without intervalDecimal (fractions are not read)")
    return InputClock(
        name,
        int(a["valueReference"]),
        kind,
        float(a.get("intervalDecimal", 0.0)),
        float(a.get("shiftDecimal", 0.0)),
        int(a["priority"]),
    )


def input_clocks(fmu_path) -> list[InputClock]:
    """The input clocks of the Scheduled Execution FMU at ``fmu_path`` (its .fmu or unzipped folder),
    in priority order (fmpy reads no interval or priority, so from the XML). ValueError naming every
    clock the master cannot schedule, and why."""
    clocks, problems = [], []
    for c in _model_description_root(fmu_path).iter("Clock"):
        try:
            clocks.append(_input_clock(c.attrib))
        except ValueError as exc:
            problems.append(str(exc))
    if not clocks and not problems:
        problems.append("a Scheduled Execution FMU without input clocks has nothing to schedule")
    if problems:
        raise ValueError("; ".join(problems))
    return sorted(clocks, key=lambda c: c.priority)


# ------------------------------------------------------------------- what the master cannot run
# Found when a system file is loaded (cosim/model/system.py), each named in its one-pass error list,
# so that nothing the master does not support ends in a traceback once the run has started.
FMI_VERSIONS = ("2.", "3.")  # the FMI versions the master runs


def version_problem(md) -> str | None:
    """Why the master cannot run an FMU of this FMI version (FMI 1.0, ...), or None."""
    version = str(md.fmiVersion)
    if version.startswith(FMI_VERSIONS):
        return None
    return f"FMI {version}: the master runs FMI 2.0 and 3.0 FMUs only (fmpy's simulate_fmu runs FMI 1.0)"


def binary_path(md, interface: str) -> str:
    """The path inside the FMU of the binary this process loads for ``interface`` (CO_SIMULATION,
    which for a Scheduled Execution FMU is its scheduled interface, or MODEL_EXCHANGE)."""
    if interface == MODEL_EXCHANGE:
        identifier = md.modelExchange.modelIdentifier
    else:
        identifier = (md.coSimulation or md.scheduledExecution).modelIdentifier
    platform = PLATFORM if is_fmi3(md) else fmpy.platform  # FMI 3.0: x86_64-linux; FMI 2.0: linux64
    return f"binaries/{platform}/{identifier}{fmpy.sharedLibraryExtension}"


def binary_problem(names: list[str], md, interface: str) -> str | None:
    """Why the FMU (the file names in its zip: ``names``) has no binary for this platform, or None."""
    wanted = binary_path(md, interface)
    if wanted in names:
        return None
    platforms = sorted({n.split("/")[1] for n in names if n.startswith("binaries/") and n.count("/") >= 2})
    sources = any(n.startswith("sources/") and n.endswith(".c") for n in names)
    have = f"it has binaries for {', '.join(platforms)}" if platforms else "it has no binaries"
    return (
        f"no binary for this platform ({wanted} is missing; {have}"
        + ("; it ships C sources, which the master does not compile" if sources else "")
        + ")"
    )


def variable_problem(md, name: str) -> str | None:
    """Why ``name`` (a scalar name of the master's view, ``q[2]`` for an element) is not in the
    view although the FMU has such a variable: of an FMI 3.0 type the master does not handle yet
    (Float32, Int8 .., Binary, Clock), or None (no such variable at all)."""
    base = name.split("[", 1)[0]
    for v in md.modelVariables:
        if v.name in (name, base) and v.type not in SCALAR_TYPE_OF and v.causality != "independent":
            known = ", ".join(SCALAR_TYPE_OF)
            return f"{v.name!r} is an FMI 3.0 {v.type} variable: the master does not handle {v.type} yet (only {known})"
    return None
