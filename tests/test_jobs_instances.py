"""Two job-service instances sharing one PostgreSQL database, driving one real control service over Zenoh.

Both serve the API; exactly one (the dispatch lease holder) dispatches the robot's jobs; each job runs once.
When the holder is killed mid-job, the other takes the lease over when it runs out, follows the running job to
its end and goes on with the queue: nothing lost, nothing run twice.
"""

from __future__ import annotations

import signal
import sys
import tempfile
import time
from pathlib import Path

import httpx
import pytest
from cspr.bus.client import BusClient
from cspr.bus.zenoh_config import BusConfig
from cspr.jobs.db import Database
from cspr.jobs.models import QueueState
from cspr.jobs.security import create_token
from net_helpers import free_port
from service_procs import Proc, env, loads_of, small_job

ROBOT = "cogiro-1"
LEASE_S = 5.0  # renewed every second: 4 s of margin for a stall on a loaded machine
DONE = {"succeeded", "failed", "cancelled", "interrupted"}


class Cluster:
    def __init__(self, url: str) -> None:
        self.url_db = url
        self.zport = free_port()
        tmp = Path(tempfile.mkdtemp(prefix="cspr-instances-"))
        self.core = Proc(
            [sys.executable, "-m", "cspr", "core", "--robot-id", ROBOT, "--listen", f"tcp/127.0.0.1:{self.zport}"],
            env(),
            "core",
        )
        self.ports = [free_port(), free_port()]
        self.apis = [
            Proc(
                [sys.executable, "-m", "cspr.jobs", "api", "--port", str(port)],
                env(
                    CSPR_DATA_DIR=str(tmp / f"api{i}"),
                    CSPR_DATABASE_URL=url,
                    CSPR_API_ZENOH_CONNECT=f"tcp/127.0.0.1:{self.zport}",
                    CSPR_API_ROBOTS=ROBOT,
                    CSPR_API_WRITE_RATE_PER_S="1000",
                    CSPR_API_WRITE_BURST="1000",
                    CSPR_API_DISPATCH_LEASE_S=str(LEASE_S),
                ),
                f"api{i}",
            )
            for i, port in enumerate(self.ports)
        ]
        self.urls = [f"http://127.0.0.1:{p}" for p in self.ports]
        self.h: dict[str, str] = {}

    def wait_http(self, i: int) -> None:
        self.apis[i].wait_healthy(self.urls[i], timeout=30.0)

    def leader(self) -> int | None:
        """Index of the instance holding the robot's dispatch lease (from the database), or None."""
        db = Database(self.url_db, run_migrations=False)
        try:
            with db.read_session() as s:
                qs = s.get(QueueState, ROBOT)
                holder = qs.leader if qs else None
        finally:
            db.close()
        for i, api in enumerate(self.apis):
            if holder and api.p and holder.split(":")[1] == str(api.p.pid):
                return i
        return None

    def tails(self) -> str:
        return "\n".join(f"--- api{i}\n{a.tail()}" for i, a in enumerate(self.apis))


@pytest.fixture(scope="module")
def cluster(postgres):
    c = Cluster(postgres.create_database("instances"))
    bus = BusClient(BusConfig(listen=(), connect=(f"tcp/127.0.0.1:{c.zport}",)))
    events: list[dict] = []
    bus.subscribe(ROBOT, "events", events.append)
    c.bus, c.events = bus, events
    try:
        c.core.start()
        end = time.monotonic() + 20
        while ROBOT not in bus.robots(timeout=0.3):
            assert time.monotonic() < end, c.core.tail()
            time.sleep(0.1)
        for api in c.apis:  # both at once: they migrate the empty database together
            api.start()
        for i in range(2):
            c.wait_http(i)
        db = Database(c.url_db, run_migrations=False)
        c.h = {"Authorization": f"Bearer {create_token(db, 'operator', 'instances')}"}
        db.close()
        yield c
    finally:
        for api in c.apis:
            api.stop()
        c.core.stop()
        bus.close()


def get_job(c: Cluster, i: int, job_id: str) -> dict:
    return httpx.get(f"{c.urls[i]}/api/v1/jobs/{job_id}", headers=c.h, timeout=5).json()


def wait_done(c: Cluster, i: int, job_id: str, timeout: float = 60.0) -> dict:
    end = time.monotonic() + timeout
    while True:
        job = get_job(c, i, job_id)
        if job["state"] in DONE:
            return job
        assert time.monotonic() < end, f"job {job_id} stuck in {job['state']}: {job['reason']}\n{c.tails()}"
        time.sleep(0.1)


def test_both_serve_one_dispatches_each_job_runs_once(cluster):
    c = cluster
    end = time.monotonic() + 10
    while c.leader() is None:
        assert time.monotonic() < end, c.tails()
        time.sleep(0.1)
    ids = []
    for k in range(4):  # alternate the instances
        r = httpx.post(f"{c.urls[k % 2]}/api/v1/jobs", json=small_job(f"inst-{k}"), headers=c.h, timeout=10)
        assert r.status_code == 201, r.text
        ids.append(r.json()["id"])
    # a resubmission to the other instance is the same job
    again = httpx.post(f"{c.urls[1]}/api/v1/jobs", json=small_job("inst-0"), headers=c.h, timeout=10)
    assert again.status_code == 200 and again.json()["id"] == ids[0]
    for jid in ids:
        done = wait_done(c, 0, jid)
        assert done["state"] == "succeeded", done["reason"]
        assert [t["to_state"] for t in done["transitions"]] == ["queued", "dispatched", "running", "succeeded"]
        assert loads_of(c, jid) == [f"{jid}.0", f"{jid}.1", f"{jid}.2"]
    # both instances see the same queue
    lists = [httpx.get(f"{u}/api/v1/jobs", params={"limit": 100}, headers=c.h).json() for u in c.urls]
    assert {j["id"] for j in lists[0]["items"]} == {j["id"] for j in lists[1]["items"]} >= set(ids)


def test_holder_killed_mid_job_the_other_takes_over(cluster):
    c = cluster
    lead = c.leader()
    assert lead is not None, c.tails()
    other = 1 - lead
    # a long job submitted to the instance that does NOT dispatch, and one queued behind it
    long = small_job("inst-long", place={"x": -1.2, "y": 0.0, "z": 1.9}, speed_m_s=0.25)
    a = httpx.post(f"{c.urls[other]}/api/v1/jobs", json=long, headers=c.h, timeout=10).json()
    b = httpx.post(f"{c.urls[other]}/api/v1/jobs", json=small_job("inst-next"), headers=c.h, timeout=10).json()
    end = time.monotonic() + 30
    while get_job(c, other, a["id"])["leg"] < 1:  # on the carry leg (about 5 s)
        assert time.monotonic() < end, c.tails()
        time.sleep(0.1)
    time.sleep(0.3)
    c.apis[lead].stop(signal.SIGKILL)  # the dispatching instance crashes
    killed_at = time.monotonic()
    done = wait_done(c, other, a["id"])
    assert done["state"] == "succeeded", done["reason"] + "\n" + c.tails()
    assert [t["to_state"] for t in done["transitions"]] == ["queued", "dispatched", "running", "succeeded"]
    assert loads_of(c, a["id"]) == [f"{a['id']}.0", f"{a['id']}.1", f"{a['id']}.2"]  # no motion twice
    nxt = wait_done(c, other, b["id"])
    assert nxt["state"] == "succeeded", nxt["reason"]
    assert loads_of(c, b["id"]) == [f"{b['id']}.0", f"{b['id']}.1", f"{b['id']}.2"]
    assert c.leader() == other
    took = time.monotonic() - killed_at
    print(f"\ntakeover: the surviving instance finished the killed holder's job and the next one in {took:.1f} s")
    # the killed instance comes back: it serves the API and does not take the lease from the holder
    c.apis[lead].start()
    c.wait_http(lead)
    time.sleep(LEASE_S + 1.0)
    assert c.leader() == other
    assert get_job(c, lead, b["id"])["state"] == "succeeded"
