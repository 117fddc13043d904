"""The fault-injection soak, short (about a minute of faults): ``python -m cspr.soak`` as `make soak` runs it.

Two `cspr core`, two `cspr api` on one PostgreSQL database, one router; every fault kind is injected at least once
(the first cycle of the schedule is a shuffle of all kinds). Nothing may be lost or run twice, no commanded tension
may leave [t_min, t_max], no request may get a 5xx, every e-stop sent to a reachable robot must be honoured.
"""

from __future__ import annotations

import json
import subprocess
import sys

from cspr.soak.run import FAULT_KINDS

SOAK_S = 55.0
DRAIN_S = 90.0


def test_short_soak_loses_nothing(postgres, tmp_path):
    url = postgres.create_database("soak")
    out = tmp_path / "soak.json"
    p = subprocess.run(
        [
            sys.executable,
            "-m",
            "cspr.soak",
            "--seconds",
            str(SOAK_S),
            "--drain",
            str(DRAIN_S),
            "--seed",
            "7",
            "--database-url",
            url,
            "--out",
            str(out),
            "--max-requests",
            "20000",
            "--gap",
            "1.5",
            "4",
        ],
        capture_output=True,
        text=True,
        timeout=SOAK_S + DRAIN_S + 240,
    )
    assert p.returncode == 0, p.stderr[-4000:]
    last = p.stdout.strip().splitlines()[-1]
    r = json.loads(last)
    assert json.loads(out.read_text()) == r
    print("\nsoak:", last)
    for key in ("lost", "run_twice", "motions_loaded_twice", "tension_out_of_bounds", "api_5xx", "unfinished"):
        assert r[key] == 0, (key, r)
    assert r["submitted"] >= 5 and r["succeeded"] >= 3, r
    assert r["submitted"] == r["succeeded"] + r["failed"] + r["interrupted"] + r["cancelled"], r
    assert set(FAULT_KINDS) - {"estop"} <= set(r["faults"]), r["faults"]
    assert r["estops_honoured"] == r["estops_sent"], r
    assert r["tension_samples"] > 1000, r
    assert r["lease_polls"] > 100 and r["lease_poll_errors"] == 0, r
    # a killed dispatcher is replaced at once on the same host (its lease holder is a dead local process)
    assert r["longest_undispatched_s"] < 30, r
    # every job that ended interrupted has at least one interruption with its cause
    assert sum(r["interruptions"].values()) >= r["interrupted"], r


def _job(*states: str) -> dict:
    return {"state": states[-1], "transitions": [{"to_state": s} for s in states]}


def test_the_counts_can_fail(tmp_path):
    """The soak's own accounting on made-up histories and telemetry: each zero key can become non-zero."""
    from cspr.soak.run import Soak

    s = Soak(1.0, 0, tmp_path, "sqlite://", 10)
    jobs = {
        "ok": _job("queued", "dispatched", "running", "succeeded"),
        "requeued": _job(
            "queued", "dispatched", "running", "interrupted", "queued", "dispatched", "running", "succeeded"
        ),
        "twice": _job("queued", "dispatched", "running", "running", "succeeded"),
        "stuck": _job("queued", "dispatched"),
        "gone": None,
    }
    s.requeues["requeued"] = 1
    for key in ("ok.0", "requeued.0", "requeued.0", "twice.1", "twice.1"):
        s._on_event({"kind": "mode", "mode": "ready", "job_id": key})
    tel = {
        "mode": "running",
        "tensions": {"commanded": [100.0, 5000.0], "t_min": [100.0, 100.0], "t_max": [5000.0] * 2},
    }
    s._on_telemetry("soak-1", tel)
    s._on_telemetry("soak-1", {**tel, "tensions": {**tel["tensions"], "commanded": [99.9, 200.0]}})
    r = s.summary(jobs, 1.0)
    assert (r["lost"], r["unfinished"], r["run_twice"], r["motions_loaded_twice"]) == (1, 1, 1, 1), r
    assert (r["tension_samples"], r["tension_out_of_bounds"]) == (2, 1), r
    assert r["submitted"] == 5 and r["succeeded"] == 3


def test_link_proxy_cuts_and_restores():
    import socket

    from cspr.soak.run import LinkProxy

    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(1)
    proxy = LinkProxy(srv.getsockname()[1])
    proxy.restore()
    c = socket.create_connection(("127.0.0.1", proxy.port), timeout=5)
    peer, _ = srv.accept()
    c.sendall(b"ping")
    assert peer.recv(4) == b"ping"
    proxy.cut()
    assert c.recv(4) == b""  # the link is gone
    try:
        socket.create_connection(("127.0.0.1", proxy.port), timeout=2).close()
        refused = False
    except OSError:
        refused = True
    assert refused
    proxy.restore()
    socket.create_connection(("127.0.0.1", proxy.port), timeout=5).close()
    proxy.cut()
    for sock in (c, peer, srv):
        sock.close()


def test_interruption_causes_follow_the_scheduler_texts():
    """The soak's causes match the scheduler's reasons (a renamed reason must fail here, not silently count as
    "other")."""
    from cspr.jobs.scheduler import _lost_reason
    from cspr.soak.run import interruption_cause

    class J:
        leg = 1

    lost = _lost_reason("soak-1", J(), {"id": 3, "job_id": "j.1", "t": 1_760_000_000.0})  # type: ignore[arg-type]
    assert interruption_cause(lost) == "control_service_restart"
    assert interruption_cause("robot idle without the job on leg 1: outcome lost") == "outcome_lost"
    assert interruption_cause("job service restarted while the job was running (leg 1); ...") == (
        "job_service_reconciliation"
    )
    assert interruption_cause("something new") == "other"
