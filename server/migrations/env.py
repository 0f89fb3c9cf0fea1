"""Alembic environment: the revisions in ``versions/`` applied to the server's database.

At run time ``server.db.init_db(engine)`` hands its connection over
(``config.attributes["connection"]``, one transaction).  From the command line (developers,
docs/server.md: "Changing the schema"), ``alembic -x url=URL ...`` names the database, else
``GG_DATABASE_URL`` / ``GG_DATA_DIR`` as for the server; ``--sql`` prints the SQL instead.

Autogenerate compares against ``SQLModel.metadata`` (every table module, ``server.db``) and
writes plain SQLAlchemy types (``render_item``), so a revision imports nothing of the server.
"""

from __future__ import annotations

from alembic import context
from sqlalchemy import Connection
from sqlmodel import SQLModel
from sqlmodel.sql.sqltypes import AutoString, UTCDateTime

from server.db import create_db_engine


def render_item(kind: str, obj, autogen_context) -> str | bool:
    """SQLModel's AutoString as ``sa.String``, UTCDateTime as ``sa.DateTime(timezone=True)``
    (what they are in the database)."""
    if kind == "type" and isinstance(obj, AutoString):
        return f"sa.String({obj.length})" if obj.length else "sa.String()"
    if kind == "type" and isinstance(obj, UTCDateTime):
        return "sa.DateTime(timezone=True)"
    return False


def options(dialect_name: str) -> dict:
    return {
        "target_metadata": SQLModel.metadata,
        "render_item": render_item,
        "compare_type": True,
        # SQLite can alter a column only by copying the table: "batch" operations do that.
        "render_as_batch": dialect_name == "sqlite",
    }


def run_migrations(connection: Connection) -> None:
    context.configure(connection=connection, **options(connection.dialect.name))
    with context.begin_transaction():
        context.run_migrations()


def database_url() -> str:
    url = context.get_x_argument(as_dictionary=True).get("url")
    if url:
        return url
    from server.settings import Settings

    return Settings().db_url


if context.is_offline_mode():
    url = database_url()
    context.configure(url=url, literal_binds=True, **options(url.partition(":")[0].split("+")[0]))
    with context.begin_transaction():
        context.run_migrations()
elif (given := context.config.attributes.get("connection")) is not None:
    run_migrations(given)
else:
    engine = create_db_engine(database_url())
    try:
        with engine.begin() as connection:
            run_migrations(connection)
    finally:
        engine.dispose()
