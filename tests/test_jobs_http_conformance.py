"""HTTP conformance of the real server (issue 12, defect 8).

Regressions: ``OPTIONS /api/v1/jobs`` answered 405 with ``Allow: POST`` (GET missing; the same on ``/jobs/{id}``
and ``/robots/{id}/queue``), ``PATCH /api/v1/jobs/export.csv`` answered 422 (the ``/jobs/{job_id}`` route's
validation) instead of 405, and the OpenAPI ranges of a pose (±100 m) were looser than the robot's limits, so
schema-valid requests were refused. Now OPTIONS answers 204 with every method of the path, a method the path does
not serve 405 with the same ``Allow``, and the pose ranges published are the robot model's limits (the tilt limit
for rx and ry).
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import httpx
import pytest
from cspr.jobs.app import create_app
from cspr.jobs.db import Database
from cspr.jobs.security import create_token
from cspr.settings import Settings
from fake_bus import FakeBus
from net_helpers import serve_in_thread

ROBOT = "cogiro-1"
ORIGIN = "http://127.0.0.1:5173"


@pytest.fixture(scope="module")
def server():
    tmp = Path(tempfile.mkdtemp(prefix="cspr-jobs-conf-"))
    settings = Settings(data_dir=tmp, api_max_tilt_deg=12.0)
    with serve_in_thread(create_app(settings, bus=FakeBus(), start_scheduler=False)) as port:
        db = Database(f"sqlite:///{tmp / 'cspr-jobs.sqlite'}")
        token = create_token(db, "operator")
        db.close()
        with httpx.Client(base_url=f"http://127.0.0.1:{port}", headers={"Authorization": f"Bearer {token}"}) as client:
            yield client


def allow(r: httpx.Response) -> set[str]:
    return {m.strip() for m in r.headers["allow"].split(",")}


@pytest.mark.parametrize(
    ("path", "methods"),
    [
        ("/api/v1/jobs", {"GET", "POST"}),
        ("/api/v1/jobs/j0123456789abcde", {"GET", "PATCH", "DELETE"}),
        (f"/api/v1/robots/{ROBOT}/queue", {"GET", "PATCH"}),
        ("/api/v1/jobs/export.csv", {"GET"}),
        (f"/api/v1/robots/{ROBOT}/commands/estop", {"POST"}),
    ],
)
def test_options_lists_every_method_and_405_says_the_same(server, path, methods):
    r = server.options(path)
    assert r.status_code == 204, (r.status_code, r.text)
    assert allow(r) == methods | {"OPTIONS"}
    wrong = next(m for m in ("PUT", "PATCH", "DELETE", "POST") if m not in methods)
    r = server.request(wrong, path, json={})
    assert r.status_code == 405, (wrong, path, r.status_code, r.text)
    assert allow(r) == methods | {"OPTIONS"}
    assert r.json()["errors"][0]["error_type"] == "method_not_allowed"


def test_patch_of_the_export_is_405_not_422(server):
    r = server.patch("/api/v1/jobs/export.csv", json={"priority": 1})
    assert r.status_code == 405 and allow(r) == {"GET", "OPTIONS"}
    assert server.get("/api/v1/jobs/export.csv").status_code == 200  # GET still served
    assert server.patch("/api/v1/jobs/jnone", json={"priority": 1}).status_code == 404  # the job route still is


def test_unknown_paths_stay_404_and_cors_preflight_stays_corss(server):
    assert server.options("/api/v1/nothing-here").status_code == 404
    r = server.options("/api/v1/jobs", headers={"Origin": ORIGIN, "Access-Control-Request-Method": "POST"})
    assert r.status_code == 200 and r.headers["access-control-allow-origin"] == ORIGIN


def test_openapi_ranges_are_the_robots_limits(server):
    cap = server.get(f"/api/v1/robots/{ROBOT}/capability").json()
    lo, hi = cap["workspace_bounds"]["min"], cap["workspace_bounds"]["max"]
    spec = server.get("/openapi.json").json()
    poses = [s for n, s in spec["components"]["schemas"].items() if n.split("-")[0] == "PoseDeg"]
    assert poses
    for schema in poses:
        props = schema["properties"]
        for k, axis in enumerate(("x", "y", "z")):
            assert (props[axis]["minimum"], props[axis]["maximum"]) == (lo[k], hi[k]), axis
        for axis in ("rx", "ry"):
            assert (props[axis]["minimum"], props[axis]["maximum"]) == (-12.0, 12.0), axis
        assert -180.0 <= props["rz"]["minimum"] and props["rz"]["maximum"] <= 180.0
    ws = {p["name"]: p["schema"] for p in spec["paths"]["/api/v1/robots/{robot_id}/workspace"]["get"]["parameters"]}
    assert (ws["z"]["minimum"], ws["z"]["maximum"]) == (lo[2], hi[2])
    # a pose past the published maximum is refused by the service (it was schema-valid up to 100 m)
    body = {
        "client_ref": "conf-far",
        "pick": {"x": hi[0] + 0.5, "y": 0, "z": 1.5},
        "place": {"x": 0, "y": 0, "z": 1.5},
        "payload_kg": 10,
    }
    r = server.post("/api/v1/jobs", json=body)
    assert r.status_code == 422 and r.json()["errors"][0]["error_type"] == "pose_limit", r.text
