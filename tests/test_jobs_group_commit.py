"""Group commit of the submissions (issue 15, item 4) through the real service: ``python -m cspr.jobs api``
(uvicorn) as a subprocess, on a real SQLite file and on a real PostgreSQL server.

The service stores the submissions waiting at one moment in one transaction and answers each only after the
COMMIT that holds its job returned. These tests check what that must keep: every job that got its 201 is in the
database after the service is killed with SIGKILL in the middle of concurrent submissions; a resubmission inside
the same transaction gets the job created in it (200, the same id); a job that conflicts fails alone (409) while
the others of its transaction are stored. No control service runs: the robot is not alive, so every job stays
queued.
"""

from __future__ import annotations

import itertools
import re
import signal
import sys
import tempfile
import threading
import time
from pathlib import Path

import httpx
import pytest
from cspr.jobs.db import Database
from cspr.jobs.security import create_token
from cspr.jobs.store import JobStore
from net_helpers import free_port
from service_procs import Proc, env, small_job

ROBOT = "cogiro-1"
_names = itertools.count()


def children(pid: int) -> set[int]:
    """The processes whose parent is ``pid`` (from /proc)."""
    out = set()
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            out.add(int(stat.parent.name))
    return out


def alive(pid: int) -> bool:
    """Whether ``pid`` runs (a zombie does not)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def start_api(tmp: Path, database_url: str, window_ms: float) -> tuple[Proc, str, dict]:
    """A job service on a free port with its own token; (process, API base URL, auth header)."""
    hport = free_port()
    extra = {
        "CSPR_DATA_DIR": str(tmp),
        "CSPR_API_ZENOH_CONNECT": f"tcp/127.0.0.1:{free_port()}",  # nobody there: the robot is not alive
        "CSPR_API_ROBOTS": ROBOT,
        "CSPR_API_WRITE_RATE_PER_S": "100000",
        "CSPR_API_WRITE_BURST": "100000",
        "CSPR_API_SUBMIT_BATCH_WINDOW_MS": str(window_ms),
    }
    if database_url:
        extra["CSPR_DATABASE_URL"] = database_url
    db = Database(database_url or f"sqlite:///{tmp / 'cspr-jobs.sqlite'}")
    h = {"Authorization": f"Bearer {create_token(db, 'operator', 'gc')}"}
    db.close()
    api = Proc([sys.executable, "-m", "cspr.jobs", "api", "--port", str(hport)], env(**extra), "api-gc")
    api.start()
    api.wait_healthy(f"http://127.0.0.1:{hport}", timeout=60)
    return api, f"http://127.0.0.1:{hport}/api/v1", h


@pytest.fixture(params=["sqlite", "postgresql"])
def database_url(request) -> str:
    if request.param == "sqlite":
        return ""
    return request.getfixturevalue("postgres").create_database(f"gc_{next(_names)}")


def test_every_201_is_on_disk_after_a_kill_during_concurrent_submissions(database_url):
    tmp = Path(tempfile.mkdtemp(prefix="cspr-jobs-gc-"))
    # a short window: 8 clients always share transactions (the default, 0, gathers what waits during a commit)
    api, url, h = start_api(tmp, database_url, window_ms=20)
    answered: dict[str, str] = {}  # client_ref -> job id, for every 201
    failed = 0  # requests cut by the kill (their jobs may or may not be stored: no answer was given)
    lock = threading.Lock()
    stop = threading.Event()

    def client(k: int) -> None:
        nonlocal failed
        with httpx.Client(headers=h, timeout=10) as c:
            for i in itertools.count():
                if stop.is_set():
                    return
                ref = f"kill-{k}-{i}"
                try:
                    r = c.post(f"{url}/jobs", json=small_job(ref))
                except httpx.HTTPError:
                    with lock:
                        failed += 1
                    return
                assert r.status_code == 201, r.text
                with lock:
                    answered[ref] = r.json()["id"]

    threads = [threading.Thread(target=client, args=(k,)) for k in range(8)]
    try:
        for t in threads:
            t.start()
        end = time.monotonic() + 120
        while len(answered) < 120:  # well into the run: many transactions committed, others in flight
            assert time.monotonic() < end and all(t.is_alive() for t in threads), (len(answered), api.tail())
            time.sleep(0.01)
        assert api.p is not None
        workers = children(api.p.pid)  # its read worker processes (and multiprocessing's resource tracker)
        api.stop(signal.SIGKILL)
        stop.set()
        for t in threads:
            t.join(30)
    finally:
        stop.set()
        api.stop()
    # the service's read workers end with it, not waiting for reads forever
    end = time.monotonic() + 30
    while any(alive(w) for w in workers):
        assert time.monotonic() < end, [w for w in workers if alive(w)]
        time.sleep(0.2)
    log = api.log.read_text(errors="replace")
    batches = [int(n) for n in re.findall(r"committed with (\d+) in", log)]
    assert batches and max(batches) > 1, log[-3000:]  # the submissions did share transactions
    db = Database(database_url or f"sqlite:///{tmp / 'cspr-jobs.sqlite'}", run_migrations=False)
    try:
        store = JobStore(db)
        snapshot = dict(answered)
        for ref, jid in snapshot.items():
            job = store.get(jid)  # JobNotFoundError if a 201 was given for a job not committed
            assert job.client_ref == ref and job.state == "queued"
            assert [t.to_state for t in job.transitions] == ["queued"]
        total = store.list(limit=1).total
    finally:
        db.close()
    # a job stored but not answered (cut by the kill) is allowed; one answered but missing is not
    assert len(snapshot) <= total <= len(snapshot) + 8 + failed, (len(snapshot), total, failed)


def test_a_batch_resolves_each_job_alone(database_url):
    """Submissions sent together under a long window land in one transaction: the same request twice is one job
    (201 and 200 with its id), a used client_ref with another request is refused (409) and the rest is stored."""
    tmp = Path(tempfile.mkdtemp(prefix="cspr-jobs-gc-"))
    api, url, h = start_api(tmp, database_url, window_ms=500)
    try:
        first = httpx.post(f"{url}/jobs", json=small_job("one-0"), headers=h, timeout=10)
        assert first.status_code == 201, first.text
        bodies = [
            small_job("one-1"),
            small_job("one-1"),  # the same request again, in the same transaction
            small_job("one-0", payload_kg=31),  # another request under a stored client_ref
            small_job("one-2"),
            small_job("one-3"),
        ]
        answers: list[httpx.Response | None] = [None] * len(bodies)
        go = threading.Barrier(len(bodies))

        def send(i: int) -> None:
            with httpx.Client(headers=h, timeout=10) as c:
                go.wait()
                answers[i] = c.post(f"{url}/jobs", json=bodies[i])

        threads = [threading.Thread(target=send, args=(i,)) for i in range(len(bodies))]
        for t in threads:
            t.start()
        for t in threads:
            t.join(30)
        codes = [a.status_code if a is not None else None for a in answers]
        assert sorted(codes[:2]) == [200, 201] and codes[2:] == [409, 201, 201], [a.text for a in answers if a]
        assert answers[0].json()["id"] == answers[1].json()["id"]
        refused = answers[2].json()["errors"][0]
        refs = {r["reference_key"]: r["reference_value"] for r in refused["error_references"]}
        assert refused["error_type"] == "idempotency_conflict" and refs["job_id"] == first.json()["id"]
        log = api.log.read_text(errors="replace")
        sizes = {
            ref: int(n) for ref, n in re.findall(r"\((one-\d), validated in [0-9.]+ ms, committed with (\d+)", log)
        }
        assert sizes.get("one-1", 0) >= 4 and sizes.get("one-2", 0) >= 4, log[-3000:]  # they shared a transaction
        page = httpx.get(f"{url}/jobs", params={"limit": 10}, headers=h).json()
        assert sorted(j["client_ref"] for j in page["items"]) == ["one-0", "one-1", "one-2", "one-3"]
        stored = {j["client_ref"]: j for j in page["items"]}
        assert stored["one-0"]["payload_kg"] == 30  # the refused request changed nothing
    finally:
        api.stop()
