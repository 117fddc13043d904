"""Restart recovery that follows finished legs (issue 12, defect 1): a real ``cspr core`` and a real job service.

Regression: a leg that completed while the job service was down ended the job ``interrupted``: the new instance
waited out its predecessor's lease (~6 s more), then found the robot idle with no job (the control service forgot
which motion it had finished), so the "idle at the end of a leg" case never matched. Now the control service
reports its last finished motion (the state's ``last_motion: {id, job_id, outcome, t}``) and the job service
follows it; and a restarted instance takes over at once the lease of a holder on the same host whose process has
ended.
"""

from __future__ import annotations

import signal
import sys
import tempfile
import time
from pathlib import Path

import httpx
from cspr.bus.client import BusClient
from cspr.bus.zenoh_config import BusConfig
from cspr.jobs.db import Database
from cspr.jobs.security import create_token
from net_helpers import free_port
from service_procs import Proc, env, loads_of, small_job

ROBOT = "cogiro-1"
DONE = {"succeeded", "failed", "cancelled", "interrupted"}


def test_leg_completed_while_the_service_was_down_is_followed():
    tmp = Path(tempfile.mkdtemp(prefix="cspr-jobs-recovery-"))
    zport, hport = free_port(), free_port()
    core = Proc(
        [sys.executable, "-m", "cspr", "core", "--robot-id", ROBOT, "--listen", f"tcp/127.0.0.1:{zport}"], env(), "core"
    )
    api_env = env(CSPR_DATA_DIR=str(tmp), CSPR_API_ZENOH_CONNECT=f"tcp/127.0.0.1:{zport}", CSPR_API_ROBOTS=ROBOT)
    apis = [Proc([sys.executable, "-m", "cspr.jobs", "api", "--port", str(hport)], api_env, "api-rec") for _ in "ab"]
    db = Database(f"sqlite:///{tmp / 'cspr-jobs.sqlite'}")
    h = {"Authorization": f"Bearer {create_token(db, 'operator', 'rec')}"}
    db.close()
    url = f"http://127.0.0.1:{hport}/api/v1"
    bus = BusClient(BusConfig(listen=(), connect=(f"tcp/127.0.0.1:{zport}",)))
    events: list[dict] = []
    bus.subscribe(ROBOT, "events", events.append)

    class Source:
        pass

    src = Source()
    src.events = events  # type: ignore[attr-defined]
    try:
        core.start()
        end = time.monotonic() + 30
        while ROBOT not in bus.robots(timeout=0.3):
            assert time.monotonic() < end, core.tail()
        apis[0].start()
        apis[0].wait_healthy(url.rsplit("/api", 1)[0], timeout=60)
        # a carry leg of a few seconds at 0.6 m/s (2.4 m across)
        body = small_job("rec-1", pick={"x": 1.2, "y": 0.0, "z": 1.9}, place={"x": -1.2, "y": 0.0, "z": 1.9})
        body["speed_m_s"] = 0.6
        r = httpx.post(f"{url}/jobs", json=body, headers=h, timeout=10)
        assert r.status_code == 201, r.text
        jid = r.json()["id"]
        end = time.monotonic() + 60
        while True:  # the robot is on the carry leg, at least 70 % through it
            st = bus.state(ROBOT, timeout=1.0)
            if st["job"]["job_id"] == f"{jid}.1" and st["job"]["progress"] >= 0.7:
                break
            assert time.monotonic() < end, (st, apis[0].tail())
            time.sleep(0.02)
        apis[0].stop(signal.SIGKILL)  # a crash: the lease is not released
        t_kill = time.monotonic()
        # the leg completes at the robot while no job service is up (on a loaded machine the restart below could
        # otherwise come back before it ends, and follow it live instead)
        end = time.monotonic() + 60
        while True:
            last = bus.state(ROBOT, timeout=1.0).get("last_motion") or {}
            if last.get("job_id") == f"{jid}.1" and last.get("outcome") == "completed":
                break
            assert time.monotonic() < end, last
            time.sleep(0.02)
        apis[1].start()
        apis[1].wait_healthy(url.rsplit("/api", 1)[0], timeout=60)
        end = time.monotonic() + 60
        while (job := httpx.get(f"{url}/jobs/{jid}", headers=h, timeout=5).json())["state"] not in DONE:
            assert time.monotonic() < end, (job, apis[1].tail())
            time.sleep(0.1)
        assert job["state"] == "succeeded", (job["reason"], apis[1].tail())
        assert loads_of(src, jid) == [f"{jid}.0", f"{jid}.1", f"{jid}.2"]  # none twice, the retreat after the carry
        log = apis[1].log.read_text(errors="replace")
        assert "process of this host that has ended" in log, log[-3000:]  # took over at once, no lease wait
        assert "completed while nobody followed it" in log, log[-3000:]
        q = httpx.get(f"{url}/robots/{ROBOT}/queue", headers=h).json()
        assert q["held_by"] is None
        assert time.monotonic() - t_kill < 60
    finally:
        for p in (*apis, core):
            p.stop()
        bus.close()
