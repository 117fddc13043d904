"""Benchmarks of the controller and the simulated robot (``make bench``).

- the full controller tick (IK, W, QR, J+, PID, inverse dynamics, centroid TD, winch feedforward) in C, from the
  core's own per-tick clock, over the paper's Table I sequence;
- Table I with all physics simulated (plant at 2 substeps per tick): simulated seconds per wall second;
- the real-time loop at 2 kHz on absolute deadlines for a few seconds: overruns and period jitter.

Usage: python bench/bench_control.py [--realtime-seconds S] [--out out/bench_control.json]
"""

from __future__ import annotations

import argparse
import json
import logging
from pathlib import Path

import numpy as np
from cspr.robot import Robot
from cspr.simulation import TABLE1_WAYPOINTS_DEG, Simulator, waypoints_from_degrees

log = logging.getLogger("bench_control")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--realtime-seconds", type=float, default=5.0)
    ap.add_argument("--repeats", type=int, default=3, help="offline Table I runs (the best is kept)")
    ap.add_argument("--fifo-priority", type=int, default=80, help="SCHED_FIFO priority of the loop (0: normal)")
    ap.add_argument("--cpu", type=int, default=-1, help="pin the loop thread to this CPU (-1: no affinity)")
    ap.add_argument("--out", type=Path, default=Path("out/bench_control.json"))
    args = ap.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    robot = Robot.load("cogiro")
    wp = waypoints_from_degrees(TABLE1_WAYPOINTS_DEG)

    runs = []
    for _ in range(args.repeats):
        sim = Simulator(robot, wp)
        runs.append(sim.run(log_every=50))
    best = max(runs, key=lambda r: r.summary["realtime_factor"])
    ctrl = np.concatenate([r.ctrl_ns for r in runs]) / 1e3
    s = best.summary
    offline = {
        "simulated_s": s["duration_s"],
        "wall_s": s["wall_s"],
        "realtime_factor_best": s["realtime_factor"],
        "realtime_factor_all": [r.summary["realtime_factor"] for r in runs],
        "controller_tick_us_p50": float(np.percentile(ctrl, 50)),
        "controller_tick_us_p99": float(np.percentile(ctrl, 99)),
        "controller_tick_us_max": float(ctrl.max()),
        "td_failures": s["td_failures"],
        "tracking_error_max_mm": s["tracking_error_max_mm"],
    }
    # real-time: the first seconds of Table I in the loop thread at 2 kHz
    sim = Simulator(robot, wp)
    rt = sim.run(
        realtime=True,
        max_s=args.realtime_seconds,
        log_every=100,
        fifo_priority=args.fifo_priority,
        cpu=args.cpu,
        lock_memory=True,
    ).summary
    realtime = {k: rt[k] for k in rt if k.startswith("rt_")}
    realtime["ticks"] = rt["steps"]
    realtime["controller_tick_us_p50"] = rt["tick_us_p50"]
    realtime["controller_tick_us_p99"] = rt["tick_us_p99"]

    print()
    print("Table I, all physics simulated (offline):")
    for k, v in offline.items():
        print(f"  {k:32s} {v}")
    print(f"Real-time loop at 2 kHz for {args.realtime_seconds:g} s:")
    for k, v in realtime.items():
        print(f"  {k:32s} {v}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"offline": offline, "realtime": realtime}, indent=2))
    log.info("\nwritten %s", args.out)


if __name__ == "__main__":
    main()
