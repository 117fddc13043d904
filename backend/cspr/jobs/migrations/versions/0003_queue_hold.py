"""A robot's queue held by a job that failed or was interrupted, until an operator acknowledges.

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
    """queue_state gets the job holding the queue, why, and since when (UTC)."""
    with op.batch_alter_table("queue_state") as batch:
        batch.add_column(sa.Column("held_by", sa.String(32), nullable=True))
        batch.add_column(sa.Column("held_reason", sa.Text(), nullable=True))
        batch.add_column(sa.Column("held_at", sa.DateTime(timezone=True), nullable=True))


def downgrade() -> None:
    """Drop the hold columns."""
    with op.batch_alter_table("queue_state") as batch:
        batch.drop_column("held_at")
        batch.drop_column("held_reason")
        batch.drop_column("held_by")
