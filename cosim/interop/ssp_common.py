"""What the SSP 1.0 and 2.0 writers (ssp.py, ssp2.py) share: the namespaces, the error, building
elements, writing values, and the Writer that tells the versions apart."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from lxml import etree

NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
    "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations",
    "oms": "https://raw.githubusercontent.com/OpenModelica/OMSimulator/master/schema/oms.xsd",
    "mrobot": "urn:mrobot:cosim",
}


OSP_TYPE = "com.opensimulationplatform"  # the annotation types the export writes and the import reads
OMS_TYPE = "org.openmodelica"
MROBOT_TYPE = "org.mrobot.cosim"  # our own annotation: how the project master ran the system
NANO = 1_000_000_000  # libcosim counts time in integer nanoseconds


class SspError(ValueError):
    """A system that cannot be written as an SSP libcosim runs exactly as described."""


def _q(prefix: str, tag: str) -> str:
    return f"{{{NS[prefix]}}}{tag}"


def _sub(parent, prefix: str, tag: str, **attrs):
    return etree.SubElement(parent, _q(prefix, tag), {k: str(v) for k, v in attrs.items()})


def _num(x: float) -> str:
    """Shortest text that reads back as the same double (repr), so no value changes on the way."""
    return repr(float(x))


def value_text(value) -> str:
    """A value as SSV writes it: a float exactly (repr), a bool as true/false."""
    if isinstance(value, bool):
        return "true" if value else "false"
    return _num(value) if isinstance(value, float) else str(value)


@dataclass(frozen=True)
class Writer:
    """What differs between the SSP versions the export writes: the root's version, the connectors
    of an instance, its parameter values and the connections (ssp2.py has SSP 2.0's)."""

    version: str
    connectors: Callable  # (component element, instance, used scalar names, units {name: Fmu})
    instance_values: Callable  # (instance, name prefix) -> [(name, type element, attributes)]
    connections: Callable  # (ssd:Connections element, system)
