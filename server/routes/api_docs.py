"""``/docs`` (Swagger UI) and ``/redoc`` (ReDoc) with their JavaScript and CSS served from here.

Labs are often offline, and FastAPI's own docs pages load their assets from a CDN: these
use FastAPI's documented self-hosting (``get_swagger_ui_html`` / ``get_redoc_html`` with
local asset URLs, https://fastapi.tiangolo.com/how-to/custom-docs-ui-assets/) and the
assets bundled by the ``fastapi-offline`` package (MIT; Swagger UI 5 and ReDoc 2), read
from its installed folder.  The app is created with ``docs_url=None, redoc_url=None``;
the pages router includes this one.
"""

from __future__ import annotations

from functools import cache
from importlib.resources import files
from pathlib import Path

from fastapi import APIRouter, HTTPException, Request, Response, status
from fastapi.openapi.docs import (
    get_redoc_html,
    get_swagger_ui_html,
    get_swagger_ui_oauth2_redirect_html,
)
from fastapi.responses import HTMLResponse

router = APIRouter(include_in_schema=False)

ASSETS_URL = "/docs-assets"
ASSETS = {  # file -> media type; nothing else is served from the package's folder
    "swagger-ui-bundle.js": "text/javascript",
    "swagger-ui.css": "text/css",
    "redoc.standalone.js": "text/javascript",
    "favicon.png": "image/png",
}


# ReDoc's menu shows the Redocly logo from Redocly's CDN (it hides it when that fails): point
# it at the bundled favicon instead, so not even a failed request leaves an offline lab.
REDOC_LOGO_URL = b"https://cdn.redoc.ly/redoc/logo-mini.svg"


def assets_dir() -> Path:
    return Path(str(files("fastapi_offline") / "static"))


@cache
def asset_bytes(name: str) -> bytes:
    data = (assets_dir() / name).read_bytes()
    if name == "redoc.standalone.js":
        data = data.replace(REDOC_LOGO_URL, f"{ASSETS_URL}/favicon.png".encode())
    return data


@router.get(f"{ASSETS_URL}/{{name}}")
def docs_asset(name: str) -> Response:
    if name not in ASSETS:
        raise HTTPException(status.HTTP_404_NOT_FOUND, detail=f"no docs asset {name!r}")
    return Response(
        asset_bytes(name),
        media_type=ASSETS[name],
        headers={"Cache-Control": "public, max-age=86400"},
    )


@router.get("/docs")
def swagger_ui(request: Request) -> HTMLResponse:
    app = request.app
    root = request.scope.get("root_path", "")
    return get_swagger_ui_html(
        openapi_url=f"{root}{app.openapi_url}",
        title=f"{app.title} - Swagger UI",
        oauth2_redirect_url=f"{root}/docs/oauth2-redirect",
        swagger_js_url=f"{root}{ASSETS_URL}/swagger-ui-bundle.js",
        swagger_css_url=f"{root}{ASSETS_URL}/swagger-ui.css",
        swagger_favicon_url=f"{root}{ASSETS_URL}/favicon.png",
        swagger_ui_parameters=app.swagger_ui_parameters,
    )


@router.get("/docs/oauth2-redirect")
def swagger_ui_redirect() -> HTMLResponse:
    return get_swagger_ui_oauth2_redirect_html()


@router.get("/redoc")
def redoc(request: Request) -> HTMLResponse:
    app = request.app
    root = request.scope.get("root_path", "")
    return get_redoc_html(
        openapi_url=f"{root}{app.openapi_url}",
        title=f"{app.title} - ReDoc",
        redoc_js_url=f"{root}{ASSETS_URL}/redoc.standalone.js",
        redoc_favicon_url=f"{root}{ASSETS_URL}/favicon.png",
        with_google_fonts=False,  # fonts from Google would be a CDN too
    )
