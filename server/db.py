"""SQLite through SQLModel: the engine (WAL mode), table creation, sessions.

One database file per data dir (``Settings.db_path``).  WAL lets the API read
while the recorder writes; ``synchronous=NORMAL`` is safe in WAL mode (a
power cut may lose the last transactions, never corrupt the file).
Connections may be used from any thread (the recorder thread writes, request
threads read); SQLite serialises writers, ``busy_timeout`` makes them wait.
"""

from __future__ import annotations

import logging
from collections.abc import Iterator
from pathlib import Path

from sqlalchemy import Engine, event
from sqlmodel import Session, SQLModel, create_engine

from server import label_models, models

log = logging.getLogger(__name__)

BUSY_TIMEOUT_MS = 30_000
CACHE_KIB = 64 * 1024  # page cache per connection

# The modules whose tables live in this database: imported so that SQLModel.metadata knows them.
TABLE_MODULES = (models, label_models)


def create_db_engine(db_path: str | Path) -> Engine:
    """An engine on the SQLite file ``db_path`` (created with its folder if missing), WAL mode."""
    db_path = Path(db_path)
    db_path.parent.mkdir(parents=True, exist_ok=True)
    engine = create_engine(
        f"sqlite:///{db_path}",
        connect_args={"check_same_thread": False, "timeout": BUSY_TIMEOUT_MS / 1000},
        pool_size=8,
        max_overflow=16,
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


def init_db(engine: Engine) -> None:
    """Create missing tables (ours and the labeler's); existing data is kept."""
    SQLModel.metadata.create_all(engine)
    log.debug("database ready (%s)", ", ".join(m.__name__ for m in TABLE_MODULES))


def session_scope(engine: Engine) -> Iterator[Session]:
    """A session for one request (FastAPI dependency body); closed afterwards."""
    with Session(engine) as session:
        yield session
