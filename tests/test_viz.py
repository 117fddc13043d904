"""The live 3D view (cspr.viz) against a real ``cspr core`` over Zenoh on 127.0.0.1.

What the viewer sends to the browser is what its viser handles hold (points, colours, poses, HTML), so the tests
read the handles and compare them with the robot model and with the telemetry the viewer drew.
"""

from __future__ import annotations

import math
import subprocess
import sys
import time
import urllib.request

import numpy as np
import pytest
import zenoh
from cspr.bus import contract
from cspr.robot import Robot
from cspr.viz import polygon as poly
from cspr.viz.scene import AT_MAX_RGB, OFFLINE_RGB, SLACK_RGB, tension_rgb
from net_helpers import free_port
from viz_procs import start_viewer, stop_viewer, svg_points, wait_until
from zenoh_procs import Rig, ServiceProc, alive_tokens, client, service_env

ROBOT = Robot.load("cogiro")


@pytest.fixture(scope="module")
def rig():
    r = Rig.start("viz-test")
    try:
        yield r
    finally:
        r.close()


@pytest.fixture(scope="module")
def viewer(rig):
    v = start_viewer(rig.service.endpoint)
    try:
        wait_until(lambda: v.scene is not None and v.last_polygon is not None, 15.0, "viewer drawing the robot")
        yield v
    finally:
        stop_viewer(v)


def _rot_z(deg: float) -> np.ndarray:
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _quat_matrix(wxyz: np.ndarray) -> np.ndarray:
    w, x, y, z = wxyz
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


# --- scene --------------------------------------------------------------------------------------------------------
def test_scene_has_the_robot_geometry(viewer):
    sc = viewer.scene
    assert viewer.robot_id == "viz-test"
    A = ROBOT.frame_points
    np.testing.assert_allclose(sc.nodes["frame/exit_points"].points, A, atol=1e-5)
    # each post stands on the ground under its exit point
    posts = sc.nodes["frame/posts"].points
    np.testing.assert_allclose(posts[:, 1], A, atol=1e-5)
    np.testing.assert_allclose(posts[:, 0, 2], 0.0)
    # the cables leave from the exit points; the platform is CoGiRo's 1 m cube (the B_i's bounding box)
    np.testing.assert_allclose(sc.cables.points[:, 0], A, atol=1e-5)
    np.testing.assert_allclose(sc.body.dimensions, [1.0, 1.0, 1.0], atol=0.02)
    np.testing.assert_allclose(sc.ghost_body.dimensions, sc.body.dimensions)
    assert len(sc.labels) == ROBOT.m == 8


def test_platform_and_cables_follow_the_telemetry(rig, viewer):
    rig.to_idle()
    target = (0.4, -0.3, 2.3, 0.0, 0.0, 8.0)  # m, deg
    n = len(rig.events)
    rig.ok("load", {"waypoints": [list(target)]}, after="ready")
    rig.ok("start", after="running")
    # while it moves: the drawn pose is the pose of the message drawn, and the cables end on the platform's B_i
    seen_running = 0
    deadline = time.monotonic() + 20.0
    while time.monotonic() < deadline and seen_running < 5:
        msg = viewer.last_msg
        if msg["mode"] == "running":
            # one consistent snapshot: the handles are written under the viewer's lock
            with viewer._lock:
                msg, pos, wxyz, ends = (
                    viewer.last_msg,
                    viewer.scene.platform.position,
                    viewer.scene.platform.wxyz,
                    (viewer.scene.cables.points[:, 1].copy()),
                )
            x = np.asarray(msg["pose"]["actual"])
            np.testing.assert_allclose(pos, x[:3], atol=1e-9)
            np.testing.assert_allclose(_quat_matrix(wxyz), Robot.rotation(x), atol=1e-9)
            np.testing.assert_allclose(ends, x[:3] + ROBOT.platform_points @ Robot.rotation(x).T, atol=1e-5)
            # the model's cable lengths at the drawn pose are the telemetry's (mm: the plant's stretch aside)
            lengths = np.linalg.norm(ends - ROBOT.frame_points, axis=1)
            np.testing.assert_allclose(lengths, msg["cable_lengths"], atol=5e-3)
            seen_running += 1
        time.sleep(0.1)
    assert seen_running == 5, "the viewer did not draw the motion"
    rig.wait_event(lambda e: e["kind"] == "completed", 20.0, n)
    wait_until(lambda: viewer.last_msg["mode"] == "idle", 5.0, "viewer showing idle")
    pos = viewer.scene.platform.position
    np.testing.assert_allclose(pos, target[:3], atol=3e-3)
    np.testing.assert_allclose(_quat_matrix(viewer.scene.platform.wxyz), _rot_z(target[5]), atol=2e-3)
    np.testing.assert_allclose(viewer.scene.ghost.position, target[:3], atol=1e-4)  # the desired pose, at rest
    # the travelled trace ends at the platform
    assert viewer.scene.trace.visible
    np.testing.assert_allclose(viewer.scene.trace.points[-1, 1], pos, atol=3e-3)
    assert viewer.scene.planned.visible
    rig.goto()


def test_cable_colours_follow_the_tensions(viewer):
    with viewer._lock:
        msg, colours = viewer.last_msg, viewer.scene.cables.colors.copy()
    ten = msg["tensions"]
    expected = tension_rgb(ten["simulated"], ten["t_min"], ten["t_max"])
    np.testing.assert_array_equal(colours[:, 0], expected)
    np.testing.assert_array_equal(colours[:, 1], expected)
    # the robot holds still with every cable taut inside its range: no bound colour
    t = np.asarray(ten["simulated"])
    assert np.all((t > ten["t_min"][0] + 50) & (t < ten["t_max"][0] - 50)), t
    assert not any(tuple(c) in (SLACK_RGB, AT_MAX_RGB) for c in expected)
    # the per-cable table shows the same numbers
    with viewer._lock:
        table, msg = viewer.gui_tensions.content, viewer.table_msg
    for i, ti in enumerate(msg["tensions"]["simulated"]):
        assert f'data-cable="{i + 1}" data-t="{ti:.1f}"' in table


def test_tension_scale():
    lo, hi = np.full(5, 100.0), np.full(5, 5000.0)
    rgb = tension_rgb([0.0, 100.0, 2550.0, 4999.0, 6000.0], lo, hi)
    assert tuple(rgb[0]) == tuple(rgb[1]) == SLACK_RGB  # slack and at t_min stand out
    assert tuple(rgb[3]) == tuple(rgb[4]) == AT_MAX_RGB
    assert tuple(rgb[2]) not in (SLACK_RGB, AT_MAX_RGB)
    # inside the range the ramp goes from blue to orange, continuously
    ramp = tension_rgb(np.linspace(300.0, 4800.0, 200), np.full(200, 100.0), np.full(200, 5000.0)).astype(int)
    assert ramp[0, 2] > ramp[0, 0] and ramp[-1, 0] > ramp[-1, 2]
    assert np.abs(np.diff(ramp, axis=0)).max() <= 6


def test_labels_on_demand(viewer):
    viewer._set_labels(True)
    try:
        wait_until(lambda: viewer.scene.labels[0].text.endswith(" N"), 3.0, "labels with tensions")
        with viewer._lock:
            msg = viewer.last_msg
            texts = [lab.text for lab in viewer.scene.labels]
        assert texts == [f"c{i + 1} {t:.0f} N" for i, t in enumerate(msg["tensions"]["simulated"])]
        assert all(lab.visible for lab in viewer.scene.labels)
    finally:
        viewer._set_labels(False)
    assert not any(lab.visible for lab in viewer.scene.labels)


# --- polygon panel ---------------------------------------------------------------------------------------------
def test_polygon_panel_shows_the_ticks_polygon(viewer):
    with viewer._lock:
        svg, data, msg = viewer.gui_polygon.content, viewer.last_polygon, viewer.last_polygon_msg
    verts, centroid = svg_points(svg)
    td = msg["td"]
    assert td["status"] == "ok" and len(td["vertices"]) >= 3
    np.testing.assert_allclose(verts, td["vertices"], rtol=1e-5, atol=1e-3)
    np.testing.assert_allclose(centroid, td["centroid"], rtol=1e-5, atol=1e-3)
    assert f'data-margin="{td["margin_N"]:.6g}"' in svg
    # 16 bound lines, t_min dashed and t_max solid, for cables 1..8
    assert svg.count('class="bound"') == 16
    assert svg.count('data-bound="min"') == svg.count('data-bound="max"') == 8
    # the lines are the tick's: each vertex of the telemetry lies on two bound lines (two cables at a bound)
    assert data.lines_source in ("telemetry", "model")
    V = np.asarray(td["vertices"])
    t = data.tp[:, None] + data.N @ V.T  # (m, k) tensions at the vertices [N]
    lo, hi = np.asarray(msg["tensions"]["t_min"])[:, None], np.asarray(msg["tensions"]["t_max"])[:, None]
    assert np.all(t >= lo - 1e-6) and np.all(t <= hi + 1e-6)
    at_bound = (np.abs(t - lo) < 1e-6) | (np.abs(t - hi) < 1e-6)
    assert np.all(at_bound.sum(axis=0) >= 2), at_bound
    # and the centroid gives the commanded tensions
    np.testing.assert_allclose(data.tp + data.N @ np.asarray(td["centroid"]), msg["tensions"]["commanded"], atol=1e-6)


def test_polygon_lines_rebuilt_from_the_model_match_the_telemetrys(viewer):
    """For telemetry without td.tp/td.nullspace (an older control service), the lines rebuilt from the robot model
    are the controller's own: the same N (W at the desired pose, the same factorisation) and the same tp."""
    msg = viewer.last_polygon_msg
    if "tp" not in msg["td"]:
        pytest.skip("this control service does not send td.tp / td.nullspace")
    old = {**msg, "td": {k: v for k, v in msg["td"].items() if k not in ("tp", "nullspace")}}
    data = poly.polygon_data(old, ROBOT)
    assert data.lines_source == "model"
    np.testing.assert_allclose(data.N, msg["td"]["nullspace"], atol=1e-9)
    np.testing.assert_allclose(data.tp, msg["td"]["tp"], atol=1e-6)


def test_polygon_panel_rate_at_least_20_hz(viewer):
    n0, t0 = len(viewer.polygon_cost_s), time.monotonic()
    time.sleep(2.0)
    rate = (len(viewer.polygon_cost_s) - n0) / (time.monotonic() - t0)
    assert rate >= 18.0, f"polygon panel at {rate:.1f} Hz"  # 20 Hz asked, scheduling slack on a loaded machine
    assert np.median(viewer.polygon_cost_s) < 5e-3


def test_polygon_lines_from_telemetry_fields_win():
    """With ``td.tp`` and ``td.nullspace`` in the message (the contract's extension), they are used as they are."""
    N = np.zeros((8, 2))
    N[0] = [1.0, 0.0]
    N[1] = [0.0, 1.0]
    tp = np.full(8, 500.0)
    msg = {
        "tensions": {"t_min": [100.0] * 8, "t_max": [1000.0] * 8, "commanded": [500.0] * 8},
        "pose": {"desired": [0, 0, 2, 0, 0, 0]},
        "td": {
            "status": "ok",
            "vertices": [[-400, -400], [500, -400], [500, 500], [-400, 500]],
            "centroid": [50, 50],
            "margin_N": 450,
            "tp": tp.tolist(),
            "nullspace": N.tolist(),
        },
    }
    data = poly.polygon_data(msg, ROBOT)
    assert data.lines_source == "telemetry"
    np.testing.assert_array_equal(data.N, N)
    svg = poly.polygon_svg(data)
    assert svg.count('class="bound"') == 4  # the zero rows of N draw no line
    assert svg_points(svg) == ([(-400, -400), (500, -400), (500, 500), (-400, 500)], (50.0, 50.0))
    msg["td"].update(vertices=[], centroid=None, status="infeasible")
    del msg["td"]["tp"]
    assert poly.polygon_data(msg, ROBOT).lines_source == "none"  # no centroid: t_p cannot be rebuilt
    assert "no feasible polygon" in poly.polygon_svg(poly.polygon_data(msg, ROBOT))


# --- coalescing ----------------------------------------------------------------------------------------------
def test_no_lag_builds_up(rig, viewer):
    """The viewer draws at its frame rate whatever the telemetry rate, and always the newest message."""
    f0, r0 = viewer.frames, viewer.feed.link("viz-test").received
    time.sleep(2.0)
    frames = viewer.frames - f0
    received = viewer.feed.link("viz-test").received - r0
    assert received > 250  # 200 Hz telemetry
    assert 30 <= frames <= 70  # 30 Hz redraws, not one per message
    newest = rig.tel.last()["seq"]
    drawn = viewer.last_msg["seq"]
    assert newest - drawn <= 40, (newest, drawn)  # at most ~ one frame period (+ the load) behind: 200 Hz / 30 Hz


# --- e-stop, offline, recovery ---------------------------------------------------------------------------------
def test_estop_from_the_view_reaches_the_robot(rig, viewer):
    rig.to_idle()
    reply = viewer.estop()
    assert reply is not None and reply["accepted"], reply
    assert reply["mode"] == "estopped"
    assert rig.state()["mode"] == "estopped"
    assert "accepted" in viewer.gui_estop_result.content
    wait_until(lambda: 'data-mode="estopped"' in viewer.gui_status.content, 3.0, "status showing estopped")
    rig.to_idle()


def test_offline_and_recovery():
    core = ServiceProc("viz-offline").start()
    session: zenoh.Session = client(core.port)
    viewer = start_viewer(core.endpoint)
    try:
        core.wait_alive(session)
        wait_until(lambda: viewer.scene is not None and viewer._online, 15.0, "viewer online")
        wait_until(lambda: 'data-online="1"' in viewer.gui_status.content, 2.0, "status online")
        core.stop()
        wait_until(lambda: 'data-online="0"' in viewer.gui_status.content, 5.0, "OFFLINE shown")
        assert "OFFLINE" in viewer.gui_status.content
        wait_until(lambda: viewer.scene.offline_label.visible, 2.0, "offline label in the scene")
        assert np.all(viewer.scene.cables.colors == np.asarray(OFFLINE_RGB, np.uint8))
        assert viewer.estop() is None  # nobody answers: the view says so
        assert "NO REPLY" in viewer.gui_estop_result.content
        # the robot comes back on the same endpoint: the view recovers by itself
        core.proc = None
        core.start()
        core.wait_alive(session)
        wait_until(lambda: 'data-online="1"' in viewer.gui_status.content, 10.0, "back online")
        wait_until(lambda: not viewer.scene.offline_label.visible, 2.0, "scene live again")
        with viewer._lock:
            msg, colours = viewer.last_msg, viewer.scene.cables.colors.copy()
        ten = msg["tensions"]
        np.testing.assert_array_equal(colours[:, 0], tension_rgb(ten["simulated"], ten["t_min"], ten["t_max"]))
    finally:
        stop_viewer(viewer)
        session.close()
        core.close()


def test_only_the_requested_robot(rig):
    v = start_viewer(rig.service.endpoint, robot_ids=("other-robot",))
    try:
        time.sleep(1.0)
        assert v.feed.robot_ids() == ["other-robot"]
        assert v.feed.link("other-robot").received == 0
        assert v.scene is None
        assert alive_tokens(v.feed.session, contract.key_alive("viz-test"))  # the bus is there, just not followed
    finally:
        stop_viewer(v)


# --- the command line ------------------------------------------------------------------------------------------
def test_cli_serves_the_page_and_prints_its_url(rig):
    port = free_port()
    env = service_env()
    env["CSPR_VIZ_PORT"] = str(port)
    proc = subprocess.Popen(
        [sys.executable, "-m", "cspr", "viz", "--connect", rig.service.endpoint, "--robot-id", "viz-test"],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=env,
    )
    try:
        line = ""
        deadline = time.monotonic() + 30.0
        while "cspr viewer:" not in line and time.monotonic() < deadline:
            line = proc.stdout.readline()
            assert line or proc.poll() is None, "cspr viz exited"
        assert f"cspr viewer: http://127.0.0.1:{port}/" in line, line
        page = urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=5).read().decode()
        assert "<html" in page.lower()
    finally:
        proc.terminate()
        proc.wait(10)
    assert proc.returncode == 0
