"""Who may do what, on a real server: viewer, integrator, operator.

Regression of a defect: the integrator role had exactly the operator's rights, restarting the robot included. The
split now (``PERMISSIONS`` in cspr/jobs/security.py): a viewer reads; an integrator (a plant system driving the
robot through the REST API) also runs every job and queue operation and may stop the robot (pause, abort, estop);
an operator (a human at the console) may do all that and restart the robot (resume, reset, home). A forbidden
request gets 403 whose error names the role needed; the split is written in the OpenAPI descriptions.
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
STOP = ("pause", "abort", "estop")
RESTART = ("resume", "reset", "home")


@pytest.fixture(scope="module")
def server():
    tmp = Path(tempfile.mkdtemp(prefix="cspr-jobs-roles-"))
    settings = Settings(data_dir=tmp, api_write_rate_per_s=1000, api_write_burst=1000)
    bus = FakeBus()  # accepts every command and records it
    app = create_app(settings, bus=bus, start_scheduler=False)
    with serve_in_thread(app) as port:
        db = Database(f"sqlite:///{tmp / 'cspr-jobs.sqlite'}")
        tokens = {r: create_token(db, r, f"t-{r}") for r in ("viewer", "integrator", "operator")}
        db.close()
        yield {
            "api": f"http://127.0.0.1:{port}/api/v1",
            "base": f"http://127.0.0.1:{port}",
            "tokens": tokens,
            "bus": bus,
        }


def h(server, role: str) -> dict:
    return {"Authorization": f"Bearer {server['tokens'][role]}"}


def job(ref: str) -> dict:
    return {
        "client_ref": ref,
        "pick": {"x": 0.5, "y": 0.2, "z": 1.5},
        "place": {"x": -0.5, "y": 0, "z": 1.5},
        "payload_kg": 30,
    }


def command(server, role: str, verb: str) -> httpx.Response:
    return httpx.post(f"{server['api']}/robots/{ROBOT}/commands/{verb}", headers=h(server, role))


def assert_forbidden(r: httpx.Response, needed: str, role: str) -> None:
    """403 whose error names the role needed (reference ``role``) and the caller's."""
    assert r.status_code == 403, (r.status_code, r.text)
    err = r.json()["errors"][0]
    assert err["error_type"] == "forbidden"
    assert {"reference_key": "role", "reference_value": needed} in err["error_references"]
    assert f"needs role {needed}" in err["error_description"] and role in err["error_description"]


def job_and_queue_operations(server, role: str, ref: str) -> list[httpx.Response]:
    """Every job and queue operation, as ``role``, on jobs of its own."""
    api, hh = server["api"], h(server, role)
    out = [a := httpx.post(f"{api}/jobs", json=job(f"{ref}-a"), headers=hh)]
    out.append(b := httpx.post(f"{api}/jobs", json=job(f"{ref}-b"), headers=hh))
    a_id, b_id = a.json().get("id", "j0"), b.json().get("id", "j0")
    out.append(httpx.patch(f"{api}/jobs/{a_id}", json={"priority": 7}, headers=hh))
    out.append(httpx.post(f"{api}/jobs/{b_id}/move-to-front", headers=hh))
    out.append(httpx.post(f"{api}/jobs/{a_id}/cancel", headers=hh))
    out.append(httpx.delete(f"{api}/jobs/{b_id}", headers=hh))
    out.append(httpx.patch(f"{api}/robots/{ROBOT}/queue", json={"paused": True, "auto_advance": False}, headers=hh))
    out.append(httpx.post(f"{api}/robots/{ROBOT}/queue/advance", headers=hh))
    out.append(httpx.patch(f"{api}/robots/{ROBOT}/queue", json={"paused": False, "auto_advance": True}, headers=hh))
    return out


@pytest.mark.parametrize("role", ["integrator", "operator"])
def test_integrator_and_operator_run_every_job_and_queue_operation(server, role):
    codes = [r.status_code for r in job_and_queue_operations(server, role, f"ops-{role}")]
    assert codes == [201, 201, 200, 200, 200, 200, 200, 200, 200]


def test_integrator_may_stop_the_robot(server):
    for verb in STOP:
        r = command(server, "integrator", verb)
        assert r.status_code == 200 and r.json()["accepted"], (verb, r.text)
    assert server["bus"].got[-3:] == [(ROBOT, v) for v in STOP]


def test_integrator_may_not_restart_the_robot(server):
    n = len(server["bus"].got)
    for verb in RESTART:
        r = command(server, "integrator", verb)
        assert_forbidden(r, "operator", "integrator")
        assert verb in r.json()["message"]
    assert len(server["bus"].got) == n, "a refused command reached the robot"


def test_operator_may_stop_and_restart_the_robot(server):
    for verb in STOP + RESTART:
        r = command(server, "operator", verb)
        assert r.status_code == 200 and r.json()["accepted"], (verb, r.text)
    assert server["bus"].got[-6:] == [(ROBOT, v) for v in STOP + RESTART]


def test_viewer_reads_only(server):
    api, hv = server["api"], h(server, "viewer")
    for path in ("/whoami", "/jobs", "/jobs/export.csv", "/robots", f"/robots/{ROBOT}", f"/robots/{ROBOT}/queue"):
        assert httpx.get(api + path, headers=hv).status_code == 200, path
    n = len(server["bus"].got)
    for r in job_and_queue_operations(server, "viewer", "ops-viewer"):
        assert_forbidden(r, "integrator", "viewer")
    for verb in STOP:
        assert_forbidden(command(server, "viewer", verb), "integrator", "viewer")
    for verb in RESTART:
        assert_forbidden(command(server, "viewer", verb), "operator", "viewer")
    assert len(server["bus"].got) == n


def test_whoami_names_each_role(server):
    for role in ("viewer", "integrator", "operator"):
        assert httpx.get(f"{server['api']}/whoami", headers=h(server, role)).json() == {
            "name": f"t-{role}",
            "role": role,
        }


def test_roles_written_in_the_openapi_descriptions(server):
    spec = httpx.get(f"{server['base']}/openapi.json").json()
    ops = {(m, p): op for p, item in spec["paths"].items() for m, op in item.items() if p.startswith("/api/v1")}
    for (method, path), op in ops.items():
        roles = op["description"].split("**Roles:**")[1].split("(")[0].strip()
        if method == "get":
            assert roles == "viewer, integrator, operator", (method, path)
        elif path.endswith(("/requeue", "/acknowledge")):  # an operator's decision after checking the robot
            assert roles == "operator", (method, path)
        else:
            assert roles == "integrator, operator", (method, path)
    cmd = ops[("post", "/api/v1/robots/{robot_id}/commands/{verb}")]
    stop, restart = cmd["description"].split("**Roles:**")[1:]
    assert stop.strip().startswith("integrator, operator") and all(v in stop for v in STOP)
    assert restart.strip().startswith("operator (") and all(v in restart for v in RESTART)
    assert "pause, abort, estop need integrator or operator" in cmd["responses"]["403"]["description"]
    assert "resume, reset, home need operator" in cmd["responses"]["403"]["description"]
    info = spec["info"]["description"]
    for row in ("| viewer |", "| integrator |", "| operator |"):
        assert row in info
    integrator_row = next(line for line in info.splitlines() if line.startswith("| integrator |"))
    assert "stop the robot" in integrator_row and "restart" not in integrator_row
