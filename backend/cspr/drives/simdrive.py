"""Simulated CiA 402 winch drives on python-can buses (``virtual`` in tests): what the bridge talks to without
hardware.

Each drive is a canopen :class:`~canopen.LocalNode` loaded from the drive's EDS (SDO server, NMT slave with
heartbeat, EMCY producer) plus what canopen does not do for a local node: the CiA 402 state machine
(:mod:`cspr.drives.cia402`), applying the RPDOs and sending the TPDOs on SYNC. The cyclic part is raw frames
through ``Network.subscribe`` / ``send_message``, packed with the PDO mapping the drive holds in its own
dictionary (0x1600.. / 0x1A00.., as the master configured them by SDO).

The shaft (motor angle, velocity) comes from a :class:`ShaftModel`: :class:`IntegratorShafts` (inertia + viscous
friction + a load torque) for the tests; the C plant in closed loop. Timing follows CiA 402 synchronous modes: a
target received in cycle n is applied at SYNC n+1; the TPDOs sent at SYNC n carry the shaft state sampled then.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import struct
import threading
import time
from collections.abc import Callable, Sequence
from typing import Protocol

import canopen
from canopen.sdo import SdoAbortedError

from cspr.drives import cia402
from cspr.drives.cia402 import Mode, State
from cspr.drives.config import DrivesConfig
from cspr.drives.pdo import SYNC_COB_ID, PdoLayout

__all__ = ["IntegratorShafts", "ShaftModel", "SimulatedDrive", "SimulatedDrives"]

logger = logging.getLogger(__name__)

_I32 = 1 << 31


def _wrap_i32(x: float) -> int:
    """Round to an int32 the way a drive's position counter wraps."""
    return (round(x) + _I32) % (1 << 32) - _I32


class ShaftModel(Protocol):
    """Moves the motor shafts of the simulated drives."""

    def sample(self, cable: int, torque_Nm: float, t_s: float) -> tuple[float, float]:
        """The shaft of ``cable`` at time ``t_s`` [s, monotonic]: (motor angle [rad], velocity [rad/s]); the drive
        applies ``torque_Nm`` [N m] (motor side; positive winds cable in, the core's convention) from now to the
        next call."""
        ...


class IntegratorShafts:
    """m independent shafts: ``J dw/dt = tau - b w - tau_load``, integrated in real time between samples.

    Args:
        m: number of shafts.
        inertia_kgm2: motor-side inertia J [kg m^2].
        viscous_Nms_per_rad: viscous friction b [N m s/rad].
        load_Nm: constant load torque per shaft [N m] (e.g. cable tension x r), positive opposes positive torque.
    """

    def __init__(
        self,
        m: int,
        inertia_kgm2: float = 0.03,
        viscous_Nms_per_rad: float = 0.05,
        load_Nm: Sequence[float] | None = None,
    ) -> None:
        self.inertia = inertia_kgm2
        self.viscous = viscous_Nms_per_rad
        self.load = list(load_Nm) if load_Nm is not None else [0.0] * m
        self.angle = [0.0] * m  # [rad]
        self.velocity = [0.0] * m  # [rad/s]
        self.torque = [0.0] * m  # applied torque [N m]
        self._t: list[float | None] = [None] * m

    def sample(self, cable: int, torque_Nm: float, t_s: float) -> tuple[float, float]:
        last = self._t[cable]
        if last is not None:
            dt = min(max(t_s - last, 0.0), 0.05)  # a stalled thread must not launch the shaft [s]
            n = max(1, math.ceil(dt / 1e-4))  # semi-implicit Euler, 100 us substeps
            h = dt / n
            w, q = self.velocity[cable], self.angle[cable]
            tau = self.torque[cable] - self.load[cable]
            for _ in range(n):
                w += h * (tau - self.viscous * w) / self.inertia
                q += h * w
            self.velocity[cable], self.angle[cable] = w, q
        self._t[cable] = t_s
        self.torque[cable] = torque_Nm
        return self.angle[cable], self.velocity[cable]


def _u32(data: bytes) -> int:
    return int(struct.unpack_from("<I", data.ljust(4, b"\0"))[0])


@dataclasses.dataclass
class _Counters:
    syncs: int = 0
    rpdos: int = 0
    tpdos: int = 0
    malformed_rpdos: int = 0


class SimulatedDrive:
    """One simulated CiA 402 drive (a canopen LocalNode plus the state machine and the cyclic PDOs)."""

    def __init__(self, node_id: int, cable: int, config: DrivesConfig, shafts: ShaftModel) -> None:
        self.node_id = node_id
        self.cable = cable
        self.config = config
        self.shafts = shafts
        self.node = canopen.LocalNode(node_id, str(config.eds))
        self.state = State.SWITCH_ON_DISABLED
        self.controlword = 0
        self.error_code = 0
        self.counters = _Counters()
        self.mute_tpdo = False  # fault injection: stop answering SYNC
        self.fault_persists = False  # fault injection: a fault reset does not clear the fault
        self._pending: dict[str, int] = {}  # RPDO values received this cycle (applied at the next SYNC)
        self._target_torque = 0  # [per mille]
        self._target_position = 0  # [counts]
        self._torque_units = 0  # torque actual [per mille]
        self._position = 0.0  # [rad]
        self._velocity = 0.0  # [rad/s]
        self._rpdo: dict[int, PdoLayout] = {}  # COB-ID -> layout
        self._tpdo: list[tuple[int, PdoLayout]] = []
        self._lock = threading.Lock()
        # CSP gains, critically damped for the assumed shaft inertia and stable at one evaluation per cycle
        # (kd T / J = 0.5): kd [N m s/rad], kp [N m/rad].
        inertia = getattr(shafts, "inertia", 0.03)
        self._kd = 0.5 * inertia / config.period_s
        self._kp = self._kd**2 / (4.0 * inertia)
        self.node.add_read_callback(self._on_read)
        self.node.add_write_callback(self._on_write)

    # ---- object dictionary hooks (SDO) ---------------------------------------------------------------------

    def _on_read(self, index: int, subindex: int, od: object) -> int | None:
        """SDO reads of the live objects (None: the stored value)."""
        sc = self.config.scaling
        if index == 0x6041:
            return self.statusword
        if index == 0x6064:
            return _wrap_i32(self._position / sc.rad_per_count)
        if index == 0x606C:
            return _wrap_i32(self._velocity / sc.rad_per_count)
        if index == 0x6077:
            return self._torque_units
        if index == 0x6061:
            return self.mode
        if index == 0x603F:
            return self.error_code
        if index == 0x1001:
            return 1 if self.error_code else 0
        return None

    def _on_write(self, index: int, subindex: int, od: object, data: bytes) -> None:
        if index == 0x6040:
            with self._lock:
                self._command(int(struct.unpack_from("<H", data)[0]))
        elif index == 0x6060 and data[0] not in (Mode.CYCLIC_SYNC_TORQUE, Mode.CYCLIC_SYNC_POSITION):
            raise SdoAbortedError(0x06090030)  # value range of parameter exceeded

    @property
    def mode(self) -> int:
        data = self.node.data_store.get(0x6060, {}).get(0)
        return int(struct.unpack("<b", data)[0]) if data else 0

    @property
    def statusword(self) -> int:
        return cia402.statusword_of(self.state, warning=False)

    # ---- state machine -------------------------------------------------------------------------------------

    def _command(self, controlword: int) -> None:
        new, transition = cia402.next_state(self.state, controlword, self.controlword)
        if transition == 15 and self.fault_persists:
            new = State.FAULT
        elif transition == 15:
            self.error_code = 0
            self.node.emcy.reset()
        if new is not self.state:
            logger.debug("drive %d: %s -> %s (transition %s)", self.node_id, self.state.value, new.value, transition)
            if new is State.OPERATION_ENABLED:
                # A CSP drive starts from where it is, never jumps to a stale target.
                self._target_position = _wrap_i32(self._position / self.config.scaling.rad_per_count)
        self.state = new
        self.controlword = controlword

    def inject_fault(self, code: int = 0x7300, *, persists: bool = False) -> None:
        """The drive detects a fault (default EMCY code 0x7300 sensor): fault reaction, EMCY, then FAULT."""
        with self._lock:
            self.error_code = code
            self.fault_persists = persists
            self.state = State.FAULT_REACTION_ACTIVE
        self.node.emcy.send(code, register=0x01)

    def stop_heartbeat(self) -> None:
        """Fault injection: the drive's heartbeat producer stops (a lost drive, a cut cable)."""
        self.node.nmt.stop_heartbeat()

    # ---- NMT and PDOs --------------------------------------------------------------------------------------

    def boot(self) -> None:
        """Power-on: boot-up message, then pre-operational with the heartbeat of 0x1017."""
        self.node.nmt.send_command(0x82)  # INITIALISING: sends the boot-up frame
        self.node.nmt.send_command(0x80)  # PRE-OPERATIONAL: starts the heartbeat producer

    def on_nmt(self, can_id: int, data: bytearray, timestamp: float) -> None:
        """NMT commands the LocalNode does not act on: resets reboot, start loads the PDO mapping."""
        if len(data) != 2 or data[1] not in (0, self.node_id):
            return
        cmd = data[0]
        if cmd in (0x81, 0x82):
            if cmd == 0x81:  # reset node: application reset
                self.node.data_store.clear()
                with self._lock:
                    self.state, self.error_code = State.SWITCH_ON_DISABLED, 0
            else:  # reset communication: the communication area only
                for index in [i for i in self.node.data_store if 0x1000 <= i < 0x2000]:
                    del self.node.data_store[index]
            self.boot()
        elif cmd == 0x01:
            self._load_mapping()

    def _load_mapping(self) -> None:
        get = self.node.get_data
        rpdo, tpdo = {}, []
        for k in range(4):
            for comm, mapping, sink in ((0x1400, 0x1600, "r"), (0x1800, 0x1A00, "t")):
                cob = _u32(get(comm + k, 1))
                if cob & 0x80000000:
                    continue  # PDO not valid
                n = get(mapping + k, 0)[0]
                layout = PdoLayout.from_entries([_u32(get(mapping + k, s)) for s in range(1, n + 1)])
                if sink == "r":
                    rpdo[cob & 0x7FF] = layout
                else:
                    tpdo.append((cob & 0x7FF, layout))
        with self._lock:
            self._rpdo, self._tpdo = rpdo, tpdo
        for cob in rpdo:
            self.node.network.subscribe(cob, self.on_rpdo)

    def on_rpdo(self, can_id: int, data: bytearray, timestamp: float) -> None:
        layout = self._rpdo.get(can_id)
        if layout is None or self.node.nmt.state != "OPERATIONAL":
            return
        if len(data) != layout.size:
            self.counters.malformed_rpdos += 1  # a real drive would raise EMCY 0x8210; ignoring is enough here
            return
        self.counters.rpdos += 1
        with self._lock:
            self._pending.update(zip(layout.names, layout.codec.unpack(bytes(data)), strict=True))

    def on_sync(self, t_s: float) -> None:
        """SYNC: apply the latched RPDO, move the shaft, send the TPDOs."""
        if self.node.nmt.state != "OPERATIONAL":
            return
        self.counters.syncs += 1
        sc = self.config.scaling
        with self._lock:
            pending, self._pending = self._pending, {}
            if "controlword" in pending:
                self._command(pending["controlword"])
            if self.state is State.FAULT_REACTION_ACTIVE:
                self.state = State.FAULT  # transition 14: the fault reaction (brake, power off) is immediate here
            self._target_torque = pending.get("target_torque", self._target_torque)
            self._target_position = pending.get("target_position", self._target_position)
            units = 0
            if self.state is State.OPERATION_ENABLED:
                if self.mode == Mode.CYCLIC_SYNC_TORQUE:
                    units = self._target_torque
                else:  # CSP: the drive's own PD position loop, evaluated once per SYNC here
                    err = self._target_position * sc.rad_per_count - self._position
                    units = round((self._kp * err - self._kd * self._velocity) / sc.nm_per_unit)
                limit = round(sc.max_torque_Nm / sc.nm_per_unit)
                units = max(-limit, min(limit, units))
            self._torque_units = max(-32768, min(32767, units))
            torque = self._torque_units * sc.nm_per_unit
            hold = getattr(self.shafts, "hold", None)  # a shaft model with brakes (PlantShafts)
            if hold is not None:
                hold(self.cable, self.state is not State.OPERATION_ENABLED)
            self._position, self._velocity = self.shafts.sample(self.cable, torque, t_s)
            if self.mute_tpdo:
                return
            live = {
                "statusword": self.statusword,
                "position_actual": _wrap_i32(self._position / sc.rad_per_count),
                "velocity_actual": _wrap_i32(self._velocity / sc.rad_per_count),
                "torque_actual": self._torque_units,
                "modes_display": self.mode,
                "error_code": self.error_code,
            }
            frames = [(cob, layout.codec.pack(*(live[n] for n in layout.names))) for cob, layout in self._tpdo]
        for cob, payload in frames:
            self.node.network.send_message(cob, payload)
            self.counters.tpdos += 1


class SimulatedDrives:
    """All drives of a :class:`DrivesConfig` on its buses (use ``config.simulated(prefix)`` for ``virtual`` buses).

    ``start()`` connects one canopen Network per bus and boots every drive (boot-up frame, pre-operational);
    the bridge then configures them. ``drive(cable)`` gives the drive of a cable for fault injection.
    """

    def __init__(self, config: DrivesConfig, shafts: ShaftModel) -> None:
        self.config = config
        self.shafts = shafts
        self.networks: list[canopen.Network] = []
        self.drives: list[SimulatedDrive] = []
        self._by_bus: list[list[SimulatedDrive]] = []

    def start(self) -> None:
        for bus in self.config.bus:
            net = canopen.Network()
            net.connect(interface=bus.interface, channel=bus.channel, bitrate=bus.bitrate)
            drives = [
                SimulatedDrive(nid, cable, self.config, self.shafts)
                for nid, cable in zip(bus.node_ids, bus.cables, strict=True)
            ]
            for d in drives:
                net.add_node(d.node)
                net.subscribe(0, d.on_nmt)
            net.subscribe(SYNC_COB_ID, self._sync_handler(drives))
            self.networks.append(net)
            self._by_bus.append(drives)
            self.drives += drives
        for d in self.drives:
            d.boot()

    @staticmethod
    def _sync_handler(drives: list[SimulatedDrive]) -> Callable[[int, bytearray, float], None]:
        def on_sync(can_id: int, data: bytearray, timestamp: float) -> None:
            if len(data) > 1:
                return  # a SYNC carries no data (or a 1-byte counter); anything else is not a SYNC
            t = time.monotonic()
            for d in drives:
                d.on_sync(t)

        return on_sync

    def drive(self, cable: int) -> SimulatedDrive:
        return next(d for d in self.drives if d.cable == cable)

    def stop(self) -> None:
        for d in self.drives:
            d.node.nmt.stop_heartbeat()
        for net in self.networks:
            net.disconnect()
        self.networks.clear()
