"""The control service on simulated CAN drives (``cspr core --drives simulated-can``), in this process on a real
Zenoh session on loopback: the loop holds the platform through the CAN bridge; a drive fault stops the robot with
a fault event naming the drive and the reason; the operator's ``reset`` resets the drives through the CiA 402
states and the robot is back (drives enabled, mode idle, the platform held on the loop's torques). Motions in real
time through simulated CAN are in tests/test_simulate_cli.py (a short one; see docs/drives.md for longer ones).

Eased for a loaded 2-core machine like tests/test_drives_loop.py (250 Hz CAN, 0.4 s of incomplete cycles).
"""

from __future__ import annotations

import time
from collections.abc import Iterator

import pytest
from cspr.bus import contract
from cspr.bus.zenoh_config import BusConfig
from cspr.core_service import ControlService, ServiceOptions
from cspr.drives.bridge import Lifecycle
from cspr.drives.config import DrivesConfig, load_drives_config
from cspr.robot import Robot
from net_helpers import wait_until_true
from zenoh_procs import Collector, client, command, endpoint, free_port, get_state

RID = "t-drives"


_wait = wait_until_true  # tests/net_helpers.py


@pytest.fixture
def service() -> Iterator[tuple[ControlService, object, Collector]]:
    robot = Robot.load("cogiro")
    base = load_drives_config(robot.source_path)
    cfg = DrivesConfig.model_validate(
        {
            **base.model_dump(),
            "cycle_hz": 250.0,
            "missing_tpdo_limit": 100,
            "heartbeat_producer_ms": 50,
            "heartbeat_timeout_ms": 1000,
            "boot_timeout_s": 10.0,
            "enable_timeout_s": 5.0,
        }
    )
    port = free_port()
    bus = BusConfig(mode="peer", listen=(endpoint(port),), connect=())
    svc = ControlService(robot, bus, ServiceOptions(robot_id=RID, drives="simulated-can", drives_config=cfg))
    svc.start()
    session = client(port)
    events = Collector()
    sub = session.declare_subscriber(contract.key_events(RID), events)
    try:
        yield svc, session, events
    finally:
        sub.undeclare()
        session.close()
        svc.stop()


def test_drive_fault_stops_the_robot_and_reset_brings_it_back(
    service: tuple[ControlService, object, Collector],
) -> None:
    svc, session, events = service
    link = svc.drive_link
    assert link.bridge.lifecycle is Lifecycle.ACTIVE
    state, _ = get_state(session, RID)
    assert state["mode"] == "idle"
    time.sleep(0.5)
    # a drive fault (EMCY over-current on cable 5): the loop stops, the event names the drive
    svc._drives.drives.drive(5).inject_fault(0x2310)
    hit = events.wait_for(lambda e: e["kind"] == "fault", timeout=10.0)
    assert hit is not None, events.messages()
    detail = hit[1]["detail"]
    print(f"\nfault event: {detail}")
    assert "drive_fault" in detail and "cable 5" in detail and "EMCY 0x2310" in detail
    assert _wait(lambda: get_state(session, RID)[0]["mode"] == "faulted", 10.0)
    state, _ = get_state(session, RID)
    print(f"state when faulted: stop_reasons {state['stop_reasons']} faults {state['faults']}")
    # brakes closed: the shafts brake at the next CAN cycle after the drive leaves operation enabled
    assert _wait(lambda: svc._drives.shafts.info()["brake"] == 1, 5.0), svc._drives.shafts.info()
    # the operator's reset: CiA 402 fault reset, the loop back to idle, the drives enabled again
    reply, _ = command(session, RID, "reset", {}, timeout=15.0)
    assert reply["accepted"], reply
    assert _wait(lambda: link.bridge.lifecycle is Lifecycle.ACTIVE, 15.0), link.bridge.drive_states()
    assert all(s == "operation enabled" for s in link.bridge.drive_states())
    assert _wait(lambda: get_state(session, RID)[0]["mode"] == "idle", 5.0)
    assert _wait(lambda: svc._drives.shafts.info()["brake"] == 0, 5.0)
    # the robot is back: the loop's torques reach the drives and hold the platform where the brakes caught it
    n0 = link.torque_commands
    z0 = float(svc._drives.shafts.pose[2])
    time.sleep(1.0)
    z1 = float(svc._drives.shafts.pose[2])
    print(f"after the reset: {link.torque_commands - n0} torque commands in 1 s, z {z0:.5f} -> {z1:.5f} m")
    assert link.torque_commands - n0 > 50
    assert abs(z1 - z0) < 1e-3 and abs(z1 - 2.0) < 5e-3  # [m]
    assert get_state(session, RID)[0]["mode"] == "idle"
