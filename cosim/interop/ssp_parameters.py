"""Parameter values of an SSP package (ssp_read.py reads the rest): ssv:ParameterSet inline and
in .ssv files (with their own ssv:Units), a binding's prefix, ssm:ParameterMapping inline and in
.ssm files (plain or with ssc:LinearTransformation), values on the system and on components, and a Real given in another
unit than its connector converted into the connector's unit."""

from __future__ import annotations

from . import ssp_units
from .ssp_archive import SspMissingEntry
from .ssp_reading import INTEGER_TYPES, REAL_TYPES, Reading, child, children, grandchildren, local


def binding_values(r: Reading, ssd: str, where: str, binding) -> list[tuple[str, object]]:
    """[(name the value applies to, value)] of one ParameterBinding: its set (inline or a .ssv),
    the binding's prefix prepended, renamed and transformed by its mapping when it has one."""
    source = binding.get("source")
    kind = binding.get("type", "application/x-ssp-parameter-set")
    if kind != "application/x-ssp-parameter-set":
        r.problem(ssd, f"{where} ssd:ParameterBinding", f"type={kind!r}: only SSV parameter sets are read")
        return []
    if source:
        file = source.removeprefix("./")
        if (pset := _xml_file(r, ssd, where, file)) is None:
            return []
    else:
        file = ssd
        values = child(binding, "ParameterValues")
        pset = child(values, "ParameterSet") if values is not None else None
        if pset is None:
            r.problem(ssd, f"{where} ssd:ParameterBinding", "has neither a source nor inline ssv:ParameterSet")
            return []
    if local(pset) != "ParameterSet":
        r.problem(file, f"<{local(pset)}>", "not an ssv:ParameterSet")
        return []
    prefix = binding.get("prefix", "")
    values = [(prefix + n, v) for n, v in _parameter_set(r, file, pset)]
    mapping = child(binding, "ParameterMapping")
    return _mapped(r, ssd, where, mapping, values) if mapping is not None else values


def _xml_file(r: Reading, ssd: str, where: str, file: str):
    """The root of a file the SSD refers to, or None after a problem when the package lacks it
    (anything dangerous in it stops the reading: SspPackageError)."""
    try:
        return r.package.xml(file)
    except SspMissingEntry as exc:
        r.problem(ssd, f"{where} ssd:ParameterBinding", str(exc))
        return None


def _parameter_set(r: Reading, file: str, pset) -> list[tuple[str, object]]:
    _set_units(r, file, pset)
    out = []
    for param in grandchildren(pset, "Parameters", "Parameter"):
        name = param.get("name")
        typed = next(iter(children(param)), None)
        if typed is None:
            r.problem(file, f"ssv:Parameter {name!r}", "has no value")
            continue
        value = _value(r, file, name, typed)
        if value is not None:
            out.append((name, value))
    return out


def _set_units(r: Reading, file: str, pset) -> None:
    """A parameter set's own ssv:Units (the units its values use, where pyssp-standard writes
    them) join the SSD's; one name defined twice differently is refused (an empty BaseUnit, as
    OMSimulator writes, says nothing to differ from)."""
    for el in grandchildren(pset, "Units", "Unit"):
        if (unit := r.unit(file, el)) is None:
            continue
        known = r.units.setdefault(unit["name"], unit)
        if not (known["empty"] or unit["empty"]) and known != unit:
            r.problem(
                file,
                f"ssv:Units ssc:Unit {unit['name']!r}",
                f"defined as {ssp_units.describe(unit)} here but as {ssp_units.describe(known)} "
                "elsewhere in the package (the SSD or another .ssv)",
            )


def _value(r: Reading, file: str, name: str, typed):
    """A parameter's value as the system file gives it: a Real as (float, unit or None)."""
    kind, text = local(typed), typed.get("value")
    where = f"ssv:Parameter {name!r} ssv:{kind}"
    try:
        if kind in REAL_TYPES | INTEGER_TYPES | {"Boolean"}:
            items = [_number(kind, t) for t in text.split()]  # SSV 2.0: an array's values as a list
            if not items:
                raise ValueError(text)
            value = items[0] if len(items) == 1 else items
            return (value, typed.get("unit")) if kind in REAL_TYPES else value
        if kind in ("String", "Enumeration"):
            if text is None:
                raise ValueError(text)
            return text
    except (TypeError, ValueError):
        r.problem(file, where, f"value {text!r} is not a {kind}")
        return None
    r.problem(file, where, "this value type is not supported by this importer")
    return None


def _number(kind: str, text: str):
    if kind in REAL_TYPES:
        return float(text)
    if kind in INTEGER_TYPES:
        return int(text)
    if text not in ("true", "false", "1", "0"):
        raise ValueError(text)
    return text in ("true", "1")


def _mapped(r: Reading, ssd: str, where: str, mapping, values) -> list[tuple[str, object]]:
    """Only the mapped parameters apply, under their target names (SSP 1.0 section 7)."""
    if mapping.get("source"):
        file = mapping.get("source").removeprefix("./")
        if (root := _xml_file(r, ssd, where, file)) is None:
            return []
    else:
        file, root = ssd, child(mapping, "ParameterMapping")
    if root is None or local(root) != "ParameterMapping":
        r.problem(file, f"{where} ssd:ParameterMapping", "has neither a source nor an inline ssm:ParameterMapping")
        return []
    given = dict(values)
    out = []
    for entry in children(root, "MappingEntry"):
        source, target = entry.get("source"), entry.get("target")
        if source not in given:
            r.problem(file, f"ssm:MappingEntry {source!r} -> {target!r}", "maps no parameter of the set")
            continue
        value = given[source]
        for transform in children(entry):
            if (
                local(transform) == "LinearTransformation"
                and isinstance(value, tuple)
                and not isinstance(value[0], list)
            ):
                here = f"ssm:MappingEntry {source!r} -> {target!r} ssc:LinearTransformation"
                factor = r.number(file, here, transform, "factor", 1.0)
                offset = r.number(file, here, transform, "offset", 0.0)
                if factor is None or offset is None:
                    break
                value = (factor * value[0] + offset, value[1])
            elif local(transform) != "Annotations":
                r.problem(
                    file,
                    f"ssm:MappingEntry {source!r} -> {target!r} ssc:{local(transform)}",
                    "this transformation is not supported (only ssc:LinearTransformation of a Real)",
                )
        out.append((target, value))
    return out


def assign_system_value(r: Reading, ssd: str, name: str, value) -> None:
    """A value bound on the system: "component.connector" or a system connector's name."""
    if name in r.connectors[""]:
        r.system_values[name] = value
        return
    comp, dot, conn = name.partition(".")
    if not dot or comp not in r.connectors:
        r.problem(ssd, f"ssd:System parameter {name!r}", "names neither a system connector nor component.connector")
        return
    assign(r, ssd, "ssd:System", comp, conn, value)


def assign(r: Reading, ssd: str, where: str, comp: str, conn: str, value) -> None:
    info = r.connectors.get(comp, {}).get(conn)
    if info is not None and info["kind"] not in ("parameter", "input", "calculatedParameter", None):
        r.problem(ssd, f"{where} parameter {conn!r}", f"{comp}.{conn} is a connector of kind {info['kind']!r}")
        return
    r.values.setdefault(comp, {})[conn] = value  # a Real's unit converted once every unit is known


def in_connector_unit(r: Reading, ssd: str, name: str, value, info):
    """A Real's number in its connector's unit (converted when the value names another unit)."""
    if not isinstance(value, tuple):
        return value
    number, unit = value
    target = info.get("unit") if info else None
    if not unit or not target or unit == target:
        return number
    src, dst = r.units.get(unit), r.units.get(target)
    if src is None or dst is None:
        r.problem(ssd, f"parameter {name!r}", f"unit {unit if src is None else target!r} has no ssc:Unit definition")
        return number
    if not ssp_units.same_dimension(src, dst):
        r.problem(
            ssd,
            f"parameter {name!r}",
            f"value in {ssp_units.describe(src)} for a connector in {ssp_units.describe(dst)}: different dimensions",
        )
        return number
    k, d = ssp_units.conversion(src, dst)
    return [k * x + d for x in number] if isinstance(number, list) else k * number + d
