"""The app factory: ``create_app(settings) -> FastAPI`` with its lifespan.

Lifespan: open the database (WAL) and create missing tables (ours and the
labeler's), mark runs a crash left 'running' as 'interrupted', start the run
manager (and the run of ``settings.start_source``), start the viser scene when
the ``server/viser/`` package exists and ``settings.viser_enabled``; on shutdown stop
them in reverse order (active runs become 'stopped', every pending pose is written).

Routers: one module per resource in ``server/routes/`` exposing ``router``;
``ROUTE_MODULES`` lists them, modules that do not exist (yet) are skipped.
``app.state`` holds ``settings``, ``engine``, ``hub``, ``manager``, ``viser``.
"""

from __future__ import annotations

import asyncio
import importlib
import logging
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from pathlib import Path

from fastapi import Depends, FastAPI, Request
from fastapi.responses import FileResponse, HTMLResponse, JSONResponse
from fastapi.staticfiles import StaticFiles
from sqlmodel import Session

from groundgazer import __version__
from groundgazer.errors import GroundGazerError
from server import crud
from server.db import create_db_engine, init_db
from server.live import LiveHub
from server.models import RunCreate
from server.runner import LocalizerFactory, RunManager, SourceFactory
from server.security import require_token_for_writes
from server.settings import Settings

log = logging.getLogger(__name__)

STATIC_DIR = Path(__file__).resolve().parents[1] / "static"
# Order matters only for the OpenAPI page.
ROUTE_MODULES = ("health", "runs", "poses", "frames", "live", "push", "labels", "scores", "pages")
# Pages served from static/ unless server/routes/pages.py takes them over.
PAGES = {"/": "index.html", "/label": "label.html", "/score": "score.html"}


def _import_route_module(name: str):
    module_name = f"server.routes.{name}"
    try:
        return importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        if exc.name != module_name:
            raise
        return None


def _start_viser(settings: Settings, manager: RunManager):
    if not settings.viser_enabled:
        return None
    try:
        viser_scene = importlib.import_module("server.viser")
    except ModuleNotFoundError as exc:
        if exc.name != "server.viser":
            raise
        return None
    try:
        return viser_scene.start_viser(settings, manager)
    except Exception:  # the 3D view is optional; the server must still come up
        log.exception("viser scene could not start; continuing without it")
        return None


def _make_lifespan(
    localizer_factory: LocalizerFactory | None, source_factory: SourceFactory | None
):
    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        settings: Settings = app.state.settings
        settings.data_dir.mkdir(parents=True, exist_ok=True)
        engine = create_db_engine(settings.db_path)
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
        docs_url=None,  # /docs and /redoc come from server/routes/api_docs.py: no CDN
        redoc_url=None,
    )
    app.state.settings = settings

    @app.exception_handler(GroundGazerError)
    async def _user_error(_request: Request, exc: GroundGazerError) -> JSONResponse:
        return JSONResponse(status_code=400, content={"detail": str(exc)})

    for name in ROUTE_MODULES:
        module = _import_route_module(name)
        if module is not None:
            app.include_router(module.router)

    static_dir = STATIC_DIR
    if static_dir.is_dir():
        app.mount("/static", StaticFiles(directory=static_dir), name="static")
    if _import_route_module("pages") is None:
        _add_static_pages(app, static_dir)
    return app


def _add_static_pages(app: FastAPI, static_dir: Path) -> None:
    """``/`` -> static/index.html etc. (when the file exists; ``/`` falls back to a small page)."""
    for route_path, file_name in PAGES.items():
        app.add_api_route(
            route_path,
            _page_endpoint(static_dir / file_name, fallback=route_path == "/"),
            methods=["GET"],
            include_in_schema=False,
            response_class=HTMLResponse,
        )


def _page_endpoint(path: Path, *, fallback: bool):
    def page():
        if path.is_file():
            return FileResponse(path, media_type="text/html")
        if fallback:
            return HTMLResponse(_FALLBACK_INDEX)
        return HTMLResponse(f"<p>{path.name} is not installed</p>", status_code=404)

    return page


_FALLBACK_INDEX = """<!doctype html><meta charset="utf-8"><title>GroundGazer</title>
<h1>GroundGazer</h1><p>The dashboard is not installed. API: <a href="/docs">/docs</a>,
runs: <a href="/api/runs">/api/runs</a>.</p>"""
