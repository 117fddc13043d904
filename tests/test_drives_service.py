"""The control service on simulated CAN drives (``cspr core --drives simulated-can``), in this process on a real
Zenoh session on loopback: the loop holds the platform through the CAN bridge; a drive fault stops the robot with
a fault event naming the drive and the reason; the operator's ``reset`` resets the drives through the CiA 402
states and the robot is back (drives enabled, mode idle, the platform held on the loop's torques). Motions in real
time through simulated CAN are in tests/test_simulate_cli.py (a short one; see docs/drives.md for longer ones).

Eased for a loaded 2-core machine like tests/test_drives_loop.py (250 Hz CAN, 0.4 s of incomplete cycles).
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Iterator

import numpy as np
import pytest
from cspr.bus import contract
from cspr.bus.zenoh_config import BusConfig
from cspr.core_service import ControlService, ServiceOptions
from cspr.drives.bridge import Lifecycle
from cspr.drives.config import DrivesConfig, load_drives_config
from cspr.drives.rt import CAN_THREAD_PREFIXES
from cspr.robot import Robot
from net_helpers import wait_until_true
from zenoh_procs import Collector, ServiceProc, client, command, endpoint, free_port, get_state

RID = "t-drives"


_wait = wait_until_true  # tests/net_helpers.py


def _service(port: int) -> ControlService:
    """The control service on simulated CAN (eased timing, see the module doc), not started."""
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
    bus = BusConfig(mode="peer", listen=(endpoint(port),), connect=())
    return ControlService(robot, bus, ServiceOptions(robot_id=RID, drives="simulated-can", drives_config=cfg))


@pytest.fixture
def service() -> Iterator[tuple[ControlService, object, Collector]]:
    port = free_port()
    svc = _service(port)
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


def _placement(tid: int) -> tuple[int, int, set[int]]:
    """(policy, SCHED_FIFO priority, CPUs) of a thread of this process."""
    return os.sched_getscheduler(tid), os.sched_getparam(tid).sched_priority, os.sched_getaffinity(tid)


def test_every_python_thread_on_one_cpu_under_the_can_threads_and_restored_at_stop() -> None:
    """With CAN drives the service puts every Python thread of its process (they share the GIL the CAN threads
    wait for) on one CPU, the CAN path's at SCHED_FIFO [drives] rt_priority and the others (pump, recorder, link
    watch, Zenoh's callback thread, this test's own thread) under it; at stop they get back what they had, so a
    service started inside another program leaves none of its threads real-time."""
    if not hasattr(os, "sched_setaffinity"):
        pytest.skip("no thread affinity on this platform")
    me = threading.get_native_id()
    before = _placement(me)
    svc = _service(free_port())
    svc.start()
    try:
        report = svc._gil_threads.report
        print(f"\npython threads: {report}")
        cpu = report["cpu"]
        assert cpu == max(before[2])  # "auto": the highest-numbered CPU this thread may use
        if report["can_fifo"] == 0:
            pytest.skip("SCHED_FIFO refused here (no CAP_SYS_NICE): the placement is a logged warning")
        assert report["can_fifo"] == 40 and report["others_fifo"] == 30, report
        names = {}
        for t in threading.enumerate():
            if t.native_id and t.is_alive():
                names[t.name] = _placement(t.native_id)
        can = {n: p for n, p in names.items() if n.startswith(CAN_THREAD_PREFIXES)}
        others = {n: p for n, p in names.items() if not n.startswith(CAN_THREAD_PREFIXES)}
        assert any(n.startswith("cspr-can-cycle") for n in can) and any(n.startswith("Notifier") for n in can)
        assert any(n.startswith("cspr-pump") for n in others), sorted(others)
        for n, (policy, prio, cpus) in can.items():
            assert (policy, prio, cpus) == (os.SCHED_FIFO, 40, {cpu}), n
        for n, (policy, prio, cpus) in others.items():
            assert (policy, prio, cpus) == (os.SCHED_FIFO, 30, {cpu}), n
        assert svc.drive_link.figures()["threads_cpu"] == cpu
    finally:
        svc.stop()
    assert _placement(me) == before  # this test's thread is back to normal scheduling on all its CPUs


def test_motion_through_simulated_can_in_a_cspr_core_process() -> None:
    """A real ``cspr core --drives simulated-can`` process runs a pick-and-place-like motion (up, across, down, 0.2
    m/s, 1.1 m of path) through the real-time loop, the CAN bridge and the simulated drives to its end, with the
    tracking error reported in the telemetry (the simulated plant's pose rides with the CAN samples).

    Robust by design on a loaded 2-core machine, not by sleeps: the simulated plant runs on the loop's clock (a
    stalled loop stalls the simulated world with it), the loop runs SCHED_FIFO and every Python thread of the
    process (the bridge, the 8 simulated drives, their threads, the service's pump and Zenoh's callback thread
    share one GIL) runs SCHED_FIFO on one CPU (granted to root here; refused elsewhere with a warning); the bus
    runs at 250 Hz with 50 incomplete cycles allowed (0.2 s) and the telemetry at 25 Hz (docs/drives.md, "The
    GIL on one CPU": spread over both cores at normal priority, 89-98 % complete cycles and stalls of up to
    42 ms here; this test failed about one run in three at load averages of 5-10)."""
    rid = "t-can-motion"
    port = free_port()
    proc = ServiceProc(
        rid,
        port,
        extra=(
            *("--drives", "simulated-can", "--can-hz", "250", "--can-missing-limit", "50", "--fifo-priority", "60"),
            *("--telemetry-hz", "25"),  # less Python work under the one GIL the CAN threads need
        ),
    )
    proc.start()
    session = client(port)
    tel = Collector()
    sub = None
    try:
        proc.wait_alive(session, timeout=90.0)
        sub = session.declare_subscriber(contract.key_telemetry(rid), tel)
        assert _wait(lambda: get_state(session, rid)[0]["mode"] == "idle", 20.0), proc.log()
        path = [[0.0, 0.0, 2.3, 0.0, 0.0, 0.0], [0.4, 0.3, 2.3, 0.0, 0.0, 0.0], [0.4, 0.3, 2.0, 0.0, 0.0, 0.0]]
        limits = {"v_max_lin": 0.2, "a_max_lin": 0.5}  # [m/s, m/s^2]: a 50 ms stall is 10 mm at full speed
        reply, _ = command(session, rid, "load", {"waypoints": path, "limits": limits}, timeout=10.0)
        assert reply["accepted"], reply
        reply, _ = command(session, rid, "start", {}, timeout=10.0)
        assert reply["accepted"], reply

        def done() -> bool:
            st = get_state(session, rid)[0]
            return st["last_motion"] is not None and st["mode"] in ("idle", "faulted", "estopped")

        assert _wait(done, 90.0), proc.log()
        state = get_state(session, rid)[0]
        moving = [m for m in tel.messages() if m["motion_id"] == state["last_motion"]["id"] and m["mode"] == "running"]
        err = np.array([m["tracking_error"]["position_mm"] for m in moving])
        final = np.array(tel.last()["pose"]["actual"][:3])
        print(
            f"\ncspr core --drives simulated-can: outcome {state['last_motion']['outcome']}, "
            f"{len(moving)} telemetry samples in motion, tracking error max {err.max():.3f} mm "
            f"rms {np.sqrt(np.mean(err**2)):.3f} mm, final pose {final.round(4).tolist()}, "
            f"loop overruns {tel.last()['loop']['overruns']}"
        )
        assert state["last_motion"]["outcome"] == "completed", (state["stop_reasons"], proc.errors())
        assert state["stop_reasons"] == [], state
        assert len(moving) > 50 and err.max() > 0.0  # reported: the drives' samples carry the plant's pose
        assert err.max() < 20.0  # [mm]; the supervisor's own limit is 50 mm
        assert np.linalg.norm(final - np.array(path[-1][:3])) < 5e-3  # [m]: it got there
    finally:
        if sub is not None:
            sub.undeclare()
        session.close()
        proc.close()
