"""Benchmarks of the controller and the simulated robot (``make bench``).

- the full controller tick (IK, W, QR, J+, PID, inverse dynamics, centroid TD, winch feedforward) in C, from the
  core's own per-tick clock, over the paper's Table I sequence;
- Table I with all physics simulated (plant at 1 substep per tick): simulated seconds per wall second, over the
  whole run and from its fastest one-second chunk (minimum-of-chunks, what the code does without preemption);
- the real-time loop at 2 kHz on absolute deadlines for a few seconds: overruns and period jitter;
- the robustness table (docs/control.md): Table I nominal, payloads 0 / 150 / 300 kg, mass +-10 %, friction
  +-20 %, cable stiffness +-30 %, each with and without the dry-friction feedforward: peak and rms tracking error
  (same tick), min margin to t_min, max tension step per tick (all from every tick, in C), TD failures, PID
  saturation ticks, slack ticks, and how the run ended. Two runs at a time (``--jobs``).

Usage: python bench/bench_control.py [--realtime-seconds S] [--robustness-only] [--out out/bench_control.json]
"""

from __future__ import annotations

import argparse
import json
import logging
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
from cspr.robot import Robot
from cspr.simulation import TABLE1_WAYPOINTS_DEG, ControllerGains, Mismatch, Simulator, waypoints_from_degrees

log = logging.getLogger("bench_control")

#: (name, payload [kg], mismatch) of the robustness table; each is run with and without dry-friction feedforward.
ROBUSTNESS_CASES: tuple[tuple[str, float, dict[str, float]], ...] = (
    ("nominal", 0.0, {}),
    ("payload 150 kg", 150.0, {}),
    ("payload 300 kg", 300.0, {}),
    ("mass x0.9", 0.0, {"mass": 0.9}),
    ("mass x1.1", 0.0, {"mass": 1.1}),
    ("friction x0.8", 0.0, {"friction": 0.8}),
    ("friction x1.2", 0.0, {"friction": 1.2}),
    ("stiffness x0.7", 0.0, {"stiffness": 0.7}),
    ("stiffness x1.3", 0.0, {"stiffness": 1.3}),
    ("300 kg, mass x1.1, friction x1.2", 300.0, {"mass": 1.1, "friction": 1.2}),
)


def robustness_row(case: tuple[str, float, dict[str, float], bool]) -> dict:
    """One Table I run of the robustness table (in a worker process)."""
    name, payload, mismatch, friction_ff = case
    robot = Robot.load("cogiro")
    sim = Simulator(
        robot,
        waypoints_from_degrees(TABLE1_WAYPOINTS_DEG),
        payload_kg=payload,
        mismatch=Mismatch(**mismatch),
        gains=ControllerGains(dry_friction_ff=friction_ff),
    )
    s = sim.run(log_every=200).summary
    return {
        "case": name,
        "dry_friction_ff": friction_ff,
        "peak_mm": s["tracking_error_max_mm"],
        "rms_mm": s["tracking_error_rms_mm"],
        "min_margin_to_t_min_N": s["min_margin_to_t_min_N"],
        "max_tension_step_N": s["max_tension_step_N"],
        "td_failures": s["td_failures"],
        "pid_scaled_ticks": s["pid_scaled_ticks"],
        "slack_ticks": s["slack_ticks"],
        "motor_side_ticks": s["motor_side_ticks"],
        "min_simulated_tension_N": s["min_simulated_tension_N"],
        "finished": s["finished"],
        "stop_reasons": s["stop_reasons"],
    }


def robustness_table(jobs: int) -> list[dict]:
    cases = [(n, p, m, ff) for n, p, m in ROBUSTNESS_CASES for ff in (True, False)]
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        return list(pool.map(robustness_row, cases))


def print_robustness(rows: list[dict]) -> None:
    print("Robustness, Table I (every-tick figures):")
    print(
        "| case | dry-friction ff | peak / rms error [mm] | min margin to t_min [N] | max step per tick [N] "
        "| min simulated tension [N] | TD failures | PID saturated / motor-side ticks | slack ticks | end |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        end = "finished" if r["finished"] and not r["stop_reasons"] else "stopped: " + ", ".join(r["stop_reasons"])
        print(
            f"| {r['case']} | {'on' if r['dry_friction_ff'] else 'off'} | {r['peak_mm']:.2f} / {r['rms_mm']:.2f} "
            f"| {r['min_margin_to_t_min_N']:.1f} | {r['max_tension_step_N']:.2f} | {r['min_simulated_tension_N']:.0f} "
            f"| {r['td_failures']} | {r['pid_scaled_ticks']} / {r['motor_side_ticks']} | {r['slack_ticks']} | {end} |"
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--realtime-seconds", type=float, default=5.0)
    ap.add_argument("--repeats", type=int, default=3, help="offline Table I runs (the best is kept)")
    ap.add_argument("--fifo-priority", type=int, default=80, help="SCHED_FIFO priority of the loop (0: normal)")
    ap.add_argument("--cpu", type=int, default=-1, help="pin the loop thread to this CPU (-1: no affinity)")
    ap.add_argument("--out", type=Path, default=Path("out/bench_control.json"))
    ap.add_argument("--jobs", type=int, default=2, help="robustness runs in parallel")
    ap.add_argument("--robustness-only", action="store_true", help="only the robustness table")
    args = ap.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    robustness = robustness_table(args.jobs)
    print_robustness(robustness)
    if args.robustness_only:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps({"robustness": robustness}, indent=2))
        return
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
        # minimum-of-chunks (the fastest one-simulated-second chunk of any run): the code's speed, not the load's
        "realtime_factor_best_chunk": max(r.summary["realtime_factor_best_chunk"] for r in runs),
        "tick_us_best_chunk": 1e6 * s["dt_s"] / max(r.summary["realtime_factor_best_chunk"] for r in runs),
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
    # the controller's own clock inside the loop, apart from the whole tick (plant step, drive I/O, logging)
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
    args.out.write_text(json.dumps({"offline": offline, "realtime": realtime, "robustness": robustness}, indent=2))
    log.info("\nwritten %s", args.out)


if __name__ == "__main__":
    main()
