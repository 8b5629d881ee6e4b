"""participants: every external id of the link, and the browser at consent

Revision ID: 0003
Revises: 0002
Create Date: 2026-12-15 23:00:00.000000

``external_ids`` holds each configured external-id parameter the study link carried (e.g.
Prolific's ``PROLIFIC_PID``, ``STUDY_ID`` and ``SESSION_ID``); the user agent, viewport, device
pixel ratio and WebGL renderer are what the page reported at consent. All nullable: NULL for
participants from before this revision, and for those who never consented.
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa

from alembic import op

revision: str = "0003"
down_revision: str | None = "0002"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

COLUMNS = ("external_ids", "user_agent", "viewport_width", "viewport_height",
           "device_pixel_ratio", "webgl_renderer")


def upgrade() -> None:
    """Apply this migration."""
    with op.batch_alter_table("participants", schema=None) as batch_op:
        batch_op.add_column(sa.Column("external_ids", sa.JSON(), nullable=True))
        batch_op.add_column(sa.Column("user_agent", sa.Text(), nullable=True))
        batch_op.add_column(sa.Column("viewport_width", sa.Integer(), nullable=True))
        batch_op.add_column(sa.Column("viewport_height", sa.Integer(), nullable=True))
        batch_op.add_column(sa.Column("device_pixel_ratio", sa.Float(), nullable=True))
        batch_op.add_column(sa.Column("webgl_renderer", sa.Text(), nullable=True))


def downgrade() -> None:
    """Revert this migration.

    Plain ``ALTER TABLE … DROP COLUMN`` (as 0002): a SQLite batch copy of ``participants`` would
    cascade into their runs, throws and events.
    """
    for name in reversed(COLUMNS):
        op.drop_column("participants", name)
