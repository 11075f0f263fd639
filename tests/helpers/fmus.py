"""Copies of the project's FMUs changed the way another tool's FMU may differ (its model
description edited, its binaries left out), to feed the master what it must take or name."""

from __future__ import annotations

import re
import zipfile
from pathlib import Path


def edited_fmu(source: Path | str, target: Path | str, edits=(), drop: tuple[str, ...] = ()) -> str:
    """``source`` copied to ``target`` with each (pattern, replacement) of ``edits`` made once in its
    modelDescription.xml (a pattern that does not match is a mistake of the test: AssertionError)
    and the files under each prefix of ``drop`` left out."""
    with zipfile.ZipFile(source) as zin, zipfile.ZipFile(target, "w", zipfile.ZIP_DEFLATED) as zout:
        for item in zin.infolist():
            if item.filename.startswith(drop):
                continue
            data = zin.read(item.filename)
            if item.filename == "modelDescription.xml":
                for pattern, replacement in edits:
                    data, n = re.subn(pattern.encode(), replacement.encode(), data, count=1)
                    assert n == 1, (source, pattern)
            zout.writestr(item, data)
    return str(target)
