"""Shared test set-up: the FMUs are built from source once per session (quick when up to date).
What the tests share besides this fixture is in tests/helpers/."""

from __future__ import annotations

import os

import pytest

from helpers import FMUS, build_all


@pytest.fixture(scope="session")
def session_build():
    """The session's build (None when MROBOT_FMU_DIR names FMUs someone else built)."""
    return None if "MROBOT_FMU_DIR" in os.environ else build_all()


@pytest.fixture(scope="session", autouse=True)
def built_fmus(session_build):
    return FMUS
