#!/usr/bin/env python3
"""The main job as a user waits for it: ``python cosim/run.py draw_m`` with every artefact
(signals.csv, the figures, the drawing video, summary.json), from the command's start to its exit,
beside the co-simulation's own wall time (the summary's ``wall_time``: loading, initialization,
stepping, writing the signals).

    python analysis/benchmarks/end_to_end.py                          this checkout, 3 rounds
    python analysis/benchmarks/end_to_end.py --against /work/main     and another checkout, interleaved,
                                                                      with this one's ratios over it
    python analysis/benchmarks/end_to_end.py --without-report         and this one with --no-report

Each round runs every checkout once, one after the other, so that a busy phase of a shared machine
hits all alike; the minimum and the median are shown. CPU is the user + system time of the
command and every process it waited for (the rendering workers, ffmpeg): on a loaded machine it
moves less than the wall time. Below them, where the time went: the startup (``run.py --help``:
the interpreter and the imports), the time after the run (summary.json's ``post_time``), and what
the render pool reports in summary.json's ``rendering`` (its matplotlib import and warm-up, each figure's CPU,
with ffmpeg's for the video, and wall time), as far as the checkout records them. Last, the floor
of the run's own parts (``floor``): how soon it could end on this machine's cores however well its
work were spread over them. The command runs with Python's bytecode cache as on a user's machine
(``COMMAND_ENV``).
``python analysis/benchmarks/bench.py`` reports the same measurement for this checkout beside its
other benchmarks.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
# The command runs as on a user's machine, where Python writes the bytecode cache of the modules
# it imports on the first run and reads it after. With PYTHONDONTWRITEBYTECODE set (some CI
# machines set it) every module changed since its cache was written would be compiled again in
# every run, and unequally in two checkouts compared; without it, each checkout's first round
# writes its cache.
COMMAND_ENV = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}


def _children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def run_once(
    root: Path, out: Path, scenario: str = "draw_m", stop_time: float | None = None, options: tuple[str, ...] = ()
) -> dict:
    """One timed ``python <root>/cosim/run.py <scenario> [options]`` into ``out``."""
    cmd = [sys.executable, str(root / "cosim" / "run.py"), scenario, "--out", str(out), "--no-progress", *options]
    if stop_time is not None:
        cmd += ["--stop-time", repr(stop_time)]
    cpu0, t0 = _children_cpu(), time.perf_counter()
    proc = subprocess.run(cmd, cwd=root, capture_output=True, text=True, env=COMMAND_ENV)
    wall, cpu = time.perf_counter() - t0, _children_cpu() - cpu0
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed ({proc.returncode}): {proc.stderr.strip()[-2000:]}")
    summary = json.loads((out / "summary.json").read_text())
    return {
        "end_to_end_s": wall,
        "cpu_s": cpu,
        "cosim_s": summary["wall_time"],
        "artefacts": sorted(p.name for p in out.iterdir() if not p.name.startswith(".")),
        "breakdown": breakdown(summary),
    }


def startup_once(root: Path) -> float:
    """Wall time of ``python <root>/cosim/run.py --help``: the interpreter and the command's imports."""
    t0 = time.perf_counter()
    subprocess.run(
        [sys.executable, str(root / "cosim" / "run.py"), "--help"],
        cwd=root,
        capture_output=True,
        check=True,
        env=COMMAND_ENV,
    )
    return time.perf_counter() - t0


def breakdown(summary: dict) -> dict:
    """Where a run's time went, from its summary.json: {what: seconds} (what a checkout records)."""
    out = {f"phase: {phase}": seconds for phase, seconds in (summary.get("phases") or {}).items()}
    out["after the run (post_time)"] = summary.get("post_time")
    rendering = summary.get("rendering") or {}
    out["matplotlib import (warm process)"] = rendering.get("matplotlib_import_s")
    out["its warm-up (the video's encoder)"] = rendering.get("warm_up_s")
    for job in rendering.get("jobs", []):
        out[f"{job['job']}: CPU"] = job["cpu_s"]
        out[f"{job['job']}: wall"] = job["end_s"] - job["start_s"]
    cpus = _cpus()
    out[f"floor on {cpus} cores (its parts)"] = floor(summary, cpus)
    return {k: v for k, v in out.items() if v is not None}


def _cpus() -> int:
    """The CPUs this process may run on, as cosim/mrobot/render.py counts its workers (not imported
    from it: this script times other checkouts too and imports none of the package it measures)."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


def floor(summary: dict, cpus: int) -> float | None:
    """A lower bound of a run's wall time from its parts (summary.json), whatever the scheduling on
    ``cpus`` cores: the figures start once matplotlib is imported (the warm process, started after
    the command's startup) and the signals are recorded (the system loaded, the co-simulation), all
    their CPU (with ffmpeg's) is spread over every core, and report.html is written after them.
    None for a run that records no such parts (one without figures, or an older checkout)."""
    phases, rendering = summary.get("phases") or {}, summary.get("rendering") or {}
    parts = ("startup", "loading", "co-simulation")
    if not rendering.get("jobs") or rendering.get("matplotlib_import_s") is None or any(p not in phases for p in parts):
        return None
    ready = max(rendering["matplotlib_import_s"] + rendering["warm_up_s"], phases["loading"] + phases["co-simulation"])
    drawing = sum(job["cpu_s"] for job in rendering["jobs"]) / cpus
    return phases["startup"] + ready + drawing + phases.get("report", 0.0)


def _stats(samples: list[float]) -> dict:
    return {"min": min(samples), "median": statistics.median(samples), "samples": samples}


def measure(
    checkouts: dict[str, Path],
    repeat: int = 3,
    scenario: str = "draw_m",
    stop_time: float | None = None,
    log=print,
    options: dict[str, tuple[str, ...]] | None = None,
) -> dict:
    """{label: {end_to_end_s, cpu_s, cosim_s: stats, artefacts}} over ``repeat`` interleaved rounds;
    ``options``: more options of the command line for some labels (``--no-report``)."""
    options = options or {}
    runs: dict = {label: [] for label in checkouts}
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(repeat):
            for k, (label, root) in enumerate(checkouts.items()):
                out = Path(tmp) / f"{k}-{r}"  # a label may be a path (--against)
                runs[label].append(run_once(Path(root), out, scenario, stop_time, options.get(label, ())))
                runs[label][-1]["startup_s"] = startup_once(Path(root))
            log(
                f"  round {r + 1}/{repeat}: "
                + ", ".join(
                    f"{label} {runs[label][-1]['end_to_end_s']:.2f} s "
                    f"(co-simulation {runs[label][-1]['cosim_s']:.2f} s)"
                    for label in checkouts
                )
            )
    return {
        label: {
            **{k: _stats([x[k] for x in rs]) for k in ("end_to_end_s", "cpu_s", "cosim_s", "startup_s")},
            "breakdown": {
                k: _stats([x["breakdown"][k] for x in rs if k in x["breakdown"]]) for k in rs[-1]["breakdown"]
            },
            "checkout": str(checkouts[label]),
            "artefacts": rs[-1]["artefacts"],
        }
        for label, rs in runs.items()
    }


def print_table(res: dict, scenario: str = "draw_m") -> None:
    print(f"python cosim/run.py {scenario}, every artefact      min [s]  median [s]")
    for label, r in res.items():
        for key, what in (
            ("end_to_end_s", "end to end (wall)"),
            ("cosim_s", "co-simulation (summary wall_time)"),
            ("cpu_s", "CPU, every process"),
            ("startup_s", "startup (run.py --help)"),
        ):
            print(f"  {label:10s} {what:34s}{r[key]['min']:8.3f}{r[key]['median']:11.3f}")
        for what, st in r["breakdown"].items():
            print(f"  {label:10s}   {what:32s}{st['min']:8.3f}{st['median']:11.3f}")
        print(f"  {label:10s} artefacts: {', '.join(r['artefacts'])}")
    first, *others = res
    for label in others:
        print(f"  {first} over {label}: " + "; ".join(_ratios(res[first], res[label])))


def _ratios(a: dict, b: dict) -> list[str]:
    """The end-to-end wall and CPU of run ``a`` over ``b``, min over min and median over median."""
    return [
        f"{what} {a[key]['min'] / b[key]['min']:.3f} (median {a[key]['median'] / b[key]['median']:.3f})"
        for key, what in (("end_to_end_s", "end to end"), ("cpu_s", "CPU"))
    ]


def script_parser(script: str, doc: str | None) -> argparse.ArgumentParser:
    """The command line of a benchmark script, run as ``python <its path in the checkout>``,
    with its module docstring as the help (bench.py's too)."""
    return argparse.ArgumentParser(
        prog=f"python {Path(script).resolve().relative_to(ROOT)}",
        description=doc,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )


def main(argv=None) -> int:
    ap = script_parser(__file__, __doc__)
    ap.add_argument(
        "--against",
        type=Path,
        action="append",
        default=[],
        metavar="CHECKOUT",
        help="another checkout of the project to time the same way (repeatable)",
    )
    ap.add_argument("--repeat", type=int, default=3, help="rounds (min and median shown)")
    ap.add_argument("--scenario", default="draw_m")
    ap.add_argument("--stop-time", type=float, help="simulated time (default: the system file's)")
    ap.add_argument("--out", type=Path, help="also write the results as JSON here")
    ap.add_argument(
        "--without-report", action="store_true", help="also time this checkout with --no-report (no report.html)"
    )
    args = ap.parse_args(argv)
    checkouts = {"this": ROOT, **{str(p): p.resolve() for p in args.against}}
    options = {}
    if args.without_report:
        checkouts["no report"], options["no report"] = ROOT, ("--no-report",)
    res = measure(checkouts, args.repeat, args.scenario, args.stop_time, options=options)
    print_table(res, args.scenario)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(res, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
