"""SSP 1.0 export, checked by three readers: the SSP schema fmpy ships, fmpy's SSP reader, and
libcosim, which runs the exported file and must reproduce the project master's trajectories.

The comparison runs the master with algorithm = "jacobi", extrapolation = "zoh", the scheme
libcosim's fixed-step algorithm uses (every instance reads its sources' outputs from the latest
common communication point, held). Tolerance 1e-9 absolute on every recorded variable (all are
O(0.1 .. 100) in SI units). The two runs are not bitwise equal, and should not be: libcosim counts
time in integer nanoseconds and hands each FMU h = t(n+1) - t(n) computed in doubles (cosim::
to_double_duration), which differs from the master's n*h by an ulp now and then. Measured: draw_m
1.7e-11, pendulum 1.5e-11 (drive currents), the multi-rate TestCounter pair below 1e-15.

The README's commands (export, run, --compare) are run as written by test_interop_commands.py.
"""

from __future__ import annotations

import re
import zipfile

import numpy as np
import pytest
from fmpy.ssp.ssd import read_ssd
from lxml import etree

from analysis.interop import libcosim_runner as lc
from cosim.api import run_system
from cosim.interop import ssp
from cosim.model.system import SystemFileError, load_system
from helpers import ROOT
from helpers.systems import load_or_skip

SYSTEMS = sorted(p.stem for p in (ROOT / "cosim" / "mrobot" / "systems").glob("*.toml"))
COMPARED = ["pendulum", "draw_m"]  # the systems libcosim must reproduce
TOL = 1e-9


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """Export each system once per module: {name: (system, path)}."""
    cache = {}

    def get(name: str):
        if name not in cache:
            system = load_or_skip(name, algorithm="jacobi", extrapolation="zoh")
            cache[name] = (system, ssp.export_ssp(system, tmp_path_factory.mktemp("ssp") / f"{name}.ssp"))
        return cache[name]

    return get


def ssd_root(path):
    return etree.fromstring(zipfile.ZipFile(path).read("SystemStructure.ssd"))


@pytest.mark.parametrize("name", SYSTEMS)
def test_exported_ssp_is_valid_ssp_1_0(name, exported):
    system, path = exported(name)
    assert ssp.validate(path) == []
    names = zipfile.ZipFile(path).namelist()
    assert names[0] == "SystemStructure.ssd"
    assert {f"resources/{i.fmu.path.name}" for i in system.instances.values()} <= set(names)
    parsed = read_ssd(str(path), validate=True)  # fmpy's own SSP reader, a second opinion
    assert [e.name for e in parsed.system.elements] == list(system.instances)


@pytest.mark.parametrize("name", SYSTEMS)
def test_ssp_holds_the_system_exactly(name, exported):
    """Components, step sizes, parameter values and connections read back equal the description."""
    system, path = exported(name)
    root, ns = ssd_root(path), ssp.NS
    comps = {c.get("name"): c for c in root.iterfind(".//ssd:Component", ns)}
    assert list(comps) == list(system.instances)
    base = float(root.find(".//osp:FixedStepAlgorithm", ns).get("baseStepSize"))
    for name_, inst in system.instances.items():
        hint = float(comps[name_].find(".//osp:StepSizeHint", ns).get("value"))
        assert int(hint * 1e9) == round(system.step_size(name_) * 1e9)  # libcosim truncates to ns
        assert round(hint / base) * base == pytest.approx(hint, rel=1e-12)
        params = {p.get("name"): p[0].get("value") for p in comps[name_].iterfind(".//ssv:Parameter", ns)}
        assert set(params) == set(inst.parameters)
        for pname, value in inst.parameters.items():
            vtype = inst.fmu.variables[pname].type
            text = params[pname]
            got = float(text) if vtype == "Real" else (text == "true" if vtype == "Boolean" else int(text))
            assert got == value, f"{name_}.{pname}: {text} in the SSP, {value!r} in the system"
    conns = [
        (c.get("startElement"), c.get("startConnector"), c.get("endElement"), c.get("endConnector"))
        for c in root.iterfind(".//ssd:Connection", ns)
    ]
    assert conns == [(c.src, c.src_var, c.dst, c.dst_var) for c in system.connections]
    stop = float(root.find("ssd:DefaultExperiment", ns).get("stopTime"))
    assert int(stop * 1e9) == round(system.stop_time * 1e9)


def test_validation_finds_a_broken_ssp(exported, tmp_path):
    """The checks can fail: a missing required attribute, a dangling connection and a parameter
    value for no parameter are each reported."""
    _, path = exported("pendulum")
    root = ssd_root(path)
    del root.find(".//ssd:Component", ssp.NS).attrib["source"]
    root.find(".//ssd:Connection", ssp.NS).set("endConnector", "no_such_input")
    root.find(".//ssv:Parameter", ssp.NS).set("name", "no_such_parameter")
    broken = tmp_path / "broken.ssp"
    with zipfile.ZipFile(broken, "w") as z:
        z.writestr("SystemStructure.ssd", etree.tostring(root))
    problems = ssp.validate(broken)
    assert any("source" in p for p in problems), problems
    assert any("no_such_input" in p for p in problems), problems
    assert any("no_such_parameter" in p for p in problems), problems


def test_a_step_that_is_not_whole_nanoseconds_is_refused(tmp_path):
    text = (ROOT / "cosim" / "mrobot" / "systems" / "energy.toml").read_text()
    text = text.replace("base_tick = 1e-3", "base_tick = 1.5e-10").replace("step = 1e-3", "step = 1.5e-10")
    path = tmp_path / "odd.toml"
    path.write_text(
        text.replace("stop_time = 10.0", "stop_time = 1.5e-9").replace("interval = 1e-3", "interval = 1.5e-10")
    )
    try:
        system = load_system(path)
    except SystemFileError as exc:
        pytest.skip(f"system not loadable here: {exc.problems[0]}")
    with pytest.raises(ssp.SspError, match="nanoseconds"):
        ssp.export_ssp(system, tmp_path / "odd.ssp")


@pytest.mark.parametrize("name", COMPARED)
@pytest.mark.external
def test_libcosim_runs_the_exported_ssp_like_the_master(name, exported):
    system, path = exported(name)
    ours = run_system(system)
    theirs = lc.run_system_ssp(system, path)
    diffs = lc.differences(system, ours.table, theirs)
    assert len(ours.time) > 100 and set(diffs) == {f"{i}.{v}" for i, v in system.record}
    worst = max(diffs, key=diffs.get)
    assert diffs[worst] <= TOL, f"{name}: libcosim and the master differ by {diffs[worst]:.3g} in {worst}: {diffs}"
    moving = [k for k in diffs if np.ptp(np.asarray(ours.table[k], float)) > 1e-3]  # (a Boolean: bool)
    assert len(moving) >= len(diffs) // 2, "most recorded signals should move, or the comparison proves little"


@pytest.mark.parametrize("name", COMPARED)
@pytest.mark.external
def test_libcosim_fmu_by_fmu_through_its_api_matches_the_master(name):
    """No SSP: the FMUs are added and connected one by one with libcosimpy's API. Its C API has no
    per-instance step size, so both masters run every instance at the base tick here."""
    tick = load_or_skip(name).base_tick
    system = load_or_skip(name, algorithm="jacobi", extrapolation="zoh", steps={"*": tick})
    ours = run_system(system)
    diffs = lc.differences(system, ours.table, lc.run_system_fmus(system))
    worst = max(diffs, key=diffs.get)
    assert diffs[worst] <= TOL, f"{name} (all at {system.base_tick} s): {worst} differs by {diffs[worst]:.3g}"


@pytest.mark.external
def test_chaotic_free_fall_agrees_until_ulps_grow_and_its_energy_always(tmp_path):
    """The free-falling arm (energy) is chaotic: the last-bit differences in libcosim's step sizes
    grow (measured 1e-12 at 2 s, 1e-6 at 10 s), so only its first 2 s are compared to 1e-9, while
    the total energy, an invariant of the motion, agrees to 1e-9 over the whole 10 s."""
    system = load_or_skip("energy", algorithm="jacobi")
    ours = run_system(system)
    path = ssp.export_ssp(system, tmp_path / "energy.ssp")
    theirs = lc.run_system_ssp(system, path)
    early = {k: v[ours.time <= 2.0] for k, v in ours.table.items()}
    assert max(lc.differences(system, early, theirs).values()) <= TOL
    assert lc.differences(system, ours.table, theirs)["arm.E_total"] <= TOL
    assert np.ptp(ours["arm.E_kin"]) > 1.0, "the arm should swing"


@pytest.mark.external
def test_multirate_steps_reach_libcosim_through_the_osp_annotation(tmp_path):
    """Two TestCounters at 1e-4 s and 3e-4 s in a feedback loop: libcosim steps each at its own
    rate (step counts and sizes as declared) and the values equal the master's Jacobi run."""
    toml = tmp_path / "pair.toml"
    toml.write_text("""
name = "pair"
stop_time = 0.03
base_tick = 1e-4
algorithm = "jacobi"
[[instance]]
name = "fast"
fmu = "TestCounter.fmu"
step = 1e-4
parameters = { x0 = 1.0, gain = 1.0 }
[[instance]]
name = "slow"
fmu = "TestCounter.fmu"
step = 3e-4
parameters = { x0 = 0.0, gain = -1.0 }
[[connection]]
from = "fast.x"
to = "slow.u"
[[connection]]
from = "slow.x"
to = "fast.u"
[record]
interval = 3e-4
variables = ["fast.x", "slow.x", "fast.n_steps", "slow.n_steps", "slow.h_last", "slow.u_used"]
""")
    system = load_system(toml)
    path = ssp.export_ssp(system, tmp_path / "pair.ssp")
    assert ssp.validate(path) == []
    theirs = lc.run_system_ssp(system, path)
    assert theirs["fast"]["n_steps"][-1] == 300 and theirs["slow"]["n_steps"][-1] == 100
    assert np.allclose(theirs["slow"]["h_last"][1:], 3e-4, rtol=1e-12, atol=0)
    diffs = lc.differences(system, run_system(system).table, theirs)
    assert max(diffs.values()) <= 1e-15, diffs


@pytest.mark.external
def test_initial_states_set_in_the_ssp_reach_the_fmu(tmp_path):
    """Initial states are parameters, so an SSP sets them: the arm starts where the SSP says."""
    q0 = [0.25, 1.1, -0.7]
    system = load_or_skip("energy", stop_time=0.01, parameters={"arm": {"q0": q0, "dq0": [0.0, 0.0, 0.0]}})
    path = ssp.export_ssp(system, tmp_path / "energy.ssp")
    theirs = lc.run_system_ssp(system, path)
    assert [theirs["arm"][f"q[{k}]"][0] for k in (1, 2, 3)] == q0
    assert [theirs["arm"][f"dq[{k}]"][0] for k in (1, 2, 3)] == [0.0, 0.0, 0.0]
    assert abs(theirs["arm"]["q[2]"][-1] - q0[1]) > 1e-6, "the arm should have started to fall"


def _draw_m_variant(tmp_path, fmi3: bool):
    """draw_m with array elements of the arm bound too (q0[2], dq0[3], and h_int), from the FMI 2.0
    FMUs or, with paths into fmus/fmi3/, the FMI 3.0 ones."""
    text = (ROOT / "cosim" / "mrobot" / "systems" / "draw_m.toml").read_text()
    text, n = re.subn(
        r'(name = "arm"\nfmu = "MRobotArm"\nstep = 2e-4\n)',
        r'\1parameters = { "q0[2]" = 0.3, "dq0[3]" = -0.1, h_int = 5e-5 }\n',
        text,
    )
    assert n == 1
    if fmi3:
        text, n = re.subn(r'path = "(\w+)\.fmu"', r'path = "fmi3/\1.fmu"', text)
        assert n == 3
    folder = tmp_path / ("fmi3" if fmi3 else "fmi2")
    folder.mkdir()
    (folder / "draw_m.toml").write_text(text)
    return load_system(folder / "draw_m.toml")


def _described(path) -> dict:
    """What an SSD says about each component (connectors: name, kind, type, unit; parameter values),
    the system's parameter set and the connections: everything but the words."""
    root, ns = ssd_root(path), ssp.NS
    out = {
        "components": {},
        "connections": [tuple(sorted(c.attrib.items())) for c in root.iterfind(".//ssd:Connection", ns)],
    }
    for comp in root.iterfind(".//ssd:Component", ns):
        connectors = [
            (c.get("name"), c.get("kind"), etree.QName(c[0]).localname, c[0].get("unit"))
            for c in comp.iterfind("ssd:Connectors/ssd:Connector", ns)
        ]
        values = {p.get("name"): p[0].get("value") for p in comp.iterfind(".//ssv:Parameter", ns)}
        out["components"][comp.get("name")] = (comp.get("source"), connectors, values)
    out["system values"] = {
        p.get("name"): p[0].get("value") for p in root.iterfind("ssd:System/ssd:ParameterBindings//ssv:Parameter", ns)
    }
    return out


def test_draw_m_with_fmi3_fmus_exports_the_ssp_of_draw_m_with_fmi2_fmus(tmp_path):
    """SSP 1.0 has no arrays: an FMI 3.0 array element is a scalar connector named like the FMI 2.0
    FMU's element (``q[1]``, see cosim/interop/ssp.py). The export with the FMI 3.0 FMUs is valid, carries
    the FMI 3.0 FMUs, and says about components, connectors, parameter values and connections
    exactly what the export with the FMI 2.0 FMUs says; fmpy's SSD reader reads it back so."""
    paths = {}
    for fmi3 in (False, True):
        system = _draw_m_variant(tmp_path, fmi3)
        paths[fmi3] = ssp.export_ssp(system, tmp_path / f"draw_m_fmi{3 if fmi3 else 2}.ssp")
        assert ssp.validate(paths[fmi3]) == []
    with zipfile.ZipFile(paths[True]) as z:
        for source in {i.fmu.path.name for i in system.instances.values()}:
            with z.open(f"resources/{source}") as fmu, zipfile.ZipFile(fmu) as inner:
                assert b'fmiVersion="3.0"' in inner.read("modelDescription.xml")
    fmi2, fmi3 = _described(paths[False]), _described(paths[True])
    assert fmi3 == fmi2
    arm = fmi3["components"]["arm"]
    assert ("tau[3]", "input", "Real", "N.m") in arm[1] and ("q0[2]", "parameter", "Real", "rad") in arm[1]
    assert arm[2] == {"q0[2]": "0.3", "dq0[3]": "-0.1", "h_int": "5e-05"}
    parsed = read_ssd(str(paths[True]), validate=True)
    elements = {e.name: e for e in parsed.system.elements}
    assert list(elements) == list(system.instances)
    assert [c.name for c in elements["arm"].connectors] == [c[0] for c in arm[1]]
    bound = {p.name: p.value for b in parsed.system.parameterBindings for s in b.parameterValues for p in s.parameters}
    assert bound["arm.q0[2]"] == "0.3" and bound["drive2.mode"] == "2"
