"""Sweeps on Dask (cosim/mrobot/sweep.py): a complete table, failures kept beside the other runs, and a
reused FMU set (fmi2Reset between runs) giving exactly what fresh instances give."""

from __future__ import annotations

import contextlib
import csv

import numpy as np
import pytest

from cosim.api import master_for
from cosim.engine.master import CosimError
from cosim.model.system import load_system
from cosim.mrobot import sweep
from helpers import ROOT

DRAW_M = ROOT / "cosim" / "mrobot" / "systems" / "draw_m.toml"
STOP = 0.3  # s: short runs; the sweep machinery is what is tested


def test_grid_random_and_keys():
    g = sweep.grid({"a.x": [1, 2, 3], "step:b": [0.1, 0.2]})
    assert len(g) == 6 and g[0] == {"a.x": 1, "step:b": 0.1} and g[-1] == {"a.x": 3, "step:b": 0.2}
    r1 = sweep.random_sample({"a.x": (1.0, 2.0), "b.y": (1e-3, 1e-1, "log")}, 50, seed=3)
    assert r1 == sweep.random_sample({"a.x": (1.0, 2.0), "b.y": (1e-3, 1e-1, "log")}, 50, seed=3)
    assert all(1 <= p["a.x"] <= 2 and 1e-3 <= p["b.y"] <= 1e-1 for p in r1)
    o = sweep.overrides_for(
        ["sup", "drive1", "drive2", "arm"], {"drive*.Kp_q": 50.0, "step:arm": 1e-4, "stop_time": 2.0, "base_tick": 1e-4}
    )
    assert o["parameters"] == {"drive1": {"Kp_q": 50.0}, "drive2": {"Kp_q": 50.0}}
    assert o["steps"] == {"arm": 1e-4} and o["stop_time"] == 2.0 and o["base_tick"] == 1e-4
    with pytest.raises(ValueError, match="no instance matches"):
        sweep.overrides_for(["arm"], {"drive*.Kp_q": 1.0})
    assert len(sweep.default_spec(64).points) == 64


@pytest.mark.slow
def test_a_sweep_on_two_local_workers_gives_a_complete_table_and_keeps_a_failed_run(tmp_path):
    out = tmp_path / "sweep"
    argv = [
        "--grid",
        "drive*.Kp_q=80,137,200",
        "--grid",
        "arm.m3=0.3,-1.0",
        "--stop-time",
        str(STOP),
        "--workers",
        "2",
        "--out",
        str(out),
        "--no-progress",
    ]
    assert sweep.main(argv) == 1  # one value of m3 is refused by the FMU: exit status 1
    with open(out / "sweep.csv") as f:
        rows = list(csv.DictReader(f))
    assert [int(r["run"]) for r in rows] == list(range(6))
    good = [r for r in rows if float(r["arm.m3"]) > 0]
    bad = [r for r in rows if float(r["arm.m3"]) < 0]
    assert len(good) == len(bad) == 3
    assert all(r["status"] == "complete" and float(r["joint_error.max"]) > 0 for r in good)
    for r in bad:  # reported with its parameters and the FMU's own reason
        assert r["status"] == "failed" and "m3" in r["error"] and r["drive*.Kp_q"] and not r["joint_error.max"]
    # the gain changes the result (the table is not one run repeated)
    assert len({r["joint_error.max"] for r in good}) == 3
    assert len({r["worker"] for r in rows}) == 2  # both workers took runs
    assert (out / "sweep.png").stat().st_size > 1000


def _run(system, reuse: bool):
    m = master_for(system, progress=False)
    if reuse:
        m.loader = sweep.reused_fmu_set
    return m.run()


def test_a_reused_fmu_set_gives_the_results_of_fresh_instances():
    sweep._free_fmu_sets()
    a = load_system(DRAW_M, {"stop_time": STOP, "parameters": {"arm": {"m3": 0.6}}})
    b = load_system(DRAW_M, {"stop_time": 2 * STOP, "parameters": {"drive1": {"Kp_q": 70.0}}})
    bad = load_system(DRAW_M, {"stop_time": STOP, "parameters": {"arm": {"m3": -1.0}}})
    fresh = _run(a, reuse=False).table
    _run(b, reuse=True)  # loads the worker's set with b's parameters
    with pytest.raises(CosimError):
        _run(bad, reuse=True)  # refused on the reused set: the set stays usable
    assert len(sweep._FMU_SETS) == 1
    reused = _run(a, reuse=True).table  # reset, a's parameters: must be a fresh run of a
    assert len(sweep._FMU_SETS) == 1
    for k in fresh:
        assert np.array_equal(fresh[k], reused[k]), k
    sweep._free_fmu_sets()


@pytest.mark.slow
def test_runs_on_an_existing_scheduler(tmp_path):
    from dask.distributed import LocalCluster

    with LocalCluster(
        n_workers=1, threads_per_worker=1, processes=True, dashboard_address=":0", silence_logs=40
    ) as cluster:
        assert (
            sweep.main(
                [
                    "--scheduler",
                    cluster.scheduler_address,
                    "--grid",
                    "arm.m3=0.3,0.4",
                    "--stop-time",
                    str(STOP),
                    "--out",
                    str(tmp_path),
                    "--no-progress",
                ]
            )
            == 0
        )
    with open(tmp_path / "sweep.csv") as f:
        rows = list(csv.DictReader(f))
    assert [r["status"] for r in rows] == ["complete", "complete"]


def _listening(process) -> list[tuple[str, int]]:
    """(address, port) of every listening TCP socket of a process and its children."""
    import psutil

    sockets = []
    for p in [process, *process.children(recursive=True)]:
        with contextlib.suppress(psutil.NoSuchProcess):
            sockets += [c.laddr for c in p.net_connections(kind="inet") if c.status == psutil.CONN_LISTEN]
    return [(a.ip, a.port) for a in sockets]


def test_a_local_sweep_listens_on_the_loopback_address_only():
    """Scheduler, workers and the dashboard of a sweep's LocalCluster: every listening socket is on
    127.0.0.0/8 (Dask's default dashboard address ":0" is every interface), the dashboard among them."""
    import ipaddress

    import psutil

    with sweep.dask_client(workers=1) as client:
        sockets = _listening(psutil.Process())
        dashboard_port = client.scheduler_info()["services"].get("dashboard")
    assert sockets and dashboard_port in {port for _, port in sockets}
    outside = [(ip, port) for ip, port in sockets if not ipaddress.ip_address(ip).is_loopback]
    assert not outside, f"listening beyond this machine: {outside}"
