"""recording_blobs, rate_limit_hits, token_failures: storage every host behind one database shares

Revision ID: 0008
Revises: 0006
Create Date: 2026-12-24 00:30:00.000000

For a study served by several hosts behind one database (docs/deployment-several-hosts.md):
the throws' recordings kept in the database (``THROWLAB_RECORDINGS_STORE=database``), and the
rate limits' counts (``THROWLAB_RATE_LIMIT_STORAGE=database``): the enrolment windows' hits and
the wrong experimenter tokens per client address. New tables only, empty unless those settings
are chosen, so the downgrade simply drops them.
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa

from alembic import op

revision: str = "0008"
down_revision: str | None = "0006"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    """Apply this migration."""
    op.create_table(
        "recording_blobs",
        sa.Column("path", sa.String(length=200), nullable=False),
        sa.Column("participant_id", sa.Integer(), nullable=False),
        sa.Column("data", sa.LargeBinary(), nullable=False),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.ForeignKeyConstraint(["participant_id"], ["participants.id"],
                                name=op.f("fk_recording_blobs_participant_id_participants"),
                                ondelete="CASCADE"),
        sa.PrimaryKeyConstraint("path", name=op.f("pk_recording_blobs")),
    )
    op.create_index(op.f("ix_recording_blobs_participant_id"), "recording_blobs",
                    ["participant_id"], unique=False)
    op.create_table(
        "rate_limit_hits",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("key", sa.String(length=300), nullable=False),
        sa.Column("at", sa.Float(), nullable=False),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_rate_limit_hits")),
    )
    op.create_index(op.f("ix_rate_limit_hits_key"), "rate_limit_hits", ["key"], unique=False)
    op.create_table(
        "token_failures",
        sa.Column("address", sa.String(length=100), nullable=False),
        sa.Column("count", sa.Integer(), nullable=False),
        sa.Column("seen", sa.JSON(), nullable=False),
        sa.Column("wait_until", sa.Float(), nullable=False),
        sa.Column("last", sa.Float(), nullable=False),
        sa.PrimaryKeyConstraint("address", name=op.f("pk_token_failures")),
    )
    op.create_index(op.f("ix_token_failures_last"), "token_failures", ["last"], unique=False)


def downgrade() -> None:
    """Revert this migration."""
    op.drop_index(op.f("ix_token_failures_last"), table_name="token_failures")
    op.drop_table("token_failures")
    op.drop_index(op.f("ix_rate_limit_hits_key"), table_name="rate_limit_hits")
    op.drop_table("rate_limit_hits")
    op.drop_index(op.f("ix_recording_blobs_participant_id"), table_name="recording_blobs")
    op.drop_table("recording_blobs")
