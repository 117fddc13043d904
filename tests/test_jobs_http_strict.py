"""Strict types at the API boundary (issue 12, defects 3 and 4), on a real server.

Regression: pydantic's lax mode read ``"payload_kg": true`` as 1 kg, ``"z": true`` as 1 m, ``"1_000"`` and
``" 7e1 "`` as numbers, ``"priority": "3"`` as 3, ``{"paused": "on"}`` as true and ``{"auto_advance": 0}`` as
false. Now a number is a JSON number, a bool a JSON bool, and the 422 names the field. And a job submitted without
``robot_id`` and resubmitted naming the default robot is the same request (200, the same job), not a 409.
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


@pytest.fixture(scope="module")
def server():
    tmp = Path(tempfile.mkdtemp(prefix="cspr-jobs-strict-"))
    settings = Settings(data_dir=tmp, api_write_rate_per_s=1000, api_write_burst=1000, api_robots=f"{ROBOT},cogiro-2")
    app = create_app(settings, bus=FakeBus(), start_scheduler=False)
    with serve_in_thread(app) as port:
        db = Database(f"sqlite:///{tmp / 'cspr-jobs.sqlite'}")
        token = create_token(db, "operator", "t-strict")
        db.close()
        with httpx.Client(
            base_url=f"http://127.0.0.1:{port}/api/v1", headers={"Authorization": f"Bearer {token}"}
        ) as client:
            client.patch(f"/robots/{ROBOT}/queue", json={"paused": True})  # nothing leaves the queue
            yield client


def job(ref: str, **kw: object) -> dict:
    return {
        "client_ref": ref,
        "pick": {"x": 0.5, "y": 0.2, "z": 1.5},
        "place": {"x": -0.5, "y": 0.0, "z": 1.5},
        "payload_kg": 30,
        **kw,
    }


def assert_422_naming(r: httpx.Response, field: str) -> None:
    assert r.status_code == 422, (r.status_code, r.text)
    fields = [
        ref["reference_value"]
        for e in r.json()["errors"]
        for ref in e["error_references"]
        if ref["reference_key"] == "field"
    ]
    assert field in fields, (field, r.json())


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("payload_kg", True),
        ("payload_kg", False),
        ("payload_kg", "1_000"),
        ("payload_kg", " 7e1 "),
        ("payload_kg", "30"),
        ("speed_m_s", True),
        ("speed_m_s", 5e-324),  # a subnormal speed: no motion, and its duration overflows (schemathesis found a 500)
        ("speed_m_s", 0.0009),
        ("dwell_s", "0.5"),
        ("priority", "3"),
        ("priority", True),
        ("priority", 3.5),
    ],
)
def test_job_numbers_must_be_json_numbers(server, field, value):
    assert_422_naming(server.post("/jobs", json=job(f"strict-{field}-{value!r}", **{field: value})), field)


@pytest.mark.parametrize(("axis", "value"), [("z", True), ("x", "0.5"), ("rz", False), ("y", " 1 ")])
def test_pose_numbers_must_be_json_numbers(server, axis, value):
    body = job(f"strict-pick-{axis}-{value!r}")
    body["pick"] = {**body["pick"], axis: value}
    assert_422_naming(server.post("/jobs", json=body), f"pick.{axis}")


def test_numbers_still_accepted(server):
    """An integer where a float is expected is a number: accepted (JSON does not tell 30 from 30.0)."""
    r = server.post("/jobs", json=job("strict-ok", payload_kg=30, speed_m_s=1, dwell_s=0, priority=3))
    assert r.status_code == 201, r.text
    assert r.json()["request"]["payload_kg"] == 30.0 and r.json()["priority"] == 3


@pytest.mark.parametrize(
    ("body", "field"),
    [
        ({"paused": "on"}, "paused"),
        ({"paused": "true"}, "paused"),
        ({"paused": 1}, "paused"),
        ({"auto_advance": 0}, "auto_advance"),
        ({"auto_advance": 0, "paused": None}, "auto_advance"),
        ({"paused": None}, "paused"),
    ],
)
def test_queue_switches_must_be_json_bools(server, body, field):
    before = server.get(f"/robots/{ROBOT}/queue").json()
    assert_422_naming(server.patch(f"/robots/{ROBOT}/queue", json=body), field)
    assert server.get(f"/robots/{ROBOT}/queue").json()["paused"] == before["paused"]
    assert server.get(f"/robots/{ROBOT}/queue").json()["auto_advance"] == before["auto_advance"]


def test_priority_update_must_be_an_integer(server):
    jid = server.post("/jobs", json=job("strict-prio")).json()["id"]
    for value in ("5", True, 5.0):
        assert_422_naming(server.patch(f"/jobs/{jid}", json={"priority": value}), "priority")
    assert server.patch(f"/jobs/{jid}", json={"priority": 5}).json()["priority"] == 5


def test_resubmission_naming_the_default_robot_is_the_same_job(server):
    """Defect 4: the request is the same whether the default robot is named or left out."""
    first = server.post("/jobs", json=job("idem-default"))
    assert first.status_code == 201, first.text
    again = server.post("/jobs", json=job("idem-default", robot_id=ROBOT))
    assert again.status_code == 200, again.text
    assert again.json()["id"] == first.json()["id"]
    # and the other way round
    named = server.post("/jobs", json=job("idem-named", robot_id=ROBOT))
    assert named.status_code == 201
    unnamed = server.post("/jobs", json=job("idem-named"))
    assert unnamed.status_code == 200 and unnamed.json()["id"] == named.json()["id"]
    # another robot is another request
    other = server.post("/jobs", json=job("idem-default", robot_id="cogiro-2"))
    assert other.status_code == 409 and other.json()["errors"][0]["error_type"] == "idempotency_conflict"
