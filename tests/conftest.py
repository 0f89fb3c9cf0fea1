"""Shared fixtures: the real-photo folder beside the project, a throwaway PostgreSQL server.

The tests never read ``GG_*`` settings from the environment that runs them (a developer's
``GG_DATABASE_URL`` must not send test runs into a lab database): ``pytest_configure`` drops
them, but for the few that steer the tests themselves (``TEST_CONTROLS``); fixtures set what a
test needs (tests/server/conftest.py: ``database``).
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path
from typing import NoReturn

import pytest

from groundgazer.tuning import tune_process
from tests.postgres import ThrowawayPostgres

PROJECT_ROOT = Path(__file__).resolve().parents[1]
REAL_DATA = PROJECT_ROOT.parent / "shared" / "data" / "real"


# What the tests themselves read (rewrite golden files, fuzzer budget): not server settings.
TEST_CONTROLS = ("GG_UPDATE_GOLDEN", "GG_FUZZ_SEED", "GG_FUZZ_EXAMPLES")


def pytest_configure(config: pytest.Config) -> None:
    tune_process()  # as the command line and the server's processes run
    for name in [name for name in os.environ if name.startswith("GG_")]:
        if name not in TEST_CONTROLS:
            del os.environ[name]


def skip_or_fail_in_ci(message: str) -> NoReturn:
    """Skip with ``message`` (NOT RUN says it loudly); with ``CI`` set, fail instead."""
    if os.environ.get("CI"):
        pytest.fail(message)
    pytest.skip(message)


@pytest.fixture(scope="session")
def real_data() -> Path:
    """``../shared/data/real`` (read in place, never copied); skips loudly where it is absent, fails in CI."""
    if not REAL_DATA.is_dir():
        skip_or_fail_in_ci(
            f"real photographs not found at ../shared/data/real (looked in {REAL_DATA})"
        )
    return REAL_DATA


@pytest.fixture(scope="session")
def postgres() -> Iterator[ThrowawayPostgres]:
    """A PostgreSQL server of this test session (tests/postgres.py), stopped at its end; skips
    loudly where none can start here (no binaries), fails in CI."""
    try:
        server = ThrowawayPostgres()
        server.start()
    except (FileNotFoundError, RuntimeError) as exc:
        skip_or_fail_in_ci(f"PostgreSQL tests NOT RUN: {exc}")
    try:
        yield server
    finally:
        server.stop()
