"""The static wrench-feasible workspace: the C grid (cspr.workspace.static_workspace) against per-point
cspr.distribute calls, the effect of the payload, the `cspr workspace` command line (PNG, JSON) and the job
service's GET /api/v1/robots/{robot_id}/workspace (answer, latency, 401/404/422)."""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import httpx
import numpy as np
import pytest
from cspr.jobs.app import create_app
from cspr.jobs.db import Database
from cspr.jobs.security import create_token
from cspr.robot import Robot
from cspr.settings import Settings
from cspr.tension_distribution import distribute
from cspr.workspace import static_workspace
from fake_bus import FakeBus
from net_helpers import serve_in_thread

PAYLOADS = (0.0, 200.0, 400.0, 600.0)


@pytest.fixture(scope="module")
def robot() -> Robot:
    return Robot.load("cogiro")


def per_point(robot: Robot, xs, ys, z, rpy, payload_kg) -> tuple[np.ndarray, np.ndarray]:
    """Feasibility and margin of every grid point from an independent, cold cspr.distribute call."""
    feasible = np.zeros((len(ys), len(xs)), dtype=bool)
    margin = np.zeros((len(ys), len(xs)))
    for (j, y), (i, x) in itertools.product(enumerate(ys), enumerate(xs)):
        pose = np.array([x, y, z, *rpy])
        r = distribute(robot.wrench_matrix(pose), robot.static_wrench(pose, payload_kg), robot.t_min, robot.t_max)
        feasible[j, i] = r.ok
        margin[j, i] = r.margin_tension if r.ok else 0.0
    return feasible, margin


@pytest.mark.parametrize(
    ("z", "rpy_deg", "payload_kg"),
    [(2.0, (0.0, 0.0, 0.0), 0.0), (1.0, (10.0, -5.0, 20.0), 300.0), (4.0, (0.0, 0.0, 30.0), 150.0)],
)
def test_grid_agrees_with_per_point_distribute(robot, z, rpy_deg, payload_kg):
    rpy = np.radians(rpy_deg)
    grid = static_workspace(robot, z, rpy=rpy, payload_kg=payload_kg, nx=15, ny=11)
    assert grid.feasible.shape == grid.margin_N.shape == (11, 15) and grid.feasible.dtype == np.bool_
    np.testing.assert_array_equal(grid.xs, np.linspace(robot.pose_min[0], robot.pose_max[0], 15))
    np.testing.assert_array_equal(grid.ys, np.linspace(robot.pose_min[1], robot.pose_max[1], 11))
    feasible, margin = per_point(robot, grid.xs, grid.ys, z, rpy, payload_kg)
    np.testing.assert_array_equal(grid.feasible, feasible)
    np.testing.assert_allclose(grid.margin_N, margin, rtol=1e-9, atol=1e-9)
    assert 0.0 < grid.feasible_fraction < 1.0, "the grid should cross the workspace boundary"
    assert grid.feasible_fraction == pytest.approx(feasible.mean())
    assert np.all(grid.margin_N[grid.feasible] >= 0.0) and np.all(grid.margin_N[~grid.feasible] == 0.0)
    assert grid.compute_ns > 0 and grid.rpy_deg == pytest.approx(rpy_deg)


def test_reference_cases(robot):
    """shared/data/cogiro.json: (0, 0, 2) level is feasible (min centroid tension 346.717 N, t_min 100 N);
    (6.5, 4.5, 0.5) level is not."""
    g = static_workspace(robot, 2.0, x_range=(0.0, 0.0), y_range=(0.0, 0.0), nx=1, ny=1)
    assert g.feasible.tolist() == [[True]] and g.margin_N[0, 0] == pytest.approx(246.717, abs=2e-3)
    g = static_workspace(robot, 0.5, x_range=(6.5, 6.5), y_range=(4.5, 4.5), nx=1, ny=1)
    assert g.feasible.tolist() == [[False]] and g.margin_N[0, 0] == 0.0
    assert g.feasible_extent() is None


def test_extent_and_rows(robot):
    g = static_workspace(robot, 2.0, nx=29, ny=21)
    x0, x1, y0, y1 = g.feasible_extent()
    cols, rows = np.flatnonzero(g.feasible.any(axis=0)), np.flatnonzero(g.feasible.any(axis=1))
    assert (x0, x1, y0, y1) == (g.xs[cols[0]], g.xs[cols[-1]], g.ys[rows[0]], g.ys[rows[-1]])
    decoded = np.array([[c == "1" for c in row] for row in g.feasible_rows()])
    np.testing.assert_array_equal(decoded, g.feasible)


def _fractions(robot: Robot, z: float) -> list[float]:
    return [static_workspace(robot, z, payload_kg=p).feasible_fraction for p in PAYLOADS]


def test_payload_shrinks_the_workspace(robot):
    """High in the frame the cables' t_max binds: every payload step shrinks the feasible region."""
    fractions = _fractions(robot, 4.0)
    print(f"\nfeasible fraction at z = 4 m, t in [100, 5000] N, payload {PAYLOADS} kg: {fractions}")
    assert all(a >= b for a, b in itertools.pairwise(fractions)), fractions
    assert fractions[0] > fractions[-1]


def test_payload_nests_the_workspace_without_pretension(robot):
    """With t_min = 0 the admissible tensions form a cone: tensions t for a mass M scale to (M'/M) t for M' < M,
    so the feasible regions are nested and their fractions non-increasing at every height."""
    slack = robot.with_mass(t_min=0.0)
    for z in (1.0, 2.0, 3.0, 4.0):
        grids = [static_workspace(slack, z, payload_kg=p) for p in PAYLOADS]
        fractions = [g.feasible_fraction for g in grids]
        print(f"\nfeasible fraction at z = {z:g} m, t in [0, 5000] N, payload {PAYLOADS} kg: {fractions}")
        for heavy, light in itertools.pairwise(grids[::-1]):
            assert not np.any(heavy.feasible & ~light.feasible), f"z = {z}: not nested"
        assert all(a >= b for a, b in itertools.pairwise(fractions)), fractions


def test_pretension_needs_weight(robot):
    """With t_min = 100 N a light platform cannot balance the cables' pre-tension near the frame's sides: a payload
    enlarges the region there before t_max shrinks it (z = 2 and 3 m). At each point the feasible masses form an
    interval (the projection of a convex polytope), so no point is feasible, infeasible, then feasible again."""
    low = _fractions(robot, 2.0)
    print(f"\nfeasible fraction at z = 2 m, t in [100, 5000] N, payload {PAYLOADS} kg: {low}")
    assert low[-1] > low[0]
    masks = np.array([static_workspace(robot, 3.0, payload_kg=p, nx=41, ny=31).feasible for p in range(0, 1001, 100)])
    runs = np.diff(masks.astype(np.int8), axis=0)  # +1: becomes feasible, -1: stops being feasible
    became_again = (np.cumsum(runs == -1, axis=0)[:-1] > 0) & (runs[1:] == 1)
    assert not became_again.any(), "a point is feasible for two payloads but not for one between them"


def test_bad_arguments(robot):
    with pytest.raises(ValueError, match="nx = 0"):
        static_workspace(robot, 2.0, nx=0)
    with pytest.raises(ValueError, match="ny = 1025"):
        static_workspace(robot, 2.0, ny=1025)
    with pytest.raises(ValueError, match="nx: expected an integer"):
        static_workspace(robot, 2.0, nx=2.5)
    with pytest.raises(ValueError, match="z: nan is not finite"):
        static_workspace(robot, math.nan)
    with pytest.raises(ValueError, match=r"rpy\[1\]"):
        static_workspace(robot, 2.0, rpy=(0.0, math.inf, 0.0))
    with pytest.raises(ValueError, match="3 angles"):
        static_workspace(robot, 2.0, rpy=(0.0, 0.0))
    with pytest.raises(ValueError, match="payload_kg"):
        static_workspace(robot, 2.0, payload_kg=-1.0)
    with pytest.raises(ValueError, match="x_range"):
        static_workspace(robot, 2.0, x_range=(1.0, -1.0))
    with pytest.raises(ValueError, match="y_range"):
        static_workspace(robot, 2.0, y_range=(1.0, 1.0), ny=2)
    with pytest.raises(ValueError, match="invalid input"):
        static_workspace(robot, 2.0, payload_kg=1e13)  # beyond the TD's magnitude bound
    a, b = robot.frame_points[:6], robot.platform_points[:6]
    six = dataclasses.replace(robot, frame_points=a, platform_points=b, t_min=100.0, t_max=5000.0, t_max_rated=None)
    with pytest.raises(ValueError, match="needs 8"):
        static_workspace(six, 2.0)


# --- command line ---------------------------------------------------------------------------------------------------
def run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "cspr", *args], capture_output=True, text=True, timeout=120)


def test_cli_prints_summary_and_writes_png(tmp_path):
    png = tmp_path / "ws.png"
    args = ("--robot", "cogiro", "--z", "2", "--rpy", "0", "0", "10", "--payload", "100", "--plot", str(png))
    p = run("workspace", *args)
    assert p.returncode == 0, p.stderr
    assert "grid 61 x 45: x in [-7, 7] m, y in [-5, 5] m" in p.stdout
    assert "(rx, ry, rz) = (0, 0, 10) deg" in p.stdout
    assert "feasible: " in p.stdout and "feasible region (grid points): x in [" in p.stdout
    assert "compute time: " in p.stdout and " ms in C" in p.stdout
    data = png.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 20_000
    width, height = int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")
    assert (width, height) == (1080, 816)


def test_cli_json_matches_the_library(robot):
    p = run("workspace", "--z", "3", "--rpy", "5", "0", "0", "--payload", "250", "--nx", "21", "--ny", "15", "--json")
    assert p.returncode == 0, p.stderr
    out = json.loads(p.stdout)
    g = static_workspace(robot, 3.0, rpy=np.radians([5.0, 0.0, 0.0]), payload_kg=250.0, nx=21, ny=15)
    assert out["feasible"] == g.feasible_rows() and out["feasible_fraction"] == g.feasible_fraction
    np.testing.assert_allclose(out["margin_N"], g.margin_N, rtol=1e-12)
    assert out["rpy_deg"] == [5.0, 0.0, 0.0] and out["total_mass_kg"] == pytest.approx(robot.mass + 250.0)
    assert out["feasible_points"] == int(g.feasible.sum())


def test_cli_rated_is_the_job_services_model(robot):
    p = run("workspace", "--z", "2", "--payload", "400", "--nx", "21", "--ny", "15", "--json", "--rated")
    assert p.returncode == 0, p.stderr
    out = json.loads(p.stdout)
    rated = static_workspace(robot.rated(), 2.0, payload_kg=400.0, nx=21, ny=15)
    full = static_workspace(robot, 2.0, payload_kg=400.0, nx=21, ny=15)
    assert out["t_max_N"] == [2500.0] * 8 and out["feasible"] == rated.feasible_rows()
    # derating shrinks the workspace: every rated-feasible point is feasible with t_max, not the reverse
    assert np.all(full.feasible[rated.feasible]) and rated.feasible.sum() < full.feasible.sum()


def test_cli_refuses_bad_input():
    p = run("workspace", "--z", "2", "--nx", "0")
    assert p.returncode == 1 and "nx = 0" in p.stderr
    p = run("workspace", "--z", "nan")
    assert p.returncode == 1 and "not finite" in p.stderr


# --- job service ------------------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def server():
    """The job service in-process with a fake bus (tests/fake_bus.py), and a viewer token."""
    tmp = Path(tempfile.mkdtemp(prefix="cspr-workspace-api-"))
    settings = Settings(data_dir=tmp)
    app = create_app(settings, bus=FakeBus(), start_scheduler=False)
    with serve_in_thread(app) as port:
        db = Database(f"sqlite:///{tmp / 'cspr-jobs.sqlite'}")
        token = create_token(db, "viewer", "t-viewer")
        yield {"url": f"http://127.0.0.1:{port}/api/v1/robots", "headers": {"Authorization": f"Bearer {token}"}}
    db.close()


def test_endpoint_answers_the_grid(server, robot):
    q = {"z": 2, "rx": 0, "ry": 0, "rz": 15, "payload_kg": 120, "nx": 41, "ny": 31}
    with httpx.Client(headers=server["headers"]) as client:
        r = client.get(f"{server['url']}/cogiro-1/workspace", params=q)
        assert r.status_code == 200, r.text
        times = []
        for _ in range(20):
            t0 = time.perf_counter()
            assert client.get(f"{server['url']}/cogiro-1/workspace", params=q).status_code == 200
            times.append(time.perf_counter() - t0)
    body = r.json()
    print(
        f"\nGET workspace 41 x 31: total latency median {1e3 * np.median(times):.2f} ms, min {1e3 * min(times):.2f} "
        f"ms over 20 requests (C compute {body['compute_ms']:.2f} ms, body {len(r.content)} bytes)"
    )
    assert (body["nx"], body["ny"], len(body["xs"]), len(body["ys"])) == (41, 31, 41, 31)
    assert len(body["feasible"]) == 31 and all(len(row) == 41 and set(row) <= {"0", "1"} for row in body["feasible"])
    assert np.shape(body["margin_N"]) == (31, 41) and body["compute_ms"] > 0
    # the job service answers with its planning model: static tensions within the rated limit
    g = static_workspace(robot.rated(), 2.0, rpy=np.radians([0.0, 0.0, 15.0]), payload_kg=120.0, nx=41, ny=31)
    assert body["feasible"] == g.feasible_rows()
    np.testing.assert_allclose(body["margin_N"], g.margin_N, atol=0.05 + 1e-9)
    np.testing.assert_allclose(body["xs"], g.xs)
    np.testing.assert_allclose(body["ys"], g.ys)
    assert body["feasible_fraction"] == pytest.approx(g.feasible_fraction)
    assert body["total_mass_kg"] == pytest.approx(robot.mass + 120.0) and body["rz_deg"] == 15.0
    assert body["tension_limits_newton"] == [100.0, 2500.0]


def test_endpoint_defaults_and_bounds(server):
    r = httpx.get(f"{server['url']}/cogiro-1/workspace", params={"z": 1.5}, headers=server["headers"])
    assert r.status_code == 200 and (r.json()["nx"], r.json()["ny"]) == (41, 31)
    big = {"z": 1.5, "nx": 201, "ny": 201}
    r = httpx.get(f"{server['url']}/cogiro-1/workspace", params=big, headers=server["headers"])
    assert r.status_code == 200 and len(r.json()["feasible"]) == 201


@pytest.mark.parametrize(
    ("query", "field", "error_type"),
    [
        ({}, "z", "validation_error"),
        ({"z": "nan"}, "z", "validation_error"),
        ({"z": "inf"}, "z", "validation_error"),
        ({"z": "two"}, "z", "validation_error"),
        ({"z": 2, "nx": 202}, "nx", "validation_error"),
        ({"z": 2, "ny": 1}, "ny", "validation_error"),
        ({"z": 2, "nx": 2.5}, "nx", "validation_error"),
        ({"z": 2, "payload_kg": -1}, "payload_kg", "validation_error"),
        ({"z": 2, "payload_kg": 1001}, "payload_kg", "validation_error"),
        ({"z": 2, "rx": 181}, "rx", "validation_error"),
        ({"z": 6}, "z", "pose_limit"),  # inside the query bounds, above the robot's pose limits (z <= 5 m)
        ({"z": -0.5}, "z", "pose_limit"),
    ],
)
def test_endpoint_refuses_bad_queries(server, query, field, error_type):
    r = httpx.get(f"{server['url']}/cogiro-1/workspace", params=query, headers=server["headers"])
    assert r.status_code == 422, r.text
    err = r.json()["errors"][0]
    assert err["error_type"] == error_type
    assert {"reference_key": "field", "reference_value": field} in err["error_references"]


def test_endpoint_auth_and_unknown_robot(server):
    assert httpx.get(f"{server['url']}/cogiro-1/workspace", params={"z": 2}).status_code == 401
    r = httpx.get(f"{server['url']}/nope/workspace", params={"z": 2}, headers=server["headers"])
    assert r.status_code == 404 and r.json()["errors"][0]["error_type"] == "unknown_robot"
