"""POST /api/v1/jobs/validate through the real app (uvicorn, SQLite): the dry run of a submission, nothing stored."""

from __future__ import annotations

import tempfile
from pathlib import Path

import httpx
import numpy as np
import pytest
from cspr.feasibility import check_pose
from cspr.jobs.app import create_app
from cspr.jobs.capability import planning_robot
from cspr.jobs.db import Database
from cspr.jobs.schemas import JobProfile
from cspr.jobs.security import create_token
from cspr.settings import Settings
from fake_bus import FakeBus
from net_helpers import serve_in_thread


@pytest.fixture(scope="module")
def server():
    tmp = Path(tempfile.mkdtemp(prefix="cspr-jobs-validate-"))
    settings = Settings(data_dir=tmp, api_write_rate_per_s=1000, api_write_burst=1000)
    app = create_app(settings, bus=FakeBus(accept=("home", "estop")), start_scheduler=False)
    with serve_in_thread(app) as port:
        db = Database(f"sqlite:///{tmp / 'cspr-jobs.sqlite'}")
        tokens = {r: create_token(db, r, f"t-{r}") for r in ("viewer", "integrator")}
        yield {"url": f"http://127.0.0.1:{port}", "tokens": tokens}
    db.close()


def auth(server, role: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {server['tokens'][role]}"}


def body(ref: str, **kw) -> dict:
    b = {
        "client_ref": ref,
        "pick": {"x": 0.5, "y": 0.2, "z": 1.5},
        "place": {"x": -0.5, "y": -0.3, "z": 1.6, "rz": 10},
        "payload_kg": 50,
    }
    b.update(kw)
    return b


def validate(server, b: dict, role: str = "integrator") -> httpx.Response:
    return httpx.post(f"{server['url']}/api/v1/jobs/validate", json=b, headers=auth(server, role))


def jobs_count(server) -> int:
    r = httpx.get(f"{server['url']}/api/v1/jobs", params={"limit": 500}, headers=auth(server, "viewer"))
    assert r.status_code == 200
    return len(r.json()["items"])


def test_feasible_job_profile_and_nothing_stored(server):
    before = jobs_count(server)
    r = validate(server, body("v-ok"))
    assert r.status_code == 200, r.text
    prof = JobProfile.model_validate(r.json())
    assert prof.feasible and prof.errors == []
    assert [s.name for s in prof.segments] == ["approach", "lift", "transfer", "place", "retreat"]
    assert [s.payload_kg for s in prof.segments] == [0, 50, 50, 50, 0]
    assert (prof.t_min_N, prof.t_max_N) == (100.0, 2500.0)
    # the margins are physics: the weakest point's margin is what an independent pose check finds there
    w = prof.weakest
    assert w is not None and 0 < w.margin_N == min(p.margin_N for s in prof.segments for p in s.samples)
    pose = np.array(w.pose, dtype=float)
    pose[3:] = np.radians(pose[3:])
    kg = next(s.payload_kg for s in prof.segments if s.name == w.segment)
    v = check_pose(planning_robot("cogiro"), pose, kg)
    assert v.ok and v.margin_N == pytest.approx(w.margin_N, abs=1e-3) and v.weakest_cable_1 == w.cable
    # a dry run stores nothing, and the same body can still be submitted
    assert jobs_count(server) == before
    sub = httpx.post(f"{server['url']}/api/v1/jobs", json=body("v-ok"), headers=auth(server, "integrator"))
    assert sub.status_code == 201


def test_infeasible_job_is_200_with_the_submission_errors(server):
    heavy = body("v-heavy", pick={"x": 3.5, "y": 2.5, "z": 3.5}, payload_kg=700)
    r = validate(server, heavy)
    assert r.status_code == 200, r.text
    prof = r.json()
    assert prof["feasible"] is False
    sub = httpx.post(f"{server['url']}/api/v1/jobs", json=heavy, headers=auth(server, "integrator"))
    assert sub.status_code == 422
    assert prof["errors"] == sub.json()["errors"]  # exactly what a submission gets
    assert [e["error_type"] for e in prof["errors"]] == ["infeasible_tensions"] * 3
    lift = next(s for s in prof["segments"] if s["name"] == "lift")
    assert lift["samples"][0]["margin_N"] is None and lift["samples"][0]["td_status"] == "infeasible"
    # a refused pick pose: no path profile
    r = validate(server, body("v-far", place={"x": 9.0, "y": 0, "z": 1.0}))
    assert r.status_code == 200 and r.json()["segments"] == [] and r.json()["errors"][0]["error_type"] == "pose_limit"


def test_schema_invalid_body_is_422_and_unknown_robot_404(server):
    r = validate(server, body("v-bad", payload_kg=-3))
    assert r.status_code == 422 and r.json()["errors"][0]["error_type"] == "validation_error"
    r = validate(server, body("v-robot", robot_id="nope"))
    assert r.status_code == 404 and r.json()["errors"][0]["error_type"] == "unknown_robot"
    assert httpx.post(f"{server['url']}/api/v1/jobs/validate", json=body("v-anon")).status_code == 401
    r = validate(server, body("v-viewer"), role="viewer")  # who may not submit may not validate either
    assert r.status_code == 403 and r.json()["errors"][0]["error_type"] == "forbidden"


def test_openapi_documents_the_route(server):
    spec = httpx.get(f"{server['url']}/openapi.json").json()
    op = spec["paths"]["/api/v1/jobs/validate"]["post"]
    assert op["requestBody"]["content"]["application/json"]["schema"]["$ref"].endswith("/JobCreate")
    assert op["responses"]["200"]["content"]["application/json"]["schema"]["$ref"].endswith("/JobProfile")
    assert {"401", "403", "404", "422", "429"} <= set(op["responses"]) and "409" not in op["responses"]
