"""throws: where the mean policy lands (mean_landing_x, mean_landing_y, mean_distance)

Revision ID: 0002
Revises: 0001
Create Date: 2026-12-15 22:00:00.000000

For every shown throw, where the noise-free kinematic rollout of the learner's mean θ_m (the
mean the throw was drawn around) lands, and its distance from the target centre, in metres.
Nullable: NULL for rejected proposals, for a mean outside the limits, and for throws recorded
before this revision.
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa

from alembic import op

revision: str = "0002"
down_revision: str | None = "0001"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    """Apply this migration."""
    with op.batch_alter_table("throws", schema=None) as batch_op:
        batch_op.add_column(sa.Column("mean_landing_x", sa.Float(), nullable=True))
        batch_op.add_column(sa.Column("mean_landing_y", sa.Float(), nullable=True))
        batch_op.add_column(sa.Column("mean_distance", sa.Float(), nullable=True))


def downgrade() -> None:
    """Revert this migration.

    Plain ``ALTER TABLE … DROP COLUMN``, on SQLite too (native since 3.35), never a batch
    "copy and move": SQLite runs with ``foreign_keys=ON``, so dropping the old ``throws`` table
    would cascade into every event that points at a throw.
    """
    for name in ("mean_distance", "mean_landing_y", "mean_landing_x"):
        op.drop_column("throws", name)
