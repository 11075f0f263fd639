"""What the SSP reader's modules share (ssp_read.py, ssp_parameters.py): the SSP type names, the
element walking, and the state of one package's reading (its problems and notes)."""

from __future__ import annotations

import atexit
import tempfile
from pathlib import Path

from . import ssp_units
from .ssp_archive import SspPackage, remove_tree

FMU_TYPE = "application/x-fmu-sharedlibrary"
# SSP 1.0 and 2.0 value type names -> the FMI type a parameter value is read as
REAL_TYPES = {"Real", "Float64", "Float32"}
INTEGER_TYPES = {"Integer", "Int8", "UInt8", "Int16", "UInt16", "Int32", "UInt32", "Int64", "UInt64"}
PRESENTATION = {"ElementGeometry", "ConnectorGeometry", "ConnectionGeometry", "GraphicalElements"}


def local(el) -> str:
    return el.tag.rsplit("}", 1)[-1] if isinstance(el.tag, str) else ""


def children(el, name: str | None = None) -> list:
    return [c for c in el if isinstance(c.tag, str) and (name is None or local(c) == name)]


def child(el, name: str):
    return next(iter(children(el, name)), None)


def grandchildren(el, name: str, inner: str) -> list:
    """The ``inner`` children of ``el``'s child ``name`` (none when it has no such child)."""
    middle = child(el, name)
    return [] if middle is None else children(middle, inner)


class Reading:
    """What one package gives: the description under construction, the problems and the notes."""

    def __init__(self, package: SspPackage, unpack_dir: Path | None):
        self.package, self._unpack_dir = package, unpack_dir
        self.problems: list[str] = []
        self.notes: list[str] = []
        self.units: dict[str, dict] = {}
        # component -> {connector: {"kind", "type", "unit", "dimensions"}}; "" is the system
        self.connectors: dict[str, dict[str, dict]] = {}
        self.values: dict[str, dict[str, object]] = {}  # component -> {connector: value}
        self.system_values: dict[str, object] = {}  # system connector -> value

    @property
    def unpack_dir(self) -> Path:
        """Where the FMUs go: the folder given, else a temporary one made when the first FMU is
        unpacked (never for a refused package) and removed when the process ends."""
        if self._unpack_dir is None:
            self._unpack_dir = Path(tempfile.mkdtemp(prefix="ssp-"))
            atexit.register(remove_tree, self._unpack_dir)
        return self._unpack_dir

    def problem(self, file: str, element: str, why: str) -> None:
        self.problems.append(f"{Path(self.package.origin).name}:{file}: {element}: {why}")

    def number(self, file: str, where: str, el, attr: str, default: float) -> float | None:
        """The float attribute ``attr`` of ``el`` (``default`` when absent), or None after a
        problem naming it when it is no number (pyssp-standard 0.9.1 writes offset="None")."""
        text = el.get(attr)
        if text is None:
            return default
        try:
            return float(text)
        except ValueError:
            self.problem(file, f"{where} {attr}", f"{text!r} is not a number")
            return None

    def unit(self, file: str, el) -> dict | None:
        """An ssc:Unit element's definition (ssp_units.read_unit), or None after a problem."""
        try:
            return ssp_units.read_unit(el)
        except ValueError as exc:
            self.problem(file, f"ssc:Unit {el.get('name')!r}", str(exc))
            return None

    def note(self, text: str) -> None:
        if text not in self.notes:
            self.notes.append(text)
