"""``GG_DATABASE_URL``: which database the server opens, and the refusals a person can act on."""

from __future__ import annotations

import pytest
from pydantic import ValidationError

from groundgazer.cli import main
from server.db import create_db_engine
from server.settings import Settings


def test_without_a_url_the_database_is_the_sqlite_file_in_the_data_dir(tmp_path):
    settings = Settings(data_dir=tmp_path)
    assert settings.db_url == f"sqlite:///{tmp_path / 'groundgazer.db'}"
    assert Settings(data_dir=tmp_path, database_url="  ").db_url == settings.db_url


@pytest.mark.parametrize("scheme", ["postgresql", "postgres", "postgresql+psycopg"])
def test_postgresql_urls_all_mean_psycopg_3(scheme, monkeypatch):
    monkeypatch.setenv("GG_DATABASE_URL", f"{scheme}://gg:pw@db.lab:5432/groundgazer")
    assert Settings().db_url == "postgresql+psycopg://gg:pw@db.lab:5432/groundgazer"


def test_another_database_is_refused_without_showing_the_password(tmp_path, capsys, monkeypatch):
    with pytest.raises(ValidationError, match="unsupported database 'mysql'") as refused:
        Settings(database_url="mysql://gg:hunter2@db/gg")
    assert "hunter2" not in str(refused.value)
    with pytest.raises(ValueError, match="unsupported database 'mysql'"):
        create_db_engine("mysql://gg@db/gg")
    monkeypatch.setenv("GG_DATABASE_URL", "oracle://gg:hunter2@db/gg")
    assert main(["serve", "--data-dir", str(tmp_path)]) == 2
    error = capsys.readouterr().err
    assert "unsupported database 'oracle'" in error and "hunter2" not in error


def test_the_database_fixture_sends_every_server_of_the_test_there(make_client, database):
    """The parametrised cases really run on their database (not twice on SQLite)."""
    assert make_client().app.state.engine.dialect.name == database
    assert (Settings().database_url is not None) == (database == "postgresql")
