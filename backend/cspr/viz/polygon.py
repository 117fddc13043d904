"""The polygon panel: the feasible polygon of the current tick in the nullspace plane, as the paper's Fig. 1.

The tension distribution writes the tensions as ``t = t_p + N λ`` (t_p = W⁺ f the particular solution, N an
orthonormal basis of null(W), λ in N). Each bound of cable i is a line of the λ plane, ``N_i · λ = t_min,i − t_p,i``
(dashed) and ``N_i · λ = t_max,i − t_p,i`` (solid): 2m lines, 16 for CoGiRo. The feasible polygon is the region
inside all of them; the controller takes its centroid λ_c, and ``td.margin_N`` is the distance of λ_c to the
nearest edge line (drawn as a circle of that radius around the centroid).

The telemetry gives the polygon's vertices, the centroid and the margin of the tick. The lines need t_p and N:
read from the telemetry (``td.tp``, ``td.nullspace``) when the control service sends them, else rebuilt here
(:func:`lines_from_model`): N from the robot model's W at the desired pose (the controller evaluates W at x_d and
the basis comes from the same C factorisation, so it is the controller's basis), and t_p = t_cmd − N λ_c, exact
because the commanded tensions are that tick's t_p + N λ_c.

The panel is an inline SVG (``gui.add_html``, ~0.15 ms per update): no plotting library, nothing shipped to the
browser beyond the markup. Every vertex and the centroid carry their λ values as ``data-l1``/``data-l2``
attributes, so tests read back exactly what the browser was sent.
"""

from __future__ import annotations

import html
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from cspr.robot import Robot
from cspr.tension_distribution import distribute

__all__ = ["CABLE_COLOURS", "PolygonData", "lines_from_model", "polygon_data", "polygon_svg"]

#: One colour per cable (tab10), cycled beyond 10 cables; the cable labels of the scene use the same.
CABLE_COLOURS = (
    "#1f77b4",
    "#ff7f0e",
    "#2ca02c",
    "#d62728",
    "#9467bd",
    "#8c564b",
    "#e377c2",
    "#7f7f7f",
    "#bcbd22",
    "#17becf",
)


@dataclass(frozen=True)
class PolygonData:
    """What the panel draws for one tick (λ-plane quantities in N)."""

    status: str  # the TD status label of the tick ("ok", "infeasible", ...)
    vertices: np.ndarray  # (k, 2) the polygon, counter-clockwise; empty when infeasible or m != 8
    centroid: np.ndarray | None  # (2,) λ_c
    margin: float  # distance of λ_c to the nearest edge line [N]
    tp: np.ndarray | None  # (m,) particular solution [N]; None: no lines drawn
    N: np.ndarray | None  # (m, 2) nullspace basis
    t_min: np.ndarray  # (m,) [N]
    t_max: np.ndarray  # (m,) [N]
    lines_source: str  # "telemetry", "model" (rebuilt by lines_from_model) or "none"


def lines_from_model(robot: Robot, msg: dict) -> tuple[np.ndarray, np.ndarray] | None:
    """t_p and N of the telemetry's tick rebuilt from the robot model (for telemetry without ``td.tp``).

    N comes from W at the desired pose (where the controller evaluates W); t_p = t_cmd − N λ_c needs the tick's
    centroid, so None is returned when the TD of the tick failed (no centroid) or the model does not match.
    """
    centroid = msg["td"].get("centroid")
    t_cmd = np.asarray(msg["tensions"]["commanded"], dtype=float)
    if centroid is None or len(t_cmd) != robot.m:
        return None
    x_d = np.asarray(msg["pose"]["desired"], dtype=float)
    W = robot.wrench_matrix(x_d)
    # N depends on W only (f is any wrench): the same C Householder factorisation as the controller's
    N = distribute(W, robot.static_wrench(x_d), robot.t_min, robot.t_max).N
    tp = t_cmd - N @ np.asarray(centroid, dtype=float)
    return tp, N


def _field(td: dict, name: str, shape: tuple[int, ...]) -> np.ndarray | None:
    value = td.get(name)
    if value is None:
        return None
    arr = np.asarray(value, dtype=float)
    return arr if arr.shape == shape else None


def polygon_data(msg: dict, robot: Robot | None) -> PolygonData:
    """The panel's data from one telemetry message (t_p and N from it, else from the robot model)."""
    td = msg["td"]
    t_min = np.asarray(msg["tensions"]["t_min"], dtype=float)
    t_max = np.asarray(msg["tensions"]["t_max"], dtype=float)
    m = len(t_min)
    verts = np.asarray(td.get("vertices") or [], dtype=float).reshape(-1, 2)
    centroid = None if td.get("centroid") is None else np.asarray(td["centroid"], dtype=float)
    tp = _field(td, "tp", (m,))
    N = _field(td, "nullspace", (m, 2))
    source = "telemetry"
    if tp is None or N is None:
        rebuilt = lines_from_model(robot, msg) if robot is not None else None
        tp, N = rebuilt if rebuilt is not None else (None, None)
        source = "model" if rebuilt is not None else "none"
    return PolygonData(
        status=str(td.get("status", "unknown")),
        vertices=verts,
        centroid=centroid,
        margin=float(td.get("margin_N") or 0.0),
        tp=tp,
        N=N,
        t_min=t_min,
        t_max=t_max,
        lines_source=source,
    )


def _clip_line(n: np.ndarray, rhs: float, box: tuple[float, float, float, float]) -> list[tuple[float, float]]:
    """The segment of the line n · λ = rhs inside box (x0, x1, y0, y1); [] when it misses the box."""
    x0, x1, y0, y1 = box
    pts: list[tuple[float, float]] = []
    if abs(n[1]) > 1e-12:
        for x in (x0, x1):
            y = (rhs - n[0] * x) / n[1]
            if y0 <= y <= y1:
                pts.append((x, y))
    if abs(n[0]) > 1e-12:
        for y in (y0, y1):
            x = (rhs - n[1] * y) / n[0]
            if x0 <= x <= x1:
                pts.append((x, y))
    if len(pts) < 2:
        return []
    # the two crossings farthest apart (a corner crossing appears twice)
    best = max(((a, b) for a in pts for b in pts), key=lambda ab: math.dist(ab[0], ab[1]))
    return list(best)


def _fmt(v: float) -> str:
    return f"{v:.1f}"


def _feet(data: PolygonData, centre: np.ndarray) -> list[np.ndarray]:
    """The point of each bound line nearest to centre (so a view that holds them all shows every line)."""
    feet = []
    if data.tp is None or data.N is None:
        return feet
    for i in range(len(data.tp)):
        n = data.N[i]
        nn = float(n @ n)
        if nn < 1e-18:
            continue
        for bound in (data.t_min[i], data.t_max[i]):
            feet.append(centre + (float(bound - data.tp[i]) - float(n @ centre)) / nn * n)
    return feet


def polygon_svg(data: PolygonData, width: int = 300, height: int = 260, title: str = "", view: str = "lines") -> str:
    """Inline SVG of the λ plane: the 2m bound lines (solid t_max, dashed t_min, one colour per cable), the
    polygon, its vertices, the centroid and the margin circle, with the status and margin as text.

    view: ``"lines"`` frames every bound line and the polygon (as Fig. 1: how far each bound is), ``"polygon"``
    zooms on the polygon (lines that miss the view are not drawn).
    """
    has_poly = len(data.vertices) > 0
    if has_poly:
        centre = data.vertices.mean(axis=0)
        span = max(float(np.ptp(data.vertices, axis=0).max()), 1.0) * 0.8
    else:
        centre = data.centroid if data.centroid is not None else np.zeros(2)
        span = float(np.max(data.t_max - data.t_min)) if len(data.t_max) else 1000.0
    if view == "lines":
        pts = np.array([*_feet(data, centre), *data.vertices]).reshape(-1, 2)
        if len(pts):
            lo, hi = pts.min(axis=0), pts.max(axis=0)
            centre = (lo + hi) / 2.0
            span = max(span, float((hi - lo).max()) / 2.0 * 1.1)
    aspect = width / height
    half_x, half_y = span * max(aspect, 1.0), span * max(1.0 / aspect, 1.0)
    box = (centre[0] - half_x, centre[0] + half_x, centre[1] - half_y, centre[1] + half_y)

    def px(p: Sequence[float]) -> tuple[float, float]:
        # λ1 to the right, λ2 up (SVG's y grows downwards)
        return ((p[0] - box[0]) / (box[1] - box[0]) * width, (box[3] - p[1]) / (box[3] - box[2]) * height)

    out = [
        f'<svg xmlns="http://www.w3.org/2000/svg" class="cspr-polygon" width="100%" viewBox="0 0 {width} {height}" '
        f'style="background:#fff;border:1px solid #ccc" data-status="{html.escape(data.status)}" '
        f'data-lines="{data.lines_source}" data-margin="{data.margin:.6g}">'
    ]
    if data.tp is not None and data.N is not None:
        for i in range(len(data.tp)):
            n = data.N[i]
            if math.hypot(*n) < 1e-9:
                continue  # a zero row: cable i's tension is fixed by W alone, no line in the plane
            colour = CABLE_COLOURS[i % len(CABLE_COLOURS)]
            for bound, dash, which in ((data.t_max[i], "", "max"), (data.t_min[i], ' stroke-dasharray="5,3"', "min")):
                seg = _clip_line(n, float(bound - data.tp[i]), box)
                if seg:
                    (ax, ay), (bx, by) = px(seg[0]), px(seg[1])
                    out.append(
                        f'<line class="bound" data-cable="{i + 1}" data-bound="{which}" x1="{_fmt(ax)}" '
                        f'y1="{_fmt(ay)}" x2="{_fmt(bx)}" y2="{_fmt(by)}" stroke="{colour}" stroke-width="1"{dash}/>'
                    )
    if has_poly:
        pts = " ".join(f"{_fmt(x)},{_fmt(y)}" for x, y in (px(v) for v in data.vertices))
        out.append(f'<polygon points="{pts}" fill="#4c9be8" fill-opacity="0.25" stroke="#1b4f8a" stroke-width="1.5"/>')
        for v in data.vertices:
            x, y = px(v)
            out.append(
                f'<circle class="vertex" data-l1="{v[0]:.6g}" data-l2="{v[1]:.6g}" cx="{_fmt(x)}" cy="{_fmt(y)}" '
                'r="3" fill="#1b4f8a"/>'
            )
    if data.centroid is not None:
        x, y = px(data.centroid)
        r = data.margin / (box[1] - box[0]) * width
        cross = 'stroke="#c00" stroke-width="2"'
        out.append(
            f'<circle class="margin" cx="{_fmt(x)}" cy="{_fmt(y)}" r="{_fmt(r)}" fill="none" stroke="#2a9d3a" '
            'stroke-dasharray="2,2"/>'
        )
        out.append(
            f'<g class="centroid" data-l1="{data.centroid[0]:.6g}" data-l2="{data.centroid[1]:.6g}">'
            f'<line x1="{_fmt(x - 6)}" y1="{_fmt(y)}" x2="{_fmt(x + 6)}" y2="{_fmt(y)}" {cross}/>'
            f'<line x1="{_fmt(x)}" y1="{_fmt(y - 6)}" x2="{_fmt(x)}" y2="{_fmt(y + 6)}" {cross}/>'
            "</g>"
        )
    label = f"{title + ' · ' if title else ''}TD {data.status}"
    label += f", margin {data.margin:.0f} N" if data.centroid is not None else ", no feasible polygon"
    out.append(f'<text x="4" y="14" font-size="11" font-family="sans-serif">{html.escape(label)}</text>')
    out.append(
        f'<text x="4" y="{height - 5}" font-size="10" font-family="sans-serif" fill="#555">λ1 → , λ2 ↑ [N]; solid '
        "t_max, dashed t_min</text>"
    )
    out.append("</svg>")
    return "".join(out)
