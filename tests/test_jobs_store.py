"""The persistent queue on both databases it supports: a SQLite file and a real PostgreSQL server.

Migrations, the state machine, idempotent submission under concurrency, queue operations, requeue, the manual
step rule, and the dispatch lease that lets several service instances share one database.
"""

from __future__ import annotations

import asyncio
import datetime as dt
import itertools
import tempfile
import threading
import time
from pathlib import Path

import pytest
from cspr.jobs.capability import planning_robot
from cspr.jobs.db import Database
from cspr.jobs.models import QueueState
from cspr.jobs.planning import plan_job
from cspr.jobs.scheduler import Scheduler
from cspr.jobs.schemas import JobCreate
from cspr.jobs.store import (
    GroupCommitter,
    IdempotencyConflictError,
    InvalidTransitionError,
    JobStore,
    transition,
)
from fake_bus import FakeBus
from sqlalchemy import inspect

ROBOT = "cogiro-1"
_names = itertools.count()


@pytest.fixture(params=["sqlite", "postgresql"])
def db(request):
    if request.param == "sqlite":
        url = f"sqlite:///{Path(tempfile.mkdtemp(prefix='cspr-store-')) / 'jobs.sqlite'}"
    else:
        url = request.getfixturevalue("postgres").create_database(f"store_{next(_names)}")
    database = Database(url)
    yield database
    database.close()


@pytest.fixture(scope="module")
def plan():
    return plan_job(planning_robot("cogiro"), job("plan"))


def job(ref: str, **kw) -> JobCreate:
    body = {
        "client_ref": ref,
        "pick": {"x": 0.1, "y": 0.0, "z": 1.9},
        "place": {"x": -0.1, "y": 0.0, "z": 1.9},
        "payload_kg": 10,
    }
    body.update(kw)
    return JobCreate.model_validate(body)


def _as(db, store: JobStore, job_id: str, *states: str, leg: int | None = None, reason: str = "test") -> None:
    """Take a job through ``states`` as the dispatcher would; the last one on leg ``leg`` with ``reason``."""
    with db.session() as s:
        row = store._locked(s, job_id)
        for i, st in enumerate(states):
            last = i == len(states) - 1
            if last and leg is not None:
                row.leg = leg
            transition(s, row, st, reason if last else "test")
        s.commit()


def test_migrations_create_the_schema(db):
    insp = inspect(db.engine)
    assert {"jobs", "job_transitions", "api_tokens", "queue_state", "alembic_version"} <= set(insp.get_table_names())
    assert {"leader", "lease_until"} <= {c["name"] for c in insp.get_columns("queue_state")}
    Database(db.url).close()  # migrating again is a no-op


def test_submit_is_idempotent_and_durable(db, plan):
    store = JobStore(db)
    a, created = store.submit(job("s-1"), ROBOT, plan, "t")
    assert created and a.state == "queued" and [t.to_state for t in a.transitions] == ["queued"]
    b, created = store.submit(job("s-1", priority=5), ROBOT, plan, "t")  # priority is not part of the identity
    assert not created and b.id == a.id
    with pytest.raises(IdempotencyConflictError):
        store.submit(job("s-1", payload_kg=11), ROBOT, plan, "t")
    # another connection (a new Database object) sees it: it is committed
    other = Database(db.url, run_migrations=False)
    assert JobStore(other).get(a.id).client_ref == "s-1"
    other.close()


def test_concurrent_submissions_nothing_lost_or_duplicated(db, plan):
    store = JobStore(db)
    results: list[tuple[str, bool]] = []
    lock = threading.Lock()

    def submit(i: int) -> None:
        out, created = store.submit(job(f"c-{i % 20}"), ROBOT, plan, "t")  # every ref twice or thrice
        with lock:
            results.append((out.id, created))

    threads = [threading.Thread(target=submit, args=(i,)) for i in range(50)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(results) == 50
    assert sum(created for _, created in results) == 20
    assert len({jid for jid, _ in results}) == 20
    assert store.list(state="queued", limit=500).total == 20


def test_group_commit_resolves_each_job_of_a_batch_alone(db, plan):
    """One transaction for a whole batch: a resubmission inside the batch gets the job created earlier in it, a
    reused client_ref with another request conflicts (with a job stored before, and with one of the same batch),
    and a row the database refuses fails alone while the others are stored."""
    store = JobStore(db)
    before = store.submit(job("b-0"), ROBOT, plan, "t")[0]
    items = [
        store.pending(job("b-1"), ROBOT, plan, "t"),
        store.pending(job("b-1", priority=4), ROBOT, plan, "t"),  # the same request (priority is not identity)
        store.pending(job("b-0", payload_kg=11), ROBOT, plan, "t"),  # conflicts with the job stored before
        store.pending(job("b-2"), ROBOT, plan, "t"),
        store.pending(job("b-2", payload_kg=12), ROBOT, plan, "t"),  # conflicts with b-2 of this batch
        store.pending(job("b-3"), ROBOT, plan, "t"),
        store.pending(job("b-0"), ROBOT, plan, "t"),  # a resubmission of the job stored before
    ]
    items[5].row["legs_total"] = None  # NOT NULL: the database refuses this row alone
    GroupCommitter(db).commit_batch(items)
    kinds = [it.outcome[0] if it.outcome else type(it.error).__name__ for it in items]
    assert kinds == ["created", "existing", "conflict", "created", "conflict", "IntegrityError", "existing"]
    assert items[1].outcome[1] == items[0].row["id"]
    assert items[2].outcome[1] == before.id and items[6].outcome[1] == before.id
    assert items[4].outcome[1] == items[3].row["id"]
    assert all(it.batch_size == 7 for it in items)
    # what is on disk: seen from another connection
    other = Database(db.url, run_migrations=False)
    page = JobStore(other).list(limit=500)
    other.close()
    assert sorted(j.client_ref for j in page.items) == ["b-0", "b-1", "b-2"]
    stored = {j.client_ref: j for j in page.items}
    assert stored["b-1"].id == items[0].row["id"] and stored["b-2"].payload_kg == 10
    assert [t.to_state for t in stored["b-2"].transitions] == ["queued"]


def test_group_commit_gathers_concurrent_submissions(db, plan):
    """Concurrent submissions share transactions (a window makes the batch certain here) and every caller gets
    its own answer after the commit: the 201s' jobs are all readable from another connection."""
    store = JobStore(db, batch_window_s=0.3)
    out: list = []
    lock = threading.Lock()

    def submit(i: int) -> None:
        try:
            res = store.submit_detailed(job(f"w-{i % 12}", payload_kg=10 + (i == 13)), ROBOT, plan, "t")
        except IdempotencyConflictError as exc:
            res = exc
        with lock:
            out.append((i, res))

    threads = [threading.Thread(target=submit, args=(i,)) for i in range(16)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    store.close()
    conflicts = [i for i, r in out if isinstance(r, IdempotencyConflictError)]
    assert conflicts == [13] or conflicts == [1]  # w-1 twice with two requests: the second to arrive conflicts
    subs = [r for _, r in out if not isinstance(r, IdempotencyConflictError)]
    assert sum(r.created for r in subs) == 12 and len({r.job.id for r in subs}) == 12
    assert max(r.batch_size for r in subs) > 1  # shared transactions
    other = Database(db.url, run_migrations=False)
    assert {JobStore(other).get(r.job.id).client_ref for r in subs} == {f"w-{k}" for k in range(12)}
    other.close()


def test_submissions_awaited_on_an_event_loop_get_the_same_outcomes(db, plan):
    """:meth:`JobStore.submit_detailed_async`, the API's path: concurrent coroutines share transactions and each
    gets its own outcome once its COMMIT returned (created; the same job for a resubmission; a conflict for
    another request under a used client_ref). A coroutine cancelled while it waits loses nothing: its job is
    stored all the same."""
    store = JobStore(db, batch_window_s=0.2)

    async def one(i: int) -> object:
        try:
            return await store.submit_detailed_async(job(f"a-{i % 6}", payload_kg=10 + (i == 7)), ROBOT, plan, "t")
        except IdempotencyConflictError as exc:
            return exc

    async def run() -> list:
        results = await asyncio.gather(*(one(i) for i in range(10)))
        waiting = asyncio.ensure_future(store.submit_detailed_async(job("a-cancelled"), ROBOT, plan, "t"))
        await asyncio.sleep(0.05)  # in the writer's window
        waiting.cancel()
        with pytest.raises(asyncio.CancelledError):
            await waiting
        return results

    out = asyncio.run(run())
    store.close()  # commits what still waits
    assert isinstance(out[7], IdempotencyConflictError) and out[7].job_id == out[1].job.id
    assert [r.created for i, r in enumerate(out) if i != 7] == [True] * 6 + [False] * 3
    assert [out[i].job.id for i in (6, 8, 9)] == [out[i].job.id for i in (0, 2, 3)]
    assert out[6].job.model_dump() == out[0].job.model_dump()  # the stored job, read back
    assert max(r.batch_size for i, r in enumerate(out) if i != 7) > 1
    other = Database(db.url, run_migrations=False)
    page = JobStore(other).list(limit=50)
    assert {j.client_ref for j in page.items} == {f"a-{k}" for k in range(6)} | {"a-cancelled"}
    other.close()


def test_queue_operations_and_state_machine(db, plan):
    store = JobStore(db)
    a = store.submit(job("q-a"), ROBOT, plan, "t")[0]
    b = store.submit(job("q-b"), ROBOT, plan, "t")[0]
    c = store.submit(job("q-c", priority=3), ROBOT, plan, "t")[0]
    assert store.queue_state(ROBOT).queued == [c.id, a.id, b.id]  # priority, then age
    store.move_to_front(b.id)
    assert store.queue_state(ROBOT).queued == [b.id, c.id, a.id]
    store.set_priority(a.id, 9)
    assert store.queue_state(ROBOT).queued[0] == a.id
    assert store.remove(c.id, "operator").state == "cancelled"
    with pytest.raises(InvalidTransitionError):
        store.remove(c.id, "again")
    with pytest.raises(InvalidTransitionError):
        store.requeue(a.id, "not failed")
    # run a to a failure, then requeue it: back in the queue from its first motion, history kept
    _as(db, store, a.id, "dispatched", "running", "failed", leg=1, reason="fault on leg 1")
    r = store.requeue(a.id, "operator requeued after inspection")
    assert r.state == "queued" and r.leg == 0 and r.finished_at is None
    assert [t.to_state for t in r.transitions] == ["queued", "dispatched", "running", "failed", "queued"]
    assert r.transitions[-1].reason == "operator requeued after inspection"
    assert store.queue_state(ROBOT).queued == [a.id, b.id]  # requeued with its priority (9)


def test_manual_step_only_without_auto_advance(db):
    store = JobStore(db)
    with pytest.raises(InvalidTransitionError, match="auto_advance is on"):
        store.update_queue(ROBOT, advance=True)
    store.update_queue(ROBOT, auto_advance=False, advance=True)
    with db.session() as s:
        assert s.get(QueueState, ROBOT).advance_credits == 1
    store.update_queue(ROBOT, auto_advance=True)  # switching it on forgets the pending step
    with db.session() as s:
        assert s.get(QueueState, ROBOT).advance_credits == 0
    assert store.queue_state("cogiro-unknown").auto_advance  # an unused robot reads as the defaults


def look(sched: Scheduler) -> bool:
    """The scheduler looks at its robot's lease now (not at its next renewal time)."""
    track = sched.robots[ROBOT]
    track.renew_at = 0.0
    return sched._hold_lease(track)


def test_dispatch_lease_one_holder_and_takeover(db):
    one = Scheduler(db, FakeBus(silent={ROBOT}), [ROBOT], lease_s=2.0)
    two = Scheduler(Database(db.url, run_migrations=False), FakeBus(silent={ROBOT}), [ROBOT], lease_s=2.0)
    assert look(one) and not look(two)
    assert one.leads(ROBOT) and not two.leads(ROBOT)
    with db.session() as s:
        qs = s.get(QueueState, ROBOT)
        assert qs.leader == one.instance_id and qs.lease_until is not None
    # the holder renews; the other still cannot take it
    assert look(one) and not look(two)
    # a clean stop releases it at once
    one._release_leases()
    assert not one.leads(ROBOT) and look(two) and two.leads(ROBOT)
    assert not two.robots[ROBOT].reconciled  # a new holder reconciles the active job first
    # a dead holder's lease runs out: pretend the lease ended a second ago
    expire_lease(db)
    assert look(one) and one.leads(ROBOT)
    assert not look(two) and not two.leads(ROBOT)
    two.db.close()


def expire_lease(db) -> None:
    with db.session() as s:
        qs = s.get(QueueState, ROBOT, with_for_update=True)
        qs.lease_until = dt.datetime.now(dt.UTC) - dt.timedelta(seconds=1)
        s.commit()


def test_a_holder_whose_lease_was_taken_does_nothing(db, plan):
    """The fence: a stalled holder that still believes it leads (cached) sends no command and writes no job."""
    store = JobStore(db)
    job_a = store.submit(job("fence-a"), ROBOT, plan, "t")[0]
    bus_a, bus_b = FakeBus(), FakeBus()
    a = Scheduler(db, bus_a, [ROBOT], lease_s=2.0)
    b = Scheduler(Database(db.url, run_migrations=False), bus_b, [ROBOT], lease_s=2.0)
    assert look(a)
    a.robots[ROBOT].reconciled = True
    expire_lease(db)  # a stalls past its lease ...
    assert look(b)  # ... b takes over
    store.update_queue(ROBOT, paused=True)  # (b must not dispatch either in this test)
    a.robots[ROBOT].renew_at = 1e12  # a still believes it holds the lease
    store.update_queue(ROBOT, paused=False)
    a._tick(a.robots[ROBOT])
    assert bus_a.sent == [] and not a.leads(ROBOT)
    assert store.get(job_a.id).state == "queued"
    b.db.close()


def test_dispatch_loses_to_a_cancel_made_meanwhile(db, plan):
    """A cancel committed after the scheduler read the queue wins: a cancelled job is never dispatched."""
    store = JobStore(db)
    victim = store.submit(job("race-victim"), ROBOT, plan, "t")[0]
    cancelled: list[threading.Thread] = []

    def cancel_now() -> None:  # another API request, on its own connection
        if not cancelled:
            t = threading.Thread(target=lambda: JobStore(other).cancel(victim.id, "operator"))
            t.start()
            cancelled.append(t)
            t.join(timeout=0.5)  # PostgreSQL: commits at once; SQLite: waits for the scheduler's write lock

    other = Database(db.url, run_migrations=False)
    bus = FakeBus()
    sched = Scheduler(db, bus, [ROBOT], lease_s=5.0)
    read_queue = sched.store.queue_ids

    def queue_ids_then_cancel(session, robot_id, offset=0, limit=None):  # the cancel lands just after the read
        order = read_queue(session, robot_id, offset, limit)
        cancel_now()
        return order

    sched.store.queue_ids = queue_ids_then_cancel
    assert look(sched)
    sched.robots[ROBOT].reconciled = True
    sched.robots[ROBOT].mode = "idle"
    sched._tick(sched.robots[ROBOT])
    cancelled[0].join(timeout=15)
    final = store.get(victim.id)
    states = [t.to_state for t in final.transitions]
    # never "cancelled" followed by anything: either not dispatched at all, or dispatched then cancel requested
    assert "cancelled" not in states or states[-1] == "cancelled", states
    assert states.count("cancelled") <= 1
    if states == ["queued", "cancelled"]:
        assert bus.sent == []  # nothing was sent for it
    other.close()


def test_stop_releases_the_lease_and_takes_none_after(db):
    sched = Scheduler(db, FakeBus(silent={ROBOT}), [ROBOT], lease_s=5.0)
    sched.start()
    end = time.monotonic() + 10
    while not sched.leads(ROBOT):
        assert time.monotonic() < end
        time.sleep(0.02)
    sched.stop()
    with db.session() as s:
        assert s.get(QueueState, ROBOT).leader is None
    assert not look(sched)


def test_dispatch_lease_race(db):
    """Ten instances race for a free lease at the same moment: exactly one wins."""
    dbs = [Database(db.url, run_migrations=False) for _ in range(10)]
    scheds = [Scheduler(d, FakeBus(silent={ROBOT}), [ROBOT], lease_s=5.0) for d in dbs]
    wins: list[bool] = [False] * 10
    barrier = threading.Barrier(10)

    def race(i: int) -> None:
        barrier.wait()
        wins[i] = scheds[i]._hold_lease(scheds[i].robots[ROBOT])

    threads = [threading.Thread(target=race, args=(i,)) for i in range(10)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert sum(wins) == 1
    for d in dbs:
        d.close()


def test_reconcile_takes_a_leg_completed_unseen(db, plan):
    """A new holder finds the robot idle at the end of the job's current leg: the next leg follows (not re-run)."""
    store = JobStore(db)
    j = store.submit(job("unseen"), ROBOT, plan, "t")[0]
    _as(db, store, j.id, "dispatched", "running")  # leg 0 was started by the previous holder
    bus = FakeBus(job_id=f"{j.id}.0", progress=1.0)
    sched = Scheduler(db, bus, [ROBOT], lease_s=5.0)
    assert look(sched)
    sched._tick(sched.robots[ROBOT])  # reconciles
    assert store.get(j.id).leg == 1 and store.get(j.id).state == "running"
    end = time.monotonic() + 5
    while "start" not in bus.sent:  # after the dwell, leg 1 is loaded and started
        assert time.monotonic() < end, bus.sent
        sched._tick(sched.robots[ROBOT])
        time.sleep(0.02)
    assert bus.sent == ["load", "start"] and bus.bodies[0]["job_id"] == f"{j.id}.1"


def test_reconcile_does_not_take_an_old_run_for_this_one(db, plan):
    """A requeued job reuses its bus job ids: the robot idle at the end of the PREVIOUS run's leg 0, with the job
    only dispatched in this run, is not taken as leg 0 done: the job is interrupted, nothing is sent."""
    store = JobStore(db)
    j = store.submit(job("old-run"), ROBOT, plan, "t")[0]
    _as(db, store, j.id, "dispatched", "running", "failed")
    store.requeue(j.id, "operator")
    _as(db, store, j.id, "dispatched")  # the previous holder died before its load
    bus = FakeBus(job_id=f"{j.id}.0", progress=1.0)
    sched = Scheduler(db, bus, [ROBOT], lease_s=5.0)
    assert look(sched)
    sched._tick(sched.robots[ROBOT])
    assert store.get(j.id).state == "interrupted" and bus.sent == []


def test_polling_the_robot_holds_no_lock(db, plan):
    """The scheduler asks the robot's state outside its transaction: a queue write of another connection commits
    while the poll is in progress (it would wait for the tick's commit if the poll held the lock)."""
    other = Database(db.url, run_migrations=False)
    committed_during_poll: list[bool] = []

    def write_meanwhile() -> None:
        if committed_during_poll:
            return
        t = threading.Thread(target=lambda: JobStore(other).update_queue(ROBOT, paused=False))
        t.start()
        t.join(timeout=3.0)  # a guard: it commits at once unless something holds the lock
        committed_during_poll.append(not t.is_alive())
        t.join()

    sched = Scheduler(db, FakeBus(on_state=write_meanwhile), [ROBOT], lease_s=5.0)
    assert look(sched)
    sched._tick(sched.robots[ROBOT])  # not reconciled yet: a forced poll
    assert committed_during_poll == [True]
    other.close()


def test_a_paused_robots_ticks_open_no_write_transaction_and_a_resume_is_seen_by_the_next(db, plan):
    """A paused queue with no active job: the tick reads the queue's switches on a read connection and opens no
    write transaction (a paused robot's 20 ticks a second would otherwise take the write lock from the
    submissions' commits); nothing is dispatched meanwhile, and the tick after a resume dispatches the job."""
    store = JobStore(db)
    j = store.submit(job("idle-tick"), ROBOT, plan, "t")[0]
    store.update_queue(ROBOT, paused=True)
    bus = FakeBus()
    sched = Scheduler(db, bus, [ROBOT], lease_s=30.0)
    assert look(sched)
    track = sched.robots[ROBOT]
    sched._tick(track)  # reconciles: a write transaction
    assert track.reconciled
    opened: list[int] = []
    real_session = db.session

    def counted_session(*a, **kw):
        opened.append(1)
        return real_session(*a, **kw)

    db.session = counted_session  # type: ignore[method-assign]
    for _ in range(10):
        sched._tick(track)
    assert opened == [] and bus.sent == [] and store.get(j.id).state == "queued"
    store.update_queue(ROBOT, paused=False)
    opened.clear()
    sched._tick(track)
    assert opened and bus.sent == ["load", "start"] and store.get(j.id).state == "running"


def test_a_page_rendered_from_columns_is_pydantics_rendering_byte_for_byte(db, plan):
    """``list_json`` (the API's page of jobs, read as columns and rendered without the API's models) gives exactly
    the bytes of ``JobsPage.model_dump_json()`` of the same page, for jobs in every shape: several transitions,
    start and finish times, a changed priority, a robot named in the request, a cancelled job, and a row whose
    stored request has an older shape (a field missing, rendered with its default as the model would)."""
    from cspr.jobs.models import Job
    from sqlalchemy import update

    store = JobStore(db)
    a = store.submit(job("pg-a", speed_m_s=0.25, dwell_s=1.5), ROBOT, plan, "tester")[0]
    b = store.submit(
        job("pg-b", robot_id=ROBOT, priority=-4, pick={"x": 0.1, "y": 0, "z": 1.9, "rz": -12.5}), ROBOT, plan, "t"
    )[0]
    c = store.submit(job("pg-c", payload_kg=0), ROBOT, plan, "t")[0]
    d = store.submit(job("pg-d"), ROBOT, plan, "t")[0]
    _as(db, store, a.id, "dispatched", "running", "succeeded", leg=2, reason="done: ünïcode reason")
    store.set_priority(b.id, 7)
    store.cancel(c.id, "cancelled by someone")
    old = d.request.model_dump(mode="json")
    del old["retreat_height_m"], old["place"]["rx"]  # a row stored by an older schema: defaults fill them
    with db.session() as s:
        s.execute(update(Job).where(Job.id == d.id).values(request=old))
        s.commit()
    for state, robot_id, offset, limit in [
        (None, None, 0, 50),
        (None, None, 1, 2),
        ("queued", ROBOT, 0, 10),
        ("succeeded", None, 0, 5),
        ("running", None, 0, 5),
        (None, "another-robot", 0, 5),
    ]:
        expected = store.list(state, robot_id, offset, limit).model_dump_json().encode()
        assert store.list_json(state, robot_id, offset, limit) == expected, (state, robot_id, offset, limit)
    page = store.list()
    assert [j.id for j in page.items] == [d.id, c.id, b.id, a.id] and page.total == 4
    assert page.items[0].request.retreat_height_m == 0.3  # the old row's default, in both renderings


def test_the_sqlite_driver_path_stores_the_rows_the_core_statements_store(tmp_path, plan):
    """On SQLite the group commit writes through the driver itself (its statements' values bound by the columns'
    own SQLAlchemy bind processors): the rows it stores are, column for column, those of the Core statements it
    replaces (the JSON text, the stored times' format, the booleans)."""
    import sqlite3

    db = Database(f"sqlite:///{tmp_path / 'jobs.sqlite'}")
    try:
        committer = GroupCommitter(db)
        try:
            a = JobStore.pending(
                job("drv-a", priority=5, pick={"x": 0.1, "y": 0, "z": 1.9, "rz": 33.3}), ROBOT, plan, "t"
            )
            b = JobStore.pending(
                job("drv-b", priority=5, pick={"x": 0.1, "y": 0, "z": 1.9, "rz": 33.3}), ROBOT, plan, "t"
            )
            for key in ("created_at", "updated_at", "order_key"):
                b.row[key] = a.row[key]
            committer._store_sqlite([a], committer._driver)
            committer._store([b], one_by_one=False)
            assert a.outcome == ("created", a.row["id"]) and b.outcome == ("created", b.row["id"])
        finally:
            committer.stop()
    finally:
        db.close()
    con = sqlite3.connect(tmp_path / "jobs.sqlite")
    con.row_factory = sqlite3.Row
    rows = {r["client_ref"]: dict(r) for r in con.execute("SELECT * FROM jobs")}
    trans = {r["job_id"]: dict(r) for r in con.execute("SELECT * FROM job_transitions")}
    con.close()
    ra, rb = rows["drv-a"], rows["drv-b"]
    differ = {k for k in ra if ra[k] != rb[k]}
    assert differ == {"id", "client_ref", "request_hash", "request"}, differ
    assert ra["request"].replace("drv-a", "drv-b") == rb["request"]
    ta, tb = trans[ra["id"]], trans[rb["id"]]
    assert {k for k in ta if ta[k] != tb[k]} == {"id", "job_id"}, (ta, tb)
    store = JobStore(Database(f"sqlite:///{tmp_path / 'jobs.sqlite'}"))
    assert store.get(ra["id"]).model_dump(exclude={"id", "client_ref", "request"}) == store.get(rb["id"]).model_dump(
        exclude={"id", "client_ref", "request"}
    )
    store.db.close()
