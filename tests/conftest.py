"""Shared fixtures: the real-photo folder beside the project, and temporary output."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

PROJECT_ROOT = Path(__file__).resolve().parents[1]
REAL_DATA = PROJECT_ROOT.parent / "shared" / "data" / "real"


@pytest.fixture(scope="session")
def real_data() -> Path:
    """``../shared/data/real`` (read in place, never copied); skips loudly where it is absent, fails in CI."""
    if not REAL_DATA.is_dir():
        message = f"real photographs not found at ../shared/data/real (looked in {REAL_DATA})"
        if os.environ.get("CI"):
            pytest.fail(message)
        pytest.skip(message)
    return REAL_DATA
