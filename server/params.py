"""The bounded types every route takes its numbers through: ids, frame numbers, pages, times.

A number a client sends ends up in SQL (ids, frames, offsets) or in the database (times,
clicks).  SQLite and PostgreSQL hold signed 64-bit integers, and JSON's ``1e999`` is a
float infinity once parsed; an unbounded ``int`` or ``float`` parameter therefore lets a
request reach the driver with a value it cannot take (a 500) or store a value no reader
can render.  Routes use these types instead of bare ``int`` / ``float``, so every such
parameter is refused with a 422 and a reason before the handler runs, and the OpenAPI
document states the bounds (``tests/server/test_bounds.py`` walks the document and fails
for any integer or number parameter without them).

- path parameters: ``RunId``, ``FrameNumber``, ``LabelId``;
- query parameters: ``Offset``, ``limit_query(maximum)``, ``TimeBound`` (a range's end) and
  ``FrameTime`` (a pushed frame's time), in seconds;
- request bodies: models derive from ``RequestModel`` (no NaN or infinity anywhere in
  them), finite numbers with bounds are ``FiniteFloat`` / ``Pixel`` / ``BoundedInt``.
"""

from __future__ import annotations

from typing import Annotated

from fastapi import Path, Query
from pydantic import ConfigDict, Field
from sqlmodel import SQLModel

MAX_DB_INT = 2**63 - 1  # the largest INTEGER SQLite (and a PostgreSQL bigint) can hold
MAX_FRAME = 2**40  # far beyond any drive (35 years at 1000 frames/s), far inside MAX_DB_INT
MAX_TIME_S = 1e10  # seconds: a robot's clock may be Unix time (1.7e9 now); beyond is absurd
MAX_PIXEL = 1e6  # pixel coordinates: no camera is a million pixels wide
MAX_WORLD_M = 1e6  # metres on the floor

RunId = Annotated[int, Path(ge=1, le=MAX_DB_INT, description="a run's id")]
LabelId = Annotated[int, Path(ge=1, le=MAX_DB_INT, description="a label's id")]
FrameNumber = Annotated[int, Path(ge=0, le=MAX_FRAME, description="a frame number of the run")]
Offset = Annotated[
    int, Query(ge=0, le=MAX_DB_INT, description="rows to skip before the page starts")
]
TimeBound = Annotated[
    float | None,
    Query(
        ge=-MAX_TIME_S,
        le=MAX_TIME_S,
        allow_inf_nan=False,
        description="seconds (finite), bound of a time range",
    ),
]
FrameTime = Annotated[
    float | None,
    Query(
        ge=0,
        le=MAX_TIME_S,
        allow_inf_nan=False,
        description="a frame's time in seconds (finite, >= 0)",
    ),
]


def limit_query(maximum: int, *, minimum: int = 1):
    """``Query`` for a page size between ``minimum`` and ``maximum`` (use with Annotated)."""
    return Query(ge=minimum, le=maximum, description=f"rows in the page ({minimum}..{maximum})")


class RequestModel(SQLModel):
    """Base of every request body: numbers must be finite (``1e999`` and NaN are a 422)."""

    model_config = ConfigDict(allow_inf_nan=False)  # type: ignore[assignment]


FiniteFloat = Annotated[float, Field(allow_inf_nan=False)]
PixelCoordinate = Annotated[float, Field(allow_inf_nan=False, ge=-MAX_PIXEL, le=MAX_PIXEL)]
WorldCoordinate = Annotated[float, Field(allow_inf_nan=False, ge=-MAX_WORLD_M, le=MAX_WORLD_M)]
BoundedInt = Annotated[int, Field(ge=-MAX_FRAME, le=MAX_FRAME)]
