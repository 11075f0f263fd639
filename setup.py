"""The wheel carries what the co-simulation runs on, built from this source tree with the
project's one build command (``make build``, see the Makefile): the FMUs (cosim/fmus/), the
compiled inner loop (cosim/engine/native/libcosimloop.so) and the designed closed loops the loops
scenario compares against (cosim/params/). Everything else is declared in pyproject.toml.

An editable install (``pip install -e .``) builds nothing here: from a checkout the package uses
the checkout's own build (cosim/locations.py).
"""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

from setuptools import Distribution, setup
from setuptools.command.bdist_wheel import bdist_wheel
from setuptools.command.build_py import build_py

HERE = Path(__file__).resolve().parent
# Its own build folder: a checkout's build/ may be configured with other options (sanitizers).
NATIVE_BUILD = HERE / "build" / "wheel"


class BuildPyWithNative(build_py):
    """build_py, then the product's C code built and copied into the package."""

    def run(self) -> None:
        package = Path(self.build_lib) / "cosim"
        if not self.editable_mode:  # build_py only adds files: a module removed since would stay
            shutil.rmtree(package, ignore_errors=True)
        super().run()
        if self.editable_mode:
            return
        fmus = NATIVE_BUILD / "fmus"
        subprocess.run(
            [
                "make",
                "-s",
                "build",
                f"BUILD={NATIVE_BUILD}",
                f"PYTHON={sys.executable}",
                f"CMAKE_ARGS=-DFMU_OUTPUT_DIR={fmus} -DMROBOT_BUILD_ANALYSIS=OFF",
            ],
            cwd=HERE,
            check=True,
        )
        (package / "fmus").mkdir(exist_ok=True)
        for fmu in sorted(fmus.glob("*.fmu")):
            shutil.copy2(fmu, package / "fmus")
        shutil.copy2(NATIVE_BUILD / "lib" / "libcosimloop.so", package / "engine" / "native")
        for built in ("lib/libfmi2proxy.so", "bin/fmi2_worker"):  # crash isolation (cosim/fmi/isolation.py)
            shutil.copy2(NATIVE_BUILD / built, package / "fmi" / "isolation")
        (package / "params").mkdir(exist_ok=True)
        shutil.copy2(HERE / "models_src" / "params" / "drive_closed_loops.toml", package / "params")


class WithBinaries(Distribution):
    """Holds binaries for one platform: installed as platform-specific files, in a platform wheel."""

    def has_ext_modules(self) -> bool:
        return True


class PlatformWheel(bdist_wheel):
    """The binaries are loaded with ctypes, not as Python extensions: any Python 3, this platform."""

    def get_tag(self) -> tuple[str, str, str]:
        return "py3", "none", super().get_tag()[2]


setup(
    distclass=WithBinaries,
    cmdclass={"build_py": BuildPyWithNative, "bdist_wheel": PlatformWheel},
    options={"build": {"build_base": str(HERE / "build" / "setuptools")}},
)
