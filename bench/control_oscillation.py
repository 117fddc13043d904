"""The every-tick high-passed tension amplitude of the nonlinear closed loop (docs/control.md, Stability margins).

Seeded random rotated waypoint motions (``cspr.simulation.random_rotated_waypoints``: tilts up to +-10 deg, heights
1.8 / 2.2 / 2.6 m), simulated with every physics of the plant (Coulomb friction, the TD's bounds, elastic unilateral
cables) and logged every tick (2 kHz). The simulated cable tensions are band-passed to 3-20 Hz (4th-order
Butterworth, zero phase: the band of the growing oscillation of issue #11) and their largest peak-to-peak over the
cables is taken per second. The same motion with all gains x10 shows what an oscillation looks like in that figure.

Writes the plot (default docs/img/control_oscillation.png) and out/control_oscillation.json.
Usage: python bench/control_oscillation.py [--seeds 11 12] [--bad-gain 10] [--out PNG] [--json JSON]
"""

from __future__ import annotations

import argparse
import json
import logging
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from cspr.robot import Robot
from cspr.simulation import ControllerGains, SimConfig, Simulator, random_rotated_waypoints
from scipy.signal import butter, sosfiltfilt

log = logging.getLogger("control_oscillation")

DT = 1.0 / SimConfig().rate_hz  # [s]
BAND_HZ = (3.0, 20.0)


def band_ptp(t_sim: np.ndarray, window_s: float = 1.0) -> np.ndarray:
    """Largest peak-to-peak [N] over the cables of the band-passed tensions, per window (the first and the last
    window left out: the zero-phase filter's edges)."""
    sos = butter(4, BAND_HZ, btype="band", fs=1.0 / DT, output="sos")
    band = sosfiltfilt(sos, t_sim, axis=0)
    w = int(window_s / DT)
    return np.array([np.ptp(band[k : k + w], axis=0).max() for k in range(w, len(band) - w, w)])


def run(robot: Robot, seed: int, gain: float) -> dict:
    g = ControllerGains()
    gains = ControllerGains(kp=[gain * v for v in g.kp], ki=[gain * v for v in g.ki], kd=[gain * v for v in g.kd])
    res = Simulator(robot, random_rotated_waypoints(seed), gains=gains).run(log_every=1, hold_s=0.5)
    ptp = band_ptp(res.columns["t_sim"][:, : robot.m])
    s = res.summary
    return {
        "seed": seed,
        "gain_factor": gain,
        "ptp_N_per_s": ptp.tolist(),
        "ptp_max_N": float(ptp.max()),
        "ptp_at_rest_N": float(ptp[-1]),
        "tracking_error_max_mm": s["tracking_error_max_mm"],
        "finished": s["finished"],
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, nargs="+", default=[11, 12])
    ap.add_argument("--bad-gain", type=float, default=10.0, help="Kp, Ki, Kd factor of the counter-example")
    ap.add_argument("--out", type=Path, default=Path("docs/img/control_oscillation.png"))
    ap.add_argument("--json", type=Path, default=Path("out/control_oscillation.json"))
    args = ap.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    robot = Robot.load("cogiro")
    runs = [run(robot, seed, 1.0) for seed in args.seeds] + [run(robot, args.seeds[0], args.bad_gain)]
    for r in runs:
        log.info(
            "seed %d, gains x%g: 3-20 Hz tension p-p max %.1f N, at rest %.1f N; peak error %.3f mm",
            r["seed"],
            r["gain_factor"],
            r["ptp_max_N"],
            r["ptp_at_rest_N"],
            r["tracking_error_max_mm"],
        )
    fig, ax = plt.subplots(figsize=(8, 4))
    for r in runs:
        y = np.asarray(r["ptp_N_per_s"])
        ax.semilogy(np.arange(1, len(y) + 1), y, marker="o", label=f"seed {r['seed']}, gains x{r['gain_factor']:g}")
    ax.axhline(25.0, color="k", ls="--", lw=1, label="test limit (25 N)")
    ax.set_xlabel("second of the run [s]")
    ax.set_ylabel("3-20 Hz tension p-p, max over cables [N]")
    ax.set_title("Seeded rotated waypoints (tilts up to 10°), every tick at 2 kHz")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=110)
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps({"band_hz": BAND_HZ, "runs": runs}, indent=2))
    log.info("written %s and %s", args.out, args.json)


if __name__ == "__main__":
    main()
