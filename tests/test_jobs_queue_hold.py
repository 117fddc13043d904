"""A failed or interrupted job holds its robot's queue until an operator acknowledges (issue 12, defect 6).

Regression: after a job was interrupted (a restart during its grip dwell, a control service back from a crash)
the queue carried on by itself within seconds, although the payload may hang half-gripped. Now the job that ends
failed or interrupted holds its robot's queue (``held_by``, ``held_reason``, ``held_since`` in the queue's state);
nothing is dispatched until an operator calls ``POST /robots/{id}/queue/acknowledge`` (an integrator may not) or
requeues that job. A real server with its scheduler, SQLite file and a stand-in control service
(tests/fake_bus.py).
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import httpx
import pytest
from cspr.jobs.app import create_app
from cspr.jobs.db import Database
from cspr.jobs.security import create_token
from cspr.settings import Settings
from fake_bus import FakeBus
from net_helpers import serve_in_thread
from service_procs import small_job

ROBOT = "cogiro-1"


class Served:
    def __init__(self, bus: FakeBus) -> None:
        self.tmp = Path(tempfile.mkdtemp(prefix="cspr-jobs-hold-"))
        self.bus = bus
        settings = Settings(data_dir=self.tmp, api_write_rate_per_s=1000, api_write_burst=1000)
        self.ctx = serve_in_thread(create_app(settings, bus=bus, start_scheduler=True))

    def __enter__(self) -> Served:
        port = self.ctx.__enter__()
        db = Database(f"sqlite:///{self.tmp / 'cspr-jobs.sqlite'}")
        self.op = {"Authorization": f"Bearer {create_token(db, 'operator', 'op-1')}"}
        self.integ = {"Authorization": f"Bearer {create_token(db, 'integrator')}"}
        db.close()
        self.api = f"http://127.0.0.1:{port}/api/v1"
        return self

    def __exit__(self, *exc: object) -> None:
        self.ctx.__exit__(*exc)

    def submit(self, ref: str) -> str:
        r = httpx.post(f"{self.api}/jobs", json=small_job(ref), headers=self.op)
        assert r.status_code == 201, r.text
        return r.json()["id"]

    def job(self, jid: str) -> dict:
        return httpx.get(f"{self.api}/jobs/{jid}", headers=self.op).json()

    def queue(self) -> dict:
        return httpx.get(f"{self.api}/robots/{ROBOT}/queue", headers=self.op).json()

    def wait(self, jid: str, states: set[str], timeout: float = 20.0) -> dict:
        end = time.monotonic() + timeout
        while (job := self.job(jid))["state"] not in states:
            assert time.monotonic() < end, job
            time.sleep(0.05)
        return job


def test_failed_job_holds_the_queue_until_acknowledged():
    # the robot accepts the load and refuses the start: the job fails with the robot's reason
    with Served(FakeBus(accept={"load", "abort", "estop", "pause"})) as sv:
        first = sv.submit("hold-1")
        assert sv.wait(first, {"failed"})["state"] == "failed"
        second = sv.submit("hold-2")
        time.sleep(2.0)  # the scheduler ticks every 50 ms: it would have dispatched within that
        assert sv.job(second)["state"] == "queued"
        q = sv.queue()
        assert q["held_by"] == first and "rejected" in q["held_reason"] and q["held_since"]
        assert q["queued"] == [second] and q["active"] is None
        loads = sv.bus.sent.count("load")
        # an integrator (a plant system) may not release it; an acknowledgement of another job is refused
        r = httpx.post(f"{sv.api}/robots/{ROBOT}/queue/acknowledge", headers=sv.integ)
        assert r.status_code == 403 and "operator" in r.json()["message"]
        r = httpx.post(f"{sv.api}/robots/{ROBOT}/queue/acknowledge", params={"job_id": second}, headers=sv.op)
        assert r.status_code == 409 and first in r.json()["message"]
        assert sv.bus.sent.count("load") == loads and sv.queue()["held_by"] == first
        # the operator has looked: the queue moves on (and the next job fails too, holding it again)
        sv.bus.accept = None  # the robot takes everything now
        r = httpx.post(f"{sv.api}/robots/{ROBOT}/queue/acknowledge", params={"job_id": first}, headers=sv.op)
        assert r.status_code == 200 and r.json()["held_by"] is None, r.text
        assert sv.wait(second, {"running", "dispatched"})["state"] in ("running", "dispatched")
        r = httpx.post(f"{sv.api}/robots/{ROBOT}/queue/acknowledge", headers=sv.op)
        assert r.status_code == 409  # not held


def test_interrupted_job_holds_the_queue_and_its_requeue_releases_it():
    """The robot reports idle with no job while the job runs (its outcome lost): interrupted, and held."""
    with Served(FakeBus()) as sv:
        first = sv.submit("int-1")
        done = sv.wait(first, {"interrupted", "failed", "succeeded"}, timeout=30)
        assert done["state"] == "interrupted", done
        second = sv.submit("int-2")
        time.sleep(2.0)
        assert sv.job(second)["state"] == "queued" and sv.queue()["held_by"] == first
        # requeueing the holding job is the operator's decision after checking: it releases the hold
        r = httpx.post(f"{sv.api}/jobs/{first}/requeue", headers=sv.op)
        assert r.status_code == 200, r.text
        assert r.json()["state"] == "queued" and sv.queue()["held_by"] is None
        # the queue moves on: the second job (ahead of the requeued one) leaves the queue
        assert sv.wait(second, {"dispatched", "running", "interrupted"})["state"] != "queued"


@pytest.mark.parametrize("state", ["cancelled"])
def test_a_cancel_does_not_hold(state):
    with Served(FakeBus()) as sv:
        httpx.patch(f"{sv.api}/robots/{ROBOT}/queue", json={"paused": True}, headers=sv.op)
        jid = sv.submit("cancel-1")
        assert httpx.post(f"{sv.api}/jobs/{jid}/cancel", headers=sv.op).json()["state"] == state
        assert sv.queue()["held_by"] is None
