"""The benchmark command runs end to end and writes its JSON (a smoke test: nothing is timed here;
the timings and targets are in the benchmark's own output, python analysis/benchmarks/bench.py)."""

from __future__ import annotations

import json
import shutil

import pytest

from analysis.benchmarks import bench
from analysis.benchmarks.plan import FLOOR
from helpers import require_built

pytestmark = [pytest.mark.slow, pytest.mark.external]  # libcosim and the bare C master, end to end


def test_bench_writes_every_measurement_and_verdict(tmp_path, built_fmus):
    require_built(FLOOR)
    out = tmp_path / "bench.json"
    assert (
        bench.main(
            # every part at a short simulated time: this is the command's smoke test, not its timing
            [
                *("--stop-time", "0.5", "--repeat", "1", "--linearity", "0.2", "0.4", "--sweep-runs", "0"),
                *("--recording-stop-time", "1", "--checkpoint-stop-time", "1", "--out", str(out)),
            ]
        )
        == 0
    )
    res = json.loads(out.read_text())
    b = res["benchmark"]
    assert b["simulated_s"] == 0.5 and b["doStep_calls"] == 0.5 / 2e-4 * 4 + 0.5 / 1e-3
    for kind in ("master", "libcosim", "floor"):
        assert b[kind]["loop_wall_s"]["min"] > 0 and b[kind]["per_step_us"] > 0
    assert b["master"]["engine"] == "native"
    assert b["master_matches_floor_bitwise"] is True  # the same schedule, bit for bit
    assert set(b["ratios"]) == {"master_over_libcosim", "master_over_floor"}
    assert [r["simulated_s"] for r in res["linearity"]["runs"]] == [0.2, 0.4]
    assert res["accuracy"]["kept_sup"]["joint_error_max_rad"] < res["accuracy"]["all_parts_at_h"]["joint_error_max_rad"]
    assert res["accuracy"]["tracking"]["targets"]["joint_error_max"] == 1e-6  # the draw_m targets, in the output too
    assert any("draw_m joint error" in k for k in res["verdicts"])
    assert any("libcosim" in k for k in res["verdicts"]) and any("floor" in k for k in res["verdicts"])
    e = res["end_to_end"]  # the main job with every artefact, beside its co-simulation
    assert {"signals.csv", "summary.json", "drawing.mp4", "drawn_path_3d.png"} <= set(e["artefacts"])
    assert e["end_to_end_s"]["min"] > e["cosim_s"]["min"] > 0 and e["cpu_s"]["min"] > 0
    # the floor of the run's parts is a lower bound of the same run's wall time (one round: the
    # same run), to the startup's clock tick (/proc's 10 ms)
    (floor,) = [st for what, st in e["breakdown"].items() if what.startswith("floor on ")]
    assert 0 < floor["min"] <= e["end_to_end_s"]["min"] + 0.01


@pytest.mark.skipif(shutil.which("valgrind") is None, reason="valgrind is not installed")
def test_only_fmi3_times_and_counts_fmi3_against_fmi2_alone(tmp_path, built_fmus):
    out = tmp_path / "fmi3.json"
    options = ("--only-fmi3", "--stop-time", "0.5", "--repeat", "1", "--instructions", "0.1", "--out", str(out))
    assert bench.main(list(options)) == 0
    res = json.loads(out.read_text())
    assert "benchmark" not in res  # nothing else ran
    timed, counted = res["fmi3"], res["fmi3_instructions"]
    assert timed["same_results"] and counted["same_results"]  # the two FMI versions compute the same bits
    assert timed["fmi2"]["min"] > 0 and timed["fmi3"]["min"] > 0 and counted["simulated_s"] == 0.1
    # 0.1 s of draw_m is 2000 doSteps of FMUs doing real work: millions of instructions, about as many
    # with either version (the ratio is the figure; this only says it counts the loop of each)
    assert counted["fmi2"] > 10**6 and 0.9 < counted["fmi3_over_fmi2"] < 1.5
    assert set(res["verdicts"]) == {
        "FMI 3.0 loop <= 1.05 x FMI 2.0 loop",
        "FMI 3.0 loop <= 1.05 x FMI 2.0 loop in instructions (callgrind)",
    }
