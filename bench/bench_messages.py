"""Per-message cost of the bus messages the control service publishes (``make bench``).

Builds a control service (no bus session: nothing is published), runs its C loop for half a second, takes a real
telemetry record (m = 8, CoGiRo, idle at home) and times with timeit, best of several repeats:

- ``_telemetry_message``: the record through the contract's ``make_telemetry`` (what the pump does per message);
- ``encode`` of that message, and ``decode`` of its bytes;
- ``state_message``: the state snapshot through ``make_state``;
- ``validate("telemetry")``: full JSON Schema validation, which the tests run and the 200 Hz path does not.

The machine (CPU, cores, load average) is printed with the table: on a shared host the figures move with the load.

Usage: python bench/bench_messages.py [--number N] [--out out/bench_messages.json]
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import time
import timeit
from pathlib import Path

from bench_machine import machine, machine_line
from cspr import _core
from cspr.bus import contract
from cspr.bus.zenoh_config import BusConfig
from cspr.core_service import ControlService
from cspr.robot import Robot

log = logging.getLogger("bench_messages")


def best_us(fn: object, number: int, repeat: int = 7) -> float:
    """The best of repeat runs of number calls, per call [us]."""
    return min(timeit.repeat(fn, number=number, repeat=repeat)) / number * 1e6  # type: ignore[arg-type]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    ap.add_argument("--number", type=int, default=3000, help="calls per timing repeat")
    ap.add_argument("--out", type=Path, default=Path("out/bench_messages.json"))
    args = ap.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    host = machine()
    svc = ControlService(Robot.load("cogiro"), BusConfig(listen=(), connect=()))
    _core.svc_start(svc._svc)
    try:
        time.sleep(0.5)  # 100 telemetry records at 200 Hz
        rec = _core.svc_poll_telemetry(svc._svc, 256)[-1]
        info = _core.svc_info(svc._svc)
        msg = svc._telemetry_message(rec, info)
        svc._latest = msg
        payload = contract.encode(msg)
        n = args.number
        rows = {
            "make_telemetry_us": best_us(lambda: svc._telemetry_message(rec, info), n),
            "encode_us": best_us(lambda: contract.encode(msg), n),
            "decode_us": best_us(lambda: contract.decode(payload), n),
            "state_message_us": best_us(svc.state_message, n),
            "validate_telemetry_us": best_us(lambda: contract.validate("telemetry", msg), max(1, n // 20), 3),
        }
    finally:
        _core.svc_stop(svc._svc)
    host["loadavg_after"] = [round(x, 2) for x in os.getloadavg()]
    result = {"machine": host, "m": len(msg["cable_lengths"]), "telemetry_bytes": len(payload), **rows}
    log.info("bus messages (m = %d, telemetry %d B), per message:", result["m"], len(payload))
    for name, value in rows.items():
        log.info("  %-24s %9.1f us", name.removesuffix("_us"), value)
    log.info("  machine: %s", machine_line())
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n", encoding="utf-8")
    log.info("written %s", args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
