"""Access control and input checks: the API token, path checks, upload limits and validation.

Token: when ``Settings.api_token`` is set, every state-changing request
(POST, PUT, PATCH, DELETE, pushed frames) needs ``Authorization: Bearer <token>``;
reads stay open.  Missing token -> 401, wrong token -> 403, each with a reason.

- ``RequireToken``: a route dependency, ``@router.post(..., dependencies=[RequireToken])``
  (or a parameter ``_: TokenDep``).  Enforces on any method.
- ``require_token_for_writes``: the same check for unsafe methods only, after the origin
  check (``origin_error``: no cross-site writes); the app installs it globally, so a route
  that forgets ``RequireToken`` is still covered.
- WebSockets cannot always send headers from a browser: ``websocket_token_error``
  also accepts ``?token=``.

Paths (sources, rig, floor) are checked by ``checked_path``: they must exist, be
of the right kind and, when ``Settings.allowed_roots`` is set, lie inside one of
those folders (after resolving symlinks and ``..``).  Kept frames are looked up
by number in the database, never by a client path.
"""

from __future__ import annotations

import hmac
import ipaddress
from pathlib import Path
from typing import Annotated, Literal

from fastapi import Depends, HTTPException, Request, status
from starlette.requests import HTTPConnection
from starlette.websockets import WebSocket

from groundgazer.errors import GroundGazerError
from server.settings import Settings

SAFE_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})
JPEG_MAGIC = b"\xff\xd8\xff"
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


class InputError(GroundGazerError):
    """A request input the user has to fix (the message is the reason shown to them)."""


# --- token --------------------------------------------------------------------------------------


def _bearer(value: str | None) -> str | None:
    if not value:
        return None
    scheme, _, token = value.partition(" ")
    return token.strip() if scheme.lower() == "bearer" and token.strip() else None


def token_error(
    settings: Settings, authorization: str | None, *, query_token: str | None = None
) -> tuple[int, str] | None:
    """(status, reason) if the token check fails, None if it passes (or no token is configured)."""
    if not settings.api_token:
        return None
    given = _bearer(authorization) or query_token
    if not given:
        return (
            status.HTTP_401_UNAUTHORIZED,
            "this server needs an API token: send 'Authorization: Bearer <token>'",
        )
    if not hmac.compare_digest(given.encode(), settings.api_token.encode()):
        return status.HTTP_403_FORBIDDEN, "wrong API token"
    return None


async def require_token(connection: HTTPConnection) -> None:
    """Route dependency: raise 401/403 unless the request carries the configured token.
    (``async``: nothing here blocks, and a plain ``def`` would cost a hop to a thread.)"""
    check_token(connection)


def check_token(connection: HTTPConnection) -> None:
    """``require_token``'s check, callable from plain code."""
    settings: Settings = connection.app.state.settings
    if connection.scope["type"] != "http":
        return  # WebSocket routes check with websocket_token_error (they close with a reason)
    error = token_error(settings, connection.headers.get("authorization"))
    if error is not None:
        code, reason = error
        headers = {"WWW-Authenticate": "Bearer"} if code == status.HTTP_401_UNAUTHORIZED else None
        raise HTTPException(status_code=code, detail=reason, headers=headers)


async def require_token_for_writes(connection: HTTPConnection) -> None:
    """App-wide dependency for state-changing HTTP methods: the origin check, then the token."""
    if (
        connection.scope["type"] == "http"
        and connection.scope.get("method", "GET") not in SAFE_METHODS
    ):
        reason = origin_error(connection, connection.app.state.settings)
        if reason is not None:
            raise HTTPException(status.HTTP_403_FORBIDDEN, detail=reason)
        check_token(connection)


# --- exposure -----------------------------------------------------------------------------------


def is_loopback(host: str) -> bool:
    """True for addresses only this machine reaches (127.0.0.0/8, ::1, localhost)."""
    if host.strip().lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip().strip("[]")).is_loopback
    except ValueError:
        return False  # a host name: it may resolve to anything


def exposure_error(settings: Settings) -> str | None:
    """Why the server must not listen on ``settings.host``, or None.

    The rule, for the HTTP server and the viser view alike: beyond loopback only with
    ``GG_API_TOKEN`` set, or when the user says so explicitly (``--insecure`` /
    ``GG_INSECURE=1``).  Without a token, anyone who reaches the port can start runs on server
    paths, stop them and delete them with their labels.
    """
    if is_loopback(settings.host) or settings.api_token or settings.insecure:
        return None
    return (
        f"--host {settings.host} listens beyond this machine without an API token: "
        "set GG_API_TOKEN (or pass --insecure / GG_INSECURE=1 to serve it open)"
    )


# --- origins ------------------------------------------------------------------------------------

# Sec-Fetch-Site values a browser sends for requests a page of another origin did not make
_OWN_FETCH_SITES = frozenset({"same-origin", "none"})


def origin_error(connection: HTTPConnection, settings: Settings) -> str | None:
    """The reason a browser request from another site is refused, or None.

    Checked on every state-changing request and every WebSocket: a web page of another
    origin that the operator happens to open must not stop runs, push frames or follow the
    stream.  Allowed: no ``Origin`` and no ``Sec-Fetch-Site`` (curl, scripts, robots), the
    server's own origin (``Origin``'s host:port is the request's ``Host``), and the origins in
    ``Settings.allowed_origins`` (``GG_ALLOWED_ORIGINS``).  ``Sec-Fetch-Site: cross-site`` or
    ``same-site`` (another port of the same host is another origin) needs an allowed Origin.
    """
    headers = connection.headers
    origin = headers.get("origin")
    fetch_site = (headers.get("sec-fetch-site") or "").lower()
    if origin is None:
        if fetch_site and fetch_site not in _OWN_FETCH_SITES:
            return f"cross-site request refused (Sec-Fetch-Site: {fetch_site}, no Origin)"
        return None
    if _same_origin(origin, headers.get("host")) or origin.rstrip("/") in {
        allowed.rstrip("/") for allowed in settings.allowed_origins
    }:
        return None
    shown = origin[:100]
    return (
        f"cross-site request from {shown!r} refused: only this server's own pages may change "
        "state (list other origins in GG_ALLOWED_ORIGINS)"
    )


def _same_origin(origin: str, host: str | None) -> bool:
    """``Origin: http://h:p`` names the host the request was sent to (``Host: h:p``)."""
    if not host or origin == "null":
        return False
    scheme, sep, rest = origin.partition("://")
    if not sep or scheme.lower() not in ("http", "https") or "/" in rest:
        return False
    default_port = {"http": ":80", "https": ":443"}[scheme.lower()]
    return rest.lower().removesuffix(default_port) == host.lower().removesuffix(default_port)


RequireToken = Depends(require_token)
TokenDep = Annotated[None, Depends(require_token)]


def websocket_token_error(websocket: WebSocket, settings: Settings) -> str | None:
    """The reason a state-changing WebSocket (push) is refused, or None (header or ``?token=``)."""
    error = token_error(
        settings,
        websocket.headers.get("authorization"),
        query_token=websocket.query_params.get("token"),
    )
    return None if error is None else error[1]


# --- paths --------------------------------------------------------------------------------------

PathKind = Literal["file", "dir", "any"]


def checked_path(text: str, *, kind: PathKind, what: str, settings: Settings) -> Path:
    """A user-given server path that exists, is of the right kind, and lies inside the allowed roots.

    Raises InputError with the reason (``what`` names the field, e.g. "rig").
    """
    if not text or "\x00" in text or len(text) > 4096:
        raise InputError(f"{what}: empty or invalid path")
    try:
        path = Path(text).expanduser()
        # Where the path leads (symlinks and .. followed as far as they exist), before asking
        # whether anything is there: outside the allowed roots, the answer is the same whether
        # the path exists, is a file or a folder, so no request learns about files outside.
        resolved = path.resolve(strict=False)
    except (OSError, RuntimeError, ValueError):
        raise InputError(f"{what}: {text}: no such file or folder") from None
    if settings.allowed_roots:
        roots = [Path(root).expanduser().resolve() for root in settings.allowed_roots]
        if not any(resolved.is_relative_to(root) for root in roots):
            allowed = ", ".join(str(root) for root in roots)
            raise InputError(f"{what}: {text}: outside the allowed folders ({allowed})")
    try:
        exists = resolved.exists()
    except OSError:
        exists = False
    if not exists:
        raise InputError(f"{what}: {text}: no such file or folder")
    if kind == "file" and not resolved.is_file():
        raise InputError(f"{what}: {text}: not a file")
    if kind == "dir" and not resolved.is_dir():
        raise InputError(f"{what}: {text}: not a folder")
    return resolved


# --- uploads ------------------------------------------------------------------------------------


def image_kind(data: bytes) -> str | None:
    """'jpeg' or 'png' from the magic bytes, else None."""
    if data.startswith(JPEG_MAGIC):
        return "jpeg"
    if data.startswith(PNG_MAGIC):
        return "png"
    return None


def check_image_bytes(data: bytes) -> str:
    """Raise HTTP 400 unless ``data`` starts like a JPEG or PNG image; returns the kind.

    (Decoding happens in the localizer's thread; a frame that passes this check but
    does not decode is stored as 'unreadable'.)"""
    kind = image_kind(data)
    if kind is None:
        raise HTTPException(status.HTTP_400_BAD_REQUEST, detail="not a JPEG/PNG image")
    return kind


def too_large(limit: int) -> HTTPException:
    return HTTPException(
        status.HTTP_413_CONTENT_TOO_LARGE,
        detail=f"upload larger than the limit of {limit} bytes (GG_MAX_UPLOAD_BYTES)",
    )


async def read_limited_body(request: Request, *, limit: int) -> bytes:
    """The request body, refusing (413) anything over ``limit`` bytes without reading it all."""
    declared = request.headers.get("content-length")
    if declared is not None and declared.isdigit() and int(declared) > limit:
        raise too_large(limit)
    chunks: list[bytes] = []
    size = 0
    async for chunk in request.stream():
        size += len(chunk)
        if size > limit:
            raise too_large(limit)
        chunks.append(chunk)
    return b"".join(chunks)
