"""The job service's API in-process (no bus): auth and roles, idempotency, the state machine, queue operations,
error bodies; and schemathesis against /openapi.json (bounded in time) with no 5xx."""

from __future__ import annotations

import shutil
import subprocess
import tempfile
from pathlib import Path

import httpx
import pytest
from cspr.jobs.app import create_app
from cspr.jobs.db import Database
from cspr.jobs.models import TRANSITIONS
from cspr.jobs.security import create_token, hash_token
from cspr.jobs.store import InvalidTransitionError, transition
from cspr.settings import Settings
from fake_bus import FakeBus
from net_helpers import serve_in_thread
from sqlalchemy import text


@pytest.fixture(scope="module")
def server():
    tmp = Path(tempfile.mkdtemp(prefix="cspr-jobs-api-"))
    settings = Settings(data_dir=tmp, api_write_rate_per_s=1000, api_write_burst=1000, api_max_body_bytes=4096)
    app = create_app(settings, bus=FakeBus(accept=("home", "estop")), start_scheduler=False)
    with serve_in_thread(app) as port:
        db = Database(f"sqlite:///{tmp / 'cspr-jobs.sqlite'}")
        tokens = {r: create_token(db, r, f"t-{r}") for r in ("viewer", "operator", "integrator")}
        yield {"url": f"http://127.0.0.1:{port}", "tokens": tokens, "db": db, "tmp": tmp}
    db.close()


def auth(server, role):
    return {"Authorization": f"Bearer {server['tokens'][role]}"}


def body(ref: str, **kw) -> dict:
    b = {
        "client_ref": ref,
        "pick": {"x": 0.5, "y": 0.2, "z": 1.5},
        "place": {"x": -0.5, "y": 0, "z": 1.5},
        "payload_kg": 30,
    }
    b.update(kw)
    return b


def test_tokens_stored_hashed(server):
    with server["db"].session() as s:
        rows = s.execute(text("SELECT token_sha256, prefix FROM api_tokens")).all()
    tok = server["tokens"]["operator"]
    assert (hash_token(tok), tok[:10]) in [tuple(r) for r in rows]
    assert all(tok not in r[0] for r in rows)


def test_auth_and_roles(server):
    u = server["url"]
    assert httpx.get(f"{u}/api/v1/jobs").status_code == 401
    assert httpx.get(f"{u}/api/v1/jobs", headers={"Authorization": "Bearer x"}).status_code == 401
    assert httpx.get(f"{u}/api/v1/jobs", headers={"Authorization": "Basic x"}).status_code == 401
    assert httpx.get(f"{u}/api/v1/jobs", headers=auth(server, "viewer")).status_code == 200
    r = httpx.post(f"{u}/api/v1/jobs", json=body("a-1"), headers=auth(server, "viewer"))
    assert r.status_code == 403 and r.json()["errors"][0]["error_type"] == "forbidden"
    assert httpx.post(f"{u}/api/v1/jobs", json=body("a-1"), headers=auth(server, "integrator")).status_code == 201
    who = httpx.get(f"{u}/api/v1/whoami", headers=auth(server, "operator")).json()
    assert who == {"name": "t-operator", "role": "operator"}


def test_cors_only_console_origin(server):
    u = server["url"]
    pre = {"Origin": "http://127.0.0.1:5173", "Access-Control-Request-Method": "POST"}
    assert httpx.options(f"{u}/api/v1/jobs", headers=pre).headers.get("access-control-allow-origin")
    evil = {"Origin": "http://evil.example", "Access-Control-Request-Method": "POST"}
    assert "access-control-allow-origin" not in httpx.options(f"{u}/api/v1/jobs", headers=evil).headers


def test_body_limit(server):
    r = httpx.post(f"{server['url']}/api/v1/jobs", content=b"{" + b" " * 5000 + b"}", headers=auth(server, "operator"))
    assert r.status_code == 413 and r.json()["errors"][0]["error_type"] == "request_too_large"


def test_validation_errors_name_the_field(server):
    r = httpx.post(f"{server['url']}/api/v1/jobs", json=body("v-1", payload_kg=-3), headers=auth(server, "operator"))
    assert r.status_code == 422
    err = r.json()["errors"][0]
    assert {"reference_key": "field", "reference_value": "payload_kg"} in err["error_references"]
    r = httpx.post(
        f"{server['url']}/api/v1/jobs",
        json=body("v-2", payload_kg=900, pick={"x": 0, "y": 0, "z": 4}),
        headers=auth(server, "operator"),
    )
    assert r.status_code == 422 and r.json()["errors"][0]["error_type"] == "infeasible_tensions"
    assert httpx.get(f"{server['url']}/api/v1/jobs/nope", headers=auth(server, "viewer")).status_code == 404


def test_a_job_refused_at_its_speed_gets_the_speed_that_passes_and_nothing_is_stored(server):
    # 635 kg at 1 m/s, 10 cm lifts at z = 1 m: every pose holds the load at rest, the lift's acceleration does not.
    # The speed search (a dozen path checks) runs off the event loop; the refusal is the planner's, with its hint.
    u, h = server["url"], auth(server, "operator")
    heights = {"approach_height_m": 0.1, "lift_height_m": 0.1, "retreat_height_m": 0.1}
    heavy = {"pick": {"x": 0, "y": 0, "z": 1.0}, "place": {"x": 0.5, "y": 0, "z": 1.0}, "payload_kg": 635, **heights}
    r = httpx.post(f"{u}/api/v1/jobs", json=body("speed-1", **heavy, speed_m_s=1.0), headers=h)
    assert r.status_code == 422, r.text
    errors = r.json()["errors"]
    assert {e["error_type"] for e in errors} == {"infeasible_dynamics"}
    refs = {q["reference_key"]: q["reference_value"] for q in errors[0]["error_references"]}
    v_ok = float(refs["speed_ok_m_s"])
    assert 0.01 <= v_ok < 1.0 and f"{v_ok:g} m/s" in errors[0]["hint"]
    stored = httpx.get(f"{u}/api/v1/jobs?limit=500", headers=h).json()["items"]
    assert "speed-1" not in {j["client_ref"] for j in stored}
    ok = httpx.post(f"{u}/api/v1/jobs", json=body("speed-2", **heavy, speed_m_s=v_ok), headers=h)
    assert ok.status_code == 201, ok.text


def test_idempotency_and_queue_operations(server):
    u, h = server["url"], auth(server, "operator")
    a = httpx.post(f"{u}/api/v1/jobs", json=body("q-a"), headers=h)
    assert a.status_code == 201
    a = a.json()
    assert httpx.post(f"{u}/api/v1/jobs", json=body("q-a"), headers=h).json()["id"] == a["id"]
    assert httpx.post(f"{u}/api/v1/jobs", json=body("q-a", priority=5), headers=h).status_code == 200
    assert httpx.post(f"{u}/api/v1/jobs", json=body("q-a", payload_kg=31), headers=h).status_code == 409
    b = httpx.post(f"{u}/api/v1/jobs", json=body("q-b", priority=1), headers=h).json()
    c = httpx.post(f"{u}/api/v1/jobs", json=body("q-c"), headers=h).json()
    queue = httpx.get(f"{u}/api/v1/robots/cogiro-1/queue", headers=h).json()["queued"]
    assert queue.index(b["id"]) < queue.index(a["id"]) < queue.index(c["id"])
    httpx.post(f"{u}/api/v1/jobs/{c['id']}/move-to-front", headers=h)
    assert httpx.get(f"{u}/api/v1/robots/cogiro-1/queue", headers=h).json()["queued"][0] == c["id"]
    assert httpx.patch(f"{u}/api/v1/jobs/{a['id']}", json={"priority": 50}, headers=h).json()["priority"] == 50
    assert httpx.get(f"{u}/api/v1/robots/cogiro-1/queue", headers=h).json()["queued"][0] == a["id"]
    assert httpx.delete(f"{u}/api/v1/jobs/{b['id']}", headers=h).json()["state"] == "cancelled"
    assert httpx.delete(f"{u}/api/v1/jobs/{b['id']}", headers=h).status_code == 409
    assert httpx.patch(f"{u}/api/v1/jobs/{b['id']}", json={"priority": 1}, headers=h).status_code == 409
    q = httpx.patch(f"{u}/api/v1/robots/cogiro-1/queue", json={"paused": True, "auto_advance": False}, headers=h)
    assert q.json()["paused"] and not q.json()["auto_advance"]
    page = httpx.get(f"{u}/api/v1/jobs", params={"state": "cancelled", "robot_id": "cogiro-1"}, headers=h).json()
    assert [j["id"] for j in page["items"]] == [b["id"]]
    csv = httpx.get(f"{u}/api/v1/jobs/export.csv", headers=h).text.splitlines()
    assert csv[0].startswith("job_id,client_ref") and any(b["id"] in row and "cancelled" in row for row in csv)


def test_state_machine_table(server):
    from cspr.jobs.store import JobStore

    u, h = server["url"], auth(server, "operator")
    j = httpx.post(f"{u}/api/v1/jobs", json=body("sm-1"), headers=h).json()
    store = JobStore(server["db"])
    from cspr.jobs.models import Job

    with server["db"].session() as s:
        row = s.get(Job, j["id"])
        with pytest.raises(InvalidTransitionError):
            transition(s, row, "succeeded", "not dispatched yet")
        transition(s, row, "dispatched", "test")
        transition(s, row, "running", "test")
        transition(s, row, "succeeded", "test")
        for to in TRANSITIONS:
            with pytest.raises(InvalidTransitionError):
                transition(s, row, to, "terminal")
        s.commit()
    done = store.get(j["id"])
    assert [t.to_state for t in done.transitions] == ["queued", "dispatched", "running", "succeeded"]
    assert done.started_at and done.finished_at


def test_robot_commands_relay_and_409(server):
    u, h = server["url"], auth(server, "operator")
    assert httpx.post(f"{u}/api/v1/robots/cogiro-1/commands/estop", headers=h).json()["accepted"]
    r = httpx.post(f"{u}/api/v1/robots/cogiro-1/commands/pause", headers=h)
    assert r.status_code == 409 and r.json()["errors"][0]["error_type"] == "command_rejected"
    assert httpx.post(f"{u}/api/v1/robots/cogiro-1/commands/fly", headers=h).status_code == 422
    assert httpx.post(f"{u}/api/v1/robots/nobot/commands/home", headers=h).status_code == 404
    assert httpx.post(f"{u}/api/v1/robots/cogiro-1/commands/home", headers=auth(server, "viewer")).status_code == 403
    cap = httpx.get(f"{u}/api/v1/robots/cogiro-1/capability", headers=h).json()
    assert cap["payload_max_workspace_kg"] > 0 and cap["units"]["angle"] == "deg"


def test_rate_limit():
    from cspr.jobs.security import RateLimiter

    rl = RateLimiter(rate=2.0, burst=3)
    assert [rl.allow("k")[0] for _ in range(4)] == [True, True, True, False]
    assert rl.allow("other")[0]


@pytest.mark.skipif(shutil.which("st") is None and not Path(".venv/bin/st").exists(), reason="no schemathesis")
def test_schemathesis_no_5xx(server):
    st = shutil.which("st") or str(Path(".venv/bin/st").resolve())
    cmd = [
        st,
        "run",
        f"{server['url']}/openapi.json",
        "--checks",
        "not_a_server_error,status_code_conformance,content_type_conformance,response_schema_conformance",
        "--max-examples",
        "25",
        "--max-time",
        "60",
        "--seed",
        "1",
        "--workers",
        "2",
        "-H",
        f"Authorization: Bearer {server['tokens']['operator']}",  # the role allowed everything
    ]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=150, cwd=server["tmp"])
    out = p.stdout
    # Check failures (a 5xx, an undocumented status, a body not matching its schema) fail the test. Schemathesis
    # 4.32.5's own generator crashes now and then in its coverage phase on GET /api/v1/jobs/{job_id} ("AST
    # constructor recursion depth mismatch", a hypothesis-internal error, listed under "Errors:"): tolerated.
    assert "Failures:" not in out and "ST101" not in out, out[:8000] + p.stderr[-2000:]
    assert "Fuzzing" in out and "Stateful" in out and p.returncode in (0, 1), out[-4000:]
