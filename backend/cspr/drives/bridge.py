"""The CiA 402 bridge: cspr's winch drives over CANopen.

Two halves:

- **non-cyclic, canopen** (:meth:`DriveBridge.start`, :meth:`reset_fault`): NMT boot (reset communication, wait
  for every boot-up), SDO configuration of each drive (heartbeat producer time, PDO mapping, mode of operation,
  scaling), read back and compared; EMCY consumer; NMT start.
- **cyclic, raw python-can frames** in the bridge's own thread: SYNC on every bus, the TPDOs (statusword,
  position, velocity, torque) collected within ``tpdo_window`` of the period, one :class:`Measurement` handed to
  ``on_measurement``, then the RPDOs (controlword, target torque). A receiver thread per bus classifies frames:
  TPDOs of this cycle, late TPDOs, malformed (a TPDO id with a wrong length), unexpected (unknown ids, extended
  ids, remote frames) and bus error frames; all are counted, none but this cycle's TPDOs change anything.

Supervision (checked every cycle): a statusword fault bit, an EMCY, a heartbeat older than
``heartbeat_timeout_ms`` (canopen has no consumer timeout of its own: ``nmt.timestamp`` is polled), a drive no
longer OPERATIONAL, ``missing_tpdo_limit`` incomplete cycles in a row, or a bus error -> lifecycle ERROR with a
:class:`DriveFault` naming the drive and the reason; every enabled drive gets "quick stop" (it decelerates and
brakes, CiA 402 transition 11), then "disable voltage". :meth:`reset_fault` is the operator's fault reset: a
rising edge of controlword bit 7, then the walk back through the CiA 402 states, polled each cycle (no fixed wait,
unlike canopen's ``BaseNode402.reset_from_fault`` and its 0.4 s).

Lifecycle (ros2_control's): UNCONFIGURED -> start() -> CONFIGURED (communicating, measurements flow, power stage
off: controlword "disable voltage") -> enable() -> ACTIVE (operation enabled, torques accepted) -> a fault ->
ERROR -> reset_fault() -> CONFIGURED. stop() from any state.

Thread-safety: every public method may be called from any thread; ``on_measurement`` and ``on_fault`` are called
from the bridge's threads (keep them short: push to a ring, set a flag).
"""

from __future__ import annotations

import dataclasses
import enum
import logging
import os
import threading
import time
from collections.abc import Callable, Sequence

import can
import canopen

from cspr.drives import cia402
from cspr.drives.cia402 import Mode, State
from cspr.drives.config import BusLoad, DrivesConfig, bus_loads, check_bus_load
from cspr.drives.pdo import SYNC_COB_ID, PdoLayout, rpdo_cob_id, tpdo_cob_id
from cspr.drives.rt import can_thread_ids, fifo_can_threads, pin_threads, resolve_cpu

__all__ = [
    "BusCounters",
    "DriveBridge",
    "DriveFault",
    "DrivesStartError",
    "FaultReason",
    "Lifecycle",
    "Measurement",
]

logger = logging.getLogger(__name__)


class Lifecycle(enum.Enum):
    UNCONFIGURED = "unconfigured"
    CONFIGURED = "configured"  # communicating, read only, power stages off
    ACTIVE = "active"  # operation enabled, torque commands accepted
    ERROR = "error"  # a fault stopped the drives; reset_fault() to come back


class FaultReason(enum.IntFlag):
    """Why a drive stopped the robot; also the per-drive ``fault_bits`` of a :class:`Measurement`."""

    DRIVE_FAULT = 0x01  # statusword fault bit (the drive's own fault)
    EMCY = 0x02  # an emergency message
    HEARTBEAT_LOST = 0x04  # no heartbeat within heartbeat_timeout_ms
    NMT_STATE = 0x08  # the drive left OPERATIONAL
    TPDO_MISSING = 0x10  # missing_tpdo_limit incomplete cycles in a row
    BUS_ERROR = 0x20  # an error frame or a failed send on the drive's bus


@dataclasses.dataclass(frozen=True)
class DriveFault:
    """A fault of one drive (node_id 0 and cable -1: the whole bus)."""

    bus: str
    node_id: int
    cable: int
    reason: FaultReason
    detail: str  # in an operator's words, e.g. "EMCY 0x7300 (sensor), error register 0x01"
    time_s: float  # time.monotonic() when detected [s]

    def __str__(self) -> str:
        who = f"drive {self.node_id} on {self.bus} (cable {self.cable})" if self.node_id else f"bus {self.bus}"
        return f"{who}: {self.reason.name}: {self.detail}"


@dataclasses.dataclass(frozen=True)
class Measurement:
    """One CAN cycle's sample of every drive, in cable order."""

    cycle: int  # cycle number since start
    time_s: float  # time.monotonic() of the SYNC [s]
    angle_rad: tuple[float, ...]  # motor shaft angles [rad]
    velocity_rad_s: tuple[float, ...]  # motor shaft velocities [rad/s]
    torque_Nm: tuple[float, ...]  # noqa: N815  # torque actual [N m]
    statusword: tuple[int, ...]
    fault_bits: tuple[int, ...]  # FaultReason bits per drive (0: healthy)
    complete: bool  # every TPDO of every drive arrived in this cycle (else the missing ones hold the last value)
    #: per drive, the cycle whose TPDO carried the position it holds (= cycle when fresh; older when it was missing)
    sample_cycle: tuple[int, ...] = ()


@dataclasses.dataclass
class BusCounters:
    """Cyclic exchange counters of one bus (monotonic since start)."""

    cycles: int = 0
    complete_cycles: int = 0
    missing_tpdos: int = 0  # TPDO frames that did not arrive within the window
    late_tpdos: int = 0  # TPDO frames that arrived outside the window (or twice)
    malformed_frames: int = 0  # a TPDO id with a wrong length
    unexpected_frames: int = 0  # unknown ids, extended ids, remote frames
    error_frames: int = 0
    send_errors: int = 0
    overruns: int = 0  # cycles started later than one period after their deadline
    #: runs of incomplete cycles of a drive: [L - 1] counts the runs that reached L cycles in a row (L = 1..10)
    missing_runs: list[int] = dataclasses.field(default_factory=lambda: [0] * 10)
    max_missing_run: int = 0  # the longest run of incomplete cycles of one drive [cycles]


#: EMCY error codes (CiA 301 / CiA 402) named in an operator's words; others get canopen's generic description.
EMCY_CODES: dict[int, str] = {
    0x2310: "over-current",
    0x3210: "DC link over-voltage",
    0x3220: "DC link under-voltage",
    0x4310: "drive over-temperature",
    0x5441: "safe torque off",
    0x7121: "motor blocked",
    0x7300: "sensor (encoder)",
    0x8130: "heartbeat or life guard error",
    0x8611: "following error",
}


class DrivesStartError(RuntimeError):
    """The drives could not be brought to CONFIGURED (no boot-up, an SDO refused, a mapping read back wrong)."""


#: python-can filters of the CANopen services canopen handles for the bridge (11-bit ids).
_SERVICE_FILTERS: list[dict[str, int | bool]] = [
    {"can_id": 0x000, "can_mask": 0x7FF, "extended": False},  # NMT
    {"can_id": 0x080, "can_mask": 0x780, "extended": False},  # SYNC, EMCY 0x081-0x0FF
    {"can_id": 0x580, "can_mask": 0x780, "extended": False},  # SDO server -> client
    {"can_id": 0x700, "can_mask": 0x780, "extended": False},  # heartbeat / boot-up
]


# CANopen service ids canopen handles on its own bus instance: the raw receiver ignores them without counting.
def _is_service(can_id: int) -> bool:
    return can_id == 0 or 0x080 <= can_id <= 0x0FF or 0x580 <= can_id <= 0x67F or 0x700 <= can_id <= 0x77F


@dataclasses.dataclass
class _Drive:
    bus: int
    node_id: int
    cable: int
    slot: int  # index within its bus
    remote: canopen.RemoteNode
    state: State = State.NOT_READY_TO_SWITCH_ON
    statusword: int = 0
    position: int = 0  # [counts]
    velocity: int = 0  # [counts/s]
    torque: int = 0  # [per mille]
    sampled_cycle: int = 0  # the cycle whose TPDO carried ``position``
    missing_in_row: int = 0
    fault_bits: int = 0


class _Bus:
    def __init__(self, index: int, config: DrivesConfig) -> None:
        self.index = index
        self.cfg = config.bus[index]
        self.name = self.cfg.name
        self.network = canopen.Network()
        self.raw: can.BusABC | None = None
        self.counters = BusCounters()
        self.drives: list[_Drive] = []
        self.tpdo: dict[int, tuple[int, int, PdoLayout]] = {}  # COB-ID -> (slot, channel, layout)
        self.rpdo: list[list[tuple[int, PdoLayout]]] = []  # per slot: (COB-ID, layout)
        self.seen: list[list[bool]] = []  # this cycle: [slot][channel] arrived
        self.n_tpdo = len(config.pdo.tpdo)
        self.missing_frames = 0
        self.done = threading.Event()
        # The window of a cycle opens when the receiver sees the bridge's own SYNC in the bus's frame order (the
        # raw bus receives its own frames): a TPDO queued before it belongs to the previous cycle (late), never to
        # this one, however the threads are scheduled.
        self.expect_cycle = 0  # the cycle whose SYNC was sent
        self.window_cycle = 0  # the cycle whose SYNC the receiver has seen (its window is open until closed)


class DriveBridge:
    """The CiA 402 bridge over every bus of a :class:`DrivesConfig` (see the module doc)."""

    def __init__(
        self,
        config: DrivesConfig,
        *,
        on_measurement: Callable[[Measurement], None] | None = None,
        on_fault: Callable[[DriveFault], None] | None = None,
        enforce_bus_load: bool = True,
        rt_priority: int | None = None,
    ) -> None:
        self.config = config
        #: False only for software buses that have no bit rate (bench/bench_drives.py at 1 kHz): the check is
        #: still computed (``bus_loads``), not enforced.
        self.enforce_bus_load = enforce_bus_load
        #: SCHED_FIFO priority (1-99) of the cyclic and receiver threads; None: the config's ``rt_priority``
        #: (0: normal scheduling).
        self.rt_priority = rt_priority if rt_priority is not None else (config.rt_priority or None)
        self.rt_granted: bool | None = None  # whether the kernel granted it (None: not asked)
        #: the one CPU of the CAN path's threads (``[drives] rt_cpu`` resolved; None: no affinity)
        self.cpu = resolve_cpu(config.rt_cpu)
        self.cpu_granted: bool | None = None
        self.on_measurement = on_measurement
        self.on_fault = on_fault
        self.lifecycle = Lifecycle.UNCONFIGURED
        self.faults: list[DriveFault] = []
        self.bus_loads: list[BusLoad] = []
        self.cycle = 0
        self.cycle_cpu_s = 0.0  # thread CPU time of the cyclic thread, summed [s]
        self.cycle_wall_max_s = 0.0  # longest SYNC -> RPDOs sent [s]
        self._lock = threading.Lock()
        self._buses: list[_Bus] = []
        self._drives: list[_Drive] = []  # in cable order
        self._wanted = State.SWITCH_ON_DISABLED
        self._targets = [0] * config.m  # RPDO target per cable: torque [per mille] (CST) or position [counts] (CSP)
        #: reset_fault() is running: drives in FAULT get controlword bit 7 on odd cycles and 0 on even ones, a
        #: rising edge every 2 cycles until they leave FAULT (a drive still in its fault reaction gets the next).
        self._resetting = False
        self._latest: Measurement | None = None
        self._running = False
        self._threads: list[threading.Thread] = []
        self._cycle_event = threading.Condition()
        sc = config.scaling
        self._rad_per_count = sc.rad_per_count
        self._nm_per_unit = sc.nm_per_unit
        self._max_units = min(32767, round(sc.max_torque_Nm / sc.nm_per_unit))
        self._target = "target_torque" if config.mode == "cst" else "target_position"

    # ---- public API ----------------------------------------------------------------------------------------

    def start(self) -> None:
        """Check the bus load, boot and configure every drive by SDO, start the cyclic exchange: CONFIGURED.

        Raises:
            BusLoadError: the buses cannot carry the configuration (nothing is opened).
            DrivesStartError: a drive did not boot, refused its configuration, or sends no TPDOs.
        """
        self.bus_loads = check_bus_load(self.config) if self.enforce_bus_load else bus_loads(self.config)
        try:
            for k in range(len(self.config.bus)):
                self._buses.append(self._open_bus(k))
            self._drives = sorted((d for b in self._buses for d in b.drives), key=lambda d: d.cable)
            for bus in self._buses:
                self._boot(bus)
                for drive in bus.drives:
                    self._configure(bus, drive)
                self._layouts(bus)
            for bus in self._buses:
                bus.network.nmt.send_command(0x01)  # start remote node (all): PDOs flow
            self._running = True
            for bus in self._buses:
                t = threading.Thread(target=self._receive, args=(bus,), name=f"cspr-can-rx-{bus.name}", daemon=True)
                t.start()
                self._threads.append(t)
            t = threading.Thread(target=self._cycle_loop, name="cspr-can-cycle", daemon=True)
            t.start()
            self._threads.append(t)
            if self.rt_priority:
                self.rt_granted = fifo_can_threads(self.rt_priority)
            if self.cpu is not None:  # one CPU for the CAN path's threads: no GIL hand-over across cores (rt.py)
                self.cpu_granted = pin_threads(can_thread_ids(), self.cpu, "drives")

            def up() -> bool:
                m = self._latest
                now = time.time()
                return (
                    m is not None
                    and m.complete
                    and all(self._heartbeat_ok(d, now) and d.remote.nmt.state == "OPERATIONAL" for d in self._drives)
                )

            if not self._wait(up, self.config.boot_timeout_s):
                states = {f"{d.bus}/{d.node_id}": d.remote.nmt.state for d in self._drives}
                raise DrivesStartError(
                    f"drives not operational with complete CAN cycles within {self.config.boot_timeout_s} s: "
                    f"NMT states {states}, counters {self.counters()}"
                )
            with self._lock:
                if self.lifecycle is Lifecycle.ERROR:  # a bus error during the start
                    raise DrivesStartError(f"drives faulted during start: {'; '.join(map(str, self.faults))}")
                self.lifecycle = Lifecycle.CONFIGURED  # from here on the supervision stops the drives
            logger.info(
                "drives configured: %d drives on %d buses at %g Hz",
                self.config.m,
                len(self._buses),
                self.config.cycle_hz,
            )
        except BaseException:
            self.stop()
            raise

    def enable(self, torques_Nm: Sequence[float] | None = None, timeout_s: float | None = None) -> None:
        """CONFIGURED -> ACTIVE: walk every drive to operation enabled. Set the holding torques first
        (``torques_Nm``): a cable robot's platform hangs on them when the brakes open."""
        if self.lifecycle is not Lifecycle.CONFIGURED:
            raise RuntimeError(f"enable needs lifecycle configured, not {self.lifecycle.value}")
        if torques_Nm is not None:
            self._set(torques_Nm)
        self._wanted = State.OPERATION_ENABLED
        timeout = self.config.enable_timeout_s if timeout_s is None else timeout_s
        enabled = self._all_in(State.OPERATION_ENABLED)
        ok = self._wait(lambda: enabled() or self.lifecycle is Lifecycle.ERROR, timeout)
        with self._lock:
            if ok and self.lifecycle is Lifecycle.CONFIGURED:
                self.lifecycle = Lifecycle.ACTIVE
                return
            self._wanted = State.SWITCH_ON_DISABLED
            faults = "; ".join(map(str, self.faults))
        if faults:
            raise RuntimeError(f"drives not enabled: {faults}")
        states = {d.cable: d.state.value for d in self._drives}
        raise RuntimeError(f"drives not enabled within {timeout} s (state per cable): {states}")

    def request_disable(self) -> None:
        """ACTIVE -> CONFIGURED without waiting (real-time safe: from the cyclic thread's ``on_measurement``):
        disable voltage on every drive from the next RPDOs on, targets 0 (the brakes close)."""
        with self._lock:
            if self.lifecycle is Lifecycle.ACTIVE:
                self.lifecycle = Lifecycle.CONFIGURED
            self._wanted = State.SWITCH_ON_DISABLED
            self._targets = [0] * self.config.m

    def disable(self, timeout_s: float | None = None) -> None:
        """ACTIVE -> CONFIGURED: disable voltage on every drive (brakes applied)."""
        self.request_disable()
        self._wait(
            self._all_in(State.SWITCH_ON_DISABLED), self.config.enable_timeout_s if timeout_s is None else timeout_s
        )

    def set_torques(self, torques_Nm: Sequence[float]) -> None:
        """Motor torque per cable [N m] for the next RPDOs (CST). Ignored unless CONFIGURED (latched for enable)
        or ACTIVE; clamped to the drive's max torque."""
        if self.lifecycle in (Lifecycle.CONFIGURED, Lifecycle.ACTIVE):
            self._set(torques_Nm)

    def set_positions(self, angles_rad: Sequence[float]) -> None:
        """Motor angle per cable [rad] for the next RPDOs (CSP, the documented alternative)."""
        if self.lifecycle in (Lifecycle.CONFIGURED, Lifecycle.ACTIVE):
            self._targets = [round(a / self._rad_per_count) for a in angles_rad]

    def latest(self) -> Measurement | None:
        """The last cycle's measurement (None before the first)."""
        return self._latest

    def reset_fault(self, timeout_s: float | None = None) -> None:
        """The operator's fault reset: ERROR -> CONFIGURED through the CiA 402 states (bit 7 rising edge, then
        switch on disabled). Drives that left OPERATIONAL are started again. Raises RuntimeError if a drive stays
        in fault or silent."""
        if self.lifecycle is not Lifecycle.ERROR:
            raise RuntimeError(f"reset_fault needs lifecycle error, not {self.lifecycle.value}")
        for bus in self._buses:
            bus.network.nmt.send_command(0x01)
        with self._lock:
            self._wanted = State.SWITCH_ON_DISABLED
            self._targets = [0] * self.config.m
            for d in self._drives:
                d.missing_in_row = 0
            self._resetting = True
        timeout = self.config.enable_timeout_s if timeout_s is None else timeout_s

        def healthy() -> bool:
            now = time.time()
            return (
                self._all_in(State.SWITCH_ON_DISABLED)()
                and all(self._heartbeat_ok(d, now) for d in self._drives)
                and self._latest is not None
                and self._latest.complete
            )

        ok = self._wait(healthy, timeout)
        self._resetting = False
        if not ok:
            states = {d.cable: d.state.value for d in self._drives}
            raise RuntimeError(f"fault reset did not recover the drives within {timeout} s: {states}")
        with self._lock:
            for d in self._drives:
                d.fault_bits = 0
            self.faults.clear()
            self.lifecycle = Lifecycle.CONFIGURED
        logger.info("drives: fault reset, back to configured")

    def stop(self) -> None:
        """Stop the cyclic exchange, put the drives in pre-operational (no PDOs), close the buses."""
        self._running = False
        for t in self._threads:
            t.join(timeout=2.0)
        self._threads.clear()
        for bus in self._buses:
            try:
                if bus.raw is not None:  # last RPDOs: disable voltage, zero target (brakes close)
                    for rpdos in bus.rpdo:
                        for cob, layout in rpdos:
                            bus.raw.send(self._frame(cob, bytes(layout.size)))
                bus.network.nmt.send_command(0x80)
            except (can.CanError, OSError) as exc:
                logger.warning("bus %s: could not stop the drives cleanly: %s", bus.name, exc)
            if bus.raw is not None:
                bus.raw.shutdown()
                bus.raw = None
            if bus.network.bus is not None:
                bus.network.disconnect()
        self._buses.clear()
        if self.lifecycle is not Lifecycle.ERROR:
            self.lifecycle = Lifecycle.UNCONFIGURED

    def counters(self) -> dict[str, dict[str, int]]:
        """Per bus: the :class:`BusCounters` as a dict."""
        return {b.name: dataclasses.asdict(b.counters) for b in self._buses}

    def figures(self) -> dict[str, object]:
        """The CAN figures of a run (for a summary): cycle rate, cycles, complete cycles, missing / late TPDOs,
        malformed / unexpected frames, bus errors, worst-case bus load per bus [%], CPU per cycle [us]."""
        per_bus = self.counters()
        ints = [k for k, v in dataclasses.asdict(BusCounters()).items() if isinstance(v, int)]
        total = {k: sum(c[k] for c in per_bus.values()) for k in ints}
        runs = [sum(c["missing_runs"][i] for c in per_bus.values()) for i in range(len(BusCounters().missing_runs))]
        cycles = max(1, self.cycle)
        return {
            "cycle_hz": self.config.cycle_hz,
            "cycles": self.cycle,
            "complete_cycles_pct": round(100.0 * total["complete_cycles"] / max(1, total["cycles"]), 3),
            "missing_tpdos": total["missing_tpdos"],
            "late_tpdos": total["late_tpdos"],
            "malformed_frames": total["malformed_frames"],
            "unexpected_frames": total["unexpected_frames"],
            "bus_errors": total["error_frames"] + total["send_errors"],
            "overruns": max((c["overruns"] for c in per_bus.values()), default=0),
            "max_missing_run": max((c["max_missing_run"] for c in per_bus.values()), default=0),
            "missing_runs_reaching": {str(i + 1): n for i, n in enumerate(runs)},  # runs of L incomplete cycles
            "bus_load_pct": {ld.bus: round(100.0 * ld.load, 1) for ld in self.bus_loads},
            "cycle_thread_cpu_us": round(1e6 * self.cycle_cpu_s / cycles, 1),
            "threads_cpu": self.cpu if self.cpu_granted else None,  # the one CPU of the CAN threads (rt_cpu)
            "faults": [str(f) for f in self.faults],
        }

    def drive_states(self) -> list[str]:
        """CiA 402 state of each drive, cable order."""
        return [d.state.value for d in self._drives]

    # ---- start-up (canopen, non-cyclic) --------------------------------------------------------------------

    def _open_bus(self, k: int) -> _Bus:
        bus = _Bus(k, self.config)
        cfg = bus.cfg
        # canopen's bus takes only the services it handles (NMT, SYNC/EMCY, SDO answers, heartbeats): on SocketCAN
        # the kernel filters, so the PDO flood never wakes canopen's notifier thread.
        bus.network.connect(
            interface=cfg.interface, channel=cfg.channel, bitrate=cfg.bitrate, can_filters=_SERVICE_FILTERS
        )
        bus.raw = can.Bus(interface=cfg.interface, channel=cfg.channel, bitrate=cfg.bitrate, receive_own_messages=True)
        for slot, (nid, cable) in enumerate(zip(cfg.node_ids, cfg.cables, strict=True)):
            remote = canopen.RemoteNode(nid, str(self.config.eds))
            remote.sdo.RESPONSE_TIMEOUT = self.config.boot_timeout_s
            bus.network.add_node(remote)
            drive = _Drive(k, nid, cable, slot, remote)
            remote.emcy.add_callback(lambda entry, d=drive, b=bus: self._on_emcy(b, d, entry))
            bus.drives.append(drive)
        return bus

    def _boot(self, bus: _Bus) -> None:
        booted: set[int] = set()
        cond = threading.Condition()
        for d in bus.drives:

            def on_hb(state: int, nid: int = d.node_id) -> None:
                if state == 0:
                    with cond:
                        booted.add(nid)
                        cond.notify_all()

            d.remote.nmt.add_heartbeat_callback(on_hb)
        bus.network.nmt.send_command(0x82)  # reset communication (all nodes): each answers with a boot-up
        deadline = time.monotonic() + self.config.boot_timeout_s
        want = {d.node_id for d in bus.drives}
        with cond:
            while not want <= booted and time.monotonic() < deadline:
                cond.wait(deadline - time.monotonic())
        if not want <= booted:
            raise DrivesStartError(
                f"bus {bus.name}: no boot-up from node(s) {sorted(want - booted)} within {self.config.boot_timeout_s} s"
            )

    def _configure(self, bus: _Bus, d: _Drive) -> None:
        """SDO configuration of one drive in pre-operational, read back."""
        cfg, sc = self.config, self.config.scaling
        sdo = d.remote.sdo
        what = f"bus {bus.name} node {d.node_id}"
        try:
            sdo[0x1017].raw = cfg.heartbeat_producer_ms
            sdo[0x1006].raw = round(1e6 / cfg.cycle_hz)  # communication cycle period [us]
            for comm, mapping, pdos, cob_of in (
                (0x1400, 0x1600, cfg.pdo.rpdo, rpdo_cob_id),
                (0x1800, 0x1A00, cfg.pdo.tpdo, tpdo_cob_id),
            ):
                for k in range(4):
                    cob = cob_of(k, d.node_id)
                    sdo[comm + k][1].raw = 0x80000000 | cob  # invalid while remapping (CiA 301)
                    if k >= len(pdos):
                        continue
                    layout = PdoLayout.of(pdos[k])
                    sdo[mapping + k][0].raw = 0
                    for s, entry in enumerate(layout.entries, start=1):
                        sdo[mapping + k][s].raw = entry
                    sdo[mapping + k][0].raw = len(layout.entries)
                    sdo[comm + k][2].raw = 1  # synchronous, every SYNC
                    sdo[comm + k][1].raw = cob
            mode = Mode.CYCLIC_SYNC_TORQUE if cfg.mode == "cst" else Mode.CYCLIC_SYNC_POSITION
            sdo[0x6060].raw = int(mode)
            sdo[0x608F][1].raw = sc.counts_per_rev
            sdo[0x608F][2].raw = 1
            num, den = sc.gear_ratio.as_integer_ratio() if sc.gear_ratio < 1e6 else (round(sc.gear_ratio), 1)
            while num > 0xFFFFFFFF or den > 0xFFFFFFFF:
                num, den = num >> 1, den >> 1
            sdo[0x6091][1].raw, sdo[0x6091][2].raw = num, den
            sdo[0x6076].raw = round(sc.rated_torque_Nm * 1000.0)  # [mN m]
            sdo[0x6072].raw = self._max_units
            # Read back what matters for the cyclic exchange.
            for mapping, pdos in ((0x1600, cfg.pdo.rpdo), (0x1A00, cfg.pdo.tpdo)):
                for k, names in enumerate(pdos):
                    n = sdo[mapping + k][0].raw
                    got = [sdo[mapping + k][s].raw for s in range(1, n + 1)]
                    if got != PdoLayout.of(names).entries:
                        raise DrivesStartError(
                            f"{what}: PDO mapping 0x{mapping + k:04X} reads back {[hex(e) for e in got]}"
                        )
            if sdo[0x6060].raw != int(mode):
                raise DrivesStartError(f"{what}: mode of operation reads back {sdo[0x6060].raw}, expected {int(mode)}")
        except (canopen.SdoAbortedError, canopen.SdoCommunicationError) as exc:
            raise DrivesStartError(f"{what}: SDO configuration failed: {exc}") from exc

    def _layouts(self, bus: _Bus) -> None:
        cfg = self.config
        bus.rpdo = [
            [(rpdo_cob_id(k, d.node_id), PdoLayout.of(n)) for k, n in enumerate(cfg.pdo.rpdo)] for d in bus.drives
        ]
        bus.tpdo = {
            tpdo_cob_id(k, d.node_id): (d.slot, k, PdoLayout.of(n))
            for d in bus.drives
            for k, n in enumerate(cfg.pdo.tpdo)
        }
        bus.seen = [[True] * bus.n_tpdo for _ in bus.drives]  # closed window: everything "seen" until the first SYNC

    # ---- cyclic exchange (raw frames) ----------------------------------------------------------------------

    @staticmethod
    def _frame(cob: int, data: bytes) -> can.Message:
        return can.Message(arbitration_id=cob, data=data, is_extended_id=False)

    def _realtime(self) -> None:
        """Ask for SCHED_FIFO for the calling thread (Linux: pid 0 is the calling thread)."""
        if not self.rt_priority:
            return
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(self.rt_priority))
            self.rt_granted = True if self.rt_granted is None else self.rt_granted
        except (PermissionError, OSError, AttributeError) as exc:
            if self.rt_granted is not False:
                logger.warning("drives: SCHED_FIFO %d refused (%s); normal scheduling", self.rt_priority, exc)
            self.rt_granted = False

    def _receive(self, bus: _Bus) -> None:
        self._realtime()
        raw = bus.raw
        assert raw is not None
        c = bus.counters
        while self._running:
            try:
                msg = raw.recv(timeout=0.05)
            except (can.CanError, OSError) as exc:
                c.error_frames += 1
                self._fault(bus, None, FaultReason.BUS_ERROR, f"receive failed: {exc}")
                time.sleep(0.01)
                continue
            if msg is None:
                continue
            if msg.is_error_frame:
                c.error_frames += 1
                self._fault(bus, None, FaultReason.BUS_ERROR, f"error frame (id 0x{msg.arbitration_id:X})")
                continue
            cob = msg.arbitration_id
            if not msg.is_rx:  # our own frame: a SYNC opens its cycle's window; our RPDOs are ignored
                if cob == SYNC_COB_ID:
                    with self._lock:
                        if bus.window_cycle < bus.expect_cycle:
                            bus.window_cycle = bus.expect_cycle
                            bus.seen = [[False] * bus.n_tpdo for _ in bus.drives]
                continue
            if msg.is_extended_id or msg.is_remote_frame or getattr(msg, "is_fd", False):
                c.unexpected_frames += 1
                continue
            entry = bus.tpdo.get(cob)
            if entry is None:
                if not _is_service(cob):
                    c.unexpected_frames += 1
                continue
            slot, channel, layout = entry
            if msg.dlc != layout.size:
                c.malformed_frames += 1
                continue
            with self._lock:
                seen = bus.seen[slot]
                if seen[channel]:
                    c.late_tpdos += 1
                    continue
                seen[channel] = True
                d = bus.drives[slot]
                for name, value in zip(layout.names, layout.codec.unpack(bytes(msg.data)), strict=True):
                    if name == "statusword":
                        d.statusword = value
                        d.state = cia402.decode_statusword(value)
                    elif name == "position_actual":
                        d.position = value
                        d.sampled_cycle = bus.window_cycle
                    elif name == "velocity_actual":
                        d.velocity = value
                    elif name == "torque_actual":
                        d.torque = value
                bus.missing_frames -= 1
                if bus.missing_frames == 0:
                    bus.done.set()

    def _cycle_loop(self) -> None:
        period = self.config.period_s
        window = self.config.tpdo_window * period
        sync = self._frame(SYNC_COB_ID, b"")
        self._realtime()
        t_next = time.perf_counter()
        while self._running:
            now = time.perf_counter()
            if t_next > now:
                time.sleep(t_next - now)
            elif now - t_next > period:
                for b in self._buses:
                    b.counters.overruns += 1
                t_next = now
            cpu0 = time.thread_time()
            t_sync = time.perf_counter()
            t_mono = time.monotonic()
            with self._lock:
                self.cycle += 1
                for b in self._buses:
                    b.done.clear()
                    b.missing_frames = len(b.drives) * b.n_tpdo
                    b.expect_cycle = self.cycle
            for b in self._buses:
                self._send(b, sync)
            deadline = t_sync + window
            for b in self._buses:
                b.done.wait(max(0.0, deadline - time.perf_counter()))
            cpu1 = time.thread_time()
            self._close_cycle(t_mono)
            cpu2 = time.thread_time()
            for b in self._buses:
                for slot in range(len(b.drives)):
                    for cob, payload in self._rpdo_payloads(b, slot):
                        self._send(b, self._frame(cob, payload))
            self.cycle_cpu_s += (cpu1 - cpu0) + (time.thread_time() - cpu2)
            self.cycle_wall_max_s = max(self.cycle_wall_max_s, time.perf_counter() - t_sync)
            with self._cycle_event:
                self._cycle_event.notify_all()
            t_next += period

    def _send(self, bus: _Bus, msg: can.Message) -> None:
        assert bus.raw is not None
        try:
            bus.raw.send(msg, timeout=0.001)
        except (can.CanError, OSError) as exc:
            bus.counters.send_errors += 1
            self._fault(bus, None, FaultReason.BUS_ERROR, f"send of 0x{msg.arbitration_id:X} failed: {exc}")

    def _close_cycle(self, t_mono: float) -> None:
        """End of the TPDO window: count, supervise, publish the measurement."""
        found: list[tuple[_Bus, _Drive | None, FaultReason, str]] = []
        limit = self.config.missing_tpdo_limit
        now = time.time()
        with self._lock:
            supervise = self.lifecycle in (Lifecycle.CONFIGURED, Lifecycle.ACTIVE, Lifecycle.ERROR)
            complete = True
            for b in self._buses:
                c = b.counters
                c.cycles += 1
                bus_complete = True
                opened = b.window_cycle == self.cycle  # else the SYNC echo was not even received in time
                b.window_cycle = self.cycle  # closed: a SYNC echo arriving now opens nothing
                for d, seen in zip(b.drives, b.seen, strict=True):
                    missing = seen.count(False) if opened else b.n_tpdo
                    if missing:
                        bus_complete = False
                        c.missing_tpdos += missing
                        d.missing_in_row += 1
                        if d.missing_in_row <= len(c.missing_runs):
                            c.missing_runs[d.missing_in_row - 1] += 1
                        c.max_missing_run = max(c.max_missing_run, d.missing_in_row)
                        if d.missing_in_row >= limit and not d.fault_bits & FaultReason.TPDO_MISSING:
                            found.append(
                                (
                                    b,
                                    d,
                                    FaultReason.TPDO_MISSING,
                                    f"{d.missing_in_row} cycles in a row without all TPDOs",
                                )
                            )
                    else:
                        d.missing_in_row = 0
                    if d.statusword & cia402.SW_FAULT and not d.fault_bits & FaultReason.DRIVE_FAULT:
                        found.append(
                            (b, d, FaultReason.DRIVE_FAULT, f"statusword 0x{d.statusword:04X} ({d.state.value})")
                        )
                    if not self._heartbeat_ok(d, now) and not d.fault_bits & FaultReason.HEARTBEAT_LOST:
                        ts = d.remote.nmt.timestamp
                        age = "never" if ts is None else f"{1e3 * (now - ts):.0f} ms ago"
                        found.append(
                            (
                                b,
                                d,
                                FaultReason.HEARTBEAT_LOST,
                                f"last heartbeat {age} (timeout {self.config.heartbeat_timeout_ms} ms)",
                            )
                        )
                    elif d.remote.nmt.state != "OPERATIONAL" and not d.fault_bits & FaultReason.NMT_STATE:
                        found.append((b, d, FaultReason.NMT_STATE, f"NMT state {d.remote.nmt.state}"))
                if not supervise:
                    found.clear()  # booting: NMT states and heartbeats are not up yet
                if bus_complete:
                    c.complete_cycles += 1
                else:
                    complete = False
                b.seen = [[True] * b.n_tpdo for _ in b.drives]  # window closed: later TPDOs count as late
            ds = self._drives
            rpc, npu = self._rad_per_count, self._nm_per_unit
            meas = Measurement(
                cycle=self.cycle,
                time_s=t_mono,
                angle_rad=tuple(d.position * rpc for d in ds),
                velocity_rad_s=tuple(d.velocity * rpc for d in ds),
                torque_Nm=tuple(d.torque * npu for d in ds),
                statusword=tuple(d.statusword for d in ds),
                fault_bits=tuple(d.fault_bits for d in ds),
                complete=complete,
                sample_cycle=tuple(d.sampled_cycle for d in ds),
            )
            self._latest = meas
        for b, d, reason, detail in found:
            self._fault(b, d, reason, detail)
        if self.on_measurement is not None:
            self.on_measurement(meas)

    def _rpdo_payloads(self, bus: _Bus, slot: int) -> list[tuple[int, bytes]]:
        d = bus.drives[slot]
        with self._lock:
            if self._resetting and d.state is State.FAULT:
                cw = cia402.CONTROLWORD[cia402.Command.FAULT_RESET] if self.cycle % 2 else 0
            elif self.lifecycle is Lifecycle.ERROR:
                wanted = State.QUICK_STOP_ACTIVE if d.state is State.OPERATION_ENABLED else State.SWITCH_ON_DISABLED
                cw = cia402.controlword_toward(wanted, d.state)
            else:
                cw = cia402.controlword_toward(self._wanted, d.state)
            target = 0 if self.lifecycle is Lifecycle.ERROR else self._targets[d.cable]
        values = {"controlword": cw, self._target: target}
        return [(cob, layout.codec.pack(*(values.get(n, 0) for n in layout.names))) for cob, layout in bus.rpdo[slot]]

    # ---- supervision ---------------------------------------------------------------------------------------

    def _heartbeat_ok(self, d: _Drive, now: float) -> bool:
        ts = d.remote.nmt.timestamp
        return ts is not None and (now - ts) * 1e3 <= self.config.heartbeat_timeout_ms

    def _on_emcy(self, bus: _Bus, d: _Drive, entry: canopen.emcy.EmcyError) -> None:
        if entry.code == 0:
            return  # "error reset / no error": the drive clearing its fault
        what = EMCY_CODES.get(entry.code) or entry.get_desc() or "no description"
        detail = f"EMCY 0x{entry.code:04X} ({what}), error register 0x{entry.register:02X}"
        self._fault(bus, d, FaultReason.EMCY, detail)

    def _fault(self, bus: _Bus, d: _Drive | None, reason: FaultReason, detail: str) -> None:
        fault = DriveFault(bus.name, d.node_id if d else 0, d.cable if d else -1, reason, detail, time.monotonic())
        with self._lock:
            targets = [d] if d is not None else bus.drives
            for t in targets:
                t.fault_bits |= int(reason)
            first = self.lifecycle is not Lifecycle.ERROR
            self.faults.append(fault)
            if self.lifecycle is not Lifecycle.UNCONFIGURED or self._running:
                self.lifecycle = Lifecycle.ERROR
            self._wanted = State.SWITCH_ON_DISABLED
        logger.error("drives: %s%s", fault, "" if first else " (while already stopped)")
        if self.on_fault is not None:
            self.on_fault(fault)

    # ---- helpers -------------------------------------------------------------------------------------------

    def _set(self, torques_Nm: Sequence[float]) -> None:
        if len(torques_Nm) != self.config.m:
            raise ValueError(f"{len(torques_Nm)} torques for {self.config.m} drives")
        lim, npu = self._max_units, self._nm_per_unit
        self._targets = [max(-lim, min(lim, round(t / npu))) for t in torques_Nm]

    def _all_in(self, state: State) -> Callable[[], bool]:
        return lambda: bool(self._drives) and all(d.state is state for d in self._drives)

    def _wait(self, predicate: Callable[[], bool], timeout_s: float) -> bool:
        """Poll ``predicate`` after every cycle until true or ``timeout_s`` [s] passes."""
        deadline = time.monotonic() + timeout_s
        with self._cycle_event:
            while not predicate():
                left = deadline - time.monotonic()
                if left <= 0 or not self._running:
                    return predicate()
                self._cycle_event.wait(min(left, 0.05))
        return True
