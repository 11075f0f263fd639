"""What the end-to-end benchmark derives from its runs (analysis/benchmarks/end_to_end.py): the floor
of a run's parts, from its summary.json (the least wall time any scheduling of them on the
machine's cores could take), and one checkout's ratios over another's."""

from __future__ import annotations

import pytest

from analysis.benchmarks.end_to_end import _ratios, floor


def summary(import_s=0.4, loading=0.1, cosim=0.2, jobs=(0.6, 0.4)):
    return {
        "phases": {"startup": 0.1, "loading": loading, "co-simulation": cosim, "signals.csv": 0.05, "report": 0.05},
        "rendering": {
            "matplotlib_import_s": import_s,
            "warm_up_s": 0.02,
            "jobs": [{"job": f"job{k}", "cpu_s": cpu, "start_s": 0.5, "end_s": 1.0} for k, cpu in enumerate(jobs)],
        },
    }


def test_the_figures_wait_for_the_later_of_matplotlib_and_the_signals():
    # startup + max(import + warm-up, loading + co-simulation) + the jobs' CPU over the cores + report
    assert floor(summary(), cpus=2) == pytest.approx(0.1 + 0.42 + 0.5 + 0.05)
    assert floor(summary(import_s=0.1, cosim=0.5), cpus=2) == pytest.approx(0.1 + 0.6 + 0.5 + 0.05)
    assert floor(summary(), cpus=4) == pytest.approx(0.1 + 0.42 + 0.25 + 0.05)


def test_a_run_without_figures_or_phases_has_no_floor():
    no_jobs = summary(jobs=())
    assert floor(no_jobs, cpus=2) is None
    assert floor({"phases": {}, "rendering": summary()["rendering"]}, cpus=2) is None
    assert floor({}, cpus=2) is None


def test_ratios_are_min_over_min_and_median_over_median():
    a = {"end_to_end_s": {"min": 1.0, "median": 1.5}, "cpu_s": {"min": 2.0, "median": 3.0}}
    b = {"end_to_end_s": {"min": 1.25, "median": 1.5}, "cpu_s": {"min": 4.0, "median": 4.0}}
    assert _ratios(a, b) == ["end to end 0.800 (median 1.000)", "CPU 0.500 (median 0.750)"]
