"""Commissioning check of the winch drives, read only by default (docs/drives.md, "Commissioning a real drive").

    python -m cspr.drives.commission --robot cogiro --seconds 10           # the plant's buses (SocketCAN)
    python -m cspr.drives.commission --robot cogiro --simulated --seconds 2 # simulated drives, virtual buses

Boots and configures every drive of the robot file's ``[drives]`` (NMT, SDO, PDO mapping read back), runs the
cyclic exchange for ``--seconds`` with the power stages OFF (lifecycle configured: controlword "disable voltage"),
and prints per cable: node, bus, CiA 402 state, motor angle [rad] and its change over the run, velocity [rad/s];
then the bus counters and the bridge's figures. Turn each drum by hand during the run and check that only its
cable's angle moves, with the right sign. There is no "enable" here on purpose: enabling belongs to the control
service, with the holding torques of the platform.

Exit status: 0 every drive configured and no fault; 1 a drive did not start or faulted; 2 a configuration error.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import time

from pydantic import ValidationError

from cspr.drives.bridge import DriveBridge, DrivesStartError
from cspr.drives.config import DrivesConfig, DrivesConfigError, load_drives_config
from cspr.drives.simdrive import IntegratorShafts, SimulatedDrives
from cspr.robot import Robot, RobotConfigError

logger = logging.getLogger(__name__)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--robot", default="cogiro", help="robot name or TOML file")
    ap.add_argument("--seconds", type=float, default=10.0, help="read-only run [s]")
    ap.add_argument("--simulated", action="store_true", help="simulated drives on python-can virtual buses")
    ap.add_argument("--json", action="store_true", help="print one JSON document instead of the table")
    ap.add_argument("--cycle-hz", type=float, default=None, help="SYNC rate [Hz] (default: the robot file's)")
    ap.add_argument("--missing-tpdo-limit", type=int, default=None, help="default: the robot file's")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    try:
        robot = Robot.load(args.robot)
        assert robot.source_path is not None
        config = load_drives_config(robot.source_path)
        changes = {"cycle_hz": args.cycle_hz, "missing_tpdo_limit": args.missing_tpdo_limit}
        changes = {k: v for k, v in changes.items() if v is not None}
        if changes:
            config = DrivesConfig.model_validate({**config.model_dump(), **changes})
    except (RobotConfigError, DrivesConfigError, ValidationError) as exc:
        logger.error("%s", exc)
        return 2
    sim = None
    if args.simulated:
        config = config.simulated(f"commission-{time.monotonic_ns()}")
        sim = SimulatedDrives(config, IntegratorShafts(config.m, robot.winch.inertia_motor_side_kgm2))
        sim.start()
    bridge = DriveBridge(config)
    try:
        bridge.start()
        first = bridge.latest()
        time.sleep(args.seconds)
        last = bridge.latest()
        fig = bridge.figures()  # before stop(): it closes the buses and their counters
        states = bridge.drive_states()
    except (DrivesStartError, DrivesConfigError) as exc:
        logger.error("%s", exc)
        return 1
    finally:
        bridge.stop()
        if sim is not None:
            sim.stop()
    assert first is not None and last is not None
    where = {c: (b.name, nid) for b in config.bus for nid, c in zip(b.node_ids, b.cables, strict=True)}
    cables = [
        {
            "cable": k,
            "bus": where[k][0],
            "node_id": where[k][1],
            "statusword": f"0x{last.statusword[k]:04X}",
            "angle_rad": last.angle_rad[k],
            "angle_change_rad": last.angle_rad[k] - first.angle_rad[k],
            "velocity_rad_s": last.velocity_rad_s[k],
            "fault_bits": last.fault_bits[k],
        }
        for k in range(config.m)
    ]
    report = {"cables": cables, "drive_states": states, **fig}
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        print(
            f"{'cable':>5} {'bus':>6} {'node':>4}  {'state':<20} {'angle [rad]':>12} {'change':>10} {'w [rad/s]':>10}"
        )
        for c, state in zip(cables, states, strict=True):
            print(
                f"{c['cable']:>5} {c['bus']:>6} {c['node_id']:>4}  {state:<20} {c['angle_rad']:>12.5f} "
                f"{c['angle_change_rad']:>10.5f} {c['velocity_rad_s']:>10.4f}"
            )
        print(
            f"{fig['cycles']} cycles at {fig['cycle_hz']:g} Hz, {fig['complete_cycles_pct']} % complete, "
            f"{fig['missing_tpdos']} missing / {fig['late_tpdos']} late TPDOs, {fig['malformed_frames']} malformed, "
            f"{fig['unexpected_frames']} unexpected frames, {fig['bus_errors']} bus errors; "
            f"worst-case bus load {fig['bus_load_pct']} %"
        )
        for fault in fig["faults"]:
            print(f"FAULT {fault}")
    return 1 if report["faults"] else 0


if __name__ == "__main__":
    sys.exit(main())
