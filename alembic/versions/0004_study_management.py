"""study management: test participants, exclusion, dropouts, withdrawal; archived studies

Revision ID: 0004
Revises: 0003
Create Date: 2026-12-15 21:40:00.000000

participants: ``is_test`` (not NULL, false for every existing participant), ``excluded_at`` with
``exclusion_reason``, ``dropped_at`` and ``withdrawn_at``; studies: ``archived_at``. All new
timestamps are NULL for rows made before this revision.
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa

from alembic import op

revision: str = "0004"
down_revision: str | None = "0003"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

_PARTICIPANT_COLUMNS = ("withdrawn_at", "dropped_at", "exclusion_reason", "excluded_at", "is_test")


def upgrade() -> None:
    """Apply this migration (plain ``ALTER TABLE … ADD COLUMN``)."""
    timestamp = sa.DateTime(timezone=True)
    op.add_column("studies", sa.Column("archived_at", timestamp, nullable=True))
    op.add_column("participants", sa.Column("is_test", sa.Boolean(), server_default="0",
                                            nullable=False))
    op.add_column("participants", sa.Column("excluded_at", timestamp, nullable=True))
    op.add_column("participants", sa.Column("exclusion_reason", sa.Text(), nullable=True))
    op.add_column("participants", sa.Column("dropped_at", timestamp, nullable=True))
    op.add_column("participants", sa.Column("withdrawn_at", timestamp, nullable=True))


def downgrade() -> None:
    """Revert this migration.

    Plain ``ALTER TABLE … DROP COLUMN``, never a batch copy: SQLite runs with
    ``foreign_keys=ON``, and dropping the old ``participants`` table would cascade into every
    run, throw and event (see 0002's downgrade).
    """
    for name in _PARTICIPANT_COLUMNS:
        op.drop_column("participants", name)
    op.drop_column("studies", "archived_at")
