"""The database: an engine on SQLite (the embedded default) or PostgreSQL, its schema through
Alembic migrations, sessions.

- SQLite: one file per data dir (``Settings.db_path``).  WAL lets the API read while the
  recorder writes; ``synchronous=NORMAL`` is safe in WAL mode (a power cut may lose the last
  transactions, never corrupt the file).  Connections may be used from any thread (the
  recorder thread writes, request threads read); SQLite serialises writers, ``busy_timeout``
  makes them wait.
- PostgreSQL (``Settings.database_url``, a lab's shared server): psycopg 3, a pool of
  connections checked before use (a restarted database server costs one failed ping, not a
  failed request).

Schema: ``init_db(engine)`` brings any database to the newest revision in ``server/migrations``
(Alembic, run through its API: no alembic.ini at run time).  A database made before migrations
existed (tables but no ``alembic_version``) is first stamped with the revision its tables match
(``unversioned_revision``), then upgraded: no row is lost.  docs/server.md says how to add a
revision.
"""

from __future__ import annotations

import logging
from collections.abc import Iterator
from pathlib import Path

import sqlalchemy as sa
from alembic import command
from alembic.config import Config
from alembic.runtime.migration import MigrationContext
from sqlalchemy import Connection, Engine, event
from sqlalchemy.engine import make_url
from sqlmodel import Session, create_engine

from server import label_models, models

log = logging.getLogger(__name__)

BUSY_TIMEOUT_MS = 30_000
CACHE_KIB = 64 * 1024  # page cache per connection
POOL = {"pool_size": 8, "max_overflow": 16}

# The modules whose tables live in this database: imported so that SQLModel.metadata knows them.
TABLE_MODULES = (models, label_models)

MIGRATIONS_DIR = Path(__file__).resolve().with_name("migrations")
# Unversioned databases, by what create_all made of the models of their time:
BASELINE_REVISION = "0001"  # the schema of commit 913a73e: the first that labs kept data in
POSE_SIGMAS_REVISION = "0002"  # the pose table's sigma_*, reason columns (made by create_all too)
BASELINE_TABLES = frozenset({"run", "pose", "frame_record", "run_event", "label"})
# Two servers starting on one PostgreSQL database migrate one after the other (pg_advisory_xact_lock).
MIGRATION_LOCK_KEY = 0x6767_0001


def create_db_engine(url: str | Path) -> Engine:
    """An engine on ``url``: a SQLAlchemy URL (``sqlite:///PATH``,
    ``postgresql+psycopg://...``), or a path, meaning the SQLite file there.  A SQLite file's
    folder is created if missing.  Raises ValueError for another kind of database."""
    parsed = make_url(f"sqlite:///{url}" if isinstance(url, Path) or "://" not in url else url)
    backend = parsed.get_backend_name()
    if backend == "sqlite":
        return _sqlite_engine(parsed)
    if backend == "postgresql":
        return create_engine(parsed, pool_pre_ping=True, **POOL)
    raise ValueError(f"unsupported database {backend!r}: expected sqlite or postgresql")


def _sqlite_engine(url: sa.URL) -> Engine:
    if url.database and url.database != ":memory:":
        Path(url.database).parent.mkdir(parents=True, exist_ok=True)
    engine = create_engine(
        url,
        connect_args={"check_same_thread": False, "timeout": BUSY_TIMEOUT_MS / 1000},
        **POOL,
    )

    @event.listens_for(engine, "connect")
    def _set_pragmas(dbapi_connection, _record) -> None:  # pragma: no cover - trivial
        cursor = dbapi_connection.cursor()
        cursor.execute("PRAGMA journal_mode=WAL")
        cursor.execute("PRAGMA synchronous=NORMAL")
        cursor.execute(f"PRAGMA busy_timeout={BUSY_TIMEOUT_MS}")
        cursor.execute(
            f"PRAGMA cache_size=-{CACHE_KIB}"
        )  # negative: KiB; the default 2 MB thrashes at 1M poses
        cursor.close()

    return engine


def alembic_config(connection: Connection | None = None) -> Config:
    """The Alembic configuration of ``server/migrations``; ``connection``: the one to migrate
    (``env.py`` uses it instead of opening its own)."""
    config = Config()
    config.set_main_option("script_location", str(MIGRATIONS_DIR))
    config.attributes["connection"] = connection
    return config


def unversioned_revision(connection: Connection) -> str | None:
    """The revision a database without ``alembic_version`` is at, judged by its tables (made by
    ``create_all`` before migrations existed); None for a versioned or an empty database.
    Raises RuntimeError for tables that match no revision (nothing is changed then)."""
    inspector = sa.inspect(connection)
    tables = set(inspector.get_table_names())
    if "alembic_version" in tables or not tables & BASELINE_TABLES:
        return None
    if missing := sorted(BASELINE_TABLES - tables):
        raise RuntimeError(
            f"the database has GroundGazer tables of an unknown version (no {', '.join(missing)} "
            "table) and no schema version: migrate it by hand or start on an empty database"
        )
    pose_columns = {column["name"] for column in inspector.get_columns("pose")}
    return POSE_SIGMAS_REVISION if "sigma_x_mm" in pose_columns else BASELINE_REVISION


def current_revision(connection: Connection) -> str | None:
    return MigrationContext.configure(connection).get_current_revision()


def init_db(engine: Engine) -> str:
    """Bring the database to the newest schema revision (creating the tables of an empty one);
    existing data is kept.  Returns the revision."""
    with engine.begin() as connection:
        if connection.dialect.name == "postgresql":
            connection.execute(
                sa.text("SELECT pg_advisory_xact_lock(:key)"), {"key": MIGRATION_LOCK_KEY}
            )
        config = alembic_config(connection)
        unversioned = unversioned_revision(connection)
        if unversioned is not None:
            log.warning(
                "the database has no schema version (made before migrations): its tables are "
                "revision %s; stamping it so and upgrading",
                unversioned,
            )
            command.stamp(config, unversioned)
        before = current_revision(connection)
        command.upgrade(config, "head")
        after = current_revision(connection)
    if before != after:
        log.info("database schema upgraded from %s to %s", before or "nothing", after)
    log.debug("database ready (%s)", ", ".join(m.__name__ for m in TABLE_MODULES))
    assert after is not None
    return after


def session_scope(engine: Engine) -> Iterator[Session]:
    """A session for one request (FastAPI dependency body); closed afterwards."""
    with Session(engine) as session:
        yield session
