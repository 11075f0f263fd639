"""Cross-compile every FMU for Windows, macOS and ARM Linux and pack all binaries into its .fmu.

    python -m models_src.tools.cross_build [--build DIR] [--fmus DIR] [--platforms win64,darwin64,...]
                                           [--fmi3-platforms x86_64-windows,...] [-j N]

Runs after the native build (``make fmus``), which leaves per model the generated headers and
modelDescription.xml in ``<build>/generated/<Model>`` and the linux64 library in
``<build>/lib/<Model>.so`` (the FMI 3.0 FMU's in ``<build>/generated/fmi3/<Model>`` and
``<build>/lib/fmi3/<Model>.so``). Each platform's library is compiled from the same C sources
(``fmugen.spec.source_files``, ``fmugen.spec.fmi3_source_files``) and the same generated headers
with zig's clang (``pip install ziglang``), which carries every target's libc and so needs no system
packages. Each .fmu (``<fmus>/<Model>.fmu``, ``<fmus>/fmi3/<Model>.fmu``) is then repacked with
the native library and every cross-built one beside it.

Platform folder names: FMI 2.0 standardizes ``win64``, ``linux64`` and ``darwin64`` (x86-64) and,
for every other platform, refers to the FMI 3.0 platform tuples: ARM Linux is ``aarch64-linux``,
Apple silicon ``aarch64-darwin``. The FMI 3.0 FMUs name every platform by its tuple:
``x86_64-linux`` (the native build), ``x86_64-windows``, ``x86_64-darwin``, ``aarch64-darwin``,
``aarch64-linux``.

The first run builds each target's C library into zig's cache (~/.cache/zig, about two minutes
on two cores); after that a library is compiled only when its sources, headers or flags change.
"""

from __future__ import annotations

import argparse
import struct
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

from .fmugen import spec
from .fmugen.pack import FMI3_PLATFORM, pack, pack3
from .fmugen.params import MODELS_SRC

REPO = MODELS_SRC.parent


@dataclass(frozen=True)
class Platform:
    folder: str  # binaries/<folder>/ inside the FMU
    targets: tuple[str, ...]  # zig target triples, each with the oldest OS/libc version it supports
    suffix: str

    def link_flags(self, target: str, model: str) -> list[str]:
        """The library's own name as loaders record it: the native build's soname on Linux, an
        @rpath install name on macOS (else the path of the build folder); Windows uses the file name."""
        if "-linux" in target:
            return [f"-Wl,-soname,{model}{self.suffix}"]
        if "-macos" in target:
            return [f"-Wl,-install_name,@rpath/{model}{self.suffix}"]
        return []


# glibc 2.17 is the first with aarch64 support, so the ARM Linux library loads on every glibc
# distribution for it. macOS 11.0 is the first on Apple silicon; x86-64 goes back to 10.15 (2019).
# darwin64 is a universal binary (x86-64 and arm64 slices): FMI 2.0 importers on Apple silicon,
# fmpy among them, look for darwin64 too, and the loader picks its own slice.
MACOS_X86_64, MACOS_ARM64 = "x86_64-macos.10.15", "aarch64-macos.11.0"
WINDOWS_X86_64, LINUX_AARCH64 = "x86_64-windows-gnu", "aarch64-linux-gnu.2.17"
PLATFORMS = {
    p.folder: p
    for p in (
        Platform("win64", (WINDOWS_X86_64,), ".dll"),
        Platform("darwin64", (MACOS_X86_64, MACOS_ARM64), ".dylib"),
        Platform("aarch64-linux", (LINUX_AARCH64,), ".so"),
        Platform("aarch64-darwin", (MACOS_ARM64,), ".dylib"),
    )
}
# FMI 3.0 has a tuple per CPU, so no universal binary: an importer on Apple silicon loads
# aarch64-darwin, one on an Intel Mac x86_64-darwin.
PLATFORMS3 = {
    p.folder: p
    for p in (
        Platform("x86_64-windows", (WINDOWS_X86_64,), ".dll"),
        Platform("x86_64-darwin", (MACOS_X86_64,), ".dylib"),
        Platform("aarch64-darwin", (MACOS_ARM64,), ".dylib"),
        Platform("aarch64-linux", (LINUX_AARCH64,), ".so"),
    )
}

# The native build's warnings and optimization (models_src/CMakeLists.txt, Release). Floating-point
# contraction is off: aarch64 has fused multiply-add, and fusing a*b+c there but not on x86-64
# would round differently, so the platforms would no longer compute the same numbers.
CFLAGS = [
    "-shared",
    "-std=gnu99",
    "-O3",
    "-DNDEBUG",
    "-g0",
    "-s",
    "-ffp-contract=off",
    "-Wall",
    "-Wextra",
    "-Werror",
    "-fvisibility=hidden",
]


def zig_cc() -> list[str]:
    return [sys.executable, "-m", "ziglang", "cc"]


def require_zig() -> None:
    result = subprocess.run([sys.executable, "-m", "ziglang", "version"], capture_output=True, text=True)
    if result.returncode != 0:
        raise SystemExit(f"cross_build: zig is not available ({result.stderr.strip()}); pip install ziglang")


@dataclass
class Job:
    model: spec.Model
    platform: Platform
    gen_dir: Path
    output: Path
    fmi_version: int = 2

    def command(self, target: str, output: Path) -> list[str]:
        if self.fmi_version == 3:
            sources, headers = spec.fmi3_source_files(self.model), spec.fmi3_header_files(self.model)
        else:
            sources, headers = spec.source_files(self.model), spec.header_files(self.model)
        # the FMI headers are among them (models_src/common/vendor/fmi2 or fmi3)
        include_dirs = [self.gen_dir, *dict.fromkeys(p.parent for p in headers)]
        return [
            *zig_cc(),
            "-target",
            target,
            *CFLAGS,
            *(f"-I{d}" for d in include_dirs),
            *map(str, sources),
            "-lm",
            *self.platform.link_flags(target, self.model.name),
            "-o",
            str(output),
        ]

    def build(self) -> str:
        """Compile into a scratch folder and move the library into place whole, leaving behind the
        import library and debug database the Windows linker writes beside it. zig caches every
        compilation by the hash of its inputs, so an unchanged library is not compiled again."""
        self.output.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(dir=self.output.parent) as tmp:
            slices = []
            for target in self.platform.targets:
                slices.append(Path(tmp) / target / self.output.name)
                slices[-1].parent.mkdir()
                result = subprocess.run(self.command(target, slices[-1]), capture_output=True, text=True, cwd=tmp)
                if result.returncode != 0:
                    raise RuntimeError(
                        f"{self.model.name} for {self.platform.folder} ({target}) failed:\n{result.stderr}"
                    )
            if len(slices) > 1:
                write_universal_macho(slices, Path(tmp) / self.output.name)
            else:
                slices[0].replace(Path(tmp) / self.output.name)
            (Path(tmp) / self.output.name).replace(self.output)
        return f"FMI {self.fmi_version}.0 {self.platform.folder:15s} {self.model.name}"


FAT_MAGIC = 0xCAFEBABE
MACHO_64_MAGIC = 0xFEEDFACF
SLICE_ALIGNMENT = 14  # log2: slices start on 16 KiB boundaries, the arm64 page size (lipo does the same)


def write_universal_macho(slices: list[Path], out: Path) -> None:
    """A fat Mach-O file of thin 64-bit ones, as ``lipo -create`` writes it: a big-endian header
    naming each slice's CPU type and place, then the slices, each on a page boundary."""
    page = 1 << SLICE_ALIGNMENT
    images = [p.read_bytes() for p in slices]
    table, placed, end = struct.pack(">II", FAT_MAGIC, len(images)), [], page
    for path, image in zip(slices, images):
        magic, cpu_type, cpu_subtype = struct.unpack_from("<III", image)
        if magic != MACHO_64_MAGIC:
            raise RuntimeError(f"{path} is not a 64-bit Mach-O file")
        offset = -(-end // page) * page
        table += struct.pack(">IIIII", cpu_type, cpu_subtype, offset, len(image), SLICE_ALIGNMENT)
        placed.append((offset, image))
        end = offset + len(image)
    fat = bytearray(end)
    fat[: len(table)] = table
    for offset, image in placed:
        fat[offset : offset + len(image)] = image
    out.write_bytes(bytes(fat))


def model_dirs() -> list[Path]:
    return sorted(p.parent for p in MODELS_SRC.glob("*/variables.toml"))


@dataclass(frozen=True)
class NativeBuild:
    """Where the native build of one FMI version keeps a model's generated files and library."""

    version: int
    generated: Path
    lib: Path
    platforms_dir: Path

    def of(self, model: spec.Model) -> tuple[Path, Path]:
        return self.generated / model.name, self.lib / f"{model.name}.so"


def native_builds(build: Path) -> dict[int, NativeBuild]:
    return {
        2: NativeBuild(2, build / "generated", build / "lib", build / "platforms"),
        3: NativeBuild(3, build / "generated" / "fmi3", build / "lib" / "fmi3", build / "platforms" / "fmi3"),
    }


def cross_build(
    build: Path, fmus: Path, platforms: list[Platform], jobs: int, platforms3: list[Platform] | None = None
) -> None:
    require_zig()
    models = [spec.load_model(d) for d in model_dirs()]
    natives = native_builds(build)
    wanted = {2: platforms, 3: PLATFORMS3.values() if platforms3 is None else platforms3}

    def versions(m: spec.Model) -> list[NativeBuild]:  # a model's builds: FMI 3.0 only for FMI 3.0's own types
        return [natives[v] for v in m.fmi_versions]

    for m in models:
        for native in versions(m):
            gen, lib = native.of(m)
            if not (gen / "variables.h").exists() or not lib.exists():
                raise SystemExit(
                    f"cross_build: {m.name} has no native FMI {native.version}.0 build in {build}; "
                    "run `make fmus` first"
                )
    work = [
        Job(m, p, native.of(m)[0], native.platforms_dir / p.folder / f"{m.name}{p.suffix}", native.version)
        for m in models
        for native in versions(m)
        for p in wanted[native.version]
    ]
    with ThreadPoolExecutor(max_workers=jobs) as pool:
        for line in pool.map(Job.build, work):
            print(line, flush=True)
    for m in models:
        for native in versions(m):
            gen, lib = native.of(m)
            extra = {j.platform.folder: j.output for j in work if j.model is m and j.fmi_version == native.version}
            if native.version == 2:
                fmu = fmus / f"{m.name}.fmu"
                pack(m.directory, gen, lib, fmu, extra)
            else:
                fmu = fmus / "fmi3" / f"{m.name}.fmu"
                pack3(m.directory, gen, lib, fmu, extra_binaries=extra)
            print(f"packed {fmu}: {'linux64' if native.version == 2 else FMI3_PLATFORM} {' '.join(extra)}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--build", type=Path, default=REPO / "build", help="the native CMake build directory")
    ap.add_argument("--fmus", type=Path, default=REPO / "fmus", help="where the .fmu files are (re)packed")
    ap.add_argument(
        "--platforms", default=",".join(PLATFORMS), help=f"comma-separated subset of {', '.join(PLATFORMS)}"
    )
    ap.add_argument(
        "--fmi3-platforms",
        default=",".join(PLATFORMS3),
        help=f"for the FMI 3.0 FMUs: comma-separated subset of {', '.join(PLATFORMS3)} (empty: none)",
    )
    ap.add_argument("-j", "--jobs", type=int, default=2)
    args = ap.parse_args(argv)
    chosen = {}
    for option, known in (("platforms", PLATFORMS), ("fmi3_platforms", PLATFORMS3)):
        names = [p for p in getattr(args, option).split(",") if p]
        unknown = [p for p in names if p not in known]
        if unknown:
            ap.error(f"unknown platform(s) {unknown} in --{option.replace('_', '-')}; known: {', '.join(known)}")
        chosen[option] = [known[p] for p in names]
    start = time.monotonic()
    try:
        cross_build(args.build.resolve(), args.fmus.resolve(), chosen["platforms"], args.jobs, chosen["fmi3_platforms"])
    except RuntimeError as exc:
        print(f"cross_build: {exc}", file=sys.stderr)
        return 1
    print(f"cross_build: done in {time.monotonic() - start:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
