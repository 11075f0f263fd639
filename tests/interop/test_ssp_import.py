"""SSP import (cosim/interop/ssp_read.py, ssp_archive.py): our exports run as their TOML files do,
bitwise; an SSP written the way OMSimulator 3.0 writes them runs; bad packages are refused.

The OMSimulator-style package is built here, with our FMUs (CI fetches nothing): its layout is
that of the SSDs in OMSimulator's testsuite (testsuite/tests/resources/importStartValues,
importParameterMapping: version "2.0" on SSP 1.0 namespaces, the step in oms:SimulationInformation,
.ssv files bound on the system through system connectors, an .ssm mapping, ``<ssc:BaseUnit/>``
for m), written from that description, not copied. It must give what the TOML pendulum system
run by the master gives with the same values and steps, bitwise: the same FMUs, the same master.
"""

from __future__ import annotations

import io
import json
import math
import subprocess
import sys
import zipfile

import numpy as np
import pytest
from lxml import etree

from cosim.api import run_system
from cosim.interop import ssp
from cosim.interop.ssp_read import load_ssp
from cosim.model.system import SystemFileError, load_named_system, load_system
from helpers import ROOT
from helpers.systems import with_fmi3_fmus

FMUS = ROOT / "fmus"


def _rows(times, at) -> np.ndarray:
    """The rows of ``times`` at the times ``at``: a recording every 1 ms and one every 0.2 ms
    compute the same instant as k * 1e-3 and 5k * 2e-4, which may differ by an ulp."""
    rows = np.clip(np.searchsorted(times, at - 1e-12), 0, len(times) - 1)
    assert np.allclose(times[rows], at, rtol=0, atol=1e-12)
    return rows


def _same_run(a, b) -> None:
    """Every signal of run a (TOML) is in run b (SSP) and bitwise equal at the same times."""
    rows = _rows(b.table["time"], a.table["time"])
    missing = [k for k in a.table if k not in b.table]
    outputs = {f"{n}.{v.name}" for n, i in a.system.instances.items() for v in i.fmu.variables.values()}
    assert not [
        k
        for k in missing
        if k in outputs and a.system.instances[k.split(".")[0]].fmu.variables[k.split(".", 1)[1]].causality == "output"
    ]
    compared = [k for k in a.table if k in b.table and k != "time"]
    assert len(compared) >= 5
    for k in compared:
        assert np.array_equal(a.table[k], b.table[k][rows]), k


@pytest.mark.parametrize(("name", "stop"), [("pendulum", 4.0), ("draw_m", 2.0)])
def test_our_exported_ssp_runs_bitwise_as_its_toml_file(name, stop, tmp_path):
    toml = load_named_system(name, {"stop_time": stop})
    path = ssp.export_ssp(toml, tmp_path / f"{name}.ssp")
    imported = load_ssp(path, unpack_dir=tmp_path / "unpacked")
    assert imported.algorithm == toml.algorithm and imported.base_tick == toml.base_tick
    assert {n: i.step_ticks for n, i in imported.instances.items()} == {
        n: i.step_ticks for n, i in toml.instances.items()
    }
    assert imported.notes == []  # our own file: nothing read leniently
    _same_run(run_system(toml), run_system(imported))


def test_set_and_step_overrides_work_on_an_ssp_as_on_toml(tmp_path):
    path = ssp.export_ssp(load_named_system("pendulum"), tmp_path / "pendulum.ssp")
    overrides = {
        "stop_time": 2.0,
        "record_interval": 2e-3,
        "parameters": {"ref": {"amplitude": 0.7}},
        "steps": {"ref": 4e-4},
    }
    toml = load_named_system("pendulum", json.loads(json.dumps(overrides)))
    imported = load_ssp(path, json.loads(json.dumps(overrides)), unpack_dir=tmp_path / "unpacked")
    assert imported.instances["ref"].parameters["amplitude"] == 0.7
    assert imported.instances["ref"].step_ticks == toml.instances["ref"].step_ticks == 2
    _same_run(run_system(toml), run_system(imported))


def test_the_command_line_runs_an_ssp_with_overrides_and_names_its_leniencies(tmp_path):
    path = write_package(tmp_path / "pendulum.ssp", oms_style_ssd())
    out = tmp_path / "out"
    cmd = [sys.executable, str(ROOT / "cosim" / "run.py"), str(path), "--stop-time", "0.5", "--out", str(out)]
    done = subprocess.run([*cmd, "--set", "ref.amplitude=0.5", "--no-figures"], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "complete" and summary["time_reached"] == pytest.approx(0.5)
    assert any('version="2.0"' in n for n in summary["notes"]) and 'version="2.0"' in done.stdout
    bad = subprocess.run([*cmd, "--set", "ref.no_such=1"], capture_output=True, text=True)
    assert bad.returncode == 2 and "no_such" in bad.stderr and "Traceback" not in bad.stderr


def test_the_ssp_2_0_export_of_fmi3_draw_m_has_arrays_and_runs_bitwise_as_its_toml(tmp_path):
    """SSP 2.0 (cosim/interop/ssp2.py): array connectors with their sizes, an array parameter as one
    list (q0[2] set, the other elements at their starts), element connections by indices; read back,
    it runs as the TOML system does, bitwise."""
    toml_file = with_fmi3_fmus(ROOT / "cosim" / "mrobot" / "systems" / "draw_m.toml", tmp_path / "fmi3")
    toml = load_system(toml_file, {"stop_time": 1.0, "parameters": {"arm": {"q0[2]": 0.3}}})
    path = ssp.export_ssp(toml, tmp_path / "draw_m_ssp2.ssp", writer=ssp.writer_for("2.0"))
    assert ssp.validate(path) == []
    root, ns = etree.fromstring(zipfile.ZipFile(path).read("SystemStructure.ssd")), ssp.NS
    assert root.get("version") == "2.0"
    arm = root.find("ssd:System/ssd:Elements/ssd:Component[@name='arm']", ns)
    q = arm.find("ssd:Connectors/ssd:Connector[@name='q']", ns)
    assert q.find("ssc:Float64", ns).get("unit") == "rad"
    assert [d.get("size") for d in q.iterfind("ssc:Dimension", ns)] == ["3"]
    assert arm.find("ssd:Connectors/ssd:Connector[@name='q[1]']", ns) is None
    q0 = arm.find(".//ssv:Parameter[@name='q0']/ssv:Float64", ns).get("value").split()
    starts = [toml.instances["arm"].fmu.variables[f"q0[{k}]"].start for k in (1, 3)]
    assert [float(x) for x in q0] == [float(starts[0]), 0.3, float(starts[1])]
    wire = root.find("ssd:System/ssd:Connections/ssd:Connection[@endElement='drive2'][@endConnector='q_meas']", ns)
    assert (wire.get("startConnector"), wire.get("startIndices")) == ("q", "2")
    imported = load_ssp(path, unpack_dir=tmp_path / "unpacked")
    assert imported.instances["arm"].parameters["q0[2]"] == 0.3
    _same_run(run_system(toml), run_system(imported))


# ------------------------------------------------------------------- an OMSimulator-style package
SSD1 = 'xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription"'
SSC1 = 'xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon"'
SSV1 = 'xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues"'
SSM1 = 'xmlns:ssm="http://ssp-standard.org/SSP1/SystemStructureParameterMapping"'
OMS = 'xmlns:oms="https://raw.githubusercontent.com/OpenModelica/OMSimulator/master/schema/oms.xsd"'
AMPLITUDE_DEG = 68.75


def _connector(name, kind, unit=None):
    unit = f' unit="{unit}"' if unit else ""
    return f'<ssd:Connector name="{name}" kind="{kind}"><ssc:Real{unit}/></ssd:Connector>'


def oms_style_ssd(extra_system: str = "", extra_root: str = "", units: str = "") -> str:
    """The pendulum system as OMSimulator 3.0 writes an SSP: system connectors bound by .ssv files,
    the step in oms:FixedStepMaster, no StepSizeHint, BaseUnit empty for m, version 2.0."""
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<ssd:SystemStructureDescription {SSD1} {SSC1} {SSV1} {SSM1} {OMS} name="pendulum_oms" version="2.0">
  <ssd:System name="root">
    <ssd:Connectors>
      {_connector("amp", "parameter", "deg")}
      {_connector("q_out", "output", "rad")}
    </ssd:Connectors>
    <ssd:ParameterBindings>
      <ssd:ParameterBinding source="resources/root.ssv"/>
    </ssd:ParameterBindings>
    <ssd:Elements>
      <ssd:Component name="ref" type="application/x-fmu-sharedlibrary" source="resources/TestSignal.fmu">
        <ssd:Connectors>
          {_connector("y", "output", "rad")}{_connector("dy", "output")}
          {_connector("amplitude", "parameter", "rad")}
          <ssd:Connector name="kind" kind="parameter"><ssc:Integer/></ssd:Connector>
        </ssd:Connectors>
        <ssd:ParameterBindings>
          <ssd:ParameterBinding source="resources/ref.ssv">
            <ssd:ParameterMapping source="resources/ref.ssm"/>
          </ssd:ParameterBinding>
        </ssd:ParameterBindings>
        <ssd:ElementGeometry x1="0" y1="0" x2="10" y2="10"/>
      </ssd:Component>
      <ssd:Component name="drive" type="application/x-fmu-sharedlibrary" source="resources/Motor8526Drive.fmu">
        <ssd:Connectors>
          {_connector("q_ref", "input", "rad")}{_connector("dq_ref", "input")}
          {_connector("q_meas", "input", "rad")}{_connector("dq_meas", "input")}{_connector("tau", "output")}
          <ssd:Connector name="mode" kind="parameter"><ssc:Integer/></ssd:Connector>
        </ssd:Connectors>
      </ssd:Component>
      <ssd:Component name="pendulum" type="application/x-fmu-sharedlibrary" source="resources/Pendulum.fmu">
        <ssd:Connectors>
          {_connector("q", "output", "rad")}{_connector("dq", "output")}{_connector("tau", "input")}
        </ssd:Connectors>
      </ssd:Component>
      {extra_system}
    </ssd:Elements>
    <ssd:Connections>
      <ssd:Connection startConnector="amp" endElement="ref" endConnector="amplitude"/>
      <ssd:Connection startElement="ref" startConnector="y" endElement="drive" endConnector="q_ref"/>
      <ssd:Connection startElement="ref" startConnector="dy" endElement="drive" endConnector="dq_ref"/>
      <ssd:Connection startElement="pendulum" startConnector="q" endElement="drive" endConnector="q_meas"/>
      <ssd:Connection startElement="pendulum" startConnector="dq" endElement="drive" endConnector="dq_meas"/>
      <ssd:Connection startElement="drive" startConnector="tau" endElement="pendulum" endConnector="tau"/>
      <ssd:Connection startElement="pendulum" startConnector="q" endConnector="q_out"/>
    </ssd:Connections>
    <ssd:Annotations>
      <ssc:Annotation type="org.openmodelica">
        <oms:Annotations>
          <oms:SimulationInformation>
            <oms:FixedStepMaster description="oms-ma" stepSize="0.000200" relativeTolerance="0.000100"/>
          </oms:SimulationInformation>
        </oms:Annotations>
      </ssc:Annotation>
    </ssd:Annotations>
  </ssd:System>
  <ssd:Units>
    <ssc:Unit name="rad"><ssc:BaseUnit/></ssc:Unit>
    <ssc:Unit name="deg"><ssc:BaseUnit rad="1" factor="{math.pi / 180!r}"/></ssc:Unit>
    {units}
  </ssd:Units>
  <ssd:DefaultExperiment startTime="0.000000" stopTime="2.000000"/>
  {extra_root}
</ssd:SystemStructureDescription>
"""


ROOT_SSV = f"""<?xml version="1.0" encoding="UTF-8"?>
<ssv:ParameterSet {SSC1} {SSV1} version="1.0" name="parameters">
  <ssv:Parameters>
    <ssv:Parameter name="amp"><ssv:Real value="{AMPLITUDE_DEG!r}" unit="deg"/></ssv:Parameter>
    <ssv:Parameter name="drive.mode"><ssv:Integer value="2"/></ssv:Parameter>
  </ssv:Parameters>
</ssv:ParameterSet>
"""
REF_SSV = f"""<?xml version="1.0" encoding="UTF-8"?>
<ssv:ParameterSet {SSC1} {SSV1} version="1.0" name="ref">
  <ssv:Parameters>
    <ssv:Parameter name="signal_kind"><ssv:Integer value="1"/></ssv:Parameter>
    <ssv:Parameter name="start_ms"><ssv:Real value="500"/></ssv:Parameter>
    <ssv:Parameter name="duration"><ssv:Real value="1.0"/></ssv:Parameter>
    <ssv:Parameter name="unmapped"><ssv:Real value="99"/></ssv:Parameter>
  </ssv:Parameters>
</ssv:ParameterSet>
"""
REF_SSM = f"""<?xml version="1.0" encoding="UTF-8"?>
<ssm:ParameterMapping {SSC1} {SSM1} version="1.0">
  <ssm:MappingEntry source="signal_kind" target="kind"/>
  <ssm:MappingEntry source="start_ms" target="t_start"><ssc:LinearTransformation factor="0.001"/></ssm:MappingEntry>
  <ssm:MappingEntry source="duration" target="duration"/>
</ssm:ParameterMapping>
"""


def write_package(
    path, ssd: str, files: dict | None = None, fmus=("TestSignal", "Motor8526Drive", "Pendulum"), edit=None
):
    """The package of ``ssd`` with the .ssv/.ssm files and our FMUs; ``edit(zipfile)``, when given,
    runs before the archive is closed (its central directory is written then)."""
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("SystemStructure.ssd", ssd)
        for name, text in {
            "resources/root.ssv": ROOT_SSV,
            "resources/ref.ssv": REF_SSV,
            "resources/ref.ssm": REF_SSM,
            **(files or {}),
        }.items():
            z.writestr(name, text)
        for fmu in fmus:
            z.write(FMUS / f"{fmu}.fmu", f"resources/{fmu}.fmu")
        if edit is not None:
            edit(z)
    return path


def test_an_omsimulator_style_ssp_runs_as_the_same_system_in_toml(tmp_path):
    path = write_package(tmp_path / "pendulum_oms.ssp", oms_style_ssd())
    imported = load_ssp(path, unpack_dir=tmp_path / "unpacked")
    ref = imported.instances["ref"].parameters
    # the system's .ssv value in degrees reached ref.amplitude in radians; the .ssm renamed and scaled
    assert ref == {"amplitude": AMPLITUDE_DEG * (math.pi / 180), "kind": 1, "t_start": 0.5, "duration": 1.0}
    assert imported.instances["drive"].parameters == {"mode": 2}
    assert {i.step_ticks for i in imported.instances.values()} == {1} and imported.base_tick == 2e-4
    assert imported.record == [("pendulum", "q")]  # the system's output connector
    assert (imported.algorithm, imported.extrapolation) == ("jacobi", "zoh")
    notes = " / ".join(imported.notes)
    for leniency in ('version="2.0"', "empty ssc:BaseUnit", "source inside the system", "FixedStepMaster"):
        assert leniency in notes
    toml = load_named_system(
        "pendulum",
        {
            "stop_time": 2.0,
            "algorithm": "jacobi",
            "steps": {"*": 2e-4},
            "parameters": {"ref": {"amplitude": AMPLITUDE_DEG * (math.pi / 180)}},
        },
    )
    theirs, ours = run_system(imported), run_system(toml)
    rows = _rows(theirs.time, ours.time)  # the TOML records at 1 ms, the SSP every step
    assert np.array_equal(theirs["pendulum.q"][rows], ours["pendulum.q"])
    assert np.ptp(theirs["pendulum.q"]) > 1.0  # the swing of 1.2 rad happened


def test_validation_takes_system_connectors_as_sources_and_sinks_inside_the_system(tmp_path):
    """OMSimulator's layout: a system parameter (or input) connector feeding a component and a
    component output leaving through a system output connector are valid wiring, and a system
    value bound by its connector's name is no "component.variable" problem."""
    ssd = oms_style_ssd().replace(
        '<ssd:ParameterBinding source="resources/root.ssv"/>',
        "<ssd:ParameterBinding><ssd:ParameterValues>"
        + ROOT_SSV.split("?>", 1)[1]
        + "</ssd:ParameterValues></ssd:ParameterBinding>",
    )
    path = write_package(tmp_path / "oms.ssp", ssd)
    assert ssp.validate(path) == []
    wrong = write_package(tmp_path / "wrong.ssp", ssd.replace('endConnector="q_out"', 'endConnector="amp"'))
    assert ssp.validate(wrong) == ["connection pendulum.q -> (system).amp: (system).amp is not an input connector"]


def test_what_the_importer_does_not_support_is_listed_in_one_pass(tmp_path):
    nested = '<ssd:System name="sub"><ssd:Elements/></ssd:System>'
    units = '<ssc:Unit name="N.m"><ssc:BaseUnit kg="1" m="2" s="-2"/></ssc:Unit>'
    ssd = oms_style_ssd(extra_system=nested, units=units).replace('{_connector("tau", "output")}', "")
    ssd = ssd.replace(
        '<ssd:Connector name="tau" kind="output"><ssc:Real/></ssd:Connector>',
        '<ssd:Connector name="tau" kind="output"><ssc:Real unit="N.m"/></ssd:Connector>',
    ).replace(
        '<ssd:Connector name="q_meas" kind="input"><ssc:Real unit="rad"/></ssd:Connector>',
        '<ssd:Connector name="q_meas" kind="input"><ssc:Real unit="deg"/></ssd:Connector>',
    )
    ssd = ssd.replace(
        '<ssd:Connection startElement="drive" startConnector="tau" endElement="pendulum" endConnector="tau"/>',
        '<ssd:Connection startElement="drive" startConnector="tau" endElement="drive" endConnector="q_meas"/>'
        '<ssd:Connection startElement="ref" startConnector="y" endElement="pendulum" endConnector="tau">'
        "<ssc:BooleanMappingTransformation/></ssd:Connection>",
    ).replace('<oms:FixedStepMaster description="oms-ma" stepSize="0.000200" relativeTolerance="0.000100"/>', "")
    path = write_package(tmp_path / "odd.ssp", ssd)
    with pytest.raises(SystemFileError) as err:
        load_ssp(path, unpack_dir=tmp_path / "unpacked")
    text = str(err.value)
    assert "odd.ssp:SystemStructure.ssd" in text
    assert "ssd:System 'sub'" in text and "nested systems" in text
    assert "BooleanMappingTransformation" in text and "not supported" in text
    assert "different dimensions" in text and "N.m" in text
    assert "no step" in text and "--step ref=SECONDS" in text
    # the --step override gives every instance the step the file lacks: that problem goes
    with pytest.raises(SystemFileError) as err:
        load_ssp(path, {"steps": {"*": 2e-4}}, unpack_dir=tmp_path / "unpacked2")
    assert "no step" not in str(err.value) and "nested systems" in str(err.value)


# ------------------------------------------------------------------------- packages from strangers
def _crafted(tmp_path, name: str, entries: dict[str, bytes]):
    path = tmp_path / "in" / name
    path.parent.mkdir(exist_ok=True)
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as z:
        for entry, data in entries.items():
            z.writestr(entry, data)
    return path


def _refused(tmp_path, path, *words):
    """Loading ``path`` is refused with a message naming the package and ``words``, no traceback,
    and nothing is written: not in the unpack folder, not beside or above it."""
    work = tmp_path / "work"
    work.mkdir(exist_ok=True)
    before = sorted(p for p in tmp_path.rglob("*"))
    with pytest.raises(SystemFileError) as err:
        load_ssp(path, unpack_dir=work / "unpacked")
    assert str(path) in str(err.value) or path.name in str(err.value)
    for word in words:
        assert word in str(err.value)
    assert sorted(p for p in tmp_path.rglob("*")) == before
    assert not (tmp_path / "evil.txt").exists() and not (work / "evil.txt").exists()
    return str(err.value)


@pytest.mark.parametrize(
    ("entry", "why"),
    [("../evil.txt", "points outside the package"), ("/tmp/evil.txt", "absolute path"), ("..\\evil.txt", "backslash")],
)
def test_an_entry_pointing_outside_the_package_is_refused(tmp_path, entry, why):
    ssd = oms_style_ssd()
    path = _crafted(tmp_path, "escape.ssp", {"SystemStructure.ssd": ssd.encode(), entry: b"owned"})
    _refused(tmp_path, path, "evil.txt", why)


def test_a_component_source_pointing_outside_the_package_is_refused(tmp_path):
    ssd = oms_style_ssd().replace('source="resources/Pendulum.fmu"', 'source="../../Pendulum.fmu"')
    path = _crafted(tmp_path, "source.ssp", {"SystemStructure.ssd": ssd.encode()})
    _refused(tmp_path, path, "../../Pendulum.fmu", "points outside the package")


def test_an_xml_external_entity_is_refused_unread(tmp_path):
    secret = tmp_path / "secret.txt"
    secret.write_text("the secret")
    ssd = (
        oms_style_ssd()
        .replace(
            '<?xml version="1.0" encoding="UTF-8"?>',
            f'<?xml version="1.0" encoding="UTF-8"?>\n<!DOCTYPE ssd [<!ENTITY leak SYSTEM "file://{secret}">]>',
        )
        .replace('name="pendulum_oms"', 'name="&leak;"')
    )
    path = _crafted(tmp_path, "xxe.ssp", {"SystemStructure.ssd": ssd.encode()})
    message = _refused(tmp_path, path, "document type declaration")
    assert "the secret" not in message


def test_an_entity_in_an_ssv_file_is_refused_too(tmp_path):
    ssv = ROOT_SSV.replace('<?xml version="1.0" encoding="UTF-8"?>', '<!DOCTYPE x [<!ENTITY a "aaaaaaaa">]>')
    path = write_package(tmp_path / "in.ssp", oms_style_ssd(), {"resources/root.ssv": ssv}, fmus=())
    _refused(tmp_path, path, "resources/root.ssv", "document type declaration")


def test_a_zip_bomb_is_refused_before_it_is_inflated(tmp_path):
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED, compresslevel=9) as z:
        z.writestr("SystemStructure.ssd", oms_style_ssd())
        z.writestr("resources/Pendulum.fmu", b"\0" * (64 * 2**20))
    path = tmp_path / "in" / "bomb.ssp"
    path.parent.mkdir()
    path.write_bytes(buffer.getvalue())
    assert path.stat().st_size < 2**20  # 64 MiB claimed from less than 1 MiB
    _refused(tmp_path, path, "resources/Pendulum.fmu", "zip bomb")


def test_an_entry_larger_than_it_declares_is_stopped_while_inflating(tmp_path):
    """A zip whose directory understates an FMU's size (its local header tells the truth): inflating
    stops at the declared size with an error naming the entry, and no partial file is left."""

    def understate(z):
        z.getinfo("resources/Pendulum.fmu").file_size //= 2  # what the central directory declares

    path = write_package(tmp_path / "in.ssp", oms_style_ssd(), edit=understate)
    unpacked = tmp_path / "work" / "unpacked"
    with pytest.raises(SystemFileError) as err:
        load_ssp(path, unpack_dir=unpacked)
    assert "resources/Pendulum.fmu" in str(err.value) and "cannot be read" in str(err.value)
    assert not list(unpacked.rglob("*.part"))
    assert not (unpacked / "resources" / "Pendulum.fmu").exists()


def test_a_binding_prefix_and_the_start_time_are_read(tmp_path):
    """A set of bare names bound on the system with prefix="drive." reaches drive (SSP 1.0: the
    prefix is prepended to every name of the source); our export's start time comes back."""
    drive_ssv = ROOT_SSV.replace('name="drive.mode"', 'name="mode"').replace(
        '<ssv:Parameter name="amp"><ssv:Real value="68.75" unit="deg"/></ssv:Parameter>', ""
    )
    root_ssv = ROOT_SSV.replace('<ssv:Parameter name="drive.mode"><ssv:Integer value="2"/></ssv:Parameter>', "")
    ssd = oms_style_ssd().replace(
        '<ssd:ParameterBinding source="resources/root.ssv"/>',
        '<ssd:ParameterBinding source="resources/root.ssv"/>'
        '<ssd:ParameterBinding source="resources/drive.ssv" prefix="drive."/>',
    )
    path = write_package(
        tmp_path / "prefix.ssp", ssd, {"resources/root.ssv": root_ssv, "resources/drive.ssv": drive_ssv}
    )
    imported = load_ssp(path, unpack_dir=tmp_path / "unpacked")
    assert imported.instances["drive"].parameters == {"mode": 2}
    assert "amplitude" in imported.instances["ref"].parameters
    later = load_named_system("pendulum", {"start_time": 0.5, "stop_time": 2.5})
    back = load_ssp(ssp.export_ssp(later, tmp_path / "later.ssp"), unpack_dir=tmp_path / "unpacked2")
    assert (back.start_time, back.stop_ticks) == (0.5, later.stop_ticks)


def test_a_connections_linear_transformation_is_the_masters_conversion(tmp_path):
    """An ssc:LinearTransformation on a connection (here the reference into the drive, halved and
    shifted) becomes the System connection's factor and offset, which the master applies to the
    value in both engines; a connection whose units only differ is left to the master's own unit
    conversion (the FMUs' units), nothing explicit."""
    ssd = oms_style_ssd().replace(
        '<ssd:Connection startElement="ref" startConnector="y" endElement="drive" endConnector="q_ref"/>',
        '<ssd:Connection startElement="ref" startConnector="y" endElement="drive" endConnector="q_ref">'
        '<ssc:LinearTransformation factor="0.5" offset="0.25"/></ssd:Connection>',
    )
    imported = load_ssp(write_package(tmp_path / "scaled.ssp", ssd), unpack_dir=tmp_path / "unpacked")
    by_end = {(c.src, c.src_var, c.dst, c.dst_var): c for c in imported.connections}
    scaled = by_end["ref", "y", "drive", "q_ref"]
    assert (scaled.factor, scaled.offset) == (0.5, 0.25)
    assert all((c.factor, c.offset) == (1.0, 0.0) for c in imported.connections if c is not scaled)
    plain = load_ssp(write_package(tmp_path / "plain.ssp", oms_style_ssd()), unpack_dir=tmp_path / "plain")
    runs = {engine: run_system(imported, engine=engine) for engine in ("python", "native")}
    assert np.array_equal(runs["python"]["pendulum.q"], runs["native"]["pendulum.q"])
    # the drive follows the transformed reference: where the plain run comes to rest at q, this one
    # rests at 0.5 q + 0.25 rad (to the drive's tracking error, ~1e-6 rad at rest)
    ours, theirs = runs["native"]["pendulum.q"][-1], run_system(plain)["pendulum.q"][-1]
    assert theirs > 1.0 and abs(ours - (0.5 * theirs + 0.25)) < 1e-4


def _root_ssv_in(unit: str, value: float, definition: str) -> str:
    """ROOT_SSV with the system's amplitude given in ``unit``, defined in the set's own ssv:Units."""
    return ROOT_SSV.replace(f'value="{AMPLITUDE_DEG!r}" unit="deg"', f'value="{value!r}" unit="{unit}"').replace(
        "</ssv:Parameters>", f"</ssv:Parameters><ssv:Units>{definition}</ssv:Units>"
    )


def test_a_unit_defined_in_the_ssv_itself_converts_its_values(tmp_path):
    """SSP 1.0 lets a parameter set carry its own ssv:Units (pyssp-standard writes them there,
    tests/interop/test_ssp_foreign.py): a value in turns, defined only in the .ssv, reaches
    ref.amplitude in radians."""
    turn = f'<ssc:Unit name="turn"><ssc:BaseUnit rad="1" factor="{2 * math.pi!r}"/></ssc:Unit>'
    path = write_package(
        tmp_path / "turns.ssp", oms_style_ssd(), {"resources/root.ssv": _root_ssv_in("turn", 0.1875, turn)}
    )
    imported = load_ssp(path, unpack_dir=tmp_path / "unpacked")
    assert imported.instances["ref"].parameters["amplitude"] == 0.1875 * (2 * math.pi)


def _refused_by_name(tmp_path, path, *words) -> None:
    """Loading ``path`` is refused naming the package and ``words`` (a well-formed package with a
    bad value: its FMUs may be unpacked before the refusal, unlike _refused's dangerous ones)."""
    with pytest.raises(SystemFileError) as err:
        load_ssp(path, unpack_dir=tmp_path / "unpacked")
    assert path.name in str(err.value) and all(word in str(err.value) for word in words), str(err.value)


def test_an_ssv_unit_defined_otherwise_than_in_the_ssd_is_refused(tmp_path):
    wrong = '<ssc:Unit name="deg"><ssc:BaseUnit rad="1" factor="1.0"/></ssc:Unit>'
    path = write_package(
        tmp_path / "two_degs.ssp", oms_style_ssd(), {"resources/root.ssv": _root_ssv_in("deg", AMPLITUDE_DEG, wrong)}
    )
    _refused_by_name(tmp_path, path, "resources/root.ssv", "ssc:Unit 'deg'", "elsewhere")


def test_a_transformation_factor_that_is_no_number_is_refused_by_name(tmp_path):
    ssd = oms_style_ssd().replace(
        '<ssd:Connection startElement="ref" startConnector="y" endElement="drive" endConnector="q_ref"/>',
        '<ssd:Connection startElement="ref" startConnector="y" endElement="drive" endConnector="q_ref">'
        '<ssc:LinearTransformation factor="half"/></ssd:Connection>',
    )
    _refused_by_name(tmp_path, write_package(tmp_path / "half.ssp", ssd), "ref.y -> drive.q_ref", "factor", "'half'")


@pytest.mark.parametrize(
    ("attribute", "why"), [('rad="one"', "rad='one' is not an integer"), ('factor="x"', "factor='x'")]
)
def test_a_base_unit_that_is_no_number_is_refused_by_name(tmp_path, attribute, why):
    bad = f'<ssc:Unit name="turn"><ssc:BaseUnit {attribute}/></ssc:Unit>'
    path = write_package(tmp_path / "bad_unit.ssp", oms_style_ssd(units=bad))
    _refused_by_name(tmp_path, path, "SystemStructure.ssd", "ssc:Unit 'turn'", why)
    in_ssv = write_package(
        tmp_path / "bad_ssv_unit.ssp", oms_style_ssd(), {"resources/root.ssv": _root_ssv_in("deg", AMPLITUDE_DEG, bad)}
    )
    _refused_by_name(tmp_path, in_ssv, "resources/root.ssv", "ssc:Unit 'turn'", why)
