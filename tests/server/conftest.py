"""Fixtures for the server tests.

- ``rig_floor``: ``(rig_path, floor_path)`` (str) of a small rig and floor for the
  fake sources (``server.testing.write_rig_and_floor``), in the test's temp dir.
- ``make_client(**settings)``: an entered ``TestClient`` of the real app (viser off)
  on a fresh data dir, closed after the test; ``client``: one with the defaults.
- ``seeded``: a finished run seeded into ``client``'s database (tests/server/seeding.py).

Fake apps (fake localizer and sources) come from ``server.testing.fake_app``.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator

import pytest
from fastapi.testclient import TestClient

from server.app import create_app
from server.settings import Settings
from server.testing import write_rig_and_floor
from tests.server.seeding import SeededRun, seed_run


@pytest.fixture
def rig_floor(tmp_path) -> tuple[str, str]:
    return write_rig_and_floor(tmp_path / "inputs")


@pytest.fixture
def make_client(tmp_path) -> Iterator[Callable[..., TestClient]]:
    """``make_client(**settings)`` -> an entered TestClient on a fresh data dir (closed at the end)."""
    clients: list[TestClient] = []

    def make(**overrides) -> TestClient:
        settings = Settings(
            data_dir=tmp_path / f"data{len(clients)}", viser_enabled=False, **overrides
        )
        client = TestClient(create_app(settings))
        client.__enter__()
        clients.append(client)
        return client

    yield make
    for client in reversed(clients):
        client.__exit__(None, None, None)


@pytest.fixture
def client(make_client) -> TestClient:
    return make_client()


@pytest.fixture
def seeded(client) -> SeededRun:
    return seed_run(client)
