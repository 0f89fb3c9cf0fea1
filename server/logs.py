"""Secrets out of the logs: query values named like a secret are redacted from log records.

Robots send the push token as ``/ws/push/1?token=...`` (browsers cannot set headers on a
WebSocket), and uvicorn's access log writes the full path.  ``RedactSecrets`` rewrites any
``token=``, ``api_token=``, ``access_token=``, ``key=`` or ``password=`` query value in a
record's message and arguments to ``[redacted]``; ``install_redaction()`` puts it on
uvicorn's loggers and on the root logger's handlers (the lifespan calls it, after uvicorn
configured logging, so every way of running the app is covered).

``QuietFramePushes`` keeps one more kind of line out of the access log: a frame push taken
(``POST /api/push/.../frames`` answered 202).  A robot at 30 frames/s would write 30 lines a
second, and writing them was 5-15 % of the server process's CPU under push load; the run's
counters and events say what arrived, and a refused push (4xx) is still logged.
"""

from __future__ import annotations

import logging
import re

SECRET_QUERY = re.compile(
    r"(?i)(?P<name>(?:^|[?&;\s\"'])(?:api_token|access_token|token|key|password)=)[^&\s\"']*"
)
REDACTED = "[redacted]"
LOGGERS = ("uvicorn.access", "uvicorn.error", "uvicorn", "server", "groundgazer")


def redact(text: str) -> str:
    """``text`` with every secret query value replaced by ``[redacted]``."""
    return SECRET_QUERY.sub(lambda m: m.group("name") + REDACTED, text)


class RedactSecrets(logging.Filter):
    def filter(self, record: logging.LogRecord) -> bool:
        if isinstance(record.msg, str) and "=" in record.msg:
            record.msg = redact(record.msg)
        if isinstance(record.args, tuple):
            record.args = tuple(redact(a) if isinstance(a, str) else a for a in record.args)
        elif isinstance(record.args, dict):
            record.args = {
                k: redact(v) if isinstance(v, str) else v for k, v in record.args.items()
            }
        return True


class QuietFramePushes(logging.Filter):
    """Drops uvicorn access records of frame pushes taken (args: client, method, path,
    HTTP version, status)."""

    def filter(self, record: logging.LogRecord) -> bool:
        args = record.args
        if isinstance(args, tuple) and len(args) == 5:
            _, method, path, _, status = args
            if (
                method == "POST"
                and status == 202
                and isinstance(path, str)
                and path.startswith("/api/push/")
            ):
                return False
        return True


_FILTER = RedactSecrets()
_QUIET = QuietFramePushes()


def install_redaction() -> None:
    """Add the filter to uvicorn's and our loggers and to every handler they write through,
    and ``QuietFramePushes`` to uvicorn's access logger (idempotent)."""
    access = logging.getLogger("uvicorn.access")
    if _QUIET not in access.filters:
        access.addFilter(_QUIET)
    for name in LOGGERS:
        logger = logging.getLogger(name)
        if _FILTER not in logger.filters:
            logger.addFilter(_FILTER)
        for handler in logger.handlers:
            if _FILTER not in handler.filters:
                handler.addFilter(_FILTER)
