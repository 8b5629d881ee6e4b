"""robot_throws: the throws of an external-executor study, queued for the robot bridge

Revision ID: 0005
Revises: 0004
Create Date: 2026-12-15 22:10:00.000000

One row per shown throw of a study with ``[throw] executor = "external"``: its queue status,
the bridge's lease, when it was executed, the measured landing and the latest abort reason.
A new table only, so the downgrade simply drops it.
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa

from alembic import op

revision: str = "0005"
down_revision: str | None = "0004"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    """Apply this migration."""
    op.create_table(
        "robot_throws",
        sa.Column("throw_id", sa.Integer(), nullable=False),
        sa.Column("run_id", sa.Integer(), nullable=False),
        sa.Column("status", sa.String(length=20), nullable=False),
        sa.Column("lease", sa.String(length=64), nullable=True),
        sa.Column("lease_expires_at", sa.DateTime(timezone=True), nullable=True),
        sa.Column("handed_out", sa.Integer(), nullable=False),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("executed_at", sa.DateTime(timezone=True), nullable=True),
        sa.Column("measured_landing_x", sa.Float(), nullable=True),
        sa.Column("measured_landing_y", sa.Float(), nullable=True),
        sa.Column("abort_reason", sa.Text(), nullable=True),
        sa.ForeignKeyConstraint(["run_id"], ["runs.id"],
                                name=op.f("fk_robot_throws_run_id_runs"), ondelete="CASCADE"),
        sa.ForeignKeyConstraint(["throw_id"], ["throws.id"],
                                name=op.f("fk_robot_throws_throw_id_throws"), ondelete="CASCADE"),
        sa.PrimaryKeyConstraint("throw_id", name=op.f("pk_robot_throws")),
    )
    op.create_index(op.f("ix_robot_throws_run_id"), "robot_throws", ["run_id"], unique=False)
    op.create_index(op.f("ix_robot_throws_status"), "robot_throws", ["status"], unique=False)


def downgrade() -> None:
    """Revert this migration."""
    op.drop_index(op.f("ix_robot_throws_status"), table_name="robot_throws")
    op.drop_index(op.f("ix_robot_throws_run_id"), table_name="robot_throws")
    op.drop_table("robot_throws")
