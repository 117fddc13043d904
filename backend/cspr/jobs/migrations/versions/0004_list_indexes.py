"""Indexes for the job list (newest first, filtered by state and robot) and the dispatch order, on a large
database.

Without them ``GET /api/v1/jobs`` sorted the whole table (requests and plans included) for every page, and the
next job of a robot (priority high first, then order_key) was found by sorting all its queued jobs.

Revision ID: 0004
Revises: 0003
Create Date: 2026-12-17
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0004"
down_revision = "0003"
branch_labels = None
depends_on = None


def upgrade() -> None:
    """The list's order (created_at DESC, id: the directions of its ORDER BY, so that PostgreSQL reads the index
    in order instead of sorting the table), alone and after each filter; a robot's dispatch order."""
    op.create_index("ix_jobs_created", "jobs", [sa.text("created_at DESC"), "id"])
    op.create_index(
        "ix_jobs_dispatch_order", "jobs", ["robot_id", "state", sa.text("priority DESC"), "order_key", "id"]
    )
    op.create_index("ix_jobs_state_created", "jobs", ["state", sa.text("created_at DESC"), "id"])
    op.create_index("ix_jobs_robot_state_created", "jobs", ["robot_id", "state", sa.text("created_at DESC"), "id"])


def downgrade() -> None:
    """Drop them."""
    op.drop_index("ix_jobs_dispatch_order", "jobs")
    op.drop_index("ix_jobs_robot_state_created", "jobs")
    op.drop_index("ix_jobs_state_created", "jobs")
    op.drop_index("ix_jobs_created", "jobs")
