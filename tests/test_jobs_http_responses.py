"""The error responses each route documents in the OpenAPI are the ones it can really give, on a real server.

Regression of a defect: every read route documented 429 (and 400, 403, 413) although reads are not rate-limited,
read no body and are allowed to every role. Here: the documented error statuses of every route are pinned
(``EXPECTED``), and each of them is produced by a real request (``TRIGGERS``). The converse, no undocumented status,
is schemathesis' ``status_code_conformance`` check in test_jobs_api.py.
"""

from __future__ import annotations

import tempfile
from collections.abc import Callable
from pathlib import Path

import httpx
import pytest
from cspr.bus.contract import VERBS
from cspr.jobs.app import create_app
from cspr.jobs.db import Database
from cspr.jobs.security import create_token
from cspr.settings import Settings
from fake_bus import FakeBus
from net_helpers import serve_in_thread

ROBOT, SILENT = "cogiro-1", "cogiro-2"  # SILENT's control service never answers a command
VERBS_BUT_PAUSE = tuple(v for v in VERBS if v != "pause")  # ROBOT refuses pause (it is idle): a 409
LIMIT = 4096
NOJOB = "j0000000000000000"

JOBS, JOB, QUEUE, ROBOT_P, CMD = (
    "/api/v1/jobs",
    "/api/v1/jobs/{job_id}",
    "/api/v1/robots/{robot_id}/queue",
    "/api/v1/robots/{robot_id}",
    "/api/v1/robots/{robot_id}/commands/{verb}",
)
EXPECTED: dict[tuple[str, str], set[int]] = {
    ("get", "/health"): set(),
    ("get", "/api/v1/whoami"): {401},
    ("get", "/api/v1/session"): {401},
    ("post", JOBS): {400, 401, 403, 404, 409, 413, 422, 429},
    ("post", f"{JOBS}/validate"): {400, 401, 403, 404, 413, 422, 429},  # a dry run: no 409, nothing is stored
    ("get", JOBS): {401, 422},
    ("get", f"{JOBS}/export.csv"): {401, 422},
    ("get", JOB): {401, 404, 422},
    ("post", f"{JOB}/cancel"): {401, 403, 404, 409, 422, 429},
    ("delete", JOB): {401, 403, 404, 409, 422, 429},
    ("patch", JOB): {400, 401, 403, 404, 409, 413, 422, 429},
    ("post", f"{JOB}/move-to-front"): {401, 403, 404, 409, 422, 429},
    ("post", f"{JOB}/requeue"): {401, 403, 404, 409, 422, 429},
    ("get", QUEUE): {401, 404, 422},
    ("patch", QUEUE): {400, 401, 403, 404, 413, 422, 429},
    # 409: an advance with auto-advance on, refused by JobStore.update_queue (a rule of the store, not of the API)
    ("post", f"{QUEUE}/advance"): {401, 403, 404, 409, 422, 429},
    ("post", f"{QUEUE}/acknowledge"): {401, 403, 404, 409, 422, 429},
    ("get", "/api/v1/robots"): {401},
    ("get", ROBOT_P): {401, 404, 422},
    ("get", f"{ROBOT_P}/capability"): {401, 404, 422},
    ("get", f"{ROBOT_P}/workspace"): {401, 404, 422},
    ("post", CMD): {401, 403, 404, 409, 422, 429, 503},
}
# documented codes no request here can produce (none)
NOT_TRIGGERED: set[tuple[str, str, int]] = set()


def serve(tmp: Path, **kw):
    settings = Settings(data_dir=tmp, api_robots=f"{ROBOT},{SILENT}", api_max_body_bytes=LIMIT, **kw)
    bus = FakeBus(accept=VERBS_BUT_PAUSE, silent={SILENT})
    return serve_in_thread(create_app(settings, bus=bus, start_scheduler=False))


@pytest.fixture(scope="module")
def ctx():
    """Two servers: ``open`` (no practical write limit) and ``limited`` (one write per token, then 429)."""
    tmp_open = Path(tempfile.mkdtemp(prefix="cspr-jobs-resp-"))
    tmp_lim = Path(tempfile.mkdtemp(prefix="cspr-jobs-resp-lim-"))
    with (
        serve(tmp_open, api_write_rate_per_s=1000, api_write_burst=1000) as port,
        serve(tmp_lim, api_write_rate_per_s=0.001, api_write_burst=1) as port_lim,
    ):
        db, db_lim = (
            Database(f"sqlite:///{tmp_open / 'cspr-jobs.sqlite'}"),
            Database(f"sqlite:///{tmp_lim / 'cspr-jobs.sqlite'}"),
        )
        c = {
            "base": f"http://127.0.0.1:{port}",
            "base_lim": f"http://127.0.0.1:{port_lim}",
            "tok": {r: create_token(db, r) for r in ("viewer", "integrator", "operator")},
            "new_limited_token": lambda: create_token(db_lim, "operator"),
        }
        op = {"Authorization": f"Bearer {c['tok']['operator']}"}
        done = httpx.post(f"{c['base']}{JOBS}", json=job("resp-done"), headers=op).json()["id"]
        assert httpx.post(f"{c['base']}{JOBS}/{done}/cancel", headers=op).json()["state"] == "cancelled"
        c["done"] = done
        yield c
        db.close()
        db_lim.close()


def job(ref: str, **kw) -> dict:
    b = {
        "client_ref": ref,
        "pick": {"x": 0.5, "y": 0.2, "z": 1.5},
        "place": {"x": -0.5, "y": 0, "z": 1.5},
        "payload_kg": 30,
    }
    return {**b, **kw}


def fill(path: str, **kw: str) -> str:
    return path.format(**{"job_id": NOJOB, "robot_id": ROBOT, "verb": "estop", **kw})


def req(ctx, method: str, path: str, role: str | None = "operator", base: str = "base", **kw) -> httpx.Response:
    headers = kw.pop("headers", {})
    if role:
        headers["Authorization"] = f"Bearer {ctx['tok'][role]}"
    return httpx.request(method, ctx[base] + path, headers=headers, **kw)


NOT_UTF8 = {"content": b'{"priority": "\xff"}', "headers": {"Content-Type": "application/json"}}
TOO_BIG = {"content": b"{" + b" " * (LIMIT + 10) + b"}", "headers": {"Content-Type": "application/json"}}
BODY = {
    ("post", JOBS): job("resp-x"),
    ("post", f"{JOBS}/validate"): job("resp-v"),
    ("patch", JOB): {"priority": 1},
    ("patch", QUEUE): {"paused": False},
}
Trigger = Callable[[dict], httpx.Response]


def bad_token(method: str, path: str) -> Trigger:
    return lambda c: req(c, method, fill(path), None, headers={"Authorization": "Bearer cspr_unknown"})


def as_role(method: str, path: str, role: str, **fmt: str) -> Trigger:
    return lambda c: req(c, method, fill(path, **fmt), role, json=BODY.get((method, path)))


def twice_on_the_limited_server(method: str, path: str, **fmt: str) -> Trigger:
    """The token's one write, then the same request again: 429."""

    def go(c: dict) -> httpx.Response:
        h = {"Authorization": f"Bearer {c['new_limited_token']()}"}
        url, body = c["base_lim"] + fill(path, **fmt), BODY.get((method, path))
        httpx.request(method, url, headers=h, json=body)
        return httpx.request(method, url, headers=h, json=body)

    return go


TRIGGERS: dict[tuple[str, str, int], Trigger] = {
    **{(m, p, 401): bad_token(m, p) for (m, p) in EXPECTED if p.startswith("/api/")},
    # 403: the role lacks the permission (every role may read, so no read route answers 403)
    **{(m, p, 403): as_role(m, p, "viewer") for (m, p), codes in EXPECTED.items() if 403 in codes and p != CMD},
    ("post", CMD, 403): as_role("post", CMD, "integrator", verb="home"),
    # 429: rate-limited writes (reads are not limited: see test_reads_are_not_rate_limited)
    **{
        (m, p, 429): twice_on_the_limited_server(m, p)
        for (m, p), codes in EXPECTED.items()
        if 429 in codes and p != CMD
    },
    ("post", CMD, 429): twice_on_the_limited_server("post", CMD, verb="home"),
    # 400 and 413: only routes that read a body
    **{(m, p, 400): (lambda c, m=m, p=p: req(c, m, fill(p), **NOT_UTF8)) for (m, p) in BODY},
    **{(m, p, 413): (lambda c, m=m, p=p: req(c, m, fill(p), **TOO_BIG)) for (m, p) in BODY},
    # 404: a well-formed id of no job or robot
    ("post", JOBS, 404): lambda c: req(c, "post", JOBS, json=job("resp-404", robot_id="nobot")),
    ("post", f"{JOBS}/validate", 404): lambda c: req(c, "post", f"{JOBS}/validate", json=job("v", robot_id="nobot")),
    **{
        (m, p, 404): as_role(m, p, "operator") for (m, p), codes in EXPECTED.items() if 404 in codes and "{job_id}" in p
    },
    **{
        (m, p, 404): as_role(m, p, "operator", robot_id="nobot")
        for (m, p), codes in EXPECTED.items()
        if 404 in codes and "{robot_id}" in p and not p.endswith("/workspace")
    },
    ("get", f"{ROBOT_P}/workspace", 404): lambda c: req(c, "get", "/api/v1/robots/nobot/workspace", params={"z": 1.5}),
    # 409: the job's state, the client_ref, the robot's mode
    ("post", JOBS, 409): lambda c: req(c, "post", JOBS, json=job("resp-done", payload_kg=31)),
    **{
        (m, p, 409): (lambda c, m=m, p=p: as_role(m, p, "operator", job_id=c["done"])(c))
        for (m, p), codes in EXPECTED.items()
        if 409 in codes and p.startswith(JOB)
    },
    ("post", CMD, 409): as_role("post", CMD, "operator", verb="pause"),
    ("post", f"{QUEUE}/advance", 409): as_role("post", f"{QUEUE}/advance", "operator"),  # auto-advance is on
    ("post", f"{QUEUE}/acknowledge", 409): as_role("post", f"{QUEUE}/acknowledge", "operator"),  # not held
    # 422: a path, query or body that does not validate
    ("post", JOBS, 422): lambda c: req(c, "post", JOBS, json=job("resp-422", payload_kg=-1)),
    ("post", f"{JOBS}/validate", 422): lambda c: req(c, "post", f"{JOBS}/validate", json=job("v", payload_kg=-1)),
    ("get", JOBS, 422): lambda c: req(c, "get", JOBS, params={"limit": 0}),
    ("get", f"{JOBS}/export.csv", 422): lambda c: req(c, "get", f"{JOBS}/export.csv", params={"state": "lost"}),
    **{
        (m, p, 422): as_role(m, p, "operator", job_id="NOT-AN-ID")
        for (m, p) in EXPECTED
        if p.startswith(JOB) and (m, p) != ("patch", JOB)
    },
    ("patch", JOB, 422): lambda c: req(c, "patch", fill(JOB), json={"priority": 1000}),
    ("get", QUEUE, 422): as_role("get", QUEUE, "operator", robot_id="_bad"),
    ("patch", QUEUE, 422): lambda c: req(c, "patch", fill(QUEUE), json={"paused": False, "speed": 2}),
    ("post", f"{QUEUE}/advance", 422): as_role("post", f"{QUEUE}/advance", "operator", robot_id="_bad"),
    ("post", f"{QUEUE}/acknowledge", 422): as_role("post", f"{QUEUE}/acknowledge", "operator", robot_id="_bad"),
    ("get", ROBOT_P, 422): as_role("get", ROBOT_P, "operator", robot_id="_bad"),
    ("get", f"{ROBOT_P}/capability", 422): as_role("get", f"{ROBOT_P}/capability", "operator", robot_id="_bad"),
    ("get", f"{ROBOT_P}/workspace", 422): lambda c: req(c, "get", fill(f"{ROBOT_P}/workspace")),  # z is required
    ("post", CMD, 422): as_role("post", CMD, "operator", verb="fly"),
    # 503: the control service does not answer
    ("post", CMD, 503): as_role("post", CMD, "operator", robot_id=SILENT),
}


def documented(spec: dict) -> dict[tuple[str, str], set[int]]:
    return {
        (m, p): {int(code) for code in op.get("responses", {}) if int(code) >= 400}
        for p, item in spec["paths"].items()
        for m, op in item.items()
    }


def test_documented_error_responses_are_pinned(ctx):
    spec = httpx.get(f"{ctx['base']}/openapi.json").json()
    got = documented(spec)
    assert set(got) == set(EXPECTED), "a route was added or removed: add it to EXPECTED and TRIGGERS"
    wrong = {k: (sorted(got[k]), sorted(EXPECTED[k])) for k in EXPECTED if got[k] != EXPECTED[k]}
    assert not wrong, wrong
    for (m, p), codes in got.items():  # every error response has the ErrorResponse body
        for code in codes:
            schema = spec["paths"][p][m]["responses"][str(code)]["content"]["application/json"]["schema"]
            assert schema == {"$ref": "#/components/schemas/ErrorResponse"}, (m, p, code)


def test_every_documented_error_response_happens(ctx):
    wanted = {(m, p, code) for (m, p), codes in EXPECTED.items() for code in codes} - NOT_TRIGGERED
    assert set(TRIGGERS) == wanted, (sorted(wanted - set(TRIGGERS)), sorted(set(TRIGGERS) - wanted))
    failed = []
    for (m, p, code), trigger in sorted(TRIGGERS.items()):
        r = trigger(ctx)
        if r.status_code != code or "errors" not in r.json():
            failed.append((m, p, code, r.status_code, r.text[:200]))
    assert not failed, failed


def test_reads_are_not_rate_limited(ctx):
    """On the server that allows one write per token: reads go on, a second write is 429."""
    h = {"Authorization": f"Bearer {ctx['new_limited_token']()}"}
    for path in (JOBS, f"{JOBS}/export.csv", "/api/v1/robots", fill(QUEUE), fill(f"{ROBOT_P}/capability")) * 4:
        assert httpx.get(ctx["base_lim"] + path, headers=h).status_code == 200, path
    assert httpx.post(f"{ctx['base_lim']}{JOBS}", json=job("lim-1"), headers=h).status_code == 201
    assert httpx.post(f"{ctx['base_lim']}{JOBS}", json=job("lim-2"), headers=h).status_code == 429
    assert httpx.get(ctx["base_lim"] + JOBS, headers=h).status_code == 200


def test_stop_commands_are_never_rate_limited(ctx):
    h = {"Authorization": f"Bearer {ctx['new_limited_token']()}"}
    for verb in ("estop", "abort", "pause") * 3:  # the robot refuses pause when idle: 409, still not 429
        r = httpx.post(f"{ctx['base_lim']}{fill(CMD, verb=verb)}", headers=h)
        assert r.status_code in (200, 409), (verb, r.status_code)
