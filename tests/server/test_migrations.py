"""Schema migrations: an empty database gets exactly the models' schema on SQLite and PostgreSQL,
and a data dir made before migrations existed is stamped and upgraded without losing a row."""

from __future__ import annotations

import itertools
import json
import sqlite3
from collections.abc import Iterator
from pathlib import Path

import pytest
import sqlalchemy as sa
from alembic import command
from alembic.autogenerate import compare_metadata
from alembic.runtime.migration import MigrationContext
from alembic.script import ScriptDirectory
from fastapi.testclient import TestClient
from sqlmodel import Session, SQLModel

from groundgazer.poses import Pose, PoseReason, PoseStatus
from server import crud
from server.app import create_app
from server.db import (
    BASELINE_REVISION,
    POSE_SIGMAS_REVISION,
    alembic_config,
    create_db_engine,
    current_revision,
    init_db,
    unversioned_revision,
)
from server.settings import Settings
from tests.postgres import ThrowawayPostgres

GOLDEN = Path(__file__).parent / "golden"
SCHEMA_913A73E = GOLDEN / "schema-913a73e.sqlite.sql"
_names = itertools.count()


def head_revision() -> str:
    head = ScriptDirectory.from_config(alembic_config()).get_current_head()
    assert head is not None
    return head


@pytest.fixture
def empty_database_url(database: str, tmp_path: Path, request) -> Iterator[str]:
    """A new empty database of the test's kind (a PostgreSQL one of its own, dropped after)."""
    if database == "sqlite":
        yield f"sqlite:///{tmp_path / 'empty.db'}"
        return
    server: ThrowawayPostgres = request.getfixturevalue("postgres")
    name = f"migrations_{next(_names)}"
    yield server.create_database(name)
    server.drop_database(name)


def schema_differences(engine: sa.Engine) -> list:
    """What autogenerate would change to make the database match the models (tables, columns,
    types, nullability, indexes; as ``alembic check`` sees it): nothing when the migrations and
    the models agree.  (Alembic compares an empty-string server default unreliably on SQLite:
    the legacy test checks ``reason``'s default through the rows it gives.)"""
    with engine.connect() as connection:
        context = MigrationContext.configure(connection, opts={"compare_type": True})
        return compare_metadata(context, SQLModel.metadata)


def test_an_empty_database_gets_the_models_schema_and_downgrades_back(empty_database_url):
    engine = create_db_engine(empty_database_url)
    try:
        assert init_db(engine) == head_revision()
        assert schema_differences(engine) == []
        assert init_db(engine) == head_revision()  # a second start changes nothing
        with engine.begin() as connection:
            command.downgrade(alembic_config(connection), "base")
        assert set(sa.inspect(engine).get_table_names()) <= {"alembic_version"}
        init_db(engine)
        assert schema_differences(engine) == []
    finally:
        engine.dispose()


# --- a data dir of commit 913a73e (create_all, no alembic_version) -------------------------------

LEGACY_POSES = 2500  # frames of run 1; every 7th has no pose


def build_913a73e_data_dir(data_dir: Path) -> Path:
    """A data dir as the 913a73e server left it: its schema (golden DDL) and rows of every table,
    written in its column layout (no sigma or reason columns)."""
    data_dir.mkdir(parents=True)
    db_path = data_dir / "groundgazer.db"
    connection = sqlite3.connect(db_path)
    connection.executescript(SCHEMA_913A73E.read_text())
    connection.executemany(
        "INSERT INTO run (frames, poses, dropped, unreadable, kept_frames, name, source, "
        "description, status, started_at, stopped_at, source_fps, anchored_at_frame, error) "
        "VALUES (?, ?, 0, 0, ?, ?, ?, '', ?, ?, ?, ?, ?, ?)",
        [
            (LEGACY_POSES, LEGACY_POSES - LEGACY_POSES // 7, 2, "drive", "/videos/a.mp4",
             "finished", "2026-12-01 10:00:00.000000", "2026-12-01 10:05:00.000000", 30.0, 3, None),
            (0, 0, 0, "cam", "camera:0", "running", "2026-12-02 09:00:00.000000", None, None,
             None, None),
        ],
    )  # fmt: skip
    connection.executemany(
        "INSERT INTO pose (t, x_m, y_m, theta_deg, status, anchored, square_i, square_j, run_id, frame) "
        "VALUES (?, ?, ?, ?, ?, ?, ?, ?, 1, ?)",
        [
            (k / 30, None, None, None, "lost", 1, None, None, k)
            if k % 7 == 3
            else (k / 30, 1.0 + 1e-4 * k, 2.0 - 2e-4 * k, (k * 0.7) % 360 - 180, "tracked",
                  int(k > 3), 6, 12, k)
            for k in range(LEGACY_POSES)
        ],
    )  # fmt: skip
    connection.executemany(
        "INSERT INTO frame_record (t, width, height, reason, run_id, frame, path) "
        "VALUES (?, 1920, 1200, ?, 1, ?, ?)",
        [(k / 30, reason, k, f"runs/1/frames/{k:06d}.jpg") for k, reason in ((0, "first"), (10, "every_n"))],
    )  # fmt: skip
    connection.executemany(
        "INSERT INTO run_event (kind, message, frame, run_id, at) VALUES (?, ?, ?, 1, ?)",
        [("started", "video", None, "2026-12-01 10:00:00.000000"),
         ("finished", "", None, "2026-12-01 10:05:00.000000")],
    )  # fmt: skip
    label_columns = (
        "run_id, frame, t, annotator, version, status, created_at, ended_at, supersedes_id, "
        "superseded_by_id, view, zoom, crosshair_u, crosshair_v, p1_u, p1_v, p2_u, p2_v, p3_u, "
        "p3_v, x_m, y_m, theta_deg, square_i, square_j, corners_world_json, identity, residual_mm"
    )
    clicks = (960.0, 600.0, 900.0, 540.0, 1020.0, 540.0, 900.0, 660.0)
    corners = json.dumps([[1.0, 2.0], [1.16667, 2.0], [1.0, 2.16667]])
    connection.executemany(
        f"INSERT INTO label ({label_columns}) VALUES ({', '.join('?' * 28)})",
        [
            (1, 10, 1 / 3, "ana", 1, "superseded", "2026-12-03 08:00:00.000000",
             "2026-12-03 08:01:00.000000", None, 2, "raw", 2.0, *clicks, 1.001, 2.002, 45.0,
             6, 12, corners, "estimate", 0.1),
            (1, 10, 1 / 3, "ana", 2, "active", "2026-12-03 08:01:00.000000", None, 1, None,
             "topdown", None, *clicks, 1.0011, 2.0021, 45.1, 6, 12, corners, "square", 0.2),
            (1, 0, 0.0, "ben", 1, "active", "2026-12-03 08:02:00.000000", None, None, None,
             "raw", None, *clicks, 1.0, 2.0, -10.0, 6, 12, corners, "corners", 0.3),
        ],
    )  # fmt: skip
    connection.commit()
    connection.close()
    return db_path


def table_counts(db_path: Path) -> dict[str, int]:
    connection = sqlite3.connect(db_path)
    try:
        return {
            table: connection.execute(f"SELECT count(*) FROM {table}").fetchone()[0]
            for table in ("run", "pose", "frame_record", "run_event", "label")
        }
    finally:
        connection.close()


def test_a_913a73e_data_dir_is_stamped_as_the_baseline_and_upgraded_losing_no_row(tmp_path):
    data_dir = tmp_path / "data"
    db_path = build_913a73e_data_dir(data_dir)
    before = table_counts(db_path)
    with TestClient(create_app(Settings(data_dir=data_dir, viser_enabled=False))) as client:
        runs = {run["id"]: run for run in client.get("/api/runs").json()["data"]}
        assert runs[1]["status"] == "finished" and runs[1]["started_at"].startswith("2026-12-01")
        assert runs[2]["status"] == "interrupted"  # restart recovery on the upgraded database
        poses = client.get("/api/runs/1/poses", params={"limit": 100_000}).json()
        assert poses["count"] == LEGACY_POSES
        assert [p["frame"] for p in poses["data"]] == list(range(LEGACY_POSES))
        lost = poses["data"][3]
        assert lost["status"] == "lost" and lost["x_m"] is None and lost["reason"] == ""
        tracked = poses["data"][100]
        assert tracked["x_m"] == 1.0 + 1e-4 * 100 and tracked["anchored"] is True
        assert tracked["sigma_x_mm"] is None and tracked["reason"] == ""
        csv_lines = client.get("/api/runs/1/poses.csv").text.splitlines()
        assert len(csv_lines) == LEGACY_POSES + 1
        history = client.get("/api/runs/1/labels", params={"history": True}).json()["data"]
        assert [(h["frame"], h["annotator"], h["version"], h["status"]) for h in history] == [
            (0, "ben", 1, "active"),
            (10, "ana", 1, "superseded"),
            (10, "ana", 2, "active"),
        ]
        assert history[1]["superseded_by_id"] == history[2]["id"]
        events = client.get("/api/runs/1/events").json()["data"]
        assert [e["kind"] for e in events] == ["started", "finished"]
        assert client.get("/api/runs/1/frames").json()["count"] == 2
        # the upgraded table takes today's rows: sigmas and a reason
        with Session(client.app.state.engine) as session:
            crud.insert_poses(
                session,
                run_id=2,
                poses=[Pose(0, 0.0, 1.0, 2.0, 3.0, PoseStatus.PREDICTED, True, (6, 12),
                            0.5, 0.6, 0.07, PoseReason.AMBIGUOUS)],
            )  # fmt: skip
        (new,) = client.get("/api/runs/2/poses").json()["data"]
        assert (new["sigma_y_mm"], new["reason"]) == (0.6, "ambiguous")
    after = table_counts(db_path)
    # + run 2's "interrupted" event and its new pose
    assert after == before | {"run_event": before["run_event"] + 1, "pose": before["pose"] + 1}
    engine = create_db_engine(db_path)
    try:
        with engine.connect() as connection:
            assert current_revision(connection) == head_revision()
        assert schema_differences(engine) == []
    finally:
        engine.dispose()


def test_a_data_dir_made_with_the_sigma_columns_before_migrations_is_stamped_0002(tmp_path):
    """Servers between 913a73e and migrations made the pose table with the sigma and reason
    columns (create_all of those models: today's, without the tables revisions after 0002 add):
    such a data dir is revision 0002, not the baseline."""
    db_path = tmp_path / "groundgazer.db"
    engine = create_db_engine(db_path)
    later = {"frame_mark", "label_point", "label_uncertainty"}  # revision 0003
    try:
        SQLModel.metadata.create_all(
            engine,
            tables=[t for name, t in SQLModel.metadata.tables.items() if name not in later],
        )
        with engine.begin() as connection:
            connection.execute(
                sa.text(
                    "INSERT INTO run (frames, poses, dropped, unreadable, kept_frames, name, "
                    "source, description, status, started_at) "
                    "VALUES (1, 1, 0, 0, 0, 'r', 'sim', '', 'stopped', '2026-12-10 10:00:00')"
                )
            )
            connection.execute(
                sa.text(
                    "INSERT INTO pose (run_id, frame, t, x_m, y_m, theta_deg, status, anchored, "
                    "sigma_x_mm, reason) VALUES (1, 0, 0.0, 1.0, 2.0, 3.0, 'predicted', 1, 0.4, "
                    "'ambiguous')"
                )
            )
        with engine.connect() as connection:
            stamped_as = unversioned_revision(connection)
        assert stamped_as == POSE_SIGMAS_REVISION != BASELINE_REVISION
        assert init_db(engine) == head_revision()
        with engine.connect() as connection:
            row = connection.execute(sa.text("SELECT sigma_x_mm, reason FROM pose")).one()
        assert tuple(row) == (0.4, "ambiguous")
    finally:
        engine.dispose()


def test_tables_of_no_known_version_are_refused_and_left_alone(tmp_path):
    db_path = tmp_path / "groundgazer.db"
    connection = sqlite3.connect(db_path)
    connection.execute("CREATE TABLE run (id INTEGER PRIMARY KEY, name TEXT)")
    connection.commit()
    connection.close()
    engine = create_db_engine(db_path)
    try:
        with pytest.raises(RuntimeError, match="unknown version .*no frame_record, label, pose"):
            init_db(engine)
        assert set(sa.inspect(engine).get_table_names()) == {"run"}
    finally:
        engine.dispose()
