"""runs: the learner of each run (learner)

Revision ID: 0006
Revises: 0005
Create Date: 2026-12-24 01:00:00.000000

Which learner a run learns with (``[learner] kind``, or the participant's cell when a study
crosses learners with conditions: ``[learner] kinds``): ``power``, ``speed``, … Runs recorded
before this revision learnt with PoWER, the only learner then: the column's default.
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa

from alembic import op

revision: str = "0006"
down_revision: str | None = "0005"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    """Apply this migration."""
    with op.batch_alter_table("runs", schema=None) as batch_op:
        batch_op.add_column(sa.Column("learner", sa.String(length=20), nullable=False,
                                      server_default="power"))


def downgrade() -> None:
    """Revert this migration (a plain ``DROP COLUMN``, as 0002's)."""
    op.drop_column("runs", "learner")
