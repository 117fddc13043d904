"""Benchmark of the control service on the Zenoh bus (``make bench``).

Starts one ``cspr core`` subprocess on a free loopback port, connects a client session (this process) and measures:

- telemetry for ``--seconds`` (default 10) with nothing else going on: rate received, loss (gaps in ``seq``), and
  latency from the message's ``wall_time`` to its receive time (same host, same clock) p50/p99/max;
- command round trips (a get on the queryable until its reply) while telemetry keeps flowing: ``state``, a
  rejected ``start`` (the robot is idle), ``estop`` and ``reset`` (accepted), ``--commands`` of each, interleaved
  (4 x 250 = 1 000 commands by default); for the e-stop also request -> loop braked: the wall time the loop
  stamped on its ``mode`` event (estopped) minus the wall time the request was sent (same host, same clock);
- telemetry latency is from the loop's own sampling time (the message's ``wall_time``, stamped by the C loop)
  to this process's receive time: the pump's wake-up, the JSON encoding and Zenoh are all in it;
- the control service's real-time loop meanwhile, from the telemetry: ``loop.overruns`` at the start and the end,
  ``loop.jitter_us_max`` and ``loop.tick_us_max`` maxima, ``loop.telemetry_dropped``.

- the floor under all of it, in the same run and interleaved with the commands: a get/reply between this process and
  a bare Zenoh queryable in another Python process (same session settings and query options as the control
  service's, no cspr code: it answers at once), so each command figure can be read as the transport's floor plus
  what the control service adds.

The machine (CPU model, cores, load average before and after: other processes on the host show up in the tails)
is printed with the table; the figures are written to ``out/bench_bus.json``.

Usage: python bench/bench_bus.py [--seconds S] [--commands N] [--telemetry-hz HZ] [--out out/bench_bus.json]
"""

from __future__ import annotations

import argparse
import gc
import itertools
import json
import os
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from bench_machine import machine
from cspr.bus import contract
from cspr.bus.zenoh_config import BusConfig, open_session
from net_helpers import free_port
from zenoh_procs import Rig, endpoint, get_json, percentiles_ms, seq_gaps

#: The floor's queryable: a bare Zenoh session in its own Python process that answers every get at once.
ECHO_KEY = "cspr-bench/echo"
ECHO_SOURCE = f"""
import os, sys
from cspr.bus.zenoh_config import SEND_OPTIONS, BusConfig, open_session
s = open_session(BusConfig(mode="peer", listen=(sys.argv[1],), connect=()))
q = s.declare_queryable("{ECHO_KEY}", lambda query: query.reply(query.key_expr, b"{{}}", **SEND_OPTIONS))
print("ready", flush=True)
sys.stdin.read()  # until the bench closes the pipe
s.close()
os._exit(0)  # not the interpreter's exit: it may wait on Zenoh's threads
"""


def start_echo() -> tuple[subprocess.Popen, object]:
    """The floor's queryable process and a session of this process connected to it."""
    ep = endpoint(free_port())
    proc = subprocess.Popen(
        [sys.executable, "-c", ECHO_SOURCE, ep], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
    )
    if proc.stdout.readline().strip() != "ready":
        raise RuntimeError("the echo queryable did not start")
    session = open_session(BusConfig(mode="peer", listen=(), connect=(ep,)))
    for _ in range(50):  # until the session has found the queryable
        if get_json(session, ECHO_KEY, b"{}", 0.2)[0] is not None:
            break
    return proc, session


def loop_figures(msgs: list[dict]) -> dict:
    first, last = msgs[0]["loop"], msgs[-1]["loop"]
    return {
        "rate_hz": first["rate_hz"],
        "overruns_start": first["overruns"],
        "overruns_end": last["overruns"],
        "overruns_during": last["overruns"] - first["overruns"],
        "jitter_us_max": max(m["loop"]["jitter_us_max"] for m in msgs),
        "tick_us_max": max(m["loop"]["tick_us_max"] for m in msgs),
        "telemetry_dropped_during": last["telemetry_dropped"] - first["telemetry_dropped"],
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=10.0, help="telemetry window [s]")
    ap.add_argument("--commands", type=int, default=250, help="round trips of each of the 4 kinds")
    ap.add_argument("--telemetry-hz", type=float, default=500.0, help="the control service's telemetry rate [Hz]")
    ap.add_argument("--robot-id", default="bench-1")
    ap.add_argument(
        "--fifo-priority", type=int, default=0, help="the control service's SCHED_FIFO priority (0: normal)"
    )
    ap.add_argument(
        "--cpu", type=int, default=-1, help="pin the control service's loop thread to this CPU (-1: no affinity)"
    )
    ap.add_argument("--gc", action="store_true", help="keep this process's garbage collector on while measuring")
    ap.add_argument("--out", type=Path, default=Path("out/bench_bus.json"))
    args = ap.parse_args()

    host = machine()
    extra = [
        "--fifo-priority",
        str(args.fifo_priority),
        "--cpu",
        str(args.cpu),
        "--telemetry-hz",
        str(args.telemetry_hz),
    ]
    host["core_args"] = extra
    rig = Rig.start(args.robot_id, extra=extra)
    echo_proc, echo = start_echo()
    try:
        time.sleep(1.0)  # let the link settle
        # a full collection of this process takes 50-100 ms and would be measured as bus latency: the collector is
        # off during the measurements (--gc keeps it on, to see what a Python consumer sees)
        gc.collect()
        gc.freeze()
        if not args.gc:
            gc.disable()
        # the telemetry that queued in this process during that collection would be measured as bus latency
        time.sleep(0.5)
        # telemetry alone
        i0 = len(rig.tel)
        time.sleep(args.seconds)
        items = rig.tel.snapshot(i0)
        msgs = [m for _, m in items]
        span = items[-1][0] - items[0][0]
        missing, disordered = seq_gaps(msgs)
        telemetry = {
            "seconds": span,
            "received": len(items),
            "rate_hz": (len(items) - 1) / span,
            "lost": missing,
            "out_of_order": disordered,
            "latency_ms": percentiles_ms(t - m["wall_time"] for t, m in items),
            "publish_interval_ms": percentiles_ms(b["wall_time"] - a["wall_time"] for a, b in itertools.pairwise(msgs)),
            "bytes_per_message": len(contract.encode(msgs[-1])),
        }
        # command round trips, telemetry still flowing
        i1 = len(rig.tel)
        rtt_state, rtt_start, rtt_estop, rtt_reset, estop_to_loop, rtt_floor = [], [], [], [], [], []
        for _ in range(args.commands):
            reply, rtt = get_json(echo, ECHO_KEY, b"{}")
            assert reply == {}, reply
            rtt_floor.append(rtt)
            reply, rtt = get_json(rig.session, contract.key_state(rig.rid))
            assert reply is not None and reply["mode"] == "idle", reply
            rtt_state.append(rtt)
            r, rtt = rig.cmd_rtt("start")
            assert not r["accepted"], r
            rtt_start.append(rtt)
            e0 = len(rig.events)
            sent = time.time()
            r, rtt = rig.cmd_rtt("estop")
            assert r["accepted"] and r["mode"] == "estopped", r
            rtt_estop.append(rtt)
            hit = rig.events.wait_for(lambda e: e["kind"] == "mode" and e["mode"] == "estopped", 2.0, e0)
            assert hit is not None, "no estopped mode event"
            estop_to_loop.append(hit[1]["wall_time"] - sent)
            r, rtt = rig.cmd_rtt("reset")
            assert r["accepted"] and r["mode"] == "idle", r
            rtt_reset.append(rtt)
        during = rig.tel.messages(i1)
        commands = {
            "state": percentiles_ms(rtt_state),
            "start_rejected": percentiles_ms(rtt_start),
            "estop": percentiles_ms(rtt_estop),
            "estop_request_to_loop": percentiles_ms(estop_to_loop),
            "reset": percentiles_ms(rtt_reset),
            "zenoh_floor": percentiles_ms(rtt_floor),
            "total": 4 * args.commands,
            "answered": len(rtt_state) + len(rtt_start) + len(rtt_estop) + len(rtt_reset),
            "telemetry_lost_meanwhile": seq_gaps(during)[0],
            "telemetry_latency_meanwhile_ms": percentiles_ms(t - m["wall_time"] for t, m in rig.tel.snapshot(i1)),
        }
        whole = rig.tel.messages(i0)
        loop = loop_figures(whole)
        loop["telemetry_lost_whole_run"] = seq_gaps(whole)[0]
    finally:
        gc.enable()
        rig.close()
        echo.close()
        echo_proc.stdin.close()
        try:
            echo_proc.wait(5.0)
        except subprocess.TimeoutExpired:
            echo_proc.kill()
    host["client_gc_during_measurements"] = bool(args.gc)
    host["loadavg_after"] = [round(x, 2) for x in os.getloadavg()]

    lat, gap = telemetry["latency_ms"], telemetry["publish_interval_ms"]
    rows = [
        ("machine", f"{host['cpu']}, {host['cores']} cores, load {host['loadavg_before']} -> {host['loadavg_after']}"),
        ("client GC", "on" if args.gc else "off while measuring"),
        ("telemetry rate", f"{telemetry['rate_hz']:.1f} Hz ({telemetry['received']} in {telemetry['seconds']:.2f} s)"),
        ("telemetry lost", f"{telemetry['lost']} (out of order {telemetry['out_of_order']})"),
        (
            "telemetry latency",
            f"(loop sample -> received) p50 {lat['p50']:.3f} ms  p99 {lat['p99']:.3f} ms  max {lat['max']:.3f} ms",
        ),
        ("telemetry size", f"{telemetry['bytes_per_message']} B"),
        (
            "publish interval",
            f"p50 {gap['p50']:.3f} ms  p99 {gap['p99']:.3f} ms  max {gap['max']:.3f} ms  (the control service's pump)",
        ),
    ]
    for name, key in (
        ("state RTT", "state"),
        ("rejected start RTT", "start_rejected"),
        ("e-stop RTT", "estop"),
        ("e-stop request->loop", "estop_request_to_loop"),
        ("reset RTT", "reset"),
        ("telemetry lat. (cmds)", "telemetry_latency_meanwhile_ms"),
        ("Zenoh floor RTT", "zenoh_floor"),
    ):
        p = commands[key]
        rows.append((name, f"p50 {p['p50']:.3f} ms  p99 {p['p99']:.3f} ms  max {p['max']:.3f} ms  (n={p['n']})"))
    floor, stop = commands["zenoh_floor"], commands["estop"]
    rows.append(
        (
            "e-stop over the floor",
            f"p50 {stop['p50'] - floor['p50']:+.3f} ms  p99 {stop['p99'] - floor['p99']:+.3f} ms  "
            f"(x{stop['p50'] / floor['p50']:.2f} at p50; the floor: a bare get/reply between two Python processes, "
            "in the same run)",
        )
    )
    rows += [
        ("commands answered", f"{commands['answered']} of {commands['total']}"),
        ("telemetry lost (cmds)", str(commands["telemetry_lost_meanwhile"])),
        (
            "loop overruns",
            f"{loop['overruns_during']} during the run (counter {loop['overruns_start']} -> {loop['overruns_end']})",
        ),
        ("loop jitter max", f"{loop['jitter_us_max']:.1f} us (tick max {loop['tick_us_max']:.1f} us)"),
        ("telemetry dropped", f"{loop['telemetry_dropped_during']} (by the loop's ring)"),
    ]
    width = max(len(k) for k, _ in rows)
    sched = f"SCHED_FIFO {args.fifo_priority}" if args.fifo_priority else "normal scheduling"
    print(f"\nControl service on the Zenoh bus (loopback, {loop['rate_hz']:g} Hz loop, {sched}):")
    for k, v in rows:
        print(f"  {k:<{width}}  {v}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    result = {"machine": host, "telemetry": telemetry, "commands": commands, "loop": loop}
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    print(f"\nwritten {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
