"""The capability table of fmugen (models_src/tools/fmugen/capabilities.py) as the tests read it: the
build a shipped FMU is, from its own modelDescription.xml, and the lines its refusals must log."""

from __future__ import annotations

import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

from models_src.tools.fmugen.capabilities import INTERFACE_ORDER, Build, refused

INTERFACE_TAGS = (*INTERFACE_ORDER, "ScheduledExecution")


def description_root(fmu: Path) -> ET.Element:
    with zipfile.ZipFile(fmu) as z:
        return ET.fromstring(z.read("modelDescription.xml"))


def build_of_fmu(fmu: Path) -> Build:
    """The build a shipped .fmu is: its model, FMI version, interface elements, whether it has
    structural parameters, Co-Simulation events and Model Exchange step events, as its XML says."""
    root = description_root(fmu)
    version = int(root.get("fmiVersion").split(".")[0])
    structural = any(v.get("causality") == "structuralParameter" for v in root.find("ModelVariables"))
    interfaces = tuple(t for t in INTERFACE_TAGS if root.find(t) is not None)
    cs, me = root.find("CoSimulation"), root.find("ModelExchange")
    events = cs is not None and cs.get("hasEventMode") == "true"
    step_events = me is not None and (
        me.get("completedIntegratorStepNotNeeded") == "false" or me.get("needsCompletedIntegratorStep") == "true"
    )
    return Build(root.get("modelName"), version, interfaces, structural, events, step_events)


def refusal_line(build: Build, key: str) -> str:
    """The line the build logs when it refuses ``key`` (a function, or function_case) in every state."""
    return f"{key.split('_')[0]}: {refused(build)[key]}"
