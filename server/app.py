"""The app factory: ``create_app(settings) -> FastAPI`` with its lifespan.

Lifespan: open the database (``Settings.db_url``: SQLite in WAL mode, or PostgreSQL) and
bring its schema to the newest revision (``server.db.init_db``: ours and the labeler's
tables), mark runs a crash left 'running' as 'interrupted', start the run
manager (and the run of ``settings.start_source``), start the viser scene unless
``settings.viser_enabled`` is off; on shutdown stop them in reverse order (active runs
become 'stopped', every pending pose is written).

Routers: one module per resource in ``server/routes/`` exposing ``router``, all in
``ROUTERS``.  ``app.state`` holds ``settings``, ``engine``, ``hub``, ``manager``, ``viser``
(the ``ViserHandle``, None when the 3D view is off).
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

from fastapi import Depends, FastAPI, Request
from fastapi.responses import JSONResponse
from fastapi.staticfiles import StaticFiles
from sqlmodel import Session

from groundgazer import __version__
from groundgazer.errors import GroundGazerError
from server import crud, errors
from server.db import create_db_engine, init_db
from server.errors import SafeJSONResponse
from server.http_methods import MethodsMiddleware
from server.live import LiveHub
from server.logs import install_redaction
from server.models import RunCreate
from server.routes import frames, health, labels, live, pages, poses, push, runs, scores
from server.routes.pages import STATIC_DIR
from server.runner import LocalizerFactory, RunManager, SourceFactory
from server.security import exposure_error, require_token_for_writes
from server.settings import Settings
from server.viser import ViserHandle, start_viser

log = logging.getLogger(__name__)

# Order matters only for the OpenAPI page.
ROUTERS = (
    health.router,
    runs.router,
    poses.router,
    frames.router,
    live.router,
    push.router,
    labels.router,
    scores.router,
    pages.router,
)


def _start_viser(settings: Settings, manager: RunManager) -> ViserHandle | None:
    """The viser 3D view, unless the settings switch it off.  It follows the server's rule
    (``server.security.exposure_error``): beyond loopback only with a token or ``insecure``;
    otherwise it listens on 127.0.0.1."""
    if not settings.viser_enabled:
        return None
    refused = exposure_error(settings)
    if refused is not None:
        log.warning("viser 3D view on 127.0.0.1 only: %s", refused)
        settings = settings.model_copy(update={"host": "127.0.0.1"})
    return start_viser(settings, manager)


def _make_lifespan(
    localizer_factory: LocalizerFactory | None, source_factory: SourceFactory | None
):
    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        settings: Settings = app.state.settings
        install_redaction()  # after uvicorn configured logging: no token in an access log line
        settings.data_dir.mkdir(parents=True, exist_ok=True)
        engine = create_db_engine(settings.db_url)
        init_db(engine)
        with Session(engine) as session:
            interrupted = crud.mark_interrupted_runs(session)
        if interrupted:
            log.warning(
                "runs %s were running when the server last stopped: marked interrupted", interrupted
            )
        hub = LiveHub(queue_size=settings.ws_queue_size)
        hub.bind(asyncio.get_running_loop())
        manager = RunManager(
            settings,
            engine,
            hub,
            localizer_factory=localizer_factory,
            source_factory=source_factory,
        )
        manager.start()
        app.state.engine, app.state.hub, app.state.manager = engine, hub, manager
        app.state.viser = None
        try:
            if settings.start_source:
                request = RunCreate(
                    source=settings.start_source,
                    rig=str(settings.default_rig) if settings.default_rig else None,
                    floor=str(settings.default_floor) if settings.default_floor else None,
                    name=settings.start_name,
                )
                await asyncio.to_thread(manager.start_run, request)
            app.state.viser = await asyncio.to_thread(_start_viser, settings, manager)
            yield
        finally:
            if app.state.viser is not None:
                try:
                    app.state.viser.stop()
                except Exception:
                    log.exception("stopping the viser scene failed")
            await asyncio.to_thread(manager.shutdown)
            engine.dispose()

    return lifespan


def create_app(
    settings: Settings | None = None,
    *,
    localizer_factory: LocalizerFactory | None = None,
    source_factory: SourceFactory | None = None,
) -> FastAPI:
    """The GroundGazer web app.  ``localizer_factory(rig, floor)`` and ``source_factory(spec, **kw)``
    replace the real localizer / ``open_source`` (tests use small fakes)."""
    settings = settings or Settings()
    app = FastAPI(
        title="GroundGazer",
        version=__version__,
        description="Millimetre planar reference localization: runs, live poses, pose history, frames.",
        lifespan=_make_lifespan(localizer_factory, source_factory),
        dependencies=[Depends(require_token_for_writes)],
        default_response_class=SafeJSONResponse,
        docs_url=None,  # /docs and /redoc come from server/routes/api_docs.py: no CDN
        redoc_url=None,
    )
    app.state.settings = settings
    errors.install(app)
    app.add_middleware(MethodsMiddleware)

    @app.exception_handler(GroundGazerError)
    async def _user_error(_request: Request, exc: GroundGazerError) -> JSONResponse:
        return SafeJSONResponse(status_code=400, content={"detail": str(exc)})

    for router in ROUTERS:
        app.include_router(router)
    if STATIC_DIR.is_dir():
        app.mount("/static", StaticFiles(directory=STATIC_DIR), name="static")
    return app
