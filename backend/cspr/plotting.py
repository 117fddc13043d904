"""Plots people would rather look at than numbers: the feasible polygon of the tension distribution (the
reference paper's Fig. 1). Uses matplotlib's Agg backend (no display needed)."""

from __future__ import annotations

import logging
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from cspr.tension_distribution import TDResult

log = logging.getLogger(__name__)


def _line_crossings(N: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """All pairwise crossings of the lines N[i] . λ = rhs[i] (parallel pairs skipped)."""
    pts = []
    for i in range(len(rhs)):
        for j in range(i + 1, len(rhs)):
            M = np.array([N[i], N[j]])
            if abs(np.linalg.det(M)) > 1e-12:
                pts.append(np.linalg.solve(M, [rhs[i], rhs[j]]))
    return np.array(pts)


def plot_polygon(result: TDResult, t_min: np.ndarray, t_max: np.ndarray, path: Path | str, title: str = "") -> Path:
    """Draw the 2m lines of (4) in the λ plane, the feasible polygon, its vertices and its centroid.

    Solid lines are t_i = t_max, dashed lines t_i = t_min (one colour per cable), as in Fig. 1 of the paper.
    """
    path = Path(path)
    m = len(result.t_p)
    N, tp = result.N, result.t_p
    lo = np.broadcast_to(np.asarray(t_min, float), (m,))
    hi = np.broadcast_to(np.asarray(t_max, float), (m,))
    fig, ax = plt.subplots(figsize=(9.0, 6.5), dpi=120)
    if len(result.vertices):
        centre = result.vertices.mean(axis=0)
        span = max(float(np.ptp(result.vertices, axis=0).max()), 1.0) * 1.6
    else:
        centre = np.zeros(2)
        span = float(np.max(hi - lo))
    x = np.linspace(centre[0] - span, centre[0] + span, 2)
    colours = plt.cm.tab10(np.arange(m) % 10)
    rhs_all, rows_all = [], []
    for k in range(m):
        n = N[k]
        if np.hypot(*n) < 1e-9:
            continue
        for bound, style in ((hi[k], "-"), (lo[k], "--")):
            rhs = bound - tp[k]
            rows_all.append(n)
            rhs_all.append(rhs)
            if abs(n[1]) > abs(n[0]):
                ax.plot(
                    x,
                    (rhs - n[0] * x) / n[1],
                    style,
                    color=colours[k],
                    lw=1.0,
                    label=f"t{k + 1}" if style == "-" else None,
                )
            else:
                y = np.linspace(centre[1] - span, centre[1] + span, 2)
                ax.plot(
                    (rhs - n[1] * y) / n[0],
                    y,
                    style,
                    color=colours[k],
                    lw=1.0,
                    label=f"t{k + 1}" if style == "-" else None,
                )
    if rows_all:
        crossings = _line_crossings(np.array(rows_all), np.array(rhs_all))
        if len(crossings):
            ax.plot(crossings[:, 0], crossings[:, 1], "x", color="0.6", ms=4, label="line crossings")
    if len(result.vertices) >= 3:
        ax.fill(
            result.vertices[:, 0],
            result.vertices[:, 1],
            color="tab:green",
            alpha=0.25,
            label="feasible polygon",
        )
    if len(result.vertices):
        ax.plot(
            result.vertices[:, 0],
            result.vertices[:, 1],
            "o",
            color="tab:green",
            ms=6,
            mfc="white",
            label=f"vertices ({len(result.vertices)})",
        )
    if result.centroid is not None:
        ax.plot(*result.centroid, "o", color="red", ms=8, label="centroid λ_c")
    ax.set_xlim(centre[0] - span, centre[0] + span)
    ax.set_ylim(centre[1] - span, centre[1] + span)
    ax.set_aspect("equal")
    ax.set_xlabel("λ1 [N]")
    ax.set_ylabel("λ2 [N]")
    ax.set_title(title or f"Feasible polygon in the nullspace plane — {result.status}")
    ax.grid(alpha=0.3)
    ax.legend(
        fontsize=7,
        loc="upper left",
        bbox_to_anchor=(1.02, 1.0),
        title="solid: t_max\ndashed: t_min",
        title_fontsize=7,
    )
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    log.info("polygon plot written to %s", path)
    return path
