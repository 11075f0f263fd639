"""The FMUs and the master's compiled loop built with AddressSanitizer + UndefinedBehaviorSanitizer
pass the FMU test set and the compiled loop's tests.

All FMUs are built from the same sources with -DMROBOT_SANITIZE=ON into build/asan (FMUs in
build/asan/fmus; both git-ignored under build/), serialized with other sanitizer builds by
flock build/asan/.lock. Then the FMU-level tests (SANITIZED_TESTS) run in a subprocess pytest
against those FMUs (tests/conftest.py honours MROBOT_FMU_DIR and then skips its own build).
Python itself is not instrumented, so the ASan and UBSan runtimes are preloaded; leaks are
valgrind's job (tests/tooling/test_valgrind.py), so ASan's leak checker is off. Any sanitizer report
fails: UBSan is built with -fno-sanitize-recover, ASan halts on the first error, and the output
is searched for reports besides.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.sanitizer

ROOT = Path(__file__).resolve().parents[2]
ASAN_BUILD = ROOT / "build" / "asan"
ASAN_FMUS = ASAN_BUILD / "fmus"
# The FMU-level test files run against the sanitizer build (every FMU each of them covers).
SANITIZED_TESTS = [
    "tests/fmu/test_fmi_robustness.py",
    "tests/fmu/test_fmi_states.py",
    "tests/tooling/test_threads.py",
    "tests/fmu/test_arm*.py",
    "tests/fmu/test_drive_fmu.py",
    "tests/fmu/test_pendulum.py",
    "tests/fmu/test_model_exchange.py",
    "tests/fmu/test_supervisor.py",
    "tests/fmu/test_fmi3.py",
    "tests/engine/test_native.py",  # the master's compiled loop, against the sanitized library below
    "tests/engine/test_parallel.py",  # and its thread pool
    "tests/engine/test_csv_text.py",
]
# The compiled loop and the CSV formatter (cosim/engine/native/) of the sanitizer build.
ASAN_NATIVE_LIB = ASAN_BUILD / "lib" / "libcosimloop.so"
# UBSan's float-cast-overflow (a double too large for the integer it is converted to: undefined
# behaviour) is not part of -fsanitize=undefined in gcc; the build adds it, in recover mode, so its
# reports are collected by their own test below without stopping the others.
EXTRA_FLAGS = "-fsanitize=float-cast-overflow"
CAST_OVERFLOW = "is outside the range of representable values"
# (It guards, for one, the sub-step count of common/substeps.h: a huge step must be refused before
# its count is converted to an integer.)
REPORTS = [
    "ERROR: AddressSanitizer",
    "SUMMARY: AddressSanitizer",
    "runtime error:",
    "SUMMARY: UndefinedBehaviorSanitizer",
    "ERROR: LeakSanitizer",
]


def gcc_runtime(name: str) -> str:
    path = subprocess.run(["gcc", f"-print-file-name={name}"], capture_output=True, text=True).stdout.strip()
    if not os.path.isabs(path) or not Path(path).exists():
        pytest.skip(f"gcc has no {name}: no sanitizer runtime on this machine")
    return path


@pytest.fixture(scope="module")
def sanitizer_build():
    ASAN_BUILD.mkdir(parents=True, exist_ok=True)
    cmd = [
        "make",
        "-s",
        "build",
        f"BUILD={ASAN_BUILD}",
        "BUILD_TYPE=RelWithDebInfo",
        f"PYTHON={sys.executable}",
        "KEEP_GOING=1",
        f"CMAKE_ARGS=-DMROBOT_SANITIZE=ON '-DCMAKE_C_FLAGS={EXTRA_FLAGS}' -DFMU_OUTPUT_DIR={ASAN_FMUS}",
    ]
    result = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=900)
    fmus = sorted(ASAN_FMUS.glob("*.fmu"))
    assert fmus, f"the sanitizer build produced no FMU:\n{result.stderr[-3000:]}"
    # KEEP_GOING: one broken model does not hide the sanitizer results of the others, and
    # test_every_model_builds_with_sanitizers fails for it (its FMU here may be an older build's)
    return ASAN_FMUS, result


def test_every_model_builds_with_sanitizers(sanitizer_build):
    _, result = sanitizer_build
    assert result.returncode == 0, f"part of the sanitizer build failed:\n{result.stderr[-3000:]}"


def test_sanitizer_build_is_instrumented(sanitizer_build):
    import zipfile

    fmu_dir, _ = sanitizer_build
    for fmu in sorted(fmu_dir.glob("*.fmu")):
        with zipfile.ZipFile(fmu) as z:
            binary = [n for n in z.namelist() if n.startswith("binaries/linux64/") and n.endswith(".so")]
            assert binary, f"{fmu.name} has no linux64 binary"
            data = z.read(binary[0])
        assert b"__asan_init" in data and b"__ubsan_handle" in data, f"{fmu.name} is not built with ASan + UBSan"
    native = ASAN_NATIVE_LIB.read_bytes()
    assert b"__asan_init" in native and b"__ubsan_handle" in native, f"{ASAN_NATIVE_LIB} is not built with ASan + UBSan"


def run_under_sanitizers(files: list[str], fmu_dir: Path, log_dir: Path) -> tuple[subprocess.CompletedProcess, str]:
    """pytest over `files` against the FMUs in `fmu_dir`, sanitizer runtimes preloaded; returns the
    result and its output with every report. The inner pytest runs with -s: a report written while
    pytest captures the output would be lost when the sanitizer ends the process (UBSan ignores
    log_path next to ASan); ASan's reports also go to files in log_dir."""
    env = dict(
        os.environ,
        MROBOT_FMU_DIR=str(fmu_dir),
        MROBOT_NATIVE_LIB=str(ASAN_NATIVE_LIB),
        LD_PRELOAD=f"{gcc_runtime('libasan.so')}:{gcc_runtime('libubsan.so')}",
        ASAN_OPTIONS=f"detect_leaks=0:halt_on_error=1:detect_stack_use_after_return=1:log_path={log_dir}/asan",
        # the -fsanitize=undefined checks abort anyway (-fno-sanitize-recover); the added
        # float-cast-overflow check reports and goes on
        UBSAN_OPTIONS="print_stacktrace=1:halt_on_error=0",
    )
    result = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-s", "-p", "no:cacheprovider", "-x", *files],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=1200,
    )
    reports = "".join(p.read_text(errors="replace") for p in sorted(log_dir.glob("*san.*")))
    return result, reports + result.stdout + result.stderr


@pytest.fixture(scope="module")
def sanitized_run(sanitizer_build, tmp_path_factory):
    files = sorted({str(p.relative_to(ROOT)) for pattern in SANITIZED_TESTS for p in ROOT.glob(pattern)})
    fmu_dir, _ = sanitizer_build
    return run_under_sanitizers(files, fmu_dir, tmp_path_factory.mktemp("sanitizer-logs"))


def report_lines(output: str, needle: str) -> list[str]:
    return sorted({line.strip() for line in output.splitlines() if needle in line})


@pytest.mark.slow
def test_fmu_tests_pass_under_asan_and_ubsan(sanitized_run):
    result, output = sanitized_run
    rest = "\n".join(line for line in output.splitlines() if CAST_OVERFLOW not in line)
    found = [r for r in REPORTS if r in rest]
    assert not found, f"sanitizer reports {found}:\n{output[-8000:]}"
    assert result.returncode == 0, f"the FMU tests failed against the sanitizer build:\n{output[-8000:]}"
    assert " passed" in result.stdout


@pytest.mark.slow
def test_no_float_to_integer_overflow(sanitized_run):
    _, output = sanitized_run
    lines = report_lines(output, CAST_OVERFLOW)
    assert not lines, "undefined float-to-integer conversions:\n" + "\n".join(lines)
