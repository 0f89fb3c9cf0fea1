"""``OPTIONS`` and ``405`` that list every method of a path, not only the first route's.

Starlette answers a method a path does not take with 405 and an ``Allow`` header naming the
methods of the FIRST route whose path matched, so ``/api/runs/{id}`` (GET here, DELETE there)
claimed to take GET only, and OPTIONS was a 405 too.  This middleware answers both from the
methods the OpenAPI document declares for the path: ``OPTIONS`` -> 204 with ``Allow``; a
method the path does not take -> 405 with the same ``Allow`` and a reason.  Paths outside
the document go on as before.  No CORS: a cross-origin preflight gets no
``Access-Control-*`` header, so browsers keep refusing cross-site calls.
"""

from __future__ import annotations

import re

from starlette.responses import Response
from starlette.types import ASGIApp, Receive, Scope, Send

from server.errors import SafeJSONResponse


class MethodsMiddleware:
    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        allowed = path_methods(scope)
        method = scope["method"]
        if allowed and method not in allowed:
            allow = ", ".join(sorted(allowed | {"OPTIONS"}))
            response: Response
            if method == "OPTIONS":
                response = Response(status_code=204, headers={"Allow": allow})
            else:
                response = SafeJSONResponse(
                    {"detail": f"{method} is not a method of this path (it takes {allow})"},
                    status_code=405,
                    headers={"Allow": allow},
                )
            await response(scope, receive, send)
            return
        await self.app(scope, receive, send)


PathTable = list[tuple[re.Pattern[str], frozenset[str]]]


def path_methods(scope: Scope) -> set[str]:
    """The methods the app's OpenAPI document declares for the request's path (empty: none)."""
    app = scope.get("app")
    table: PathTable | None = getattr(app.state, "path_methods", None) if app else None
    if table is None:
        if app is None:
            return set()
        table = app.state.path_methods = method_table(app.openapi())
    path = scope["path"]
    methods: set[str] = set()
    for pattern, declared in table:
        if pattern.fullmatch(path):
            methods |= declared
    return methods


def method_table(document: dict) -> PathTable:
    """(path pattern, methods) of every path of an OpenAPI ``document``: the document is what
    clients are told, so Allow says the same (routes outside it, the pages, keep Starlette's)."""
    table: PathTable = []
    for template, item in document.get("paths", {}).items():
        parts = re.split(r"(\{[^}]+\})", template)
        regex = "".join("[^/]+" if part.startswith("{") else re.escape(part) for part in parts)
        methods = frozenset(m.upper() for m in item if m in HTTP_METHODS)
        table.append((re.compile(regex), methods))
    return table


HTTP_METHODS = ("get", "put", "post", "delete", "options", "head", "patch", "trace")
