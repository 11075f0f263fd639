"""Run an SSP package: read it into the description a system file gives (a plain dict in the form
of the TOML, cosim/model/system.py) and build the System from that, so ``--set``, ``--step`` and
every other override work on an SSP as on a TOML file and the same validation runs.

    system = load_ssp("draw_m.ssp", overrides)       # python cosim/run.py draw_m.ssp

What is read (SSP 1.0, and SSP 2.0 where its FMI 3.0 components are concerned):

- ``ssd:Component`` of type application/x-fmu-sharedlibrary: one instance each, its FMU unpacked
  from the package (cosim/interop/ssp_archive.py checks every entry first); its connectors;
- ``ssd:Connection`` between components: a connection; from a system input or parameter
  connector into a component's: that input's value, from the system's parameter values (inside
  the system its input is a source); from a component into a system output connector: recorded;
- parameter values, inline (``ssv:ParameterSet``) and in ``.ssv`` files, on the system
  ("component.connector", or a system connector's name) and on components, with a binding's
  ``prefix`` and parameter mappings (``ssm:ParameterMapping``, inline or ``.ssm``, plain or with
  a linear transformation); a Real value in another unit than its connector is converted;
- units (``ssc:Unit`` with factor and offset): a connection's two ends are compared and the pair
  is kept as data on the System (``connection_units``); ends of different dimensions are refused;
- ``ssd:DefaultExperiment`` start and stop; steps from the Open Simulation Platform annotations
  (``osp:StepSizeHint`` per component, ``osp:FixedStepAlgorithm baseStepSize``) and OMSimulator's
  (``oms:SimulationInformation`` / ``oms:FixedStepMaster stepSize``), and our own export's
  ``mrobot:Master`` (algorithm, extrapolation, base tick), so our SSP runs as its TOML file does.

Leniency where a known tool deviates, each applied one noted in the run's summary: OMSimulator 3.0
writes ``version="2.0"`` on SSP 1.0 content, ``<ssc:BaseUnit/>`` with no exponent for ``m``
(the FMU's own definition of that unit is used), and binds ``.ssv`` files on the system through
system connectors. Everything else that is not understood is a problem in the one-pass list
(file, element, why); nothing is skipped without a word.
"""

from __future__ import annotations

import math
from functools import reduce
from pathlib import Path

from ..model.system import SystemFileError, system_from_description
from . import ssp_units
from .ssp_archive import SspMissingEntry, SspPackage, SspPackageError
from .ssp_common import MROBOT_TYPE, NANO, NS, OMS_TYPE, OSP_TYPE
from .ssp_parameters import assign, assign_system_value, binding_values, in_connector_unit
from .ssp_reading import (
    FMU_TYPE,
    INTEGER_TYPES,
    PRESENTATION,
    REAL_TYPES,
    Reading,
    child,
    children,
    grandchildren,
    local,
)


# ------------------------------------------------------------------------------------- the entry
def load_ssp(path, overrides: dict | None = None, unpack_dir=None):
    """The System of an SSP package (a .ssp, a folder with SystemStructure.ssd, or an .ssd), its
    FMUs unpacked into ``unpack_dir`` (default: a temporary folder removed when the process ends);
    SystemFileError listing every problem, the package's among them."""
    path = Path(path)
    try:
        package = SspPackage.open(path)
    except SspPackageError as exc:
        raise SystemFileError(path, [str(exc)]) from None
    try:
        reading = Reading(package, Path(unpack_dir) if unpack_dir is not None else None)
        try:
            raw = _description(reading, overrides or {})
        except SspPackageError as exc:
            raise SystemFileError(path, [*reading.problems, str(exc)]) from None
    finally:
        package.close()
    if raw is None:
        raise SystemFileError(path, reading.problems)
    connection_units = raw.pop("_connection_units")
    system = system_from_description(raw, path, overrides, tuple(reading.problems), tuple(reading.notes))
    system.connection_units = connection_units
    return system


def _description(r: Reading, overrides: dict) -> dict | None:
    ssd = r.package.ssd_name
    root = r.package.xml(ssd)
    if root.tag != f"{{{NS['ssd']}}}SystemStructureDescription":
        r.problem(ssd, f"<{root.tag}>", f"not an SSP system structure description (namespace {NS['ssd']})")
        return None
    _check_version(r, root)
    for el in children(root):
        if local(el) not in {"System", "Units", "DefaultExperiment", "Annotations", "Enumerations"}:
            r.problem(ssd, f"ssd:{local(el)}", "not supported by this importer")
        if local(el) == "Enumerations":
            r.problem(ssd, "ssd:Enumerations", "enumeration definitions in the SSD are not supported")
    for unit in grandchildren(root, "Units", "Unit"):
        if (definition := r.unit(ssd, unit)) is not None:
            r.units[unit.get("name")] = definition
    system = child(root, "System")
    if system is None:
        r.problem(ssd, "ssd:SystemStructureDescription", "has no ssd:System")
        return None
    raw: dict = {"name": root.get("name") or system.get("name") or Path(r.package.origin).stem}
    if root.get("description"):
        raw["description"] = root.get("description")
    master = _annotations(r, ssd, system, root)
    instances = _components(r, ssd, system, master, overrides)
    _system_connectors(r, ssd, system)
    for binding in grandchildren(system, "ParameterBindings", "ParameterBinding"):
        for name, value in binding_values(r, ssd, "ssd:System", binding):
            assign_system_value(r, ssd, name, value)
    connections, record, units = _connections(r, ssd, system)
    _unpack_fmus(r, instances)
    _complete_units(r, [Path(i["fmu"]) for i in instances if "fmu" in i])
    for inst in instances:
        values = r.values.get(inst["name"], {})
        if values:
            inst["parameters"] = {
                conn: in_connector_unit(r, ssd, f"{inst['name']}.{conn}", value, r.connectors[inst["name"]].get(conn))
                for conn, value in values.items()
            }
    raw["instance"] = instances
    raw["connection"] = connections
    if record:
        raw["record"] = {"variables": record}
    _experiment(r, ssd, root, raw)
    raw.update({k: master[k] for k in ("algorithm", "extrapolation", "order") if k in master})
    raw["base_tick"] = master.get("base_tick") or _base_tick(instances, overrides)
    raw["_connection_units"] = units
    return raw


def _complete_units(r: Reading, fmus: list[Path]) -> None:
    """An ssc:Unit with an empty BaseUnit (OMSimulator 3.0 writes ``<ssc:BaseUnit/>`` for m): the
    definition of that name in the package's FMUs, else an SI base unit of that name; noted."""
    from fmpy import read_model_description

    empty = [name for name, unit in r.units.items() if unit["empty"] and name not in ("", "1")]
    if not empty:
        return
    known = {}
    for fmu in fmus:
        try:
            md = read_model_description(str(fmu))
        except Exception:  # noqa: BLE001 - an unreadable FMU is reported when the System is built
            continue
        for unit in md.unitDefinitions:
            known.setdefault(unit.name, ssp_units.from_model_description(unit))
    for name in empty:
        if name in known and not known[name]["empty"]:
            r.units[name] = known[name]
            source = "the FMU's own definition"
        elif name in ssp_units.BASE_UNITS:
            r.units[name] = {**r.units[name], "exponents": {name: 1}, "empty": False}
            source = "the SI base unit of that name"
        else:
            continue
        r.note(f"ssc:Unit {name!r} has an empty ssc:BaseUnit (as OMSimulator 3.0 writes): {source} is used")


def _check_version(r: Reading, root) -> None:
    version = root.get("version")
    if version == "1.0":
        return
    if version == "2.0":
        if root.get("generationTool", "").startswith("OMSimulator") or _uses_only_ssp1_types(root):
            r.note(
                'SSD version="2.0" with SSP 1.0 content (as OMSimulator 3.0 writes): read as SSP 1.0, '
                "which SSP 2.0 keeps"
            )
        return
    r.problem(r.package.ssd_name, "ssd:SystemStructureDescription", f"version={version!r}: only 1.0 and 2.0 are read")


def _uses_only_ssp1_types(root) -> bool:
    ssp2_only = REAL_TYPES - {"Real"} | INTEGER_TYPES - {"Integer"} | {"Binary", "Dimension"}
    return not any(local(el) in ssp2_only for el in root.iter() if isinstance(el.tag, str))


# ----------------------------------------------------------------------------- steps, experiment
def _annotations(r: Reading, ssd: str, system, root) -> dict:
    """What the system's and the default experiment's annotations say about the run: "step" (a
    whole system's), "base_tick", "algorithm", "extrapolation", "order"."""
    out: dict = {}
    places = [("ssd:System", child(system, "Annotations"))]
    experiment = child(root, "DefaultExperiment")
    if experiment is not None:
        places.append(("ssd:DefaultExperiment", child(experiment, "Annotations")))
    for where, found in places:
        for ann in children(found) if found is not None else []:
            kind = ann.get("type")
            if kind == OMS_TYPE:
                _oms_annotation(r, ssd, where, ann, out)
            elif kind == OSP_TYPE:
                algorithm = next((e for e in ann.iter() if local(e) == "FixedStepAlgorithm"), None)
                if algorithm is not None and algorithm.get("baseStepSize") and "step" not in out:
                    out["step"] = float(algorithm.get("baseStepSize"))
                    out["step_from"] = f"osp:FixedStepAlgorithm baseStepSize on {where}"
            elif kind == MROBOT_TYPE:
                master = next((e for e in ann.iter() if local(e) == "Master"), None)
                if master is not None:
                    out["algorithm"] = master.get("algorithm")
                    out["extrapolation"] = master.get("extrapolation")
                    out["base_tick"] = float(master.get("baseTick"))
                    if master.get("order"):
                        out["order"] = master.get("order").split()
            else:
                r.note(f"{where} annotation of type {kind!r} ignored (not one this importer knows)")
    if "algorithm" not in out:
        out["algorithm"], out["extrapolation"] = "jacobi", "zoh"
        r.note(
            "SSP fixes no master algorithm: run with Jacobi and zero-order hold, as the fixed-step masters of "
            "libcosim and OMSimulator do (--algorithm to change)"
        )
    return out


def _oms_annotation(r: Reading, ssd: str, where: str, ann, out: dict) -> None:
    for info in (e for e in ann.iter() if local(e) == "SimulationInformation"):
        for solver in children(info):
            if local(solver) == "FixedStepMaster" and solver.get("stepSize"):
                out["step"] = float(solver.get("stepSize"))
                out["step_from"] = f"OMSimulator's oms:FixedStepMaster on {where}"
            elif local(solver) == "VariableStepMaster":
                r.problem(
                    ssd,
                    f"{where} oms:VariableStepMaster",
                    "a variable-step master is not supported: give a fixed step with --step '*=SECONDS'",
                )


def _experiment(r: Reading, ssd: str, root, raw: dict) -> None:
    experiment = child(root, "DefaultExperiment")
    if experiment is None:
        return
    for attr, key in (("startTime", "start_time"), ("stopTime", "stop_time")):
        if experiment.get(attr) is not None:
            try:
                raw[key] = float(experiment.get(attr))
            except ValueError:
                r.problem(ssd, f"ssd:DefaultExperiment {attr}", f"{experiment.get(attr)!r} is not a number")


def _ns(seconds: float) -> int | None:
    ns = round(seconds * NANO)
    return ns if ns >= 1 and abs(seconds * NANO - ns) <= 1e-3 else None


def _base_tick(instances: list[dict], overrides: dict) -> float | None:
    """The greatest common divisor of every instance's step (those the command line gives
    included), in whole nanoseconds, as the project's systems are built."""
    steps = [i["step"] for i in instances if isinstance(i.get("step"), float)]
    steps += [s for s in (overrides.get("steps") or {}).values() if isinstance(s, (int, float))]
    ticks = [_ns(s) for s in steps]
    if not ticks or None in ticks:
        return None
    return reduce(math.gcd, ticks) / NANO


# --------------------------------------------------------------------------------- the elements
def _components(r: Reading, ssd: str, system, master: dict, overrides: dict) -> list[dict]:
    instances = []
    elements = child(system, "Elements")
    for el in children(elements) if elements is not None else []:
        name = el.get("name")
        where = f"ssd:{local(el)} {name!r}"
        if local(el) != "Component":
            r.problem(ssd, where, "nested systems and signal dictionaries are not supported: one flat system")
            continue
        if el.get("type") not in (None, FMU_TYPE):
            r.problem(ssd, where, f"type={el.get('type')!r}: only FMUs ({FMU_TYPE}) are run")
            continue
        if el.get("implementation") == "ModelExchange":
            r.problem(ssd, where, 'implementation="ModelExchange" is not supported from an SSP (Co-Simulation)')
        spec = {"name": name}
        if (source := _fmu_source(r, ssd, where, el.get("source"))) is not None:
            spec["fmu"] = source  # unpacked once the whole package is read (_unpack_fmus)
        r.connectors[name] = {}
        for part in children(el):
            kind = local(part)
            if kind == "Connectors":
                for conn in children(part, "Connector"):
                    r.connectors[name][conn.get("name")] = _connector(r, ssd, where, conn)
            elif kind == "ParameterBindings":
                for binding in children(part, "ParameterBinding"):
                    for pname, value in binding_values(r, ssd, where, binding):
                        assign(r, ssd, where, name, pname, value)
            elif kind == "Annotations":
                _component_annotations(r, where, part, spec)
            elif kind in PRESENTATION:
                r.note(f"ssd:{kind} ignored (presentation only)")
            else:
                r.problem(ssd, f"{where} ssd:{kind}", "not supported by this importer")
        if "step" not in spec and "step" in master:
            spec["step"] = master["step"]
            r.note(f"{name}: step {master['step']!r} s from {master['step_from']} (no osp:StepSizeHint of its own)")
        if "step" not in spec and not {name, "*"} & set(overrides.get("steps") or {}):
            r.problem(
                ssd,
                where,
                "no step: neither an osp:StepSizeHint, an oms:FixedStepMaster nor an osp:FixedStepAlgorithm "
                f"gives one; give it with --step {name}=SECONDS",
            )
        instances.append(spec)
    return instances


def _fmu_source(r: Reading, ssd: str, where: str, source: str | None) -> str | None:
    """The archive name of a component's FMU, checked (a name leaving the package is refused)."""
    if not source:
        r.problem(ssd, where, "has no source")
        return None
    name = source.removeprefix("./")
    if not name.lower().endswith(".fmu"):
        r.problem(ssd, where, f"source {source!r} is not an .fmu in the package")
        return None
    try:
        r.package.check_name(name)
    except SspMissingEntry as exc:
        r.problem(ssd, f"{where} source", str(exc))
        return None
    return name


def _unpack_fmus(r: Reading, instances: list[dict]) -> None:
    """Each component's FMU unpacked, after every file of the package was read and none refused."""
    unpacked: dict[str, str] = {}
    for spec in instances:
        if "fmu" in spec:
            if spec["fmu"] not in unpacked:
                unpacked[spec["fmu"]] = str(r.package.extract(spec["fmu"], r.unpack_dir))
            spec["fmu"] = unpacked[spec["fmu"]]


def _component_annotations(r: Reading, where: str, annotations, spec: dict) -> None:
    for ann in children(annotations):
        hint = next((e for e in ann.iter() if local(e) == "StepSizeHint"), None)
        if ann.get("type") == OSP_TYPE and hint is not None:
            spec["step"] = float(hint.get("value"))
        else:
            r.note(f"{where}: annotation of type {ann.get('type')!r} ignored")


def _connector(r: Reading, ssd: str, where: str, conn) -> dict:
    out = {"kind": conn.get("kind"), "type": None, "unit": None, "dimensions": []}
    for part in children(conn):
        kind = local(part)
        if kind in REAL_TYPES | INTEGER_TYPES | {"Boolean", "String", "Enumeration", "Binary"}:
            out["type"], out["unit"] = kind, part.get("unit")
        elif kind == "Dimension":
            out["dimensions"].append(part.get("size"))
        elif kind not in PRESENTATION | {"Annotations"}:
            r.problem(ssd, f"{where} connector {conn.get('name')!r} ssc:{kind}", "not supported by this importer")
    return out


def _system_connectors(r: Reading, ssd: str, system) -> None:
    r.connectors[""] = {}
    for conn in grandchildren(system, "Connectors", "Connector"):
        r.connectors[""][conn.get("name")] = _connector(r, ssd, "ssd:System", conn)


# ------------------------------------------------------------------------------------ the wiring
def _connections(r: Reading, ssd: str, system):
    """(TOML connections, recorded "component.connector", {connection: units}); values of system
    input connectors are given to the component inputs they feed."""
    connections, record, units = [], [], {}
    for conn in grandchildren(system, "Connections", "Connection"):
        se, sc = conn.get("startElement") or "", conn.get("startConnector")
        ee, ec = conn.get("endElement") or "", conn.get("endConnector")
        start, end = r.connectors.get(se, {}).get(sc), r.connectors.get(ee, {}).get(ec)
        sc, ec = _element(sc, conn.get("startIndices")), _element(ec, conn.get("endIndices"))
        where = f"ssd:Connection {se or '(system)'}.{sc} -> {ee or '(system)'}.{ec}"
        if se not in r.connectors or ee not in r.connectors:
            r.problem(ssd, where, "names an element that is not a component of this system")
            continue
        if not se and ee:  # a system connector as a source inside the system
            _system_source(r, ssd, where, sc, ee, ec, start)
            continue
        if se and not ee:  # a component output leaving the system: what the system gives, recorded
            record.append(f"{se}.{sc}")
            continue
        if not se and not ee:
            r.problem(ssd, where, "connects two system connectors: nothing runs between them")
            continue
        spec = {"from": f"{se}.{sc}", "to": f"{ee}.{ec}"}
        conversion = _transformation(r, ssd, where, conn, start, end, units, (se, sc, ee, ec))
        if conversion is not None:
            connections.append({**spec, **conversion})
    return connections, record, units


def _element(connector: str, indices: str | None) -> str:
    """An SSP 2.0 array connector's element as the master names it: "q" with indices "2" is
    "q[2]", with "1 2" "q[1,2]" (1-based, as FMI 3.0's structured names)."""
    return f"{connector}[{','.join(indices.split())}]" if indices else connector


def _system_source(r: Reading, ssd: str, where: str, sc: str, ee: str, ec: str, start) -> None:
    if start is None or start["kind"] not in ("input", "parameter"):
        r.problem(ssd, where, f"the system connector {sc!r} is no input or parameter connector")
        return
    r.note(
        f"system {start['kind']} connector {sc!r} feeds {ee}.{ec}: taken as a source inside the system "
        "(as OMSimulator binds .ssv values on the system)"
    )
    if sc in r.system_values:
        r.values.setdefault(ee, {})[ec] = r.system_values[sc]


def _transformation(r: Reading, ssd: str, where: str, conn, start, end, units: dict, key) -> dict | None:
    """Check a connection's units and transformation; keep its units as data. None: refused; else
    what the system file's connection gets beside its ends: nothing when the value passes as it is
    or only its units convert (the master converts between the FMUs' own units, cosim/model/units.py),
    else the explicit ``factor`` and ``offset`` of an ssc:LinearTransformation (composed with the
    unit conversion the SSP's connector units ask for), which the master applies as written."""
    factor, offset, linear = 1.0, 0.0, False
    for part in children(conn):
        if local(part) == "LinearTransformation":
            factor = r.number(ssd, f"{where} ssc:LinearTransformation", part, "factor", 1.0)
            offset = r.number(ssd, f"{where} ssc:LinearTransformation", part, "offset", 0.0)
            if factor is None or offset is None:
                return None
            linear = True
        elif local(part) not in PRESENTATION | {"Annotations"}:
            r.problem(ssd, f"{where} ssc:{local(part)}", "this transformation is not supported")
            return None
    if start is None or end is None:
        return _explicit(linear, factor, offset)  # undeclared connectors: the FMUs' units are checked
    su, eu = start.get("unit"), end.get("unit")
    if su and eu and conn.get("suppressUnitConversion") != "true":
        a, b = r.units.get(su), r.units.get(eu)
        if a is None or b is None:
            r.problem(ssd, where, f"unit {su if a is None else eu!r} has no ssc:Unit definition in ssd:Units")
            return None
        if a["empty"] or b["empty"]:
            r.note("ssc:BaseUnit with no exponents (as OMSimulator 3.0 writes for m): units compared by name only")
            same = su == eu
        else:
            same = ssp_units.same_dimension(a, b)
        if not same:
            r.problem(
                ssd,
                where,
                f"units of different dimensions: {ssp_units.describe(a)} into {ssp_units.describe(b)}",
            )
            return None
        k, d = (1.0, 0.0) if a["empty"] or b["empty"] else ssp_units.conversion(a, b)
        units[key] = {"from": a, "to": b}
        factor, offset = factor * k, offset * k + d
    return _explicit(linear, factor, offset)


def _explicit(linear: bool, factor: float, offset: float) -> dict:
    """The connection's explicit conversion: only where an ssc:LinearTransformation asks for one."""
    return {"factor": factor, "offset": offset} if linear and (factor, offset) != (1.0, 0.0) else {}
