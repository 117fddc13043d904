"""Angles turn the short way (issue 12, defect 5): pick rz 179 deg, place rz -179 deg is a 2 deg turn, not 358.

Each Euler angle of R = Rx Ry Rz is 2 pi periodic, so a path may unwrap its angles by whole turns without changing
any orientation; CoGiRo's angle limits span a full turn, so they bound nothing (cspr.feasibility.limited_axes).
Checked in the domain, in the job plan through the real job service (dry run and the legs sent to the robot), and
in the control service, which unwraps a motion from the pose it holds.
"""

from __future__ import annotations

import math
import tempfile
from pathlib import Path

import httpx
import numpy as np
import pytest
from cspr.feasibility import check_pose, limited_axes, unwrap_angles
from cspr.jobs.app import create_app
from cspr.jobs.capability import planning_robot
from cspr.jobs.db import Database
from cspr.jobs.planning import job_segments
from cspr.jobs.schemas import JobCreate
from cspr.jobs.security import create_token
from cspr.robot import Robot
from cspr.settings import Settings
from fake_bus import FakeBus
from net_helpers import serve_in_thread

DEG = math.pi / 180.0


def test_unwrap_turns_each_angle_the_short_way():
    poses = np.array([[0, 0, 2, 0, 0, 179 * DEG], [1, 0, 2, 0, 0, -179 * DEG], [1, 1, 2, 0, 0, 170 * DEG]])
    out = unwrap_angles(poses)
    np.testing.assert_allclose(np.degrees(out[:, 5]), [179.0, 181.0, 170.0], atol=1e-9)
    np.testing.assert_array_equal(out[:, :5], poses[:, :5])
    # from a start pose held at rz 181 deg, a target at -170 deg is 190 deg (9 deg further), not -170 (351 back)
    held = np.array([0, 0, 2, 0, 0, 181 * DEG])
    np.testing.assert_allclose(np.degrees(unwrap_angles(poses[2:], start=held)[0, 5]), 170.0, atol=1e-9)
    np.testing.assert_allclose(
        np.degrees(unwrap_angles(np.array([[0, 0, 2, 0, 0, -170 * DEG]]), start=held)[0, 5]), 190.0, atol=1e-9
    )
    # the orientation is unchanged
    for a, b in zip(poses, out, strict=True):
        np.testing.assert_allclose(Robot.rotation(a), Robot.rotation(b), atol=1e-12)


def test_a_full_turn_of_limits_bounds_nothing():
    robot = Robot.load("cogiro")
    assert limited_axes(robot).tolist() == [True, True, True, False, False, False]  # +-pi: a full turn
    beyond = np.array([0.0, 0.0, 2.0, 0.0, 0.0, 181 * DEG])
    assert check_pose(robot, beyond, 0.0).ok
    assert not check_pose(robot, np.array([0.0, 0.0, 9.0, 0.0, 0.0, 0.0]), 0.0).ok  # positions stay bounded


def _job(**kw) -> dict:
    b = {
        "client_ref": "yaw",
        "pick": {"x": 0.5, "y": 0.2, "z": 1.5, "rz": 179},
        "place": {"x": -0.5, "y": -0.3, "z": 1.6, "rz": -179},
        "payload_kg": 50,
    }
    b.update(kw)
    return b


def test_the_job_plan_turns_two_degrees():
    segs = job_segments(JobCreate.model_validate(_job()))
    yaw = np.degrees([[s.start[5], s.end[5]] for s in segs])
    assert np.abs(np.diff(yaw, axis=1)).max() == pytest.approx(2.0, abs=1e-9)  # the transfer: 179 -> 181 deg


@pytest.fixture(scope="module")
def server():
    tmp = Path(tempfile.mkdtemp(prefix="cspr-yaw-"))
    settings = Settings(data_dir=tmp, api_write_rate_per_s=1000, api_write_burst=1000)
    bus = FakeBus(accept=("home", "estop"))
    app = create_app(settings, bus=bus, start_scheduler=False)
    with serve_in_thread(app) as port:
        db = Database(f"sqlite:///{tmp / 'cspr-jobs.sqlite'}")
        token = create_token(db, "integrator", "t-yaw")
        yield {"url": f"http://127.0.0.1:{port}", "auth": {"Authorization": f"Bearer {token}"}}
    db.close()


def test_the_dry_run_through_the_service_turns_the_short_way(server):
    r = httpx.post(f"{server['url']}/api/v1/jobs/validate", json=_job(), headers=server["auth"])
    assert r.status_code == 200, r.text
    prof = r.json()
    assert prof["feasible"], prof["errors"]
    transfer = next(s for s in prof["segments"] if s["name"] == "transfer")
    rz = [p["pose"][5] for p in transfer["samples"]]
    assert rz[0] == pytest.approx(179.0) and rz[-1] == pytest.approx(181.0)
    assert np.all(np.abs(np.diff(rz)) <= 2.0 + 1e-9)  # never the 358 deg way round
    # the weakest point is a real pose check at an unwrapped angle (the same orientation as -179 deg)
    w = prof["weakest"]
    pose = np.array(w["pose"], dtype=float)
    pose[3:] = np.radians(pose[3:])
    assert check_pose(planning_robot("cogiro"), pose, 50.0 if w["segment"] != "approach" else 0.0).ok


def test_the_control_service_unwraps_a_motion_from_the_pose_it_holds():
    from cspr.bus import BusConfig
    from cspr.core_service import ControlService

    cs = ControlService(Robot.load("cogiro"), BusConfig())  # not started: its loop holds the start pose
    req = {"waypoints": [[0.1, 0.0, 2.0, 0.0, 0.0, 179.0], [0.2, 0.0, 2.0, 0.0, 0.0, -179.0]], "angle_unit": "deg"}
    waypoints, _ = cs._plan_inputs("load", req, 0.0)
    rz = np.degrees(np.asarray(waypoints)[:, 5])
    np.testing.assert_allclose(rz[1:], [179.0, 181.0], atol=1e-9)  # from the held pose, then 2 deg more
