"""The control loop closed through CAN: core <-> drive rings <-> CiA 402 bridge <-> drives (docs/drives.md).

- :class:`PlantShafts`: a :class:`~cspr.drives.simdrive.ShaftModel` over the C plant (``_core.plant_new``), the same
  plant the direct simulation uses (elastic unilateral cables, winches with friction, encoders). All shafts are in
  one plant (the cables are coupled through the platform): at each SYNC the first drive to sample advances the
  plant to the SYNC's time with the torques the drives applied since the previous one; the brakes hold the motors
  while any drive is not in operation enabled.
- :class:`DriveLink`: per CAN cycle (the bridge's ``on_measurement``, in its cyclic thread) it pushes the cycle's
  motor angles [rad] and speeds [rad/s] and fault bits into the core's measurement ring and pops the newest torque
  command [N m] for the RPDOs of the same cycle. The control loop (2 kHz) runs between CAN cycles on the newest
  sample, extrapolated by its velocity to the tick (first-order hold, ``_core.drive_ring_set_extrapolation``);
  the ring's staleness limit is set from the bridge's own missing-TPDO budget.

Units: the core's q is the motor angle [rad] and its torque the motor torque [N m], as are the drives' position
and torque (the bridge scales counts <-> rad and per mille <-> N m from ``[drives.scaling]``), so the link does
not convert. Sign: positive torque winds cable in (the core's and the plant's convention); a real drive's
polarity (0x607E) is set to match at commissioning.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable, Sequence

import numpy as np

from cspr import _core
from cspr.drives.bridge import DriveBridge, DriveFault, FaultReason, Lifecycle, Measurement
from cspr.drives.config import DrivesConfig
from cspr.drives.simdrive import SimulatedDrives

log = logging.getLogger(__name__)

#: the core's drive fault bits (cspr/drive_io.h)
CORE_FAULT_DRIVE = 2
CORE_FAULT_COMM = 4
_DRIVE_SIDE = FaultReason.DRIVE_FAULT | FaultReason.EMCY
_COMM_SIDE = FaultReason.HEARTBEAT_LOST | FaultReason.NMT_STATE | FaultReason.TPDO_MISSING | FaultReason.BUS_ERROR


def core_fault_bits(fault_bits: Sequence[int]) -> int:
    """The core's drive fault bits from the bridge's per-drive :class:`FaultReason` bits."""
    out = 0
    for b in fault_bits:
        if b & _DRIVE_SIDE:
            out |= CORE_FAULT_DRIVE
        if b & _COMM_SIDE:
            out |= CORE_FAULT_COMM
    return out


class PlantShafts:
    """The C plant as the shafts of simulated drives (a ShaftModel; thread-safe: one lock, the buses' SYNC
    handlers call it from their threads).

    Args:
        plant_model: the plant's model dict (``cspr.simulation.model_dict`` / ``apply_mismatch``).
        x0: start pose [m, rad]; the plant starts at rest in static equilibrium there, brakes engaged.
        max_dt_s: integration step bound [s] (the direct simulation's control period, 0.5 ms).
        max_span_s: longest span advanced at once [s]: a stalled thread must not launch the platform; the
            physics then loses that time (counted in ``lost_s``).
        record: keep (time [s], pose) after every advance, for tracking figures.
        clock: the simulated world's time [s]; None: the SYNC's wall time. :class:`SimulatedCan` passes the control
            loop's clock (its ticks x period, ``_core.drive_ring_ticks``): a VM that holds the loop thread up for
            tens of ms then holds the plant up too, as the in-C plant (stepped in the loop's write) is; on wall time
            the plant coasted on the old torques while the loop's path stood still, and the error it found on
            waking (speed x stall: 25 mm for 50 ms at 0.5 m/s) stopped Table I on td_failure (docs/drives.md).
        min_sync_gap_s: SYNCs closer than this [s] (wall) are the same cycle on another bus: no second advance.
    """

    def __init__(
        self,
        plant_model: dict,
        x0: Sequence[float],
        *,
        n_substeps: int = 1,
        max_dt_s: float = 5e-4,
        max_span_s: float = 0.02,
        record: bool = False,
        clock: Callable[[], float] | None = None,
        min_sync_gap_s: float = 1e-4,
    ) -> None:
        self.m = int(plant_model["m"])
        self._clock = clock
        self.min_sync_gap_s = min_sync_gap_s
        self._plant = _core.plant_new(plant_model, list(x0), n_substeps)
        self.max_dt_s = max_dt_s
        self.max_span_s = max_span_s
        self.torque = np.zeros(self.m)  # applied motor torques [N m]
        self.q = np.zeros(self.m)  # encoder angles [rad]
        self.qd = np.zeros(self.m)  # motor speeds [rad/s]
        self.tension = np.zeros(self.m)  # cable tensions [N]
        self.pose = np.zeros(6)  # platform pose [m, rad]
        #: the pose [m, rad] and its rate over the last advance [m/s, rad/s], one buffer (drive_ring_push's pose)
        self.pose_and_rate = np.zeros(12)
        self._held = [True] * self.m  # drive not in operation enabled: its brake holds
        self._lock = threading.Lock()
        self._t: float | None = None  # the plant's time [s] (on the clock)
        self._t_sync = 0.0  # wall time of the SYNC that last advanced it [s]
        self.lost_s = 0.0
        self.steps = 0
        self.record = record
        self.history_t: list[float] = []
        self.history_pose: list[np.ndarray] = []
        _core.plant_step(self._plant, self.torque, 0.0, max_dt_s, 1, self.q, self.qd, self.tension, self.pose)
        self.pose_and_rate[:6] = self.pose

    @property
    def time_s(self) -> float:
        """The plant's time [s] on its clock (that of the last SYNC that advanced it; 0 before the first)."""
        return 0.0 if self._t is None else self._t

    def hold(self, cable: int, held: bool) -> None:
        """The drive of ``cable`` is (not) in operation enabled: its holding brake is closed (open)."""
        self._held[cable] = held

    def sample(self, cable: int, torque_Nm: float, t_s: float) -> tuple[float, float]:
        with self._lock:
            now = t_s if self._clock is None else self._clock()
            if self._t is None:
                self._t, self._t_sync = now, t_s
            elif t_s - self._t_sync >= self.min_sync_gap_s:  # else the other bus's SYNC of the same cycle
                self._t_sync = t_s
                span = now - self._t
                if span > self.max_span_s:
                    self.lost_s += span - self.max_span_s
                    span = self.max_span_s
                if span > 0.0:  # on the loop's clock: nothing passed while the loop was held up
                    brake = int(any(self._held))
                    self.steps += _core.plant_step(
                        self._plant, self.torque, span, self.max_dt_s, brake, self.q, self.qd, self.tension, self.pose
                    )
                    pr = self.pose_and_rate
                    pr[6:] = (self.pose - pr[:6]) / span
                    pr[:6] = self.pose
                    self._t = now
                    if self.record:
                        self.history_t.append(now)
                        self.history_pose.append(self.pose.copy())
            self.torque[cable] = torque_Nm
            return float(self.q[cable]), float(self.qd[cable])

    def info(self) -> dict:
        return {**_core.plant_info(self._plant), "lost_s": self.lost_s, "steps": self.steps}


class DriveLink:
    """The bridge's two ends wired to the core's drive rings (see the module doc).

    Args:
        config: the drives (``[drives]``).
        control_rate_hz: the core's loop rate [Hz] (the staleness limit is computed from it).
        tensions: simulated load cells (``PlantShafts.tension``) passed with every sample, or None (real drives).
        on_fault: called with each :class:`DriveFault` (from the bridge's threads).
        first_order_hold: between samples the loop reads q + qd * (ticks since the sample) / control_rate_hz
            (else the sample as it is, a zero-order hold).
        sample_age_s: the age of a cycle's sample when it is pushed [s]; default: ``time.monotonic()`` minus the
            SYNC's time (real drives sample at SYNC). The sample is pushed extrapolated by it (q + qd age), so the
            loop reads it as of the tick it arrives on: the TPDO window and the thread's latency (1.5 ms median,
            5 ms p99 here at 250 Hz) are not a delay in the loop. Clamped to [0, one CAN period].
        poses: a simulation's pose and pose rate (``PlantShafts.pose_and_rate``, 12 values) pushed with every
            sample (extrapolated by the same age): the loop's tracking error and its supervisor's position check
            then work as on the in-C plant; None: real drives measure no pose.
    """

    def __init__(
        self,
        config: DrivesConfig,
        control_rate_hz: float,
        *,
        tensions: np.ndarray | None = None,
        on_fault: Callable[[DriveFault], None] | None = None,
        bridge_factory: Callable[..., DriveBridge] = DriveBridge,
        first_order_hold: bool = True,
        sample_age_s: Callable[[Measurement], float] | None = None,
        poses: np.ndarray | None = None,
    ) -> None:
        self.config = config
        self.m = config.m
        # the core tolerates as many stale ticks as the bridge tolerates incomplete cycles (its own TPDO budget),
        # never fewer than one CAN period's worth (a fresh sample every control_rate / cycle_hz ticks)
        budget_s = max(config.missing_tpdo_limit, 1) / config.cycle_hz
        self.max_stale_ticks = max(math.ceil(control_rate_hz / config.cycle_hz), math.ceil(budget_s * control_rate_hz))
        self.ring = _core.drive_ring_new(self.m, self.max_stale_ticks)
        # between CAN samples the control loop sees q + qd * (time since the sample): a zero-order hold of a 500 Hz
        # sample costs the 2 kHz loop ten times its tracking (Table I: 3.1 mm peak instead of 0.3 mm, docs/drives.md)
        self.first_order_hold = first_order_hold
        if first_order_hold:
            # over at most 2 CAN periods: a loop catching up after a stall runs its ticks closer than 1 / rate
            per_cycle = math.ceil(control_rate_hz / config.cycle_hz)
            _core.drive_ring_set_extrapolation(self.ring, 1.0 / control_rate_hz, 2 * per_cycle)
        #: wait between pushing a sample and popping the command [s]: 1.2 control ticks, at most a quarter of the
        #: CAN period left after the TPDO window
        self.command_wait_s = min(1.2 / control_rate_hz, 0.25 * (1.0 - config.tpdo_window) / config.cycle_hz)
        self._tensions = tensions
        self._poses = poses
        self._pose_out = np.zeros(12)
        self._sample_age_s = sample_age_s or (lambda meas: time.monotonic() - meas.time_s)
        self._max_age_s = 1.0 / config.cycle_hz
        self.age_max_s = 0.0  # the oldest sample pushed, before the clamp [s]
        self._on_fault = on_fault
        self._q = np.zeros(self.m)
        self._qd = np.zeros(self.m)
        self._cmd = np.zeros(self.m)
        self.last_torques = np.zeros(self.m)  # the newest torque command [N m]
        self.torque_commands = 0  # torque commands popped (not brakes)
        self.brake_commands = 0
        self.pushes = 0
        self.incomplete_skipped = 0  # incomplete cycles not pushed
        self.incomplete_pushed = 0  # incomplete cycles pushed (the missing drives extrapolated)
        self._period_s = 1.0 / config.cycle_hz
        self._max_behind = float(max(config.missing_tpdo_limit, 1))
        self.last_faults = 0  # the core's fault bits of the last sample pushed
        self.ring_full = 0
        self.bridge = bridge_factory(config, on_measurement=self._on_measurement, on_fault=self._fault)

    # ---- the cyclic thread's side (real-time path: no blocking) --------------------------------------------
    def _on_measurement(self, meas: Measurement) -> None:
        faults = core_fault_bits(meas.fault_bits)
        if self.bridge.lifecycle is Lifecycle.ERROR and not faults:
            faults = CORE_FAULT_COMM  # the bridge stopped the drives: never let the core command them
        # every cycle is pushed, as of now: the sample was taken at SYNC and the loop reads it from the tick it
        # arrives on, so each drive's angle is extrapolated by its speed over the sample's age; in an incomplete
        # cycle a drive whose TPDO is missing holds the value of an older cycle, extrapolated over that much more
        # (the bridge stops after missing_tpdo_limit cycles of it). Skipping incomplete cycles instead starved the
        # loop whenever one drive or another was late in turn (3 % of cycles here): the ring went stale although
        # every drive was within the bridge's budget.
        if meas.complete or faults or meas.sample_cycle:
            age = self._sample_age_s(meas)
            self.age_max_s = max(self.age_max_s, age)
            age = min(max(age, 0.0), self._max_age_s)
            self._qd[:] = meas.velocity_rad_s
            self._q[:] = meas.angle_rad
            if meas.complete or not meas.sample_cycle:
                self._q += self._qd * age
            else:
                self.incomplete_pushed += 1
                behind = meas.cycle - np.asarray(meas.sample_cycle, dtype=float)  # [cycles]
                self._q += self._qd * (age + np.clip(behind, 0.0, self._max_behind) * self._period_s)
            pose = None
            if self._poses is not None:
                pose = self._pose_out
                pose[:] = self._poses
                pose[:6] += pose[6:] * age
            ok = _core.drive_ring_push(
                self.ring, meas.cycle, int(meas.time_s * 1e9), self._q, self._qd, self._tensions, faults, pose
            )
            self.last_faults = faults
            self.pushes += 1
            self.ring_full += 0 if ok else 1
        else:
            self.incomplete_skipped += 1  # a measurement without per-drive cycles (an older bridge)
        # give the control loop one tick (and a bit) to compute on this sample, so the RPDOs of this cycle carry
        # the torque of this cycle's measurement (else a whole CAN period more of delay)
        time.sleep(self.command_wait_s)
        got = _core.drive_ring_pop(self.ring, self._cmd)
        if got == 0:
            self.last_torques[:] = self._cmd
            self.torque_commands += 1
            self.bridge.set_torques(self._cmd.tolist())
        elif got == 1:
            # the core brakes (e-stop, or its own stop on a drive fault): power off, brakes closed
            self.brake_commands += 1
            self.bridge.request_disable()

    def _fault(self, fault: DriveFault) -> None:
        if self._on_fault is not None:
            self._on_fault(fault)

    # ---- the operator's side --------------------------------------------------------------------------------
    def start(self) -> None:
        """Boot and configure the drives (CONFIGURED: measurements flow into the ring, power off)."""
        self.bridge.start()

    def enable(self, timeout_s: float = 10.0) -> None:
        """Wait for the core's first torque command since now, then walk the drives to operation enabled with
        it as the holding torques (the platform hangs on them when the brakes open)."""
        n0 = self.torque_commands
        deadline = time.monotonic() + timeout_s
        while self.torque_commands <= n0 + 1:
            if time.monotonic() > deadline:
                raise RuntimeError(f"no torque command from the control loop within {timeout_s} s")
            time.sleep(0.005)
        self.bridge.enable(self.last_torques.tolist())

    def reset(self, timeout_s: float | None = None) -> None:
        """Fault reset through the CiA 402 states (ERROR -> CONFIGURED); no-op unless the bridge is in ERROR."""
        if self.bridge.lifecycle is Lifecycle.ERROR:
            self.bridge.reset_fault(timeout_s)
            # the core must not read a sample taken before the reset (with its fault bits) after its own reset
            n0 = self.pushes
            deadline = time.monotonic() + (5.0 if timeout_s is None else timeout_s)
            while not (self.pushes > n0 + 1 and self.last_faults == 0):
                if time.monotonic() > deadline:
                    raise RuntimeError(f"no clean drive sample after the fault reset (fault bits {self.last_faults})")
                time.sleep(0.002)

    def stop(self) -> None:
        self.bridge.stop()

    def figures(self) -> dict:
        fig = self.bridge.figures()
        fig.update(
            {
                "ring": _core.drive_ring_info(self.ring),
                "max_stale_ticks": self.max_stale_ticks,
                "torque_commands": self.torque_commands,
                "brake_commands": self.brake_commands,
                "incomplete_cycles_skipped": self.incomplete_skipped,
                "incomplete_cycles_pushed": self.incomplete_pushed,
                "sample_age_max_ms": round(1e3 * self.age_max_s, 2),
            }
        )
        return fig


class SimulatedCan:
    """Simulated drives moved by the C plant, on ``virtual`` buses, behind a :class:`DriveLink` (one process)."""

    def __init__(
        self,
        config: DrivesConfig,
        plant_model: dict,
        x0: Sequence[float],
        control_rate_hz: float,
        *,
        prefix: str = "cspr-sim",
        n_substeps: int = 1,
        record: bool = False,
        on_fault: Callable[[DriveFault], None] | None = None,
    ) -> None:
        self.config = config.simulated(prefix)
        self._ring: object = None
        self.control_rate_hz = control_rate_hz
        self.shafts = PlantShafts(
            plant_model,
            x0,
            n_substeps=n_substeps,
            record=record,
            clock=self.loop_time_s,
            min_sync_gap_s=0.5 / self.config.cycle_hz,
        )
        self.drives = SimulatedDrives(self.config, self.shafts)
        self.link = DriveLink(
            self.config,
            control_rate_hz,
            tensions=self.shafts.tension,
            on_fault=on_fault,
            # on the loop's clock: the sample is as old as the loop's ticks since the SYNC that advanced the plant
            sample_age_s=lambda meas: self.loop_time_s() - self.shafts.time_s,
            poses=self.shafts.pose_and_rate,
        )
        self._ring = self.link.ring

    def loop_time_s(self) -> float:
        """The control loop's clock [s]: the ticks it has run on the ring x its period (the simulated world's time:
        it stands still while the loop is held up)."""
        return 0.0 if self._ring is None else _core.drive_ring_ticks(self._ring) / self.control_rate_hz

    @property
    def ring(self) -> object:
        return self.link.ring

    def start(self) -> None:
        self.drives.start()
        try:
            self.link.start()
        except BaseException:
            self.drives.stop()
            raise

    def stop(self) -> None:
        self.link.stop()
        self.drives.stop()

    def figures(self) -> dict:
        return {**self.link.figures(), "plant": self.shafts.info()}
