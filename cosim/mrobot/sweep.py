#!/usr/bin/env python3
"""Parameter sweeps and Monte-Carlo runs of a co-simulated system on Dask distributed.

    python cosim/run.py sweep                                  (the default: draw_m, 8 x 8 grid)
    python -m cosim.mrobot.sweep --grid 'drive*.Kp_q=60,120,240' --grid arm.m3=0.2,0.5
    python -m cosim.mrobot.sweep --random 32 --range arm.m3=0.2:0.8 --range 'drive*.Kp_v=20:60:log' --seed 1
    python -m cosim.mrobot.sweep --grid step:sup=1e-3,2e-3 --scheduler tcp://10.0.0.5:8786

A key is ``instance.parameter`` (the instance may be a glob, or globs joined by ``|``:
``drive*.Kp_q`` sets every drive),
``step:instance`` (communication step [s], a glob too), ``base_tick`` or ``stop_time``. ``--grid`` takes the
cartesian product of its value lists; ``--random N`` samples N points uniformly (``:log``
log-uniformly) from the ``--range`` bounds with a seeded generator, so a sample is reproducible.

Runs go to a Dask LocalCluster (one single-threaded worker process per core by default,
``--workers``) or to an existing scheduler (``--scheduler ADDRESS``; its workers need this project
installed, ``pip install -e .``). Each worker process keeps ONE loaded FMU set per system file and
reuses it for every run it gets: the instances are reset with fmi2Reset and given the run's
parameters, instead of being unzipped, loaded and instantiated again (tests check that a reused
set gives the same results, bit for bit, as fresh instances).

A failed run (an FMU refusing a parameter, a step failing, a worker dying) becomes a row with
status "failed" and the error, beside its parameters; the other runs are kept. Results: one CSV
table (one row per run: parameters, status, wall time, the scenario's metrics) and a plot, in
results/sweep/<system>/ or ``--out``.
"""

from __future__ import annotations

import argparse
import atexit
import contextlib
import csv
import fnmatch
import itertools
import math
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

FIXED_COLUMNS = ["run", "status", "error", "wall_s", "worker"]


# ------------------------------------------------------------------------------ the sweep spec
@dataclass
class SweepSpec:
    """What to run: a system (name in cosim/mrobot/systems/ or path) and one dict of values per run."""

    system: str
    points: list  # [{key: value}]
    base: dict = field(default_factory=dict)  # values every run gets (e.g. stop_time)

    @property
    def keys(self) -> list[str]:
        seen: dict = {}
        for p in self.points:
            for k in p:
                seen.setdefault(k, None)
        return list(seen)


def grid(axes: dict[str, list]) -> list[dict]:
    """Cartesian product of the axes, in order (the last axis varies fastest)."""
    keys = list(axes)
    return [dict(zip(keys, combo)) for combo in itertools.product(*(axes[k] for k in keys))]


def random_sample(ranges: dict[str, tuple], n: int, seed: int = 0) -> list[dict]:
    """n points, each key uniform in (lo, hi), or log-uniform for (lo, hi, "log")."""
    rng = np.random.default_rng(seed)
    points = [{} for _ in range(n)]
    for key, r in ranges.items():
        lo, hi = float(r[0]), float(r[1])
        if len(r) > 2 and r[2] == "log":
            values = np.exp(rng.uniform(math.log(lo), math.log(hi), n))
        else:
            values = rng.uniform(lo, hi, n)
        for p, v in zip(points, values):
            p[key] = float(v)
    return points


def default_spec(runs: int = 64, system: str = "draw_m") -> SweepSpec:
    """The benchmark's sweep: position gain of all drives x payload (mass of link 3), as square
    a grid as ``runs`` allows (64 -> 8 x 8); values around the defaults (Kp_q = 137 1/s, m3 = 0.35 kg)."""
    a = max(1, int(math.isqrt(runs)))
    b = max(1, runs // a)
    points = grid(
        {
            "drive*.Kp_q": [float(x) for x in np.geomspace(60.0, 240.0, a)],
            "arm.m3": [float(x) for x in np.linspace(0.2, 0.8, b)],
        }
    )
    return SweepSpec(system=system, points=points[:runs])


def overrides_for(system_raw_instances: list[str], point: dict, base: dict | None = None) -> dict:
    """A point {key: value} as load_system overrides; globs expand over the instance names."""
    out: dict = {"parameters": {}, "steps": {}}
    for key, value in {**(base or {}), **point}.items():
        if key in ("stop_time", "base_tick"):
            out[key] = value
            continue
        if key.startswith("step:"):
            pattern, target = key[5:], "steps"
        else:
            pattern, sep, param = key.partition(".")
            if not sep or not param:
                raise ValueError(f"sweep key {key!r} is not instance.parameter, step:instance, base_tick or stop_time")
            target = "parameters"
        names = [n for n in system_raw_instances if any(fnmatch.fnmatchcase(n, pat) for pat in pattern.split("|"))]
        if not names:
            raise ValueError(
                f"sweep key {key!r}: no instance matches {pattern!r} (instances: {', '.join(system_raw_instances)})"
            )
        for n in names:
            if target == "steps":
                out["steps"][n] = value
            else:
                out["parameters"].setdefault(n, {})[param] = value
    return out


# ---------------------------------------------------------------------- worker side: one FMU set
_FMU_SETS: dict = {}  # per worker process: key of a system's FMU set -> LoadedSystem


def _set_key(system) -> tuple:
    """Same instances of the same FMU files (unchanged on disk): the loaded set can be reused."""
    return tuple((n, str(i.fmu.path), i.fmu.path.stat().st_mtime_ns) for n, i in system.instances.items())


class _Borrowed:
    """A worker's cached LoadedSystem lent to one run: the master closes it, which keeps it."""

    def __init__(self, loaded):
        self.instances, self.system = loaded.instances, loaded.system

    def close(self) -> None:
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def reused_fmu_set(system):
    """The worker's FMU set for ``system``: loaded once, then fmi2Reset and this run's parameters
    applied (fmi2Reset returns every value to its start value, so only the run's own parameters
    differ from a fresh instance). A set that cannot be reset is freed and loaded anew."""
    from cosim.fmi.loading import LoadedSystem

    key = _set_key(system)
    loaded = _FMU_SETS.get(key)
    if loaded is None:
        loaded = _FMU_SETS[key] = LoadedSystem(system)  # instantiates and applies the parameters
        return _Borrowed(loaded)
    try:
        for li in loaded.instances.values():
            li.reset()
    except Exception:  # noqa: BLE001 - an instance that cannot be reset is replaced, not reused
        del _FMU_SETS[key]
        loaded.close()
        return reused_fmu_set(system)
    for name, li in loaded.instances.items():
        li.log.clear()
        li.apply_parameters(system.instances[name].parameters)  # FmuError: this run fails alone
    return _Borrowed(loaded)


@atexit.register
def _free_fmu_sets() -> None:
    while _FMU_SETS:
        _FMU_SETS.popitem()[1].close()


def _metrics(table: dict, system) -> dict:
    """The scenario's own metrics when the system is a scenario, flattened to numbers; else the
    final value of every recorded variable."""
    from cosim.mrobot.scenarios import SCENARIOS

    scenario = SCENARIOS.get(system.name)
    if scenario is None:
        return {f"final:{k}": float(v[-1]) for k, v in table.items() if k != "time" and len(v)}
    with contextlib.redirect_stdout(None):
        metrics, _ = scenario.post(table, system, Path("."), {"figures": False, "video": False})
    flat: dict = {}

    def walk(prefix, x):
        if isinstance(x, dict):
            for k, v in x.items():
                walk(f"{prefix}{k}.", v)
        elif isinstance(x, (list, tuple)):
            for k, v in enumerate(x):
                walk(f"{prefix}{k + 1}.", v)
        elif isinstance(x, (bool, int, float, np.floating, np.integer)) and x is not None:
            flat[prefix[:-1]] = float(x)

    walk("", metrics)
    return flat


_SYSTEM_NAMES: dict = {}  # per process: system name -> (file, instance names), for the globs


def _system_names(system_name: str) -> tuple:
    from cosim.model.system import load_named_system

    if system_name not in _SYSTEM_NAMES:
        system = load_named_system(system_name)
        _SYSTEM_NAMES[system_name] = (system.path, list(system.instances))
    return _SYSTEM_NAMES[system_name]


def run_point(system_name: str, point: dict, base: dict, index: int, reuse: bool = True) -> dict:
    """One run on this worker: a row {run, status, error, wall_s, worker, <point>, <metrics>}.
    Never raises: a failure is the row's status and error."""
    from cosim.api import master_for
    from cosim.engine.master import CosimError
    from cosim.model.system import load_system

    row = {"run": index, **point, "status": "failed", "error": "", "worker": f"{os.uname().nodename}:{os.getpid()}"}
    t0 = time.perf_counter()
    try:
        path, names = _system_names(system_name)
        system = load_system(path, overrides_for(names, point, base))
        master = master_for(system, progress=False)
        if reuse:
            master.loader = reused_fmu_set  # see Master.loader
        result = master.run()
        row.update(status=result.status, **_metrics(result.table, system))
    except CosimError as exc:
        row["error"] = str(exc.cause).splitlines()[0] + " | " + " / ".join(exc.cause.log[-2:])
    except Exception as exc:  # noqa: BLE001 - any failure of one run is reported in its row
        row["error"] = f"{type(exc).__name__}: {exc}".replace("\n", " / ")
    row["wall_s"] = time.perf_counter() - t0
    return row


# ---------------------------------------------------------------------------- client side
# Where a fresh LocalCluster serves its dashboard: this machine only, on a free port. Dask's own
# default (":0") binds every interface, showing the sweep's tasks and logs to the whole network.
LOOPBACK_DASHBOARD = "127.0.0.1:0"


@contextlib.contextmanager
def dask_client(workers: int | None = None, scheduler: str | None = None, dashboard: str = LOOPBACK_DASHBOARD):
    """A Dask client: on ``scheduler`` if given, else on a fresh LocalCluster of ``workers``
    single-threaded worker processes (FMU calls hold no Python state to share; processes keep
    every worker's FMU instances apart), scheduler and workers on the loopback address and the
    dashboard at ``dashboard`` (host:port; Dask has no way to run a LocalCluster without one here:
    given no address it serves one on 127.0.0.1:8787)."""
    from dask.distributed import Client, LocalCluster

    if scheduler:
        with Client(scheduler) as client:
            yield client
        return
    n = workers or os.cpu_count() or 1
    with (
        LocalCluster(
            n_workers=n,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address=dashboard,
            silence_logs=40,
        ) as cluster,
        Client(cluster) as client,
    ):
        yield client


def run_sweep(
    spec: SweepSpec,
    workers: int | None = None,
    scheduler: str | None = None,
    progress: bool = True,
    reuse: bool = True,
    client=None,
    dashboard: str = LOOPBACK_DASHBOARD,
) -> list[dict]:
    """Run every point of ``spec``; rows in run order (failed runs included). ``dashboard``: see
    dask_client."""
    from dask.distributed import as_completed

    rows: dict[int, dict] = {}
    with contextlib.nullcontext(client) if client is not None else dask_client(workers, scheduler, dashboard) as c:
        futures = {
            c.submit(run_point, spec.system, p, spec.base, k, reuse, pure=False): k for k, p in enumerate(spec.points)
        }
        bar = None
        if progress:
            from tqdm import tqdm

            bar = tqdm(total=len(futures), unit="run", desc=f"sweep {spec.system}")
        for fut in as_completed(futures):
            k = futures[fut]
            try:
                rows[k] = fut.result()
            except Exception as exc:  # noqa: BLE001 - e.g. the worker died: this run only is lost
                rows[k] = {
                    "run": k,
                    **spec.points[k],
                    "status": "failed",
                    "wall_s": float("nan"),
                    "error": f"{type(exc).__name__}: {exc}".replace("\n", " / "),
                    "worker": "",
                }
            if bar is not None:
                bar.update(1)
                bar.set_postfix(failed=sum(r["status"] != "complete" for r in rows.values()))
        if bar is not None:
            bar.close()
    return [rows[k] for k in sorted(rows)]


def write_table(rows: list[dict], path: Path, keys: list[str]) -> Path:
    metrics = sorted({k for r in rows for k in r} - set(FIXED_COLUMNS) - set(keys))
    columns = ["run"] + keys + ["status", "wall_s"] + metrics + ["worker", "error"]
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=columns, extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow({c: r.get(c, "") for c in columns})
    os.replace(tmp, path)
    return path


def plot(rows: list[dict], keys: list[str], metric: str, path: Path) -> Path | None:
    """``metric`` against the first swept key, one line or colour per value of the second."""
    from cosim.mrobot.plots import agg_figure

    if not keys:
        return None
    ok = [r for r in rows if r["status"] == "complete" and metric in r]
    bad = [r for r in rows if r["status"] != "complete"]
    fig = agg_figure(figsize=(7, 4.5))
    ax = fig.subplots()
    x = keys[0]
    if len(keys) > 1 and len({r[keys[1]] for r in ok}) <= 12:
        for v in sorted({r[keys[1]] for r in ok}):
            sel = sorted((r for r in ok if r[keys[1]] == v), key=lambda r: r[x])
            ax.plot([r[x] for r in sel], [r[metric] for r in sel], "o-", ms=4, label=f"{keys[1]} = {v:.4g}")
        ax.legend(fontsize=7)
    else:
        sc = ax.scatter(
            [r[x] for r in ok], [r[metric] for r in ok], c=[r[keys[1]] for r in ok] if len(keys) > 1 else None, s=14
        )
        if len(keys) > 1:
            fig.colorbar(sc, ax=ax, label=keys[1])
    for r in bad:
        ax.axvline(r[x], color="red", alpha=0.4, lw=1)
    ax.set_xlabel(x)
    ax.set_ylabel(metric)
    ax.set_title(f"{metric} over {x}: {len(ok)} runs" + (f", {len(bad)} failed (red lines)" if bad else ""))
    ax.grid(True, alpha=0.3)
    if all(r[x] > 0 for r in ok) and ok and max(r[x] for r in ok) / min(r[x] for r in ok) > 5:
        ax.set_xscale("log")
    if ok and all(r[metric] > 0 for r in ok):
        ax.set_yscale("log")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    return path


# --------------------------------------------------------------------------------------- CLI
def _values(text: str) -> list:
    from cosim.mrobot.scenarios import parse_value

    return [parse_value(v) for v in text.split(",") if v.strip()]


def _pair(item: str, what: str) -> tuple[str, str]:
    key, sep, value = item.partition("=")
    if not sep or not key or not value:
        raise SystemExit(f"{what} {item!r} is not KEY=VALUES")
    return key, value


def spec_from_args(args) -> SweepSpec:
    if args.random:
        ranges = {}
        for item in args.range or []:
            key, text = _pair(item, "--range")
            parts = text.split(":")
            if len(parts) not in (2, 3) or (len(parts) == 3 and parts[2] != "log"):
                raise SystemExit(f"--range {item!r}: expected KEY=LO:HI or KEY=LO:HI:log")
            ranges[key] = (float(parts[0]), float(parts[1]), *parts[2:])
        if not ranges:
            raise SystemExit("--random needs at least one --range KEY=LO:HI")
        points = random_sample(ranges, args.random, args.seed)
    elif args.grid:
        points = grid({k: _values(v) for k, v in (_pair(g, "--grid") for g in args.grid)})
    else:
        return SweepSpec(
            **{
                **default_spec(args.runs, args.system).__dict__,
                "base": {"stop_time": args.stop_time} if args.stop_time else {},
            }
        )
    return SweepSpec(system=args.system, points=points, base={"stop_time": args.stop_time} if args.stop_time else {})


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(
        prog="python cosim/run.py sweep", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--system", default="draw_m", help="system name in cosim/mrobot/systems/ or a .toml path")
    ap.add_argument("--grid", action="append", metavar="KEY=V1,V2,..", help="a grid axis; repeatable")
    ap.add_argument("--random", type=int, metavar="N", help="N random points from the --range bounds")
    ap.add_argument("--range", action="append", metavar="KEY=LO:HI[:log]", help="a sampled key; repeatable")
    ap.add_argument("--seed", type=int, default=0, help="random generator seed")
    ap.add_argument("--runs", type=int, default=64, help="runs of the default sweep (no --grid / --random)")
    ap.add_argument("--stop-time", type=float, help="simulated time of every run [s]")
    ap.add_argument("--workers", type=int, help="LocalCluster worker processes (default: one per CPU)")
    ap.add_argument("--scheduler", metavar="ADDRESS", help="an existing Dask scheduler, e.g. tcp://host:8786")
    ap.add_argument(
        "--dashboard",
        default=LOOPBACK_DASHBOARD,
        metavar="HOST:PORT",
        help=f"where a fresh LocalCluster serves its Dask dashboard (default {LOOPBACK_DASHBOARD}: this machine "
        "only, a free port; ':0' every interface)",
    )
    ap.add_argument("--fresh", action="store_true", help="load fresh FMU instances for every run (no reuse)")
    ap.add_argument("--metric", help="metric to plot (default: joint_error.max when present)")
    ap.add_argument("--out", type=Path, help="output folder (default: results/sweep/<system>/)")
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    args = ap.parse_args(argv)
    spec = spec_from_args(args)
    from cosim.model.system import load_named_system

    system = load_named_system(spec.system)  # fails early on a bad system or sweep key
    try:
        for p in spec.points[:1]:
            overrides_for(list(system.instances), p, spec.base)
    except ValueError as exc:
        raise SystemExit(f"python cosim/run.py sweep: {exc}") from None
    from cosim.locations import results_dir

    out = args.out or results_dir() / "sweep" / system.name
    print(
        f"sweep {system.name}: {len(spec.points)} runs over {', '.join(spec.keys)} on "
        f"{args.scheduler or f'a LocalCluster of {args.workers or os.cpu_count()} workers'}"
    )
    t0 = time.perf_counter()
    rows = run_sweep(
        spec,
        args.workers,
        args.scheduler,
        progress=not args.no_progress,
        reuse=not args.fresh,
        dashboard=args.dashboard,
    )
    wall = time.perf_counter() - t0
    table = write_table(rows, out / "sweep.csv", spec.keys)
    metrics = sorted({k for r in rows for k in r} - set(FIXED_COLUMNS) - set(spec.keys))
    metric = args.metric or next(
        (m for m in ("joint_error.max", "tracking.max") if m in metrics), metrics[0] if metrics else None
    )
    fig = plot(rows, spec.keys, metric, out / "sweep.png") if metric else None
    failed = [r for r in rows if r["status"] != "complete"]
    print(
        f"{len(rows) - len(failed)} of {len(rows)} runs complete in {wall:.1f} s; table {table}"
        + (f", plot {fig} ({metric})" if fig else "")
    )
    for r in failed:
        print(f"  run {r['run']} failed ({', '.join(f'{k} = {r[k]!r}' for k in spec.keys)}): {r['error']}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
