"""Indexes for the job list (newest first, filtered by state and robot) on a large database.

Without them ``GET /api/v1/jobs`` sorted the whole table (requests and plans included) for every page.

Revision ID: 0004
Revises: 0003
Create Date: 2026-12-17
"""

from __future__ import annotations

from alembic import op

revision = "0004"
down_revision = "0003"
branch_labels = None
depends_on = None


def upgrade() -> None:
    """The list's order (created_at, id), alone and after each filter; the transitions' order per job."""
    op.create_index("ix_jobs_created", "jobs", ["created_at", "id"])
    op.create_index("ix_jobs_state_created", "jobs", ["state", "created_at", "id"])
    op.create_index("ix_jobs_robot_state_created", "jobs", ["robot_id", "state", "created_at", "id"])


def downgrade() -> None:
    """Drop them."""
    op.drop_index("ix_jobs_robot_state_created", "jobs")
    op.drop_index("ix_jobs_state_created", "jobs")
    op.drop_index("ix_jobs_created", "jobs")
