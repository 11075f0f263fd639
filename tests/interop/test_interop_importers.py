"""The exported SSPs in two more SSP importers besides libcosim, each loading the file with its own
SSP loader: Ecos (ecospy; applies parameter sets by name) and fmpy.ssp (its reader and its
"component.variable" parameter application, simulate_ssp's loop).

Each runs the master's algorithm: Jacobi with zero-order hold, every instance at the base step (Ecos
hands a slower instance's outputs on one base step after it stepped, which no master setting does,
and fmpy.ssp has one step for all; see the runners). Tolerance 1e-9 absolute on every Real;
measured: pendulum 1.7e-11 (drive currents), draw_m 4.5e-11 (drive2.i), in both importers, which
both sum their time in doubles (t += h) as they hand it to the FMUs.

That summed clock reaches the supervisor's phase change at t = 1.5 s a few ulp short (7500 x
2e-4 s); the supervisor judges phase boundaries with a tolerance rounding cannot cross, so Integer
and Boolean outputs equal the master's exactly, at every sample.
"""

from __future__ import annotations

import zipfile

import numpy as np
import pytest
from lxml import etree

from analysis.interop import compare, ecos_runner, fmpy_ssp_runner
from cosim.api import run_system
from cosim.interop import ssp
from cosim.model.system import load_named_system

pytestmark = pytest.mark.external  # Ecos and fmpy's SSP runner

IMPORTERS = {"ecos": ecos_runner.IMPORTER, "fmpy.ssp": fmpy_ssp_runner.IMPORTER}
SYSTEMS = ["pendulum", "draw_m"]
TOL = 1e-9


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """{(importer, system): (system, ssp path, importer result, master run)}, each run once."""
    cache = {}

    def get(importer: str, name: str):
        if (importer, name) not in cache:
            imp = IMPORTERS[importer]
            system = compare.load_for(imp, name)
            path = ssp.export_ssp(system, tmp_path_factory.mktemp(importer) / f"{name}.ssp")
            assert ssp.validate(path) == []
            _, theirs, ours = compare.compare_with_master(imp, system, path)
            cache[(importer, name)] = (system, path, theirs, ours)
        return cache[(importer, name)]

    return get


def _kind(system, name: str) -> str:
    inst, var = name.split(".", 1)
    return system.instances[inst].fmu.variables[var].type


@pytest.mark.parametrize("name", SYSTEMS)
@pytest.mark.parametrize("importer", IMPORTERS)
def test_importer_runs_the_exported_ssp_like_the_master(importer, name, runs):
    system, _, theirs, ours = runs(importer, name)
    pairs = compare.aligned(system, ours.table, theirs, importer)
    assert len(ours.time) > 1000 and set(pairs) == {f"{i}.{v}" for i, v in system.record}
    reals = compare.differences(system, ours.table, theirs, importer)
    reals = {k: d for k, d in reals.items() if _kind(system, k) == "Real"}
    worst = max(reals, key=reals.get)
    assert reals[worst] <= TOL, f"{importer}, {name}: {worst} differs by {reals[worst]:.3g}"
    for var, (a, b) in pairs.items():
        if _kind(system, var) == "Real":
            continue
        wrong = np.flatnonzero(~np.isnan(b) & (a != b))
        assert not wrong.size, f"{importer}, {name}: {var} differs at t = {ours.time[wrong]}"
    moving = [k for k in reals if np.ptp(ours.table[k]) > 1e-3]
    assert len(moving) >= len(reals) // 2, "most recorded signals should move, or the comparison proves little"


def _defaults(system) -> dict:
    """Every bound parameter at the FMU's own start value."""
    out = {}
    for name, inst in system.instances.items():
        for p in inst.parameters:
            var = inst.fmu.variables[p]
            out.setdefault(name, {})[p] = (
                float(var.start)
                if var.type == "Real"
                else var.start in ("true", "1", True)
                if var.type == "Boolean"
                else int(var.start)
            )
    return out


@pytest.mark.parametrize("importer", IMPORTERS)
def test_the_pendulums_parameters_reach_the_importer(importer, runs):
    """The pendulum's reference (kind, amplitude, t_start, duration) is not the FMU default: on
    defaults the pendulum ends far from where the importer's run ends, which matches the master."""
    system, _, theirs, ours = runs(importer, "pendulum")
    on_defaults = load_named_system(
        "pendulum", dict(IMPORTERS[importer].master, steps={"*": system.base_tick}, parameters=_defaults(system))
    )
    defaults_run = run_system(on_defaults)
    apart = compare.differences(on_defaults, defaults_run.table, theirs, importer)["pendulum.q"]
    assert apart > 0.1, f"{importer}: the pendulum on FMU defaults is only {apart:.3g} rad from the importer's run"
    assert compare.differences(system, ours.table, theirs, importer)["pendulum.q"] <= TOL


def _ssd(path):
    return etree.fromstring(zipfile.ZipFile(path).read(ssp.SSD_NAME))


@pytest.mark.parametrize("name", SYSTEMS)
def test_one_named_set_carries_every_instances_parameters(name, tmp_path):
    system = load_named_system(name)
    root = _ssd(ssp.export_ssp(system, tmp_path / f"{name}.ssp"))
    assert ssp._parameter_set_names(root) == {ssp.PARAMETER_SET}
    on_system = root.find("ssd:System/ssd:ParameterBindings//ssv:ParameterSet", ssp.NS)
    dotted = {p.get("name") for p in on_system.iterfind(".//ssv:Parameter", ssp.NS)}
    assert dotted == {f"{i}.{p}" for i, inst in system.instances.items() for p in inst.parameters}


@pytest.mark.parametrize("name", SYSTEMS)
def test_connectors_only_for_what_is_connected_or_bound(name, tmp_path):
    """No connector for the supervisor's String path_file (unbound) nor an unconnected input."""
    system = load_named_system(name)
    root = _ssd(ssp.export_ssp(system, tmp_path / f"{name}.ssp"))
    for comp in root.iterfind(".//ssd:Component", ssp.NS):
        inst = comp.get("name")
        wired = {c.src_var for c in system.connections if c.src == inst} | {
            c.dst_var for c in system.connections if c.dst == inst
        }
        names = {c.get("name") for c in comp.iterfind("ssd:Connectors/ssd:Connector", ssp.NS)}
        assert names == wired | set(system.instances[inst].parameters), inst
    assert root.find(".//ssd:Connector[@name='path_file']", ssp.NS) is None
    master = root.find(
        "ssd:System/ssd:Annotations/ssc:Annotation[@type='org.openmodelica']//oms:FixedStepMaster", ssp.NS
    )
    assert float(master.get("stepSize")) == ssp.read_base_step(tmp_path / f"{name}.ssp")


def test_validation_finds_sets_of_several_names_and_a_dotted_name_for_nothing(tmp_path):
    root = _ssd(ssp.export_ssp(load_named_system("pendulum"), tmp_path / "p.ssp"))
    root.find(".//ssd:Component//ssv:ParameterSet", ssp.NS).set("name", "ref_parameters")
    root.find("ssd:System/ssd:ParameterBindings//ssv:Parameter", ssp.NS).set("name", "ref.no_such_parameter")
    broken = tmp_path / "broken.ssp"
    with zipfile.ZipFile(broken, "w") as z:
        z.writestr(ssp.SSD_NAME, etree.tostring(root))
    problems = ssp.validate(broken)
    assert any("ref_parameters" in p for p in problems), problems
    assert any("ref.no_such_parameter" in p for p in problems), problems


def test_ecos_refuses_an_ssp_whose_sets_have_several_names(tmp_path):
    """The failure the single name prevents: Ecos applies one set by name, so the runner refuses
    a file with several rather than run part of the parameters."""
    path = ssp.export_ssp(load_named_system("pendulum"), tmp_path / "p.ssp")
    root = _ssd(path)
    root.find(".//ssd:Component//ssv:ParameterSet", ssp.NS).set("name", "ref_parameters")
    with zipfile.ZipFile(path) as src, zipfile.ZipFile(tmp_path / "two.ssp", "w") as z:
        for item in src.namelist():
            z.writestr(item, etree.tostring(root) if item == ssp.SSD_NAME else src.read(item))
    with pytest.raises(ecos_runner.EcosError, match="one parameter set"):
        ecos_runner.run_ssp(tmp_path / "two.ssp", 0.01, {"pendulum": ["q"]})
