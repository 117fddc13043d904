"""Stability margins of the default Cartesian PID across the workspace (docs/control.md, "Stability margins").

At each pose of a grid (x, y in -2.5..2.5 m, z 1..3 m, tilts up to 10 deg), the closed loop linearised about static
equilibrium, all six axes coupled (42 states):

- motor side (what the encoders measure): the winches' inertia and viscous friction seen in Cartesian space,
  J_m = W diag(I_m / r^2) W^T, B_m = W diag(F_v / r^2) W^T;
- the platform (mass and inertia) hung on the cables' axial stiffness K = W diag(EA / l) W^T and the plant's
  cable damping (zeta = 0.05), K and the damping coupling the axes;
- the command (tensions -> motor torques) acts on the motor side; the PID sees the motor side's position through
  J+ (non-collocated), with its 60 Hz derivative low-pass and one control period (0.5 ms) of delay (first-order
  Pade);
- optionally the dry-friction term's slope inside its linear band at rest (F_s lambda / eps per motor).

It prints whether every closed loop is stable, the least damping ratio of its poles, the gain margin per axis (that
axis' three gains scaled until a pole crosses into the right half plane) and for all axes together, the delay
margin (extra delay until instability), and writes a figure. Coulomb friction and the TD's bounds are not linear and
are left out.

Usage: python bench/control_margins.py [--out docs/img/control_margins.png] [--json out/control_margins.json]
"""

from __future__ import annotations

import argparse
import itertools
import json
import logging
import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from cspr.robot import Robot
from cspr.simulation import ControllerGains, SimConfig, model_dict

log = logging.getLogger("control_margins")
AXES = ("x", "y", "z", "rx", "ry", "rz")
ZETA = 0.05  # the plant's cable damping ratio (plant.c)


def axis_matrices(robot: Robot, pose: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Cartesian stiffness K, motor inertia J_m and viscous friction B_m (6 x 6) at pose, and the platform's mass
    matrix (6 x 6, about the reference point, inertia rotated to the base frame)."""
    W, lengths = robot.wrench_and_lengths(pose)
    md = model_dict(robot)
    r = np.asarray(md["r"], dtype=float)
    K = W @ np.diag(md["cable_EA"] / lengths) @ W.T
    Jm = W @ np.diag(np.asarray(md["motor_inertia"], dtype=float) / r**2) @ W.T
    Bm = W @ np.diag(np.asarray(md["viscous"], dtype=float) / r**2) @ W.T
    Mp = np.zeros((6, 6))
    Mp[:3, :3] = robot.mass * np.eye(3)
    Mp[3:, 3:] = np.asarray(robot.inertia, dtype=float).reshape(3, 3)
    return K, Jm, Bm, Mp


def closed_loop_matrix(
    K: np.ndarray,
    Cc: np.ndarray,
    Jm: np.ndarray,
    Bm: np.ndarray,
    Mp: np.ndarray,
    gains: ControllerGains,
    scale: np.ndarray,
    delay: float,
    Kf: np.ndarray | None = None,
) -> np.ndarray:
    """The 6-DOF closed loop (42 states, axes coupled through K, Cc, J_m, B_m), linearised about static equilibrium:
    motor side x1, v1; platform x2, v2; PID integral z and derivative-filter state y per axis; the delay of each
    command as a first-order Pade, state w. scale multiplies each axis' three gains (1: the defaults)."""
    n = 6
    kp, ki, kd = (np.asarray(v, dtype=float) * scale for v in (gains.kp, gains.ki, gains.kd))
    wf = 2 * math.pi * gains.derivative_cutoff_hz
    Z, Id = np.zeros((n, n)), np.eye(n)
    # u_pid = Gx x1 + Gz z + Gy y  (e = -x1, the motor side's error)
    Gx, Gz, Gy = np.diag(-kp - kd * wf), np.diag(ki), np.diag(-kd * wf)
    if Kf is not None:
        Gx = Gx - Kf  # the dry-friction term's slope inside its linear band, on the motor side's error
    Jinv, Minv = np.linalg.inv(Jm), np.linalg.inv(Mp)
    # u = -u_pid + 2 w;  w' = (2 / T)(u_pid - w)
    ux, uz, uy, uw = -Gx, -Gz, -Gy, 2.0 * Id
    a = 2.0 / delay
    rows = [
        # x1' = v1
        [Z, Id, Z, Z, Z, Z, Z],
        # v1' = Jm^-1 (u - Bm v1 - K (x1 - x2) - Cc (v1 - v2))
        [Jinv @ (ux - K), Jinv @ (-Bm - Cc), Jinv @ K, Jinv @ Cc, Jinv @ uz, Jinv @ uy, Jinv @ uw],
        # x2' = v2
        [Z, Z, Z, Id, Z, Z, Z],
        # v2' = Mp^-1 (K (x1 - x2) + Cc (v1 - v2))
        [Minv @ K, Minv @ Cc, -Minv @ K, -Minv @ Cc, Z, Z, Z],
        # z' = e = -x1
        [-Id, Z, Z, Z, Z, Z, Z],
        # y' = wf (e - y)
        [-wf * Id, Z, Z, Z, Z, -wf * Id, Z],
        # w' = a (u_pid - w)
        [a * Gx, Z, Z, Z, a * Gz, a * Gy, -a * Id],
    ]
    return np.block(rows)


def mimo_margins(
    robot: Robot, pose: np.ndarray, gains: ControllerGains, delay: float, friction_band: bool = False
) -> dict:
    """Closed-loop poles of the coupled loop at pose: stability, least damping ratio and its frequency, the gain
    margin per axis (that axis' gains scaled until a pole crosses) and for all axes together, the delay margin."""
    K, Jm, Bm, Mp = axis_matrices(robot, pose)
    W, lengths = robot.wrench_and_lengths(pose)
    md = model_dict(robot)
    k_i = md["cable_EA"] / lengths
    Cc = W @ np.diag(2.0 * ZETA * np.sqrt(k_i * robot.mass / robot.m)) @ W.T
    Kf = None
    if friction_band:
        # F_s tanh((qd_d + lambda dq) / eps) at qd_d = 0: slope F_s lambda / eps [N m/rad] per motor, i.e.
        # F_s lambda / (eps r^2) [N/m] per cable, Cartesian through W
        r = np.asarray(md["r"], dtype=float)
        slope = np.asarray(md["dry"], dtype=float) * gains.friction_error_gain / (gains.friction_epsilon * r**2)
        Kf = W @ np.diag(slope) @ W.T

    def poles(scale: np.ndarray, d: float = delay) -> np.ndarray:
        return np.linalg.eigvals(closed_loop_matrix(K, Cc, Jm, Bm, Mp, gains, scale, d, Kf))

    def stable(scale: np.ndarray, d: float = delay) -> bool:
        return bool(np.all(poles(scale, d).real < -1e-9))

    def gain_margin(mask: np.ndarray) -> float:
        lo, hi = 1.0, 2.0
        while hi < 1e3 and stable(np.where(mask, hi, 1.0)):
            lo, hi = hi, hi * 2.0
        if hi >= 1e3:
            return math.inf
        for _ in range(14):
            mid = math.sqrt(lo * hi)
            lo, hi = (mid, hi) if stable(np.where(mask, mid, 1.0)) else (lo, mid)
        return 20.0 * math.log10(lo)

    ones = np.ones(6)
    p = poles(ones)
    zeta = -p.real / np.maximum(np.abs(p), 1e-12)
    osc = np.abs(p.imag) > 1e-6
    j = int(np.argmin(np.where(osc, zeta, np.inf)))
    dlo, dhi = delay, 2 * delay
    while dhi < 0.5 and stable(ones, dhi):
        dlo, dhi = dhi, 2 * dhi
    for _ in range(14):
        mid = 0.5 * (dlo + dhi)
        dlo, dhi = (mid, dhi) if stable(ones, mid) else (dlo, mid)
    return {
        "stable": bool(np.all(p.real < 0)),
        "least_damping": float(zeta[j]),
        "least_damped_hz": float(abs(p[j].imag) / (2 * math.pi)),
        "gain_margin_db": {a: gain_margin(np.arange(6) == k) for k, a in enumerate(AXES)},
        "gain_margin_all_db": gain_margin(np.ones(6, dtype=bool)),
        "delay_margin_ms": (dlo - delay) * 1e3,
    }


def pose_grid(robot: Robot) -> list[np.ndarray]:
    poses = []
    tilt = math.radians(10.0)
    for x, y, z in itertools.product((-2.5, 0.0, 2.5), (-2.5, 0.0, 2.5), (1.0, 2.0, 3.0)):
        for rx, ry, rz in ((0, 0, 0), (tilt, 0, 0), (0, tilt, 0), (0, 0, tilt), (-tilt, tilt, 0)):
            p = np.array([x, y, z, rx, ry, rz], dtype=float)
            try:
                robot.wrench_and_lengths(p)
            except Exception:  # a pose the geometry cannot take is simply not in the grid
                continue
            poses.append(p)
    return poses


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=Path("docs/img/control_margins.png"))
    ap.add_argument("--json", type=Path, default=Path("out/control_margins.json"))
    args = ap.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    robot = Robot.load("cogiro")
    g = ControllerGains()
    delay = 1.0 / SimConfig().rate_hz
    coupling = 0.0
    results = []
    for p in pose_grid(robot):
        K, _, _, _ = axis_matrices(robot, p)
        d = np.sqrt(np.outer(np.diag(K), np.diag(K)))
        coupling = max(coupling, float(np.max(np.abs(K - np.diag(np.diag(K))) / d)))
        r = mimo_margins(robot, p, g, delay)
        r["pose"] = p.tolist()
        rb = mimo_margins(robot, p, g, delay, friction_band=True)
        r["friction_band"] = {k: rb[k] for k in ("stable", "least_damping", "least_damped_hz", "gain_margin_all_db")}
        results.append(r)
    worst = {
        "all_stable": all(r["stable"] for r in results),
        "least_damping": min(r["least_damping"] for r in results),
        "gain_margin_db": {a: min(r["gain_margin_db"][a] for r in results) for a in AXES},
        "gain_margin_all_db": min(r["gain_margin_all_db"] for r in results),
        "delay_margin_ms": min(r["delay_margin_ms"] for r in results),
    }
    print(
        f"{len(results)} poses (x, y in -2.5..2.5 m, z 1..3 m, tilts up to 10 deg); largest off-diagonal of K "
        f"relative to its diagonal: {coupling:.2f}; all closed loops stable: {worst['all_stable']}"
    )
    print(
        f"least damping ratio {worst['least_damping']:.3f}; gain margin, all axes together "
        f"{worst['gain_margin_all_db']:.1f} dB; delay margin {worst['delay_margin_ms']:.2f} ms"
    )
    fb = [r["friction_band"] for r in results]
    print(
        f"inside the dry-friction term's linear band (qd_d = 0, |dq| < eps / lambda): all stable "
        f"{all(b['stable'] for b in fb)}, least damping {min(b['least_damping'] for b in fb):.3f}, gain margin "
        f"{min(b['gain_margin_all_db'] for b in fb):.1f} dB"
    )
    worst["friction_band"] = {
        "all_stable": all(b["stable"] for b in fb),
        "least_damping": min(b["least_damping"] for b in fb),
        "gain_margin_all_db": min(b["gain_margin_all_db"] for b in fb),
    }
    print("| axis | " + " | ".join(AXES) + " |")
    print("|---|" + "---|" * 6)
    print("| min gain margin [dB] | " + " | ".join(f"{worst['gain_margin_db'][a]:.1f}" for a in AXES) + " |")
    fig, axs = plt.subplots(1, 2, figsize=(11, 4))
    zs = np.array([r["pose"][2] for r in results])
    for k, a in enumerate(AXES):
        axs[0].scatter(zs + 0.03 * (k - 2.5), [r["gain_margin_db"][a] for r in results], s=8, label=a)
    axs[0].scatter(zs, [r["gain_margin_all_db"] for r in results], s=14, marker="x", c="k", label="all axes")
    axs[0].set(xlabel="platform height z [m]", ylabel="gain margin [dB]", title="Gain margin (gains scaled per axis)")
    sc = axs[1].scatter(
        [r["least_damped_hz"] for r in results], [r["least_damping"] for r in results], c=zs, s=10, cmap="viridis"
    )
    fig.colorbar(sc, ax=axs[1], label="z [m]")
    axs[1].set(
        xlabel="frequency of the least damped pole [Hz]",
        ylabel="its damping ratio [-]",
        title="Least damped closed-loop pole per pose",
    )
    for ax in axs:
        ax.grid(True, alpha=0.3)
    axs[0].legend(fontsize=7, ncol=4)
    fig.suptitle("Default Cartesian PID, linearised loop (motor side measured, cables elastic, 0.5 ms delay)")
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=110)
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps({"worst": worst, "coupling": coupling, "poses": results}, indent=1))
    log.info("written %s and %s", args.out, args.json)


if __name__ == "__main__":
    main()
