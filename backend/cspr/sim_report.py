"""Files a simulation run leaves behind: summary.json, log.csv and three figures (tensions along the trajectory as
the reference paper's Fig. 5, tracking error, TD margins). Uses matplotlib's Agg backend (no display needed).

Units: the log's poses are in m and rad, tensions and wrench forces in N, moments and torques in N m; every CSV
header carries its unit in brackets (``t[s]``, ``x_d_rx[rad]``, ``t_cmd_1[N]``). The position and orientation
errors are in mm and degrees (``err_pos[mm]``, ``err_ori[deg]``), as in the summary.
"""

from __future__ import annotations

import json
import logging
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from cspr.simulation import SimulationResult

log = logging.getLogger(__name__)

POSE_AXES = ("x", "y", "z", "rx", "ry", "rz")
POSE_UNITS = ("m", "m", "m", "rad", "rad", "rad")
WRENCH_AXES = ("fx", "fy", "fz", "mx", "my", "mz")
WRENCH_UNITS = ("N", "N", "N", "Nm", "Nm", "Nm")
PHASES = {0: "hold", 1: "run", 2: "ramp down", 3: "ramp up"}
SUMMARY_FILE = "summary.json"
CSV_FILE = "log.csv"
TENSIONS_FILE = "tensions.png"
TRACKING_FILE = "tracking_error.png"
MARGIN_FILE = "td_margin.png"


# --- JSON --------------------------------------------------------------------------------------------------------
def jsonable(value: Any) -> Any:
    """A JSON-serialisable copy: numpy scalars and arrays to Python numbers and lists, paths to strings, non-finite
    floats to None (strict JSON has no NaN or Infinity)."""
    if isinstance(value, Mapping):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist())
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        v = float(value)
        return v if math.isfinite(v) else None
    if isinstance(value, Path):
        return str(value)
    if value is None or isinstance(value, str):
        return value
    if hasattr(value, "model_dump"):  # pydantic models (gains, limits, mismatch)
        return jsonable(value.model_dump())
    return str(value)


def write_summary(
    result: SimulationResult,
    path: Path | str,
    inputs: Mapping[str, Any] | None = None,
    files: Sequence[Path | str] | None = None,
) -> Path:
    """Write result.summary as JSON, plus ``inputs`` (key "inputs") and the names of the run's files (key
    "files") when given."""
    path = Path(path)
    doc = dict(result.summary)
    if inputs is not None:
        doc["inputs"] = dict(inputs)
    if files is not None:
        doc["files"] = [Path(f).name for f in files]
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(jsonable(doc), indent=2, allow_nan=False) + "\n")
    log.info("summary written to %s", path)
    return path


# --- CSV ---------------------------------------------------------------------------------------------------------
RATE_UNITS = ("m/s", "m/s", "m/s", "rad/s", "rad/s", "rad/s")
ACC_UNITS = ("m/s^2", "m/s^2", "m/s^2", "rad/s^2", "rad/s^2", "rad/s^2")


def csv_columns(robot_m: int) -> list[str]:
    """The header of log.csv for m cables (each name with its unit in brackets, unitless ones without).

    One row is one control tick k: the measurement of time t_k (``x``, ``q_meas``, ``t_sim``), the desired state of
    the same tick (``x_d`` and its Euler-rate velocity ``xd_d`` and acceleration ``xdd_d``, ``q_d`` with the wound-in
    stretch) and the command computed from them (``t_cmd``, ``torque``, applied over [t_k, t_k + dt])."""
    cols = ["t[s]", "sigma[s]", "phase"]
    cols += [f"x_d_{a}[{u}]" for a, u in zip(POSE_AXES, POSE_UNITS, strict=True)]
    cols += [f"xd_d_{a}[{u}]" for a, u in zip(POSE_AXES, RATE_UNITS, strict=True)]
    cols += [f"xdd_d_{a}[{u}]" for a, u in zip(POSE_AXES, ACC_UNITS, strict=True)]
    for prefix in ("x", "x_eval"):
        cols += [f"{prefix}_{a}[{u}]" for a, u in zip(POSE_AXES, POSE_UNITS, strict=True)]
    for prefix in ("f", "f_ff"):
        cols += [f"{prefix}_{a}[{u}]" for a, u in zip(WRENCH_AXES, WRENCH_UNITS, strict=True)]
    for prefix, unit in (("t_cmd", "N"), ("t_sim", "N"), ("torque", "Nm"), ("q_d", "rad"), ("q_meas", "rad")):
        cols += [f"{prefix}_{i + 1}[{unit}]" for i in range(robot_m)]
    cols += ["td_status", "faults", "margin_lambda[N]", "margin_tension[N]", "err_pos[mm]", "err_ori[deg]", "ctrl[us]"]
    return cols


def csv_table(result: SimulationResult, robot_m: int) -> tuple[np.ndarray, list[bool]]:
    """The log as an (n, k) array in csv_columns' order, and which columns hold integers."""
    c = result.columns
    n = len(c["t"])

    def block(name: str, k: int) -> np.ndarray:
        a = np.asarray(c[name], dtype=float).reshape(n, -1)
        if a.shape[1] < k:
            raise ValueError(f"log column {name!r} has {a.shape[1]} values per row, expected {k}")
        return a[:, :k]

    parts = [block("t", 1), block("sigma", 1), block("phase", 1)]
    parts += [block(name, 6) for name in ("x_d", "xd_d", "xdd_d", "x", "x_eval", "f", "f_ff")]
    parts += [block(name, robot_m) for name in ("t_cmd", "t_sim", "torque", "q_d", "q_meas")]
    parts += [block("td_status", 1), block("faults", 1), block("margin_lambda", 1), block("margin_tension", 1)]
    parts += [block("err_pos", 1) * 1e3, np.degrees(block("err_ori", 1)), block("ctrl_ns", 1) / 1e3]
    table = np.hstack(parts)
    integer = [False] * table.shape[1]
    integer[2] = True  # phase
    integer[-7] = integer[-6] = True  # td_status, faults
    return table, integer


def _per_cable(value: Sequence[float] | np.ndarray | float | None, m: int) -> list[float] | None:
    if value is None:
        return None
    a = np.broadcast_to(np.asarray(value, dtype=float), (m,))
    return [float(v) for v in a]


def write_csv(
    result: SimulationResult,
    path: Path | str,
    robot_m: int,
    *,
    t_min: Sequence[float] | np.ndarray | float | None = None,
    t_max: Sequence[float] | np.ndarray | float | None = None,
    dt_s: float | None = None,
) -> Path:
    """Write one row per logged tick (see csv_columns for the header) and its sidecar ``log.csv.json``: the column
    names and units, the tension bounds t_min / t_max per cable [N], the control period and the logging interval,
    so that the log can be checked without the robot's config."""
    path = Path(path)
    table, integer = csv_table(result, robot_m)
    fmt = ["%d" if i else "%.10g" for i in integer]
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savetxt(path, table, fmt=fmt, delimiter=",", header=",".join(csv_columns(robot_m)), comments="")
    side = {
        "columns": csv_columns(robot_m),
        "m": robot_m,
        "t_min_N": _per_cable(t_min, robot_m),
        "t_max_N": _per_cable(t_max, robot_m),
        "dt_s": dt_s,
        "log_every_ticks": result.summary.get("log_every_ticks"),
        "row": "tick k: measurement of t_k, desired state of the same tick, command applied over [t_k, t_k + dt]",
        "error": "err_pos = |p_d(t_k) - p(t_k)| [mm], err_ori = rotation angle between R_d and R [deg]",
    }
    sidecar_path(path).write_text(json.dumps(jsonable(side), indent=2, allow_nan=False) + "\n")
    log.info("log written to %s (%d rows)", path, len(table))
    return path


def sidecar_path(csv_path: Path | str) -> Path:
    """The JSON sidecar of a log.csv (``log.csv.json``)."""
    p = Path(csv_path)
    return p.with_name(p.name + ".json")


# --- figures -----------------------------------------------------------------------------------------------------
def _save(fig: plt.Figure, path: Path) -> Path:
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    log.info("figure written to %s", path)
    return path


def _bound(values: Sequence[float] | np.ndarray | float | None) -> tuple[float, float] | None:
    if values is None:
        return None
    a = np.atleast_1d(np.asarray(values, dtype=float))
    return float(a.min()), float(a.max())


def plot_tensions(
    result: SimulationResult,
    path: Path | str,
    *,
    t_min: Sequence[float] | np.ndarray | float | None = None,
    t_max: Sequence[float] | np.ndarray | float | None = None,
    title: str = "",
    simulated: bool = True,
) -> Path:
    """Commanded tension of every cable vs time (thick), the simulated (plant) tensions (thin, same colour) and
    t_min / t_max (dashed). A bound far outside the tensions' range is named in the legend instead of squashing
    the curves (e.g. CoGiRo's t_max = 5000 N against tensions of a few hundred N)."""
    path = Path(path)
    c = result.columns
    t = c["t"]
    t_cmd = np.asarray(c["t_cmd"], dtype=float).reshape(len(t), -1)
    m = t_cmd.shape[1]
    t_sim = np.asarray(c["t_sim"], dtype=float).reshape(len(t), -1)[:, :m]
    fig, ax = plt.subplots(figsize=(11.0, 6.0), dpi=120)
    colours = plt.cm.tab10(np.arange(m) % 10)
    for k in range(m):
        ax.plot(t, t_cmd[:, k], color=colours[k], lw=1.4, label=f"cable {k + 1}")
        if simulated:
            ax.plot(t, t_sim[:, k], color=colours[k], lw=0.5, alpha=0.7)
    lo_data = float(min(t_cmd.min(), t_sim.min() if simulated else t_cmd.min()))
    hi_data = float(max(t_cmd.max(), t_sim.max() if simulated else t_cmd.max()))
    span = max(hi_data - lo_data, 1.0)
    y_lo, y_hi = lo_data - 0.08 * span, hi_data + 0.08 * span
    for bounds, name in ((_bound(t_min), "t_min"), (_bound(t_max), "t_max")):
        if bounds is None:
            continue
        value = bounds[0] if name == "t_min" else bounds[1]
        off_scale = abs(value - (lo_data if name == "t_min" else hi_data)) > 2.0 * span
        if off_scale:
            ax.plot([], [], "k--", lw=1.0, label=f"{name} = {value:g} N (off scale)")
        else:
            ax.axhline(value, color="k", ls="--", lw=1.0, label=f"{name} = {value:g} N")
            y_lo, y_hi = min(y_lo, value - 0.05 * span), max(y_hi, value + 0.05 * span)
    if simulated:
        ax.plot([], [], color="0.4", lw=0.5, label="thin: simulated")
    ax.set_ylim(y_lo, y_hi)
    ax.set_xlim(float(t[0]), float(t[-1]))
    ax.set_xlabel("time [s]")
    ax.set_ylabel("cable tension [N]")
    ax.set_title(title or "Commanded cable tensions along the trajectory")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    return _save(fig, path)


def plot_tracking(result: SimulationResult, path: Path | str, *, title: str = "") -> Path:
    """Position error [mm] and orientation error [deg] vs time (two subplots)."""
    path = Path(path)
    c = result.columns
    t = c["t"]
    err_mm = np.asarray(c["err_pos"], dtype=float) * 1e3
    err_deg = np.degrees(np.asarray(c["err_ori"], dtype=float))
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(11.0, 6.5), dpi=120, sharex=True)
    a1.plot(t, err_mm, color="tab:blue", lw=1.0)
    a1.set_ylabel("position error [mm]")
    a1.set_title(title or "Tracking error")
    rms = float(np.sqrt(np.mean(err_mm**2)))
    a1.text(0.01, 0.93, f"max {err_mm.max():.3f} mm, rms {rms:.3f} mm", transform=a1.transAxes, va="top", fontsize=8)
    a2.plot(t, err_deg, color="tab:orange", lw=1.0)
    a2.set_ylabel("orientation error [deg]")
    a2.set_xlabel("time [s]")
    a2.text(0.01, 0.93, f"max {err_deg.max():.4f} deg", transform=a2.transAxes, va="top", fontsize=8)
    for ax in (a1, a2):
        ax.grid(alpha=0.3)
        ax.set_ylim(bottom=0.0)
        ax.set_xlim(float(t[0]), float(t[-1]))
    return _save(fig, path)


def plot_margin(result: SimulationResult, path: Path | str, *, title: str = "") -> Path:
    """Distance of the TD solution to the polygon boundary (margin_lambda [N]) and the smallest distance of the
    tensions to their bounds (margin_tension [N]) vs time; ticks with a failed TD are marked in red."""
    path = Path(path)
    c = result.columns
    t = c["t"]
    ml = np.asarray(c["margin_lambda"], dtype=float)
    mt = np.asarray(c["margin_tension"], dtype=float)
    failed = (np.asarray(c["faults"]).astype(int) & 1) != 0
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(11.0, 6.5), dpi=120, sharex=True)
    a1.plot(t, ml, color="tab:green", lw=1.0)
    a1.set_ylabel("polygon margin λ [N]")
    a1.set_title(title or "Tension distribution margins")
    a2.plot(t, mt, color="tab:purple", lw=1.0)
    a2.set_ylabel("tension margin [N]")
    a2.set_xlabel("time [s]")
    for ax, y, name in ((a1, ml, "min"), (a2, mt, "min")):
        ax.grid(alpha=0.3)
        ax.axhline(0.0, color="k", lw=0.8)
        ax.set_xlim(float(t[0]), float(t[-1]))
        ax.text(0.01, 0.93, f"{name} {np.nanmin(y):.2f} N", transform=ax.transAxes, va="top", fontsize=8)
        if failed.any():
            ax.plot(t[failed], y[failed], "r.", ms=3, label="TD failed")
            ax.legend(fontsize=8, loc="upper right")
    return _save(fig, path)


# --- everything --------------------------------------------------------------------------------------------------
def write_all(
    result: SimulationResult,
    out_dir: Path | str,
    *,
    robot_m: int,
    t_min: Sequence[float] | np.ndarray | float | None = None,
    t_max: Sequence[float] | np.ndarray | float | None = None,
    inputs: Mapping[str, Any] | None = None,
    title: str = "",
    plots: bool = True,
) -> list[Path]:
    """Write log.csv, the three figures (unless plots=False) and summary.json (last, listing the files) into
    out_dir (created). Returns the paths written."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files = [write_csv(result, out / CSV_FILE, robot_m, t_min=t_min, t_max=t_max, dt_s=result.summary.get("dt_s"))]
    files.append(sidecar_path(files[0]))
    if plots:
        files.append(plot_tensions(result, out / TENSIONS_FILE, t_min=t_min, t_max=t_max, title=title))
        files.append(plot_tracking(result, out / TRACKING_FILE, title=title and f"Tracking error — {title}"))
        files.append(plot_margin(result, out / MARGIN_FILE, title=title and f"TD margins — {title}"))
    summary_path = out / SUMMARY_FILE
    files.append(write_summary(result, summary_path, inputs, files=[*files, summary_path]))
    return files
