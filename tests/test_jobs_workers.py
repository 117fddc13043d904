"""Several worker processes of one job service (``cspr api --workers N``, ``CSPR_API_WORKERS``) on one SQLite file
(issue 15, item 4), and the writers' lock they take turns on.

Each worker is a job-service instance of its own (group commit, read workers, scheduler) on the one port; on
SQLite their writers take turns through :class:`cspr.jobs.db.WriteLock` (an ``flock`` beside the database) rather
than SQLite's polling busy handler. These tests run the real service as a subprocess: concurrent submissions all
get their 201 and are stored once, both workers answer, exactly one holds the robot's dispatch lease, and a
supervisor killed with SIGKILL takes its workers (and their read workers) with it. No control service runs: the
robot is not alive, so every job stays queued.
"""

from __future__ import annotations

import signal
import sys
import tempfile
import threading
import time
from pathlib import Path

import httpx
from cspr.jobs.db import Database
from cspr.jobs.security import create_token
from cspr.jobs.store import JobStore
from net_helpers import free_port
from service_procs import Proc, env, small_job
from test_jobs_group_commit import alive, children

ROBOT = "cogiro-1"


def test_the_write_lock_excludes_another_database_object_on_the_same_file(tmp_path):
    """Two Database objects on one file hold two lock-file descriptors, as two processes do: a writer of one waits
    while the other writes, and goes on the moment it has finished."""
    url = f"sqlite:///{tmp_path / 'jobs.sqlite'}"
    a, b = Database(url), Database(url)
    try:
        held = threading.Event()
        release = threading.Event()
        waited: list[float] = []

        def holder() -> None:
            with a.session() as s:
                s.connection()  # BEGIN IMMEDIATE: the transaction holds SQLite's write lock too
                held.set()
                release.wait(10)
                s.commit()

        def writer() -> None:
            t0 = time.monotonic()
            with b.session() as s:
                waited.append(time.monotonic() - t0)
                s.commit()

        th = threading.Thread(target=holder)
        th.start()
        assert held.wait(10)
        tw = threading.Thread(target=writer)
        tw.start()
        time.sleep(0.3)
        assert not waited, "the second writer did not wait for the first"
        release.set()
        th.join(10)
        tw.join(10)
        assert len(waited) == 1 and 0.3 <= waited[0] < 2.0, waited
        assert (tmp_path / "jobs.sqlite.writelock").exists()
    finally:
        a.close()
        b.close()


def descendants(pid: int) -> set[int]:
    """Every process under ``pid``."""
    out = set()
    for c in children(pid):
        out |= {c} | descendants(c)
    return out


def test_two_workers_serve_one_port_store_every_job_once_and_end_with_their_supervisor():
    tmp = Path(tempfile.mkdtemp(prefix="cspr-jobs-workers-"))
    hport = free_port()
    db = Database(f"sqlite:///{tmp / 'cspr-jobs.sqlite'}")
    h = {"Authorization": f"Bearer {create_token(db, 'operator', 'workers')}"}
    db.close()
    api = Proc(
        [sys.executable, "-m", "cspr.jobs", "api", "--port", str(hport), "--workers", "2"],
        env(
            CSPR_DATA_DIR=str(tmp),
            CSPR_API_ZENOH_CONNECT=f"tcp/127.0.0.1:{free_port()}",  # nobody there: the robot is not alive
            CSPR_API_ROBOTS=ROBOT,
            CSPR_API_WRITE_RATE_PER_S="100000",
            CSPR_API_WRITE_BURST="100000",
            CSPR_API_READ_PROCESSES="1",
        ),
        "api-workers",
    )
    api.start()
    url = f"http://127.0.0.1:{hport}/api/v1"
    try:
        api.wait_healthy(f"http://127.0.0.1:{hport}", timeout=90)
        # both workers up: each logs its start-up; one of them takes the robot's dispatch lease
        end = time.monotonic() + 60
        while api.log.read_text(errors="replace").count("job service up") < 2:
            assert time.monotonic() < end, api.tail()
            time.sleep(0.2)
        answers: dict[str, tuple[int, str]] = {}
        lock = threading.Lock()

        def client(k: int) -> None:
            for i in range(25):  # a new connection each: the kernel hands them to either worker
                ref = f"w-{k}-{i}"
                r = httpx.post(f"{url}/jobs", json=small_job(ref), headers=h, timeout=30)
                with lock:
                    answers[ref] = (r.status_code, r.json().get("id", r.text))

        threads = [threading.Thread(target=client, args=(k,)) for k in range(8)]
        for t in threads:
            t.start()
        for t in threads:
            t.join(120)
        assert len(answers) == 200 and {c for c, _ in answers.values()} == {201}, answers
        # both workers answer, and exactly one of them dispatches the robot (the same one for all)
        seen_here, dispatchers = set(), set()
        end = time.monotonic() + 30
        while len(seen_here) < 2:
            q = httpx.get(f"{url}/robots/{ROBOT}/queue", headers=h, timeout=10).json()
            seen_here.add(q["dispatching_here"])
            dispatchers.add(q["dispatcher"])
            assert time.monotonic() < end, (seen_here, dispatchers)
        assert len(dispatchers) == 1 and None not in dispatchers, dispatchers
        assert q["queued_total"] == 200
        # a resubmission through either worker is the same job
        ref, (_, jid) = next(iter(answers.items()))
        for _ in range(4):
            r = httpx.post(f"{url}/jobs", json=small_job(ref), headers=h, timeout=30)
            assert r.status_code == 200 and r.json()["id"] == jid, r.text
        assert api.p is not None
        under = descendants(api.p.pid)  # the 2 workers, their read workers, multiprocessing's trackers
        assert len(under) >= 4, under
        api.stop(signal.SIGKILL)  # the supervisor alone: its workers must not go on serving the port
    finally:
        api.stop()
    end = time.monotonic() + 30
    while any(alive(p) for p in under):
        assert time.monotonic() < end, ([p for p in under if alive(p)], api.tail())
        time.sleep(0.2)
    db = Database(f"sqlite:///{tmp / 'cspr-jobs.sqlite'}", run_migrations=False)
    try:
        store = JobStore(db)
        assert store.list(limit=1).total == 200
        for ref, (_, jid) in answers.items():
            assert store.get(jid).client_ref == ref
    finally:
        db.close()
