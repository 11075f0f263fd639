"""The SSP export's OMSimulator flavour (issue 23 item 4): a file OMSimulator 3.0's importer opens.

OMSimulator is not installed here; what its importer accepts is read from its source (OpenModelica/
OMSimulator, src/OMSimulatorLib): Model.cpp's importFromSnapshot takes ssd:System, ssd:Units,
ssd:Enumerations and ssd:DefaultExperiment under the root and refuses anything else ("wrong xml
schema detected"); System.cpp's takes ssd:ElementGeometry, ssd:ParameterBindings,
ssd:Connections, ssd:Connectors, ssd:Elements and ssd:Annotations in a system; ComponentFMUCS.cpp
(and the FMI 3.0 and Model Exchange twins) take ssd:Connectors, ssd:ElementGeometry and
ssd:ParameterBindings in a component, and refuse the OSP step annotation there ("Unexpected tag
ssd:Annotations"). The command line (OMSimulator.cpp, oms_RunFile) then runs the system's
oms:FixedStepMaster stepSize, with the stop time of its own --stopTime flag. These tables are the
test's model of that importer; the OSP flavour, which libcosim and Ecos need, must break exactly
the component rule, which shows the model is not empty.
"""

from __future__ import annotations

import zipfile

import numpy as np
import pytest
from lxml import etree

from cosim.api import run_system
from cosim.interop import ssp
from cosim.interop.ssp_read import load_ssp
from cosim.model.system import load_named_system

ROOT_CHILDREN = {"System", "Units", "Enumerations", "DefaultExperiment"}
SYSTEM_CHILDREN = {"ElementGeometry", "ParameterBindings", "Connections", "Connectors", "Elements", "Annotations"}
COMPONENT_CHILDREN = {"Connectors", "ElementGeometry", "ParameterBindings"}


def _local(el) -> str:
    return etree.QName(el).localname


def omsimulator_refusals(path) -> list[str]:
    root = etree.fromstring(zipfile.ZipFile(path).read("SystemStructure.ssd"))
    problems = [f"root: {_local(c)}" for c in root if _local(c) not in ROOT_CHILDREN]
    system = root.find("ssd:System", ssp.NS)
    problems += [f"system: {_local(c)}" for c in system if _local(c) not in SYSTEM_CHILDREN]
    for comp in system.iterfind("ssd:Elements/ssd:Component", ssp.NS):
        problems += [f"component {comp.get('name')}: {_local(c)}" for c in comp if _local(c) not in COMPONENT_CHILDREN]
    return problems


def _step_master(path) -> float:
    root = etree.fromstring(zipfile.ZipFile(path).read("SystemStructure.ssd"))
    el = root.find(
        "ssd:System/ssd:Annotations/ssc:Annotation/oms:Annotations/oms:SimulationInformation/oms:FixedStepMaster",
        ssp.NS,
    )
    return float(el.get("stepSize"))


@pytest.mark.parametrize("name", ["draw_m", "pendulum"])
def test_the_omsimulator_flavour_is_what_omsimulator_opens_and_the_osp_one_is_not(name, tmp_path):
    system = load_named_system(name)
    oms = ssp.export_ssp(system, tmp_path / f"{name}_oms.ssp", flavour="omsimulator")
    osp = ssp.export_ssp(system, tmp_path / f"{name}.ssp")
    assert ssp.validate(oms) == [] and ssp.validate(osp) == []
    assert omsimulator_refusals(oms) == []
    assert omsimulator_refusals(osp) == [f"component {n}: Annotations" for n in system.instances]
    base, _ = ssp.step_plan(system)
    assert _step_master(oms) == _step_master(osp) == base  # the step OMSimulator's command line runs
    assert ssp.read_step_hints(oms) == {} and ssp.read_base_step(oms) == base


def test_the_omsimulator_flavour_runs_every_component_at_the_base_step(tmp_path):
    """Read back (cosim/interop/ssp_read.py: no StepSizeHint, the oms:FixedStepMaster step for all),
    it is the system with every instance at the base step: what OMSimulator's master runs."""
    system = load_named_system("pendulum", {"stop_time": 1.0, "algorithm": "jacobi"})
    path = ssp.export_ssp(system, tmp_path / "pendulum_oms.ssp", flavour="omsimulator")
    imported = load_ssp(path, unpack_dir=tmp_path / "unpacked")
    assert {i.step_ticks for i in imported.instances.values()} == {1}
    assert any("FixedStepMaster" in n for n in imported.notes)
    every_tick = load_named_system(
        "pendulum", {"stop_time": 1.0, "algorithm": "jacobi", "steps": {"*": system.base_tick}}
    )
    a, b = run_system(every_tick), run_system(imported)
    stride = (len(b.time) - 1) // (len(a.time) - 1)  # the file records every step, the TOML every 1 ms
    assert np.allclose(b.time[::stride], a.time, rtol=0, atol=1e-12)
    assert np.array_equal(a["pendulum.q"], b["pendulum.q"][::stride])


def test_an_unknown_flavour_is_refused(tmp_path):
    with pytest.raises(ssp.SspError, match="flavour"):
        ssp.export_ssp(load_named_system("pendulum"), tmp_path / "x.ssp", flavour="fmpy")
