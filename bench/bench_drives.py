"""Benchmark of the CAN drive bridge (``make bench``): 8 simulated CiA 402 drives on python-can ``virtual`` buses.

For each cycle rate (default 250, 500 and 1000 Hz) it boots the drives (canopen NMT + SDO), enables them with a
small torque and runs the cyclic exchange (SYNC -> 16 TPDOs -> 8 RPDOs, raw frames) for ``--seconds``, then
reports: the achieved cycle rate, complete cycles (every TPDO within the window), missing / late TPDOs, overruns,
CPU per cycle of the bridge's cyclic thread and of the whole process (bridge + receivers + simulated drives, one
GIL), and the worst SYNC -> RPDO time. Layout ``--layout cogiro``: the robot file's 2 buses x 4 drives; ``one``:
8 drives on one bus. A virtual bus has no bit rate: the bus-load check is computed and printed but not enforced
(a real 1 Mbit/s bus refuses 1 kHz with this PDO layout, see docs/drives.md).

Then, at 500 Hz, the time from each injected fault (EMCY, muted TPDOs, stopped heartbeat) to the bridge's fault,
and the duration of the fault reset that follows.

Usage: python bench/bench_drives.py [--seconds S] [--rates 250,500,1000] [--layout cogiro|one] [--fifo PRIO]
       [--cpu auto|off|K] [--out out/bench_drives.json]
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import time
import uuid
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_machine import machine, machine_line
from cspr.drives.bridge import DriveBridge
from cspr.drives.config import DrivesConfig, load_drives_config
from cspr.drives.simdrive import IntegratorShafts, SimulatedDrives
from cspr.robot import Robot

logger = logging.getLogger("bench_drives")


def run(base: DrivesConfig, rate: float, seconds: float, rt_priority: int | None) -> dict:
    cfg = DrivesConfig.model_validate({**base.model_dump(), "cycle_hz": rate, "missing_tpdo_limit": 10**6})
    cfg = cfg.simulated(f"bench{uuid.uuid4().hex[:6]}")
    sim = SimulatedDrives(cfg, IntegratorShafts(cfg.m))
    sim.start()
    bridge = DriveBridge(cfg, enforce_bus_load=False, rt_priority=rt_priority)
    try:
        bridge.start()
        bridge.enable([0.1] * cfg.m)
        c0 = {k: dict(v) for k, v in bridge.counters().items()}
        cyc0, cpu0, proc0, t0 = bridge.cycle, bridge.cycle_cpu_s, time.process_time(), time.perf_counter()
        bridge.cycle_wall_max_s = 0.0
        time.sleep(seconds)
        cyc1, cpu1, proc1, t1 = bridge.cycle, bridge.cycle_cpu_s, time.process_time(), time.perf_counter()
        c1 = bridge.counters()
        n = cyc1 - cyc0
        ints = [k for k, v in next(iter(c1.values())).items() if isinstance(v, int)]
        delta = {key: sum(c1[b][key] - c0[b][key] for b in c1) for key in ints}
        runs = [sum(c1[b]["missing_runs"][i] - c0[b]["missing_runs"][i] for b in c1) for i in range(10)]
        nb = len(c1)
        return {
            "rate_hz": rate,
            "buses": nb,
            "achieved_hz": round(n / (t1 - t0), 1),
            "cycles": n,
            "complete_pct": round(100.0 * delta["complete_cycles"] / max(1, delta["cycles"]), 2),
            "missing_tpdos": delta["missing_tpdos"],
            "late_tpdos": delta["late_tpdos"],
            # the completeness distribution: how many runs of a drive's incomplete cycles reached 1, 2, 3 ... in a
            # row (the drive stops the robot at missing_tpdo_limit, CoGiRo's default 3)
            "missing_runs_reaching": {str(i + 1): n for i, n in enumerate(runs) if n},
            "max_missing_run": max(c1[b]["max_missing_run"] for b in c1),
            "overruns": delta["overruns"] // nb,
            "cycle_thread_cpu_us": round(1e6 * (cpu1 - cpu0) / max(1, n), 1),
            "process_cpu_us_per_cycle": round(1e6 * (proc1 - proc0) / max(1, n), 1),
            "sync_to_rpdo_max_ms": round(1e3 * bridge.cycle_wall_max_s, 2),
            "bus_load_pct_if_real": [round(100 * ld.load, 1) for ld in bridge.bus_loads],
            "lifecycle_end": bridge.lifecycle.value,
            "sched_fifo": bridge.rt_granted,
        }
    finally:
        bridge.stop()
        sim.stop()


def _time_to_fault(bridge: DriveBridge, n_before: int, t0: float, timeout_s: float = 3.0) -> float:
    while len(bridge.faults) <= n_before and time.monotonic() - t0 < timeout_s:
        time.sleep(0.0005)
    return bridge.faults[n_before].time_s - t0 if len(bridge.faults) > n_before else float("nan")


def supervision(base: DrivesConfig, rate: float, rt_priority: int | None) -> dict:
    """Detection times of each fault, and the fault reset's duration (canopen's reset_from_fault waits 0.4 s)."""
    # 10 missing cycles in a row (20 ms): on the loaded CI machine 3 trips on scheduling stalls alone.
    cfg = DrivesConfig.model_validate({**base.model_dump(), "cycle_hz": rate, "missing_tpdo_limit": 10})
    cfg = cfg.simulated(f"sup{uuid.uuid4().hex[:6]}")
    sim = SimulatedDrives(cfg, IntegratorShafts(cfg.m))
    sim.start()
    bridge = DriveBridge(cfg, enforce_bus_load=False, rt_priority=rt_priority)
    out: dict[str, float] = {}
    try:
        bridge.start()

        def trial(name: str, inject, undo) -> None:
            bridge.enable([0.1] * cfg.m)
            n = len(bridge.faults)
            t0 = time.monotonic()
            inject()
            out[f"{name}_detect_ms"] = round(1e3 * _time_to_fault(bridge, n, t0), 1)
            undo()
            t0 = time.perf_counter()
            bridge.reset_fault()
            out[f"{name}_reset_ms"] = round(1e3 * (time.perf_counter() - t0), 1)

        d = sim.drive(3)
        trial("emcy", lambda: d.inject_fault(0x2310), lambda: None)
        trial("missing_tpdo", lambda: setattr(d, "mute_tpdo", True), lambda: setattr(d, "mute_tpdo", False))
        trial(
            "heartbeat",
            d.stop_heartbeat,
            lambda: d.node.nmt.start_heartbeat(cfg.heartbeat_producer_ms),
        )
    finally:
        bridge.stop()
        sim.stop()
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=5.0, help="measured window per rate [s]")
    ap.add_argument("--rates", default="250,500,1000", help="cycle rates [Hz], comma-separated")
    ap.add_argument("--layout", choices=("cogiro", "one"), default="cogiro")
    ap.add_argument("--out", type=Path, default=Path("out/bench_drives.json"))
    ap.add_argument(
        "--fifo",
        type=int,
        default=None,
        metavar="PRIO",
        help="SCHED_FIFO priority of the CAN threads (default: [drives] rt_priority; 0: normal scheduling)",
    )
    ap.add_argument(
        "--cpu",
        default=None,
        metavar="auto|off|K",
        help="the one CPU of the CAN threads (default: [drives] rt_cpu, auto; off: no affinity, as before)",
    )
    args = ap.parse_args()
    logging.basicConfig(level=logging.WARNING)
    base = load_drives_config(Robot.load("cogiro").source_path)
    if args.cpu is not None:
        cpu = int(args.cpu) if args.cpu.isdigit() else args.cpu
        base = DrivesConfig.model_validate({**base.model_dump(), "rt_cpu": cpu})
    if args.layout == "one":
        one = [{"name": "can0", "channel": "can0", "node_ids": list(range(1, 9)), "cables": list(range(8))}]
        base = DrivesConfig.model_validate({**base.model_dump(), "bus": one})
    info = machine()
    rows = [run(base, float(r), args.seconds, args.fifo) for r in args.rates.split(",")]
    sup = supervision(base, 500.0, args.fifo)
    print(f"CAN drive bridge, 8 simulated drives, layout {args.layout}, {args.seconds:g} s per rate, CPU {base.rt_cpu}")
    print(machine_line())
    cols = list(rows[0])
    print(" | ".join(cols))
    for row in rows:
        print(" | ".join(str(row[c]) for c in cols))
    print(
        f"supervision at 500 Hz (heartbeat {base.heartbeat_producer_ms} ms, timeout {base.heartbeat_timeout_ms} ms, "
        "10 missing cycles): " + ", ".join(f"{k} {v}" for k, v in sup.items())
    )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    info["loadavg_after"] = [round(x, 2) for x in __import__("os").getloadavg()]
    args.out.write_text(
        json.dumps({"machine": info, "layout": args.layout, "rows": rows, "supervision": sup}, indent=2)
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
