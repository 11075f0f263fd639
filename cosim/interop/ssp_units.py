"""SSP unit definitions (``ssd:Units`` / ``ssc:Unit`` / ``ssc:BaseUnit``): SI base-unit exponents,
factor and offset, a value in SI units being ``factor * x + offset``. Data only: a parameter value
given in one unit is converted here into its connector's unit; what a connection between two
units needs is described for the master (cosim/model/system.py's ``System.connection_units``)."""

from __future__ import annotations

BASE_UNITS = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")


def read_unit(el) -> dict:
    """{"name", "exponents", "factor", "offset", "empty"} of an ssc:Unit element; "empty" when its
    BaseUnit gives no attribute at all (OMSimulator 3.0 writes ``<ssc:BaseUnit/>`` for m).
    ValueError naming the attribute when an exponent is no integer or factor/offset no number."""
    base = next((c for c in el if _local(c) == "BaseUnit"), None)
    attrs = dict(base.attrib) if base is not None else {}
    exponents = {k: e for k in BASE_UNITS if k in attrs and (e := _attribute(attrs, k, int))}
    return {
        "name": el.get("name"),
        "exponents": exponents,
        "factor": _attribute(attrs, "factor", float, 1.0),
        "offset": _attribute(attrs, "offset", float, 0.0),
        "empty": not attrs,
    }


def _attribute(attrs: dict, name: str, kind, default=None):
    text = attrs.get(name)
    if text is None:
        return default
    try:
        return kind(text)
    except ValueError:
        what = "an integer" if kind is int else "a number"
        raise ValueError(f"ssc:BaseUnit {name}={text!r} is not {what}") from None


def from_model_description(unit) -> dict:
    """The same dict for an fmpy unit definition (an FMU's <UnitDefinitions>)."""
    base = unit.baseUnit
    exponents = {k: int(getattr(base, k)) for k in BASE_UNITS if base is not None and getattr(base, k)}
    return {
        "name": unit.name,
        "exponents": exponents,
        "factor": float(base.factor) if base is not None else 1.0,
        "offset": float(base.offset) if base is not None else 0.0,
        "empty": base is None,
    }


def same_dimension(a: dict, b: dict) -> bool:
    return a["exponents"] == b["exponents"]


def conversion(src: dict, dst: dict) -> tuple[float, float]:
    """(k, d) with value_in_dst = k * value_in_src + d, for units of one dimension."""
    k = src["factor"] / dst["factor"]
    return k, (src["offset"] - dst["offset"]) / dst["factor"]


def describe(unit: dict) -> str:
    powers = " ".join(f"{k}^{v}" if v != 1 else k for k, v in unit["exponents"].items()) or "1"
    return f"{unit['name']} ({powers}, factor {unit['factor']!r}, offset {unit['offset']!r})"


def _local(el) -> str:
    tag = el.tag if isinstance(el.tag, str) else ""
    return tag.rsplit("}", 1)[-1]
