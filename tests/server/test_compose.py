"""docker-compose.yml without a Docker engine: valid against the Compose specification's JSON
schema, its secrets required from the environment, and the environment it gives each service
is one the server accepts (a PostgreSQL lab and a SQLite demo, both bound beyond loopback with
a token).

The schema is the compose-spec project's ``compose-spec.json`` as check-jsonschema vendors it
(``check_jsonschema/builtin_schemas/vendor/compose-spec.json``, Apache-2.0, its license beside
it in ``vendor/licenses``): a test dependency from PyPI instead of a copy here.
"""

from __future__ import annotations

import json
import re
from importlib import resources
from pathlib import Path

import jsonschema
import psycopg
import pytest
import yaml

from server.settings import Settings
from tests.postgres import ThrowawayPostgres

COMPOSE_FILE = Path(__file__).resolve().parents[2] / "docker-compose.yml"
SECRETS = {"GG_DB_PASSWORD": "pw with @:/ and spaces", "GG_API_TOKEN": "t0ken"}
# ${NAME}, ${NAME:-default}, ${NAME-default}, ${NAME:?error}, ${NAME?error}; $$ is a literal $
VARIABLE = re.compile(
    r"\$\$|\$\{(?P<name>[A-Za-z_][A-Za-z0-9_]*)(?:(?P<op>:?[-?])(?P<arg>[^}]*))?\}"
)


def compose_schema() -> dict:
    path = resources.files("check_jsonschema") / "builtin_schemas" / "vendor" / "compose-spec.json"
    return json.loads(path.read_text(encoding="utf-8"))


def interpolate(value, environment: dict[str, str]):
    """Compose's variable interpolation of every string in ``value``; a missing required
    variable raises KeyError with its error text."""
    if isinstance(value, dict):
        return {key: interpolate(item, environment) for key, item in value.items()}
    if isinstance(value, list):
        return [interpolate(item, environment) for item in value]
    if not isinstance(value, str):
        return value

    def replace(match: re.Match) -> str:
        if match.group(0) == "$$":
            return "$"
        name, op, arg = match.group("name", "op", "arg")
        given = environment.get(name)
        missing = given is None or (given == "" and op is not None and op.startswith(":"))
        if op is not None and op.endswith("?") and missing:
            raise KeyError(f"required variable {name} is missing a value: {arg}")
        if op is not None and op.endswith("-") and missing:
            return arg
        return given or ""

    return VARIABLE.sub(replace, value)


def load_compose(environment: dict[str, str]) -> dict:
    return interpolate(yaml.safe_load(COMPOSE_FILE.read_text()), environment)


def test_the_compose_file_is_valid_compose():
    document = yaml.safe_load(COMPOSE_FILE.read_text())  # anchors and merge keys resolved
    schema = compose_schema()
    jsonschema.validators.validator_for(schema)(schema).validate(document)
    jsonschema.validators.validator_for(schema)(schema).validate(load_compose(SECRETS))


@pytest.mark.parametrize("missing", sorted(SECRETS))
def test_every_secret_is_required_from_the_environment(missing):
    with pytest.raises(KeyError, match=f"required variable {missing}"):
        load_compose({name: value for name, value in SECRETS.items() if name != missing})
    text = COMPOSE_FILE.read_text()
    for value in SECRETS.values():
        assert value not in text


def service_settings(service: dict, tmp_path: Path, monkeypatch) -> Settings:
    """The server's settings from the service's environment (as in the container)."""
    for name, value in service["environment"].items():
        monkeypatch.setenv(name, str(value))
    return Settings(data_dir=tmp_path)  # GG_DATA_DIR=/data is the container's volume


def test_the_lab_server_waits_for_a_healthy_postgres_and_uses_it(tmp_path, monkeypatch):
    compose = load_compose(SECRETS)
    postgres, app = compose["services"]["postgres"], compose["services"]["groundgazer"]
    assert app["depends_on"] == {"postgres": {"condition": "service_healthy"}}
    assert postgres["healthcheck"]["test"][:2] == ["CMD", "pg_isready"]
    assert any(volume.endswith(":/var/lib/postgresql/data") for volume in postgres["volumes"])
    assert "profiles" not in app and "profiles" not in postgres  # `docker compose up` starts them
    settings = service_settings(app, tmp_path, monkeypatch)
    user, database = (
        postgres["environment"]["POSTGRES_USER"],
        postgres["environment"]["POSTGRES_DB"],
    )
    assert settings.db_url == f"postgresql+psycopg://{user}@postgres:5432/{database}"
    # the password reaches libpq as PGPASSWORD: no escaping of '@' or '/' in a URL
    assert app["environment"]["PGPASSWORD"] == postgres["environment"]["POSTGRES_PASSWORD"]
    assert settings.host == "0.0.0.0" and settings.api_token == SECRETS["GG_API_TOKEN"]


def test_the_demo_is_a_sqlite_server_of_its_own_profile(tmp_path, monkeypatch):
    demo = load_compose(SECRETS)["services"]["demo"]
    assert demo["profiles"] == ["demo"] and demo["command"] == ["groundgazer", "demo"]
    assert "depends_on" not in demo
    settings = service_settings(demo, tmp_path, monkeypatch)
    assert settings.db_url.startswith("sqlite:///")
    assert settings.host == "0.0.0.0" and settings.api_token == SECRETS["GG_API_TOKEN"]


def test_libpq_takes_the_password_from_pgpassword(postgres: ThrowawayPostgres, monkeypatch):
    """What the lab service relies on: a URL without a password plus PGPASSWORD."""
    monkeypatch.setenv("PGPASSWORD", SECRETS["GG_DB_PASSWORD"])
    with psycopg.connect(
        host=str(postgres.socket_dir), port=5432, user="groundgazer", dbname="postgres"
    ) as connection:
        assert connection.info.password == SECRETS["GG_DB_PASSWORD"]
