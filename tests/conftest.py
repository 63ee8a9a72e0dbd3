"""Shared fixtures. Environment-dependent skips live in tests/envskip.py."""
from __future__ import annotations

import pathlib

import pytest

ROOT = pathlib.Path(__file__).resolve().parent.parent
SHARED = ROOT.parent / "shared"
REAL_DATA = SHARED / "data" / "real"


@pytest.fixture(scope="session")
def real_data() -> pathlib.Path:
    if not REAL_DATA.is_dir():
        pytest.skip(f"recorded walking data not found at {REAL_DATA}")
    return REAL_DATA


@pytest.fixture(scope="session")
def demo_1khz(tmp_path_factory) -> dict:
    """The demo as it runs by default, 1 kHz, on the example's safety bounds, once per
    session (tests/demo_run.py): its output folder, the daemon's exit status and what
    /proc said about the live daemon."""
    from demo_run import run_demo_1khz
    return run_demo_1khz(tmp_path_factory.mktemp("demo_1khz"))
