"""Queue operations and the job state machine, on the job database.

Every transition is checked against :data:`cspr.jobs.models.TRANSITIONS` and recorded (time, reason) in the same
transaction. A job submitted is committed (SQLite: synchronous=FULL) before the API answers 201. Dispatch order per
robot: priority (high first), then ``order_key`` (submission time; "move to front" puts it before the others).
"""

from __future__ import annotations

import asyncio
import csv
import hashlib
import io
import json
import logging
import sqlite3
import threading
import time
import uuid
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import NamedTuple

import pydantic_core
from sqlalchemy import Connection, Dialect, bindparam, func, insert, select, tuple_
from sqlalchemy.exc import DBAPIError, IntegrityError
from sqlalchemy.orm import Session

from cspr.jobs.db import Database
from cspr.jobs.models import (
    ACTIVE_STATES,
    TERMINAL_STATES,
    TRANSITIONS,
    Job,
    JobTransition,
    QueueState,
    as_utc,
    utcnow,
)
from cspr.jobs.planning import Plan
from cspr.jobs.schemas import JobCreate, JobPublic, JobsPage, PlannedSegment, QueueStatePublic, Transition

log = logging.getLogger(__name__)

#: Jobs per chunk of the streamed CSV export (each chunk one short read).
EXPORT_PAGE_JOBS = 200
#: Largest page of a queue's ids (GET /robots/{id}/queue?limit=).
QUEUE_PAGE_MAX = 1000
#: The first line of ``GET /jobs/export.csv``.
EXPORT_CSV_HEADER = "job_id,client_ref,robot_id,payload_kg,priority,from_state,to_state,at,reason\r\n"


class InvalidTransitionError(RuntimeError):
    """A transition the state machine does not allow (e.g. cancelling a finished job)."""


class IdempotencyConflictError(RuntimeError):
    """A client_ref reused with a different request."""

    def __init__(self, job_id: str) -> None:
        self.job_id = job_id
        super().__init__(f"client_ref already used by job {job_id} with a different request")


class JobNotFoundError(KeyError):
    """No such job."""


def request_hash(job: JobCreate, robot_id: str) -> str:
    """Hash of a request without its priority (resubmitting with another priority is still the same job), with
    the robot it runs on in place of its ``robot_id`` (left out: the default robot; naming that robot is the same
    request)."""
    body = job.model_dump(mode="json", exclude={"priority"})
    body["robot_id"] = robot_id
    return hashlib.sha256(json.dumps(body, sort_keys=True).encode()).hexdigest()


def to_public(job: Job) -> JobPublic:
    """The API's view of a job."""
    return JobPublic(
        id=job.id,
        client_ref=job.client_ref,
        robot_id=job.robot_id,
        state=job.state,  # type: ignore[arg-type]
        priority=job.priority,
        payload_kg=job.payload_kg,
        reason=job.reason,
        leg=job.leg,
        legs_total=job.legs_total,
        created_by=job.created_by,
        created_at=as_utc(job.created_at),
        updated_at=as_utc(job.updated_at),
        started_at=as_utc(job.started_at),
        finished_at=as_utc(job.finished_at),
        request=JobCreate.model_validate(job.request),
        segments=[PlannedSegment(**s) for s in job.plan.get("segments", [])],
        transitions=[
            Transition(from_state=t.from_state, to_state=t.to_state, at=as_utc(t.at), reason=t.reason)  # type: ignore[arg-type]
            for t in job.transitions
        ],
    )


def transition(s: Session, job: Job, to: str, reason: str) -> None:
    """Move job to state ``to`` with a reason (checked; recorded; not committed)."""
    if to not in TRANSITIONS[job.state]:
        raise InvalidTransitionError(f"job {job.id} is {job.state}: cannot become {to}")
    now = utcnow()
    # through the relationship, so that the job's loaded history includes it (to_public after the commit)
    job.transitions.append(JobTransition(job_id=job.id, from_state=job.state, to_state=to, at=now, reason=reason))
    log.info("job %s: %s -> %s (%s)", job.id, job.state, to, reason)
    job.state = to
    job.reason = reason
    job.updated_at = now
    if to == "running" and job.started_at is None:
        job.started_at = now
    if to in TERMINAL_STATES:
        job.finished_at = now


def _new_public(row: dict, job: JobCreate) -> JobPublic:
    """The API's view of a job just created from ``row`` (the values inserted), without reading it back."""
    at = as_utc(row["created_at"])
    return JobPublic(
        id=row["id"],
        client_ref=row["client_ref"],
        robot_id=row["robot_id"],
        state="queued",
        priority=row["priority"],
        payload_kg=row["payload_kg"],
        reason=row["reason"],
        leg=0,
        legs_total=row["legs_total"],
        created_by=row["created_by"],
        created_at=at,
        updated_at=at,
        started_at=None,
        finished_at=None,
        request=job,
        segments=[PlannedSegment(**seg) for seg in row["plan"].get("segments", [])],
        transitions=[Transition(from_state=None, to_state="queued", at=at, reason=row["reason"])],
    )


#: The fields of a job as the API shows it, in JobPublic's order (the rendering of a page follows it).
_PUBLIC_FIELDS = tuple(JobPublic.model_fields)
#: A stored request as JobCreate dumps it (the shape of every request stored since); another shape (a row of an
#: older schema) is rendered through JobCreate, which fills what it lacks.
_REQUEST_FIELDS = tuple(JobCreate.model_fields)
_POSE_FIELDS = ("x", "y", "z", "rx", "ry", "rz")
#: The columns of a page of jobs: the job's own, its request, and only the segments of its plan (not its legs).
_PAGE_COLUMNS = (
    Job.id,
    Job.client_ref,
    Job.robot_id,
    Job.state,
    Job.priority,
    Job.payload_kg,
    Job.reason,
    Job.leg,
    Job.legs_total,
    Job.created_by,
    Job.created_at,
    Job.updated_at,
    Job.started_at,
    Job.finished_at,
    Job.request,
    Job.plan["segments"],  # SQLite's json_extract, PostgreSQL's ->: the legs (most of the plan) are not read
)


def _page_statements(state: bool, robot: bool) -> tuple:
    """The count and the page of jobs (and the transitions of the page's jobs), filtered by state and/or robot as
    asked, with their values as parameters: built once each (building a statement of 16 columns cost more than
    running it)."""
    keys = select(Job.id, Job.created_at)
    count = select(func.count()).select_from(Job)
    if state:
        keys, count = keys.where(Job.state == bindparam("state")), count.where(Job.state == bindparam("state"))
    if robot:
        keys = keys.where(Job.robot_id == bindparam("robot_id"))
        count = count.where(Job.robot_id == bindparam("robot_id"))
    # The page's keys first, on the index, then the columns of those rows only (a deferred join): PostgreSQL
    # evaluates the select list of every row an OFFSET skips, the stored plan's JSON of each (offset=5000 took
    # p50 41 ms there with 11 000 jobs, 12 ms this way: bench/bench_jobs.py, list phase).
    page = keys.order_by(Job.created_at.desc(), Job.id).offset(bindparam("offset")).limit(bindparam("limit")).subquery()
    q = select(*_PAGE_COLUMNS).join(page, page.c.id == Job.id).order_by(page.c.created_at.desc(), page.c.id)
    return count, q


_PAGE_STATEMENTS = {(st, rb): _page_statements(st, rb) for st in (False, True) for rb in (False, True)}
_PAGE_TRANSITIONS = (
    select(
        JobTransition.job_id, JobTransition.from_state, JobTransition.to_state, JobTransition.at, JobTransition.reason
    )
    .where(JobTransition.job_id.in_(bindparam("ids", expanding=True)))
    .order_by(JobTransition.id)
)


def _stored_request(req: dict) -> dict:
    """A stored request as JobPublic renders it: as stored when it has JobCreate's shape (it was dumped from
    one), else through JobCreate (an older row: the defaults of fields it lacks)."""
    if tuple(req) == _REQUEST_FIELDS and tuple(req["pick"]) == _POSE_FIELDS and tuple(req["place"]) == _POSE_FIELDS:
        return req
    return JobCreate.model_validate(req).model_dump(mode="json")


def _page_item(row: tuple, transitions: list[dict]) -> dict:
    """One job of a page as the dict JobPublic would dump, built from its stored columns without validating them
    again (they were validated on the way in): the same JSON, at a fraction of the cost
    (tests/test_jobs_reads.py compares it with pydantic's rendering byte for byte)."""
    return dict(
        zip(
            _PUBLIC_FIELDS,
            (
                row[0],
                row[1],
                row[2],
                row[3],
                int(row[4]),
                float(row[5]),
                row[6],
                int(row[7]),
                int(row[8]),
                row[9],
                as_utc(row[10]),
                as_utc(row[11]),
                as_utc(row[12]),
                as_utc(row[13]),
                _stored_request(row[14]),
                [
                    {
                        "name": seg["name"],
                        "start": [float(v) for v in seg["start"]],
                        "end": [float(v) for v in seg["end"]],
                        "payload_kg": float(seg["payload_kg"]),
                    }
                    for seg in row[15] or []
                ],
                transitions,
            ),
            strict=True,
        )
    )


# The group commit's statements, built once (their compiled form is cached by SQLAlchemy).
_BY_REFS = select(Job.client_ref, Job.id, Job.request_hash).where(Job.client_ref.in_(bindparam("refs", expanding=True)))
_INSERT_JOB = insert(Job.__table__)
_INSERT_TRANSITION = insert(JobTransition.__table__)


#: The columns of a submission's ``jobs`` row, in the order :meth:`JobStore.pending` builds it.
_JOB_ROW_KEYS = (
    "id",
    "client_ref",
    "request_hash",
    "robot_id",
    "state",
    "priority",
    "order_key",
    "payload_kg",
    "request",
    "plan",
    "leg",
    "legs_total",
    "reason",
    "cancel_requested",
    "created_by",
    "created_at",
    "updated_at",
)
_TRANSITION_ROW_KEYS = ("job_id", "from_state", "to_state", "at", "reason")


class _DriverInserts:
    """The group commit's statements on the SQLite driver itself (``sqlite3``), each value bound as SQLAlchemy
    binds it (its column type's bind processor: the JSON text, the stored time's format), so the rows are the
    ones the Core statements store. Per transaction, SQLAlchemy's statement execution cost more CPU than SQLite's
    own work (~0.5 ms of ~0.8 ms for a lone job)."""

    def __init__(self, dialect: Dialect) -> None:
        def compiled(table: object, keys: tuple[str, ...]) -> tuple[str, list]:
            stmt = insert(table).compile(dialect=dialect, column_keys=list(keys))  # type: ignore[arg-type]
            assert stmt.positiontup is not None and set(stmt.positiontup) == set(keys), stmt.positiontup
            cols = table.c  # type: ignore[attr-defined]
            procs = [(k, cols[k].type._cached_bind_processor(dialect)) for k in stmt.positiontup]
            return str(stmt), procs

        self.insert_job, self._job_procs = compiled(Job.__table__, _JOB_ROW_KEYS)
        self.insert_transition, self._transition_procs = compiled(JobTransition.__table__, _TRANSITION_ROW_KEYS)

    @staticmethod
    def _values(row: dict, procs: list) -> tuple:
        return tuple(proc(row[k]) if proc else row[k] for k, proc in procs)

    def job_values(self, row: dict) -> tuple:
        return self._values(row, self._job_procs)

    def transition_values(self, row: dict) -> tuple:
        return self._values(row, self._transition_procs)

    @staticmethod
    def by_refs(n: int) -> str:
        return f"SELECT client_ref, id, request_hash FROM jobs WHERE client_ref IN ({', '.join('?' * n)})"


@dataclass
class PendingJob:
    """A submission waiting for the group commit: the ``jobs`` row to insert; then its outcome
    (``("created" | "existing" | "conflict", job_id)``) or the error that failed it, and the batch it was in."""

    row: dict
    done: threading.Event = field(default_factory=threading.Event)
    outcome: tuple[str, str] | None = None
    error: BaseException | None = None
    batch_size: int = 0
    commit_ms: float = 0.0
    #: called on the writer thread once the item's transaction has ended (set by :meth:`GroupCommitter.commit_async`
    #: to wake the event loop that awaits it)
    on_done: Callable[[], None] | None = None


class Submission(NamedTuple):
    """What :meth:`JobStore.submit_detailed` did: the job, whether it was created, and the group commit that
    stored it (jobs in that transaction, its duration [ms] from its BEGIN to its COMMIT returning)."""

    job: JobPublic
    created: bool
    batch_size: int
    commit_ms: float


class GroupCommitter:
    """The submissions' writer thread: group commit.

    A request thread hands its job over (:meth:`commit`) and waits (or, finding nothing in progress, stores it
    itself). The writer takes every submission waiting at that moment (at most ``batch_max``; after waiting
    ``window_s`` for more if set) and stores them in one transaction, so one fsync (SQLite WAL with
    synchronous=FULL; PostgreSQL's WAL flush) covers them all. While it commits, the next submissions gather for
    the next transaction: a single client gets batches of one, N concurrent clients batches of up to N. Each
    request is released only after the COMMIT that holds its job returned, so a 201 still means the job is on
    disk.

    One bad job fails alone: the batch's client_refs are looked up in one query (a resubmission gets the existing
    job, inside the same batch too; a different request with a used client_ref gets a conflict), the new jobs are
    inserted together, and if that fails (a concurrent instance inserted the same client_ref meanwhile, on
    PostgreSQL; a row the database refuses) the batch is stored again job by job, each under its own savepoint
    (:meth:`commit_batch`). A failed COMMIT fails every job of its batch (none of them was stored).
    """

    def __init__(self, db: Database, batch_max: int = 200, window_s: float = 0.0) -> None:
        self.db = db
        self.batch_max = batch_max
        self.window_s = window_s
        self._pending: list[PendingJob] = []
        self._driver = _DriverInserts(db.engine.dialect) if db.dialect == "sqlite" else None
        self._busy = False  # a transaction is being stored (by the writer or inline by a request)
        self._cond = threading.Condition()
        self._stopping = False
        self._thread = threading.Thread(target=self._run, name="cspr-jobs-commit", daemon=True)
        self._thread.start()

    def commit(self, item: PendingJob) -> None:
        """Store ``item`` in the next group commit and wait until its transaction has ended.

        A submission that finds the writer idle and nobody waiting (and no window set) commits its job itself,
        on its own thread: a lone client does not pay two thread switches per job (each a wait for a CPU on a
        busy machine). Otherwise it queues for the writer thread."""
        if self._enqueue(item, inline_ok=True):  # queued: the writer stores it
            item.done.wait()
            return
        try:
            self._commit_and_release([item])
        finally:
            with self._cond:
                self._busy = False
                self._cond.notify()  # the writer takes what queued meanwhile

    async def commit_async(self, item: PendingJob) -> None:
        """:meth:`commit` for a coroutine on an event loop: ``item`` always goes to the writer thread (an inline
        COMMIT would hold the loop for its fsync), and the coroutine awaits its transaction's end without a thread
        of its own (the writer wakes the loop with ``call_soon_threadsafe``). On the loop, a submission costs one
        thread switch each way (loop to writer, writer to loop), where a request thread costs two more."""
        loop = asyncio.get_running_loop()
        ended: asyncio.Future[None] = loop.create_future()

        def release() -> None:  # on the loop
            if not ended.done():  # the awaiting request may have been cancelled meanwhile: its job is stored anyway
                ended.set_result(None)

        item.on_done = lambda: loop.call_soon_threadsafe(release)
        self._enqueue(item, inline_ok=False)
        await ended

    def _enqueue(self, item: PendingJob, inline_ok: bool) -> bool:
        """Queue ``item`` for the writer thread, or, if ``inline_ok`` and the writer is idle with nobody waiting (and
        no window set), mark the writer busy and return False: the caller then commits ``item`` itself (True: queued). The lock is
        held for that decision and a list append only, never across a transaction."""
        with self._cond:
            if self._stopping:
                raise RuntimeError("the job store is closed")
            if inline_ok and not self._busy and not self._pending and self.window_s <= 0:
                self._busy = True
                return False
            self._pending.append(item)
            self._cond.notify()
            return True

    def stop(self) -> None:
        """Commit what is waiting, then end the thread."""
        with self._cond:
            self._stopping = True
            self._cond.notify()
        self._thread.join(30)

    def _run(self) -> None:
        while True:
            with self._cond:
                while (not self._pending or self._busy) and not self._stopping:
                    self._cond.wait()
                while self._busy:  # stopping: let an inline commit end first
                    self._cond.wait()
                if not self._pending:
                    return
                if self.window_s > 0 and len(self._pending) < self.batch_max and not self._stopping:
                    # wait for more (a window after the first arrival); woken early by nothing: a fixed delay
                    self._cond.wait_for(lambda: len(self._pending) >= self.batch_max, timeout=self.window_s)
                batch = self._pending[: self.batch_max]
                del self._pending[: self.batch_max]
                self._busy = True
            try:
                self._commit_and_release(batch)
            finally:
                with self._cond:
                    self._busy = False

    def _commit_and_release(self, batch: list[PendingJob]) -> None:
        """:meth:`commit_batch`, then release every waiting request, whatever happened."""
        try:
            self.commit_batch(batch)
        except BaseException as exc:  # every waiting request must be released
            log.exception("group commit of %d submissions failed", len(batch))
            for it in batch:
                it.outcome, it.error = None, exc
        finally:
            for it in batch:
                it.done.set()
                if it.on_done is not None:
                    try:
                        it.on_done()
                    except RuntimeError:  # its event loop is closed: nobody waits for it any more
                        pass

    def commit_batch(self, batch: list[PendingJob]) -> None:
        """Store ``batch`` in one transaction and set each item's outcome (on the writer thread; public for the
        tests, which call it with a batch they choose).

        The whole batch is inserted at once, without savepoints (each costs two round trips on PostgreSQL). If
        that fails (a concurrent instance stored one of these client_refs meanwhile, or the database refuses a
        row), the transaction is rolled back, nothing of it stored, and the batch is stored again in a new one,
        job by job, each under its own savepoint: only the bad job fails."""
        t0 = time.perf_counter()
        try:
            if self._driver is not None:
                self._store_sqlite(batch, self._driver)
            else:
                self._store(batch, one_by_one=False)
        except (DBAPIError, sqlite3.Error) as exc:
            why = exc.orig if isinstance(exc, DBAPIError) else exc
            log.warning("group commit of %d submissions: %s; storing them one by one", len(batch), why)
            for it in batch:
                it.outcome = it.error = None
            self._store(batch, one_by_one=True)
        dt_ms = (time.perf_counter() - t0) * 1e3
        for it in batch:
            it.batch_size, it.commit_ms = len(batch), dt_ms

    @staticmethod
    def _resolve(batch: list[PendingJob], known: dict[str, tuple[str, str]]) -> list[PendingJob]:
        """Each item's outcome against the jobs already stored under the batch's client_refs (``known``: ref ->
        (job id, request hash)), earlier items of the batch included; the new jobs to insert."""
        new: list[PendingJob] = []
        for it in batch:
            ref, digest = it.row["client_ref"], it.row["request_hash"]
            if ref in known:  # stored before, or earlier in this batch
                jid, stored = known[ref]
                it.outcome = ("existing" if stored == digest else "conflict", jid)
            else:
                known[ref] = (it.row["id"], digest)
                new.append(it)
        return new

    def _store_sqlite(self, batch: list[PendingJob], sql: _DriverInserts) -> None:
        """:meth:`_store` of a whole batch on SQLite, on the driver's connection: its own BEGIN IMMEDIATE and
        COMMIT, under the database's write lock. Any error rolls back (and the caller stores the batch job by
        job)."""
        with self.db.write_connection() as conn:
            raw = conn.connection.driver_connection  # sqlite3, in autocommit mode: the transaction is ours
            assert isinstance(raw, sqlite3.Connection)
            raw.execute("BEGIN IMMEDIATE")
            try:
                refs = [it.row["client_ref"] for it in batch]
                known = {ref: (jid, digest) for ref, jid, digest in raw.execute(sql.by_refs(len(refs)), refs)}
                new = self._resolve(batch, known)
                if new:
                    raw.executemany(sql.insert_job, [sql.job_values(it.row) for it in new])
                    raw.executemany(
                        sql.insert_transition, [sql.transition_values(self._first_transition(it)) for it in new]
                    )
                raw.execute("COMMIT")
            except BaseException:
                if raw.in_transaction:
                    raw.execute("ROLLBACK")
                raise
        for it in new:
            it.outcome = ("created", it.row["id"])

    def _store(self, batch: list[PendingJob], one_by_one: bool) -> None:
        # a Core connection, not an ORM session: the session's bookkeeping cost more than the batch's statements
        with self.db.write_connection() as conn:
            refs = [it.row["client_ref"] for it in batch]
            known = {ref: (jid, digest) for ref, jid, digest in conn.execute(_BY_REFS, {"refs": refs})}
            new = self._resolve(batch, known)
            if new and not one_by_one:
                self._insert(conn, new)
                for it in new:
                    it.outcome = ("created", it.row["id"])
            elif new:
                for it in new:
                    self._insert_one(conn, it)
                failed = {it.row["id"]: it.error for it in new if it.error is not None}
                for it in batch:  # a resubmission of a job of this batch that failed fails with it
                    if it.outcome is not None and it.outcome[1] in failed and it.outcome[0] != "created":
                        it.outcome, it.error = None, failed[it.outcome[1]]
            conn.commit()

    @staticmethod
    def _first_transition(it: PendingJob) -> dict:
        """The ``job_transitions`` row of a new job: created, queued."""
        return {
            "job_id": it.row["id"],
            "from_state": None,
            "to_state": "queued",
            "at": it.row["created_at"],
            "reason": it.row["reason"],
        }

    @classmethod
    def _insert(cls, conn: Connection, items: list[PendingJob]) -> None:
        """Insert the jobs and their first transition (two executemany statements)."""
        conn.execute(_INSERT_JOB, [it.row for it in items])
        conn.execute(_INSERT_TRANSITION, [cls._first_transition(it) for it in items])

    def _insert_one(self, conn: Connection, it: PendingJob) -> None:
        """One job under its own savepoint; a unique-index conflict resolves to the job stored under its
        client_ref (existing or conflict), any other error fails this job alone."""
        try:
            with conn.begin_nested():
                self._insert(conn, [it])
            it.outcome = ("created", it.row["id"])
        except IntegrityError as exc:
            found = conn.execute(_BY_REFS, {"refs": [it.row["client_ref"]]}).first()
            if found is None:
                it.error = exc
            else:
                it.outcome = ("existing" if found[2] == it.row["request_hash"] else "conflict", found[1])
        except Exception as exc:  # fails this job, not its batch
            it.error = exc


class JobStore:
    """The persistent queue."""

    def __init__(self, db: Database, batch_max: int = 200, batch_window_s: float = 0.0) -> None:
        self.db = db
        self.batch_max = batch_max
        self.batch_window_s = batch_window_s
        # the writer thread of the submissions, started by the first one (a store that never takes submissions,
        # like the scheduler's, has none)
        self._committer: GroupCommitter | None = None
        self._committer_lock = threading.Lock()
        self._closed = False

    # --- submission ------------------------------------------------------------------------------------------
    def submit(self, job: JobCreate, robot_id: str, plan: Plan, created_by: str) -> tuple[JobPublic, bool]:
        """Store a validated job (state queued); (job, True) if created, (existing, False) for a resubmission of
        the same client_ref with the same request; IdempotencyConflictError if the request differs. Returns once
        the transaction that holds the job is committed (see :class:`GroupCommitter`)."""
        out = self.submit_detailed(job, robot_id, plan, created_by)
        return out.job, out.created

    def submit_detailed(self, job: JobCreate, robot_id: str, plan: Plan, created_by: str) -> Submission:
        """:meth:`submit`, with the group commit that stored it (its size and duration)."""
        item = self.pending(job, robot_id, plan, created_by)
        self._committer_now().commit(item)
        kind, job_id = self._outcome(item)
        if kind == "existing":
            return Submission(self.get(job_id), False, item.batch_size, item.commit_ms)
        return Submission(_new_public(item.row, job), True, item.batch_size, item.commit_ms)

    async def submit_detailed_async(self, job: JobCreate, robot_id: str, plan: Plan, created_by: str) -> Submission:
        """:meth:`submit_detailed` for a coroutine on an event loop (the API's submissions): the same outcomes,
        awaited (:meth:`GroupCommitter.commit_async`); a resubmission's stored job is read on the loop's default
        executor, never on the loop."""
        item = self.pending(job, robot_id, plan, created_by)
        await self._committer_now().commit_async(item)
        kind, job_id = self._outcome(item)
        if kind == "existing":
            stored = await asyncio.get_running_loop().run_in_executor(None, self.get, job_id)
            return Submission(stored, False, item.batch_size, item.commit_ms)
        return Submission(_new_public(item.row, job), True, item.batch_size, item.commit_ms)

    def _committer_now(self) -> GroupCommitter:
        """The group-commit writer, started by the first submission."""
        with self._committer_lock:
            if self._closed:
                raise RuntimeError("the job store is closed")
            if self._committer is None:
                self._committer = GroupCommitter(self.db, self.batch_max, self.batch_window_s)
            return self._committer

    @staticmethod
    def _outcome(item: PendingJob) -> tuple[str, str]:
        """A committed item's ("created" | "existing", job id); its error raised, IdempotencyConflictError for a
        client_ref stored with another request."""
        if item.error is not None:
            raise item.error
        assert item.outcome is not None
        kind, job_id = item.outcome
        if kind == "conflict":
            raise IdempotencyConflictError(job_id)
        return kind, job_id

    @staticmethod
    def pending(job: JobCreate, robot_id: str, plan: Plan, created_by: str) -> PendingJob:
        """The submission of a validated job as the writer stores it (its id, time and request hash set here, on
        the request's thread)."""
        now = utcnow()
        return PendingJob(
            row={
                "id": "j" + uuid.uuid4().hex[:15],
                "client_ref": job.client_ref,
                "request_hash": request_hash(job, robot_id),
                "robot_id": robot_id,
                "state": "queued",
                "priority": job.priority,
                "order_key": time.time(),
                "payload_kg": job.payload_kg,
                "request": job.model_dump(mode="json"),
                "plan": plan.to_json(),
                "leg": 0,
                "legs_total": len(plan.legs),
                "reason": "accepted",
                "cancel_requested": False,
                "created_by": created_by,
                "created_at": now,
                "updated_at": now,
            }
        )

    def close(self) -> None:
        """Stop the group-commit writer thread (after the submissions waiting for it)."""
        with self._committer_lock:
            committer, self._committer, self._closed = self._committer, None, True
        if committer is not None:
            committer.stop()

    # --- reading ---------------------------------------------------------------------------------------------
    def get(self, job_id: str) -> JobPublic:
        """One job (JobNotFoundError if none)."""
        with self.db.read_session() as s:
            row = s.get(Job, job_id)
            if row is None:
                raise JobNotFoundError(job_id)
            return to_public(row)

    def list(self, state: str | None = None, robot_id: str | None = None, offset: int = 0, limit: int = 50) -> JobsPage:
        """Jobs newest first, filtered by state and robot."""
        with self.db.gated_read_session() as s:
            q = select(Job)
            if state:
                q = q.where(Job.state == state)
            if robot_id:
                q = q.where(Job.robot_id == robot_id)
            total = s.scalar(select(func.count()).select_from(q.subquery())) or 0
            rows = s.scalars(q.order_by(Job.created_at.desc(), Job.id).offset(offset).limit(limit)).all()
            return JobsPage(items=[to_public(r) for r in rows], total=total, offset=offset, limit=limit)

    def list_json(
        self, state: str | None = None, robot_id: str | None = None, offset: int = 0, limit: int = 50
    ) -> bytes:
        """:meth:`list` rendered as the API's JSON (the bytes of ``JobsPage.model_dump_json()``), read as columns
        and rendered without building the ORM objects and the API's models (a page of 50 cost ~12 ms of CPU that
        way, most of it validating stored values again). One job at a time is encoded (~20 µs each), so no single
        native call holds the interpreter lock for long."""
        with self.db.gated_read_session() as s:
            conn = s.connection()  # Core: rows of columns, none of the ORM's loading
            count, q = _PAGE_STATEMENTS[(bool(state), bool(robot_id))]
            args = {"state": state, "robot_id": robot_id, "offset": offset, "limit": limit}
            total = conn.scalar(count, args) or 0
            rows = conn.execute(q, args).all()
            history: dict[str, list[dict]] = {r[0]: [] for r in rows}
            if rows:
                for jid, t_from, t_to, at, reason in conn.execute(_PAGE_TRANSITIONS, {"ids": list(history)}):
                    history[jid].append({"from_state": t_from, "to_state": t_to, "at": as_utc(at), "reason": reason})
        items = b",".join(pydantic_core.to_json(_page_item(r, history[r[0]])) for r in rows)
        return b'{"items":[' + items + f'],"total":{total},"offset":{offset},"limit":{limit}}}'.encode()

    def export_csv(self, state: str | None = None, robot_id: str | None = None) -> str:
        """The job history as CSV: one row per transition."""
        return "".join(self.export_csv_chunks(state, robot_id))

    def export_csv_chunks(
        self, state: str | None = None, robot_id: str | None = None, page: int = EXPORT_PAGE_JOBS
    ) -> Iterator[str]:
        """The job history as CSV, in chunks of ``page`` jobs' transitions (the header first): each chunk is
        read in its own short read session (:meth:`export_csv_chunk`), so a long export holds neither a snapshot
        nor the read gate for long, and the answer is streamed."""
        yield EXPORT_CSV_HEADER
        after: tuple | None = None
        while True:
            text, after = self.export_csv_chunk(state, robot_id, after, page)
            if after is None:
                return
            yield text

    def export_csv_chunk(
        self, state: str | None, robot_id: str | None, after: tuple | None, page: int = EXPORT_PAGE_JOBS
    ) -> tuple[str, tuple | None]:
        """The CSV rows of the ``page`` jobs that sort after ``after`` ((created_at, id) of the last job sent;
        None: from the first), and the ``after`` of the next chunk (None: no job was left). Jobs in creation
        order, a job's transitions in order; a job created during an export is in it if it sorts after the
        chunks already sent."""
        out = io.StringIO()
        w = csv.writer(out)
        with self.db.gated_read_session() as s:
            q = select(Job.id, Job.created_at)
            if state:
                q = q.where(Job.state == state)
            if robot_id:
                q = q.where(Job.robot_id == robot_id)
            if after is not None:
                q = q.where(tuple_(Job.created_at, Job.id) > tuple_(*after))
            keys = s.execute(q.order_by(Job.created_at, Job.id).limit(page)).all()
            if not keys:
                return "", None
            rows = s.execute(  # the columns of the CSV only, not the jobs' requests and plans
                select(
                    Job.id,
                    Job.client_ref,
                    Job.robot_id,
                    Job.payload_kg,
                    Job.priority,
                    JobTransition.from_state,
                    JobTransition.to_state,
                    JobTransition.at,
                    JobTransition.reason,
                )
                .join(JobTransition, JobTransition.job_id == Job.id)
                .where(Job.id.in_([k[0] for k in keys]))
                .order_by(Job.created_at, Job.id, JobTransition.id)
            )
            for jid, ref, rid, kg, prio, t_from, t_to, at, reason in rows:
                w.writerow([jid, ref, rid, kg, prio, t_from or "", t_to, as_utc(at).isoformat(), reason])
        return out.getvalue(), (keys[-1][1], keys[-1][0])

    # --- queue operations ------------------------------------------------------------------------------------
    def _locked(self, s: Session, job_id: str) -> Job:
        row = s.get(Job, job_id, with_for_update=True)
        if row is None:
            raise JobNotFoundError(job_id)
        return row

    def cancel(self, job_id: str, reason: str) -> JobPublic:
        """Cancel a queued job now; for a dispatched/running one, ask the scheduler to abort it."""
        with self.db.session() as s:
            row = self._locked(s, job_id)
            if row.state == "queued":
                transition(s, row, "cancelled", reason)
            elif row.state in ACTIVE_STATES:
                row.cancel_requested = True
                row.updated_at = utcnow()
            else:
                raise InvalidTransitionError(f"job {job_id} is {row.state}: it cannot be cancelled")
            s.commit()
            return to_public(row)

    def remove(self, job_id: str, reason: str) -> JobPublic:
        """Take a queued job off the queue (cancelled; its history is kept)."""
        with self.db.session() as s:
            row = self._locked(s, job_id)
            if row.state != "queued":
                raise InvalidTransitionError(f"job {job_id} is {row.state}: only queued jobs can be removed")
            transition(s, row, "cancelled", reason)
            s.commit()
            return to_public(row)

    def set_priority(self, job_id: str, priority: int) -> JobPublic:
        """Change the priority of a queued job."""
        with self.db.session() as s:
            row = self._locked(s, job_id)
            if row.state != "queued":
                raise InvalidTransitionError(f"job {job_id} is {row.state}: only a queued job's priority can change")
            row.priority = priority
            row.updated_at = utcnow()
            s.commit()
            return to_public(row)

    def move_to_front(self, job_id: str) -> JobPublic:
        """Make a queued job the next one of its robot (highest priority of the queue, first among equals)."""
        with self.db.session() as s:
            row = self._locked(s, job_id)
            if row.state != "queued":
                raise InvalidTransitionError(f"job {job_id} is {row.state}: only a queued job can be moved")
            q = select(func.max(Job.priority), func.min(Job.order_key)).where(
                Job.robot_id == row.robot_id, Job.state == "queued"
            )
            top, first = s.execute(q).one()
            row.priority = max(top, row.priority)
            row.order_key = min(first, row.order_key) - 1.0
            row.updated_at = utcnow()
            s.commit()
            return to_public(row)

    def queue_order(self, s: Session, robot_id: str) -> list[Job]:
        """Queued jobs of a robot in dispatch order."""
        q = (
            select(Job)
            .where(Job.robot_id == robot_id, Job.state == "queued")
            .order_by(Job.priority.desc(), Job.order_key, Job.id)
        )
        return list(s.scalars(q))

    def queue_ids(self, s: Session, robot_id: str, offset: int = 0, limit: int | None = None) -> list[str]:
        """Ids of a robot's queued jobs in dispatch order, ``offset`` and ``limit`` of them (ids only: a long
        queue's requests and plans are not read)."""
        q = (
            select(Job.id)
            .where(Job.robot_id == robot_id, Job.state == "queued")
            .order_by(Job.priority.desc(), Job.order_key, Job.id)
            .offset(offset)
            .limit(limit)
        )
        return list(s.scalars(q))

    def queue_row(self, s: Session, robot_id: str, lock: bool = False) -> QueueState:
        """The robot's queue switches (created on first use; ``lock``: SELECT ... FOR UPDATE on PostgreSQL, and the
        values read afresh, not those of an earlier read in the same session)."""
        row = s.get(QueueState, robot_id, with_for_update=lock, populate_existing=lock)
        if row is None:
            try:
                with s.begin_nested():  # another instance may create it at the same moment
                    s.add(
                        QueueState(
                            robot_id=robot_id, paused=False, auto_advance=True, advance_credits=0, updated_at=utcnow()
                        )
                    )
            except IntegrityError:
                pass
            row = s.get(QueueState, robot_id, with_for_update=lock, populate_existing=True)
            assert row is not None
        return row

    def ensure_queue_rows(self, robot_ids: list[str]) -> None:
        """Create the queue rows of these robots if missing (at startup)."""
        with self.db.session() as s:
            for rid in robot_ids:
                self.queue_row(s, rid)
            s.commit()

    def queue_state(self, robot_id: str, offset: int = 0, limit: int = QUEUE_PAGE_MAX) -> QueueStatePublic:
        """Switches, a page of the queued ids in order (and how many are queued), the active job, the dispatch
        lease and the hold."""
        with self.db.gated_read_session() as s:
            qs = s.get(QueueState, robot_id)
            active = s.scalar(select(Job.id).where(Job.robot_id == robot_id, Job.state.in_(ACTIVE_STATES)))
            until = as_utc(qs.lease_until) if qs else None
            return QueueStatePublic(
                robot_id=robot_id,
                paused=qs.paused if qs else False,
                auto_advance=qs.auto_advance if qs else True,
                queued=self.queue_ids(s, robot_id, offset, limit),
                queued_total=s.scalar(select(func.count()).where(Job.robot_id == robot_id, Job.state == "queued")) or 0,
                offset=offset,
                limit=limit,
                active=active,
                dispatcher=qs.leader if qs and until and until > utcnow() else None,
                held_by=qs.held_by if qs else None,
                held_reason=qs.held_reason if qs else None,
                held_since=as_utc(qs.held_at) if qs else None,
            )

    def hold(self, s: Session, job: Job, reason: str) -> None:
        """Hold the job's robot's queue (in the caller's transaction): the job ended failed or interrupted. An
        earlier hold stays (the first incident is the one to look at)."""
        qs = self.queue_row(s, job.robot_id, lock=True)
        if qs.held_by is None:
            qs.held_by, qs.held_reason, qs.held_at = job.id, reason, utcnow()
            log.warning("queue of %s held by job %s (%s): waiting for an operator", job.robot_id, job.id, reason)

    def acknowledge(self, robot_id: str, by: str, job_id: str | None = None) -> QueueStatePublic:
        """Release the robot's held queue (an operator has checked the robot and the part). InvalidTransitionError
        if it is not held, or held by another job than ``job_id`` (when given)."""
        with self.db.session() as s:
            qs = self.queue_row(s, robot_id, lock=True)
            if qs.held_by is None:
                raise InvalidTransitionError(f"queue of {robot_id} is not held: nothing to acknowledge")
            if job_id is not None and job_id != qs.held_by:
                raise InvalidTransitionError(f"queue of {robot_id} is held by job {qs.held_by}, not {job_id}")
            log.info("queue of %s: hold by job %s acknowledged by %s", robot_id, qs.held_by, by)
            qs.held_by = qs.held_reason = qs.held_at = None
            qs.updated_at = utcnow()
            s.commit()
        return self.queue_state(robot_id)

    def update_queue(
        self, robot_id: str, paused: bool | None = None, auto_advance: bool | None = None, advance: bool = False
    ) -> QueueStatePublic:
        """Pause/resume dispatching, switch auto-advance, or allow one manual step (``advance``).

        A step is only remembered while auto-advance is off (with it on there is nothing to step: every job is
        dispatched in turn), and switching auto-advance on forgets a pending one; InvalidTransitionError if
        ``advance`` is asked with auto-advance on after the update.
        """
        with self.db.session() as s:
            qs = self.queue_row(s, robot_id, lock=True)
            if paused is not None:
                qs.paused = paused
            if auto_advance is not None:
                qs.auto_advance = auto_advance
            if qs.auto_advance:
                qs.advance_credits = 0
                if advance:
                    raise InvalidTransitionError(
                        f"queue of {robot_id}: advance steps a queue with auto_advance off; auto_advance is on"
                    )
            elif advance:
                qs.advance_credits = 1
            qs.updated_at = utcnow()
            s.commit()
        return self.queue_state(robot_id)

    def requeue(self, job_id: str, reason: str) -> JobPublic:
        """Put a failed or interrupted job back in the queue, to run again from its first motion (an operator's
        decision after checking the robot; never automatic). Its history is kept; it keeps its priority."""
        with self.db.session() as s:
            row = self._locked(s, job_id)
            if row.state not in ("failed", "interrupted"):
                raise InvalidTransitionError(
                    f"job {job_id} is {row.state}: only a failed or interrupted job can be requeued"
                )
            transition(s, row, "queued", reason)
            qs = self.queue_row(s, row.robot_id, lock=True)
            if qs.held_by == row.id:  # requeueing is the operator's decision after checking: it acknowledges
                log.info("queue of %s: hold by job %s released by its requeue (%s)", row.robot_id, row.id, reason)
                qs.held_by = qs.held_reason = qs.held_at = None
            row.leg = 0
            row.cancel_requested = False
            row.started_at = None
            row.finished_at = None
            row.order_key = time.time()
            s.commit()
            return to_public(row)
