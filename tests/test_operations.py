"""Autonomy across failures (docs/operations.md): each case with real processes on loopback.

- the control service never needs the job service: the job service killed mid-leg, the leg completes at the robot,
  the robot holds idle, nothing more is loaded, every commanded tension stays in [t_min, t_max];
- a lost link: the commander's link cut mid-motion (a TCP proxy), the motion finishes to a hold; the control
  service's own link to the router cut (a TCP proxy between them): with ``CSPR_CORE_ON_LINK_LOSS=finish`` (the
  default) the motion runs to its end and holds, with ``stop`` it is paused on its path after
  ``CSPR_CORE_LINK_TIMEOUT_S``, and the events ``link_lost`` / ``link_restored`` say so once the link is back;
- e-stop from the bus directly, no job service anywhere;
- a restarted control service comes back safe (idle, nothing loaded, brakes-free hold at its pose), says it
  restarted (uptime_s, last_motion null) and reports the motion it lost (``lost_motion``, the event
  ``motion_lost``); the job that was running on it is interrupted at once, the restart named as the reason;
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
from cspr.jobs.scheduler import LOST_OUTCOME_S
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
    """A peer control service listening on ``port``, with its own data dir (kept across its restarts)."""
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
    assert before["lost_motion"] is None  # the first process lost nothing
    running = before["job"]["motion_id"]
    n = len(obs.events)
    t_kill = time.time()
    proc.stop(signal.SIGKILL)
    proc.start()
    st = obs.wait_restarted()
    assert st["mode"] == "idle", st["mode"]
    assert st["motion"] is None and st["last_motion"] is None  # nothing loaded, nothing resumed
    assert st["uptime_s"] < before["uptime_s"] + 30 and st["uptime_s"] < 30  # it says it restarted
    assert "start" not in st["valid_commands"]
    # it reports the motion the killed process had under way, from its motion file
    lost = st["lost_motion"]
    assert lost is not None and lost["id"] == running and lost["job_id"] is None, lost
    assert t_kill - 30 < lost["t"] < t_kill  # loaded (Unix time) shortly before the kill
    ev = obs.wait("events", lambda e: e["kind"] == "motion_lost", 10, n)
    assert f"motion {running} under way" in ev["detail"] and ev["mode"] == "idle", ev
    contract.validate("state", st)
    contract.validate("event", ev)
    time.sleep(1.0)
    assert b.state(ROBOT)["mode"] == "idle"  # and it stays so without anyone


def test_a_motion_that_ended_is_not_reported_lost(core):
    """The motion file is cleared when the motion ends: a restart after a completed motion reports nothing lost."""
    proc, _port, obs = core
    b = obs.bus
    n = len(obs.events)
    short = {"waypoints": [[0.05, 0.0, 2.0, 0.0, 0.0, 0.0]], "job_id": "ops-short.0"}
    assert b.command(ROBOT, "load", short)["accepted"]
    assert b.command(ROBOT, "start")["accepted"]
    obs.wait("events", lambda e: e["kind"] == "completed", 20, n)
    time.sleep(0.5)  # the recorder clears the file off the pump
    proc.stop(signal.SIGKILL)
    proc.start()
    st = obs.wait_restarted()
    assert st["lost_motion"] is None and st["mode"] == "idle", st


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


class LinkRig:
    """A router, a control service reaching it only through a TCP proxy (its link, which the test pulls), and an
    observer on the router (it sees the control service only while the link is up)."""

    def __init__(self, **settings: str) -> None:
        self.rport = free_port()
        ep = f"tcp/127.0.0.1:{self.rport}"
        self.router = Proc([sys.executable, "-m", "cspr.bus.router", "--listen", ep], env(), "router")
        self.router.start()
        self.proxy = LinkProxy(self.rport)
        self.proxy.restore()
        argv = [sys.executable, "-m", "cspr", "core", "--robot-id", ROBOT, "--mode", "client"]
        argv += ["--connect", f"tcp/127.0.0.1:{self.proxy.port}"]
        self.core = Proc(argv, env(**settings), "core")
        self.core.start()
        self.obs = Observer(self.rport)
        self.obs.wait_alive()
        self.obs.wait("tel", lambda m: True, 10)

    def close(self) -> None:
        self.obs.close()
        self.core.stop()
        self.proxy.cut()
        self.router.stop()

    def run_long(self, v_max: float = 0.25) -> dict:
        """Load and start the long motion (0.88 m; at 0.25 m/s about 4 s); a running telemetry sample that is fresh
        (sampled less than 0.2 s ago: the observer is not lagging behind the robot), early in the motion."""
        b = self.obs.bus
        body = {"waypoints": [LONG[1]], "limits": {"v_max_lin": v_max}, "job_id": "ops-link.0"}
        assert b.command(ROBOT, "load", body)["accepted"]
        assert b.command(ROBOT, "start")["accepted"]
        m = self.obs.wait("tel", lambda m: m["mode"] == "running" and m["progress"] > 0.02, 10)
        while time.time() - m["wall_time"] > 0.2:
            assert m["mode"] == "running" and m["progress"] < 0.4, "the observer lags the robot by too much"
            time.sleep(0.01)
            m = self.obs.tel[-1]
        return m

    def wait_restored(self, start: int, timeout: float = 30.0) -> tuple[dict, dict]:
        """The link events the control service publishes once its link is back: (link_lost, link_restored)."""
        restored = self.obs.wait("events", lambda e: e["kind"] == "link_restored", timeout, start)
        lost = [e for e in self.obs.events[start:] if e["kind"] == "link_lost"]
        assert len(lost) == 1, [e["kind"] for e in self.obs.events[start:]]
        return lost[0], restored


@pytest.fixture
def link_finish():
    rig = LinkRig(CSPR_CORE_LINK_TIMEOUT_S="1.0")  # CSPR_CORE_ON_LINK_LOSS unset: finish, the default
    try:
        yield rig
    finally:
        rig.close()


@pytest.fixture
def link_stop():
    rig = LinkRig(CSPR_CORE_ON_LINK_LOSS="stop", CSPR_CORE_LINK_TIMEOUT_S="1.0")
    try:
        yield rig
    finally:
        rig.close()


def _on_segment(p: list[float], a: list[float], b: list[float]) -> float:
    """Distance [m] of point p from the segment a-b (positions only)."""
    p_, a_, b_ = (np.asarray(v[:3], dtype=float) for v in (p, a, b))
    d = b_ - a_
    s = float(np.clip(np.dot(p_ - a_, d) / np.dot(d, d), 0.0, 1.0))
    return float(np.linalg.norm(p_ - (a_ + s * d)))


def test_control_service_link_lost_finish_runs_the_motion_to_its_end_and_holds(link_finish):
    rig = link_finish
    st0 = rig.obs.bus.state(ROBOT)
    assert st0["link"] == {"on_loss": "finish", "timeout_s": 1.0, "up": True, "losses": 0, "last_loss": None}
    at_cut = rig.run_long()
    n = len(rig.obs.events)
    rig.proxy.cut()  # the control service's own link to the router: nobody on the bus reaches it
    time.sleep(6.0)  # most of the motion (4 s of loop time; more under load, the loop's clock lags), unseen
    k = len(rig.obs.tel)
    rig.proxy.restore()
    lost, restored = rig.wait_restored(n)
    assert "runs on to its end" in lost["detail"] and lost["motion_id"] == at_cut["motion_id"], lost
    assert lost["job_id"] == "ops-link.0"
    # it ran on while the link was down: further along when seen again (or done), never paused
    again = rig.obs.wait("tel", lambda m: True, 10, k)
    assert again["mode"] == "idle" or again["progress"] > at_cut["progress"] + 0.3, (at_cut["progress"], again)
    done = rig.obs.wait("events", lambda e: e["kind"] == "completed", 30, n) if again["mode"] != "idle" else None
    st = rig.obs.bus.state(ROBOT)
    assert st["mode"] == "idle" and st["last_motion"]["outcome"] == "completed", st
    assert st["last_motion"]["id"] == lost["motion_id"] and (done is None or done["motion_id"] == lost["motion_id"])
    assert lost["t"] + 0.5 < st["last_motion"]["t"]  # it completed well after the link went down (loop times)
    assert not [e for e in rig.obs.events[n:] if e["kind"] == "mode" and e["mode"] == "paused"]
    assert st["faults"] == [] and st["stop_reasons"] == []  # no TD failure, no stop: tensions stayed admissible
    last = st["link"]["last_loss"]
    assert st["link"]["losses"] == 1 and last["action"] == "finish" and 5.0 < last["duration_s"] < 30.0, last
    time.sleep(0.5)
    hold = rig.obs.tel[-1]
    assert hold["mode"] == "idle" and np.allclose(hold["pose"]["actual"][:3], LONG[1][:3], atol=5e-3), hold["pose"]
    assert np.linalg.norm(hold["velocity"]["actual"][:3]) < 1e-2  # held still, m/s
    assert rig.obs.out_of_bounds() == 0
    for msg in (st, lost, restored):
        contract.validate("state" if msg["schema"].startswith("cspr.state") else "event", msg)


def test_control_service_link_lost_stop_pauses_the_motion_on_its_path(link_stop):
    rig = link_stop
    assert rig.obs.bus.state(ROBOT)["link"]["on_loss"] == "stop"
    first = rig.run_long(v_max=0.15)  # about 6 s
    time.sleep(0.5)
    n = len(rig.obs.events)
    at_cut = rig.obs.tel[-1]
    rig.proxy.cut()
    time.sleep(5.0)  # past the 1 s timeout and the pause's ramp, short of the motion's end
    rig.proxy.restore()
    lost, restored = rig.wait_restored(n)
    assert "paused" in lost["detail"] and lost["motion_id"] == at_cut["motion_id"], lost
    assert "resume" in restored["detail"]
    st = rig.obs.bus.state(ROBOT)
    assert st["mode"] == "paused", st["mode"]  # stopped, the motion kept: nothing resumes by itself
    assert st["link"]["last_loss"]["action"] == "paused" and st["link"]["losses"] == 1
    assert st["stop_reasons"] == [] and st["faults"] == []  # a pause, not a supervisor stop; no TD failure
    assert at_cut["progress"] < st["job"]["progress"] < 0.95, (at_cut["progress"], st["job"]["progress"])
    time.sleep(0.3)
    held = rig.obs.tel[-1]
    assert held["mode"] == "paused" and np.linalg.norm(held["velocity"]["actual"][:3]) < 1e-2, held["velocity"]
    # it stopped on its path (a straight line from where it started to the target)
    assert _on_segment(held["pose"]["actual"], LONG[0], LONG[1]) < 5e-3, held["pose"]["actual"]
    travelled = np.linalg.norm(np.subtract(held["pose"]["actual"][:3], at_cut["pose"]["actual"][:3]))
    assert travelled < 0.15 * (1.0 + 2.0) + 0.1  # v_max (0.15 m/s) over the timeout and the ramp, plus the lag
    time.sleep(1.0)
    assert rig.obs.bus.state(ROBOT)["mode"] == "paused"  # still: the link coming back resumes nothing
    # an operator resumes: the motion goes on to its end
    m = len(rig.obs.events)
    assert rig.obs.bus.command(ROBOT, "resume")["accepted"]
    done = rig.obs.wait("events", lambda e: e["kind"] == "completed", 30, m)
    assert done["motion_id"] == first["motion_id"]
    assert rig.obs.out_of_bounds() == 0
    for msg in (lost, restored):
        contract.validate("event", msg)


def test_a_short_drop_is_ridden_out(link_stop):
    """A drop shorter than the timeout is no loss: the motion runs on, no event."""
    rig = link_stop
    rig.run_long()
    n = len(rig.obs.events)
    rig.proxy.cut()
    time.sleep(0.3)
    rig.proxy.restore()
    rig.obs.wait_alive()
    done = rig.obs.wait("events", lambda e: e["kind"] == "completed", 30, n)
    assert done["kind"] == "completed"
    assert not [e for e in rig.obs.events[n:] if e["kind"].startswith("link_")]
    assert rig.obs.bus.state(ROBOT)["link"]["losses"] == 0


def test_control_service_restart_interrupts_its_job_at_once_naming_the_restart(core):
    """The job service follows a job when its control service is killed mid-leg and restarts: the restarted
    service reports the lost motion, and the job is interrupted at the first state poll (the restart named as
    the reason), not by the idle watchdog after LOST_OUTCOME_S. The same at a job service's reconciliation: both
    services down, the control service back first."""
    proc, zport, obs = core
    svc = Service(zport)
    svc.start()
    try:
        long = small_job("ops-lost", place={"x": -1.0, "y": 0.0, "z": 1.9}, speed_m_s=0.25)
        jid = httpx.post(f"{svc.url}/api/v1/jobs", json=long, headers=svc.h, timeout=10).json()["id"]
        j = svc.wait_job(jid, lambda j: j["leg"] >= 1 and j["state"] == "running")
        leg = j["leg"]
        obs.wait("tel", lambda m: m["mode"] == "running" and m["job_id"] == f"{jid}.{leg}", 10)
        # 1. the control service dies mid-leg while the job service follows the job
        proc.stop(signal.SIGKILL)
        proc.start()
        st = obs.wait_restarted()
        back = time.monotonic()
        assert st["lost_motion"]["job_id"] == f"{jid}.{leg}", st["lost_motion"]
        j = svc.wait_job(jid, lambda j: j["state"] in DONE, timeout=30)
        waited = time.monotonic() - back
        assert j["state"] == "interrupted", (j["state"], j["reason"])
        assert f"restarted while leg {leg} was under way" in j["reason"], j["reason"]
        assert waited < LOST_OUTCOME_S + 5.0, waited  # one state poll (1 s) after the service is back, and the load
        q = httpx.get(f"{svc.url}/api/v1/robots/{ROBOT}/queue", headers=svc.h, timeout=5).json()
        assert q["held_by"] == jid  # the queue waits for an operator
        loads = obs.loads(jid + ".")
        time.sleep(2.0)
        assert obs.loads(jid + ".") == loads  # nothing re-run by itself
        # 2. requeued, it runs again; both services die during its carry leg, the control service comes back
        #    first: the job service's reconciliation interrupts it, naming the restart. The first run's lost
        #    motion, still reported, is older than the requeue's dispatch: it interrupts nothing meanwhile.
        i = len(obs.tel)
        assert httpx.post(f"{svc.url}/api/v1/jobs/{jid}/requeue", headers=svc.h, timeout=10).status_code == 200
        obs.wait("tel", lambda m: m["mode"] == "running" and m["job_id"] == f"{jid}.1", 60, i)  # its carry leg
        leg = 1
        svc.proc.stop(signal.SIGKILL)
        proc.stop(signal.SIGKILL)
        proc.start()
        st = obs.wait_restarted()
        assert st["lost_motion"]["job_id"] == f"{jid}.{leg}", st["lost_motion"]
        svc.start()
        j = svc.wait_job(jid, lambda j: j["state"] in DONE, timeout=30)
        assert j["state"] == "interrupted" and f"restarted while leg {leg} was under way" in j["reason"], j["reason"]
        states = [t["to_state"] for t in j["transitions"]]
        assert states.count("running") == 2 and states.count("interrupted") == 2, states
        assert obs.out_of_bounds() == 0
    finally:
        svc.proc.stop()


def test_job_goes_on_after_its_leg_finished_during_a_link_loss(link_finish):
    """The robot's link is cut during a job's carry leg, longer than the leg: the leg finishes and holds (finish),
    its completed event is lost; when the link is back the job service reads the leg's outcome from the robot's
    state (last_motion) and goes on: the job succeeds, each leg loaded once, nothing interrupted."""
    rig = link_finish
    svc = Service(rig.rport)
    svc.start()
    try:
        # the carry leg (lift 0.1 m, 0.7 m across, down 0.1 m at 0.5 m/s): about 3 s
        job = small_job("ops-cut", place={"x": -0.6, "y": 0.0, "z": 1.9})
        jid = httpx.post(f"{svc.url}/api/v1/jobs", json=job, headers=svc.h, timeout=10).json()["id"]
        i = len(rig.obs.tel)
        rig.obs.wait("tel", lambda m: m["mode"] == "running" and m["job_id"] == f"{jid}.1", 60, i)
        n = len(rig.obs.events)
        rig.proxy.cut()
        time.sleep(10.0)  # the rest of the carry leg and its hold (loop time lags under load), unseen by anyone
        rig.proxy.restore()
        lost, _restored = rig.wait_restored(n)
        assert lost["job_id"] == f"{jid}.1" and "runs on to its end" in lost["detail"], lost
        # the leg's completed event went nowhere: the job service learns it from the state
        assert not [e for e in rig.obs.events if e["kind"] == "completed" and e["job_id"] == f"{jid}.1"]
        j = svc.wait_job(jid, lambda j: j["state"] in DONE, timeout=90)
        assert j["state"] == "succeeded", (j["state"], j["reason"])
        states = [t["to_state"] for t in j["transitions"]]
        assert "interrupted" not in states and states.count("running") == 1, states
        loads = rig.obs.loads(jid + ".")
        assert len(loads) == len(set(loads)) and f"{jid}.1" in loads, loads  # each leg once (.1 before the cut)
        assert rig.obs.out_of_bounds() == 0
    finally:
        svc.proc.stop()
