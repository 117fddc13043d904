"""Error texts an operator reads agree with the capability (issue 12, defect 9), through the real job service.

The capability's payload at the centre holds at one pose (the operating box's centre, level); a job at the centre's
x, y with nearly that payload is refused where its path rises above that height, and the refusal says so: the
height, the largest payload there, and why it differs from the capability's figure.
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


@pytest.fixture(scope="module")
def server():
    tmp = Path(tempfile.mkdtemp(prefix="cspr-jobs-texts-"))
    settings = Settings(data_dir=tmp, api_write_rate_per_s=1000, api_write_burst=1000)
    app = create_app(settings, bus=FakeBus(accept=("home", "estop")), start_scheduler=False)
    with serve_in_thread(app) as port:
        db = Database(f"sqlite:///{tmp / 'cspr-jobs.sqlite'}")
        token = create_token(db, "integrator", "t-texts")
        yield {"url": f"http://127.0.0.1:{port}", "auth": {"Authorization": f"Bearer {token}"}}
    db.close()


def test_a_refusal_near_the_capability_names_the_height_and_the_capability_its_pose(server):
    cap = httpx.get(f"{server['url']}/api/v1/robots/cogiro-1/capability", headers=server["auth"]).json()
    x, y, z, *_ = cap["payload_max_centre_pose"]
    kg = cap["payload_max_centre_kg"] - 4.0
    assert "holds at that pose only" in cap_description(server)
    at_centre = {"x": x, "y": y, "z": z}
    body = {"client_ref": "near-cap", "pick": at_centre, "place": at_centre, "payload_kg": kg}
    r = httpx.post(f"{server['url']}/api/v1/jobs", json=body, headers=server["auth"])
    assert r.status_code == 422, r.text
    errors = [e for e in r.json()["errors"] if e["error_type"] == "infeasible_tensions"]
    assert errors, r.json()
    e = errors[0]
    refs = {ref["reference_key"]: ref["reference_value"] for ref in e["error_references"]}
    pose = [float(v) for v in refs["pose"].strip("[]").split(",")]
    assert pose[2] > z  # refused above the capability's height (the lift)
    assert f"z = {pose[2]:.2f} m" in e["hint"] and "centre height" in e["hint"]
    assert f"with {kg:g} kg payload" in e["error_description"]  # the payload is what makes it infeasible


def cap_description(server) -> str:
    doc = httpx.get(f"{server['url']}/openapi.json").json()
    return doc["components"]["schemas"]["Capability"]["properties"]["payload_max_centre_kg"]["description"]
