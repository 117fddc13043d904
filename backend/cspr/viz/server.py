"""``cspr viz``: the live 3D view, a viser server fed by the Zenoh telemetry.

One ``ViserServer`` serves the page and its websocket on one port (viser is not ASGI: it runs beside the job
service, not inside it). A render thread draws the shown robot's newest telemetry at ``viz_fps`` (30 Hz by
default; viser coalesces anything faster) and the polygon panel at ``viz_polygon_hz`` (25 Hz): the feed keeps only
the newest sample, so no lag builds up whatever the telemetry rate.

Panel, top to bottom: the link to the console, the robot (a dropdown when several are on the bus), its mode, faults
and stop reasons, the "Emergency stop" button (a get on ``cspr/<id>/cmd/estop``, straight to the control service),
the tension legend and per-cable tensions, the cable labels switch, the feasible polygon (:mod:`cspr.viz.polygon`)
and the last events. When the robot's liveliness token goes, the view says OFFLINE and greys the robot; it draws
live again as soon as the token and the telemetry come back.
"""

from __future__ import annotations

import html
import logging
import threading
import time
from collections import deque
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import viser

from cspr.robot import Robot, RobotConfigError
from cspr.viz import polygon as poly
from cspr.viz.feed import BusFeed, RobotLink
from cspr.viz.scene import _RAMP, AT_MAX_RGB, BOUND_BAND, OFFLINE_RGB, SLACK_RGB, RobotScene, rgb_hex, tension_rgb

log = logging.getLogger(__name__)

__all__ = ["VizOptions", "VizServer"]

#: Telemetry older than this while the token is still there is shown as stale [s].
STALE_AFTER_S = 1.0
#: Status panel refresh period [s] (text, the tension table): faster is unreadable.
STATUS_PERIOD_S = 0.2
MODE_COLOURS = {
    "idle": "#6c757d",
    "ready": "#0d6efd",
    "running": "#198754",
    "paused": "#fd7e14",
    "stopping": "#fd7e14",
    "faulted": "#dc3545",
    "estopped": "#dc3545",
}
POLYGON_VIEWS = {"all bound lines": "lines", "zoom on the polygon": "polygon"}
TENSION_SOURCES = {"measured (plant)": "simulated", "commanded": "commanded"}


@dataclass(frozen=True)
class VizOptions:
    """Settings of one viewer (the CLI fills them from ``cspr.settings.Settings``' ``viz_*`` fields)."""

    host: str = "127.0.0.1"
    port: int = 8080
    robot_model: str = ""  # empty: the name in the robot's state reply
    robots_dir: Path | None = None
    fps: float = 30.0  # scene redraws per second [Hz]
    polygon_hz: float = 25.0  # polygon panel updates per second [Hz]
    trace_points: int = 2000
    console_url: str = ""


class VizServer:
    """The viewer: ``start()``, ``url``, ``stop()``. Reads the bus through a started :class:`BusFeed`."""

    def __init__(self, feed: BusFeed, options: VizOptions | None = None) -> None:
        self.feed = feed
        self.opt = options or VizOptions()
        self.server: viser.ViserServer | None = None
        self.scene: RobotScene | None = None
        self.robot_id: str | None = None
        self._models: dict[str, Robot] = {}
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._lock = threading.RLock()  # the render thread and the GUI callbacks (robot choice, labels)
        self._drawn = -1  # telemetry count of the last drawn message
        self._path_asked = 0  # the motion whose planned path was last asked for
        self._drawn_poly = -1
        self._online: bool | None = None
        self.last_msg: dict | None = None
        self.last_polygon: poly.PolygonData | None = None
        self.last_polygon_msg: dict | None = None  # the telemetry the panel was drawn from
        self.table_msg: dict | None = None  # the telemetry of the tension table
        #: frames drawn, and the CPU time of the render thread per frame and per polygon update [s] (thread time:
        #: what the viewer spends, not the waits for the GIL or a loaded machine; bench_viz reads them)
        self.frames = 0
        self.frame_cost_s: deque = deque(maxlen=2000)
        self.polygon_cost_s: deque = deque(maxlen=2000)
        self.estop_replies: list[dict | None] = []

    # --- lifecycle -------------------------------------------------------------------------------------------
    @property
    def url(self) -> str:
        """Where the page is served (the real port: viser moves to the next one when the asked one is busy)."""
        assert self.server is not None, "not started"
        return f"http://{self.opt.host}:{self.server.get_port()}/"

    def start(self) -> VizServer:
        self.server = s = viser.ViserServer(host=self.opt.host, port=self.opt.port, label="cspr viewer", verbose=False)
        s.gui.configure_theme(show_share_button=False, control_width="medium", brand_color=(27, 79, 138))
        s.scene.set_up_direction("+z")
        s.initial_camera.position = (10.0, -12.0, 8.0)  # [m], the frame's corner, above
        s.initial_camera.look_at = (0.0, 0.0, 2.0)
        self._build_gui()
        self._thread = threading.Thread(target=self._render_loop, name="cspr-viz-render", daemon=True)
        self._thread.start()
        log.info("viewer on %s", self.url)
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        if self.server is not None:
            self.server.stop()

    # --- the panel -------------------------------------------------------------------------------------------
    def _build_gui(self) -> None:
        gui = self.server.gui
        console = html.escape(self.opt.console_url)
        self.gui_header = gui.add_html(
            f'<div style="font-size:0.9em"><b>cspr</b> live view · <a id="cspr-console-link" href="{console}" '
            'target="_blank" rel="noopener">Job console ↗</a></div>'
        )
        self.gui_robot = gui.add_dropdown("Robot", ["(waiting for a robot)"], hint="robots alive on the bus")
        self.gui_robot.on_update(lambda _e: self._select(self.gui_robot.value))
        self.gui_status = gui.add_html(self._status_html(None, None))
        self.gui_estop = gui.add_button(
            "Emergency stop", color="red", icon=viser.Icon.HAND_STOP, hint="cmd/estop straight to the robot"
        )
        self.gui_estop.on_click(lambda _e: self.estop())
        self.gui_estop_result = gui.add_html("")
        with gui.add_folder("Cable tensions"):
            self.gui_source = gui.add_dropdown("Colour by", list(TENSION_SOURCES), initial_value="measured (plant)")
            self.gui_labels = gui.add_checkbox("Cable labels", False, hint="name each cable and show its tension")
            self.gui_labels.on_update(lambda _e: self._set_labels(self.gui_labels.value))
            self.gui_tensions = gui.add_html("")
        with gui.add_folder("Feasible polygon"):
            self.gui_polygon_view = gui.add_dropdown(
                "View", list(POLYGON_VIEWS), initial_value="all bound lines", hint="frame every t_min/t_max line"
            )
            self.gui_polygon = gui.add_html("<div>no telemetry yet</div>")
        with gui.add_folder("Events", expand_by_default=False):
            self.gui_events = gui.add_html("")

    def _select(self, robot_id: str) -> None:
        if robot_id not in self.feed.robot_ids():
            return
        with self._lock:
            if robot_id == self.robot_id and self.scene is not None:
                return
            self.robot_id = robot_id
            self._reset_scene()
        if self.gui_robot.value != robot_id:  # chosen from Python (or the first robot found): show it in the panel
            self.gui_robot.value = robot_id

    def _set_labels(self, on: bool) -> None:
        with self._lock:
            if self.scene is not None:
                self.scene.set_labels(on)

    def _reset_scene(self) -> None:
        if self.scene is not None:
            self.scene.remove()
        self.scene = None
        self._drawn = self._drawn_poly = -1
        self._path_asked = 0
        self._online = None

    # --- e-stop ----------------------------------------------------------------------------------------------
    def estop(self) -> dict | None:
        """E-stop the shown robot now (the panel's button); returns the control service's reply or None."""
        rid = self.robot_id
        if rid is None:
            self.gui_estop_result.content = _note("#dc3545", "No robot to stop: none is on the bus.")
            return None
        reply = self.feed.estop(rid)
        self.estop_replies.append(reply)
        now = time.strftime("%H:%M:%S")
        if reply is None:
            text = _note("#dc3545", f"{now} e-stop sent to {rid}: NO REPLY (robot unreachable).")
        elif reply.get("accepted"):
            text = _note("#198754", f"{now} e-stop accepted by {rid}: mode {reply.get('mode')}.")
        else:
            text = _note("#dc3545", f"{now} e-stop refused by {rid}: {reply.get('reason')}")
        self.gui_estop_result.content = text
        return reply

    # --- render loop -----------------------------------------------------------------------------------------
    def _model(self, robot_id: str) -> Robot | None:
        robot = self._models.get(robot_id)
        if robot is not None:
            return robot
        name = self.opt.robot_model
        if not name:
            state = self.feed.state(robot_id, timeout=0.5)
            if state is None:
                return None
            name = state["robot"]["name"]
        try:
            robot = Robot.load(name, self.opt.robots_dir)
        except (RobotConfigError, OSError) as exc:
            log.error("robot %s: cannot load its model %r: %s", robot_id, name, exc)
            return None
        self._models[robot_id] = robot
        return robot

    def _render_loop(self) -> None:
        frame_period = 1.0 / self.opt.fps
        poly_period = 1.0 / self.opt.polygon_hz
        next_frame = next_poly = next_status = time.monotonic()
        while not self._stop.is_set():
            t0 = time.monotonic()
            # a panel due within half a frame is drawn with this frame rather than one frame late
            poly_due = t0 >= next_poly - 0.5 * frame_period
            try:
                self._refresh_robots()
                drew_poly = False
                with self._lock:
                    link = self.feed.link(self.robot_id) if self.robot_id else None
                    if link is not None:
                        drew_poly = self._draw(link, draw_polygon=poly_due)
                    if t0 >= next_status:
                        next_status = t0 + STATUS_PERIOD_S
                        self._draw_status(link)
            except Exception:  # the view must outlive a bad message
                log.exception("viewer render error")
                drew_poly = poly_due
            # absolute deadlines (not "a period after the last"): a late wake-up is caught up at the next frame, so
            # the 30 Hz frames give the 25 Hz panel; after a long stall the schedule restarts instead of bursting
            if drew_poly:  # not drawn (no new telemetry yet): still due at the next frame
                next_poly = max(next_poly + poly_period, t0 - poly_period)
            next_frame = max(next_frame + frame_period, t0 - frame_period)
            self._stop.wait(max(0.0, next_frame - time.monotonic()))

    def _refresh_robots(self) -> None:
        ids = self.feed.robot_ids()
        if ids and list(self.gui_robot.options) != ids:
            self.gui_robot.options = ids
            if self.robot_id not in ids:
                self.gui_robot.value = ids[0]
        if self.robot_id is None and ids:
            self._select(ids[0])

    def _want_planned_path(self, robot_id: str, msg: dict) -> None:
        """Ask the state for the planned path of a motion drawn for the first time (in a thread of its own: the
        query can take up to its timeout, the render loop must not wait)."""
        motion = int(msg.get("motion_id") or 0)
        if not motion or motion == self._path_asked or self.scene is None:
            return
        self._path_asked = motion
        scene = self.scene

        def fetch() -> None:
            state = self.feed.state(robot_id, timeout=1.0)
            path = (state or {}).get("motion")
            if path and int(path["id"]) == motion:
                with self._lock:
                    if self.scene is scene:
                        with self.server.atomic():
                            scene.set_planned(motion, path["waypoints"])
            elif state is None:
                self._path_asked = 0  # no answer: ask again with the next message

        threading.Thread(target=fetch, name="cspr-viz-path", daemon=True).start()

    def _draw(self, link: RobotLink, draw_polygon: bool) -> bool:
        """Draw the newest telemetry if it is new (or the online state changed); True if the polygon was drawn."""
        online = link.alive and link.received > 0 and time.monotonic() - link.received_at < STALE_AFTER_S
        if link.received == self._drawn and online == self._online:
            return False
        received, msg = self.feed.latest(link.robot_id)
        if msg is None:
            return False
        if self.scene is None:
            robot = self._model(link.robot_id)
            if robot is None or robot.m != len(msg["tensions"]["t_min"]):
                return False
            self.scene = RobotScene(self.server, robot, self.opt.trace_points)
            self.scene.set_labels(self.gui_labels.value)
        t0 = time.thread_time()
        with self.server.atomic():
            self.scene.update(msg, TENSION_SOURCES[self.gui_source.value], online)
        self.frame_cost_s.append(time.thread_time() - t0)
        self.frames += 1
        self._drawn, self._online, self.last_msg = received, online, msg
        self._want_planned_path(link.robot_id, msg)
        if draw_polygon and received != self._drawn_poly:
            t1 = time.thread_time()
            data = poly.polygon_data(msg, self.scene.robot)
            view = POLYGON_VIEWS[self.gui_polygon_view.value]
            self.gui_polygon.content = poly.polygon_svg(data, title=link.robot_id, view=view)
            self.polygon_cost_s.append(time.thread_time() - t1)
            self.last_polygon, self.last_polygon_msg = data, msg
            self._drawn_poly = received
            return True
        return False

    def _draw_status(self, link: RobotLink | None) -> None:
        msg = self.last_msg if link is not None else None
        self.gui_status.content = self._status_html(link, msg)
        if msg is not None:
            online = link is not None and link.alive
            self.gui_tensions.content = _tension_table(msg, TENSION_SOURCES[self.gui_source.value], online)
            self.table_msg = msg
        if link is not None:
            rows = [
                f"<li>t={e.get('t', 0):.2f} s {html.escape(e.get('kind', ''))} → {html.escape(e.get('mode', ''))}"
                f"{': ' + html.escape(str(e['detail'])) if e.get('detail') else ''}</li>"
                for e in reversed(link.events)
            ]
            self.gui_events.content = f'<ul style="font-size:0.8em;padding-left:1.2em">{"".join(rows)}</ul>'

    @staticmethod
    def _status_html(link: RobotLink | None, msg: dict | None) -> str:
        if link is None:
            return _note("#6c757d", "No robot on the bus yet (waiting for a liveliness token).")
        rid = html.escape(link.robot_id)
        age = time.monotonic() - link.received_at if link.received else float("inf")
        if not link.alive:
            return (
                f'<div id="cspr-status" data-online="0" style="background:#dc3545;color:#fff;padding:6px;'
                f'border-radius:4px"><b>{rid}: OFFLINE</b><br>liveliness lost; showing the last known state '
                "(greyed). The view resumes by itself when the control service is back.</div>"
            )
        if msg is None:
            return _note("#6c757d", f"{rid}: alive, waiting for telemetry.")
        mode = msg["mode"]
        colour = MODE_COLOURS.get(mode, "#6c757d")
        stale = f"<br><b>no telemetry for {age:.1f} s</b>" if age > STALE_AFTER_S else ""
        faults = ", ".join(msg.get("faults") or []) or "none"
        stops = ", ".join(msg.get("stop_reasons") or []) or "none"
        err = msg.get("tracking_error") or {}
        td = msg["td"]
        job = html.escape(str(msg.get("job_id") or "—"))
        return (
            f'<div id="cspr-status" data-online="1" data-mode="{html.escape(mode)}" style="font-size:0.85em">'
            f'<div style="background:{colour};color:#fff;padding:4px 6px;border-radius:4px"><b>{rid}</b> · mode '
            f"<b>{html.escape(mode).upper()}</b>{stale}</div>"
            f"faults: <b>{html.escape(faults)}</b> · stop reasons: {html.escape(stops)}<br>"
            f"motion {msg.get('motion_id', 0)} (job {job}) · progress {100 * float(msg.get('progress', 0)):.0f} %"
            f" · payload {float(msg.get('payload_kg') or 0):.0f} kg<br>"
            f"tracking error {float(err.get('position_mm', 0)):.2f} mm / {float(err.get('orientation_deg', 0)):.3f}°"
            f" · TD {html.escape(str(td.get('status')))}, margin {float(td.get('margin_N') or 0):.0f} N</div>"
        )


def _note(colour: str, text: str) -> str:
    return f'<div style="color:{colour};font-size:0.85em">{html.escape(text)}</div>'


def _tension_table(msg: dict, source: str, online: bool = True) -> str:
    """The legend (one scale t_min..t_max, the two bound colours) and each cable's tension in its colour (grey
    when the robot is offline: the numbers are the last known ones)."""
    ten = msg["tensions"]
    t, lo, hi = ten[source], ten["t_min"], ten["t_max"]
    rgb = tension_rgb(t, lo, hi) if online else np.tile(OFFLINE_RGB, (len(t), 1))
    stops = ", ".join(rgb_hex(c) for c in _RAMP.astype(int))
    band = round(100 * BOUND_BAND)
    legend = (
        '<div style="font-size:0.8em">'
        f'<div style="height:10px;background:linear-gradient(to right, {rgb_hex(SLACK_RGB)} 0 {band}%, {stops}, '
        f'{rgb_hex(AT_MAX_RGB)} {100 - band}% 100%)"></div>'
        f'<div style="display:flex;justify-content:space-between"><span>t_min {min(lo):.0f} N</span>'
        f"<span>t_max {max(hi):.0f} N</span></div>"
        f'<span style="color:{rgb_hex(SLACK_RGB)}">■</span> at t_min (slack) · '
        f'<span style="color:{rgb_hex(AT_MAX_RGB)}">■</span> at t_max</div>'
    )
    cells = "".join(
        f'<td class="cable" data-cable="{i + 1}" data-t="{t[i]:.1f}" style="background:{rgb_hex(rgb[i])};'
        f'padding:1px 3px;text-align:right">c{i + 1}<br>{t[i]:.0f}</td>'
        for i in range(len(t))
    )
    return f'{legend}<table style="font-size:0.75em;border-collapse:collapse;width:100%"><tr>{cells}</tr></table>'
