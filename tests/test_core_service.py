"""The control service on a real Zenoh bus: ``cspr core`` subprocesses and a client session in this process.

Each core is ``python -m cspr core --robot-id ID --listen tcp/127.0.0.1:PORT`` on a free loopback port; the test
process connects a peer session to it (listening nowhere), waits for its liveliness token, and always stops it
(SIGTERM, then SIGKILL) in the fixture's finaliser. One control service is shared by the module where its state can be
reset (``Rig.to_idle``); tests that move the robot in ways that cannot be undone (e-stop while moving, restart)
start their own (about 0.5 s). Every wait is bounded; the measured figures are printed (``-s`` not needed).

The last tests are regression tests of bugs found and fixed (e-stop freezing the path, state and rejections
reporting the loop's current mode, 64-waypoint loads, unknown verbs rejected with a reason).
"""

from __future__ import annotations

import contextlib
import gc
import json
import math
import shutil
import subprocess
import threading
import time

import numpy as np
import pytest
import zenoh
from cspr.bus import contract
from cspr.core_service import VALID_COMMANDS
from cspr.settings import DEFAULT_SCHEMAS_DIR
from zenoh_procs import (
    HOME,
    Collector,
    Rig,
    ServiceProc,
    alive_tokens,
    client,
    free_port,
    get_json,
    percentiles_ms,
    seq_gaps,
    service_argv,
    service_env,
)

RID = "t-core"
M = 8  # CoGiRo's cables
PER_CABLE = (
    ("cable_lengths",),
    ("tensions", "commanded"),
    ("tensions", "simulated"),
    ("tensions", "t_min"),
    ("tensions", "t_max"),
)
#: Modes and their valid commands as documented in cspr/robot_service.h (independent of the code's table).
SPEC = {
    "idle": {"load", "home", "estop"},
    "ready": {"load", "start", "home", "abort", "estop"},
    "running": {"pause", "abort", "estop"},
    "paused": {"resume", "abort", "estop"},
    "stopping": {"estop"},
    "faulted": {"reset", "estop"},
    "estopped": {"reset"},
}
#: A motion that stays in mode running for several seconds (0.1 m/s), started from wherever the robot holds.
SLOW_LIMITS = {"v_max_lin": 0.1, "a_max_lin": 0.5}
#: A short motion (about 0.5 s for 0.1 m).
QUICK_LIMITS = {"v_max_lin": 1.0, "a_max_lin": 2.0}


@contextlib.contextmanager
def no_gc():
    """The garbage collector of this (client) process off for a measurement window."""
    was = gc.isenabled()
    gc.collect()
    gc.disable()
    try:
        yield
    finally:
        if was:
            gc.enable()


def report(capsys: pytest.CaptureFixture, text: str) -> None:
    """Print a measured figure to the terminal even when pytest captures output."""
    with capsys.disabled():
        print(f"\n    [bus] {text}", flush=True)


def fmt(p: dict) -> str:
    return f"p50 {p['p50']:.2f} ms, p99 {p['p99']:.2f} ms, max {p['max']:.2f} ms (n={p['n']})"


def away_from(rig: Rig, distance: float = 0.5) -> list[float]:
    """A target pose (m, deg) distance away in x from the held pose, staying within |x| <= 0.5 m."""
    here = rig.tel.last()["pose"]["desired"]
    x = here[0] - distance if here[0] > 0.0 else here[0] + distance
    return [x, here[1], HOME[2], 0.0, 0.0, 0.0]


def start_moving(rig: Rig, limits: dict | None = None, distance: float = 0.5) -> dict:
    """From idle: load and start a motion; returns the load's reply."""
    body: dict = {"waypoints": [away_from(rig, distance)]}
    if limits:
        body["limits"] = limits
    r = rig.ok("load", body, before="idle", after="ready")
    rig.ok("start", before="ready", after="running")
    return r


def provoke_fault(rig: Rig) -> None:
    """From idle: a statically feasible motion whose acceleration the cables cannot produce (down at 10 m/s^2,
    more than g: cables cannot push) -> TD failure -> stopping -> faulted."""
    rig.goto(HOME)
    n = len(rig.events)
    rig.ok("load", {"waypoints": [[0.0, 0.0, 1.0, 0.0, 0.0, 0.0]], "limits": {"a_max_lin": 10.0, "v_max_lin": 5.0}})
    rig.ok("start", after="running")
    rig.wait_event(lambda e: e["kind"] == "mode" and e["mode"] == "faulted", 5.0, n)
    fault = [e for e in rig.events.messages(n) if e["kind"] == "fault"]
    assert fault and "td_failure" in fault[0]["detail"], rig.event_summary(n)


def drive_to(rig: Rig, mode: str) -> None:
    """From idle: into mode (running and stopping last long enough for a few commands); returns once the mode's
    event arrived (events are published after the reply)."""
    if mode == "idle":
        return
    n = len(rig.events)
    if mode == "ready":
        rig.ok("load", {"waypoints": [away_from(rig)]}, after="ready")
    elif mode == "running":
        start_moving(rig, SLOW_LIMITS)
    elif mode == "paused":
        start_moving(rig, SLOW_LIMITS)
        rig.ok("pause", before="running", after="paused")
    elif mode == "stopping":
        start_moving(rig)  # default limits: stopping ramps down over 0.5 s
        rig.wait_tel(lambda m: abs(m["velocity"]["desired"][0]) > 0.1, 3.0)
        rig.ok("abort", before="running", after="stopping")
    elif mode == "estopped":
        rig.ok("estop", before="idle", after="estopped")
    elif mode == "faulted":
        provoke_fault(rig)
    else:
        raise ValueError(mode)
    rig.wait_event(lambda e: e["kind"] == "mode" and e["mode"] == mode, 2.0, n)


def valid_body(rig: Rig, verb: str) -> dict | None:
    """A well-formed request for verb (so that a rejection can only come from the mode)."""
    if verb == "load":
        return {"waypoints": [away_from(rig, 0.05)]}
    return None


# --- fixtures -------------------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def rig():
    r = Rig.start(RID)
    yield r
    r.close()


@pytest.fixture
def idle_rig(rig):
    rig.to_idle()
    assert rig.tel.last()["stop_reasons"] == [], rig.last_summary()
    return rig


@pytest.fixture
def own_rig(request):
    """A control service of its own (for what cannot be undone on the shared one)."""
    r = Rig.start(f"t-{request.node.name.split('[')[0].removeprefix('test_').replace('_', '-')[:40]}")
    yield r
    r.close()


# --- 1. telemetry ---------------------------------------------------------------------------------------------------
def test_a_session_takes_in_telemetry_at_its_intake_rate(rig):
    """BusConfig.intake_hz (the job service's, cspr.jobs.service.open_bus): a session that asks for at most 25 Hz
    of the robot's telemetry gets about that many messages a second, consecutive ones of the service's stream,
    while a session without it gets all 200 Hz."""
    from cspr.bus.zenoh_config import BusConfig, open_session

    intake = ((contract.key_telemetry(rig.rid), 25.0),)
    slow = open_session(BusConfig(listen=(), connect=(rig.service.endpoint,), intake_hz=intake))
    try:
        got = Collector()
        sub = slow.declare_subscriber(contract.key_telemetry(rig.rid), got)
        assert got.wait_count(1, 5.0)
        n_slow, n_all = len(got), len(rig.tel)
        time.sleep(2.0)
        n_slow, n_all = len(got) - n_slow, len(rig.tel) - n_all
        sub.undeclare()
    finally:
        slow.close()
    assert 300 <= n_all <= 440, n_all  # 200 Hz
    assert 40 <= n_slow <= 56, n_slow  # 25 Hz: 50 in 2 s
    seqs = [m["seq"] for m in got.messages()]
    assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)


def test_intake_rates_are_checked():
    from cspr.bus.zenoh_config import BusConfig

    cfg = BusConfig(listen=(), intake_hz=(("cspr/a/telemetry", 40), ("cspr/b/telemetry", 12.5)))
    rules = json.loads(cfg.to_zenoh().get_json("downsampling"))[0]
    assert rules["flows"] == ["ingress"] and rules["messages"] == ["put"]
    assert rules["rules"] == [
        {"key_expr": "cspr/a/telemetry", "freq": 40.0},
        {"key_expr": "cspr/b/telemetry", "freq": 12.5},
    ]
    for bad in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="intake rate of cspr/a/telemetry"):
            BusConfig(listen=(), intake_hz=(("cspr/a/telemetry", bad),))


def test_telemetry_rate_loss_schema_and_latency(rig, capsys):
    with no_gc():  # a full collection of this process takes 50-150 ms: it would be measured as bus latency
        i0 = len(rig.tel)
        time.sleep(3.0)
        items = rig.tel.snapshot(i0)
    msgs = [m for _, m in items]
    assert len(items) > 10, rig.service.log()
    span = items[-1][0] - items[0][0]
    rate = (len(items) - 1) / span
    missing, bad_order = seq_gaps(msgs)
    latency = percentiles_ms(t - m["wall_time"] for t, m in items)
    gaps = percentiles_ms(np.diff([m["wall_time"] for m in msgs]))
    report(capsys, f"telemetry: {rate:.1f} Hz over {span:.2f} s, {len(items)} messages, {missing} lost")
    report(capsys, f"telemetry latency wall_time -> receive: {fmt(latency)}")
    report(capsys, f"telemetry publish interval (wall_time steps, the control service's pump): {fmt(gaps)}")
    assert rate >= 100.0
    assert missing == 0 and bad_order == 0, f"seq gaps: {missing} missing, {bad_order} out of order"
    assert msgs[-1]["seq"] - msgs[0]["seq"] == len(msgs) - 1
    assert not rig.tel.errors
    assert set(rig.tel.keys[i0:]) == {contract.key_telemetry(RID)}
    step = max(1, len(msgs) // 50)
    for m in msgs[::step]:
        contract.validate("telemetry", m)
        assert m["robot_id"] == RID and m["schema"] == "cspr.telemetry/1"
        for path in PER_CABLE:
            value = m
            for p in path:
                value = value[p]
            assert len(value) == M, path
        assert m["loop"]["rate_hz"] == 2000.0
    assert math.isfinite(latency["p99"]) and latency["p50"] >= 0.0


# --- 2. state and command round trips -------------------------------------------------------------------------------
def test_state_and_command_round_trips(idle_rig, capsys):
    rig = idle_rig
    st = rig.state()
    contract.validate("state", st)
    assert st["robot_id"] == RID and st["mode"] == "idle"
    assert set(st["valid_commands"]) == SPEC["idle"]
    assert st["robot"]["name"] == "cogiro" and st["robot"]["m"] == M
    assert st["zenoh"]["listen"] == [rig.service.endpoint] and st["zenoh"]["multicast"] is False
    assert st["uptime_s"] > 0.0
    with no_gc():
        rtt_state = []
        for _ in range(50):
            reply, rtt = get_json(rig.session, contract.key_state(RID))
            assert reply is not None and reply["mode"] == "idle"
            rtt_state.append(rtt)
        contract.validate("state", reply)
        rtt_start = []
        for i in range(20):
            r, rtt = rig.cmd_rtt("start", {"request_id": f"rtt-{i}"})
            assert not r["accepted"] and r["reason"] == "'start' is not valid in mode 'idle'"
            assert r["request_id"] == f"rtt-{i}" and r["mode_before"] == r["mode"] == "idle"
            rtt_start.append(rtt)
    p_state, p_start = percentiles_ms(rtt_state), percentiles_ms(rtt_start)
    report(capsys, f"state query RTT: {fmt(p_state)}")
    report(capsys, f"rejected start RTT: {fmt(p_start)}")
    assert p_state["max"] < 1000.0 and p_start["max"] < 1000.0


def test_concurrent_commands_get_their_own_replies(idle_rig, capsys):
    """8 client threads at once: every request gets one reply, its own (request_id), and telemetry keeps flowing."""
    rig = idle_rig
    i0 = len(rig.tel)
    errors: list[str] = []
    rtts: list[float] = []
    lock = threading.Lock()

    def worker(k: int) -> None:
        for i in range(25):
            rid = f"w{k}-{i}"
            try:
                verb = ("start", "pause", "resume", "reset")[i % 4]
                r, rtt = rig.cmd_rtt(verb, {"request_id": rid})
                if r["request_id"] != rid or r["accepted"] or r["reason"] != f"'{verb}' is not valid in mode 'idle'":
                    errors.append(f"{rid}: {r}")
                with lock:
                    rtts.append(rtt)
            except Exception as exc:
                errors.append(f"{rid}: {exc!r}")

    threads = [threading.Thread(target=worker, args=(k,)) for k in range(8)]
    t0 = time.monotonic()
    for t in threads:
        t.start()
    for t in threads:
        t.join(30.0)
    elapsed = time.monotonic() - t0
    assert not any(t.is_alive() for t in threads)
    assert not errors, errors[:5]
    p = percentiles_ms(rtts)
    report(capsys, f"200 commands from 8 threads in {elapsed:.2f} s: RTT {fmt(p)}")
    missing, bad = seq_gaps(rig.tel.messages(i0))
    assert missing == 0 and bad == 0
    assert rig.state()["mode"] == "idle"


def test_concurrent_estops_each_get_their_own_reply(idle_rig):
    """E-stops from the bus are answered by whichever thread drains the loop's reply (core_service._estop_query),
    not by the Zenoh thread that received them: 8 threads e-stop at once, each gets one reply with its own
    request_id, in mode estopped (the first accepted; the rest accepted or refused as not valid any more); a
    malformed e-stop is honoured and answered without a request_id; a reset in between comes back through the
    usual path."""
    rig = idle_rig
    replies: dict[str, dict] = {}
    errors: list[str] = []
    lock = threading.Lock()
    barrier = threading.Barrier(8)

    def worker(k: int) -> None:
        rid = f"stop-{k}"
        try:
            barrier.wait(5.0)
            r, _ = rig.cmd_rtt("estop", {"request_id": rid})
            with lock:
                replies[rid] = r
        except Exception as exc:
            errors.append(f"{rid}: {exc!r}")

    for _round in range(3):
        replies.clear()
        threads = [threading.Thread(target=worker, args=(k,)) for k in range(8)]
        for t in threads:
            t.start()
        for t in threads:
            t.join(10.0)
        assert not any(t.is_alive() for t in threads) and not errors, errors[:3]
        assert sorted(replies) == sorted(f"stop-{k}" for k in range(8))
        for rid, r in replies.items():
            assert r["request_id"] == rid and r["verb"] == "estop" and r["mode"] == "estopped", r
            assert r["accepted"] or r["reason"] == "'estop' is not valid in mode 'estopped'", r
        assert sum(r["accepted"] and r["mode_before"] == "idle" for r in replies.values()) == 1, replies
        rig.ok("reset", before="estopped", after="idle")
    r = rig.cmd("estop", b'{"request_id": ')  # not JSON: honoured all the same
    assert r["accepted"] and r["mode"] == "estopped" and r["request_id"] is None, r
    r = rig.cmd("estop", {"request_id": "after"})
    assert r["request_id"] == "after" and not r["accepted"] and r["mode"] == "estopped", r
    rig.ok("reset", before="estopped", after="idle")


# --- 3. modes, transitions, events ----------------------------------------------------------------------------------
def mode_events(rig: Rig, start: int) -> list[str]:
    return [e["mode"] for e in rig.events.messages(start) if e["kind"] == "mode"]


def check_events(rig: Rig, start: int) -> list[dict]:
    evs = rig.events.messages(start)
    for e in evs:
        contract.validate("event", e)
        assert e["robot_id"] == rig.rid
    missing, bad = seq_gaps(evs)
    assert missing == 0 and bad == 0, rig.event_summary(start)
    return evs


def test_load_start_pause_resume_abort(idle_rig):
    rig = idle_rig
    n = len(rig.events)
    load = rig.ok("load", {"waypoints": [away_from(rig)], "limits": SLOW_LIMITS}, before="idle", after="ready")
    rig.ok("start", before="ready", after="running")
    rig.wait_tel(lambda m: m["mode"] == "running" and m["progress"] > 0.0, 2.0)
    rig.ok("pause", before="running", after="paused")
    paused = rig.wait_mode("paused", 1.0)
    assert paused["motion_id"] > 0
    rig.ok("resume", before="paused", after="running")
    rig.wait_mode("running", 1.0)
    rig.ok("abort", before="running", after="stopping")
    rig.wait_event(lambda e: e["kind"] == "mode" and e["mode"] == "idle", 3.0, n)
    assert mode_events(rig, n) == ["ready", "running", "paused", "running", "stopping", "idle"]
    evs = check_events(rig, n)
    kinds = [e["kind"] for e in evs]
    assert "aborted" in kinds and kinds.index("aborted") < len(kinds) - 1  # aborted, then mode idle
    assert "completed" not in kinds
    assert load["mode"] == "ready"
    idle = rig.wait_mode("idle", 1.0)
    assert idle["motion_id"] == 0 and idle["stop_reasons"] == []


def test_abort_in_ready_unloads(idle_rig):
    rig = idle_rig
    n = len(rig.events)
    rig.ok("load", {"waypoints": [away_from(rig)]}, before="idle", after="ready")
    here = rig.tel.last()["pose"]["desired"]
    rig.ok("abort", before="ready", after="idle")
    rig.wait_event(lambda e: e["kind"] == "mode" and e["mode"] == "idle", 2.0, n)
    assert mode_events(rig, n) == ["ready", "idle"]
    check_events(rig, n)
    m = rig.wait_mode("idle", 1.0)
    assert m["motion_id"] == 0
    assert np.allclose(m["pose"]["desired"], here, atol=1e-9)  # nothing moved
    assert rig.cmd("start")["reason"] == "'start' is not valid in mode 'idle'"


def test_reload_in_ready_and_abort_from_paused(idle_rig):
    rig = idle_rig
    n = len(rig.events)
    first = rig.ok("load", {"waypoints": [away_from(rig)], "job_id": "first"}, before="idle", after="ready")
    rig.ok("load", {"waypoints": [away_from(rig)], "limits": SLOW_LIMITS, "job_id": "second"}, before="ready")
    rig.ok("start", before="ready", after="running")
    running = rig.wait_mode("running", 1.0)
    assert running["job_id"] == "second"  # the second load replaced the first
    rig.ok("pause", before="running", after="paused")
    rig.ok("abort", before="paused", after="stopping")
    aborted = rig.wait_event(lambda e: e["kind"] == "aborted", 3.0, n)
    assert aborted["job_id"] == "second"
    rig.wait_event(lambda e: e["kind"] == "mode" and e["mode"] == "idle", 1.0, n)
    assert mode_events(rig, n) == ["ready", "running", "paused", "stopping", "idle"]  # no event for ready -> ready
    check_events(rig, n)
    assert first["mode"] == "ready"


def test_completed_event_carries_the_job_id(idle_rig):
    rig = idle_rig
    n = len(rig.events)
    target = away_from(rig, 0.1)
    load = rig.ok("load", {"waypoints": [target], "limits": QUICK_LIMITS, "job_id": "job-42", "request_id": "r-1"})
    assert load["request_id"] == "r-1" and load["mode"] == "ready"
    rig.ok("start", {"request_id": "r-2"}, before="ready", after="running")
    running = rig.wait_mode("running", 1.0)
    assert running["job_id"] == "job-42" and running["motion_id"] > 0
    done = rig.wait_event(lambda e: e["kind"] == "completed", 5.0, n)
    assert done["job_id"] == "job-42" and done["motion_id"] == running["motion_id"]
    rig.wait_event(lambda e: e["kind"] == "mode" and e["mode"] == "idle", 1.0, n)
    assert mode_events(rig, n) == ["ready", "running", "idle"]
    evs = check_events(rig, n)
    kinds = [e["kind"] for e in evs]
    assert kinds.index("completed") < len(kinds) - 1 and kinds[-1] == "mode"
    assert all(e["job_id"] == "job-42" for e in evs if e["kind"] in ("completed", "progress"))
    idle = rig.wait_mode("idle", 1.0)
    assert idle["job_id"] is None and idle["motion_id"] == 0
    assert np.allclose(idle["pose"]["desired"][:3], target[:3], atol=1e-6)
    assert np.linalg.norm(np.subtract(idle["pose"]["actual"][:3], target[:3])) < 5e-3


def test_completed_event_without_job_id(idle_rig):
    rig = idle_rig
    n = len(rig.events)
    rig.ok("load", {"waypoints": [away_from(rig, 0.1)], "limits": QUICK_LIMITS})
    rig.ok("start")
    done = rig.wait_event(lambda e: e["kind"] == "completed", 5.0, n)
    assert done["job_id"] is None and done["motion_id"] > 0


def test_home(idle_rig):
    rig = idle_rig
    rig.goto([0.3, -0.2, 2.2, 0.0, 0.0, 5.0], **QUICK_LIMITS)
    n = len(rig.events)
    rig.ok("home", {"job_id": "homing", "limits": QUICK_LIMITS}, before="idle", after="running")
    rig.wait_event(lambda e: e["kind"] == "completed" and e["job_id"] == "homing", 10.0, n)
    rig.wait_event(lambda e: e["kind"] == "mode" and e["mode"] == "idle", 1.0, n)
    assert mode_events(rig, n) == ["running", "idle"]
    check_events(rig, n)
    m = rig.wait_mode("idle", 1.0)
    assert np.allclose(m["pose"]["desired"], HOME, atol=1e-6)
    assert np.linalg.norm(np.subtract(m["pose"]["actual"][:3], HOME[:3])) < 5e-3
    # home is also valid in ready (replaces the loaded motion)
    rig.ok("load", {"waypoints": [away_from(rig, 0.1)]}, after="ready")
    rig.ok("home", before="ready", after="running")
    rig.wait_mode("idle", 3.0)


ESTOP_FROM = [mode for mode, valid in SPEC.items() if "estop" in valid]


@pytest.mark.parametrize("mode", ESTOP_FROM)
def test_estop_and_reset_from(idle_rig, mode):
    rig = idle_rig
    drive_to(rig, mode)
    n = len(rig.events)
    r = rig.ok("estop", before=mode, after="estopped")
    # reset at once: the path keeps running under the brakes (see test_estop_freezes_the_path)
    rig.ok("reset", before="estopped", after="idle")
    rig.wait_event(lambda e: e["kind"] == "mode" and e["mode"] == "idle", 2.0, n)
    assert mode_events(rig, n) == ["estopped", "idle"]
    check_events(rig, n)
    m = rig.wait_mode("idle", 1.0)
    assert m["motion_id"] == 0
    time.sleep(0.2)
    assert rig.tel.last()["stop_reasons"] == [], rig.last_summary()  # reset cleared the faults
    assert r["t"] > 0.0


def test_estopped_state_and_brakes(idle_rig):
    rig = idle_rig
    rig.ok("estop", before="idle", after="estopped")
    m = rig.wait_mode("estopped", 1.0)
    time.sleep(0.1)
    st = rig.state()
    assert st["mode"] == "estopped" and st["valid_commands"] == ["reset"]
    # held: at rest the brakes keep the platform where it was
    later = rig.wait_tel(lambda x: x["mode"] == "estopped", 1.0)[1]
    assert np.linalg.norm(np.subtract(later["pose"]["actual"][:3], m["pose"]["actual"][:3])) < 1e-3
    rig.ok("reset", after="idle")


def test_fault_then_reset(idle_rig):
    rig = idle_rig
    n = len(rig.events)
    provoke_fault(rig)
    assert mode_events(rig, n)[-3:] == ["running", "stopping", "faulted"]
    check_events(rig, n)
    faulted = rig.wait_mode("faulted", 1.0)
    assert "td_failure" in faulted["stop_reasons"]
    time.sleep(0.05)
    st = rig.state()
    assert st["mode"] == "faulted" and set(st["valid_commands"]) == SPEC["faulted"]
    assert "td_failure" in st["stop_reasons"]
    assert rig.cmd("resume")["reason"] == "'resume' is not valid in mode 'faulted'"
    rig.ok("reset", before="faulted", after="idle")
    time.sleep(0.2)
    assert rig.tel.last()["stop_reasons"] == [], rig.last_summary()
    rig.goto(HOME)  # and it moves again


@pytest.mark.parametrize("mode", ["idle", "ready", "running", "paused", "stopping", "estopped", "faulted"])
def test_invalid_commands_are_rejected_naming_the_mode(idle_rig, mode):
    rig = idle_rig
    drive_to(rig, mode)
    before = rig.wait_mode(mode, 1.0)["motion_id"]
    invalid = [v for v in contract.VERBS if v not in SPEC[mode]]
    assert invalid
    for verb in invalid:
        r = rig.cmd(verb, valid_body(rig, verb))
        assert not r["accepted"], r
        assert r["reason"] == f"'{verb}' is not valid in mode '{mode}'", r
        assert r["mode_before"] == r["mode"] == mode
    st = rig.state()
    assert st["mode"] == mode and set(st["valid_commands"]) == SPEC[mode]
    if mode != "stopping":
        assert rig.tel.last()["mode"] == mode and rig.tel.last()["motion_id"] == before
    rig.to_idle()


def test_valid_commands_table_matches_the_documented_one():
    """The loop's table (core_service.VALID_COMMANDS, from robot_service.c) is the one of robot_service.h; the
    per-mode test above checks over the bus that every other verb is rejected, the transition tests that these
    are accepted."""
    assert {mode: set(valid) for mode, valid in VALID_COMMANDS.items()} == SPEC
    assert set(SPEC) == set(contract.MODES)


# --- 4. restart -----------------------------------------------------------------------------------------------------
class Liveliness:
    """Liveliness subscriber callback: (monotonic time, kind, key)."""

    def __init__(self) -> None:
        self.items: list[tuple[float, zenoh.SampleKind, str]] = []
        self._cond = threading.Condition()

    def __call__(self, sample: zenoh.Sample) -> None:
        with self._cond:
            self.items.append((time.monotonic(), sample.kind, str(sample.key_expr)))
            self._cond.notify_all()

    def wait(self, kind: zenoh.SampleKind, start: int, timeout: float) -> float | None:
        deadline = time.monotonic() + timeout
        with self._cond:
            while True:
                for t, k, _ in self.items[start:]:
                    if k == kind:
                        return t
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                self._cond.wait(left)


def test_subscriber_survives_core_restart(capsys):
    rid, port = "t-restart", free_port()
    key = contract.key_alive(rid)
    svc = ServiceProc(rid, port).start()
    session = client(port)
    subs = []
    try:
        tel, alive = Collector(), Liveliness()
        subs.append(session.declare_subscriber(contract.key_telemetry(rid), tel))
        subs.append(session.liveliness().declare_subscriber(key, alive, history=True))
        svc.wait_alive(session)
        assert alive.wait(zenoh.SampleKind.PUT, 0, 5.0) is not None
        assert tel.wait_count(20, 5.0)
        for how in ("SIGTERM", "SIGKILL"):
            n_alive = len(alive.items)
            t0 = time.monotonic()
            if how == "SIGTERM":
                assert svc.stop() == 0, svc.log()  # a clean stop
            else:
                svc.proc.kill()
                svc.proc.wait(5.0)
            gone = alive.wait(zenoh.SampleKind.DELETE, n_alive, 5.0)
            assert gone is not None, f"token still there {how}"
            time.sleep(0.3)
            silent_from = len(tel)
            time.sleep(0.3)
            assert len(tel) == silent_from, "telemetry after the control service stopped"
            assert not alive_tokens(session, key, timeout=0.5)
            n_alive, n_tel = len(alive.items), len(tel)
            svc.close()
            svc = ServiceProc(rid, port).start()
            t1 = time.monotonic()
            back = alive.wait(zenoh.SampleKind.PUT, n_alive, 10.0)
            assert back is not None, f"token did not reappear:\n{svc.log()}"
            resumed = tel.wait_for(
                lambda m: True, 10.0, n_tel
            )  # the old control service is silent: this is the new one
            assert resumed is not None, f"telemetry did not resume on the same subscriber:\n{svc.log()}"
            assert resumed[1]["t"] < time.monotonic() - t1 + 0.5  # a new loop clock
            t_res = time.monotonic() - (time.time() - resumed[0])  # receive time on the monotonic clock
            report(
                capsys,
                f"restart ({how}): token gone {1e3 * (gone - t0):.0f} ms after the stop; new process: token back "
                f"after {1e3 * (back - t1):.0f} ms, telemetry after {1e3 * (t_res - t1):.0f} ms",
            )
            assert t_res - t1 < 5.0 and back - t1 < 5.0
            assert resumed[1]["robot_id"] == rid and resumed[1]["mode"] == "idle"
            assert tel.wait_count(len(tel) + 20, 2.0)  # flowing again
            missing, bad = seq_gaps(tel.messages(len(tel) - 20))
            assert missing == 0 and bad == 0
    finally:
        for s in subs:
            s.undeclare()
        session.close()
        svc.close()


# --- 5. two robots --------------------------------------------------------------------------------------------------
def test_two_robots_side_by_side(capsys):
    left, right = ServiceProc("t-left").start(), ServiceProc("t-right").start()
    session = client(left.port, right.port)
    rigs: list[Rig] = []
    try:
        both = Collector()
        sub = session.declare_subscriber("cspr/*/telemetry", both)
        rigs = [Rig(left, session), Rig(right, session)]
        for svc in (left, right):
            svc.wait_alive(session)
        a, b = rigs
        assert a.tel.wait_count(50, 5.0) and b.tel.wait_count(50, 5.0)
        for r in rigs:
            msgs = r.tel.messages()
            assert {m["robot_id"] for m in msgs} == {r.rid}
            assert set(r.tel.keys) == {contract.key_telemetry(r.rid)}
        # the wildcard subscriber hears both robots (its declaration reaches each peer on its own link: wait for it)
        for rid in ("t-left", "t-right"):
            assert both.wait_for(lambda m, rid=rid: m["robot_id"] == rid, 5.0) is not None, f"no telemetry of {rid}"
        for key, m in both.keyed():
            assert contract.parse_key(key) == (m["robot_id"], "telemetry")
        assert {m["robot_id"] for m in both.messages()} == {"t-left", "t-right"}
        tokens = alive_tokens(session, contract.KEY_ALIVE_ALL)
        report(capsys, f"liveliness get {contract.KEY_ALIVE_ALL}: {sorted(tokens)}")
        assert {contract.key_alive("t-left"), contract.key_alive("t-right")} <= set(tokens)
        # a command to one does not change the other
        a.ok("load", {"waypoints": [[0.2, 0.0, 2.0, 0.0, 0.0, 0.0]], "limits": SLOW_LIMITS}, after="ready")
        a.ok("start", after="running")
        a.wait_mode("running", 1.0)
        time.sleep(0.2)
        assert b.state()["mode"] == "idle"
        assert {m["mode"] for m in b.tel.messages()} == {"idle"}
        assert not b.events.messages()
        r = b.cmd("pause")
        assert r["reason"] == "'pause' is not valid in mode 'idle'"  # b is idle, a keeps running
        assert a.tel.last()["mode"] == "running"
        a.ok("abort", after="stopping")
        a.wait_mode("idle", 3.0)
        sub.undeclare()
    finally:
        for r in rigs:
            r.close()
        left.close()
        right.close()
        session.close()


# --- 6. malformed requests ------------------------------------------------------------------------------------------
def _deep() -> bytes:
    return b'{"waypoints": ' + b"[" * 100_000 + b"]" * 100_000 + b"}"


MALFORMED = [
    ("load", b"\xff\xfe\x00\x81 garbage", "not valid UTF-8"),
    ("load", b"this is not json", "invalid JSON"),
    ("load", b"[1, 2, 3]", "expected a JSON object, got list"),
    ("load", b'"load"', "expected a JSON object, got str"),
    ("load", b"42", "expected a JSON object, got int"),
    ("load", b"null", "expected a JSON object"),
    ("load", b'{"waypoints": [[0, 0, 2, 0, 0]]}', "/waypoints/0: 5 items, expected at least 6"),
    ("load", b'{"waypoints": [[0, 0, 2, 0, 0, 0, 0]]}', "/waypoints/0: 7 items, expected at most 6"),
    ("load", b'{"waypoints": []}', "/waypoints: 0 items, expected at least 1"),
    ("load", b'{"waypoints": [[0, 0, NaN, 0, 0, 0]]}', "NaN is not valid JSON"),
    ("load", b'{"waypoints": [[0, 0, Infinity, 0, 0, 0]]}', "Infinity is not valid JSON"),
    ("load", b'{"waypoints": [[0, 0, 2, 0, 0, 0]], "payload_kg": -Infinity}', "-Infinity is not valid JSON"),
    ("load", b'{"waypoints": [[0, 0, 2, 0, 0, 0]], "colour": "red"}', "/colour: unexpected field"),
    ("load", b'{"waypoints": [[0, 0, 2, 0, 0, 0]], "waypoints": [[0, 0, 2, 0, 0, 0]]}', "duplicate field"),
    ("load", b'{"waypoints": "up"}', "/waypoints"),
    ("load", b'{"waypoints": [[0, 0, "2", 0, 0, 0]]}', "/waypoints/0/2"),
    ("load", b'{"waypoints": [[0, 0, 2, 0, 0, 0]], "payload_kg": -1}', "/payload_kg"),
    ("load", b'{"waypoints": [[0, 0, 2, 0, 0, 0]], "angle_unit": "grad"}', "/angle_unit"),
    ("load", b'{"waypoints": [[0, 0, 2, 0, 0, 0]], "limits": {"v_max_lin": 50}}', "/limits/v_max_lin"),
    ("load", b'{"waypoints": [[0, 0, 2, 0, 0, 0]], "limits": {"warp": 9}}', "/limits/warp"),
    ("load", b'{"schema": "cspr.command.start/1", "waypoints": [[0, 0, 2, 0, 0, 0]]}', "/schema"),
    ("load", b'{"schema": "cspr.command.load/2", "waypoints": [[0, 0, 2, 0, 0, 0]]}', "unsupported schema version"),
    ("load", json.dumps({"waypoints": [[0, 0, 2, 0, 0, 0]], "request_id": "x" * 65}).encode(), "/request_id"),
    ("load", b'{"waypoints": [[0, 0, 2, 0, 0, 0]], "robot_id": "other-robot"}', "addressed to robot 'other-robot'"),
    ("load", b'{"waypoints": [[0, 0, 2, 0, 0, 0]], "robot_id": "Not/Valid"}', "/robot_id"),
    ("load", b"{" + b" " * (2 << 20) + b"}", "exceeds 1048576 bytes"),
    ("load", _deep(), "invalid JSON"),
    ("load", b'{"waypoints": [[6.9, 4.9, 5, 0, 0, 0]]}', "waypoint 1 [6.9 4.9 5.  0.  0.  0. ] (m, deg): no admiss"),
    ("load", b'{"waypoints": [[8, 0, 2, 0, 0, 0]]}', "coordinate 0 outside the pose limits [-7, 7]"),
    ("load", b'{"waypoints": [[0, 0, 2, 0, 0, 90]], "payload_kg": 1000}', "no admissible tensions with 1091.06 kg"),
    ("load", b'{"waypoints": [[0, 0, 2, 0, 0, 0], [0, 0, 4.8, 0, 0, 0]]}', "waypoint 2"),
    ("start", b'{"waypoints": [[0, 0, 2, 0, 0, 0]]}', "/waypoints: unexpected field"),
    ("home", b'{"waypoints": [[0, 0, 2, 0, 0, 0]]}', "/waypoints: unexpected field"),
    ("reset", b"garbage", "invalid JSON"),
    ("abort", b"[]", "expected a JSON object"),
]


def test_malformed_requests_are_rejected_without_harm(idle_rig, capsys):
    rig = idle_rig
    i0, t0 = len(rig.tel), time.time()
    failures = []
    for verb, payload, expected in MALFORMED:
        r = rig.cmd(verb, payload)
        if r["accepted"] or expected not in r["reason"] or r["mode"] != "idle" or r["verb"] != verb:
            failures.append(f"{verb} {payload[:60]!r}: expected {expected!r}, got {r}")
    # the reason of a planning error keeps the request id
    r = rig.cmd("load", {"waypoints": [[6.9, 4.9, 5, 0, 0, 0]], "request_id": "r-far"})
    assert not r["accepted"] and r["request_id"] == "r-far"
    # an unknown verb (answered or not: see test_unknown_verb_is_rejected) does no harm
    get_json(rig.session, f"cspr/{RID}/cmd/fly", b"{}", timeout=0.5)
    elapsed = time.time() - t0
    assert not failures, "\n".join(failures)
    assert rig.service.proc.poll() is None, rig.service.log()
    # telemetry kept flowing, without loss, while the control service digested all that
    time.sleep(0.2)
    items = rig.tel.snapshot(i0)
    missing, bad = seq_gaps([m for _, m in items])
    rate = (len(items) - 1) / (items[-1][0] - items[0][0])
    report(capsys, f"{len(MALFORMED)} malformed requests in {elapsed:.2f} s; telemetry meanwhile {rate:.0f} Hz")
    assert missing == 0 and bad == 0 and rate >= 100.0
    assert rig.state()["mode"] == "idle"
    # and a valid motion still runs
    n = len(rig.events)
    rig.ok("load", {"waypoints": [away_from(rig, 0.1)], "limits": QUICK_LIMITS}, before="idle", after="ready")
    rig.ok("start", before="ready", after="running")
    rig.wait_event(lambda e: e["kind"] == "completed", 5.0, n)


# --- 7. e-stop latency ----------------------------------------------------------------------------------------------
def test_estop_latency_while_running(own_rig, capsys):
    rig = own_rig
    rig.ok("load", {"waypoints": [[1.0, 0.0, 2.0, 0.0, 0.0, 0.0]], "limits": {"v_max_lin": 0.25}}, after="ready")
    rig.ok("start", after="running")
    rig.wait_tel(lambda m: m["mode"] == "running" and abs(m["velocity"]["actual"][0]) > 0.2, 5.0)
    with no_gc():
        n_tel, n_ev = len(rig.tel), len(rig.events)
        t0 = time.time()
        r, rtt = rig.cmd_rtt("estop")
        assert r["accepted"] and r["mode_before"] == "running" and r["mode"] == "estopped"
        t_first, first = rig.wait_tel(lambda m: m["mode"] == "estopped", 2.0, n_tel)
        ev = rig.wait_event(lambda e: e["kind"] == "mode" and e["mode"] == "estopped", 2.0, n_ev)
    to_tel = t_first - t0
    report(
        capsys,
        f"e-stop while running at {abs(first['velocity']['actual'][0]):.2f} m/s: command RTT {1e3 * rtt:.2f} ms, "
        f"first 'estopped' telemetry {1e3 * to_tel:.2f} ms after the send (loop time of the decision "
        f"{r['t']:.4f} s, of that sample {first['t']:.4f} s)",
    )
    assert math.isfinite(rtt) and math.isfinite(to_tel) and rtt > 0.0 and to_tel > 0.0
    assert ev["t"] == pytest.approx(r["t"], abs=1e-3)
    # held: the brakes lock the winches; the platform swings a little on the elastic cables, but stays
    time.sleep(0.6)
    window = [(t, np.asarray(m["pose"]["actual"][:3])) for t, m in rig.tel.snapshot(n_tel) if t >= t_first]
    window = [(t, x) for t, x in window if t <= t_first + 0.5]
    assert len(window) > 50
    x0 = window[0][1]
    excursion = max(np.linalg.norm(x - x0) for _, x in window)
    drift = np.linalg.norm(np.mean([x for _, x in window], axis=0) - x0)
    report(
        capsys,
        f"after the e-stop, over 0.5 s: pose.actual within {1e3 * excursion:.2f} mm of the first 'estopped' "
        f"sample (mean offset {1e3 * drift:.2f} mm)",
    )
    assert excursion < 5e-3
    assert all(m["mode"] == "estopped" for t, m in rig.tel.snapshot(n_tel) if t >= t_first)


def test_svc_wait_wakes_on_each_push_and_releases_the_gil():
    """The pump's primitive: svc_wait returns when the loop pushed telemetry (every 10th tick at 200 Hz), at once on
    an old sequence, on timeout with nothing pushed (loop not started), and another Python thread runs meanwhile
    (the GIL is released while it sleeps)."""
    from cspr import _core
    from cspr.bus import BusConfig
    from cspr.core_service import ControlService
    from cspr.robot import Robot

    svc = ControlService(Robot.load("cogiro"), BusConfig())._svc
    seen = _core.svc_wake_seq(svc)
    assert _core.svc_wait(svc, seen, 0.05) == seen  # not started: nothing pushed, a timeout
    counted = []
    stop = threading.Event()

    def spin() -> None:  # pure Python: runs only while the waiting thread does not hold the GIL
        n = 0
        while not stop.is_set():
            n += 1
        counted.append(n)

    th = threading.Thread(target=spin)
    th.start()
    try:
        assert _core.svc_wait(svc, seen, 0.2) == seen
    finally:
        stop.set()
        th.join()
    assert counted[0] > 1000, "the other thread ran while svc_wait slept"
    assert _core.svc_start(svc)["status"] == 0
    try:
        records, wakes = [], 0
        deadline = time.monotonic() + 10.0
        while len(records) < 40 and time.monotonic() < deadline:
            now = _core.svc_wait(svc, seen, 2.0)
            assert now != seen, "the running loop woke the waiter within 2 s"
            seen = now
            wakes += 1
            records += _core.svc_poll_telemetry(svc, 256)
        assert len(records) >= 40 and wakes >= 1
        assert set(np.diff([r["tick"] for r in records]).tolist()) == {10}, "every record, in order"
        old = (seen - 1) & 0xFFFFFFFF
        assert _core.svc_wait(svc, old, 1.0) != old  # an old sequence: returns at once with a newer one
    finally:
        _core.svc_stop(svc)
    t0 = time.monotonic()
    last = _core.svc_wake_seq(svc)
    assert _core.svc_wait(svc, last, 0.05) == last  # stopped: nothing more is pushed
    assert time.monotonic() - t0 < 5.0


def test_telemetry_at_500_hz_none_lost(capsys):
    """--telemetry-hz 500 on the 2 kHz loop: one record every 4th tick, each published (no seq gap, none dropped
    by the ring), loop times exactly 2 ms apart, wall_time the loop's sampling time (before the receive)."""
    r = Rig.start("t-tel-500", extra=["--telemetry-hz", "500"])
    try:
        with no_gc():
            time.sleep(0.5)  # what queued in this process during no_gc's collection is not the bus's latency
            i0 = len(r.tel)
            time.sleep(2.0)
            items = r.tel.snapshot(i0)
    finally:
        r.close()
    msgs = [m for _, m in items]
    assert len(msgs) > 100, "telemetry at 500 Hz"
    missing, bad_order = seq_gaps(msgs)
    assert missing == 0 and bad_order == 0, f"seq gaps: {missing} missing, {bad_order} out of order"
    steps = np.diff([m["t"] for m in msgs])
    assert np.allclose(steps, 4 / 2000.0, atol=1e-9), f"loop-time steps {steps.min()} .. {steps.max()} s"
    assert msgs[-1]["loop"]["telemetry_dropped"] == msgs[0]["loop"]["telemetry_dropped"]
    assert all(t >= m["wall_time"] for t, m in items), "wall_time is stamped by the loop, before the receive"
    lat = percentiles_ms(t - m["wall_time"] for t, m in items)
    span = items[-1][0] - items[0][0]
    size = len(contract.encode(msgs[-1]))
    report(
        capsys,
        f"telemetry --telemetry-hz 500: {(len(items) - 1) / span:.1f} Hz received, {size} B, "
        f"loop sample -> receive {fmt(lat)}",
    )


def test_commands_answered_while_telemetry_flows(idle_rig, capsys):
    """100 e-stop / reset pairs while telemetry flows: every command answered with its own reply, the loop's
    'estopped' event stamped between the send and the reply's arrival (the loop acted before the reply left),
    events in order, no telemetry lost."""
    rig = idle_rig
    n = 100
    to_loop, rtt_estop, rtt_reset = [], [], []
    with no_gc():
        i_tel, i_ev = len(rig.tel), len(rig.events)
        for i in range(n):
            e0 = len(rig.events)
            sent = time.time()
            r, rtt = rig.cmd_rtt("estop", {"request_id": f"e-{i}"})
            received = time.time()
            assert r["accepted"] and r["mode"] == "estopped" and r["request_id"] == f"e-{i}", r
            hit = rig.wait_event(lambda e: e["kind"] == "mode" and e["mode"] == "estopped", 2.0, e0)
            assert sent <= hit["wall_time"] <= received, (sent, hit["wall_time"], received)
            to_loop.append(hit["wall_time"] - sent)
            rtt_estop.append(rtt)
            r, rtt = rig.cmd_rtt("reset", {"request_id": f"r-{i}"})
            assert r["accepted"] and r["mode"] == "idle" and r["request_id"] == f"r-{i}", r
            rtt_reset.append(rtt)
        time.sleep(0.1)
        tel, events = rig.tel.messages(i_tel), rig.events.messages(i_ev)
    modes = [e["mode"] for e in events if e["kind"] == "mode"]
    assert modes == ["estopped", "idle"] * n, modes[:6]
    assert [e["seq"] for e in events] == list(range(events[0]["seq"], events[0]["seq"] + len(events)))
    assert seq_gaps(tel) == (0, 0)
    report(capsys, f"e-stop request -> loop braked (event wall_time): {fmt(percentiles_ms(to_loop))}")
    report(capsys, f"e-stop RTT: {fmt(percentiles_ms(rtt_estop))}; reset RTT: {fmt(percentiles_ms(rtt_reset))}")


# --- 8. the CLI -----------------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "listen, message",
    [
        ("foo", "invalid listen endpoint 'foo'"),
        ("tcp/127.0.0.1", "invalid listen endpoint 'tcp/127.0.0.1'"),
        ("tcp/127.0.0.1:99999", "port 99999 out of range"),
        ("tcp/127.0.0.1:7447; rm -rf /", "invalid listen endpoint"),
    ],
)
def test_cli_bad_listen_endpoint(listen, message):
    argv = [*service_argv("t-cli", None), "--listen", listen]
    p = subprocess.run(argv, capture_output=True, text=True, timeout=30, env=service_env(), stdin=subprocess.DEVNULL)
    assert p.returncode == 1, p.stderr
    assert message in p.stderr, p.stderr
    assert "Traceback" not in p.stderr


def test_cli_bad_robot_id():
    p = subprocess.run(
        service_argv("Not/Valid", free_port()), capture_output=True, text=True, timeout=30, env=service_env()
    )
    assert p.returncode == 1 and "invalid robot id 'Not/Valid'" in p.stderr, p.stderr


def test_cli_refuses_schemas_that_lack_a_core_verb(tmp_path):
    """A deployment whose schema folder lacks a verb the C core has: the control service does not start (rather
    than rejecting that verb's commands as malformed later), and says which file is missing."""
    target = tmp_path / "bus" / "v1"
    shutil.copytree(DEFAULT_SCHEMAS_DIR / "bus" / "v1", target)
    (target / "command.reset.schema.json").unlink()
    env = {**service_env(), "CSPR_SCHEMAS_DIR": str(tmp_path)}
    p = subprocess.run(service_argv("t-schemas", free_port()), capture_output=True, text=True, timeout=30, env=env)
    assert p.returncode == 1, p.stderr
    assert "no command.reset.schema.json for the C core's verb 'reset'" in p.stderr, p.stderr
    assert "Traceback" not in p.stderr, p.stderr  # a reasoned refusal, not a crash


def test_cli_port_in_use(rig):
    """The shared control service holds its port: a second one on it exits with the reason (no hang)."""
    t0 = time.monotonic()
    p = subprocess.run(
        service_argv("t-other", rig.service.port), capture_output=True, text=True, timeout=30, env=service_env()
    )
    assert p.returncode != 0, p.stderr
    assert "Address already in use" in p.stderr and rig.service.endpoint in p.stderr, p.stderr
    assert "Traceback" not in p.stderr
    assert time.monotonic() - t0 < 20.0
    assert rig.service.proc.poll() is None  # the first one is unharmed
    assert rig.state()["robot_id"] == RID


# --- known bugs -----------------------------------------------------------------------------------------------------
def test_estop_freezes_the_path_and_reset_holds_the_platform(own_rig):
    rig = own_rig
    rig.ok("load", {"waypoints": [[1.0, 0.0, 2.0, 0.0, 0.0, 0.0]]}, after="ready")
    rig.ok("start", after="running")
    rig.wait_tel(lambda m: abs(m["velocity"]["actual"][0]) > 0.3, 5.0)
    rig.ok("estop", after="estopped")
    first = rig.wait_mode("estopped", 1.0)
    time.sleep(1.0)
    held = rig.tel.last()
    drift = np.linalg.norm(np.subtract(held["pose"]["desired"][:3], first["pose"]["desired"][:3]))
    rig.ok("reset", before="estopped", after="idle")
    time.sleep(1.0)
    after = rig.tel.last()
    jump = np.linalg.norm(np.subtract(after["pose"]["actual"][:3], held["pose"]["actual"][:3]))
    problems = []
    if drift > 1e-3:
        problems.append(f"desired pose moved {1e3 * drift:.1f} mm under the brakes")
    if held["stop_reasons"]:
        problems.append(f"stop reasons while e-stopped at rest: {held['stop_reasons']}")
    if jump > 5e-3:
        problems.append(f"platform moved {1e3 * jump:.1f} mm after reset, with no motion commanded")
    if after["stop_reasons"]:
        problems.append(f"stop reasons in idle after reset: {after['stop_reasons']}")
    assert not problems, "; ".join(problems)


def test_state_mode_follows_the_replies(idle_rig):
    rig = idle_rig
    stale = []
    for _ in range(15):
        r = rig.ok("load", {"waypoints": [away_from(rig, 0.1)]}, after="ready")
        st = rig.state()
        if st["mode"] != r["mode"] or "start" not in st["valid_commands"]:
            stale.append((r["mode"], st["mode"], st["valid_commands"]))
        r = rig.ok("abort", after="idle")
        st = rig.state()
        if st["mode"] != r["mode"]:
            stale.append((r["mode"], st["mode"], st["valid_commands"]))
    assert not stale, f"{len(stale)} of 30 state replies behind the command reply, e.g. {stale[0]}"


def test_rejection_reports_the_current_mode(idle_rig):
    rig = idle_rig
    stale = []
    for _ in range(15):
        rig.ok("load", {"waypoints": [away_from(rig, 0.1)]}, after="ready")
        r = rig.cmd("load", b"not json")
        if r["mode"] != "ready":
            stale.append(r["mode"])
        rig.ok("abort", after="idle")
    assert not stale, f"{len(stale)} of 15 rejections of a malformed load in mode 'ready' said {stale[0]!r}"


def test_unknown_verb_is_rejected(idle_rig):
    reply, _ = get_json(idle_rig.session, f"cspr/{RID}/cmd/fly", b"{}", timeout=1.0)
    assert reply is not None, "no reply to cspr/t-core/cmd/fly within 1 s"
    contract.validate("reply", reply)
    assert not reply["accepted"] and reply["verb"] == "fly" and "unknown command 'fly'" in reply["reason"]


def test_load_of_64_waypoints_is_accepted(idle_rig):
    rig = idle_rig
    angles = np.linspace(0.0, 2.0 * np.pi, 64)
    wp = [[0.1 * math.cos(a), 0.1 * math.sin(a), 2.0, 0.0, 0.0, 0.0] for a in angles]
    r = rig.cmd("load", {"waypoints": wp})
    assert r["accepted"], r["reason"]
    rig.ok("abort", after="idle")


def test_motions_with_payloads_run(own_rig):
    """Payloads up to CoGiRo's 500 kg near the centre, and back to none: each load changes the masses (ramped by the
    loop since 2d90cdb; a step used to fault the TD at >= 200 kg), and each motion completes, started at once."""
    rig = own_rig
    for payload in (300, 500, 0):
        n = len(rig.events)
        body = {"waypoints": [away_from(rig, 0.1)], "payload_kg": payload, "limits": QUICK_LIMITS}
        rig.ok("load", body, before="idle", after="ready")
        rig.ok("start", before="ready", after="running")
        hit = rig.events.wait_for(lambda e: e["kind"] in ("completed", "fault"), 5.0, n)
        assert hit is not None and hit[1]["kind"] == "completed", (payload, rig.event_summary(n))
        idle = rig.wait_mode("idle", 2.0)
        assert idle["payload_kg"] == payload and idle["stop_reasons"] == [], (payload, rig.last_summary())


# --- every published message is the contract's ----------------------------------------------------------------------
def check_td_geometry(m: dict) -> None:
    """The telemetry's td.tp and td.nullspace are the TD's own (the paper's t = tp + N lambda): N orthonormal, the
    commanded tensions at the centroid, every polygon vertex admissible and on (at least) two cables' limit lines."""
    td = m["td"]
    tp, n_basis = np.asarray(td["tp"]), np.asarray(td["nullspace"])
    t_min, t_max = np.asarray(m["tensions"]["t_min"]), np.asarray(m["tensions"]["t_max"])
    assert tp.shape == (M,) and n_basis.shape == (M, 2)
    np.testing.assert_allclose(n_basis.T @ n_basis, np.eye(2), atol=1e-9)
    tol = 1e-6 * float(t_max.max())  # [N]
    np.testing.assert_allclose(tp + n_basis @ np.asarray(td["centroid"]), m["tensions"]["commanded"], atol=tol)
    for v in td["vertices"]:
        t = tp + n_basis @ np.asarray(v)
        assert np.all(t >= t_min - tol) and np.all(t <= t_max + tol), (v, t)
        active = np.count_nonzero(np.isclose(t, t_min, atol=tol) | np.isclose(t, t_max, atol=tol))
        assert active >= 2, (v, t)


def test_published_messages_validate_against_the_schemas(own_rig, capsys):
    """A control service of its own, driven through completed, aborted, e-stopped and faulted motions, rejections,
    malformed requests and state queries: every telemetry, event, reply and state message it published validates
    against the JSON Schemas (the builders make them valid by construction; this is where that is checked), and
    the state's last_motion follows each finished motion."""
    rig = own_rig
    states = [rig.state()]
    assert states[0]["last_motion"] is None  # nothing finished yet

    def last_motion() -> dict:
        st = rig.state()
        states.append(st)
        return st["last_motion"]

    # completed motions through two waypoints (progress events), each of its own job
    for i in range(4):
        n = len(rig.events)
        here = rig.tel.last()["pose"]["desired"]
        x = -0.05 if here[0] > 0.0 else 0.05
        wps = [[x, 0.02 * i, HOME[2], 0.0, 0.0, 0.0], [x, 0.02 * i + 0.05, HOME[2], 0.0, 0.0, 2.0]]
        rig.ok("load", {"waypoints": wps, "limits": QUICK_LIMITS, "job_id": f"job-s{i}"}, after="ready")
        loaded = rig.state()
        states.append(loaded)
        # the state names the loaded motion's planned path: the held pose, then the waypoints (deg -> rad)
        path = np.asarray(loaded["motion"]["waypoints"])
        assert loaded["mode"] == "ready" and path.shape == (3, 6), loaded["motion"]
        np.testing.assert_allclose(path[0], here, atol=1e-6)
        np.testing.assert_allclose(path[1:, :3], np.asarray(wps)[:, :3], atol=1e-12)
        np.testing.assert_allclose(path[1:, 3:], np.radians(np.asarray(wps)[:, 3:]), atol=1e-12)
        rig.ok("start", after="running")
        done = rig.wait_event(lambda e: e["kind"] == "completed", 5.0, n)
        assert done["motion_id"] == loaded["motion"]["id"]
        rig.wait_event(lambda e: e["kind"] == "mode" and e["mode"] == "idle", 2.0, n)
        lm = last_motion()
        assert lm["id"] == done["motion_id"] and lm["job_id"] == f"job-s{i}" and lm["outcome"] == "completed", lm
        assert abs(lm["t"] - done["t"]) < 0.01, (lm, done)
        assert states[-1]["motion"] is None  # idle: no current motion
    # aborted
    n = len(rig.events)
    rig.ok("load", {"waypoints": [away_from(rig)], "limits": SLOW_LIMITS, "job_id": "job-abort"}, after="ready")
    rig.ok("start", after="running")
    rig.wait_tel(lambda m: m["mode"] == "running" and m["progress"] > 0.0, 2.0)
    rig.ok("pause", after="paused")
    rig.ok("resume", after="running")
    rig.ok("abort", after="stopping")
    aborted = rig.wait_event(lambda e: e["kind"] == "aborted", 3.0, n)
    rig.wait_event(lambda e: e["kind"] == "mode" and e["mode"] == "idle", 2.0, n)
    lm = last_motion()
    assert (lm["id"], lm["job_id"], lm["outcome"]) == (aborted["motion_id"], "job-abort", "aborted"), lm
    # e-stopped while running
    rig.ok("load", {"waypoints": [away_from(rig)], "limits": SLOW_LIMITS, "job_id": "job-estop"}, after="ready")
    rig.ok("start", after="running")
    moving = rig.wait_tel(lambda m: m["mode"] == "running" and m["progress"] > 0.0, 2.0)[1]
    rig.ok("estop", after="estopped")
    lm = last_motion()
    assert (lm["id"], lm["job_id"], lm["outcome"]) == (moving["motion_id"], "job-estop", "estop"), lm
    rig.ok("reset", after="idle")
    # faulted (TD failure)
    n = len(rig.events)
    provoke_fault(rig)
    fault = next(e for e in rig.events.messages(n) if e["kind"] == "fault")
    lm = last_motion()
    assert (lm["id"], lm["outcome"]) == (fault["motion_id"], "fault"), lm
    rig.ok("reset", after="idle")
    rig.goto(HOME)
    # rejections: invalid in the mode, malformed, unknown verb
    for i in range(40):
        assert not rig.cmd("start", {"request_id": f"rej-{i}"})["accepted"]
    for body in (b"{", b'{"waypoints": []}', b'{"waypoints": [[0, 0, 2, 0, 0]]}', b'{"speed": 1}', b"[1, 2]"):
        assert not rig.cmd("load", body)["accepted"]
    unknown, _ = get_json(rig.session, f"cspr/{rig.rid}/cmd/fly", b"{}")
    rig.replies.append(unknown)
    states += [rig.state() for _ in range(150)]
    time.sleep(0.2)  # the last telemetry and events in flight

    tel, events = rig.tel.messages(), rig.events.messages()
    assert not rig.tel.errors and not rig.events.errors
    for m in tel:
        contract.validate("telemetry", m)
    for e in events:
        contract.validate("event", e)
    for r in rig.replies:
        contract.validate("reply", r)
    for st in states:
        contract.validate("state", st)
    # a message the service failed to build or encode would be a gap with an error in its log; a gap without one is
    # the transport dropping under load (test_telemetry_rate_loss_schema_and_latency holds loss itself to 0)
    lost, out_of_order = seq_gaps(tel)
    assert not rig.service.errors(), rig.service.errors()
    assert out_of_order == 0 and lost <= len(tel) // 50, (lost, len(tel))
    assert seq_gaps(events) == (0, 0), rig.event_summary()
    kinds = {e["kind"] for e in events}
    assert {"mode", "completed", "aborted", "fault", "progress"} <= kinds, kinds
    assert {s["last_motion"]["outcome"] for s in states if s["last_motion"]} == set(contract.MOTION_OUTCOMES)
    accepted = [r for r in rig.replies if r["accepted"]]
    assert len(accepted) > 20 and len(rig.replies) - len(accepted) > 40
    no_basis = [m for m in tel if "tp" not in m["td"]]
    # left out only where there is nothing to draw: no polygon either (held tensions, brakes)
    assert all(not m["td"]["vertices"] and m["td"]["centroid"] is None for m in no_basis), no_basis[:1]
    assert len(no_basis) < len(tel) // 2
    with_polygon = [m for m in tel if m["td"]["status"] == "ok" and m["td"]["centroid"] and not m["faults"]]
    assert len(with_polygon) > 100
    for m in with_polygon[:: max(1, len(with_polygon) // 200)]:
        check_td_geometry(m)
    report(
        capsys,
        f"validated {len(tel)} telemetry, {len(events)} events ({', '.join(sorted(kinds))}), {len(rig.replies)} "
        f"replies ({len(accepted)} accepted), {len(states)} states; {lost} telemetry lost in transport",
    )
