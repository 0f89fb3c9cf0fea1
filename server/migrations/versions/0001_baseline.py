"""Baseline: the schema as commit 913a73e made it (runs, poses, kept frames, events, labels).

Databases made before migrations existed (``create_all``, no ``alembic_version``) are stamped
with this revision or 0002 by ``server.db.init_db``, whichever their tables match.

Revision ID: 0001
Revises:
Create Date: 2026-12-17
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0001"
down_revision = None
branch_labels = None
depends_on = None

ACTIVE = sa.text("status = 'active'")


def upgrade() -> None:
    op.create_table(
        "run",
        sa.Column("frames", sa.Integer(), nullable=False),
        sa.Column("poses", sa.Integer(), nullable=False),
        sa.Column("dropped", sa.Integer(), nullable=False),
        sa.Column("unreadable", sa.Integer(), nullable=False),
        sa.Column("kept_frames", sa.Integer(), nullable=False),
        sa.Column("name", sa.String(200), nullable=False),
        sa.Column("source", sa.String(2000), nullable=False),
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("description", sa.String(), nullable=False),
        sa.Column("rig_path", sa.String(), nullable=True),
        sa.Column("floor_path", sa.String(), nullable=True),
        sa.Column("status", sa.String(), nullable=False),
        sa.Column("started_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("stopped_at", sa.DateTime(timezone=True), nullable=True),
        sa.Column("source_fps", sa.Float(), nullable=True),
        sa.Column("anchored_at_frame", sa.Integer(), nullable=True),
        sa.Column("error", sa.String(), nullable=True),
        sa.PrimaryKeyConstraint("id"),
        sqlite_autoincrement=True,  # ids are never reused after a delete
    )
    op.create_index("ix_run_status", "run", ["status"], unique=False)
    op.create_table(
        "frame_record",
        sa.Column("t", sa.Float(), nullable=False),
        sa.Column("width", sa.Integer(), nullable=False),
        sa.Column("height", sa.Integer(), nullable=False),
        sa.Column("reason", sa.String(), nullable=False),
        sa.Column("run_id", sa.Integer(), nullable=False),
        sa.Column("frame", sa.Integer(), nullable=False),
        sa.Column("path", sa.String(), nullable=False),
        sa.ForeignKeyConstraint(["run_id"], ["run.id"]),
        sa.PrimaryKeyConstraint("run_id", "frame"),
    )
    op.create_table(
        "pose",
        sa.Column("t", sa.Float(), nullable=False),
        sa.Column("x_m", sa.Float(), nullable=True),
        sa.Column("y_m", sa.Float(), nullable=True),
        sa.Column("theta_deg", sa.Float(), nullable=True),
        sa.Column("status", sa.String(), nullable=False),
        sa.Column("anchored", sa.Boolean(), nullable=False),
        sa.Column("square_i", sa.Integer(), nullable=True),
        sa.Column("square_j", sa.Integer(), nullable=True),
        sa.Column("run_id", sa.Integer(), nullable=False),
        sa.Column("frame", sa.Integer(), nullable=False),
        sa.ForeignKeyConstraint(["run_id"], ["run.id"]),
        sa.PrimaryKeyConstraint("run_id", "frame"),
    )
    op.create_index("ix_pose_run_t", "pose", ["run_id", "t", "frame"], unique=False)
    op.create_table(
        "run_event",
        sa.Column("kind", sa.String(), nullable=False),
        sa.Column("message", sa.String(), nullable=False),
        sa.Column("frame", sa.Integer(), nullable=True),
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("run_id", sa.Integer(), nullable=False),
        sa.Column("at", sa.DateTime(timezone=True), nullable=False),
        sa.ForeignKeyConstraint(["run_id"], ["run.id"]),
        sa.PrimaryKeyConstraint("id"),
    )
    op.create_index("ix_run_event_run_id", "run_event", ["run_id"], unique=False)
    op.create_table(
        "label",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("run_id", sa.Integer(), nullable=False),
        sa.Column("frame", sa.Integer(), nullable=False),
        sa.Column("t", sa.Float(), nullable=False),
        sa.Column("annotator", sa.String(100), nullable=False),
        sa.Column("version", sa.Integer(), nullable=False),
        sa.Column("status", sa.String(), nullable=False),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("ended_at", sa.DateTime(timezone=True), nullable=True),
        sa.Column("supersedes_id", sa.Integer(), nullable=True),
        sa.Column("superseded_by_id", sa.Integer(), nullable=True),
        sa.Column("view", sa.String(), nullable=False),
        sa.Column("zoom", sa.Float(), nullable=True),
        sa.Column("crosshair_u", sa.Float(), nullable=False),
        sa.Column("crosshair_v", sa.Float(), nullable=False),
        sa.Column("p1_u", sa.Float(), nullable=False),
        sa.Column("p1_v", sa.Float(), nullable=False),
        sa.Column("p2_u", sa.Float(), nullable=False),
        sa.Column("p2_v", sa.Float(), nullable=False),
        sa.Column("p3_u", sa.Float(), nullable=False),
        sa.Column("p3_v", sa.Float(), nullable=False),
        sa.Column("x_m", sa.Float(), nullable=False),
        sa.Column("y_m", sa.Float(), nullable=False),
        sa.Column("theta_deg", sa.Float(), nullable=False),
        sa.Column("square_i", sa.Integer(), nullable=False),
        sa.Column("square_j", sa.Integer(), nullable=False),
        sa.Column("corners_world_json", sa.String(), nullable=False),
        sa.Column("identity", sa.String(), nullable=False),
        sa.Column("residual_mm", sa.Float(), nullable=False),
        sa.ForeignKeyConstraint(["run_id", "frame"], ["frame_record.run_id", "frame_record.frame"]),
        sa.ForeignKeyConstraint(["run_id"], ["run.id"]),
        sa.PrimaryKeyConstraint("id"),
    )
    op.create_index("ix_label_run_frame", "label", ["run_id", "frame"], unique=False)
    # One active label per annotator and frame (a partial index: the history keeps the others).
    op.create_index(
        "ux_label_active_annotator",
        "label",
        ["run_id", "frame", "annotator"],
        unique=True,
        sqlite_where=ACTIVE,
        postgresql_where=ACTIVE,
    )


def downgrade() -> None:
    op.drop_table("label")
    op.drop_table("run_event")
    op.drop_table("pose")
    op.drop_table("frame_record")
    op.drop_table("run")
