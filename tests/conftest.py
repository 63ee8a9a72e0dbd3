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
