"""Units on every connection: what the master does with the value of an output in one unit that
drives an input in another, decided when the system is loaded (cosim/model/system.py).

Both ends' units come from their model descriptions (cosim/fmi/description.py's ``Unit``: SI
base-unit exponents, factor and offset). A value v of a unit is ``factor * v + offset`` in SI, so
between two units of the same dimension the input is given, exactly as FMI defines both,

    y = a * x + b,   a = factor_out / factor_in,   b = (offset_out - offset_in) / factor_in

(degrees into radians a = pi/180; mm into m a = 1e-3; degC into K a = 1, b = 273.15; a
relativeQuantity at either end converts without the offsets). Per connection of Real values:

    same unit (the same exponents, factor and offset)   passed as it is
    the same dimension, another factor or offset        converted (noted in the summary)
    another dimension (rad into rad/s, rad into N.m)    refused at load, both ends and units named
    a unit without a <BaseUnit> into another name       refused alike: nothing says they compare
    an end without a unit                               passed as it is, noted in the summary

A connection of the system file may say what it wants instead (``units = "ignore"``: the value
as it is, whatever the units; ``factor`` and ``offset``: y = factor * x + offset as given, the
units not checked), each noted in the summary. FMI gives units to floats only: Integer, Boolean
and the other types connect as their values are, and an explicit factor or offset on them is
refused (the engines convert Real and Float32 values only).
"""

from __future__ import annotations

from dataclasses import dataclass

from ..fmi.description import SI_BASE_UNITS, Unit

# What a connection's units come to
SAME, CONVERTED, UNITLESS, IGNORED, EXPLICIT, MISMATCH = (
    "same",
    "converted",
    "unitless",
    "ignored",
    "explicit",
    "mismatch",
)
# The system file's choices for a connection (its ``units`` field)
CHECK, IGNORE = "check", "ignore"
UNIT_CHOICES = (CHECK, IGNORE)
UNIT_TYPES = ("Real", "Float32")  # the value types FMI gives units to and the engines convert


@dataclass(frozen=True)
class UnitCheck:
    """What a connection's units come to: its kind, the conversion y = factor * x + offset (1, 0
    for none) and, for a refusal, why."""

    kind: str
    factor: float = 1.0
    offset: float = 0.0
    why: str = ""

    @property
    def converts(self) -> bool:
        return self.factor != 1.0 or self.offset != 0.0


def dimension_text(exponents: tuple[int, ...] | None) -> str:
    """The SI dimension of exponents as text: "kg.m2.s-2", "rad.s-1", "1" (none), "unknown"."""
    if exponents is None:
        return "unknown"
    parts = [base + (str(e) if e != 1 else "") for base, e in zip(SI_BASE_UNITS, exponents) if e]
    return ".".join(parts) or "1"


def unit_text(unit: Unit | None) -> str:
    """A unit named for a message: its name and, when that is not it, its SI dimension."""
    if unit is None:
        return "no unit"
    dimension = dimension_text(unit.exponents)
    return unit.name if dimension == unit.name else f"{unit.name} ({dimension})"


def check_units(source: Unit | None, target: Unit | None) -> UnitCheck:
    """What the master does with a Real connection from an output in ``source`` to an input in
    ``target`` (see the module's table)."""
    if source is None or target is None:
        return UnitCheck(UNITLESS)
    same_definition = (source.exponents, source.factor, source.offset) == (
        target.exponents,
        target.factor,
        target.offset,
    )
    if source.exponents is None or target.exponents is None:
        if source.name == target.name and same_definition:
            return UnitCheck(SAME)
        undefined = [u.name for u in (source, target) if u.exponents is None]
        return UnitCheck(
            MISMATCH,
            why=f"the model description gives {' and '.join(map(repr, undefined))} no <BaseUnit>, "
            "so nothing says the two units compare",
        )
    if source.exponents != target.exponents:
        return UnitCheck(MISMATCH, why="different dimensions")
    if source.factor == target.factor and source.offset == target.offset:
        return UnitCheck(SAME)
    factor = source.factor / target.factor
    relative = source.relative or target.relative
    offset = 0.0 if relative else (source.offset - target.offset) / target.factor
    if factor == 1.0 and offset == 0.0:  # offsets that a relative quantity leaves out
        return UnitCheck(SAME)
    return UnitCheck(CONVERTED, factor, offset)


@dataclass(frozen=True)
class UnitNote:
    """A connection whose units the summary names: converted, unitless, ignored or explicit."""

    connection: str  # "src.var -> dst.var"
    kind: str
    source_unit: str  # unit_text of each end
    target_unit: str
    factor: float = 1.0
    offset: float = 0.0

    def summary(self) -> dict:
        out = {"connection": self.connection, "from_unit": self.source_unit, "to_unit": self.target_unit}
        if self.kind in (CONVERTED, EXPLICIT):
            out |= {"factor": self.factor, "offset": self.offset}
        return out


def units_summary(notes: list[UnitNote], checked: int) -> dict:
    """summary.json's "units": how many Real connections had their units checked (not those the
    file decides for), and those converted (from the units), unitless at an end, passed as they
    are against their units (``units = "ignore"``) or converted as the file says (``factor``,
    ``offset``)."""
    out: dict = {"checked": checked}
    for kind in (CONVERTED, UNITLESS, IGNORED, EXPLICIT):
        out[kind] = [n.summary() for n in notes if n.kind == kind]
    return out
