"""Pose rows carry their one-sigma errors and the reason they are less than a measurement.

``sigma_x_mm``, ``sigma_y_mm``, ``sigma_theta_deg`` (NULL: unknown, as for every pose stored
before) and ``reason`` ('' for those) at the end of the pose table, as in the pose CSV.
Adding a column with a constant default rewrites no row in SQLite or PostgreSQL (11+).

Revision ID: 0002
Revises: 0001
Create Date: 2026-12-17
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0002"
down_revision = "0001"
branch_labels = None
depends_on = None

SIGMAS = ("sigma_x_mm", "sigma_y_mm", "sigma_theta_deg")


def upgrade() -> None:
    with op.batch_alter_table("pose") as batch:
        for name in SIGMAS:
            batch.add_column(sa.Column(name, sa.Float(), nullable=True))
        batch.add_column(sa.Column("reason", sa.String(), nullable=False, server_default=""))


def downgrade() -> None:
    with op.batch_alter_table("pose") as batch:
        for name in (*SIGMAS, "reason"):
            batch.drop_column(name)
