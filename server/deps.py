"""FastAPI dependencies as ``Annotated`` aliases: ``SessionDep``, ``SettingsDep``, ``ManagerDep``.

The app factory stores ``settings``, ``engine`` and ``manager`` on ``app.state``;
these read them from the connection, so they work for HTTP and WebSocket routes.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Annotated

from fastapi import Depends
from sqlmodel import Session
from starlette.requests import HTTPConnection

from server.runner import RunManager
from server.settings import Settings


# Dependencies that only read app.state are ``async def``: FastAPI runs a plain ``def``
# dependency in its thread pool, a thread hop per dependency per request (four on a push).
async def get_settings(connection: HTTPConnection) -> Settings:
    return connection.app.state.settings


def get_session(connection: HTTPConnection) -> Iterator[Session]:
    with Session(connection.app.state.engine) as session:
        yield session


async def get_manager(connection: HTTPConnection) -> RunManager:
    return connection.app.state.manager


SettingsDep = Annotated[Settings, Depends(get_settings)]
SessionDep = Annotated[Session, Depends(get_session)]
ManagerDep = Annotated[RunManager, Depends(get_manager)]
