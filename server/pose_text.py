"""The pose history as text, fast: JSON pages and CSV / TUM exports of stored column tuples.

Rows are column tuples in ``groundgazer.poses.POSE_FIELDS`` order, as ``crud.query_pose_rows``
and ``crud.iter_pose_rows`` read them, turned into text directly (no ``Pose``, dict or pydantic
model per row: windows hold up to a million poses).  What they write is byte for byte what the
pose codec writes through the standard modules (``tests/server/test_pose_text.py``):

- ``poses_json(rows, count)``: ``json.dumps({"data": [dict(zip(POSE_FIELD_NAMES, row)), ...],
  "count": count}, separators=(",", ":"))``, the stored values as they are;
- ``csv_lines(rows)``: the ``csv`` module's lines ("\\n" line ends) of
  ``Pose.from_values(row).to_row()``;
- ``tum_text(rows)``: ``groundgazer.poses.tum_lines`` of those poses.

The JSON and CSV row loops are generated from ``POSE_FIELDS`` when this module is imported:
one f-string per row, the fastest form in pure Python (about 1.5x ``json.dumps`` of the dicts),
so a field added to the codec is rendered here with no edit, and a field kind this module cannot
render fails the import.  ``JSON_ROWS_SOURCE`` / ``CSV_ROWS_SOURCE`` hold the generated code.
"""

from __future__ import annotations

import csv
import io
import json
import keyword
import math
from collections.abc import Callable, Sequence
from typing import Any

from groundgazer.poses import (
    CSV_COLUMNS,
    POSE_FIELD_NAMES,
    POSE_FIELDS,
    TUM_HEADER,
    FieldKind,
    Pose,
    PoseField,
    PoseReason,
    PoseStatus,
    csv_cells,
    tum_line,
)

__all__ = ["CSV_HEADER", "TUM_HEADER", "csv_lines", "poses_json", "tum_text"]

CSV_HEADER = ",".join(CSV_COLUMNS) + "\n"

# --- generating the row loops from the field list -------------------------------------------------


def _json_value(field: PoseField) -> str:
    """The f-string replacement field of ``field``'s JSON value (as ``json.dumps`` writes it)."""
    v = field.name
    if field.kind is FieldKind.INT:
        return f'{{"null" if {v} is None else {v}}}' if field.nullable else f"{{{v}}}"
    if field.kind is FieldKind.FLOAT:  # json writes floats as repr
        return f'{{"null" if {v} is None else repr({v})}}' if field.nullable else f"{{{v}!r}}"
    if field.kind is FieldKind.STATUS:
        return f"{{_status_json.get({v}) or _json_dumps({v})}}"
    if field.kind is FieldKind.REASON:
        return f"{{_reason_json.get({v}) or _json_dumps({v})}}"
    if field.kind is FieldKind.BOOL:
        return f'{{"true" if {v} else "false"}}'
    raise ValueError(f"pose field {field.name}: no JSON rendering for kind {field.kind!r}")


def _csv_value(field: PoseField) -> str:
    """The f-string replacement field of ``field``'s CSV cell (as ``groundgazer.poses.csv_cells``
    writes it for ``Pose.from_values(row)``)."""
    v = field.name
    missing = f"_no_{field.part_of}" if field.part_of else f"{v} is None"
    if field.kind is FieldKind.INT:
        return f'{{"" if {missing} else {v}}}' if field.nullable else f"{{{v}}}"
    if field.kind is FieldKind.FLOAT:  # a non-finite value leaves "inf" / "nan": see csv_lines
        spec = field.csv_format
        return (
            f'{{"" if {missing} else format({v}, "{spec}")}}'
            if field.nullable
            else f"{{{v}:{spec}}}"
        )
    if field.kind in (FieldKind.STATUS, FieldKind.REASON):  # words: no quoting
        return f"{{{v}}}"
    if field.kind is FieldKind.BOOL:
        return f'{{"1" if {v} else "0"}}'
    raise ValueError(f"pose field {field.name}: no CSV rendering for kind {field.kind!r}")


def _literal(text: str) -> str:
    """``text`` as the literal part of a single-quoted f-string."""
    return (
        text.replace("\\", "\\\\")
        .replace("'", "\\'")
        .replace("\n", "\\n")
        .replace("{", "{{")
        .replace("}", "}}")
    )


# What the generated loops may call besides builtins (bound as default arguments: local lookups).
_HELPERS = {
    "_status_json": {str(s): json.dumps(str(s)) for s in PoseStatus},
    "_reason_json": {str(r): json.dumps(str(r)) for r in PoseReason},
    "_json_dumps": json.dumps,
}
# The renderers' fallback looks for "inf" / "nan" in the text (a non-finite float): no word
# they write may contain either.
for _word in (*PoseStatus, *PoseReason):
    if "inf" in _word or "nan" in _word:
        raise RuntimeError(
            f"server.pose_text: status or reason {_word!r} reads as a non-finite float"
        )


def _row_loop(name: str, row_fstring: str, *, prologue: Sequence[str] = ()) -> str:
    """Source of ``def name(rows) -> list[str]``: ``row_fstring`` per row, the row unpacked into
    variables named like the fields."""
    for field in POSE_FIELDS:
        if not field.name.isidentifier() or keyword.iskeyword(field.name) or field.name in _HELPERS:
            raise ValueError(f"pose field {field.name!r}: not usable as a variable name")
    body = [*prologue, f"append(f'{row_fstring}')"]
    helpers = "".join(f", {helper}={helper}" for helper in _HELPERS)
    return "\n".join(
        [
            f"def {name}(rows{helpers}):",
            "    texts = []",
            "    append = texts.append",
            f"    for {', '.join(POSE_FIELD_NAMES)} in rows:",
            *(f"        {line}" for line in body),
            "    return texts",
            "",
        ]
    )


def _json_rows_source() -> str:
    members = [_literal(json.dumps(field.name) + ":") + _json_value(field) for field in POSE_FIELDS]
    return _row_loop("json_rows", "{{" + _literal(",").join(members) + "}}")


def _csv_rows_source() -> str:
    groups = dict.fromkeys(f.part_of for f in POSE_FIELDS if f.part_of)
    prologue = [
        f"_no_{group} = "
        + " or ".join(f"{f.name} is None" for f in POSE_FIELDS if f.part_of == group)
        for group in groups
    ]
    cells = _literal(",").join(_csv_value(field) for field in POSE_FIELDS)
    return _row_loop("csv_rows", cells + _literal("\n"), prologue=prologue)


def _compile(source: str, name: str) -> Callable[[Sequence[Sequence]], list[str]]:
    namespace: dict[str, Any] = dict(_HELPERS)
    exec(compile(source, f"<server.pose_text {name}>", "exec"), namespace)  # noqa: S102
    return namespace[name]


JSON_ROWS_SOURCE = _json_rows_source()
CSV_ROWS_SOURCE = _csv_rows_source()
_json_rows = _compile(JSON_ROWS_SOURCE, "json_rows")
_csv_rows = _compile(CSV_ROWS_SOURCE, "csv_rows")

# tum_text unpacks the first five fields by position (DESIGN: fields that landed stay in place).
if POSE_FIELD_NAMES[:5] != ("frame", "t", "x_m", "y_m", "theta_deg"):
    raise RuntimeError(f"server.pose_text: unexpected first pose fields {POSE_FIELD_NAMES[:5]}")


# --- the renderers --------------------------------------------------------------------------------


def poses_json(rows: Sequence[Sequence], count: int) -> str:
    """The ``PosesPublic`` JSON text ``{"data": [pose...], "count": count}`` of ``rows``.

    A non-finite number (SQLite keeps inf; NaN is stored as NULL; the recorder stores neither
    since issue 10, but older rows may hold one) would come out as bare inf / nan, which is not
    JSON: such a page is written through ``json.dumps`` with those values as null.
    """
    text = f'{{"data":[{",".join(_json_rows(rows))}],"count":{count}}}'
    if "inf" in text or "nan" in text:  # a non-finite float (or an odd status): json.dumps decides
        data = [
            {
                name: None if isinstance(value, float) and not math.isfinite(value) else value
                for name, value in zip(POSE_FIELD_NAMES, row, strict=True)
            }
            for row in rows
        ]
        text = json.dumps({"data": data, "count": count}, allow_nan=False, separators=(",", ":"))
    return text


def csv_lines(rows: Sequence[Sequence]) -> str:
    """The pose CSV lines ("\\n" line ends) of ``rows``: empty cells for NULL values and for
    non-finite numbers, one square column without the other is no square (``Pose.from_values``)."""
    text = "".join(_csv_rows(rows))
    if "inf" in text or "nan" in text:  # rare: a non-finite number, whose cell the codec empties
        text = _codec_csv_lines(rows)
    return text


def _codec_csv_lines(rows: Sequence[Sequence]) -> str:
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    for row in rows:
        writer.writerow(csv_cells(Pose.from_values(row).to_values()))
    return buffer.getvalue()


def tum_text(rows: Sequence[Sequence]) -> str:
    """TUM lines (``groundgazer.poses.tum_line``) of ``rows``; rows without x, y and theta have
    no line."""
    line = tum_line
    return "".join(
        [
            line(t, x_m, y_m, theta_deg)
            for _frame, t, x_m, y_m, theta_deg, *_ in rows
            if x_m is not None and y_m is not None and theta_deg is not None
        ]
    )
