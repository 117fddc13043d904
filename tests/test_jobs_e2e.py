"""End to end: a real control service (``cspr core`` over Zenoh) and a real job service (uvicorn subprocess).

A job runs to success on the simulated robot; cancel while queued and while running; 50 concurrent clients;
idempotent resubmission; a restart of the job service mid-job (the job is followed again, not run twice).
"""

from __future__ import annotations

import signal
import sys
import tempfile
import threading
import time
from pathlib import Path

import httpx
import pytest
from cspr.bus.client import BusClient
from cspr.bus.zenoh_config import BusConfig
from cspr.jobs.db import Database
from cspr.jobs.security import create_token
from net_helpers import free_port
from service_procs import Proc, env, loads_of, small_job

ROBOT = "cogiro-1"


class Stack:
    """A core, a job service and tokens, on free ports, with a temporary SQLite database."""

    def __init__(self, tmp: Path) -> None:
        self.zport = free_port()
        self.hport = free_port()
        self.tmp = tmp
        self.core = Proc(
            [sys.executable, "-m", "cspr", "core", "--robot-id", ROBOT, "--listen", f"tcp/127.0.0.1:{self.zport}"],
            env(),
            "core",
        )
        self.api_env = env(
            CSPR_DATA_DIR=str(tmp),
            CSPR_API_ZENOH_CONNECT=f"tcp/127.0.0.1:{self.zport}",
            CSPR_API_ROBOTS=ROBOT,
            CSPR_API_WRITE_RATE_PER_S="1000",
            CSPR_API_WRITE_BURST="1000",
        )
        self.api = self._api_proc()
        self.url = f"http://127.0.0.1:{self.hport}"
        db = Database(f"sqlite:///{tmp / 'cspr-jobs.sqlite'}")
        self.operator = create_token(db, "operator", "e2e-operator")
        self.viewer = create_token(db, "viewer", "e2e-viewer")
        self.integrator = create_token(db, "integrator", "e2e-integrator")
        db.close()
        self.h = {"Authorization": f"Bearer {self.operator}"}

    def _api_proc(self) -> Proc:
        return Proc([sys.executable, "-m", "cspr.jobs", "api", "--port", str(self.hport)], self.api_env, "api")

    def start_core(self, bus: BusClient) -> None:
        self.core.start()
        end = time.monotonic() + 20
        while ROBOT not in bus.robots(timeout=0.3):
            assert time.monotonic() < end, self.core.tail()
            time.sleep(0.1)

    def start_api(self) -> None:
        self.api = self._api_proc()
        self.api.start()
        self.api.wait_healthy(self.url)


@pytest.fixture(autouse=True)
def robot_ready(stack):
    """Each test starts with the robot idle (reset after a fault)."""
    st = stack.bus.state(ROBOT)
    if st["mode"] in ("faulted", "estopped"):
        stack.bus.command(ROBOT, "reset", {})
        time.sleep(0.5)


@pytest.fixture(scope="module")
def stack():
    tmp = Path(tempfile.mkdtemp(prefix="cspr-jobs-e2e-"))
    st = Stack(tmp)
    bus = BusClient(BusConfig(listen=(), connect=(f"tcp/127.0.0.1:{st.zport}",)))
    events: list[dict] = []
    bus.subscribe(ROBOT, "events", events.append)
    st.bus, st.events = bus, events
    try:
        st.start_core(bus)
        st.start_api()
        yield st
    finally:
        st.api.stop()
        st.core.stop()
        bus.close()


def wait_state(st: Stack, job_id: str, states: set[str], timeout: float = 40.0) -> dict:
    end = time.monotonic() + timeout
    while True:
        job = httpx.get(f"{st.url}/api/v1/jobs/{job_id}", headers=st.h, timeout=5).json()
        if job["state"] in states:
            return job
        assert time.monotonic() < end, f"job {job_id} stuck in {job['state']}: {job['reason']}\n{st.api.tail()}"
        time.sleep(0.1)


def test_job_runs_to_success(stack):
    carried: dict[str, float] = {}  # bus job id -> largest payload the robot reported while on it [kg]

    def on_telemetry(msg: dict) -> None:
        if msg.get("job_id"):
            carried[msg["job_id"]] = max(carried.get(msg["job_id"], 0.0), msg["payload_kg"])

    stack.bus.subscribe(ROBOT, "telemetry", on_telemetry)
    r = httpx.post(f"{stack.url}/api/v1/jobs", json=small_job("e2e-ok", payload_kg=250), headers=stack.h, timeout=10)
    assert r.status_code == 201, r.text
    job = r.json()
    assert job["state"] == "queued"
    done = wait_state(stack, job["id"], {"succeeded", "failed", "cancelled", "interrupted"})
    assert done["state"] == "succeeded", done["reason"]
    assert [t["to_state"] for t in done["transitions"]] == ["queued", "dispatched", "running", "succeeded"]
    assert loads_of(stack, job["id"]) == [f"{job['id']}.0", f"{job['id']}.1", f"{job['id']}.2"]
    # the robot carried the 250 kg on the carry leg only (lift, transfer, place)
    assert carried[job["id"] + ".1"] == pytest.approx(250.0)
    assert carried[job["id"] + ".0"] == 0.0
    # resubmission: same job, 200
    body = small_job("e2e-ok", payload_kg=250)
    again = httpx.post(f"{stack.url}/api/v1/jobs", json=body, headers=stack.h, timeout=10)
    assert again.status_code == 200 and again.json()["id"] == job["id"]
    # same client_ref, another request: 409
    other = httpx.post(f"{stack.url}/api/v1/jobs", json=small_job("e2e-ok", payload_kg=1), headers=stack.h)
    assert other.status_code == 409
    assert other.json()["errors"][0]["error_type"] == "idempotency_conflict"
    # robots and state
    robots = httpx.get(f"{stack.url}/api/v1/robots", headers=stack.h).json()
    assert robots[0]["robot_id"] == ROBOT and robots[0]["alive"] and robots[0]["state"]["mode"] == "idle"
    csv = httpx.get(f"{stack.url}/api/v1/jobs/export.csv", headers=stack.h)
    assert csv.status_code == 200 and job["id"] in csv.text and csv.headers["content-type"].startswith("text/csv")


def test_infeasible_job_is_422_with_segment(stack):
    r = httpx.post(
        f"{stack.url}/api/v1/jobs",
        json=small_job("e2e-heavy", pick={"x": 3.5, "y": 2.5, "z": 3.5}, payload_kg=700),
        headers=stack.h,
    )
    assert r.status_code == 422
    err = r.json()["errors"][0]
    assert err["error_type"] == "infeasible_tensions"
    assert {"reference_key": "segment", "reference_value": "lift"} in err["error_references"]
    assert "700 kg" in err["error_description"] and err["hint"]


def test_cancel_queued_and_running(stack):
    h = stack.h
    q = httpx.patch(f"{stack.url}/api/v1/robots/{ROBOT}/queue", json={"paused": True}, headers=h)
    assert q.status_code == 200 and q.json()["paused"]
    a = httpx.post(f"{stack.url}/api/v1/jobs", json=small_job("e2e-cq"), headers=h).json()
    time.sleep(0.3)
    assert httpx.get(f"{stack.url}/api/v1/jobs/{a['id']}", headers=h).json()["state"] == "queued"
    c = httpx.post(f"{stack.url}/api/v1/jobs/{a['id']}/cancel", headers=h)
    assert c.status_code == 200 and c.json()["state"] == "cancelled"
    assert httpx.post(f"{stack.url}/api/v1/jobs/{a['id']}/cancel", headers=h).status_code == 409
    long = small_job("e2e-cr", place={"x": -1.0, "y": 0.0, "z": 1.9}, speed_m_s=0.2)
    b = httpx.post(f"{stack.url}/api/v1/jobs", json=long, headers=h).json()
    httpx.patch(f"{stack.url}/api/v1/robots/{ROBOT}/queue", json={"paused": False}, headers=h)
    wait_state(stack, b["id"], {"running"})
    time.sleep(1.0)
    httpx.post(f"{stack.url}/api/v1/jobs/{b['id']}/cancel", headers=h)
    done = wait_state(stack, b["id"], {"cancelled", "failed", "succeeded", "interrupted"}, 20)
    assert done["state"] == "cancelled", done["reason"]
    assert loads_of(stack, a["id"]) == []
    # the robot is free again: reset if needed is not: abort leaves it idle
    st = stack.bus.state(ROBOT)
    assert st["mode"] in ("idle", "stopping")


def test_restart_mid_job_follows_not_reruns(stack):
    h = stack.h
    body = small_job("e2e-restart", place={"x": -1.2, "y": 0.0, "z": 1.9}, speed_m_s=0.25)
    job = httpx.post(f"{stack.url}/api/v1/jobs", json=body, headers=h).json()
    end = time.monotonic() + 30
    while httpx.get(f"{stack.url}/api/v1/jobs/{job['id']}", headers=h).json()["leg"] < 1:
        assert time.monotonic() < end
        time.sleep(0.1)
    time.sleep(0.5)  # on the carry leg (about 5 s)
    stack.api.stop(signal.SIGKILL)  # a crash, not a clean shutdown
    stack.start_api()
    done = wait_state(stack, job["id"], {"succeeded", "failed", "cancelled", "interrupted"})
    assert done["state"] == "succeeded", done["reason"]
    assert loads_of(stack, job["id"]) == [f"{job['id']}.0", f"{job['id']}.1", f"{job['id']}.2"]  # none twice


def test_restart_after_an_abort_fails_with_the_robots_outcome(stack):
    """The robot is aborted while the job service is down: at the restart its last finished motion (the state's
    last_motion) is the job's leg, aborted: the job fails with that outcome (known, not lost), is never re-run by
    itself, and holds the robot's queue until the operator's requeue."""
    h = stack.h
    httpx.patch(f"{stack.url}/api/v1/robots/{ROBOT}/queue", json={"paused": False}, headers=h)
    # a first motion of several seconds (the pick 1.2 m from the centre, 0.25 m/s), so that the abort below lands
    # in it whatever the robot's pose before
    body = small_job("e2e-int", pick={"x": 1.2, "y": 0.0, "z": 1.9}, speed_m_s=0.25)
    job = httpx.post(f"{stack.url}/api/v1/jobs", json=body, headers=h).json()
    wait_state(stack, job["id"], {"running"})
    stack.api.stop(signal.SIGKILL)
    time.sleep(0.5)
    stack.bus.command(ROBOT, "abort", {})  # the robot stops while the job service is down
    time.sleep(1.0)
    stack.start_api()
    done = wait_state(stack, job["id"], {"succeeded", "failed", "cancelled", "interrupted"})
    assert done["state"] == "failed", done["reason"]
    assert "aborted on leg 0 while the job service was down" in done["reason"]
    held = httpx.get(f"{stack.url}/api/v1/robots/{ROBOT}/queue", headers=h).json()
    assert held["held_by"] == job["id"]
    time.sleep(1.0)
    assert len(loads_of(stack, job["id"])) == 1
    # an operator who has checked the robot requeues it (an integrator may not): it runs again, from leg 0
    integ = {"Authorization": f"Bearer {stack.integrator}"}
    assert httpx.post(f"{stack.url}/api/v1/jobs/{job['id']}/requeue", headers=integ).status_code == 403
    r = httpx.post(f"{stack.url}/api/v1/jobs/{job['id']}/requeue", headers=h)
    assert r.status_code == 200 and r.json()["state"] == "queued" and r.json()["leg"] == 0, r.text
    done = wait_state(stack, job["id"], {"succeeded", "failed", "cancelled", "interrupted"})
    assert done["state"] == "succeeded", done["reason"]
    assert [t["to_state"] for t in done["transitions"]] == [
        "queued",
        "dispatched",
        "running",
        "failed",
        "queued",
        "dispatched",
        "running",
        "succeeded",
    ]
    assert done["transitions"][4]["reason"] == "requeued by e2e-operator"
    j = job["id"]
    assert loads_of(stack, j) == [f"{j}.0", f"{j}.0", f"{j}.1", f"{j}.2"]  # the aborted leg 0, then the rerun
    assert httpx.post(f"{stack.url}/api/v1/jobs/{j}/requeue", headers=h).status_code == 409  # succeeded: no


def test_50_concurrent_clients(stack):
    h = stack.h
    httpx.patch(f"{stack.url}/api/v1/robots/{ROBOT}/queue", json={"paused": True}, headers=h)
    results: list[tuple[int, str]] = []
    lock = threading.Lock()

    def client(i: int) -> None:
        with httpx.Client(base_url=stack.url, headers=h, timeout=30) as c:
            r = c.post("/api/v1/jobs", json=small_job(f"e2e-many-{i}"))
            with lock:
                results.append((r.status_code, r.json().get("id", r.text)))

    threads = [threading.Thread(target=client, args=(i,)) for i in range(50)]
    t0 = time.perf_counter()
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    elapsed = time.perf_counter() - t0
    assert sorted({s for s, _ in results}) == [201], results
    ids = {i for _, i in results}
    assert len(ids) == 50
    page = httpx.get(f"{stack.url}/api/v1/jobs", params={"state": "queued", "limit": 500}, headers=h).json()
    refs = [j["client_ref"] for j in page["items"] if j["client_ref"].startswith("e2e-many-")]
    assert len(refs) == 50 and len(set(refs)) == 50
    again = httpx.post(f"{stack.url}/api/v1/jobs", json=small_job("e2e-many-7"), headers=h)
    assert again.status_code == 200 and again.json()["id"] in ids
    print(f"50 concurrent submissions in {elapsed:.2f} s ({50 / elapsed:.0f} jobs/s)")
    # clean up: remove them from the queue
    for jid in ids:
        assert httpx.delete(f"{stack.url}/api/v1/jobs/{jid}", headers=h).status_code == 200
    httpx.patch(f"{stack.url}/api/v1/robots/{ROBOT}/queue", json={"paused": False}, headers=h)


def test_roles(stack):
    v = {"Authorization": f"Bearer {stack.viewer}"}
    assert httpx.get(f"{stack.url}/api/v1/jobs", headers=v).status_code == 200
    assert httpx.post(f"{stack.url}/api/v1/jobs", json=small_job("e2e-viewer"), headers=v).status_code == 403
    assert httpx.post(f"{stack.url}/api/v1/jobs", json=small_job("e2e-anon")).status_code == 401
    assert httpx.get(f"{stack.url}/api/v1/jobs", headers={"Authorization": "Bearer nope"}).status_code == 401
