"""Shared test set-up: the FMUs are built from source once per session (quick when up to date).
What the tests share besides this fixture is in tests/helpers/."""

from __future__ import annotations

import os
import tempfile

import pytest

from helpers import FMUS, build_all


@pytest.fixture(scope="session")
def temporary_files_in_pytests_directory(tmp_path_factory):
    """Every temporary file of the session, the processes it starts included (TMPDIR), under
    pytest's own base directory, which pytest prunes to its last three runs: a run the tests kill
    on purpose (SIGKILL, an FMU crashing in process) cannot remove its FMUs' extraction directory
    (cosim/fmi/loading.py), and a suite left some 60 of them, 84 MB, in /tmp."""
    os.environ["TMPDIR"] = str(tmp_path_factory.mktemp("tmp"))
    tempfile.tempdir = None  # gettempdir() asks TMPDIR again


@pytest.fixture(scope="session")
def session_build(temporary_files_in_pytests_directory):
    """The session's build (None when MROBOT_FMU_DIR names FMUs someone else built)."""
    return None if "MROBOT_FMU_DIR" in os.environ else build_all()


@pytest.fixture(scope="session", autouse=True)
def built_fmus(session_build):
    return FMUS
