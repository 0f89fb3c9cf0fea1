"""Fixtures for the server tests.

- ``database`` ("sqlite" | "postgresql"): every test that uses it, directly or through the
  fixtures below (or ``pytest.mark.usefixtures("database")``), runs once per database.  SQLite:
  each data dir's own file.  PostgreSQL: the session's test database (on the ``postgres``
  server of tests/conftest.py), given to every ``Settings()`` of the test through
  ``GG_DATABASE_URL`` (subprocesses inherit it), emptied after the test.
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
import sqlalchemy as sa
from fastapi.testclient import TestClient
from sqlmodel import SQLModel

from server.app import create_app
from server.db import create_db_engine, init_db
from server.settings import Settings
from server.testing import write_rig_and_floor
from tests.postgres import ThrowawayPostgres
from tests.server.seeding import SeededRun, seed_run

DATABASES = ("sqlite", "postgresql")
TEST_DATABASE = "groundgazer_tests"


def pytest_generate_tests(metafunc: pytest.Metafunc) -> None:
    if "database" in metafunc.fixturenames:
        metafunc.parametrize("database", DATABASES, indirect=True)


class SharedTestDatabase:
    """The PostgreSQL database the session's tests share: migrated once, emptied after each test
    (18 ms where a new database costs 0.5 s)."""

    def __init__(self, server: ThrowawayPostgres) -> None:
        self.url = server.create_database(TEST_DATABASE)
        self.engine = create_db_engine(self.url)
        init_db(self.engine)

    def empty(self) -> None:
        """End the test's connections (a stream left unread holds a transaction open), then
        empty every table; ids start at 1 again."""
        quote = self.engine.dialect.identifier_preparer.quote
        tables = ", ".join(quote(table.name) for table in SQLModel.metadata.sorted_tables)
        with self.engine.begin() as connection:
            connection.execute(
                sa.text(
                    "SELECT pg_terminate_backend(pid) FROM pg_stat_activity "
                    "WHERE datname = current_database() AND pid <> pg_backend_pid()"
                )
            )
            connection.execute(sa.text(f"TRUNCATE {tables} RESTART IDENTITY CASCADE"))


@pytest.fixture(scope="session")
def shared_test_database(postgres: ThrowawayPostgres) -> Iterator[SharedTestDatabase]:
    database = SharedTestDatabase(postgres)
    yield database
    database.engine.dispose()


@pytest.fixture
def database(request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch) -> Iterator[str]:
    """ "sqlite" or "postgresql" (parametrised): the database of every server the test starts."""
    if request.param == "sqlite":
        monkeypatch.delenv("GG_DATABASE_URL", raising=False)
        yield "sqlite"
        return
    shared: SharedTestDatabase = request.getfixturevalue("shared_test_database")
    monkeypatch.setenv("GG_DATABASE_URL", shared.url)
    try:
        yield "postgresql"
    finally:
        shared.empty()


@pytest.fixture
def rig_floor(tmp_path) -> tuple[str, str]:
    return write_rig_and_floor(tmp_path / "inputs")


@pytest.fixture
def make_client(tmp_path, database) -> Iterator[Callable[..., TestClient]]:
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
