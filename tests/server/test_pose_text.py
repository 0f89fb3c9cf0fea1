"""The fast pose text renderers (``server.pose_text``) write exactly what the pose codec writes
through the ``json`` and ``csv`` modules, for any stored row."""

from __future__ import annotations

import csv
import io
import json
import math
import random

import pytest

from groundgazer.poses import (
    CSV_COLUMNS,
    POSE_FIELD_NAMES,
    FieldKind,
    Pose,
    PoseField,
    PoseReason,
    PoseStatus,
    tum_lines,
)
from server import pose_text
from server.pose_text import csv_lines, poses_json, tum_text

AWKWARD_FLOATS = (
    0.0,
    -0.0,
    1e-7,
    -1e-7,
    5e-324,  # the smallest subnormal
    2.2250738585072014e-308,
    1e-300,
    1e16,
    -1e300,
    1.7976931348623157e308,
    0.1 + 0.2,
    123456.789,
    -179.99999,
    180.0,
    0.00000005,  # rounds at the 7th decimal
    0.000005,
    2.5e-6,
)


def random_row(rng: random.Random, frame: int, *, finite: bool = True) -> tuple:
    """One stored row (``POSE_FIELD_NAMES`` order) with values a pose table can hold."""

    def number() -> float | None:
        roll = rng.random()
        if roll < 0.15:
            return None
        if roll < 0.45:
            return rng.choice(AWKWARD_FLOATS)
        if not finite and roll < 0.5:
            return rng.choice((math.inf, -math.inf, math.nan))
        return rng.uniform(-1e3, 1e3) * 10 ** rng.randint(-9, 9)

    t = rng.choice(AWKWARD_FLOATS) if rng.random() < 0.3 else rng.uniform(-10, 1e5)
    square = rng.choice([None, (rng.randint(-50, 50), rng.randint(-50, 50))])
    return (
        frame,
        t,
        number(),
        number(),
        number(),
        str(rng.choice(list(PoseStatus))),
        rng.random() < 0.5,
        *(square or (None, None)),
        number(),
        number(),
        number(),
        str(rng.choice(list(PoseReason))),
    )


def random_rows(seed: int, count: int, *, finite: bool = True) -> list[tuple]:
    rng = random.Random(seed)
    return [random_row(rng, frame, finite=finite) for frame in range(count)]


def codec_csv(rows) -> str:
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=list(CSV_COLUMNS), lineterminator="\n")
    for row in rows:
        writer.writerow(Pose.from_values(row).to_row())
    return buffer.getvalue()


def codec_json(poses: list[dict], count: int) -> str:
    return json.dumps({"data": poses, "count": count}, allow_nan=False, separators=(",", ":"))


@pytest.mark.parametrize("seed", range(8))
def test_json_pages_are_the_codec_json_of_the_poses(seed):
    rows = random_rows(seed, 2000)
    text = poses_json(rows, 123_456)
    assert text == codec_json([Pose.from_values(row).to_json() for row in rows], 123_456)
    assert json.loads(text)["count"] == 123_456


@pytest.mark.parametrize("seed", range(8))
def test_csv_lines_are_the_codec_csv_of_the_poses(seed):
    rows = random_rows(seed, 2000, finite=False)
    assert any(v is not None and not math.isfinite(v) for row in rows for v in row[2:5])
    assert csv_lines(rows) == codec_csv(rows)
    finite = random_rows(seed, 2000)
    assert csv_lines(finite) == codec_csv(finite)


@pytest.mark.parametrize("seed", range(8))
def test_tum_text_is_the_codec_tum_of_the_poses(seed):
    rows = random_rows(seed, 2000)
    assert tum_text(rows) == "".join(tum_lines(Pose.from_values(row) for row in rows))


def test_stored_values_that_are_no_pose_field_value():
    """Rows only an outside writer makes: the JSON gives the stored values as they are, the CSV
    the codec's reading of them (one square column without the other is no square)."""
    rows = [(8, 2.5, None, None, None, "unreadable", False, 3, None, None, 0.5, None, "")]
    assert poses_json(rows, 1) == codec_json([dict(zip(POSE_FIELD_NAMES, rows[0], strict=True))], 1)
    assert csv_lines(rows) == codec_csv(rows) == "8,2.500000,,,,unreadable,0,,,,0.5000,,\n"
    assert poses_json([], 0) == '{"data":[],"count":0}' and csv_lines([]) == tum_text([]) == ""


def test_non_finite_numbers_are_null_in_the_json_and_emptied_by_the_csv():
    """(Issue 10: a stored inf made the page a 500; now it reads as a missing value.)"""
    infinite = [(1, 0.5, math.inf, 1.0, 2.0, "tracked", True, None, None, math.nan, 0.1, 0.01, "")]
    page = json.loads(poses_json(infinite, 1))
    assert page["data"][0]["x_m"] is None and page["data"][0]["sigma_x_mm"] is None
    assert page["data"][0]["y_m"] == 1.0 and page["count"] == 1
    assert csv_lines(infinite) == "1,0.500000,,1.0000000,2.00000,tracked,1,,,,0.1000,0.01000,\n"


def test_a_field_added_to_the_codec_is_rendered_without_an_edit_here(monkeypatch):
    """The row loops come from the field list: a new nullable float at the end (as the sigma
    columns were) appears in the JSON and the CSV."""
    extra = PoseField("extra_m", FieldKind.FLOAT, nullable=True, csv_format=".3f")
    fields = (*pose_text.POSE_FIELDS, extra)
    monkeypatch.setattr(pose_text, "POSE_FIELDS", fields)
    monkeypatch.setattr(pose_text, "POSE_FIELD_NAMES", tuple(f.name for f in fields))
    json_rows = pose_text._compile(pose_text._json_rows_source(), "json_rows")
    csv_rows = pose_text._compile(pose_text._csv_rows_source(), "csv_rows")
    rows = [
        (1, 0.5, 1.0, 2.0, 3.0, "tracked", True, 6, 12, 0.01, 0.02, 0.003, "", 0.25),
        (2, 0.6, None, None, None, "lost", False, None, None, None, None, None, "no_laser", None),
    ]
    names = [f.name for f in fields]
    assert "[" + ",".join(json_rows(rows)) + "]" == json.dumps(
        [dict(zip(names, row, strict=True)) for row in rows], separators=(",", ":")
    )
    assert csv_rows(rows) == [
        "1,0.500000,1.0000000,2.0000000,3.00000,tracked,1,6,12,0.0100,0.0200,0.00300,,0.250\n",
        "2,0.600000,,,,lost,0,,,,,,no_laser,\n",
    ]


def test_a_field_kind_without_a_rendering_fails_loudly(monkeypatch):
    odd = PoseField("note", "text")  # type: ignore[arg-type]
    monkeypatch.setattr(pose_text, "POSE_FIELDS", (*pose_text.POSE_FIELDS, odd))
    with pytest.raises(ValueError, match="note: no JSON rendering"):
        pose_text._json_rows_source()
    with pytest.raises(ValueError, match="note: no CSV rendering"):
        pose_text._csv_rows_source()


def test_the_pose_table_has_the_codec_fields_in_order():
    from server.crud import POSE_COLUMNS
    from server.models import PoseBase

    assert tuple(PoseBase.model_fields) == POSE_FIELD_NAMES
    assert ("run_id", *POSE_FIELD_NAMES) == POSE_COLUMNS
