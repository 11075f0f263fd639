"""SSP 2.0 export of a system of FMI 3.0 FMUs, beside the SSP 1.0 one (ssp.py writes both files
from one skeleton; this module is what SSP 2.0 writes differently):

    python -m cosim.interop.ssp draw_m results/draw_m.ssp --ssp 2.0   (every FMU FMI 3.0)
    cosim.interop.ssp.export_ssp(system, path, writer=cosim.interop.ssp2.SSP2)

- a connector per FMI 3.0 variable, of its own type (``ssc:Float64``, ``ssc:Int32``, ...) and,
  for an array, its sizes as ``ssc:Dimension size=".."`` (SSP 2.0's array connectors): ``q``,
  not ``q[1]`` .. ``q[3]``;
- a parameter value per variable, an array's as SSV 2.0's list in row-major order, the elements
  the system does not set at their FMU start values (what the FMU would take anyway);
- a connection between two whole arrays element for element as one connection of the arrays;
  any other element's as one with ``startIndices`` / ``endIndices``: the element's indices,
  1-based as FMI 3.0's structured names (SSP 2.0 leaves the base to the FMI one).

SSP 2.0 keeps SSP 1.0's namespaces; the root says version="2.0". The steps and annotations are
those of the SSP 1.0 export.
"""

from __future__ import annotations

from ..fmi.description import dimensions, is_fmi3
from .ssp_common import SspError, Writer, _sub, value_text

TYPES = {"Float64", "Float32", "Int8", "UInt8", "Int16", "UInt16", "Int32", "UInt32", "Int64", "UInt64"}
TYPES |= {"Boolean", "String"}
KIND = {"structuralParameter": "parameter"}  # a size is set like any parameter before it is used


def split_element(name: str) -> tuple[str, str | None]:
    """("q", "2") for "q[2]", ("A", "1 2") for "A[1,2]", (name, None) for a scalar."""
    if name.endswith("]") and "[" in name:
        base, index = name[:-1].split("[", 1)
        return base, " ".join(index.split(","))
    return name, None


def _variables(inst):
    """(FMI 3.0 variable, its scalar names in the master's view) of an instance's FMU."""
    md = inst.fmu.md
    if not is_fmi3(md):
        raise SspError(f"{inst.name}: {inst.fmu.path.name} is FMI {md.fmiVersion}; the SSP 2.0 export is for FMI 3.0")
    for v in md.modelVariables:
        if v.causality == "independent" or v.type == "Clock":
            continue
        yield v, inst.fmu.expand(v.name)


def _type(v, what: str) -> str:
    if v.type not in TYPES:
        raise SspError(f"{what}: type {v.type} has no SSP 2.0 mapping here")
    return v.type


def _connectors(comp, inst, used: set[str], units: dict) -> None:
    connectors = _sub(comp, "ssd", "Connectors")
    for v, scalars in _variables(inst):
        if not used.intersection(scalars):
            continue
        conn = _sub(connectors, "ssd", "Connector", name=v.name, kind=KIND.get(v.causality, v.causality))
        if v.description:
            conn.set("description", v.description)
        typed = _sub(conn, "ssc", _type(v, f"{inst.name}.{v.name}"))
        if v.type.startswith("Float") and v.unit:
            typed.set("unit", v.unit)
            units.setdefault(v.unit, inst.fmu)
        for size in dimensions(inst.fmu.md, v, inst.fmu.structural):
            _sub(conn, "ssc", "Dimension", size=size)


def _instance_values(inst, prefix: str = "") -> list[tuple[str, str, dict]]:
    out = []
    for v, scalars in _variables(inst):
        given = [s for s in scalars if s in inst.parameters]
        if not given:
            continue
        values = [inst.parameters.get(s, inst.fmu.variables[s].start) for s in scalars]
        if any(x is None for x in values):
            raise SspError(f"{inst.name}.{v.name}: an element without a start value; SSV 2.0 sets the whole array")
        tag = _type(v, f"{inst.name}.{v.name}")
        typed = [float(x) if tag.startswith("Float") else x for x in values]
        attrs = {"value": " ".join(value_text(x) for x in typed)}
        if tag.startswith("Float") and v.unit:
            attrs["unit"] = v.unit
        out.append((prefix + v.name, tag, attrs))
    return out


def _shape(system, inst: str, name: str) -> list[int]:
    fmu = system.instances[inst].fmu
    variable = next(v for v in fmu.md.modelVariables if v.name == name)
    return dimensions(fmu.md, variable, fmu.structural)


def _connections(conns, system) -> None:
    """Whole arrays wired element for element as one connection; every other element alone."""
    groups: dict[tuple, list] = {}
    for c in system.connections:
        (sb, si), (db, di) = split_element(c.src_var), split_element(c.dst_var)
        groups.setdefault((c.src, sb, c.dst, db), []).append((c, si, di))
    for (src, sb, dst, db), items in groups.items():
        whole_src = system.instances[src].fmu.expand(sb)
        whole_dst = system.instances[dst].fmu.expand(db)
        if (
            len(items) > 1
            and [c.src_var for c, _, _ in items] == whole_src
            and [c.dst_var for c, _, _ in items] == whole_dst
            and _shape(system, src, sb) == _shape(system, dst, db)
        ):
            _sub(conns, "ssd", "Connection", startElement=src, startConnector=sb, endElement=dst, endConnector=db)
            continue
        for _, si, di in items:
            el = _sub(conns, "ssd", "Connection", startElement=src, startConnector=sb, endElement=dst, endConnector=db)
            if si is not None:
                el.set("startIndices", si)
            if di is not None:
                el.set("endIndices", di)


SSP2 = Writer("2.0", _connectors, _instance_values, _connections)
