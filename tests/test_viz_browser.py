"""The live 3D view in a real browser: Debian's Chromium through Playwright, the viewer on a real ``cspr core``.

Chromium renders WebGL in software here (swiftshader flags in viz_procs.CHROMIUM_ARGS), a few frames per second,
enough to check that the page loads without console errors, that the scene is drawn (the canvas is not blank), that
the polygon panel reached the page, and that the Emergency stop button reaches the robot. The screenshots go to
out/screenshots/ and, for the documentation, to docs/img/viewer.png.
"""

from __future__ import annotations

import io
import os
import shutil
import time
from pathlib import Path

import numpy as np
import pytest
from viz_procs import CHROMIUM, CHROMIUM_ARGS, start_viewer, stop_viewer, svg_points, wait_until
from zenoh_procs import Rig

playwright_sync = pytest.importorskip("playwright.sync_api")
Image = pytest.importorskip("PIL.Image")

REPO = Path(__file__).resolve().parents[1]
SHOTS = REPO / "out" / "screenshots"
DOC_IMG = REPO / "docs" / "img" / "viewer.png"
#: The page, the websocket and the software-rendered first frame take a while on a loaded 2-core machine [ms].
LOAD_TIMEOUT_MS = 60_000

pytestmark = pytest.mark.skipif(not os.access(CHROMIUM, os.X_OK), reason=f"{CHROMIUM} not installed")


@pytest.fixture(scope="module")
def rig():
    r = Rig.start("viz-browser")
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


@pytest.fixture(scope="module")
def page(viewer):
    problems: list[str] = []
    with playwright_sync.sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS, headless=True)
        try:
            pg = browser.new_page(viewport={"width": 1400, "height": 860})
            pg.on("console", lambda m: problems.append(m.text) if m.type == "error" else None)
            pg.on("pageerror", lambda e: problems.append(f"page error: {e}"))
            pg.goto(viewer.url)
            pg.wait_for_selector("canvas", timeout=LOAD_TIMEOUT_MS)
            pg.wait_for_selector("svg.cspr-polygon circle.vertex", timeout=LOAD_TIMEOUT_MS)
            pg.problems = problems  # type: ignore[attr-defined]
            yield pg
        finally:
            browser.close()


def _close_notifications(pg) -> None:
    """viser's own "software WebGL" notice would hide part of the scene in the screenshots."""
    for button in pg.locator(".mantine-Notification-closeButton").all():
        try:
            button.click(timeout=10_000, force=True)
        except Exception:  # already gone
            pass


def test_page_loads_without_console_errors_and_the_scene_renders(page, rig, viewer):
    time.sleep(2.0)  # a few software-rendered frames
    assert page.problems == [], page.problems
    assert page.get_by_role("button", name="Emergency stop").count() == 1
    links = page.evaluate("() => [...document.querySelectorAll('a')].map(a => [a.textContent, a.getAttribute('href')])")
    assert any(text.startswith("Job console") and href == viewer.opt.console_url for text, href in links), links
    # the canvas is not blank: a real drawing has many colours and contrast, a blank canvas one colour
    png = page.locator("canvas").first.screenshot()
    img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=float)
    assert img.std() > 10.0, f"canvas looks blank (std {img.std():.1f})"
    assert len(np.unique(img.reshape(-1, 3).astype(int), axis=0)) > 50
    # the polygon panel in the page is the viewer's current one (compared with the telemetry in test_viz.py)
    svg = page.locator("svg.cspr-polygon").first.evaluate("e => e.outerHTML")
    verts, centroid = svg_points(svg)
    assert len(verts) >= 3 and centroid is not None
    assert page.locator("svg.cspr-polygon line.bound").count() == 16


def test_screenshot_of_a_motion(page, rig, viewer):
    """The documentation's screenshot: CoGiRo moving, cable labels on, the trace and the ghost."""
    rig.to_idle()
    page.get_by_label("Cable labels").check()
    # slow (0.1 m/s, ~15 s), so that the software-rendered page, about a second behind, shows it moving
    body = {"waypoints": [[1.2, 0.8, 2.4, 0, 0, 10]], "payload_kg": 100, "limits": {"v_max_lin": 0.1}}
    rig.ok("load", body, after="ready")
    rig.ok("start", after="running")
    _close_notifications(page)
    page.mouse.move(700, 800)  # no tooltip in the picture
    wait_until(lambda: viewer.last_msg["progress"] > 0.5, 30.0, "motion half way")
    page.locator('#cspr-status[data-mode="running"]').wait_for(timeout=10_000)
    SHOTS.mkdir(parents=True, exist_ok=True)
    shot = SHOTS / "viewer.png"
    page.screenshot(path=str(shot))
    assert shot.stat().st_size > 20_000
    DOC_IMG.parent.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(shot, DOC_IMG)
    assert viewer.scene.labels[0].visible and viewer.scene.payload.visible
    rig.wait_mode("idle", timeout=30.0)
    page.get_by_label("Cable labels").uncheck()
    rig.goto()


def test_emergency_stop_button_reaches_the_robot(page, rig):
    rig.to_idle()
    n = len(rig.events)
    page.get_by_role("button", name="Emergency stop").click()
    ev = rig.wait_event(lambda e: e["kind"] == "mode" and e["mode"] == "estopped", 5.0, n)
    assert ev["mode"] == "estopped"
    assert rig.state()["mode"] == "estopped"
    page.get_by_text("e-stop accepted").first.wait_for(timeout=10_000)
    page.locator('#cspr-status[data-mode="estopped"]').wait_for(timeout=10_000)
    SHOTS.mkdir(parents=True, exist_ok=True)
    page.screenshot(path=str(SHOTS / "viewer-estopped.png"))
    rig.to_idle()
