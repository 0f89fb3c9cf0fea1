"""What a refused request gets: one error shape, JSON that never fails to render, and the
OpenAPI document's statement of both.

Every error body is ``{"detail": "<one-line reason>"}`` (``ErrorPublic``); a 422 adds
``field`` (the input at fault) and, for parameter and body validation, ``errors`` (pydantic's
list, without the offending input echoed back).  ``install(app)`` registers the handlers.

``SafeJSONResponse`` is the app's JSON response class: a non-finite float (a value stored
before the server refused them, or one a computation made) is written as ``null`` instead of
failing the response with a 500.

``error_responses(*codes)`` is the ``responses=`` of a route that returns those statuses;
``document_errors(app)`` adds what every route of a kind can answer (404 for a route with an id,
401/403 for a state-changing one, 422 for one with parameters) and replaces FastAPI's
``HTTPValidationError`` schema with ours, so the document says what the server does.
"""

from __future__ import annotations

import json
import logging
import math
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError, WebSocketRequestValidationError
from fastapi.openapi.utils import get_openapi
from fastapi.responses import JSONResponse
from pydantic import BaseModel
from starlette.websockets import WebSocket

log = logging.getLogger(__name__)

WS_REASON_MAX_BYTES = 123  # RFC 6455: a close frame's reason fits in 123 bytes


class ErrorPublic(BaseModel):
    """Every error body: the reason, and for a 422 the field at fault."""

    detail: str
    field: str | None = None
    errors: list[dict[str, Any]] | None = None


ERROR_DESCRIPTIONS = {
    400: "the input cannot be used (the reason says why)",
    405: "not a method of this path (Allow lists them)",
    401: "this server needs an API token",
    403: "wrong API token, a cross-site request, or another annotator's label",
    404: "no such run, frame or label",
    409: "conflicts with the current state (a stale version, a run without its files)",
    413: "an upload or an image over the limits",
    422: "a malformed parameter or body",
    429: "too many runs at once (GG_MAX_ACTIVE_RUNS)",
}


def error_responses(*codes: int) -> dict[int | str, dict[str, Any]]:
    """``responses=`` for a route that can answer ``codes`` with an ``ErrorPublic`` body."""
    return {code: {"model": ErrorPublic, "description": ERROR_DESCRIPTIONS[code]} for code in codes}


def file_responses(media_type: str, *codes: int) -> dict[int | str, dict[str, Any]]:
    """``responses=`` of a route whose 200 is a file of ``media_type`` (CSV, TUM, PNG, JPEG),
    not JSON, plus the errors ``codes``; use with ``response_class=Response``."""
    binary = media_type.startswith("image/")
    schema = {"type": "string", "format": "binary"} if binary else {"type": "string"}
    return {
        200: {"description": media_type, "content": {media_type: {"schema": schema}}},
        **error_responses(*codes),
    }


def _finite_or_none(value: Any) -> Any:
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {key: _finite_or_none(item) for key, item in value.items()}
    if isinstance(value, list | tuple):
        return [_finite_or_none(item) for item in value]
    return value


def finite_json(content: Any) -> str:
    """JSON text of ``content`` with every non-finite float written as null."""
    try:
        return json.dumps(content, ensure_ascii=False, allow_nan=False, separators=(",", ":"))
    except ValueError:  # a non-finite float somewhere: rare, so only then walk the content
        return json.dumps(
            _finite_or_none(content), ensure_ascii=False, allow_nan=False, separators=(",", ":")
        )


class SafeJSONResponse(JSONResponse):
    """JSONResponse that writes NaN and infinities as null rather than failing (a 500)."""

    def render(self, content: Any) -> bytes:
        return finite_json(content).encode("utf-8")


def _one_line(error: dict[str, Any]) -> tuple[str, str | None]:
    location = [str(part) for part in error.get("loc", ())]  # ("query", "t"), ("body", "zoom")
    field = next((part for part in reversed(location) if not part.isdigit()), None)
    if field in ("body", "query", "path", "header"):
        field = None
    where = ".".join(location)
    return (f"{where}: {error.get('msg', 'invalid')}" if where else error.get("msg", "")), field


def _clean(errors: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """pydantic's errors without ``input`` and ``ctx`` (they echo the request, may not be JSON)."""
    return [
        {"loc": [str(p) for p in e.get("loc", ())], "msg": str(e.get("msg")), "type": e.get("type")}
        for e in errors
    ]


async def _validation_error(_request: Request, exc: RequestValidationError) -> JSONResponse:
    errors = list(exc.errors())
    detail, field = _one_line(errors[0]) if errors else ("invalid request", None)
    if len(errors) > 1:
        detail += f" (and {len(errors) - 1} more)"
    return SafeJSONResponse(
        status_code=422, content={"detail": detail, "field": field, "errors": _clean(errors)}
    )


def ws_reason(text: str) -> str:
    """``text`` cut to what a WebSocket close frame can carry (123 bytes of UTF-8)."""
    data = text.encode("utf-8")[:WS_REASON_MAX_BYTES]
    return data.decode("utf-8", errors="ignore")


async def refuse_websocket(websocket: WebSocket, reason: str, code: int = 1008) -> None:
    """Accept, then close with ``code`` and ``reason``: a real client (browser, ``websockets``)
    sees the close code and the reason.  Closing before accepting turns into a bare HTTP 403."""
    await websocket.accept()
    await websocket.close(code=code, reason=ws_reason(reason))


async def _websocket_validation_error(
    websocket: WebSocket, exc: WebSocketRequestValidationError
) -> None:
    errors = list(exc.errors())
    detail = _one_line(errors[0])[0] if errors else "invalid request"
    await refuse_websocket(websocket, detail)


def install(app: FastAPI) -> None:
    """Register the error handlers and the OpenAPI document's error declarations."""
    app.add_exception_handler(RequestValidationError, _validation_error)  # type: ignore[arg-type]
    app.add_exception_handler(
        WebSocketRequestValidationError,
        _websocket_validation_error,  # type: ignore[arg-type]
    )

    def openapi() -> dict[str, Any]:
        if app.openapi_schema is None:
            document = get_openapi(
                title=app.title,
                version=app.version,
                description=app.description,
                routes=app.routes,
            )
            app.openapi_schema = document_errors(document)
        return app.openapi_schema

    app.openapi = openapi  # type: ignore[method-assign]


UNSAFE_METHODS = ("post", "put", "patch", "delete")


def document_errors(document: dict[str, Any]) -> dict[str, Any]:
    """Declare in ``document`` the errors every route of a kind can answer, in our shape."""
    schemas = document.setdefault("components", {}).setdefault("schemas", {})
    schemas["ErrorPublic"] = ErrorPublic.model_json_schema(
        ref_template="#/components/schemas/{model}"
    )
    schemas.pop("HTTPValidationError", None)
    schemas.pop("ValidationError", None)
    error_ref = {"$ref": "#/components/schemas/ErrorPublic"}
    for path, item in document.get("paths", {}).items():
        for method, operation in item.items():
            responses = operation.setdefault("responses", {})
            codes: set[int] = set()
            if operation.get("parameters") or operation.get("requestBody"):
                codes.add(422)
            if operation.get("requestBody"):
                codes.add(400)  # a body that cannot be parsed at all
            if "{" in path:
                codes.add(404)
            if method in UNSAFE_METHODS:
                codes.update((401, 403))
            for code in codes:
                responses.setdefault(str(code), {"description": ERROR_DESCRIPTIONS[code]})
            for code, response in responses.items():
                if code.isdigit() and int(code) >= 400:
                    response.setdefault("description", ERROR_DESCRIPTIONS.get(int(code), "error"))
                    response["content"] = {"application/json": {"schema": error_ref}}
    return document
