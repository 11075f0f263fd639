"""Any system description the command line and the API run: a system .toml file, an .fmu alone,
or an SSP package (.ssp, or its SystemStructure.ssd), each validated and overridden alike."""

from __future__ import annotations

import importlib.util
from pathlib import Path

from ..model.system import PathLike, System, SystemFileError, load_system

SSP_SUFFIXES = (".ssp", ".ssd")


def is_ssp(path: PathLike) -> bool:
    return Path(path).suffix.lower() in SSP_SUFFIXES


def load_description(path: PathLike, overrides: dict | None = None) -> System:
    """The validated System of a system file, an FMU or an SSP package (SystemFileError otherwise)."""
    if is_ssp(path):
        if importlib.util.find_spec("lxml") is None:
            raise SystemFileError(
                path, [f"{path}: running an SSP package needs the 'ssp' extra (lxml): pip install 'mrobot-cosim[ssp]'"]
            )
        from .ssp_read import load_ssp  # lxml, the 'ssp' extra: imported only for a package

        return load_ssp(path, overrides)
    return load_system(path, overrides)
