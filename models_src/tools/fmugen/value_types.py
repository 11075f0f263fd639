"""The value types a ``variables.toml`` may declare, their ranges and start values, and the
enumeration types of its ``[[type]]`` tables.

FMI 2.0 has four kinds of value (Real, Integer, Boolean, String); FMI 3.0 has those (as Float64,
Int32, Boolean, String) and Float32, Int8 .. UInt64, Binary and enumerations. A variable of one of
FMI 3.0's own types makes its model an FMI 3.0 FMU only (``[model] fmi_versions = [3]``). In C each
type keeps its values in an array of its own (fmu_core.h), with value references counted per type,
but an enumeration: FMI 3.0 gets and sets it as an Int64 (fmi3GetInt64), so its values are Int64's.

An enumeration type, as FMI 3.0's ``<TypeDefinitions><EnumerationType>``::

    [[type]]
    name = "Gear"
    description = "..."
    items = [{ name = "park", value = 1, description = "..." }, ...]

and a variable of it: ``type = "Enumeration"``, ``declared_type = "Gear"``, its start an item's
name (or value). A Binary's start is its bytes in hexadecimal (``start = "00ff10"``).
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

from .params import SpecError

# FMI 2.0's kinds, the value types both versions have
FMI2_TYPES = ("Real", "Integer", "Boolean", "String")
# FMI 3.0's types beyond them, in the order of the C tables
FMI3_ONLY_TYPES = ("Float32", "Int8", "UInt8", "Int16", "UInt16", "UInt32", "Int64", "UInt64", "Binary", "Enumeration")
# FMI 3.0's names of FMI 2.0's kinds: the same variables, built for both versions
ALIASES = {"Float64": "Real", "Int32": "Integer"}
# the array a type's values live in, in C, where it is not its own
VALUE_SPACE = {"Enumeration": "Int64"}
# the C value spaces of FMI 3.0's own types (Enumeration shares Int64's)
FMI3_ONLY_SPACES = tuple(t for t in FMI3_ONLY_TYPES if t not in VALUE_SPACE)
INTEGER_RANGES = {
    "Integer": (-(2**31), 2**31 - 1),
    "Int8": (-(2**7), 2**7 - 1),
    "UInt8": (0, 2**8 - 1),
    "Int16": (-(2**15), 2**15 - 1),
    "UInt16": (0, 2**16 - 1),
    "UInt32": (0, 2**32 - 1),
    "Int64": (-(2**63), 2**63 - 1),
    "UInt64": (0, 2**64 - 1),
    "Enumeration": (-(2**63), 2**63 - 1),
}
FLOAT_TYPES = ("Real", "Float32")
FLOAT32_MAX = struct.unpack("<f", bytes.fromhex("ffff7f7f"))[0]


def value_space(vtype: str) -> str:
    """The C array (and value-reference space) of a type's values."""
    return VALUE_SPACE.get(vtype, vtype)


@dataclass
class EnumerationType:
    name: str
    description: str
    items: list[tuple[str, int, str]]  # (name, value, description), in declaration order

    def value_of(self, start, where: str) -> int:
        """An item's value from its name or value."""
        for name, value, _ in self.items:
            if start == name or (isinstance(start, int) and not isinstance(start, bool) and start == value):
                return value
        raise SpecError(f"{where}: {start!r} is no item of enumeration {self.name} {[n for n, _, _ in self.items]}")


def load_types(specs: list, where: str) -> dict[str, EnumerationType]:
    """The ``[[type]]`` tables: enumerations with distinct item names and values."""
    types: dict[str, EnumerationType] = {}
    for k, spec in enumerate(specs):
        here = f"{where}: type #{k + 1} ({spec.get('name', '?')})"
        if set(spec) != {"name", "description", "items"} or not isinstance(spec["items"], list) or not spec["items"]:
            raise SpecError(f"{here}: an enumeration type has exactly name, description and a list of items")
        if not str(spec["name"]).isidentifier() or spec["name"] in types:
            raise SpecError(f"{here}: name {spec['name']!r} is not an identifier of its own")
        items = []
        for item in spec["items"]:
            if not isinstance(item, dict) or not {"name", "value"} <= set(item) <= {"name", "value", "description"}:
                raise SpecError(f"{here}: item {item!r} needs a name and a value (and may have a description)")
            value = item["value"]
            low, high = INTEGER_RANGES["Int64"]
            if not isinstance(value, int) or isinstance(value, bool) or not low <= value <= high:
                raise SpecError(f"{here}: item {item['name']!r}: value {value!r} is not an Int64")
            items.append((str(item["name"]), value, str(item.get("description", ""))))
        if len({n for n, _, _ in items}) != len(items) or len({v for _, v, _ in items}) != len(items):
            raise SpecError(f"{here}: item names and values must be distinct")
        types[spec["name"]] = EnumerationType(spec["name"], spec["description"], items)
    return types


def checked_value(vtype: str, value, enumeration: EnumerationType | None, where: str, what: str = "start"):
    """A start (or min, max) value of a variable of ``vtype``, checked against the type's range and
    converted: an int, a float, a bool, a str, bytes (Binary), an enumeration item's value."""
    if value is None:
        return None
    if vtype == "Enumeration":
        return enumeration.value_of(value, f"{where}: {what}")
    if vtype in INTEGER_RANGES:
        low, high = INTEGER_RANGES[vtype]
        if not isinstance(value, int) or isinstance(value, bool) or not low <= value <= high:
            raise SpecError(f"{where}: {what} {value!r} is not a {vtype} ({low} .. {high})")
        return value
    if vtype == "Float32":
        if not math.isfinite(float(value)) or abs(float(value)) > FLOAT32_MAX:
            raise SpecError(f"{where}: {what} {value!r} is not a finite Float32")
        # the nearest single, written exactly: the XML and the C table then hold the same number
        return struct.unpack("<f", struct.pack("<f", float(value)))[0]
    if vtype == "Binary":
        try:
            return bytes.fromhex(value)
        except (TypeError, ValueError):
            raise SpecError(f'{where}: {what} {value!r} is not bytes in hexadecimal (e.g. "00ff10")') from None
    return value
