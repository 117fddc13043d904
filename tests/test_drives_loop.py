"""The control loop closed through CAN (issue #13 phase 2): the C core's simulation on the drive rings, the
DriveLink, the CiA 402 bridge on python-can ``virtual`` buses, simulated drives whose shafts are the C plant.

Real time in one process on a loaded 2-core machine: 250 Hz CAN, a 0.4 s budget of incomplete cycles (100 in a
row) and a 1 s heartbeat timeout, so that a VM stall does not pass for a fault; the faults injected here are
permanent ones and must each end in the core's ``drive_fault`` stop with the drive named by the bridge.
"""

from __future__ import annotations

import threading
import time
import uuid
from collections.abc import Iterator

import numpy as np
import pytest
from cspr import _core
from cspr.drives.bridge import DriveFault, FaultReason, Lifecycle
from cspr.drives.config import DrivesConfig, load_drives_config
from cspr.drives.link import CORE_FAULT_COMM, CORE_FAULT_DRIVE, PlantShafts, SimulatedCan, core_fault_bits
from cspr.robot import Robot
from cspr.simulation import STOP_REASONS, TABLE1_WAYPOINTS_DEG, Simulator, waypoints_from_degrees
from net_helpers import wait_until_true

DRIVE_FAULT_STOP = next(bit for bit, name in STOP_REASONS.items() if name == "drive_fault")


_wait = wait_until_true  # tests/net_helpers.py


class Loop:
    """A Simulator holding the platform at rest through simulated CAN (rt_run in a thread for run_s)."""

    def __init__(self, run_s: float) -> None:
        robot = Robot.load("cogiro")
        base = load_drives_config(robot.source_path)
        self.config = DrivesConfig.model_validate(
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
        home = waypoints_from_degrees([(0, 0, 2, 0, 0, 0)])
        self.sim = Simulator(robot, home)
        self.faults: list[DriveFault] = []
        self.can = SimulatedCan(
            self.config,
            self.sim.plant_model,
            home[0].tolist(),
            self.sim.config.rate_hz,
            prefix=f"l{uuid.uuid4().hex[:8]}",
            record=True,
            on_fault=self.faults.append,
        )
        self.sim.attach_drives(self.can.ring)
        self.run_s = run_s
        self.result: object = None
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        self.result = self.sim.run(log_every=20, hold_s=0.0, max_s=self.run_s, realtime=True)

    def start(self) -> None:
        self.can.start()
        self._thread.start()
        self.can.link.enable(timeout_s=10.0)

    def stop_reasons(self) -> int:
        return int(self.sim.state()["stop_reasons"])

    def join(self) -> None:
        self._thread.join(timeout=self.run_s + 30.0)

    def close(self) -> None:
        self.join()
        self.can.stop()


@pytest.fixture
def loop() -> Iterator[Loop]:
    lp = Loop(run_s=6.0)
    lp.start()
    yield lp
    lp.close()


def test_fault_bits_map_to_the_cores() -> None:
    assert core_fault_bits([0] * 8) == 0
    assert core_fault_bits([0, int(FaultReason.EMCY), 0]) == CORE_FAULT_DRIVE
    assert core_fault_bits([int(FaultReason.HEARTBEAT_LOST)]) == CORE_FAULT_COMM
    assert core_fault_bits([int(FaultReason.DRIVE_FAULT), int(FaultReason.TPDO_MISSING)]) == (
        CORE_FAULT_DRIVE | CORE_FAULT_COMM
    )


def test_plant_shafts_hold_and_fall() -> None:
    """The plant binding: at rest in equilibrium the held torques keep it still; with zero torque and the brakes
    open the platform falls (the motors pay out cable); with the brakes closed it does not move."""
    robot = Robot.load("cogiro")
    home = waypoints_from_degrees([(0, 0, 2, 0, 0, 0)])
    sim = Simulator(robot, home)
    plant = _core.plant_new(sim.plant_model, home[0].tolist(), 1)
    m = robot.m
    q, qd, t, pose = np.zeros(m), np.zeros(m), np.zeros(m), np.zeros(6)
    _core.plant_step(plant, np.zeros(m), 0.0, 5e-4, 1, q, qd, t, pose)
    z0 = pose[2]
    assert abs(z0 - home[0][2]) < 1e-6 and t.min() > 0.0
    r = np.asarray(sim.plant_model["r"])
    hold = r * t  # Gamma = r t: the motor torques that balance the tensions [N m]
    _core.plant_step(plant, hold, 0.5, 5e-4, 0, q, qd, t, pose)
    assert abs(pose[2] - z0) < 2e-3  # friction and the quantised encoders aside, it holds [m]
    _core.plant_step(plant, np.zeros(m), 0.5, 5e-4, 1, q, qd, t, pose)
    z_braked = pose[2]
    assert abs(z_braked - z0) < 5e-3
    steps = _core.plant_step(plant, np.zeros(m), 0.3, 5e-4, 0, q, qd, t, pose)
    assert steps == 600
    assert pose[2] < z_braked - 0.05  # no torque, no brake: it falls [m]
    with pytest.raises(_core.CoreError):
        _core.plant_step(plant, np.full(m, np.nan), 0.1, 5e-4, 0, q, qd, t, pose)


def test_loop_holds_the_platform_through_can(loop: Loop) -> None:
    """core -> ring -> bridge -> drives -> plant -> encoders -> bridge -> ring -> core: the platform hangs on
    the controller's torques (drives enabled, brakes open) and stays at the start pose."""
    assert loop.can.link.bridge.lifecycle is Lifecycle.ACTIVE
    time.sleep(2.0)
    sh = loop.can.shafts
    assert sh.info()["brake"] == 0  # every drive in operation enabled: brakes open
    assert loop.can.link.torque_commands > 100
    stops = loop.stop_reasons()
    poses = np.asarray(sh.history_pose[-50:])
    drift_mm = 1e3 * np.abs(poses[:, :3] - np.array([0.0, 0.0, 2.0])).max()
    fig = loop.can.figures()
    print(
        f"\nhold through CAN at {loop.config.cycle_hz:g} Hz: drift {drift_mm:.3f} mm, stop reasons {stops}, "
        f"complete cycles {fig['complete_cycles_pct']} %, plant time lost to stalls {sh.lost_s:.3f} s, "
        f"ring {fig['ring']}"
    )
    assert drift_mm < 20.0
    if stops == 0:
        assert drift_mm < 5.0


@pytest.mark.parametrize("fault", ["drive_fault", "heartbeat", "missing_tpdo"])
def test_drive_faults_stop_the_robot(loop: Loop, fault: str) -> None:
    """Each fault of drive 2 ends in the core's drive_fault stop (brakes), the bridge names the drive and the
    reason; the fault reset through the CiA 402 states brings the drives back to enabled."""
    assert loop.can.link.bridge.lifecycle is Lifecycle.ACTIVE
    drive = loop.can.drives.drive(2)
    want = {
        "drive_fault": FaultReason.EMCY | FaultReason.DRIVE_FAULT,
        "heartbeat": FaultReason.HEARTBEAT_LOST,
        "missing_tpdo": FaultReason.TPDO_MISSING,
    }[fault]
    if fault == "drive_fault":
        drive.inject_fault(0x2310)
    elif fault == "heartbeat":
        drive.stop_heartbeat()
    else:
        drive.mute_tpdo = True
    assert _wait(lambda: loop.stop_reasons() & DRIVE_FAULT_STOP, 10.0), loop.faults
    assert _wait(lambda: any(f.cable == 2 and f.reason & want for f in loop.faults), 5.0), loop.faults
    first = next(f for f in loop.faults if f.cable == 2)
    assert "cable 2" in str(first) and first.node_id == 3
    assert loop.can.link.bridge.lifecycle is Lifecycle.ERROR
    assert _wait(lambda: loop.can.link.brake_commands > 0, 5.0)  # the core brakes
    # the operator's reset: the drive's fault cleared first (a real drive: the cause removed)
    if fault == "heartbeat":
        drive.node.nmt.start_heartbeat(loop.config.heartbeat_producer_ms)
    drive.mute_tpdo = False
    loop.can.link.reset(timeout_s=10.0)
    assert loop.can.link.bridge.lifecycle is Lifecycle.CONFIGURED
    assert loop.can.drives.drive(2).state.value == "switch on disabled"
    bridge = loop.can.link.bridge
    assert _wait(lambda: (m := bridge.latest()) is not None and not any(m.fault_bits), 3.0)
    # the simulation's core stays stopped (it has no reset verb): the control service's reset, which also
    # enables the drives again, is in tests/test_drives_service.py


# --- Table I with the CAN timing, deterministic ---------------------------------------------------------------


def run_can_timing(
    robot: Robot, waypoints: np.ndarray, cycle_hz: float, *, first_order_hold: bool = True, delay: bool = True
) -> tuple[np.ndarray, dict, dict]:
    """The C simulation on the drive rings, the C plant as the drives' shafts, in lockstep with the CAN cycle's
    timing but without frames (no real time, so no VM stall in the figures): at SYNC k the drives sample the
    shafts and the sample goes into the ring; one control tick later the newest command is popped and sent, and
    the drives apply it from SYNC k+1 on; the loop runs 2000 / cycle_hz ticks per cycle. Returns the
    platform's position error |p_d - p| at each SYNC [mm], the simulation's state and the plant's info.
    At 2 kHz with ``delay=False`` (the command applied at once) this is the direct simulation, step for step."""
    sim = Simulator(robot, waypoints)
    m = robot.m
    shafts = PlantShafts(sim.plant_model, waypoints[0].tolist())
    for c in range(m):
        shafts.hold(c, False)
    ring = _core.drive_ring_new(m, 1000)
    ticks = round(sim.config.rate_hz / cycle_hz)
    if first_order_hold:
        _core.drive_ring_set_extrapolation(ring, 1.0 / sim.config.rate_hz, 2 * ticks)
    sim.attach_drives(ring)
    period = 1.0 / cycle_hz
    ticks = round(sim.config.rate_hz / cycle_hz)
    n_cycles = int((sim.duration_s + 1.0) * cycle_hz)
    row = np.zeros((1, _core.SIM_SAMPLE_DOUBLES))
    none = np.zeros((0, _core.SIM_SAMPLE_DOUBLES))
    x_col = next(off for name, off, _ in _core.sim_fields() if name == "x_d")
    cmd = np.zeros(m)
    # the holding torques at the start: r t of the plant's equilibrium tensions
    applied = np.asarray(sim.plant_model["r"]) * shafts.tension
    latched = applied.copy()
    err = np.zeros(n_cycles)
    sim.start()
    for k in range(n_cycles):
        applied = latched  # SYNC k: the drives apply the target latched in cycle k - 1
        for c in range(m):
            shafts.sample(c, float(applied[c]), k * period)
        pose = shafts.pose.copy()
        _core.drive_ring_push(ring, k + 1, round(k * period * 1e9), shafts.q, shafts.qd, shafts.tension, 0)
        _core.sim_run(sim._sim, 1, 0, 1, row, None)  # the tick that reads this sample
        err[k] = 1e3 * float(np.linalg.norm(row[0, x_col : x_col + 3] - pose[:3]))
        if _core.drive_ring_pop(ring, cmd) == 0:
            latched = cmd.copy()
        if not delay:
            for c in range(m):  # the same instant: re-sample with the new torque (no time passes)
                shafts.sample(c, float(latched[c]), k * period)
        _core.sim_run(sim._sim, ticks - 1, 0, 1, none, None)
    return err, sim.state(), shafts.info()


def test_table1_with_the_can_timing_tracks_like_the_direct_simulation() -> None:
    """Table I (all of it) at 500 Hz CAN timing (sample at SYNC, the command applied at the next SYNC, first-order
    hold between samples) tracks like the direct 2 kHz simulation; a zero-order hold does not."""
    robot = Robot.load("cogiro")
    wp = waypoints_from_degrees(TABLE1_WAYPOINTS_DEG)
    direct = Simulator(robot, wp).run(log_every=4)
    ref, st_ref, _ = run_can_timing(robot, wp, 2000.0, delay=False)  # the direct simulation, measured as below
    d_peak, d_rms = float(ref.max()), float(np.sqrt(np.mean(ref**2)))
    err, st, plant = run_can_timing(robot, wp, 500.0)
    peak, rms = float(err.max()), float(np.sqrt(np.mean(err**2)))
    err0, _, _ = run_can_timing(robot, wp[:3], 500.0, first_order_hold=False)
    print(
        f"\nTable I: direct 2 kHz peak {d_peak:.3f} mm rms {d_rms:.3f} mm (its own summary: "
        f"{direct.summary['tracking_error_max_mm']:.3f} / {direct.summary['tracking_error_rms_mm']:.3f}); "
        f"500 Hz CAN timing, first-order hold: "
        f"peak {peak:.3f} mm rms {rms:.3f} mm (difference {peak - d_peak:+.3f} / {rms - d_rms:+.3f} mm); "
        f"zero-order hold, first 2 segments: peak {err0.max():.3f} mm; slack substeps {plant['slack_events']}"
    )
    assert st["finished"] and st["stop_reasons"] == 0 and st["td_failures"] == 0
    assert direct.summary["finished"] and st_ref["finished"]
    assert peak < 1.5 * d_peak + 0.05 and rms < 1.5 * d_rms + 0.05  # [mm]
    assert err0.max() > 3.0 * peak  # the hold matters: without it the 500 Hz sample costs several times more


def test_ring_carries_the_loops_clock_and_a_pose() -> None:
    """The ring's tick counter is the loop's clock (the simulated plant runs on it), and a pose pushed with a sample
    reaches the loop extrapolated by its rate between samples, like the angles (its tracking error and position
    check then work on simulated CAN)."""
    robot = Robot.load("cogiro")
    home = waypoints_from_degrees([(0, 0, 2, 0, 0, 0)])
    sim = Simulator(robot, home)
    m = robot.m
    plant = _core.plant_new(sim.plant_model, home[0].tolist(), 1)
    q, qd, t, pose = np.zeros(m), np.zeros(m), np.zeros(m), np.zeros(6)
    _core.plant_step(plant, np.zeros(m), 0.0, 5e-4, 1, q, qd, t, pose)
    ring = _core.drive_ring_new(m, 100)
    _core.drive_ring_set_extrapolation(ring, 5e-4, 8)
    sim.attach_drives(ring)
    assert _core.drive_ring_ticks(ring) == 0
    pose_and_rate = np.concatenate([pose, [0.0, 0.0, 0.1, 0.0, 0.0, 0.0]])  # rising at 0.1 m/s
    assert _core.drive_ring_push(ring, 1, 0, q, qd, t, 0, pose_and_rate)
    rows = np.zeros((4, _core.SIM_SAMPLE_DOUBLES))
    sim.start()
    assert _core.sim_run(sim._sim, 4, 10, 1, rows, None)[0] == 4  # a one-pose motion: held at rest
    assert _core.drive_ring_ticks(ring) == 4 and _core.drive_ring_info(ring)["ticks"] == 4
    x_col = next(off for name, off, _ in _core.sim_fields() if name == "x")
    z = rows[:, x_col + 2]
    # tick 0 reads the sample as pushed, then 1, 2, 3 ticks of 0.5 ms at 0.1 m/s later [m]
    assert np.allclose(z - pose[2], 0.1 * 5e-4 * np.arange(4), atol=1e-12), z - pose[2]
    with pytest.raises(ValueError):
        _core.drive_ring_push(ring, 2, 0, q, qd, t, 0, np.zeros(6))  # pose and rate: 12 values
