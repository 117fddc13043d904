"""The operator console in a real Chromium against a real ``cspr core`` and job service on loopback.

Order matters within the module (one stack): the offline test kills and restarts the control service last.
"""

from __future__ import annotations

import re
import time
from pathlib import Path

import httpx
import pytest
from conftest import shot
from console_stack import ROBOT, ConsoleStack
from playwright.sync_api import Page, expect

pytestmark = pytest.mark.slow


def sign_in(page: Page, st: ConsoleStack, role: str = "operator") -> None:
    page.goto(st.url + "/")
    page.get_by_label("Token").fill(st.tokens[role])
    page.get_by_role("button", name="Sign in").click()
    expect(page.get_by_test_id("role")).to_contain_text(role)


def tab(page: Page, name: str) -> None:
    page.get_by_role("tab", name=name).click()


def fill(page: Page, label: str, value: float | str) -> None:
    page.get_by_label(label, exact=True).fill(str(value))


def small_job(page: Page, pick=(0.1, 0.0, 1.9), place=(-0.1, 0.0, 1.9), payload: float = 30) -> None:
    """Three short motions near the centre (as tests/service_procs.small_job)."""
    for which, p in (("Pick", pick), ("Place", place)):
        for axis, v in zip(("x [m]", "y [m]", "z [m]"), p, strict=True):
            fill(page, f"{which} {axis}", v)
    fill(page, "Payload [kg]", payload)
    fill(page, "Speed [m/s]", 0.5)
    for h in ("Approach height [m]", "Lift height [m]", "Retreat height [m]"):
        fill(page, h, 0.1)
    fill(page, "Dwell [s]", 0.1)


def ensure_idle(st: ConsoleStack) -> None:
    mode = st.robot()["state"]["mode"]
    if mode in ("estopped", "faulted"):
        httpx.post(f"{st.url}/api/v1/robots/{ROBOT}/commands/reset", headers=st.h(), timeout=5)


def test_sign_in_shows_role_and_live_robot(stack: ConsoleStack, new_page) -> None:
    page, _ = new_page()
    page.goto(stack.url + "/")
    page.get_by_label("Token").fill("cspr_not-a-token")
    page.get_by_role("button", name="Sign in").click()
    expect(page.get_by_role("alert")).to_contain_text("not valid")
    sign_in(page, stack)
    expect(page.get_by_test_id("robot-mode")).to_contain_text("Idle")
    expect(page.get_by_test_id("valid-commands")).to_contain_text("home")
    # eight tensions within [t_min, t_max] from the stream, and the polygon of the current tick with its centroid
    for i in range(1, 9):
        expect(page.get_by_test_id(f"tension-{i}")).to_have_text(re.compile(r"^\d+ N"))
    values = [int(page.get_by_test_id(f"tension-{i}").inner_text().split()[0]) for i in range(1, 9)]
    assert all(100 <= v <= 5000 for v in values), values
    expect(page.get_by_test_id("polygon")).to_be_visible()
    expect(page.get_by_test_id("centroid")).to_be_visible()
    # telemetry carries td.tp and td.nullspace: the cables' t_min / t_max lines of the paper's Fig. 1 are drawn
    assert page.locator("[data-testid=polygon] line.bound").count() >= 4
    assert float(page.get_by_test_id("td-margin").inner_text()) > 0
    shot(page, "robot", doc=True)
    # the header links to the live 3D view the job service names (CSPR_API_VIEWER_URL / viz host and port)
    expect(page.get_by_test_id("viewer-link")).to_have_attribute("href", "http://127.0.0.1:8080/")
    page.get_by_role("button", name="Sign out").click()
    expect(page.get_by_label("Token")).to_be_visible()


def test_valid_job_reaches_succeeded(stack: ConsoleStack, new_page) -> None:
    ensure_idle(stack)
    page, _ = new_page()
    sign_in(page, stack)
    tab(page, "New job")
    # a click on the top view sets the pick pose's x, y (the map spans x [-7, 7] m, y [-5, 5] m; its centre is 0, 0)
    ws = page.get_by_test_id("workspace-map")
    expect(ws).to_be_visible()
    box = ws.bounding_box()
    assert box is not None
    ws.click(position={"x": box["width"] / 2, "y": box["height"] / 2})
    assert abs(float(page.get_by_label("Pick x [m]", exact=True).input_value())) < 0.3
    assert abs(float(page.get_by_label("Pick y [m]", exact=True).input_value())) < 0.3
    page.get_by_role("radio", name="place").check()
    ws.click(position={"x": box["width"] * 0.75, "y": box["height"] / 2})
    assert float(page.get_by_label("Place x [m]", exact=True).input_value()) > 2
    small_job(page)
    ref = page.get_by_label("Client reference").input_value()
    page.get_by_role("button", name="Submit job").click()
    expect(page.get_by_test_id("submit-result")).to_contain_text("queued")
    shot(page, "job-form", doc=True)
    tab(page, "History")
    row = page.get_by_test_id(f"history-{ref}")
    expect(row).to_contain_text("Succeeded", timeout=60_000)
    job = httpx.get(f"{stack.url}/api/v1/jobs", params={"limit": 5}, headers=stack.h()).json()["items"]
    assert any(j["client_ref"] == ref and j["state"] == "succeeded" for j in job)
    shot(page, "history", doc=True)
    tab(page, "Events")
    log = page.get_by_test_id("events-table")
    expect(log).to_contain_text("completed")  # the robot's event
    expect(log).to_contain_text(re.compile(r"Succeeded.*completed \(3 motions\)"))  # the job's transition
    shot(page, "events", doc=True)


def test_infeasible_job_shows_reason_at_field_and_segment(stack: ConsoleStack, new_page) -> None:
    page, _ = new_page()
    sign_in(page, stack)
    tab(page, "New job")
    fill(page, "Payload [kg]", 1200)  # over the API's range: a validation_error on payload_kg
    page.get_by_role("button", name="Submit job").click()
    expect(page.locator("#f-payload_kg-err")).to_contain_text("1000")
    fill(page, "Pick z [m]", 9)  # outside CoGiRo's pose limits: pose_limit on pick.z
    fill(page, "Payload [kg]", 30)
    page.get_by_role("button", name="Submit job").click()
    expect(page.locator("#f-pick-z-err")).to_contain_text("outside the robot's workspace")
    expect(page.locator("#f-payload_kg-err")).to_have_count(0)
    # 700 kg near a top corner: the tensions are infeasible on the lift segment, shown there with the hint
    small_job(page, pick=(3.5, 2.5, 3.5), place=(-0.5, 0.0, 1.5), payload=700)
    page.get_by_role("button", name="Submit job").click()
    lift = page.get_by_test_id("segment-error-lift")
    expect(lift).to_contain_text("no admissible tensions")
    expect(lift).to_contain_text("At most about")
    shot(page, "job-infeasible", doc=True)


def test_preview_plots_margins(stack: ConsoleStack, new_page) -> None:
    page, _ = new_page()
    sign_in(page, stack)
    tab(page, "New job")
    small_job(page)
    page.get_by_role("button", name="Preview margins").click()
    expect(page.get_by_test_id("preview-verdict")).to_contain_text("Feasible")
    expect(page.get_by_test_id("preview-verdict")).to_contain_text(re.compile(r"Weakest point: \w+ at \d+ %"))
    for seg in ("approach", "lift", "transfer", "place", "retreat"):
        expect(page.get_by_test_id(f"margin-{seg}")).to_have_count(1)
    page.get_by_test_id("preview-plot").scroll_into_view_if_needed()
    shot(page, "preview", doc=True)


def test_queue_operations(stack: ConsoleStack, new_page) -> None:
    ensure_idle(stack)
    page, _ = new_page()
    sign_in(page, stack)
    tab(page, "Queue")
    page.get_by_role("button", name="Pause dispatching").click()
    expect(page.get_by_text("Dispatching PAUSED")).to_be_visible()
    q = f"{stack.url}/api/v1/robots/{ROBOT}/queue"
    assert httpx.get(q, headers=stack.h()).json()["paused"] is True
    ids = []
    for k in range(3):
        body = {
            "client_ref": f"queue-op-{k}-{time.time_ns()}",
            "pick": {"x": 0.1, "y": 0.0, "z": 1.9},
            "place": {"x": -0.1, "y": 0.0, "z": 1.9},
            "payload_kg": 10,
        }
        r = httpx.post(f"{stack.url}/api/v1/jobs", json=body, headers=stack.h(), timeout=10)
        assert r.status_code == 201, r.text
        ids.append(r.json()["id"])
    table = page.get_by_test_id("queue-table")
    for i in ids:
        expect(table).to_contain_text(i)
    shot(page, "queue", doc=True)
    row = table.locator("tr", has_text=ids[2])
    row.get_by_role("button", name="Move to front").click()
    expect(table.locator("tbody tr").first).to_contain_text(ids[2])
    assert httpx.get(q, headers=stack.h()).json()["queued"][0] == ids[2]
    row = table.locator("tr", has_text=ids[1])
    row.get_by_role("spinbutton").fill("7")
    row.get_by_role("button", name="Set").click()
    expect(page.get_by_role("spinbutton", name=f"priority of {ids[1]}")).to_have_value("7")
    assert httpx.get(f"{stack.url}/api/v1/jobs/{ids[1]}", headers=stack.h()).json()["priority"] == 7
    table.locator("tr", has_text=ids[0]).get_by_role("button", name="Remove").click()
    table.locator("tr", has_text=ids[1]).get_by_role("button", name="Cancel").click()
    table.locator("tr", has_text=ids[2]).get_by_role("button", name="Cancel").click()
    expect(table.locator("tbody tr")).to_have_count(0)
    states = {httpx.get(f"{stack.url}/api/v1/jobs/{i}", headers=stack.h()).json()["state"] for i in ids}
    assert states == {"cancelled"}
    page.get_by_role("button", name="Resume dispatching").click()
    expect(page.get_by_role("button", name="Pause dispatching")).to_be_visible()
    assert httpx.get(q, headers=stack.h()).json()["paused"] is False
    tab(page, "History")
    page.get_by_label("State").select_option("cancelled")
    expect(page.get_by_test_id("history-table")).to_contain_text(ids[0])
    with page.expect_download() as dl:
        page.get_by_role("button", name="Export CSV").click()
    csv = Path(dl.value.path()).read_text()
    assert csv.splitlines()[0].startswith("job_id,client_ref,robot_id")
    assert ids[0] in csv


def test_estop_then_reset(stack: ConsoleStack, new_page) -> None:
    ensure_idle(stack)
    page, _ = new_page()
    sign_in(page, stack)
    tab(page, "Queue")  # the button is on every screen
    t0 = time.monotonic()
    page.get_by_role("button", name="Emergency stop").click()
    expect(page.get_by_test_id("estop-banner")).to_be_visible()
    expect(page.get_by_test_id("header-mode")).to_contain_text("EMERGENCY STOPPED")
    assert stack.robot()["state"]["mode"] == "estopped"
    assert time.monotonic() - t0 < 5
    tab(page, "Robot")
    expect(page.get_by_test_id("robot-mode")).to_contain_text("EMERGENCY STOPPED")
    expect(page.locator("#cmd-resume-why")).to_contain_text("not possible while estopped")
    shot(page, "estopped", doc=True)
    page.locator("#cmd-reset").click()
    dialog = page.get_by_role("dialog")
    expect(dialog).to_contain_text("Reset the robot?")
    dialog.get_by_role("button", name="Cancel").click()
    time.sleep(0.5)
    assert stack.robot()["state"]["mode"] == "estopped", "cancelled reset must not be sent"
    # by keyboard: the dialog takes focus on Cancel, Escape closes it, Tab then Enter confirms
    page.locator("#cmd-reset").click()
    expect(page.get_by_role("dialog").get_by_role("button", name="Cancel")).to_be_focused()
    page.keyboard.press("Escape")
    expect(page.get_by_role("dialog")).to_have_count(0)
    page.locator("#cmd-reset").click()
    time.sleep(0.5)  # several telemetry frames re-render the page meanwhile: the focus must stay
    page.keyboard.press("Tab")
    expect(page.get_by_role("dialog").get_by_role("button", name="Confirm reset")).to_be_focused()
    page.keyboard.press("Enter")
    expect(page.get_by_test_id("robot-mode")).to_contain_text("Idle")
    expect(page.get_by_test_id("estop-banner")).to_have_count(0)
    assert stack.robot()["state"]["mode"] == "idle"


def test_estop_mid_job_fails_it_and_holds_the_queue_until_acknowledged(stack: ConsoleStack, new_page) -> None:
    ensure_idle(stack)
    page, _ = new_page()
    sign_in(page, stack)
    body = {
        "client_ref": f"held-{time.time_ns()}",
        "pick": {"x": 1.0, "y": 0.0, "z": 1.5},
        "place": {"x": -1.0, "y": 0.0, "z": 1.5},
        "payload_kg": 20,
        "speed_m_s": 0.2,
        "dwell_s": 0.1,
    }
    r = httpx.post(f"{stack.url}/api/v1/jobs", json=body, headers=stack.h(), timeout=10)
    assert r.status_code == 201, r.text
    job = r.json()["id"]
    expect(page.get_by_test_id("current-job")).to_contain_text(job, timeout=30_000)
    page.get_by_role("button", name="Emergency stop").click()
    expect(page.get_by_test_id("held-banner")).to_contain_text(job, timeout=20_000)
    assert httpx.get(f"{stack.url}/api/v1/jobs/{job}", headers=stack.h()).json()["state"] == "failed"
    tab(page, "Queue")
    expect(page.get_by_test_id("queue-held")).to_contain_text(job)
    shot(page, "queue-held", doc=True)
    page.get_by_role("button", name="Acknowledge and release the queue").click()
    page.get_by_role("dialog").get_by_role("button", name="Confirm: release").click()
    expect(page.get_by_test_id("queue-held")).to_have_count(0)
    expect(page.get_by_test_id("held-banner")).to_have_count(0, timeout=10_000)
    q = httpx.get(f"{stack.url}/api/v1/robots/{ROBOT}/queue", headers=stack.h()).json()
    assert q["held_by"] is None
    ensure_idle(stack)


def test_viewer_sees_disabled_controls_with_the_role_needed(stack: ConsoleStack, new_page) -> None:
    page, _ = new_page()
    sign_in(page, stack, "viewer")
    estop = page.get_by_role("button", name="Emergency stop")
    expect(estop).to_be_disabled()
    expect(page.locator(".estop-why")).to_contain_text("needs the integrator role")
    expect(page.locator("#cmd-reset")).to_be_disabled()
    expect(page.locator("#cmd-reset-why")).to_contain_text("needs the operator role")
    tab(page, "New job")
    expect(page.get_by_role("button", name="Submit job")).to_be_disabled()
    expect(page.locator("#submit-job-why")).to_contain_text("needs the integrator role")
    tab(page, "Queue")
    expect(page.locator("#q-pause")).to_be_disabled()
    shot(page, "viewer", doc=True)
    # an integrator may stop the robot but not restart it
    page2, _ = new_page()
    sign_in(page2, stack, "integrator")
    expect(page2.get_by_role("button", name="Emergency stop")).to_be_enabled()
    expect(page2.locator("#cmd-reset-why")).to_contain_text("needs the operator role")


@pytest.mark.parametrize("size", [(1280, 800), (768, 1024)])
def test_estop_same_place_on_every_screen_and_keyboard_reachable(stack: ConsoleStack, new_page, size) -> None:
    page, _ = new_page(*size)
    sign_in(page, stack)
    boxes = []
    for name in ("Robot", "New job", "Queue", "History", "Events"):
        tab(page, name)
        b = page.get_by_role("button", name="Emergency stop").bounding_box()
        assert b is not None
        boxes.append((round(b["x"]), round(b["y"]), round(b["width"]), round(b["height"])))
        shot(page, f"{size[0]}x{size[1]}-{name.replace(' ', '-').lower()}")
        # nothing wider than the window (usable at this width without horizontal scrolling)
        assert page.evaluate("document.documentElement.scrollWidth") <= size[0] + 1, name
    assert len(set(boxes)) == 1, boxes
    x, y, w, h = boxes[0]
    assert y < 20 and size[0] - (x + w) < 20 and w >= 120 and h >= 44, boxes[0]
    # keyboard: Tab reaches the e-stop
    page.get_by_role("button", name="Sign out").focus()
    for _ in range(40):
        page.keyboard.press("Tab")
        if (
            page.evaluate("document.activeElement && document.activeElement.getAttribute('aria-label')")
            == "Emergency stop"
        ):
            break
    else:
        pytest.fail("Tab never reached the Emergency stop button")
    if size == (768, 1024):
        tab(page, "Robot")
        shot(page, "tablet", doc=True)


def test_offline_state_and_recovery(stack: ConsoleStack, new_page) -> None:
    page, _ = new_page()
    sign_in(page, stack)
    expect(page.get_by_test_id("robot-mode")).to_contain_text("Idle")
    stack.kill_core()
    banner = page.get_by_test_id("offline-banner")
    expect(banner).to_contain_text("ROBOT OFFLINE", timeout=10_000)
    expect(banner).to_contain_text("last seen")
    expect(page.get_by_test_id("header-mode")).to_contain_text("OFFLINE")
    expect(page.locator("#cmd-home-why")).to_contain_text("robot offline")
    shot(page, "offline", doc=True)
    stack.restart_core()
    expect(banner).to_have_count(0, timeout=30_000)
    expect(page.get_by_test_id("robot-mode")).to_contain_text("Idle")
    expect(page.get_by_test_id("tension-1")).to_have_text(re.compile(r"^\d+ N"))


def test_job_service_restart_reconnects_without_reload(stack: ConsoleStack, new_page) -> None:
    page, probs = new_page()
    sign_in(page, stack)
    expect(page.get_by_test_id("robot-mode")).to_contain_text("Idle")
    page.evaluate("window.__sameDocument = true")  # gone if the page reloads
    stack.api.stop()
    expect(page.get_by_test_id("offline-banner")).to_contain_text("reconnecting", timeout=10_000)
    stack.api.start()
    stack.api.wait_healthy(stack.url, timeout=60)
    expect(page.get_by_test_id("offline-banner")).to_have_count(0, timeout=30_000)
    expect(page.get_by_test_id("tension-1")).to_have_text(re.compile(r"^\d+ N"))
    seq0 = int(page.locator("[data-seq]").get_attribute("data-seq") or -1)
    page.wait_for_function(f"Number(document.querySelector('[data-seq]').getAttribute('data-seq')) > {seq0}")
    assert page.evaluate("window.__sameDocument") is True
    assert probs.http, "the outage was not seen by the page (no refused request)"
