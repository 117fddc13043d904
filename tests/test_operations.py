"""Autonomy across failures (docs/operations.md): each case with real processes on loopback.

- the control service never needs the job service: the job service killed mid-leg, the leg completes at the robot,
  the robot holds idle, nothing more is loaded, every commanded tension stays in [t_min, t_max];
- a lost link: the commander's link cut mid-motion (a TCP proxy), the motion finishes to a hold (there is no
  "stop on link loss" setting: the control service does not watch its commanders' links);
- e-stop from the bus directly, no job service anywhere;
- a restarted control service comes back safe (idle, nothing loaded, brakes-free hold at its pose) and says it
  restarted (uptime_s, last_motion null); the job that was running on it is reconciled as interrupted;
- an interrupted job never restarts by itself; an operator's requeue runs it again from its first motion.
"""

from __future__ import annotations

import signal
import sys
import tempfile
import time
from pathlib import Path

import httpx
import numpy as np
import pytest
import zenoh
from cspr.bus import contract
from cspr.bus.client import BusClient
from cspr.bus.zenoh_config import BusConfig, open_session
from cspr.jobs.db import Database
from cspr.jobs.security import create_token
from cspr.soak.run import LinkProxy
from net_helpers import free_port
from service_procs import Proc, env, small_job

ROBOT = "cogiro-1"
DONE = {"succeeded", "failed", "cancelled", "interrupted"}


class Observer:
    """A bus session recording a robot's telemetry and events (receive order)."""

    def __init__(self, port: int) -> None:
        self.bus = BusClient(BusConfig(listen=(), connect=(f"tcp/127.0.0.1:{port}",)))
        self.tel: list[dict] = []
        self.events: list[dict] = []
        self.bus.subscribe(ROBOT, "telemetry", self.tel.append)
        self.bus.subscribe(ROBOT, "events", self.events.append)

    def wait(self, what: str, pred, timeout: float, start: int = 0) -> dict:
        end = time.monotonic() + timeout
        src = self.tel if what == "tel" else self.events
        i = start
        while time.monotonic() < end:
            while i < len(src):
                if pred(src[i]):
                    return src[i]
                i += 1
            time.sleep(0.02)
        raise AssertionError(f"{what} condition not met in {timeout} s; last events {self.events[-5:]}")

    def wait_alive(self, timeout: float = 30.0) -> None:
        end = time.monotonic() + timeout
        while ROBOT not in self.bus.robots(timeout=0.3):
            assert time.monotonic() < end, "control service not alive"
            time.sleep(0.1)

    def wait_restarted(self, timeout: float = 40.0) -> dict:
        """The state of the restarted control service (the killed one's liveliness token may linger a moment)."""
        t0 = time.monotonic()
        while True:
            try:
                st = self.bus.state(ROBOT, timeout=1.0)
                if st["uptime_s"] <= time.monotonic() - t0 + 1.0:
                    return st
            except TimeoutError:
                pass
            assert time.monotonic() - t0 < timeout, "the control service did not come back"
            time.sleep(0.2)

    def out_of_bounds(self) -> int:
        n = 0
        for m in list(self.tel):
            t = m["tensions"]
            if t["commanded"] and any(
                not a - 1e-6 <= c <= b + 1e-6 for c, a, b in zip(t["commanded"], t["t_min"], t["t_max"], strict=True)
            ):
                n += 1
        return n

    def loads(self, prefix: str) -> list[str]:
        return [
            e["job_id"]
            for e in list(self.events)
            if e["kind"] == "mode" and e["mode"] == "ready" and (e["job_id"] or "").startswith(prefix)
        ]

    def close(self) -> None:
        self.bus.close()


def core_proc(port: int) -> Proc:
    return Proc(
        [sys.executable, "-m", "cspr", "core", "--robot-id", ROBOT, "--listen", f"tcp/127.0.0.1:{port}"], env(), "core"
    )


@pytest.fixture
def core():
    port = free_port()
    proc = core_proc(port)
    proc.start()
    obs = Observer(port)
    try:
        obs.wait_alive()
        obs.wait("tel", lambda m: True, 10)
        yield proc, port, obs
    finally:
        obs.close()
        proc.stop()


LONG = [[0.0, 0.0, 2.0, 0.0, 0.0, 0.0], [0.8, 0.3, 1.8, 0.0, 0.0, 0.0]]


def test_lost_link_lets_the_motion_finish_to_a_hold(core):
    _proc, port, obs = core
    proxy = LinkProxy(port)
    proxy.restore()
    commander = open_session(BusConfig(listen=(), connect=(f"tcp/127.0.0.1:{proxy.port}",)))
    try:
        end = time.monotonic() + 10
        while ROBOT not in [
            contract.parse_key(str(r.ok.key_expr))[0]
            for r in commander.liveliness().get(contract.KEY_ALIVE_ALL, timeout=0.5)
            if r.ok
        ]:
            assert time.monotonic() < end
        n = len(obs.events)
        for verb, body in (("load", {"waypoints": [LONG[1]], "limits": {"v_max_lin": 0.25}}), ("start", {})):
            reply = next(iter(commander.get(contract.key_cmd(ROBOT, verb), payload=contract.encode(body), timeout=3)))
            assert contract.decode(reply.ok.payload.to_bytes())["accepted"], verb
        obs.wait("tel", lambda m: m["mode"] == "running", 5)
        proxy.cut()  # the commander's link drops mid-motion
        cut_at = len(obs.tel)
        done = obs.wait("events", lambda e: e["kind"] == "completed", 30, n)
        assert done["kind"] == "completed"
        last = obs.wait("tel", lambda m: m["mode"] == "idle", 5, cut_at)
        time.sleep(0.5)
        hold = obs.tel[-1]
        assert hold["mode"] == "idle"
        assert np.allclose(hold["pose"]["actual"][:3], LONG[1][:3], atol=5e-3), hold["pose"]
        assert np.linalg.norm(hold["velocity"]["actual"][:3]) < 1e-2  # held still, m/s
        assert last["mode"] == "idle"
        lm = obs.bus.state(ROBOT)["last_motion"]
        assert lm["id"] == done["motion_id"] and lm["outcome"] == "completed", lm  # the motion it was on, finished
        assert obs.out_of_bounds() == 0
    finally:
        commander.close()
        proxy.cut()


def test_estop_works_from_the_bus_directly(core):
    _proc, _port, obs = core
    b = obs.bus
    assert b.command(ROBOT, "load", {"waypoints": [LONG[1]], "limits": {"v_max_lin": 0.25}})["accepted"]
    assert b.command(ROBOT, "start")["accepted"]
    obs.wait("tel", lambda m: m["mode"] == "running", 5)
    t0 = time.monotonic()
    r = b.command(ROBOT, "estop")
    assert r["accepted"] and r["mode"] == "estopped", r
    obs.wait("tel", lambda m: m["mode"] == "estopped", 2, len(obs.tel))
    assert time.monotonic() - t0 < 2.0
    st = b.state(ROBOT)
    assert st["mode"] == "estopped" and "start" not in st["valid_commands"]
    assert b.command(ROBOT, "reset")["accepted"]
    obs.wait("tel", lambda m: m["mode"] == "idle", 5, len(obs.tel))
    assert b.state(ROBOT)["motion"] is None  # the e-stopped motion is gone: nothing resumes by itself


def test_restarted_control_service_comes_back_safe(core):
    proc, _port, obs = core
    b = obs.bus
    assert b.command(ROBOT, "load", {"waypoints": [LONG[1]], "limits": {"v_max_lin": 0.25}})["accepted"]
    assert b.command(ROBOT, "start")["accepted"]
    obs.wait("tel", lambda m: m["mode"] == "running", 5)
    before = b.state(ROBOT)
    proc.stop(signal.SIGKILL)
    proc.start()
    st = obs.wait_restarted()
    assert st["mode"] == "idle", st["mode"]
    assert st["motion"] is None and st["last_motion"] is None  # nothing loaded, nothing resumed
    assert st["uptime_s"] < before["uptime_s"] + 30 and st["uptime_s"] < 30  # it says it restarted
    assert "start" not in st["valid_commands"]
    time.sleep(1.0)
    assert b.state(ROBOT)["mode"] == "idle"  # and it stays so without anyone


class Service:
    def __init__(self, zport: int) -> None:
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        data = Path(tempfile.mkdtemp(prefix="cspr-ops-"))
        self.db_url = f"sqlite:///{data / 'cspr-jobs.sqlite'}"
        self.proc = Proc(
            [sys.executable, "-m", "cspr.jobs", "api", "--port", str(self.port)],
            env(CSPR_DATA_DIR=str(data), CSPR_API_ZENOH_CONNECT=f"tcp/127.0.0.1:{zport}", CSPR_API_ROBOTS=ROBOT),
            "api",
        )
        self.h: dict[str, str] = {}

    def start(self) -> None:
        self.proc.start()
        self.proc.wait_healthy(self.url, timeout=40)
        if not self.h:
            db = Database(self.db_url, run_migrations=False)
            self.h = {"Authorization": f"Bearer {create_token(db, 'operator', 'ops')}"}
            db.close()

    def job(self, jid: str) -> dict:
        return httpx.get(f"{self.url}/api/v1/jobs/{jid}", headers=self.h, timeout=5).json()

    def wait_job(self, jid: str, pred, timeout: float = 60) -> dict:
        end = time.monotonic() + timeout
        while True:
            j = self.job(jid)
            if pred(j):
                return j
            assert time.monotonic() < end, (j["state"], j["leg"], j["reason"], self.proc.tail())
            time.sleep(0.1)


def test_job_service_down_robot_safe_restart_interrupted_requeue_by_operator(core):
    proc, zport, obs = core
    svc = Service(zport)
    svc.start()
    try:
        long = small_job("ops-long", place={"x": -1.0, "y": 0.0, "z": 1.9}, speed_m_s=0.25)
        jid = httpx.post(f"{svc.url}/api/v1/jobs", json=long, headers=svc.h, timeout=10).json()["id"]
        svc.wait_job(jid, lambda j: j["leg"] >= 1 and j["state"] == "running")
        time.sleep(0.5)
        # 1. the job service dies mid-carry: the robot finishes the leg and holds; nothing else is loaded
        n = len(obs.events)
        svc.proc.stop(signal.SIGKILL)
        obs.wait("events", lambda e: e["kind"] == "completed", 30, n)
        obs.wait("tel", lambda m: m["mode"] == "idle", 5)
        loads = obs.loads(jid + ".")
        time.sleep(3.0)
        assert obs.loads(jid + ".") == loads == [f"{jid}.0", f"{jid}.1"]
        assert obs.bus.state(ROBOT)["mode"] == "idle"
        # 2. the control service also restarts (its memory of the motion is gone), then the job service: the job
        #    cannot be followed, it is interrupted, never re-run by itself
        proc.stop(signal.SIGKILL)
        proc.start()
        obs.wait_restarted()
        svc.start()
        j = svc.wait_job(jid, lambda j: j["state"] in DONE)
        assert j["state"] == "interrupted", (j["state"], j["reason"])
        time.sleep(4.0)
        assert obs.loads(jid + ".") == loads  # not restarted mid-path, nor from the start
        assert svc.job(jid)["state"] == "interrupted"
        q = httpx.get(f"{svc.url}/api/v1/robots/{ROBOT}/queue", headers=svc.h, timeout=5).json()
        assert q["held_by"] == jid  # the queue waits for an operator
        # 3. the operator requeues it: it runs again from its first motion and succeeds
        r = httpx.post(f"{svc.url}/api/v1/jobs/{jid}/requeue", headers=svc.h, timeout=10)
        assert r.status_code == 200, r.text
        j = svc.wait_job(jid, lambda j: j["state"] in DONE, timeout=90)
        assert j["state"] == "succeeded", j["reason"]
        again = obs.loads(jid + ".")[len(loads) :]
        assert again and again[0].endswith(".0"), again
        states = [t["to_state"] for t in j["transitions"]]
        assert states.count("running") == 2 and states.count("interrupted") == 1, states
        assert obs.out_of_bounds() == 0
    finally:
        svc.proc.stop()


def test_observer_sessions_are_real(core):
    """The checks above can fail: a telemetry sample with a tension above t_max is counted."""
    _proc, _port, obs = core
    m = dict(obs.tel[-1])
    t = dict(m["tensions"])
    t["commanded"] = [b + 1.0 for b in t["t_max"]]
    m["tensions"] = t
    obs.tel.append(m)
    assert obs.out_of_bounds() == 1
    assert isinstance(obs.bus.session, zenoh.Session)
