"""What the FMI 3.0 tests share: an FMU's XML checked against the standard's schema (the one fmpy
ships) and by fmpy, and an instance brought along the states every FMI 3.0 interface has."""

from __future__ import annotations

import zipfile
from pathlib import Path

import fmpy
from fmpy import extract, read_model_description
from fmpy.fmi3 import FMU3Slave
from fmpy.validation import validate_fmu
from lxml import etree

from cosim.fmi.base import OK

SCHEMA = Path(fmpy.__file__).parent / "schema" / "fmi3"


def validated_fmi3_fmu(path: Path, what: str = "") -> tuple[etree._Element, etree._Element, set[str]]:
    """The FMU's modelDescription.xml and sources/buildDescription.xml, each asserted valid against
    its FMI 3.0 schema (a failure names ``what`` and the schema), the FMU asserted valid by fmpy's
    checks and its model description read by fmpy with validation; returns (model description,
    build description, the names in the archive)."""
    with zipfile.ZipFile(path) as z:
        md = etree.fromstring(z.read("modelDescription.xml"))
        build = etree.fromstring(z.read("sources/buildDescription.xml"))
        names = set(z.namelist())
    for doc, xsd in ((md, "fmi3ModelDescription.xsd"), (build, "fmi3BuildDescription.xsd")):
        schema = etree.XMLSchema(etree.parse(str(SCHEMA / xsd)))
        assert schema.validate(doc), f"{what}{xsd}: {schema.error_log}"
    assert validate_fmu(str(path)) == []
    read_model_description(str(path), validate=True)
    return md, build, names


def initialize_into(dll, c, state: str, initialized: tuple[str, ...]) -> None:
    """Bring the instance ``c``, just instantiated, toward ``state`` along the way every interface
    shares: into Initialization Mode unless it is to stay Instantiated, out of it into the
    interface's first initialized state for the ``initialized`` ones, and from there to Terminated;
    the interface's own modes and an error state are then the caller's to reach."""
    if state != "Instantiated":
        assert dll.fmi3EnterInitializationMode(c, False, 0.0, 0.0, False, 0.0) == OK
    if state in initialized:
        assert dll.fmi3ExitInitializationMode(c) == OK
    if state == "Terminated":
        assert dll.fmi3Terminate(c) == OK


def fmpy_slave3(path: Path, name: str, **instantiate) -> tuple:
    """fmpy's FMU3Slave of the FMU at ``path``, instantiated (``instantiate``: fmpy's instantiate
    arguments, e.g. logMessage); returns (its model description, {name: variable}, the slave)."""
    md = read_model_description(str(path))
    fmu = FMU3Slave(
        guid=md.instantiationToken,
        unzipDirectory=extract(str(path)),
        modelIdentifier=md.coSimulation.modelIdentifier,
        instanceName=name,
    )
    fmu.instantiate(**instantiate)
    return md, {v.name: v for v in md.modelVariables}, fmu
