"""The 3D scene of one robot in a viser server: frame, platform, ghost, cables coloured by tension, paths, labels.

Geometry comes from the robot model (exit points A_i in the base frame, attachment points B_i in the platform
frame: ``cspr.Robot.load``), never from constants here: the frame is drawn through the A_i, the platform as the
bounding box of the B_i (CoGiRo's 1 m cube), the cables from A_i to the platform's B_i at the live pose.

Every node is added once; updates assign handle attributes (re-adding a node would replace its handle), so a
frame costs a few attribute assignments: the platform pose, the 8 cables' end points and colours in one
line-segments handle, the ghost's pose and the trace.

Tension colours: one scale between t_min and t_max for every cable (the legend in the panel shows it). Inside
the range a blue → yellow → orange ramp; a cable within :data:`BOUND_BAND` of its range from t_min (slack or
about to be) is magenta, one as close to t_max is red, so both stand out from the ramp.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import viser
import viser.transforms as vtf

from cspr.robot import Robot

__all__ = ["AT_MAX_RGB", "BOUND_BAND", "OFFLINE_RGB", "SLACK_RGB", "RobotScene", "tension_rgb"]

#: Fraction of [t_min, t_max] next to a bound in which a cable is shown as "at the bound".
BOUND_BAND = 0.02
SLACK_RGB = (255, 0, 255)  # at or below t_min: slack or about to be
AT_MAX_RGB = (255, 0, 0)  # at or above t_max
OFFLINE_RGB = (150, 150, 150)  # the robot's liveliness is gone: what is drawn is stale
#: Ramp stops inside the range (normalised tension 0..1): blue, teal, pale yellow, orange (no red, no magenta).
_RAMP = np.array([[44, 123, 182], [171, 217, 233], [255, 255, 191], [253, 174, 97]], dtype=float)
PLATFORM_RGB = (90, 110, 140)
GHOST_RGB = (40, 170, 90)
PAYLOAD_RGB = (200, 140, 40)
FRAME_RGB = (110, 110, 110)
TRACE_RGB = (30, 30, 30)
PLANNED_RGB = (40, 170, 90)
#: Line widths are in screen pixels, so cables stay visible from across the 15 m frame.
#: Trace sampling: a new point when the platform has moved this far [m].
TRACE_STEP_M = 0.002


def tension_rgb(t: Sequence[float], t_min: Sequence[float], t_max: Sequence[float]) -> np.ndarray:
    """(m, 3) uint8 colours of tensions t [N] on the scale [t_min, t_max] (per cable bounds)."""
    t = np.asarray(t, dtype=float)
    lo = np.asarray(t_min, dtype=float)
    hi = np.asarray(t_max, dtype=float)
    s = (t - lo) / np.maximum(hi - lo, 1e-9)
    inner = np.clip((s - BOUND_BAND) / (1.0 - 2.0 * BOUND_BAND), 0.0, 1.0) * (len(_RAMP) - 1)
    k = np.minimum(inner.astype(int), len(_RAMP) - 2)
    frac = (inner - k)[:, None]
    rgb = _RAMP[k] * (1.0 - frac) + _RAMP[k + 1] * frac
    rgb[s <= BOUND_BAND] = SLACK_RGB
    rgb[s >= 1.0 - BOUND_BAND] = AT_MAX_RGB
    return np.round(rgb).astype(np.uint8)


def rgb_hex(rgb: Sequence[int]) -> str:
    return "#{:02x}{:02x}{:02x}".format(*(int(c) for c in rgb))


def _wxyz(pose: np.ndarray) -> np.ndarray:
    return vtf.SO3.from_matrix(Robot.rotation(pose)).wxyz


class _Polyline:
    """The last n points of a path, kept in a numpy ring (no per-frame list building); a point is added only
    when it is TRACE_STEP_M away from the previous one."""

    def __init__(self, n: int) -> None:
        self.buf = np.zeros((max(2, n), 3), np.float32)
        self.count = 0  # points ever added

    def __len__(self) -> int:
        return min(self.count, len(self.buf))

    def clear(self) -> None:
        self.count = 0

    def add(self, p: np.ndarray) -> bool:
        n = len(self.buf)
        if self.count and np.linalg.norm(self.buf[(self.count - 1) % n] - p) <= TRACE_STEP_M:
            return False
        self.buf[self.count % n] = p
        self.count += 1
        return True

    def points(self) -> np.ndarray:
        n = len(self.buf)
        if self.count <= n:
            return self.buf[: self.count]
        k = self.count % n
        return np.concatenate([self.buf[k:], self.buf[:k]])

    def segments(self) -> np.ndarray:
        """(k-1, 2, 3) consecutive pairs (one degenerate segment while there is a single point)."""
        pts = self.points()
        if len(pts) < 2:
            pts = np.repeat(pts[:1], 2, axis=0)
        return np.stack([pts[:-1], pts[1:]], axis=1)


class RobotScene:
    """The scene nodes of one robot under ``/robot`` and their per-frame update (call from one thread)."""

    def __init__(self, server: viser.ViserServer, robot: Robot, trace_points: int = 2000) -> None:
        self.server = server
        self.robot = robot
        self.m = robot.m
        sc = server.scene
        A = robot.frame_points
        B = robot.platform_points
        lo_b, hi_b = B.min(axis=0), B.max(axis=0)
        self.platform_size = np.maximum(hi_b - lo_b, 0.05)  # [m] (a flat platform still gets a visible box)
        self.platform_centre = (lo_b + hi_b) / 2.0  # in the platform frame [m]
        self.nodes: dict[str, object] = {}
        # the frame: a post from the ground up to each exit point, the exit points, and the top ring through them
        ground = A.copy()
        ground[:, 2] = 0.0
        self.nodes["frame/posts"] = sc.add_line_segments(
            "/robot/frame/posts", np.stack([ground, A], axis=1), FRAME_RGB, thickness=2.0, thickness_units="screen"
        )
        order = np.argsort(np.arctan2(A[:, 1], A[:, 0]))  # around the frame, so the ring does not cross itself
        ring = np.stack([A[order], A[np.roll(order, -1)]], axis=1)
        self.nodes["frame/top"] = sc.add_line_segments(
            "/robot/frame/top", ring, FRAME_RGB, thickness=1.5, thickness_units="screen"
        )
        self.nodes["frame/exit_points"] = sc.add_point_cloud(
            "/robot/frame/exit_points",
            A.astype(np.float32),
            (20, 20, 20),
            point_size=0.12,
            point_shape="circle",
            precision="float32",
        )
        span = float(np.ptp(A[:, :2], axis=0).max()) + 2.0
        self.nodes["frame/ground"] = sc.add_grid("/robot/frame/ground", width=span, height=span, cell_size=1.0)
        # the platform at its live pose, and the payload at its centre of mass when one is carried
        self.platform = sc.add_frame("/robot/platform", show_axes=True, axes_length=0.4, axes_radius=0.015)
        # see-through, so the payload inside (at the COM) shows
        self.body = sc.add_box(
            "/robot/platform/body",
            PLATFORM_RGB,
            tuple(self.platform_size),
            position=tuple(self.platform_centre),
            opacity=0.55,
        )
        self.payload = sc.add_box(
            "/robot/platform/payload", PAYLOAD_RGB, (0.3, 0.3, 0.3), position=tuple(robot.com), visible=False
        )
        # the desired pose as a ghost (wireframe)
        self.ghost = sc.add_frame("/robot/ghost", show_axes=False)
        self.ghost_body = sc.add_box(
            "/robot/ghost/body",
            GHOST_RGB,
            tuple(self.platform_size),
            position=tuple(self.platform_centre),
            wireframe=True,
            opacity=0.6,
        )
        # the cables: one handle, m segments A_i -> B_i(pose), a colour per end point
        self.cables = sc.add_line_segments(
            "/robot/cables",
            np.zeros((self.m, 2, 3), np.float32),
            np.zeros((self.m, 2, 3), np.uint8),
            thickness=4.0,
            thickness_units="screen",
        )
        self.planned = sc.add_line_segments(
            "/robot/path/planned",
            np.zeros((1, 2, 3), np.float32),
            PLANNED_RGB,
            thickness=2.0,
            thickness_units="screen",
            visible=False,
        )
        self.trace = sc.add_line_segments(
            "/robot/path/trace",
            np.zeros((1, 2, 3), np.float32),
            TRACE_RGB,
            thickness=2.0,
            thickness_units="screen",
            visible=False,
        )
        self.labels = [
            sc.add_label(f"/robot/labels/cable_{i + 1}", f"c{i + 1}", visible=False, font_screen_scale=0.8)
            for i in range(self.m)
        ]
        self.offline_label = sc.add_label(
            "/robot/offline", "OFFLINE", position=(0.0, 0.0, float(A[:, 2].max()) + 0.5), visible=False
        )
        self._trace = _Polyline(trace_points)
        self._motion_id: int | None = None
        self.planned_motion_id: int | None = None  # the motion whose planned path is drawn
        self.labels_on = False
        self.last_rgb = np.zeros((self.m, 3), np.uint8)
        self.last_ends = np.zeros((self.m, 3))

    def platform_points_world(self, pose: Sequence[float]) -> np.ndarray:
        """(m, 3) B_i in the base frame at pose [m]."""
        p = np.asarray(pose, dtype=float)
        return p[:3] + self.robot.platform_points @ Robot.rotation(p).T

    def update(self, msg: dict, tension_key: str = "simulated", online: bool = True) -> None:
        """Draw one telemetry message (inside ``server.atomic()`` so pose and cables arrive together)."""
        x = np.asarray(msg["pose"]["actual"], dtype=float)
        x_d = np.asarray(msg["pose"]["desired"], dtype=float)
        tensions = msg["tensions"]
        t = np.asarray(tensions[tension_key], dtype=float)
        rgb = tension_rgb(t, tensions["t_min"], tensions["t_max"]) if online else np.tile(OFFLINE_RGB, (self.m, 1))
        ends = self.platform_points_world(x)
        A = self.robot.frame_points
        self.platform.position = x[:3]
        self.platform.wxyz = _wxyz(x)
        self.ghost.position = x_d[:3]
        self.ghost.wxyz = _wxyz(x_d)
        payload = float(msg.get("payload_kg") or 0.0)
        if payload > 0.0:
            # a cube of the density of water, 0.15 to 0.8 m a side: big enough to see, honest about the mass
            self.payload.dimensions = (float(np.clip((payload / 1000.0) ** (1.0 / 3.0), 0.15, 0.8)),) * 3
        self.payload.visible = payload > 0.0
        self.body.color = PLATFORM_RGB if online else OFFLINE_RGB
        self.cables.points = np.stack([A, ends], axis=1).astype(np.float32)
        self.cables.colors = np.repeat(rgb[:, None, :], 2, axis=1)
        self.last_rgb, self.last_ends = rgb, ends
        self._paths(msg, x, x_d)
        if self.labels_on:
            mid = (A + ends) / 2.0
            for i, label in enumerate(self.labels):
                label.position = mid[i]
                label.text = f"c{i + 1} {t[i]:.0f} N"
        self.offline_label.visible = not online

    def _paths(self, msg: dict, x: np.ndarray, x_d: np.ndarray) -> None:
        motion = int(msg.get("motion_id") or 0)
        if motion != self._motion_id:
            # a new motion: its planned path comes from the state (set_planned); until then none is shown
            self._motion_id = motion
            self.planned_motion_id = None
            self.planned.visible = False
        if self._trace.add(x[:3]):
            self.trace.points = self._trace.segments()
            self.trace.visible = len(self._trace) >= 2

    def set_planned(self, motion_id: int, waypoints: Sequence[Sequence[float]]) -> None:
        """Draw the planned path of a motion: its waypoints [m, rad] (the first the pose it starts from) joined by
        the straight segments the trajectory runs; ignored unless it is the motion being drawn."""
        if motion_id != self._motion_id or len(waypoints) < 2:
            return
        p = np.asarray(waypoints, dtype=np.float32)[:, :3]
        self.planned.points = np.stack([p[:-1], p[1:]], axis=1)
        self.planned.visible = True
        self.planned_motion_id = motion_id

    def set_labels(self, on: bool) -> None:
        self.labels_on = on
        for label in self.labels:
            label.visible = on

    def remove(self) -> None:
        self.server.scene.reset()
