"""Dispatch lease per robot: several job-service instances share one database, one of them dispatches.

Revision ID: 0002
Revises: 0001
Create Date: 2026-12-13
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0002"
down_revision = "0001"
branch_labels = None
depends_on = None


def upgrade() -> None:
    """queue_state gets the lease holder (an instance id) and the lease's end (UTC)."""
    with op.batch_alter_table("queue_state") as batch:
        batch.add_column(sa.Column("leader", sa.String(64), nullable=True))
        batch.add_column(sa.Column("lease_until", sa.DateTime(timezone=True), nullable=True))


def downgrade() -> None:
    """Drop the lease columns."""
    with op.batch_alter_table("queue_state") as batch:
        batch.drop_column("lease_until")
        batch.drop_column("leader")
