"""The job database: SQLAlchemy 2 typed ORM models (the schema itself is created by the Alembic migrations)."""

from __future__ import annotations

import datetime as dt

from sqlalchemy import (
    JSON,
    Boolean,
    DateTime,
    Float,
    ForeignKey,
    Index,
    Integer,
    String,
    Text,
    UniqueConstraint,
    text,
)
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column, relationship

#: Job states; the terminal ones end a run (the scheduler never leaves them; an operator may requeue a failed or
#: interrupted job).
JOB_STATES = ("queued", "dispatched", "running", "succeeded", "failed", "cancelled", "interrupted")
TERMINAL_STATES = frozenset({"succeeded", "failed", "cancelled", "interrupted"})
ACTIVE_STATES = frozenset({"dispatched", "running"})
#: The state machine: allowed transitions.
TRANSITIONS: dict[str, frozenset[str]] = {
    "queued": frozenset({"dispatched", "cancelled"}),
    "dispatched": frozenset({"running", "failed", "cancelled", "interrupted"}),
    "running": frozenset({"succeeded", "failed", "cancelled", "interrupted"}),
    "succeeded": frozenset(),
    "failed": frozenset({"queued"}),  # requeue: an operator's decision, never automatic
    "cancelled": frozenset(),
    "interrupted": frozenset({"queued"}),  # requeue, as for failed
}


def utcnow() -> dt.datetime:
    """Timezone-aware now (UTC)."""
    return dt.datetime.now(dt.UTC)


def as_utc(t: dt.datetime | None) -> dt.datetime | None:
    """A stored time as timezone-aware UTC (SQLite returns the stored UTC times naive; PostgreSQL aware)."""
    if t is not None and t.tzinfo is None:
        return t.replace(tzinfo=dt.UTC)
    return t


class Base(DeclarativeBase):
    """Declarative base of the job database."""


class Job(Base):
    """One pick-and-place job. ``request`` is the validated JobCreate, ``plan`` the planned legs (m, rad)."""

    __tablename__ = "jobs"
    __table_args__ = (
        UniqueConstraint("client_ref", name="uq_jobs_client_ref"),
        Index("ix_jobs_queue", "robot_id", "state", "priority", "order_key"),
        # the job list, newest first, whole or filtered (migration 0004)
        Index("ix_jobs_created", text("created_at DESC"), "id"),
        Index("ix_jobs_state_created", "state", text("created_at DESC"), "id"),
        Index("ix_jobs_robot_state_created", "robot_id", "state", text("created_at DESC"), "id"),
        # a robot's dispatch order (priority high first, then order_key; migration 0004)
        Index("ix_jobs_dispatch_order", "robot_id", "state", text("priority DESC"), "order_key", "id"),
    )

    id: Mapped[str] = mapped_column(String(32), primary_key=True)
    client_ref: Mapped[str] = mapped_column(String(64), nullable=False)
    request_hash: Mapped[str] = mapped_column(String(64), nullable=False)
    robot_id: Mapped[str] = mapped_column(String(63), nullable=False)
    state: Mapped[str] = mapped_column(String(16), nullable=False, default="queued")
    priority: Mapped[int] = mapped_column(Integer, nullable=False, default=0)
    order_key: Mapped[float] = mapped_column(Float, nullable=False)  # position among equal priorities (asc)
    payload_kg: Mapped[float] = mapped_column(Float, nullable=False)
    request: Mapped[dict] = mapped_column(JSON, nullable=False)
    plan: Mapped[dict] = mapped_column(JSON, nullable=False)
    leg: Mapped[int] = mapped_column(Integer, nullable=False, default=0)  # the leg being executed (0-based)
    legs_total: Mapped[int] = mapped_column(Integer, nullable=False)
    reason: Mapped[str] = mapped_column(Text, nullable=False, default="")
    cancel_requested: Mapped[bool] = mapped_column(Boolean, nullable=False, default=False)
    created_by: Mapped[str] = mapped_column(String(64), nullable=False, default="")
    created_at: Mapped[dt.datetime] = mapped_column(DateTime(timezone=True), nullable=False, default=utcnow)
    updated_at: Mapped[dt.datetime] = mapped_column(DateTime(timezone=True), nullable=False, default=utcnow)
    started_at: Mapped[dt.datetime | None] = mapped_column(DateTime(timezone=True), nullable=True)
    finished_at: Mapped[dt.datetime | None] = mapped_column(DateTime(timezone=True), nullable=True)

    transitions: Mapped[list[JobTransition]] = relationship(
        back_populates="job", order_by="JobTransition.id", cascade="all, delete-orphan", lazy="selectin"
    )


class JobTransition(Base):
    """One state change of a job, with its time and reason (the job's history)."""

    __tablename__ = "job_transitions"

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    job_id: Mapped[str] = mapped_column(ForeignKey("jobs.id", ondelete="CASCADE"), nullable=False, index=True)
    from_state: Mapped[str | None] = mapped_column(String(16), nullable=True)
    to_state: Mapped[str] = mapped_column(String(16), nullable=False)
    at: Mapped[dt.datetime] = mapped_column(DateTime(timezone=True), nullable=False, default=utcnow)
    reason: Mapped[str] = mapped_column(Text, nullable=False, default="")

    job: Mapped[Job] = relationship(back_populates="transitions")


class ApiToken(Base):
    """An API token: only its SHA-256 is stored."""

    __tablename__ = "api_tokens"

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    name: Mapped[str] = mapped_column(String(64), nullable=False, default="")
    role: Mapped[str] = mapped_column(String(16), nullable=False)
    token_sha256: Mapped[str] = mapped_column(String(64), nullable=False, unique=True)
    prefix: Mapped[str] = mapped_column(String(12), nullable=False)  # the first characters, to recognise it
    created_at: Mapped[dt.datetime] = mapped_column(DateTime(timezone=True), nullable=False, default=utcnow)
    revoked_at: Mapped[dt.datetime | None] = mapped_column(DateTime(timezone=True), nullable=True)


class QueueState(Base):
    """Per-robot queue switches: paused (no new dispatch; the running job goes on) and auto-advance; and the
    dispatch lease that lets one of several service instances sharing the database dispatch the robot's jobs."""

    __tablename__ = "queue_state"

    robot_id: Mapped[str] = mapped_column(String(63), primary_key=True)
    paused: Mapped[bool] = mapped_column(Boolean, nullable=False, default=False)
    auto_advance: Mapped[bool] = mapped_column(Boolean, nullable=False, default=True)
    advance_credits: Mapped[int] = mapped_column(Integer, nullable=False, default=0)  # manual steps pending
    updated_at: Mapped[dt.datetime] = mapped_column(DateTime(timezone=True), nullable=False, default=utcnow)
    # The dispatch lease: the instance (job service process) that dispatches this robot's jobs, until when (UTC).
    leader: Mapped[str | None] = mapped_column(String(64), nullable=True)
    lease_until: Mapped[dt.datetime | None] = mapped_column(DateTime(timezone=True), nullable=True)
    # The hold: a job of this robot ended failed or interrupted (the payload may hang half-gripped, the robot may
    # be anywhere): nothing is dispatched until an operator acknowledges (or requeues that job).
    held_by: Mapped[str | None] = mapped_column(String(32), nullable=True)
    held_reason: Mapped[str | None] = mapped_column(Text, nullable=True)
    held_at: Mapped[dt.datetime | None] = mapped_column(DateTime(timezone=True), nullable=True)
