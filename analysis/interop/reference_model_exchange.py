"""The FMI project's reference FMUs (modelica/Reference-FMUs, built from source) as Model Exchange
instances in the master, against fmpy's simulate_fmu(fmi_type="ModelExchange") at the same
tolerance, maximum step and output grid, and the bouncing ball's bounces against their analytic
times. Not part of the test suite (the FMUs are not in this repository):

    python analysis/interop/reference_model_exchange.py BUILD_FMI2/fmus BUILD_FMI3/fmus [RTOL]
"""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path

import numpy as np
from fmpy import simulate_fmu

from cosim.api import master_for
from cosim.engine.master import CosimError
from cosim.model.system import load_system

CASES = {  # FMU: stop time (s), step and output interval (s), outputs compared
    "BouncingBall": (3.0, 0.01, ["h", "v"]),
    "VanDerPol": (20.0, 0.01, ["x0", "x1"]),
    "Dahlquist": (10.0, 0.1, ["x"]),
    "Stair": (8.5, 0.1, ["counter"]),  # the FMU ends the simulation at 9 s (run separately below)
}


def system_file(fmu: Path, folder: Path, stop: float, step: float, outputs: list[str], rtol: float) -> Path:
    """A one-instance system: the FMU as Model Exchange, fmpy's maximum step (stop time / 50)."""
    path = folder / f"{fmu.stem}.toml"
    variables = ", ".join(f'"m.{v}"' for v in outputs)
    path.write_text(
        f'name = "{fmu.stem}"\nstop_time = {stop!r}\nbase_tick = {step!r}\n\n[[instance]]\nname = "m"\n'
        f'fmu = "{fmu}"\nstep = {step!r}\ninterface = "ModelExchange"\nrelative_tolerance = {rtol!r}\n'
        f"max_step = {stop / 50!r}\n\n[record]\ninterval = {step!r}\nvariables = [{variables}]\n"
    )
    return path


def bounce_times(h0: float = 1.0, g: float = 9.81, e: float = 0.7, v_min: float = 0.1) -> np.ndarray:
    """The reference BouncingBall's bounces: free fall from h0, each bounce's speed times e, until
    it is below v_min (where the FMU stops the ball)."""
    times, v = [math.sqrt(2 * h0 / g)], math.sqrt(2 * h0 * g)
    while (v := v * e) >= v_min:
        times.append(times[-1] + 2 * v / g)
    return np.array(times)


def compare(fmu: Path, folder: Path, rtol: float) -> None:
    stop, step, outputs = CASES[fmu.stem]
    system = load_system(system_file(fmu, folder, stop, step, outputs, rtol))
    runs, walls, masters = {}, {}, {}
    for engine in ("python", "native"):
        masters[engine] = master_for(system, engine=engine)
        t0 = time.perf_counter()
        runs[engine] = masters[engine].run()
        walls[engine] = time.perf_counter() - t0
    ours = runs["native"]
    t0 = time.perf_counter()
    theirs = simulate_fmu(
        str(fmu), fmi_type="ModelExchange", stop_time=stop, output_interval=step, relative_tolerance=rtol,
        output=outputs, record_events=False,
    )  # fmt: skip
    wall_fmpy = time.perf_counter() - t0
    assert np.allclose(theirs["time"], ours.time, rtol=0, atol=1e-12)
    differences = ", ".join(f"{v} {np.max(np.abs(theirs[v].astype(float) - ours[f'm.{v}'])):.3g}" for v in outputs)
    bitwise = all(np.array_equal(runs["python"][k], ours[k]) for k in ours.table)
    stats = ours.summary["model_exchange"]["m"]
    print(
        f"  {fmu.stem:13s} max |master - fmpy|: {differences}; engines bitwise equal: {bitwise}; "
        f"{stats['state_events']} state and {stats['time_events']} time events; wall {walls['native']:.3f} s "
        f"(python loop {walls['python']:.3f} s), fmpy {wall_fmpy:.3f} s"
    )
    if fmu.stem == "BouncingBall":
        found, exact = np.array(masters["native"].state.instances[0].event_times["state_events"]), bounce_times()
        k = min(len(found), len(exact))
        worst = np.max(np.abs(found[:k] - exact[:k]))
        print(f"    {len(found)} bounces ({len(exact)} analytic), max |t - t_exact| {worst:.3g} s")
    if fmu.stem == "Stair":
        print(f"    time events at {list(masters['native'].state.instances[0].event_times['time_events'])}")
        try:
            master_for(load_system(system_file(fmu, folder, 10.0, step, outputs, rtol))).run()
        except CosimError as exc:
            print(f"    to 10 s: {str(exc).splitlines()[0]} ({len(exc.result.time)} rows kept)")


def main(fmi2: str, fmi3: str, rtol: str = "1e-6") -> None:
    import tempfile

    with tempfile.TemporaryDirectory() as folder:
        for version, fmus in (("2.0", fmi2), ("3.0", fmi3)):
            print(f"FMI {version}, rtol {float(rtol):g}:")
            for name in CASES:
                compare(Path(fmus).resolve() / f"{name}.fmu", Path(folder), float(rtol))


if __name__ == "__main__":
    main(*sys.argv[1:])
