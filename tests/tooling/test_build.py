"""The session's build of every FMU and C program succeeded: a target that failed leaves an older
build's FMU in fmus/, which the other tests would load without noticing."""

from __future__ import annotations

import pytest


def test_every_target_builds(session_build):
    if session_build is None:
        pytest.skip("MROBOT_FMU_DIR: the FMUs under test were built by whoever set it")
    assert session_build.returncode == 0, f"`make build` failed:\n{session_build.stderr[-3000:]}"
