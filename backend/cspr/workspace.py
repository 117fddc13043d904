"""The static wrench-feasible workspace of a robot on a horizontal grid (the C core's ``cspr_workspace_grid``).

At each grid point (x, y), with the platform at height z and orientation rpy, the point is feasible when the
centroid tension distribution of the static wrench (platform plus payload, the payload at the platform's centre
of mass) finds tensions in ``[robot.t_min, robot.t_max]`` (status ok or degenerate). The colour of a feasible point
is its tension margin ``min_k min(t_k - t_min_k, t_max_k - t_k)`` [N] at the centroid tensions. Cable length limits
are not part of the test (wrench feasibility only); :func:`cspr.feasibility.check_pose` adds them.

Units: m and RADIANS here (the robot model's convention); the CLI (``cspr workspace``) and the job service
(``GET /api/v1/robots/{robot_id}/workspace``) take the orientation in degrees.

Grid layout: ``xs = numpy.linspace(x_min, x_max, nx)``, ``ys = numpy.linspace(y_min, y_max, ny)`` (the C core
samples the same values, bit for bit); ``feasible[j, i]`` and ``margin_N[j, i]`` are the point ``(xs[i], ys[j])``:
rows are y, columns x. Each row is computed as a continuous path, warm-started from point to point.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cspr import _core
from cspr.robot import Robot
from cspr.tension_distribution import CoreError, TDStatus

__all__ = ["GRAVITY", "MAX_GRID_SIDE", "WorkspaceGrid", "plot_workspace", "static_workspace"]

log = logging.getLogger(__name__)

#: Gravity in the base frame [m/s^2] (z up), as :meth:`cspr.robot.Robot.static_wrench`.
GRAVITY: tuple[float, float, float] = (0.0, 0.0, -9.81)
#: Largest number of samples along x or y (the C core's CSPR_WORKSPACE_MAX_N).
MAX_GRID_SIDE: int = 1024
#: Cables the centroid tension distribution needs (degree of redundancy 2).
_CABLES = 8


@dataclass(frozen=True)
class WorkspaceGrid:
    """The wrench-feasible workspace on a grid; ``feasible[j, i]`` and ``margin_N[j, i]`` are ``(xs[i], ys[j])``."""

    xs: np.ndarray  # (nx,) grid x [m]
    ys: np.ndarray  # (ny,) grid y [m]
    feasible: np.ndarray  # (ny, nx) bool: admissible static tensions exist
    margin_N: np.ndarray  # noqa: N815 (ny, nx) tension margin of the centroid tensions [N], 0 where infeasible
    z: float  # platform height [m]
    rpy: tuple[float, float, float]  # orientation (phi, theta, psi), XYZ Euler angles [rad]
    payload_kg: float  # payload at the platform's centre of mass [kg]
    compute_ns: int  # wall time of the C grid computation [ns]
    feasible_fraction: float  # share of the grid points that are feasible [-]

    @property
    def rpy_deg(self) -> tuple[float, float, float]:
        """The orientation in degrees."""
        return (math.degrees(self.rpy[0]), math.degrees(self.rpy[1]), math.degrees(self.rpy[2]))

    def feasible_extent(self) -> tuple[float, float, float, float] | None:
        """(x_min, x_max, y_min, y_max) [m] of the feasible grid points, None if there is none."""
        cols = np.flatnonzero(self.feasible.any(axis=0))
        rows = np.flatnonzero(self.feasible.any(axis=1))
        if cols.size == 0:
            return None
        return (float(self.xs[cols[0]]), float(self.xs[cols[-1]]), float(self.ys[rows[0]]), float(self.ys[rows[-1]]))

    def feasible_rows(self) -> list[str]:
        """The feasible mask as one string per row (y), one character per column (x): '1' feasible, '0' not."""
        lut = np.array([ord("0"), ord("1")], dtype=np.uint8)
        return [bytes(lut[row]).decode("ascii") for row in self.feasible.view(np.uint8)]


def _finite(value: object, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name}: expected a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"{name}: {v!r} is not finite")
    return v


def _side(value: object, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"{name}: expected an integer, got {value!r}")
    n = int(value)
    if not 1 <= n <= MAX_GRID_SIDE:
        raise ValueError(f"{name} = {n}: must be in [1, {MAX_GRID_SIDE}]")
    return n


def _axis(value: Sequence[float] | None, default: tuple[float, float], n: int, name: str) -> tuple[float, float]:
    if value is None:
        lo, hi = default
    else:
        if len(value) != 2:
            raise ValueError(f"{name}: expected (min, max) [m], got {value!r}")
        lo, hi = _finite(value[0], f"{name}[0]"), _finite(value[1], f"{name}[1]")
    if not (lo < hi or (n == 1 and lo <= hi)) or not math.isfinite(hi - lo):
        raise ValueError(f"{name} = ({lo!r}, {hi!r}): needs min < max (min <= max with a single sample)")
    return lo, hi


def static_workspace(
    robot: Robot,
    z: float,
    rpy: Sequence[float] = (0.0, 0.0, 0.0),
    payload_kg: float = 0.0,
    x_range: Sequence[float] | None = None,
    y_range: Sequence[float] | None = None,
    nx: int = 61,
    ny: int = 45,
) -> WorkspaceGrid:
    """The static wrench-feasible workspace of ``robot`` on an nx x ny grid at height ``z``.

    Args:
        robot: the robot model (its t_min, t_max, platform mass and centre of mass are used).
        z: platform height [m].
        rpy: orientation (phi, theta, psi) [rad], XYZ Euler angles, R = Rx(phi) Ry(theta) Rz(psi).
        payload_kg: payload at the platform's centre of mass [kg], >= 0.
        x_range, y_range: (min, max) [m]; default the robot's pose limits (``robot.pose_min``/``pose_max``).
        nx, ny: samples along x and y, each in [1, 1024] (a single sample is the range's min).

    Raises:
        ValueError: a robot without 8 cables, or a non-finite, negative or out-of-range argument.
    """
    if robot.m != _CABLES:
        raise ValueError(f"robot {robot.name!r} has {robot.m} cables; the centroid tension distribution needs 8")
    zf = _finite(z, "z")
    if len(rpy) != 3:
        raise ValueError(f"rpy: expected 3 angles (phi, theta, psi) [rad], got {rpy!r}")
    angles = (_finite(rpy[0], "rpy[0]"), _finite(rpy[1], "rpy[1]"), _finite(rpy[2], "rpy[2]"))
    payload = _finite(payload_kg, "payload_kg")
    if payload < 0.0:
        raise ValueError(f"payload_kg = {payload!r}: must be >= 0 kg")
    nx, ny = _side(nx, "nx"), _side(ny, "ny")
    x0, x1 = _axis(x_range, (float(robot.pose_min[0]), float(robot.pose_max[0])), nx, "x_range")
    y0, y1 = _axis(y_range, (float(robot.pose_min[1]), float(robot.pose_max[1])), ny, "y_range")

    feasible = np.zeros((ny, nx), dtype=np.bool_)
    margin = np.zeros((ny, nx), dtype=np.float64)
    status, ns = _core.workspace_grid(
        np.ascontiguousarray(robot.frame_points),
        np.ascontiguousarray(robot.platform_points),
        robot.m,
        robot.mass + payload,
        np.ascontiguousarray(robot.com),
        np.array(GRAVITY),
        np.ascontiguousarray(robot.t_min),
        np.ascontiguousarray(robot.t_max),
        zf,
        np.array(angles),
        x0,
        x1,
        nx,
        y0,
        y1,
        ny,
        feasible,
        margin,
    )
    if status == TDStatus.INVALID_INPUT:
        raise ValueError(f"workspace of {robot.name!r}: {_core.status_message(status)} (payload {payload:g} kg)")
    if status != TDStatus.OK:
        raise CoreError(status, "workspace grid")
    grid = WorkspaceGrid(
        xs=np.linspace(x0, x1, nx),
        ys=np.linspace(y0, y1, ny),
        feasible=feasible,
        margin_N=margin,
        z=zf,
        rpy=angles,
        payload_kg=payload,
        compute_ns=int(ns),
        feasible_fraction=float(feasible.mean()),
    )
    log.debug(
        "workspace of %s at z=%g m: %dx%d, %.1f %% feasible, %.2f ms",
        robot.name,
        zf,
        nx,
        ny,
        100 * grid.feasible_fraction,
        ns * 1e-6,
    )
    return grid


def plot_workspace(grid: WorkspaceGrid, path: Path | str, robot: Robot) -> Path:
    """PNG of the workspace seen from above: feasible grid cells coloured by their tension margin [N], infeasible
    ones grey, the grid's extent dashed and the frame exit points A_i projected onto the plane; axes in m.

    Uses matplotlib's object API with the Agg canvas (no pyplot, no display, no global backend change).
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.patches import Patch, Rectangle

    path = Path(path)
    fig = Figure(figsize=(9.0, 6.8), dpi=120)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    ax.set_facecolor("0.88")
    xs, ys = grid.xs, grid.ys
    shown = np.ma.masked_where(~grid.feasible, grid.margin_N)
    vmax = float(grid.margin_N.max()) if grid.feasible.any() else 1.0
    mesh = ax.pcolormesh(xs, ys, shown, shading="nearest", cmap="viridis", vmin=0.0, vmax=max(vmax, 1e-9))
    fig.colorbar(mesh, ax=ax, shrink=0.85, label="tension margin [N] of the centroid tensions")
    dx = (xs[-1] - xs[0]) / max(len(xs) - 1, 1)
    dy = (ys[-1] - ys[0]) / max(len(ys) - 1, 1)
    ax.add_patch(
        Rectangle(
            (xs[0] - dx / 2, ys[0] - dy / 2),
            xs[-1] - xs[0] + dx,
            ys[-1] - ys[0] + dy,
            fill=False,
            ls="--",
            lw=0.8,
            ec="0.3",
        )
    )
    a = robot.frame_points
    ax.plot(a[:, 0], a[:, 1], "^", color="tab:red", ms=7, label="frame exit points A_i (projected)")
    for i, (x, y) in enumerate(a[:, :2]):
        # exit points come in close pairs (A1 A2, A3 A4, ...): each label goes away from its partner
        away = a[i, :2] - a[min(i ^ 1, len(a) - 1), :2]
        u = away / n if (n := float(np.hypot(*away))) > 1e-9 else np.array([0.7, 0.7])
        ax.annotate(
            f"A{i + 1}",
            (x, y),
            textcoords="offset points",
            xytext=(11 * u[0], 11 * u[1]),
            ha="center",
            va="center",
            fontsize=7,
            color="tab:red",
        )
    handles, _ = ax.get_legend_handles_labels()
    handles += [
        Patch(facecolor="0.88", edgecolor="0.5", label="infeasible"),
        Patch(fill=False, ls="--", ec="0.3", label="grid extent"),
    ]
    ax.legend(handles=handles, fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.1), ncol=3, frameon=False)
    ax.set_xlim(min(xs[0] - dx, a[:, 0].min()) - 0.5, max(xs[-1] + dx, a[:, 0].max()) + 0.5)
    ax.set_ylim(min(ys[0] - dy, a[:, 1].min()) - 0.5, max(ys[-1] + dy, a[:, 1].max()) + 0.5)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    rx, ry, rz = grid.rpy_deg
    ax.set_title(
        f"{robot.name}: static wrench-feasible workspace at z = {grid.z:g} m\n"
        f"orientation (rx, ry, rz) = ({rx:g}°, {ry:g}°, {rz:g}°), payload {grid.payload_kg:g} kg "
        f"(total {robot.mass + grid.payload_kg:g} kg)\n"
        f"t in [{robot.t_min.min():g}, {robot.t_max.max():g}] N; {100 * grid.feasible_fraction:.1f} % of "
        f"{len(xs)} x {len(ys)} grid points feasible",
        fontsize=9,
    )
    ax.grid(alpha=0.25)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    log.info("workspace plot written to %s", path)
    return path
