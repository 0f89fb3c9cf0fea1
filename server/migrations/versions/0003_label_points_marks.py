"""Assisted labels: each point's click and refinement, the label's expected error, and frames
that cannot be labelled.

``label_point`` (one row per point of an assisted label: the click, the refined point with its
covariance, which one the label uses, the zoom it was placed at), ``label_uncertainty`` (one row
per assisted label: the expected error of the refined label next to the 1 px click figure) and
``frame_mark`` (an annotator's "cannot be labelled" mark with its reason; one active mark per
annotator and frame).  New tables only: the label table and its rows are unchanged.

Revision ID: 0003
Revises: 0002
Create Date: 2026-12-17
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0003"
down_revision = "0002"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        "frame_mark",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("run_id", sa.Integer(), nullable=False),
        sa.Column("frame", sa.Integer(), nullable=False),
        sa.Column("annotator", sa.String(100), nullable=False),
        sa.Column("reason", sa.String(20), nullable=False),
        sa.Column("note", sa.String(500), nullable=False),
        sa.Column("status", sa.String(10), nullable=False),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("ended_at", sa.DateTime(timezone=True), nullable=True),
        sa.ForeignKeyConstraint(
            ["run_id", "frame"],
            ["frame_record.run_id", "frame_record.frame"],
        ),
        sa.ForeignKeyConstraint(
            ["run_id"],
            ["run.id"],
        ),
        sa.PrimaryKeyConstraint("id"),
    )
    with op.batch_alter_table("frame_mark", schema=None) as batch_op:
        batch_op.create_index("ix_frame_mark_run_frame", ["run_id", "frame"], unique=False)
        batch_op.create_index(
            "ux_frame_mark_active_annotator",
            ["run_id", "frame", "annotator"],
            unique=True,
            sqlite_where=sa.text("status = 'active'"),
            postgresql_where=sa.text("status = 'active'"),
        )

    op.create_table(
        "label_point",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("label_id", sa.Integer(), nullable=False),
        sa.Column("run_id", sa.Integer(), nullable=False),
        sa.Column("point", sa.String(4), nullable=False),
        sa.Column("kind", sa.String(10), nullable=False),
        sa.Column("click_u", sa.Float(), nullable=False),
        sa.Column("click_v", sa.Float(), nullable=False),
        sa.Column("refined_u", sa.Float(), nullable=True),
        sa.Column("refined_v", sa.Float(), nullable=True),
        sa.Column("cov_uu", sa.Float(), nullable=True),
        sa.Column("cov_uv", sa.Float(), nullable=True),
        sa.Column("cov_vv", sa.Float(), nullable=True),
        sa.Column("residual_px", sa.Float(), nullable=True),
        sa.Column("refine_reason", sa.String(300), nullable=True),
        sa.Column("used", sa.String(10), nullable=False),
        sa.Column("zoom", sa.Float(), nullable=True),
        sa.Column("view", sa.String(20), nullable=False),
        sa.ForeignKeyConstraint(
            ["label_id"],
            ["label.id"],
        ),
        sa.ForeignKeyConstraint(
            ["run_id"],
            ["run.id"],
        ),
        sa.PrimaryKeyConstraint("id"),
    )
    with op.batch_alter_table("label_point", schema=None) as batch_op:
        batch_op.create_index("ix_label_point_label", ["label_id"], unique=False)

    op.create_table(
        "label_uncertainty",
        sa.Column("label_id", sa.Integer(), nullable=False),
        sa.Column("run_id", sa.Integer(), nullable=False),
        sa.Column("x_mm", sa.Float(), nullable=False),
        sa.Column("y_mm", sa.Float(), nullable=False),
        sa.Column("theta_deg", sa.Float(), nullable=False),
        sa.Column("click_sigma_px", sa.Float(), nullable=False),
        sa.Column("click_x_mm", sa.Float(), nullable=True),
        sa.Column("click_y_mm", sa.Float(), nullable=True),
        sa.Column("click_theta_deg", sa.Float(), nullable=True),
        sa.ForeignKeyConstraint(
            ["label_id"],
            ["label.id"],
        ),
        sa.ForeignKeyConstraint(
            ["run_id"],
            ["run.id"],
        ),
        sa.PrimaryKeyConstraint("label_id"),
    )


def downgrade() -> None:
    op.drop_table("label_uncertainty")
    with op.batch_alter_table("label_point", schema=None) as batch_op:
        batch_op.drop_index("ix_label_point_label")

    op.drop_table("label_point")
    with op.batch_alter_table("frame_mark", schema=None) as batch_op:
        batch_op.drop_index(
            "ux_frame_mark_active_annotator",
            sqlite_where=sa.text("status = 'active'"),
            postgresql_where=sa.text("status = 'active'"),
        )
        batch_op.drop_index("ix_frame_mark_run_frame")

    op.drop_table("frame_mark")
