#!/usr/bin/env python3
"""Export a co-simulated system as an SSP 1.0 package, from the same description the master runs.

    python -m cosim.interop.ssp draw_m results/draw_m.ssp   (a name in cosim/mrobot/systems/ or a .toml path)
    cosim.interop.ssp.export_ssp(system, path)              (a cosim.model.system.System)

The ``.ssp`` is a zip with ``SystemStructure.ssd`` and every FMU under ``resources/``. The SSD holds:

- one ``ssd:Component`` per instance (several instances of one FMU share its file), with a
  connector (type and unit, so a tool can check and convert) for each connected input and output
  and each bound parameter, nothing else;
- the parameter and start values in inline ``ssv:ParameterSet``s all named PARAMETER_SET: one on
  the system with every instance's values as "instance.variable" (SSP's dotted names; fmpy's
  simulate_ssp and OMSimulator apply it), and each instance's own on its component (libcosim and
  Ecos read them there, Ecos joining the sets of one name into one), so a tool that applies a set
  by name gets every instance's values;
- each instance's communication step as the Open Simulation Platform annotation libcosim and Ecos
  read, ``<ssc:Annotation type="com.opensimulationplatform"><osp:StepSizeHint value="..."/>``, and the
  base step in ``DefaultExperiment`` as ``<osp:Algorithm><osp:FixedStepAlgorithm baseStepSize=".."/>``
  (libcosim's ssp_parser.cpp matches these element names with their prefixes, so the prefixes
  ``ssd``, ``ssc``, ``ssv`` and ``osp`` are fixed here); the same base step for OMSimulator, whose
  importer takes the master from its own system annotation (``org.openmodelica``,
  ``oms:FixedStepMaster``);
- the connections, element by element (``q[1]`` ... as in the FMUs).

FMI 3.0 FMUs: SSP 1.0 predates FMI 3.0 and knows neither its array variables nor its type names;
SSP 2.0 adds array connectors (``<ssc:Dimension>``) and element-wise connections
(``startIndices``). This export writes SSP 1.0 (what libcosim, Ecos and fmpy read) by one
convention: an FMI 3.0 array ``q`` of n elements is n scalar connectors ``q[1]`` .. ``q[n]``, the
1-based structured names (FMI 3.0 section 2.4.7.2 leaves the base open) that the FMI 2.0 FMU of
the same model gives its elements and that the system files use, and a connector's type is the
SSP 1.0 one of the scalar (``ssc:Real`` for Float64, ``ssc:Integer`` for Int32, which SSP 2.0
defines as the same types). So one SSD describes the system with either FMI version of its FMUs,
and parameter values name elements (``arm.q0[2]``) alike; the connectors are those of
``cosim.fmi.description.scalar_view``.

Annotations come beside the standard content, never instead of it: a tool that knows none of
them still finds the components, wiring and values. SSP has no notion of a master algorithm: what
the file fixes is the system (parts, wiring, values, rates). libcosim runs it with its fixed-step
Jacobi scheme and zero-order hold, which is the project master with ``algorithm = "jacobi"`` and
``extrapolation = "zoh"``; the tests compare them.

``validate(path)`` checks the SSD against the SSP 1.0 schema fmpy ships (fmpy/ssp/schema), each
inline ParameterSet against the SSV schema (XSD 1.0 can only check it laxly inside the SSD), that
every referenced FMU is in the archive, and that connections and parameter values name connectors
of the right kind.
"""

from __future__ import annotations

import argparse
import math
import sys
import zipfile
from functools import reduce
from pathlib import Path

from lxml import etree

from .ssp2 import SSP2
from .ssp_archive import SSD_NAME
from .ssp_common import MROBOT_TYPE, NANO, NS, OMS_TYPE, OSP_TYPE, SspError, Writer, _num, _q, _sub, value_text

# The one name of every parameter set in the file: a tool that applies sets by name (libcosim,
# Ecos) gets every instance's values by naming this one.
PARAMETER_SET = "parameters"


def libcosim_seconds(seconds: float, what: str) -> tuple[float, int]:
    """(value to write, nanoseconds libcosim will use) for a time in seconds.

    libcosim converts a double to integer nanoseconds by truncation (cosim::to_duration is a
    std::chrono::duration_cast), so 3e-4 s could become 299999 ns. The value written is the double
    nearest ns/1e9 nudged up until truncation gives exactly ns; a time that is not a whole number of
    nanoseconds is refused rather than run at a slightly different rate than the master's."""
    exact = seconds * NANO
    ns = round(exact)
    if ns < 1 or abs(exact - ns) > 1e-3:
        raise SspError(f"{what} = {seconds!r} s is not a whole number of nanoseconds")
    x = ns / NANO
    while int(x * NANO) < ns:
        x = math.nextafter(x, math.inf)
    return x, int(ns)


def step_plan(system) -> tuple[float, dict[str, float]]:
    """(base step, {instance: step}) in seconds: the base step is the greatest common divisor of
    the instance steps, so libcosim's decimation factor for every instance is a whole number and
    no base step is spent with nobody stepping."""
    steps = {name: system.step_size(name) for name in system.instances}
    ticks = [inst.step_ticks for inst in system.instances.values()]
    base, base_ns = libcosim_seconds(reduce(math.gcd, ticks) * system.base_tick, "base step")
    for name, step in steps.items():
        steps[name], ns = libcosim_seconds(step, f"{name} step")
        if ns % base_ns:
            raise SspError(f"{name}: step {step!r} s is not a whole multiple of the base step {base!r} s")
    return base, steps


def _type_attrs(var, value=None) -> tuple[str, dict]:
    """(type element name, attributes) of <ssc:Real unit=".."/> (connector) or <ssv:Real value=".."/>
    (parameter) for an FMU variable of the master's scalar view."""
    if var.type not in ("Real", "Integer", "Boolean", "String"):
        raise SspError(f"{var.name}: type {var.type} has no SSP mapping here")
    attrs = {}
    if value is not None:
        attrs["value"] = value_text(float(value) if var.type == "Real" else value)
    if var.type == "Real" and var.unit:
        attrs["unit"] = var.unit
    return var.type, attrs


def _type_element(parent, prefix: str, var, value=None):
    tag, attrs = _type_attrs(var, value)
    return _sub(parent, prefix, tag, **attrs)


def _used_variables(system, name: str) -> set[str]:
    """The variables of instance ``name`` that the SSD talks about: connected inputs and outputs and
    bound parameters (or input start values). Nothing else gets a connector: a tool that sets every
    input connector each step would hold an unconnected input at 0, and some refuse connector types
    they cannot exchange (the supervisor's String path_file), so the file shows only what is wired
    or set."""
    used = set(system.instances[name].parameters)
    for c in system.connections:
        if c.src == name:
            used.add(c.src_var)
        if c.dst == name:
            used.add(c.dst_var)
    return used


def _connectors(comp, fmu, used: set[str], units: dict) -> None:
    """A connector (type and unit, so a tool can check and convert) for every used variable (of an
    FMI 3.0 FMU: every used array element, see the module doc), in the FMU's order: SSP binds
    parameter values to connectors of kind "parameter" (libcosim and Ecos go
    by variable name either way; fmpy and OMSimulator need them)."""
    connectors = _sub(comp, "ssd", "Connectors")
    for var in fmu.variables.values():
        if var.name not in used:
            continue
        conn = _sub(connectors, "ssd", "Connector", name=var.name, kind=var.causality)
        if var.description:
            conn.set("description", var.description)
        _type_element(conn, "ssc", var)
        if var.type == "Real" and var.unit:
            units.setdefault(var.unit, fmu)


def _parameter_set(parent, values: list[tuple[str, str, dict]], version: str = "1.0") -> None:
    """An inline ParameterBindings/ParameterBinding/ParameterValues/ssv:ParameterSet named
    PARAMETER_SET holding ``values`` [(parameter name, type element name, its attributes)]."""
    bindings = _sub(parent, "ssd", "ParameterBindings")
    binding = _sub(bindings, "ssd", "ParameterBinding")
    pset = _sub(_sub(binding, "ssd", "ParameterValues"), "ssv", "ParameterSet", version=version, name=PARAMETER_SET)
    params = _sub(pset, "ssv", "Parameters")
    for name, tag, attrs in values:
        _sub(_sub(params, "ssv", "Parameter", name=name), "ssv", tag, **attrs)


def _instance_values(inst, prefix: str = "") -> list[tuple[str, str, dict]]:
    return [(prefix + name, *_type_attrs(inst.fmu.variables[name], value)) for name, value in inst.parameters.items()]


def _scalar_connections(conns, system) -> None:
    for c in system.connections:
        _sub(
            conns,
            "ssd",
            "Connection",
            startElement=c.src,
            startConnector=c.src_var,
            endElement=c.dst,
            endConnector=c.dst_var,
        )


def _scalar_connectors(comp, inst, used: set[str], units: dict) -> None:
    _connectors(comp, inst.fmu, used, units)


SSP1 = Writer("1.0", _scalar_connectors, _instance_values, _scalar_connections)


def _system_parameter_set(sys_el, system, writer: Writer = SSP1) -> None:
    """Every instance's values in one set on the system, named "instance.variable" (SSP's dotted
    names for the connectors of a system's elements): what fmpy's simulate_ssp and OMSimulator
    apply. The same values, under the same set name, are bound on each component too, which is
    where libcosim and Ecos read them; a tool that reads both sets the same value twice."""
    values = [v for inst in system.instances.values() for v in writer.instance_values(inst, f"{inst.name}.")]
    if values:
        _parameter_set(sys_el, values, writer.version)


def _oms_master_annotation(sys_el, base: float) -> None:
    """OMSimulator's own description of how to run the system, which its importer reads from the
    system: a weakly coupled system under its fixed-step master ("oms-ma") at the base step."""
    ann = _sub(_sub(sys_el, "ssd", "Annotations"), "ssc", "Annotation", type=OMS_TYPE)
    info = _sub(_sub(ann, "oms", "Annotations"), "oms", "SimulationInformation")
    _sub(info, "oms", "FixedStepMaster", description="oms-ma", stepSize=_num(base), relativeTolerance="0.0001")


def _step_annotation(parent, step: float) -> None:
    annotations = _sub(parent, "ssd", "Annotations")
    ann = _sub(annotations, "ssc", "Annotation", type=OSP_TYPE)
    _sub(ann, "osp", "StepSizeHint", value=_num(step))


def _units(root, units: dict) -> None:
    """ssd:Units for every unit a connector names, from the FMU's own unit definitions."""
    if not units:
        return
    el = _sub(root, "ssd", "Units")
    for name in sorted(units):
        unit = next((u for u in units[name].md.unitDefinitions if u.name == name), None)
        u = _sub(el, "ssc", "Unit", name=name)
        base = unit.baseUnit if unit is not None else None
        attrs = {}
        if base is not None:
            for key in ("kg", "m", "s", "A", "K", "mol", "cd", "rad"):
                if getattr(base, key):
                    attrs[key] = str(getattr(base, key))
            if base.factor != 1.0:
                attrs["factor"] = _num(base.factor)
            if base.offset != 0.0:
                attrs["offset"] = _num(base.offset)
        _sub(u, "ssc", "BaseUnit", **attrs)


# What the export writes each instance's step in. "osp": the Open Simulation Platform annotation
# inside each ssd:Component, the one place libcosim and Ecos read a component's step from (their
# ssp_parser: ssd:Component/ssd:Annotations/ssc:Annotation/osp:StepSizeHint). "omsimulator": no
# annotation inside a component, which OMSimulator 3.0 refuses there (ComponentFMUCS.cpp accepts
# only ssd:Connectors, ssd:ElementGeometry and ssd:ParameterBindings in an ssd:Component); its
# fixed-step master then steps every component at the system's oms:FixedStepMaster stepSize, the
# base step, which both files carry. SSP 1.0 has no other place both tools read, hence two flavours.
FLAVOURS = ("osp", "omsimulator")


def build_ssd(system, flavour: str = "osp", writer: Writer = SSP1) -> tuple[bytes, dict[str, Path]]:
    """The SystemStructure.ssd text and {resource path in the archive: FMU file}."""
    if flavour not in FLAVOURS:
        raise SspError(f"SSP flavour {flavour!r} is not one of {', '.join(FLAVOURS)}")
    base, steps = step_plan(system)
    root = etree.Element(_q("ssd", "SystemStructureDescription"), nsmap=NS, version=writer.version, name=system.name)
    if system.description:
        root.set("description", system.description)
    root.set("generationTool", "MRobot cosim/interop/ssp.py")
    sys_el = _sub(root, "ssd", "System", name=system.name)
    _system_parameter_set(sys_el, system, writer)
    elements = _sub(sys_el, "ssd", "Elements")
    resources: dict[str, Path] = {}
    units: dict = {}
    for name, inst in system.instances.items():
        source = f"resources/{inst.fmu.path.name}"
        if resources.setdefault(source, inst.fmu.path) != inst.fmu.path:
            raise SspError(f"two different FMUs are named {inst.fmu.path.name}")
        comp = _sub(elements, "ssd", "Component", name=name, type="application/x-fmu-sharedlibrary", source=source)
        writer.connectors(comp, inst, _used_variables(system, name), units)
        if inst.parameters:
            _parameter_set(comp, writer.instance_values(inst), writer.version)
        if flavour == "osp":
            _step_annotation(comp, steps[name])
    if system.connections:
        writer.connections(_sub(sys_el, "ssd", "Connections"), system)
    _oms_master_annotation(sys_el, base)
    _units(root, units)
    stop, _ = libcosim_seconds(system.stop_time, "stop_time")
    exp = _sub(root, "ssd", "DefaultExperiment", startTime=_num(system.start_time), stopTime=_num(stop))
    annotations = _sub(exp, "ssd", "Annotations")
    ann = _sub(annotations, "ssc", "Annotation", type=OSP_TYPE)
    _sub(_sub(ann, "osp", "Algorithm"), "osp", "FixedStepAlgorithm", baseStepSize=_num(base))
    # Tools ignore annotation types they do not know; this one tells a reader that libcosim's
    # Jacobi scheme equals the project master only when the master also ran Jacobi with ZOH.
    ann = _sub(annotations, "ssc", "Annotation", type=MROBOT_TYPE)
    master = _sub(
        ann,
        "mrobot",
        "Master",
        algorithm=system.algorithm,
        extrapolation=system.extrapolation,
        baseTick=_num(system.base_tick),
    )
    if system.order:  # an explicit Gauss-Seidel order, so the importer (ssp_read.py) runs the same
        master.set("order", " ".join(system.order))
    text = etree.tostring(root, xml_declaration=True, encoding="UTF-8", pretty_print=True)
    return text, resources


def writer_for(version: str) -> Writer:
    """The Writer of SSP ``version`` ("1.0" or "2.0")."""
    if version == "2.0":
        return SSP2
    if version != "1.0":
        raise SspError(f"SSP version {version!r} is not 1.0 or 2.0")
    return SSP1


def export_ssp(system, path, flavour: str = "osp", writer: Writer = SSP1) -> Path:
    """Write ``system`` (a cosim.model.system.System) as an .ssp archive at ``path``; returns the path.
    ``flavour``: where each instance's step goes (FLAVOURS); ``writer``: the SSP version (SSP1, or
    ssp2.SSP2 for FMI 3.0 systems). Written to a temporary name first, so a reader never sees a
    half-written archive."""
    path = Path(path)
    ssd, resources = build_ssd(system, flavour, writer)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".part")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr(SSD_NAME, ssd)
        for arcname, fmu in sorted(resources.items()):
            z.write(fmu, arcname)
    tmp.replace(path)
    return path


# ------------------------------------------------------------------------------------ reading back
def _read_ssd(path: Path) -> bytes:
    path = Path(path)
    if path.is_dir():
        return (path / SSD_NAME).read_bytes()
    if path.suffix == ".ssd":
        return path.read_bytes()
    with zipfile.ZipFile(path) as z:
        return z.read(SSD_NAME)


def read_base_step(path) -> float | None:
    """The OSP FixedStepAlgorithm baseStepSize of an .ssp/.ssd, or None when it declares none."""
    root = etree.fromstring(_read_ssd(path))
    el = root.find("ssd:DefaultExperiment/ssd:Annotations/ssc:Annotation/osp:Algorithm/osp:FixedStepAlgorithm", NS)
    return float(el.get("baseStepSize")) if el is not None else None


def read_step_hints(path) -> dict[str, float]:
    """{component: OSP StepSizeHint} of an .ssp/.ssd, for the components that declare one."""
    root = etree.fromstring(_read_ssd(path))
    hints = {}
    for comp in root.iterfind(".//ssd:Component", NS):
        el = comp.find("ssd:Annotations/ssc:Annotation/osp:StepSizeHint", NS)
        if el is not None:
            hints[comp.get("name")] = float(el.get("value"))
    return hints


def read_parameter_set_names(path) -> set[str]:
    """The names of all parameter sets bound in an .ssp/.ssd (one, PARAMETER_SET, in our exports)."""
    return _parameter_set_names(etree.fromstring(_read_ssd(path)))


def _parameter_set_names(root) -> set[str]:
    return {p.get("name") for p in root.iterfind(".//ssd:ParameterValues/ssv:ParameterSet", NS)}


def read_experiment(path) -> dict:
    """What a runner needs from an .ssp without loading FMUs: stop time (or None) and every
    component's output connectors {component: [names]} of type Real or Integer."""
    root = etree.fromstring(_read_ssd(path))
    exp = root.find("ssd:DefaultExperiment", NS)
    stop = exp.get("stopTime") if exp is not None else None
    outputs = {}
    for comp in root.iterfind(".//ssd:Component", NS):
        outputs[comp.get("name")] = [
            c.get("name")
            for c in comp.iterfind("ssd:Connectors/ssd:Connector", NS)
            if c.get("kind") == "output"
            and (c.find("ssc:Real", NS) is not None or c.find("ssc:Integer", NS) is not None)
        ]
    return {"stop_time": float(stop) if stop is not None else None, "outputs": outputs}


def _schema(name: str) -> etree.XMLSchema:
    import fmpy

    return etree.XMLSchema(file=str(Path(fmpy.__file__).parent / "ssp" / "schema" / name))


def _system_connector_kinds(root) -> dict[str, str]:
    return {c.get("name"): c.get("kind") for c in root.iterfind("ssd:System/ssd:Connectors/ssd:Connector", NS)}


def _system_parameter_problems(root, connectors: dict) -> list[str]:
    """The system's "component.variable" values must name a parameter or input connector, and all
    parameter sets one name: a tool applying a set by name would otherwise miss the others."""
    problems = []
    sys_el = root.find("ssd:System", NS)
    for p in sys_el.iterfind("ssd:ParameterBindings/ssd:ParameterBinding/ssd:ParameterValues//ssv:Parameter", NS):
        if _system_connector_kinds(root).get(p.get("name")) in ("parameter", "input"):  # a system connector's
            continue
        comp, _, var = p.get("name").partition(".")
        if connectors.get(comp, {}).get(var) not in ("parameter", "input"):
            problems.append(
                f"system parameter value {p.get('name')}: no parameter or input connector {var!r} "
                f"on a component {comp!r}"
            )
    names = _parameter_set_names(root)
    if len(names) > 1:
        problems.append(f"parameter sets named {sorted(names)}: a tool that applies one set by name gets only part")
    return problems


def validate(path) -> list[str]:
    """Problems with an .ssp (empty when valid): SSP 1.0 schema of the SSD, SSV schema of each inline
    parameter set, every component source present in the archive, connections from an output to an
    input connector, parameter values only for parameter or input connectors (the system's by
    "component.variable"), every parameter set under one name."""
    problems = []
    root = etree.fromstring(_read_ssd(path))
    if root.get("version") == "1.0":  # fmpy ships the SSP 1.0 schemas only: a 2.0 file gets the checks below
        ssd_schema = _schema("SystemStructureDescription.xsd")
        if not ssd_schema.validate(root):
            problems += [f"{SSD_NAME} line {e.line}: {e.message}" for e in ssd_schema.error_log]
        ssv_schema = _schema("SystemStructureParameterValues.xsd")
        for pset in root.iterfind(".//ssd:ParameterValues/ssv:ParameterSet", NS):
            if not ssv_schema.validate(etree.ElementTree(pset)):
                problems += [f"ParameterSet {pset.get('name')}: {e.message}" for e in ssv_schema.error_log]
    names = set()
    if Path(path).suffix == ".ssp":
        with zipfile.ZipFile(path) as z:
            names = set(z.namelist())
    # "" is the system itself: inside it, its input and parameter connectors are sources and its
    # output connectors sinks (OMSimulator binds .ssv values on the system through them)
    inside = {"input": "output", "parameter": "output", "output": "input"}
    connectors = {"": {name: inside.get(kind, kind) for name, kind in _system_connector_kinds(root).items()}}
    for comp in root.iterfind(".//ssd:Component", NS):
        if names and comp.get("source") not in names:
            problems.append(f"component {comp.get('name')}: source {comp.get('source')} is not in the archive")
        own = {c.get("name"): c.get("kind") for c in comp.iterfind("ssd:Connectors/ssd:Connector", NS)}
        connectors[comp.get("name")] = own
        for p in comp.iterfind("ssd:ParameterBindings/ssd:ParameterBinding/ssd:ParameterValues//ssv:Parameter", NS):
            if own.get(p.get("name")) not in ("parameter", "input"):
                problems.append(
                    f"component {comp.get('name')}: parameter value for {p.get('name')}, "
                    "which is not a parameter or input connector"
                )
    problems += _system_parameter_problems(root, connectors)
    for c in root.iterfind(".//ssd:Connection", NS):
        ends = {end: (c.get(f"{end}Element") or "", c.get(f"{end}Connector")) for end in ("start", "end")}
        # a system parameter connector may set a component's parameter: a value, not a signal
        from_system = _system_connector_kinds(root).get(ends["start"][1]) if not ends["start"][0] else None
        allowed = {"start": ("output",), "end": ("input", "parameter") if from_system == "parameter" else ("input",)}
        for end, (el, conn) in ends.items():
            if connectors.get(el, {}).get(conn) not in allowed[end]:
                names = {e: f"{el_ or '(system)'}.{conn_}" for e, (el_, conn_) in ends.items()}
                problems.append(
                    f"connection {names['start']} -> {names['end']}: {names[end]} is not an "
                    f"{' or '.join(allowed[end])} connector"
                )
    return problems


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("system", help="system name in cosim/mrobot/systems/ or path to a system .toml")
    ap.add_argument("out", type=Path, help="the .ssp file to write")
    ap.add_argument(
        "--flavour",
        choices=FLAVOURS,
        default="osp",
        help="osp (default): each component's step as the OSP annotation libcosim and Ecos read; "
        "omsimulator: no annotation inside components (OMSimulator's command line refuses them), every "
        "component at the base step of oms:FixedStepMaster",
    )
    ap.add_argument(
        "--ssp",
        choices=["1.0", "2.0"],
        default="1.0",
        help="SSP version: 1.0 (default; FMI 2.0 and 3.0 FMUs, arrays element by element) or 2.0 "
        "(FMI 3.0 FMUs, arrays as SSP 2.0 array connectors; cosim/interop/ssp2.py)",
    )
    args = ap.parse_args(argv)
    from cosim.model.system import SystemFileError, load_named_system

    try:
        system = load_named_system(args.system)
        path = export_ssp(system, args.out, args.flavour, writer_for(args.ssp))
    except (SystemFileError, SspError) as exc:
        print(f"ssp: {exc}", file=sys.stderr)
        return 2
    problems = validate(path)
    for p in problems:
        print(f"ssp: invalid: {p}", file=sys.stderr)
    print(f"wrote {path} ({len(system.instances)} components, {len(system.connections)} connections)")
    base, steps = step_plan(system)
    if args.flavour == "omsimulator" and any(step != base for step in steps.values()):
        print(
            f"note: OMSimulator steps every component at the base step {base!r} s; "
            + ", ".join(f"{n} ({s!r} s)" for n, s in steps.items() if s != base)
            + " step more often there than in the system"
        )
    if (system.algorithm, system.extrapolation) != ("jacobi", "zoh"):
        print(
            f"note: the system runs {system.algorithm} with {system.extrapolation} in the project master; "
            "SSP tools such as libcosim run fixed-step Jacobi with zero-order hold"
        )
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
