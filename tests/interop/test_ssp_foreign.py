"""An SSP written by a maintained third-party SSP library, pyssp-standard (PyPI; the test extra
installs it), not by our exporter nor by hand: the pendulum system (TestSignal + Motor8526Drive +
Pendulum) with connector units, a .ssv with its own ssv:Units (amplitude in deg, t_start in ms),
a .ssm renaming and scaling a value (ssc:LinearTransformation), ssd:Units and an OSP step
annotation, packaged with our FMUs by the library's SSP class. It runs from the command line
bitwise as the TOML pendulum system with the same values and schedule, and agrees with fmpy's own
SSP simulator on the same package.

What pyssp-standard 0.9.1 cannot write, worked around here and kept as findings:
- a Real parameter without a unit (``SSV.add_parameter`` puts ``unit=None`` into the attributes
  and lxml refuses): every Real here has a unit;
- a LinearTransformation without an offset: it writes ``offset="None"`` (the importer refuses
  that, naming the file: test_a_non_numeric_offset_is_refused_by_name); the offset is given;
- a component's annotations (``Component.as_element`` drops them): no osp:StepSizeHint, so the
  step comes from one osp:FixedStepAlgorithm on the system and ref's 1 ms from ``--step``;
- the SSP 1.0 schema's element order: it writes ssd:DefaultExperiment before ssd:Units, which
  fmpy's schema validation refuses; our importer takes the elements in any order. fmpy gets the
  same package without a DefaultExperiment (the stop time given to both instead).
"""

from __future__ import annotations

import math
import subprocess
import sys
import zipfile
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from cosim.api import run_system
from cosim.interop import ssp
from cosim.interop.ssp_read import load_ssp
from cosim.model.system import SystemFileError, load_named_system
from cosim.results.stream import read_signals
from helpers import ROOT

pyssp = pytest.importorskip("pyssp_standard", reason="pip install pyssp-standard")
from pyssp_standard.common_content_ssc import TypeInteger, TypeReal  # noqa: E402
from pyssp_standard.ssd import (  # noqa: E402
    Component,
    Connection,
    Connector,
    DefaultExperiment,
    ParameterBinding,
    ParameterMapping,
    System,
)
from pyssp_standard.unit import BaseUnit, Unit  # noqa: E402

FMUS = ROOT / "fmus"
AMPLITUDE_DEG = 68.75
OSP = "{http://opensimulationplatform.com/SSP/OSPAnnotations}"
WIRES = [
    ("ref.y", "drive.q_ref"),
    ("ref.dy", "drive.dq_ref"),
    ("pendulum.q", "drive.q_meas"),
    ("pendulum.dq", "drive.dq_meas"),
    ("drive.tau", "pendulum.tau"),
]
# what the .ssv and .ssm give, in the FMUs' own units (deg and ms converted, half_duration doubled)
REF_PARAMETERS = {"amplitude": AMPLITUDE_DEG * (math.pi / 180), "kind": 1, "t_start": 0.5, "duration": 1.0}


def _component(name: str, fmu: str, connectors, bindings=None):
    comp = Component()
    comp.name, comp.component_type, comp.source = name, "application/x-fmu-sharedlibrary", f"resources/{fmu}.fmu"
    comp.connectors = [Connector(name=n, kind=k, type_=t) for n, k, t in connectors]
    comp.parameter_bindings = bindings
    return comp


def _real(unit: str):
    return TypeReal(unit)


def _parameter_files(folder: Path, offset: str | float = 0.0) -> list[Path]:
    with pyssp.SSV(folder / "ref.ssv", mode="w") as ssv:
        ssv.add_parameter("amplitude_deg", "Real", value=AMPLITUDE_DEG, unit="deg")
        ssv.add_parameter("signal_kind", "Integer", value=1)
        ssv.add_parameter("t_start_ms", "Real", value=500.0, unit="ms")
        ssv.add_parameter("half_duration", "Real", value=0.5, unit="s")
        ssv.add_unit("deg", {"rad": 1, "factor": math.pi / 180})
        ssv.add_unit("ms")  # the library derives the base unit with pint: s, factor 0.001
        ssv.add_unit("s")
    with pyssp.SSM(folder / "ref.ssm", mode="w") as ssm:
        ssm.add_mapping("amplitude_deg", "amplitude")
        ssm.add_mapping("signal_kind", "kind")
        ssm.add_mapping("t_start_ms", "t_start")
        doubled = pyssp.Transformation("LinearTransformation", {"factor": 2.0, "offset": offset})
        ssm.add_mapping("half_duration", "duration", transformation=doubled)
    with pyssp.SSV(folder / "drive.ssv", mode="w") as ssv:
        ssv.add_parameter("mode", "Integer", value=2)
    return [folder / "ref.ssv", folder / "ref.ssm", folder / "drive.ssv"]


def _system() -> System:
    system = System(name="pendulum")
    ref_binding = ParameterBinding(
        source="resources/ref.ssv", parameter_mapping=ParameterMapping(source="resources/ref.ssm")
    )
    system.elements = [
        _component(
            "ref",
            "TestSignal",
            [
                ("y", "output", _real("rad")),
                ("dy", "output", _real("rad/s")),
                ("amplitude", "parameter", _real("rad")),
                ("kind", "parameter", TypeInteger()),
                ("t_start", "parameter", _real("s")),
                ("duration", "parameter", _real("s")),
            ],
            [ref_binding],
        ),
        _component(
            "drive",
            "Motor8526Drive",
            [
                ("q_ref", "input", _real("rad")),
                ("dq_ref", "input", _real("rad/s")),
                ("q_meas", "input", _real("rad")),
                ("dq_meas", "input", _real("rad/s")),
                ("tau", "output", _real("N.m")),
                ("mode", "parameter", TypeInteger()),
            ],
            [ParameterBinding(source="resources/drive.ssv")],
        ),
        _component(
            "pendulum",
            "Pendulum",
            [("q", "output", _real("rad")), ("dq", "output", _real("rad/s")), ("tau", "input", _real("N.m"))],
        ),
    ]
    for start, end in WIRES:
        (se, sc), (ee, ec) = start.split("."), end.split(".")
        system.connections.append(Connection(start_element=se, start_connector=sc, end_element=ee, end_connector=ec))
    step = pyssp.Annotation("com.opensimulationplatform")
    step.add_dict(f"{OSP}FixedStepAlgorithm", {"baseStepSize": "0.0002"})
    system.annotations.add_annotation(step)
    return system


UNITS = [
    ("rad", {"rad": 1}),
    ("deg", {"rad": 1, "factor": math.pi / 180}),
    ("s", {"s": 1}),
    ("rad/s", {"rad": 1, "s": -1}),
    ("N.m", {"kg": 1, "m": 2, "s": -2}),
]


def build_package(path: Path, *, experiment: bool = True, offset: str | float = 0.0) -> Path:
    """The pendulum SSP as pyssp-standard writes it (its SSP, SSD, SSV and SSM writers)."""
    parts = path.parent / f"{path.stem}-parts"
    parts.mkdir()
    files = _parameter_files(parts, offset)
    with pyssp.SSP(path, mode="w") as package:
        for fmu in ("TestSignal", "Motor8526Drive", "Pendulum"):
            package.add_resource(FMUS / f"{fmu}.fmu")
        for file in files:
            package.add_resource(file)
        with package.system_structure as ssd:
            ssd.name, ssd.version = "pendulum_pyssp", "1.0"
            ssd.system = _system()
            if experiment:
                ssd.default_experiment = DefaultExperiment()
                ssd.default_experiment.start_time, ssd.default_experiment.stop_time = 0.0, 2.0
            for name, base in UNITS:
                ssd.units.add_unit(Unit(name, BaseUnit(base)))
    return path


def test_the_library_wrote_the_package_itself(tmp_path):
    """The files come from pyssp-standard's writers (its generationTool stamp), with the units
    in the .ssv and a scaled mapping: what the importer is tested on below. Without the
    DefaultExperiment (which 0.9.1 puts before ssd:Units) the SSD is valid against the SSP 1.0
    schema fmpy ships."""
    assert ssp.validate(build_package(tmp_path / "valid.ssp", experiment=False)) == []
    z = zipfile.ZipFile(build_package(tmp_path / "p.ssp"))
    ssd = z.read("SystemStructure.ssd").decode()
    assert 'generationTool="pyssp_standard"' in ssd
    assert "<ssv:Units>" in z.read("resources/ref.ssv").decode()
    assert 'factor="2.0"' in z.read("resources/ref.ssm").decode()


def test_values_units_and_mapping_reach_the_fmus_in_their_units(tmp_path):
    system = load_ssp(build_package(tmp_path / "p.ssp"), unpack_dir=tmp_path / "unpacked")
    assert system.instances["ref"].parameters == REF_PARAMETERS
    assert system.instances["drive"].parameters == {"mode": 2}
    assert system.stop_time == 2.0 and system.base_tick == 2e-4
    assert any("osp:FixedStepAlgorithm" in n for n in system.notes)


def test_the_command_line_runs_it_bitwise_as_the_toml_pendulum_system(tmp_path):
    """Same FMUs, values and schedule (ref at 1 ms from --step, the others at 0.2 ms, Jacobi as
    the SSP reading chooses): the same master computes the same numbers, so bitwise."""
    path, out = build_package(tmp_path / "p.ssp"), tmp_path / "out"
    cmd = [sys.executable, str(ROOT / "cosim" / "run.py"), str(path), "--step", "ref=1e-3", "--out", str(out)]
    done = subprocess.run([*cmd, "--no-figures"], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    theirs = read_signals(out / "signals.npy")
    toml = load_named_system(
        "pendulum", {"stop_time": 2.0, "algorithm": "jacobi", "parameters": {"ref": REF_PARAMETERS}}
    )
    ours = run_system(toml)
    assert np.array_equal(theirs["time"], ours.time)
    for name in ("pendulum.q", "pendulum.dq", "drive.tau", "ref.y"):
        assert np.array_equal(theirs[name], ours[name]), name
    assert np.ptp(theirs["pendulum.q"]) > 1.0  # the 1.2 rad swing happened


def test_fmpy_simulate_ssp_on_the_same_package_agrees(tmp_path):
    """fmpy 0.3's SSP simulator reads the package's components and connections but applies none
    of its parameter bindings, mappings or units (only a parameter set given by the caller), runs
    every FMU at one step with Jacobi, starts inputs at 0 and accumulates time by additions. So it
    gets the values in SI from REF_PARAMETERS and our master the package as it is, both at 0.2 ms.
    Not bitwise: fmpy's communication points drift from k * h by ~1e-13 s after 10^4 additions,
    and TestSignal computes y(t) from t (seen: 2e-13 rad in q, 1.5e-11 N.m in tau); the tolerance
    1e-9 is far above that drift times the signals' rates and far below any schedule or value
    difference (a wrong step or a deg value taken as rad moves q by more than 1e-3)."""
    from fmpy.ssp.simulation import simulate_ssp

    path = build_package(tmp_path / "p.ssp", experiment=False)
    values = {**{f"ref.{k}": v for k, v in REF_PARAMETERS.items()}, "drive.mode": 2}
    given = SimpleNamespace(parameters=[SimpleNamespace(name=k, value=v) for k, v in values.items()])
    fmpy_run = simulate_ssp(str(path), stop_time=2.0, step_size=2e-4, parameter_set=given)
    ours = run_system(load_ssp(path, {"stop_time": 2.0}, unpack_dir=tmp_path / "unpacked"))
    # fmpy's row k holds the outputs after the step from its time k*h, that is at (k+1)*h
    at = np.arange(1, 2001) * 1e-3
    fmpy_rows = np.round(at / 2e-4).astype(int) - 1
    our_rows = np.searchsorted(ours.time, at - 1e-12)
    assert np.allclose(ours.time[our_rows], at, rtol=0, atol=1e-12)
    for name in ("pendulum.q", "pendulum.dq", "drive.tau"):
        assert np.allclose(ours[name][our_rows], fmpy_run[name][fmpy_rows], rtol=0, atol=1e-9), name
    assert np.ptp(fmpy_run["pendulum.q"]) > 1.0


def test_a_non_numeric_offset_is_refused_by_name(tmp_path):
    """pyssp-standard 0.9.1 writes offset="None" for a LinearTransformation given no offset: not
    a number (SSP 1.0: xs:double), refused naming the file and the entry, never a traceback."""
    path = build_package(tmp_path / "p.ssp", offset=None)
    assert 'offset="None"' in zipfile.ZipFile(path).read("resources/ref.ssm").decode()
    with pytest.raises(SystemFileError) as err:
        load_ssp(path, unpack_dir=tmp_path / "unpacked")
    assert "ref.ssm" in str(err.value) and "'half_duration'" in str(err.value) and "'None'" in str(err.value)
