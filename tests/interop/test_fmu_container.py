"""The FMU container of fmu-manipulation-toolbox (`fmucontainer`): our FMUs and their connections
wrapped into one FMI 2.0 Co-Simulation FMU, run by fmpy's simulate_fmu, against the project master.

The container is written in the toolbox's own JSON description (its docs/user-guide/fmucontainer/
container.md): every embedded FMU under the instance's name ("path" maps the name to its file, so
one FMU embeds several times), the system's connections as "link", its parameters as "start", its
recorded variables exposed as outputs. What the container does, read from its runtime
(container/container.c) and held here:

- It is a fixed-step master with ONE internal step for every embedded FMU: each doStep of the
  container runs whole internal steps, each one a doStep of every FMU over that step, at time
  start + n * step. An FMU of a slower step (the supervisor's and TestSignal's 1 ms) is stepped at
  the container's step. So the master is run with every instance at the base tick (steps "*"),
  and without a step_size the toolbox takes the largest default step of the FMUs (all of ours can
  handle variable steps), which would step the 0.2 ms drives at 1 ms.
- "sequential" steps the FMUs one after the other in the order of the description, each one
  reading the outputs the previous ones just computed: the master's Gauss-Seidel. The master reads
  a source without inputs (the supervisor, TestSignal) at the start of its step, before it steps
  (cosim/model/schedule.py, late_publishers): in the container that is the source stepped last,
  so the others read its value of the previous internal step, its value at their own time.
  Without "sequential" every FMU reads the outputs of the previous internal step: the master's
  Jacobi.
- Units: none. The container's variables carry no unit (its modelDescription has no
  UnitDefinitions, every exposed Real is a bare <Real/>), and a link passes the value as it is
  whatever the units of its ends, where the master checks and converts them (cosim/model/units.py).
- FMI 3.0: an FMI 3.0 container (``fmi_version=3``) and our FMI 3.0 FMUs embedded in an FMI 2.0
  one run the pendulum like the FMI 2.0 ones; FMI 3.0 arrays (the supervisor's and the arm's
  q_ref, q, tau) it does not resolve into elements, so draw_m in FMI 3.0 does not build.

With those schedules matched, the container reproduces the master bitwise (both compute time as
start + n * step and hand every FMU the same step, the same inputs in the same order). Against the
systems as they are (supervisor / reference at 1 ms) the container cannot run the same schedule;
how far it lands is measured below, with the reason.
"""

from __future__ import annotations

import json
import shutil
from dataclasses import replace

import numpy as np
import pytest
from fmpy import read_model_description, simulate_fmu
from fmu_manipulation_toolbox.assembly import Assembly
from fmu_manipulation_toolbox.container.errors import FMUContainerError

from cosim.api import run_system
from cosim.model.schedule import schedule_for
from cosim.model.system import SYSTEMS_DIR, SystemFileError, load_named_system
from helpers.systems import load_or_skip, with_fmi3_fmus

pytestmark = pytest.mark.external


def exposed(inst: str, var: str) -> str:
    """The container output of a recorded variable (its inside names inst.var are taken by its links)."""
    return f"{inst}_{var}"


def exposed_port(system, inst: str, var: str) -> tuple[str, str]:
    """The port the container exposes for a recorded variable: an output as it is; a connected input
    (which the container cannot expose) by its source, whose value it is, passed on as it is."""
    for c in system.connections:
        if (c.dst, c.dst_var) == (inst, var):
            assert (c.factor, c.offset) == (1.0, 0.0), f"{inst}.{var}: a converted connection"
            return c.src, c.src_var
    return inst, var


def container_order(system) -> list[str]:
    """The master's Gauss-Seidel order, with the sources read at the start of their step moved last."""
    schedule = schedule_for(system)
    fed = {c.dst for c in system.connections}
    late = [n for n in schedule.names if n in schedule.late_get]
    assert not fed & set(late), f"{late}: a late source with inputs is not a container's last FMU"
    return [n for n in schedule.names if n not in late] + late


def start_value(value) -> str:
    return repr(float(value)) if isinstance(value, float) else str(int(value))


def description(system, order: list[str], sequential: bool, step_size: float | None) -> dict:
    """The toolbox's JSON container description of ``system``, its FMUs stepped in ``order``."""
    desc = {
        "name": f"{system.name}_container.fmu",
        "sequential": sequential,
        "auto_link": False,
        "auto_input": False,
        "auto_output": False,
        "fmu": order,
        "path": {n: system.instances[n].fmu.path.name for n in order},
        "link": [[c.src, c.src_var, c.dst, c.dst_var] for c in system.connections],
        "start": [
            [n, name, start_value(value)] for n in order for name, value in system.instances[n].parameters.items()
        ],
        "output": [[*exposed_port(system, inst, var), exposed(inst, var)] for inst, var in system.record],
    }
    if step_size is not None:
        desc["step_size"] = step_size
    return desc


def build_container(system, folder, order=None, sequential=True, step_size="base", fmi_version=2):
    """The FMI ``fmi_version`` container FMU of ``system`` built in ``folder`` (by default: the master's
    order, at its base tick)."""
    for inst in system.instances.values():
        shutil.copy(inst.fmu.path, folder / inst.fmu.path.name)
    step = system.base_tick if step_size == "base" else step_size
    desc = description(system, order or container_order(system), sequential, step)
    (folder / "container.json").write_text(json.dumps(desc, indent=1))
    Assembly("container.json", fmu_directory=folder).make_fmu(fmi_version=fmi_version)
    return folder / desc["name"]


def run_container(system, fmu) -> dict[str, np.ndarray]:
    """The container run by fmpy over the system's run, sampled at its record interval."""
    interval = system.record_ticks * system.base_tick
    names = [exposed(inst, var) for inst, var in system.record]
    rows = simulate_fmu(
        str(fmu), stop_time=system.stop_ticks * system.base_tick, output_interval=interval, output=names
    )
    table = {"time": rows["time"]}
    table.update({f"{inst}.{var}": rows[exposed(inst, var)].astype(float) for inst, var in system.record})
    return table


def largest_differences(ours: dict, theirs: dict) -> dict[str, float]:
    assert len(ours["time"]) == len(theirs["time"])
    np.testing.assert_allclose(theirs["time"], ours["time"], rtol=0, atol=1e-12)
    return {k: float(np.max(np.abs(theirs[k] - ours[k].astype(float)))) for k in ours if k != "time"}


@pytest.mark.parametrize(("name", "moving"), [("pendulum", "drive.tau"), ("draw_m", "arm.tau[1]")])
def test_sequential_container_is_the_gauss_seidel_master_bitwise(name, moving, tmp_path):
    system = load_or_skip(name, steps={"*": load_or_skip(name).base_tick})
    assert system.algorithm == "gauss-seidel"
    ours = run_system(system, report=False).table
    theirs = run_container(system, build_container(system, tmp_path))
    assert len(ours["time"]) > 1000
    diffs = largest_differences(ours, theirs)
    assert diffs == {k: 0.0 for k in diffs}, diffs
    assert np.ptp(ours[moving]) > 0.1  # a run that moved (N.m)


def test_parallel_container_is_the_jacobi_master_bitwise(tmp_path):
    system = load_or_skip("pendulum", steps={"*": 2e-4}, algorithm="jacobi")
    ours = run_system(system, report=False).table
    theirs = run_container(system, build_container(system, tmp_path, sequential=False))
    diffs = largest_differences(ours, theirs)
    assert diffs == {k: 0.0 for k in diffs}, diffs


def test_the_container_order_is_the_schedule(tmp_path):
    """The toolbox's own advice (its warning: "Topological order ... ref, drive, pendulum") steps the
    reference first, so the drive reads the reference one 0.2 ms step ahead of its own time: not the
    master's schedule (measured: pendulum.q 4.5e-4 rad, drive.tau 1.0e-3 N.m off). So the bitwise
    test above tells the two orders apart."""
    system = load_or_skip("pendulum", steps={"*": 2e-4})
    ours = run_system(system, report=False).table
    theirs = run_container(system, build_container(system, tmp_path, order=["ref", "drive", "pendulum"]))
    diffs = largest_differences(ours, theirs)
    assert diffs["ref.y"] == 0.0
    assert diffs["pendulum.q"] > 1e-4 and diffs["drive.tau"] > 1e-4, diffs


def test_an_fmi3_container_is_the_master_bitwise(tmp_path):
    system = load_or_skip("pendulum", steps={"*": 2e-4})
    fmu = build_container(system, tmp_path, fmi_version=3)
    assert read_model_description(str(fmu)).fmiVersion == "3.0"
    diffs = largest_differences(run_system(system, report=False).table, run_container(system, fmu))
    assert diffs == {k: 0.0 for k in diffs}, diffs


def test_our_fmi3_fmus_in_the_container_are_the_master_bitwise(tmp_path):
    system = load_or_skip(str(with_fmi3_fmus(SYSTEMS_DIR / "pendulum.toml", tmp_path / "system")), steps={"*": 2e-4})
    assert {inst.fmu.md.fmiVersion for inst in system.instances.values()} == {"3.0"}
    diffs = largest_differences(
        run_system(system, report=False).table, run_container(system, build_container(system, tmp_path))
    )
    assert diffs == {k: 0.0 for k in diffs}, diffs


def test_the_container_refuses_fmi3_arrays(tmp_path):
    """The FMI 3.0 supervisor and arm have arrays (q_ref, q, tau), which the container does not
    resolve into elements (its docs: "Arrays are not supported"): draw_m in FMI 3.0 does not build."""
    system = load_or_skip(str(with_fmi3_fmus(SYSTEMS_DIR / "draw_m.toml", tmp_path / "system")), steps={"*": 2e-4})
    with pytest.raises(FMUContainerError, match=r"q_ref\[1\]"):
        build_container(system, tmp_path)


# name, its angles [rad] and torques [N.m], and the largest difference of each measured (x 2.5)
AS_THEY_ARE = [
    ("pendulum", ["pendulum.q"], ["drive.tau"], 2.0e-5, 8.4e-3),
    ("draw_m", ["arm.q[1]", "arm.q[2]", "arm.q[3]"], ["arm.tau[1]", "arm.tau[2]", "arm.tau[3]"], 4.8e-8, 1.7e-3),
]


@pytest.mark.parametrize(("name", "angles", "torques", "angle_off", "torque_off"), AS_THEY_ARE)
def test_the_systems_as_they_are_run_close_but_not_equal(name, angles, torques, angle_off, torque_off, tmp_path):
    """The systems as their files have them step the reference (TestSignal, the supervisor) at 1 ms,
    which the master passes on held for five 0.2 ms steps; the container steps it at 0.2 ms, so the
    drives see a reference that moves every 0.2 ms: the difference is the hold of a smooth reference
    over 1 ms. The references themselves, sampled at 1 ms, their own times, agree but for the last
    bits of the time they reach in 0.2 ms steps instead of 1 ms ones (TestSignal: 3.1e-15 rad) and,
    for the supervisor, its inverse kinematics iterated from other warm starts (q_ref 3.9e-10 rad)."""
    system = load_or_skip(name)
    ours = run_system(system, report=False).table
    theirs = run_container(system, build_container(system, tmp_path))
    diffs = largest_differences(ours, theirs)
    assert 0 < max(diffs[k] for k in angles) < 2.5 * angle_off, diffs
    assert 0 < max(diffs[k] for k in torques) < 2.5 * torque_off, diffs
    references = [k for k in diffs if k.startswith(("ref.", "sup.q_ref", "sup.dq_ref"))]
    assert references and max(diffs[k] for k in references) < 1e-9, diffs


def test_the_container_steps_and_units(tmp_path):
    """Without a step_size the toolbox takes the largest default step of its FMUs (all of ours can
    vary their step): 1 ms, the drive's 0.2 ms loops stepped five times too long. Its variables carry
    no unit where ours do. Its default experiment stops where its first FMU's does (the drive's 1 s),
    not at the system's 4 s: its JSON description has no stop time."""
    system = load_or_skip("pendulum")
    md = read_model_description(str(build_container(system, tmp_path, step_size=None)))
    assert float(md.defaultExperiment.stepSize) == 1e-3
    drive = read_model_description(str(system.instances["drive"].fmu.path))
    assert container_order(system)[0] == "drive" and system.stop_ticks * system.base_tick == 4.0
    assert float(md.defaultExperiment.stopTime) == float(drive.defaultExperiment.stopTime) == 1.0
    assert not md.unitDefinitions
    ours = {v.name: v for v in drive.modelVariables}
    theirs = {v.name: v for v in md.modelVariables}
    assert ours["tau"].unit == "N.m" and theirs[exposed("drive", "tau")].unit is None


def test_the_container_links_any_units(tmp_path):
    """A link from an angle (rad) to a torque input (N.m) builds without a word from the toolbox;
    the master refuses the same connection before anything runs."""
    system_file = tmp_path / "pendulum.toml"
    text = (load_or_skip("pendulum").path).read_text()
    system_file.write_text(text + '\n[[connection]]\nfrom = "pendulum.q"\nto = "drive.tau_ff"\n')
    with pytest.raises(SystemFileError, match=r"(?s)tau_ff.*unit|unit.*tau_ff"):
        load_named_system(str(system_file))
    system = load_or_skip("pendulum")
    folder = tmp_path / "container"
    folder.mkdir()
    system.connections.append(
        replace(system.connections[-1], src="pendulum", src_var="q", dst="drive", dst_var="tau_ff")
    )
    md = read_model_description(str(build_container(system, folder)))
    assert md.coSimulation is not None


def test_a_communication_step_off_its_grid_is_answered_from_the_last_whole_step(tmp_path):
    """An importer stepping the 0.2 ms container by 0.3 ms: the container runs the whole internal
    steps that end by the requested time (one, then two, ...), warns, and answers with the values
    there, up to one step old, while its own time stays start + n * step: no drift, the same
    trajectory as the master's at 0.2 ms, bitwise."""
    system = load_or_skip("pendulum", steps={"*": 2e-4}, stop_time=0.6, record_interval=2e-4)
    ours = run_system(system, report=False).table
    fmu = build_container(system, tmp_path)
    names = [exposed("ref", "y"), exposed("pendulum", "q")]
    theirs = simulate_fmu(str(fmu), stop_time=0.6, output_interval=3e-4, output=names)
    whole_steps = np.floor(theirs["time"] / 2e-4 + 1e-6).astype(int)  # the steps that end by each time
    assert len(theirs) == 2001 and np.ptp(ours["ref.y"][whole_steps]) > 5e-3  # the swing began (rad)
    np.testing.assert_array_equal(theirs[names[0]], ours["ref.y"][whole_steps])
    np.testing.assert_array_equal(theirs[names[1]], ours["pendulum.q"][whole_steps])
