"""Source FMUs: delete binaries/, rebuild with `python -m fmpy compile X.fmu`, get the same results.

The rebuilt binary is compared with the shipped one BITWISE (np.array_equal on every output of a
short simulate_fmu run), not to a tolerance: both are built by the same gcc at -O3 from the same
sources, and on x86-64 without -march flags neither build can contract a*b+c into an FMA, so any
difference would mean the sources in the FMU are not the ones the shipped binary was built from
(e.g. a stale generated header). On a platform with FMA (aarch64) the two builds could differ in
the last bits (different -std and flags); this test would then need a 1e-12 relative tolerance.

Known limitation of `fmpy compile` (fmpy 0.3.32): its CMake template links no libraries, so the
rebuilt .so has no DT_NEEDED libm. It loads in Python (and libcosim), whose process already has
libm, but a C importer without libm gets "undefined symbol: sincos". FMI 2.0 has no field to ask
for a library, and `fmpy compile --cmake-options` is ignored by the CLI, so the fix is on the
command: fmpy.build.build_platform_binary(dir, cmake_options={"CMAKE_C_STANDARD_LIBRARIES:STRING":
"-lm"}). The last test checks that this build loads in a process without libm.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import zipfile

import numpy as np
import pytest
from fmpy import extract, read_model_description, simulate_fmu
from fmpy.build import build_platform_binary

from helpers import ROOT, fmu_path

pytestmark = pytest.mark.slow  # rebuilds every FMU with fmpy compile

MODELS = sorted(
    p.parent.name for p in (ROOT / "models_src").glob("*/variables.toml") if not p.parent.name.startswith("Test")
)
STOP = 0.05  # s: a few hundred steps, enough to exercise every loop rate


def strip_binaries(src, dst) -> None:
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w", zipfile.ZIP_DEFLATED) as zout:
        for item in zin.infolist():
            if not item.filename.startswith("binaries/"):
                zout.writestr(item, zin.read(item.filename))


def driven_run(path):
    """simulate_fmu with every Real input held at a value away from its start, so the FMU moves."""
    md = read_model_description(str(path))
    step = float(md.defaultExperiment.stepSize)
    inputs = [v for v in md.modelVariables if v.causality == "input" and v.type == "Real"]
    signal = None
    if inputs:
        dtype = [("time", np.float64)] + [(v.name, np.float64) for v in inputs]
        row = tuple([0.0] + [float(v.start or 0.0) + 0.05 * (1.0 + abs(float(v.start or 0.0))) for v in inputs])
        signal = np.array([row, (STOP,) + row[1:]], dtype=dtype)
    return simulate_fmu(str(path), stop_time=STOP, step_size=step, output_interval=step, input=signal)


@pytest.mark.parametrize("name", MODELS)
def test_rebuilt_source_fmu_gives_bitwise_the_shipped_results(name, tmp_path):
    shipped = fmu_path(name)
    rebuilt = tmp_path / shipped.name
    strip_binaries(shipped, rebuilt)
    assert not any(n.startswith("binaries/") for n in zipfile.ZipFile(rebuilt).namelist())
    cmd = [sys.executable, "-m", "fmpy", "compile", str(rebuilt)]
    result = subprocess.run(cmd, capture_output=True, text=True, cwd=tmp_path)
    assert result.returncode == 0, f"{' '.join(cmd)} failed:\n{result.stdout[-3000:]}\n{result.stderr[-3000:]}"
    assert f"binaries/linux64/{name}.so" in zipfile.ZipFile(rebuilt).namelist()
    a, b = driven_run(shipped), driven_run(rebuilt)
    assert a.dtype.names == b.dtype.names and len(a) == len(b) > 10
    differ = {
        n: float(np.max(np.abs(a[n].astype(float) - b[n].astype(float))))
        for n in a.dtype.names
        if not np.array_equal(a[n], b[n])
    }
    assert not differ, f"rebuilt {name} differs from the shipped binary (max |diff|): {differ}"
    moved = [n for n in a.dtype.names[1:] if np.ptp(a[n].astype(float)) > 0]
    assert moved, "the comparison run did not move any output: it would not detect a difference"


LOADER_C = r"""
#include <dlfcn.h>
#include <stdio.h>
int main(int argc, char **argv) {
    void *h = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    void *f = h ? dlsym(h, "fmi2Instantiate") : NULL;
    if (!f) { printf("%s\\n", dlerror()); return 1; }
    return 0;
}
"""


@pytest.fixture(scope="module")
def c_loader(tmp_path_factory):
    """A minimal C importer linked without libm (only libc and libdl), as a C tool would be."""
    if shutil.which("gcc") is None:
        pytest.skip("needs gcc")
    d = tmp_path_factory.mktemp("loader")
    (d / "loader.c").write_text(LOADER_C)
    subprocess.run(["gcc", str(d / "loader.c"), "-o", str(d / "loader"), "-ldl"], check=True)
    return d / "loader"


@pytest.mark.parametrize("name", MODELS)
def test_source_build_linked_with_libm_loads_in_a_c_importer_without_libm(name, tmp_path, c_loader):
    unzipped = tmp_path / name
    extract(str(fmu_path(name)), unzipdir=str(unzipped))
    shutil.rmtree(unzipped / "binaries")
    build_platform_binary(
        unzipped.resolve(), build_dir=None, cmake_options={"CMAKE_C_STANDARD_LIBRARIES:STRING": "-lm"}
    )
    so = unzipped / "binaries" / "linux64" / f"{name}.so"
    result = subprocess.run([str(c_loader), str(so.resolve())], capture_output=True, text=True)
    assert result.returncode == 0, f"{so.name} does not load without libm in the process: {result.stdout}"
