"""The browser pages and what the dashboard needs besides the core API.

- ``GET /``, ``/label``, ``/score``: ``static/index.html`` (dashboard), ``label.html``, ``score.html``
  (``STATIC_DIR``; the app serves the rest of it under ``/static``).
- ``GET /api/runs/{id}/floor``: the run's floor map as JSON (the ``floor.yaml`` fields plus ``size_m``).
- ``GET /api/viser``: whether the viser 3D view runs and on which port (the dashboard embeds it).
- ``GET /docs``, ``/redoc``: the API docs with their assets served here, no CDN (``server/routes/api_docs.py``).
"""

from __future__ import annotations

from pathlib import Path

from fastapi import APIRouter, HTTPException, Request, status
from fastapi.responses import FileResponse, HTMLResponse

from groundgazer.floor import floor_to_dict
from server.deps import ManagerDep, SessionDep, SettingsDep
from server.params import RunId
from server.routes import api_docs
from server.routes.runs import get_run_or_404
from server.viser import ViserHandle

router = APIRouter()
router.include_router(api_docs.router)


def _static_dir() -> Path:
    """The browser pages: ``server/static`` in an installed wheel (the build puts the source
    tree's top-level ``static/`` there), else that ``static/`` (editable install, tests)."""
    installed = Path(__file__).resolve().parents[1] / "static"
    return installed if installed.is_dir() else Path(__file__).resolve().parents[2] / "static"


STATIC_DIR = _static_dir()
PAGES = {"/": "index.html", "/label": "label.html", "/score": "score.html"}
NO_CACHE = {"Cache-Control": "no-cache"}  # revalidate: a new version of the page shows on reload


def _page_endpoint(file_name: str):
    path = STATIC_DIR / file_name

    def page() -> FileResponse | HTMLResponse:
        if path.is_file():
            return FileResponse(path, media_type="text/html", headers=NO_CACHE)
        return HTMLResponse(
            f'<!doctype html><meta charset="utf-8"><title>GroundGazer</title><p>{file_name} is not installed. '
            'API: <a href="/docs">/docs</a></p>',
            status_code=status.HTTP_404_NOT_FOUND,
        )

    page.__name__ = f"page_{path.stem}"
    return page


for _route, _file in PAGES.items():
    router.add_api_route(
        _route, _page_endpoint(_file), methods=["GET"], include_in_schema=False, response_model=None
    )


@router.get("/api/runs/{run_id}/floor", tags=["runs"])
def run_floor(run_id: RunId, session: SessionDep, manager: ManagerDep) -> dict:
    """The floor map the run used: ``square_size_m``, ``columns``, ``rows``, ``even_color``,
    ``markers`` (payload, kind, square, up_deg, size_m?), and ``size_m`` [width, height]."""
    get_run_or_404(session, run_id)
    pair = manager.rig_and_floor(run_id)
    if pair is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, detail=f"run {run_id} has no floor map")
    floor = pair[1]
    return {**floor_to_dict(floor), "size_m": list(floor.size_m)}


@router.get("/api/viser", tags=["pages"])
def viser_info(request: Request, settings: SettingsDep) -> dict:
    """``{"enabled": bool, "port": int | None}``: the viser 3D view is served on this port of the same host."""
    handle: ViserHandle | None = request.app.state.viser
    if handle is None:
        return {"enabled": False, "port": None, "configured": settings.viser_enabled}
    return {"enabled": True, "port": handle.port, "configured": True}
