"""Every FMU carries binaries for win64, darwin64, aarch64-linux and aarch64-darwin beside linux64,
every FMI 3.0 FMU for x86_64-windows, x86_64-darwin, aarch64-darwin and aarch64-linux beside
x86_64-linux, and those that can run here compute what the x86-64 Linux build computes.

The cross build (models_src/tools/cross_build.py, `make platforms`) runs once per session into a
temporary FMU folder. tests/c/fmu_run.c, one importer source, is compiled natively, for Windows
and for ARM Linux with the same zig compiler, and runs each FMU for 1 s at its default step size
under pseudo-random inputs (bit-identical on every platform), printing every Real, Integer and
Boolean:

* win64: the DLL under Wine, driven by fmu_run.exe (LoadLibrary / GetProcAddress);
* aarch64-linux: the .so under qemu-aarch64 with Debian's aarch64 glibc as the loader's root
  (a dlopen test needs a dynamic loader: a static musl program cannot dlopen, and zig ships glibc
  only as link stubs);
* darwin64 (universal: x86-64 and arm64 slices) and aarch64-darwin (arm64) cannot run here: each
  slice's CPU type, oldest macOS version, install name and exported symbols are checked.

Every Real must equal the linux64 run's within 1e-12 relative (absolute below magnitude 1);
Integers and Booleans exactly. Every binary of every platform exports the FMI 2.0 functions of
fmi2Functions.h and nothing else (on Mach-O, besides the two symbols every dylib's linker defines).

The FMI 3.0 FMUs alike, with tests/c/fmi3_run.c as the importer (natively, for x86_64-windows under
Wine, for aarch64-linux under qemu): every Float64 after each of 400 steps at the default step
size equals the x86_64-linux run's within 1e-12 relative; every binary exports the fmi3 functions
of fmi3Functions.h and nothing else (no fmi2 function of the layer it wraps).

What these need (.ci/run installs it when missing): ziglang and lief (the test extras),
wine64, qemu-user and libc6-arm64-cross (Debian). Where one is missing the tests that need it skip
and say what to install; under CI=true they fail instead, so CI never passes by skipping.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description

import fmi2_raw as R
import helpers
from models_src.tools import cross_build

pytestmark = pytest.mark.external  # the cross-built platforms under Wine and qemu

MODELS = [d.name for d in cross_build.model_dirs()]
STOP_TIME = 1.0
TOLERANCE = 1e-12
AARCH64_SYSROOT = Path("/usr/aarch64-linux-gnu")
# Symbols the Mach-O linker defines in every dylib: the image's own header and the DSO handle.
MACHO_LINKER_SYMBOLS = {"__mh_dylib_header", "___dso_handle"}
MACHO_CPU = {"x86_64": "X86_64", "aarch64": "ARM64"}  # zig's architecture -> Mach-O CPU type
FMI3_STEPS = 400  # per FMI 3.0 run: every loop rate of the drive and the supervisor's 1 ms
FMI3_NATIVE = "x86_64-linux"


def missing(what: str, install: str):
    """Skip (fail under CI) when a tool is not installed, saying how to install it."""
    message = f"{what} is not installed: {install} (.ci/run installs it)"
    if os.environ.get("CI"):
        pytest.fail(f"CI must run this test, but {message}")
    pytest.skip(message)


def require_module(name: str):
    try:
        return __import__(name)
    except ImportError:
        missing(f"the Python package {name}", f"pip install {name}")


def wine_loader() -> str:
    """Debian's wine64 package puts its loader in /usr/lib/wine, off PATH."""
    for candidate in (shutil.which("wine64"), shutil.which("wine"), "/usr/lib/wine/wine64", "/usr/lib/wine/wine"):
        if candidate and Path(candidate).is_file():
            return candidate
    missing("Wine", "apt-get install wine64")


def fmi2_functions() -> set[str]:
    """Every function fmi2Functions.h declares for export: common, Co-Simulation and Model Exchange
    (the shared layer implements both interfaces in every FMU; one whose model description offers
    only Co-Simulation refuses a Model Exchange instance)."""
    text = (R.fmi_headers() / "fmi2Functions.h").read_text()
    return set(re.findall(r"FMI2_Export\s+fmi2\w+TYPE\s+(fmi2\w+)\s*;", text))


def fmi3_functions() -> set[str]:
    """Every function fmi3Functions.h declares for export (all interfaces: the shared layer has them all)."""
    text = (R.fmi_headers() / "fmi3Functions.h").read_text()
    return set(re.findall(r"FMI3_Export\s+fmi3\w+TYPE\s+(fmi3\w+)\s*;", text))


def run(cmd: list[str], timeout: float = 600, **kwargs) -> subprocess.CompletedProcess:
    result = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, **kwargs)
    assert result.returncode == 0, f"{' '.join(map(str, cmd))}\nexit {result.returncode}\n{result.stderr[-3000:]}"
    return result


# ------------------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="session")
def platform_fmus(tmp_path_factory) -> Path:
    """The cross build's command, every platform, packed into a session folder (fmus/ keeps what
    the quick build made)."""
    if "MROBOT_FMU_DIR" in os.environ:
        pytest.skip("MROBOT_FMU_DIR points at another build; the cross build repacks the default one")
    require_module("ziglang")
    out = tmp_path_factory.mktemp("platform_fmus")
    run(
        [
            "flock",
            str(helpers.BUILD / ".lock"),
            sys.executable,
            "-m",
            "models_src.tools.cross_build",
            "--build",
            str(helpers.BUILD),
            "--fmus",
            str(out),
            "-j",
            "2",
        ],
        timeout=1200,
        cwd=helpers.ROOT,
    )
    return out


def unpack_each_model(fmu_folder: Path, into: Path) -> dict[str, Path]:
    """Each model's FMU in ``fmu_folder`` unpacked into ``into``/<model>: model name -> folder."""
    folders = {model: into / model for model in MODELS}
    for model, folder in folders.items():
        with zipfile.ZipFile(fmu_folder / f"{model}.fmu") as z:
            z.extractall(folder)
    return folders


@pytest.fixture(scope="session")
def extracted(platform_fmus, tmp_path_factory):
    """Each model's FMU unpacked once: model name -> folder."""
    return unpack_each_model(platform_fmus, tmp_path_factory.mktemp("unpacked"))


def compile_importer(out_dir: Path, target: str | None, name: str = "fmu_run") -> Path:
    """tests/c/<name>.c natively (gcc, target None) or with zig for a cross target; -Werror.
    Without contraction, as the FMUs: a fused multiply-add would change the inputs in the last bit."""
    source = R.HARNESS_DIR / f"{name}.c"
    flags = ["-std=gnu99", "-O2", "-ffp-contract=off", "-Wall", "-Wextra", "-Werror", f"-I{R.fmi_headers()}"]
    if target is None:
        exe = out_dir / name
        run(["gcc", *flags, str(source), "-o", str(exe), "-ldl", "-lm"])
    else:
        exe = out_dir / f"{name}-{target}{'.exe' if 'windows' in target else ''}"
        run([*cross_build.zig_cc(), "-target", target, *flags, str(source), "-o", str(exe)], cwd=out_dir)
    return exe


@pytest.fixture(scope="session")
def importers(tmp_path_factory) -> dict:
    require_module("ziglang")
    out = tmp_path_factory.mktemp("importers")
    return {
        "linux64": compile_importer(out, None),
        "win64": compile_importer(out, *cross_build.PLATFORMS["win64"].targets),
        "aarch64-linux": compile_importer(out, *cross_build.PLATFORMS["aarch64-linux"].targets),
    }


@pytest.fixture(scope="session")
def importers3(tmp_path_factory) -> dict:
    """tests/c/fmi3_run.c for each FMI 3.0 platform that runs here, by platform tuple."""
    require_module("ziglang")
    out = tmp_path_factory.mktemp("importers3")
    return {
        FMI3_NATIVE: compile_importer(out, None, "fmi3_run"),
        **{
            folder: compile_importer(out, *cross_build.PLATFORMS3[folder].targets, "fmi3_run")
            for folder in ("x86_64-windows", "aarch64-linux")
        },
    }


@pytest.fixture(scope="session")
def extracted3(platform_fmus, tmp_path_factory):
    """Each model's FMI 3.0 FMU unpacked once: model name -> folder."""
    return unpack_each_model(platform_fmus / "fmi3", tmp_path_factory.mktemp("unpacked3"))


def wine_prefix() -> Path:
    """One Wine prefix per machine (~700 MB, made on first use in ~5 s), shared by every checkout."""
    cache = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache"))
    return cache / "mrobot" / "wine-prefix"


@pytest.fixture(scope="session")
def wine():
    """Wine, quiet, without the Mono and Gecko installers it would otherwise offer. Its server
    exits by itself a few seconds after the last program; the session waits for that (never kills
    it: another checkout's tests may be using the same prefix)."""
    loader = wine_loader()
    wine_prefix().mkdir(parents=True, exist_ok=True)
    env = dict(os.environ, WINEPREFIX=str(wine_prefix()), WINEDEBUG="-all", WINEDLLOVERRIDES="mscoree,mshtml=")
    env.pop("DISPLAY", None)
    yield loader, env
    for server in (shutil.which("wineserver"), "/usr/lib/wine/wineserver64", "/usr/lib/wine/wineserver"):
        if server and Path(server).is_file():
            subprocess.run([server, "-w"], env=env, capture_output=True, timeout=60)
            break


@pytest.fixture(scope="session")
def qemu_aarch64() -> list[str]:
    """The command that runs an aarch64 Linux program here: qemu-user with Debian's aarch64 glibc as
    the root its dynamic loader and libraries are found in."""
    qemu = shutil.which("qemu-aarch64") or missing("qemu-user", "apt-get install qemu-user")
    if not (AARCH64_SYSROOT / "lib" / "ld-linux-aarch64.so.1").exists():
        missing("the aarch64 glibc", "apt-get install libc6-arm64-cross")
    return [qemu, "-L", str(AARCH64_SYSROOT)]


# -------------------------------------------------------------------------------------- running
def importer_arguments(unpacked: Path, binary: str, resources_uri: str) -> list[str]:
    md = read_model_description(str(unpacked / "modelDescription.xml"))
    counts = {t: sum(1 for v in md.modelVariables if v.type == t) for t in ("Real", "Integer", "Boolean")}
    inputs = [
        f"{v.valueReference}:{float(v.start)!r}"
        for v in md.modelVariables
        if v.type == "Real" and v.causality == "input"
    ]
    return [
        binary,
        md.guid,
        resources_uri,
        repr(float(md.defaultExperiment.stepSize)),
        repr(STOP_TIME),
        str(counts["Real"]),
        str(counts["Integer"]),
        str(counts["Boolean"]),
        *inputs,
    ]


def parse_values(stdout: str) -> dict[tuple[str, int], float]:
    values = {}
    for line in stdout.splitlines():
        vtype, vr, value = line.split()
        values[(vtype, int(vr))] = float(value)
    return values


def linux64_values(importers, unpacked: Path, model: str) -> dict:
    args = importer_arguments(
        unpacked, str(unpacked / "binaries" / "linux64" / f"{model}.so"), (unpacked / "resources").as_uri()
    )
    return parse_values(run([str(importers["linux64"]), *args]).stdout)


def fmi3_rows(stdout: str) -> np.ndarray:
    return np.array([[float(x) for x in line.split()] for line in stdout.replace("\r", "").splitlines()])


def fmi3_native_rows(importers3, unpacked: Path, model: str) -> np.ndarray:
    md = read_model_description(str(unpacked / "modelDescription.xml"))
    binary = unpacked / "binaries" / FMI3_NATIVE / f"{model}.so"
    return fmi3_rows(run([str(importers3[FMI3_NATIVE]), *R.fmi3_run_arguments(md, binary, FMI3_STEPS)]).stdout)


def fmi3_deviation(model: str, platform: str, got: np.ndarray, want: np.ndarray) -> float:
    """Largest deviation of a Float64 relative to max(1, |x86_64-linux value|), over every step."""
    assert got.shape == want.shape and len(want) == FMI3_STEPS, f"{model} {platform}: {got.shape} vs {want.shape}"
    return float(np.max(np.abs(got - want) / np.maximum(1.0, np.abs(want))))


def windows_path(path: Path) -> str:
    """Wine maps drive Z: to the Unix root."""
    return "Z:" + str(path).replace("/", "\\")


def max_deviation(model: str, platform: str, got: dict, want: dict) -> float:
    """Largest deviation of a Real relative to max(1, |linux64 value|); other types must be equal."""
    assert got.keys() == want.keys(), f"{model} {platform}: printed other variables than linux64"
    worst = 0.0
    for key, w in want.items():
        if key[0] != "Real":
            assert got[key] == w, f"{model} {platform}: {key[0]} vr {key[1]} = {got[key]}, linux64 {w}"
        else:
            worst = max(worst, abs(got[key] - w) / max(1.0, abs(w)))
    return worst


# ---------------------------------------------------------------------------------------- tests
PACKED = [(folder, p.suffix) for folder, p in cross_build.PLATFORMS.items()] + [("linux64", ".so")]
PACKED3 = [(folder, p.suffix) for folder, p in cross_build.PLATFORMS3.items()] + [(FMI3_NATIVE, ".so")]


def parsed_slices(path: Path):
    """The binary as lief reads it; a Mach-O file as its slices (one, or several in a universal one).
    Returned whole: a slice lives only as long as the lief object it came from."""
    lief = require_module("lief")
    lief.logging.disable()
    if lief.is_macho(str(path)):
        return lief.MachO.parse(str(path))
    return [lief.parse(str(path))]


def macho_target(platform: cross_build.Platform, binary) -> str:
    """The zig target a Mach-O slice was built for, found by its CPU type."""
    by_cpu = {MACHO_CPU[t.split("-")[0]]: t for t in platform.targets}
    cpu = binary.header.cpu_type.name
    assert cpu in by_cpu, f"{platform.folder}: a slice for CPU {cpu}, built for none of {platform.targets}"
    return by_cpu[cpu]


def check_packed_exports(unpacked: Path, model: str, packed: list, platforms: dict, want: set[str]) -> None:
    """Each platform's binary is in the FMU, a Mach-O one with a slice per target, and exports
    exactly ``want``."""
    for folder, suffix in packed:
        path = unpacked / "binaries" / folder / f"{model}{suffix}"
        assert path.is_file(), f"{model}.fmu has no {path.relative_to(unpacked)}"
        slices = parsed_slices(path)
        if suffix == ".dylib":
            platform = platforms[folder]
            assert sorted(macho_target(platform, b) for b in slices) == sorted(platform.targets), (
                f"{model} {folder}: Mach-O slices for {[b.header.cpu_type.name for b in slices]}"
            )
        for binary in slices:
            names = {f.name for f in binary.exported_functions}
            if suffix == ".dylib":
                names = {n[1:] for n in names - MACHO_LINKER_SYMBOLS}  # C names carry a leading _
            assert names == want, (
                f"{model} {folder}: exports {sorted(names - want)} beyond the FMI "
                f"functions, lacks {sorted(want - names)}"
            )


@pytest.mark.parametrize("model", MODELS)
def test_every_platform_packed_exporting_the_fmi2_functions_only(extracted, model):
    want = fmi2_functions()
    assert {"fmi2Instantiate", "fmi2DoStep", "fmi2SetTime"} <= want and len(want) == 44, (
        "fmi2Functions.h not understood"
    )
    check_packed_exports(extracted[model], model, PACKED, cross_build.PLATFORMS, want)


@pytest.mark.parametrize("model", MODELS)
def test_every_fmi3_platform_packed_exporting_the_fmi3_functions_only(extracted3, model):
    want = fmi3_functions()
    assert {"fmi3InstantiateModelExchange", "fmi3DoStep", "fmi3GetFloat64"} <= want and len(want) >= 70, (
        "fmi3Functions.h not understood"
    )
    check_packed_exports(extracted3[model], model, PACKED3, cross_build.PLATFORMS3, want)


@pytest.mark.parametrize("model", MODELS)
def test_win64_dll_under_wine_equals_linux64(extracted, importers, wine, model):
    loader, env = wine
    unpacked = extracted[model]
    want = linux64_values(importers, unpacked, model)
    dll = unpacked / "binaries" / "win64" / f"{model}.dll"
    resources = "file:///" + windows_path(unpacked / "resources").replace("\\", "/")
    args = importer_arguments(unpacked, windows_path(dll), resources)
    got = parse_values(run([loader, str(importers["win64"]), *args], env=env).stdout.replace("\r", ""))
    deviation = max_deviation(model, "win64", got, want)
    print(f"{model} win64 under Wine: max deviation from linux64 {deviation:.3g} over {len(want)} values")
    assert deviation <= TOLERANCE


@pytest.mark.parametrize("model", MODELS)
def test_aarch64_linux_so_under_qemu_equals_linux64(extracted, importers, qemu_aarch64, model):
    unpacked = extracted[model]
    want = linux64_values(importers, unpacked, model)
    args = importer_arguments(
        unpacked, str(unpacked / "binaries" / "aarch64-linux" / f"{model}.so"), (unpacked / "resources").as_uri()
    )
    got = parse_values(run([*qemu_aarch64, str(importers["aarch64-linux"]), *args]).stdout)
    deviation = max_deviation(model, "aarch64-linux", got, want)
    print(f"{model} aarch64-linux under qemu: max deviation from linux64 {deviation:.3g} over {len(want)} values")
    assert deviation <= TOLERANCE


@pytest.mark.parametrize("model", MODELS)
def test_macos_dylibs_name_their_oldest_macos(extracted, extracted3, model):
    """The loader refuses a dylib built for a newer macOS than it runs: each slice names the version
    of its target, and the library's @rpath install name (not the build folder it was linked in)."""
    for unpacked, platform in (
        (extracted[model], cross_build.PLATFORMS["darwin64"]),
        (extracted[model], cross_build.PLATFORMS["aarch64-darwin"]),
        (extracted3[model], cross_build.PLATFORMS3["x86_64-darwin"]),
        (extracted3[model], cross_build.PLATFORMS3["aarch64-darwin"]),
    ):
        folder = platform.folder
        slices = parsed_slices(unpacked / "binaries" / folder / f"{model}{platform.suffix}")
        for binary in slices:
            target = macho_target(platform, binary)
            wanted = [int(n) for n in target.split(".", 1)[1].split(".")]
            minos = list(binary.build_version.minos)
            assert minos[: len(wanted)] == wanted, f"{model} {folder}: a slice for macOS {minos}, wanted {target}"
            assert f"@rpath/{model}.dylib" in [lib.name for lib in binary.libraries]


@pytest.mark.parametrize("model", MODELS)
def test_fmi3_x86_64_windows_dll_under_wine_equals_x86_64_linux(extracted3, importers3, wine, model):
    loader, env = wine
    unpacked = extracted3[model]
    md = read_model_description(str(unpacked / "modelDescription.xml"))
    want = fmi3_native_rows(importers3, unpacked, model)
    dll = windows_path(unpacked / "binaries" / "x86_64-windows" / f"{model}.dll")
    got = fmi3_rows(
        run([loader, str(importers3["x86_64-windows"]), *R.fmi3_run_arguments(md, dll, FMI3_STEPS)], env=env).stdout
    )
    deviation = fmi3_deviation(model, "x86_64-windows", got, want)
    print(
        f"{model} FMI 3.0 x86_64-windows under Wine: max deviation from x86_64-linux {deviation:.3g} "
        f"over {want.size} values"
    )
    assert deviation <= TOLERANCE


@pytest.mark.parametrize("model", MODELS)
def test_fmi3_aarch64_linux_so_under_qemu_equals_x86_64_linux(extracted3, importers3, qemu_aarch64, model):
    unpacked = extracted3[model]
    md = read_model_description(str(unpacked / "modelDescription.xml"))
    want = fmi3_native_rows(importers3, unpacked, model)
    binary = unpacked / "binaries" / "aarch64-linux" / f"{model}.so"
    got = fmi3_rows(
        run([*qemu_aarch64, str(importers3["aarch64-linux"]), *R.fmi3_run_arguments(md, binary, FMI3_STEPS)]).stdout
    )
    deviation = fmi3_deviation(model, "aarch64-linux", got, want)
    print(
        f"{model} FMI 3.0 aarch64-linux under qemu: max deviation from x86_64-linux {deviation:.3g} "
        f"over {want.size} values"
    )
    assert deviation <= TOLERANCE
