"""The CiA 402 bridge against simulated drives on python-can ``virtual`` buses (real canopen, real frames).

Rates and limits are eased for a loaded 2-core CI machine (250 Hz, 25 missing cycles in a row): the Python
threads of the bridge and of the simulated drives share one GIL, and the VM stalls tens of milliseconds.
"""

from __future__ import annotations

import time
import uuid
from collections.abc import Callable, Iterator

import can
import canopen
import pytest
from cspr.drives.bridge import DriveBridge, DriveFault, DrivesStartError, FaultReason, Lifecycle, Measurement
from cspr.drives.config import BusLoadError, DrivesConfig, load_drives_config
from cspr.drives.simdrive import IntegratorShafts, SimulatedDrives
from cspr.robot import Robot

INERTIA = 0.03  # [kg m^2] motor side, as cogiro.toml
VISCOUS = 0.05  # [N m s/rad]


def _wait(predicate: Callable[[], bool], timeout_s: float = 3.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.01)
    return predicate()


class Rig:
    def __init__(self) -> None:
        base = load_drives_config(Robot.load("cogiro").source_path)
        tuned = DrivesConfig.model_validate(
            {
                **base.model_dump(),
                "cycle_hz": 250.0,
                "missing_tpdo_limit": 25,
                "heartbeat_producer_ms": 50,
                "heartbeat_timeout_ms": 1000,  # healthy drives must survive a VM stall
                "boot_timeout_s": 5.0,
                "enable_timeout_s": 3.0,
            }
        )
        self.config = tuned.simulated(f"t{uuid.uuid4().hex[:8]}")
        self.shafts = IntegratorShafts(8, INERTIA, VISCOUS)
        self.sim = SimulatedDrives(self.config, self.shafts)
        self.faults: list[DriveFault] = []
        self.bridge = DriveBridge(self.config, on_fault=self.faults.append)

    def reasons(self, cable: int) -> FaultReason:
        out = FaultReason(0)
        for f in self.faults:
            if f.cable == cable:
                out |= f.reason
        return out


@pytest.fixture
def rig() -> Iterator[Rig]:
    r = Rig()
    r.sim.start()
    try:
        r.bridge.start()
        yield r
    finally:
        r.bridge.stop()
        r.sim.stop()


def _angles_match(rig: Rig, m: Measurement) -> None:
    """The measured angles are the shafts' at the measurement's SYNC: since then each shaft moved at most
    |w| x (time since the SYNC) (|w| grows from rest under a constant torque), plus 2 counts of rounding."""
    assert _wait(lambda: (rig.bridge.latest() or m).complete, 2.0)  # a missing TPDO holds an older value
    m = rig.bridge.latest() or m
    elapsed = time.monotonic() - m.time_s
    for k in range(8):
        bound = abs(rig.shafts.velocity[k]) * elapsed + 2 * rig.config.scaling.rad_per_count
        assert abs(m.angle_rad[k] - rig.shafts.angle[k]) <= bound, (k, m.angle_rad[k], rig.shafts.angle[k], elapsed)


def _all_states(rig: Rig, state: str) -> bool:
    return all(d.state.value == state for d in rig.sim.drives)


def test_boot_configures_pdo_mapping_read_back_by_sdo(rig: Rig) -> None:
    assert rig.bridge.lifecycle is Lifecycle.CONFIGURED
    bus = rig.config.bus[1]
    net = canopen.Network()
    net.connect(interface="virtual", channel=bus.channel)
    try:
        node = canopen.RemoteNode(bus.node_ids[2], str(rig.config.eds))
        net.add_node(node)
        assert node.sdo[0x1017].raw == 50
        assert node.sdo[0x6060].raw == 10 and node.sdo[0x6061].raw == 10  # cyclic synchronous torque
        assert node.sdo[0x1A00][0].raw == 2
        assert [node.sdo[0x1A00][s].raw for s in (1, 2)] == [0x60410010, 0x60640020]  # statusword, position
        assert [node.sdo[0x1A01][s].raw for s in (1, 2)] == [0x606C0020, 0x60770010]  # velocity, torque
        assert [node.sdo[0x1600][s].raw for s in (1, 2)] == [0x60400010, 0x60710010]  # controlword, torque
        assert node.sdo[0x1400][1].raw == 0x200 + bus.node_ids[2] and node.sdo[0x1800][2].raw == 1
        assert node.sdo[0x1402][1].raw & 0x80000000  # unused channels disabled
        assert node.sdo[0x6091][1].raw == 3 and node.sdo[0x608F][1].raw == 1 << 20
        assert node.sdo[0x6041].raw & 0x4F == 0x40  # switch on disabled: configured is read only
    finally:
        net.disconnect()
    assert all(d.node.nmt.state == "OPERATIONAL" for d in rig.sim.drives)
    m = rig.bridge.latest()
    assert m is not None and m.complete and len(m.angle_rad) == 8


def test_state_walk_and_torque_moves_the_shafts(rig: Rig) -> None:
    torques = [1.0, -0.5, 0.25, 2.0, -1.0, 0.5, 1.5, -2.0]  # [N m]
    rig.bridge.enable(torques)
    assert rig.bridge.lifecycle is Lifecycle.ACTIVE and _all_states(rig, "operation enabled")
    time.sleep(0.6)
    m = rig.bridge.latest()
    assert m is not None
    # torque actual over CAN: the command quantised to 1 per mille of 30 N m
    assert m.torque_Nm == pytest.approx(torques, abs=0.015)
    # J dw/dt = tau - b w from rest: every shaft's speed is proportional to its torque (same J, b, start)
    ref = m.velocity_rad_s[0] / torques[0]
    assert ref > 0.3 * (1.0 / VISCOUS) * 0.5  # moved: w(0.5 s) = 20 (1 - e^-0.83) = 11 rad/s per N m
    for w, tau in zip(m.velocity_rad_s, torques, strict=True):
        assert w / tau == pytest.approx(ref, rel=0.1)
    # the bridge reads what the shafts do (2^20 counts/rev: 6e-6 rad)
    _angles_match(rig, m)
    rig.bridge.disable()
    assert rig.bridge.lifecycle is Lifecycle.CONFIGURED and _all_states(rig, "switch on disabled")


def test_drive_fault_stops_with_emcy_and_statusword_then_reset_recovers(rig: Rig) -> None:
    rig.bridge.enable([0.5] * 8)
    rig.sim.drive(2).inject_fault(0x7300)
    assert _wait(lambda: FaultReason.EMCY | FaultReason.DRIVE_FAULT in rig.reasons(2))
    assert rig.bridge.lifecycle is Lifecycle.ERROR
    first = rig.faults[0]
    assert first.cable == 2 and first.node_id == 3 and first.bus == "can0"
    assert "EMCY 0x7300 (sensor (encoder))" in str(next(f for f in rig.faults if f.reason is FaultReason.EMCY))
    # controlled stop: the healthy drives were quick-stopped and end with the power stage off, torque zero
    assert _wait(lambda: all(d.state.value == "switch on disabled" for d in rig.sim.drives if d.cable != 2))
    assert rig.sim.drive(2).state.value == "fault"
    assert all(t == 0.0 for t in rig.shafts.torque)
    m = rig.bridge.latest()
    assert m is not None and m.fault_bits[2] & FaultReason.DRIVE_FAULT and m.fault_bits[0] == 0
    rig.bridge.reset_fault()
    assert rig.bridge.lifecycle is Lifecycle.CONFIGURED and not rig.bridge.faults
    assert rig.sim.drive(2).error_code == 0
    rig.bridge.enable([0.0] * 8)
    assert rig.bridge.lifecycle is Lifecycle.ACTIVE


def test_persistent_fault_refuses_the_reset(rig: Rig) -> None:
    rig.sim.drive(6).inject_fault(0x2310, persists=True)  # over-current that does not clear
    assert _wait(lambda: rig.bridge.lifecycle is Lifecycle.ERROR)
    with pytest.raises(RuntimeError, match="fault reset did not recover"):
        rig.bridge.reset_fault(timeout_s=0.5)
    assert rig.bridge.lifecycle is Lifecycle.ERROR


def test_heartbeat_loss_stops_and_reset_recovers_when_it_is_back(rig: Rig) -> None:
    rig.bridge.enable([0.2] * 8)
    t0 = time.monotonic()
    rig.sim.drive(5).stop_heartbeat()
    assert _wait(lambda: FaultReason.HEARTBEAT_LOST in rig.reasons(5))
    fault = next(f for f in rig.faults if f.reason is FaultReason.HEARTBEAT_LOST)
    assert fault.cable == 5 and "timeout 1000 ms" in fault.detail
    assert fault.time_s - t0 >= 1.0 - 0.06  # not before the timeout (less one heartbeat period of phase)
    assert rig.bridge.lifecycle is Lifecycle.ERROR
    assert _wait(lambda: _all_states(rig, "switch on disabled"))
    with pytest.raises(RuntimeError):
        rig.bridge.reset_fault(timeout_s=0.3)  # still silent
    rig.sim.drive(5).node.nmt.start_heartbeat(50)
    rig.bridge.reset_fault()
    assert rig.bridge.lifecycle is Lifecycle.CONFIGURED


def test_missing_tpdos_counted_then_stop(rig: Rig) -> None:
    rig.bridge.enable([0.2] * 8)
    before = rig.bridge.counters()["can1"]["missing_tpdos"]
    rig.sim.drive(7).mute_tpdo = True
    assert _wait(lambda: FaultReason.TPDO_MISSING in rig.reasons(7))
    fault = next(f for f in rig.faults if f.reason is FaultReason.TPDO_MISSING)
    assert fault.cable == 7 and "25 cycles in a row" in fault.detail
    assert rig.bridge.counters()["can1"]["missing_tpdos"] - before >= 2 * 25  # 2 TPDOs per cycle
    assert rig.bridge.lifecycle is Lifecycle.ERROR
    rig.sim.drive(7).mute_tpdo = False
    rig.bridge.reset_fault()
    assert rig.bridge.lifecycle is Lifecycle.CONFIGURED


def test_bus_error_frame_stops(rig: Rig) -> None:
    with can.Bus(interface="virtual", channel=rig.config.bus[0].channel) as other:
        other.send(can.Message(arbitration_id=0x20000004, is_error_frame=True, dlc=8, data=bytes(8)))
    assert _wait(lambda: rig.bridge.lifecycle is Lifecycle.ERROR)
    assert any(f.reason is FaultReason.BUS_ERROR and f.bus == "can0" for f in rig.faults)


def test_garbage_frames_counted_and_change_nothing(rig: Rig) -> None:
    torques = [0.3] * 8
    rig.bridge.enable(torques)
    c0 = rig.bridge.counters()["can0"]
    ch = rig.config.bus[0].channel
    with can.Bus(interface="virtual", channel=ch) as other:
        for k in range(20):
            other.send(can.Message(arbitration_id=0x123, data=bytes([k]), is_extended_id=False))  # unknown id
            other.send(can.Message(arbitration_id=0x181, data=b"\xff\xff\xff", is_extended_id=False))  # short TPDO
            other.send(can.Message(arbitration_id=0x181, data=bytes(8), is_extended_id=False))  # long TPDO
            other.send(can.Message(arbitration_id=0x18FF0001, data=bytes(8), is_extended_id=True))
            other.send(can.Message(arbitration_id=0x182, is_remote_frame=True, dlc=6, is_extended_id=False))
            other.send(can.Message(arbitration_id=0x201, data=b"\x0f", is_extended_id=False))  # short RPDO
            time.sleep(0.002)
    time.sleep(0.2)
    c1 = rig.bridge.counters()["can0"]
    assert c1["malformed_frames"] - c0["malformed_frames"] == 40
    # unknown id, extended id, remote frame, and an RPDO from another master: 4 x 20
    assert c1["unexpected_frames"] - c0["unexpected_frames"] == 80
    assert rig.sim.drive(0).counters.malformed_rpdos == 20
    assert rig.bridge.lifecycle is Lifecycle.ACTIVE and not rig.faults
    assert _all_states(rig, "operation enabled")
    m = rig.bridge.latest()
    assert m is not None and m.torque_Nm == pytest.approx(torques, abs=0.015)
    _angles_match(rig, m)


def test_csp_alternative_follows_positions() -> None:
    """Cyclic synchronous position: the drive closes the loop, the bridge sends motor angles."""
    r = Rig()
    cfg = DrivesConfig.model_validate(
        {**r.config.model_dump(), "mode": "csp", "pdo": {"rpdo": [["controlword", "target_position"]]}}
    )
    r.config = cfg
    r.sim = SimulatedDrives(cfg, r.shafts)
    r.bridge = DriveBridge(cfg, on_fault=r.faults.append)
    r.sim.start()
    try:
        r.bridge.start()
        assert all(d.mode == 8 for d in r.sim.drives)
        r.bridge.set_positions([0.0] * 8)
        r.bridge.enable()
        targets = [0.1 * (k + 1) * (-1) ** k for k in range(8)]  # [rad]
        r.bridge.set_positions(targets)
        assert _wait(lambda: all(abs(a - t) < 1e-3 for a, t in zip(r.shafts.angle, targets, strict=True)))
        m = r.bridge.latest()
        assert m is not None and m.angle_rad == pytest.approx(targets, abs=2e-3)
        assert not r.faults
    finally:
        r.bridge.stop()
        r.sim.stop()


def test_start_refuses_an_overloaded_configuration_before_opening_a_bus() -> None:
    r = Rig()
    one_bus = [{"name": "can0", "channel": "unused", "node_ids": list(range(1, 9)), "cables": list(range(8))}]
    cfg = DrivesConfig.model_validate({**r.config.model_dump(), "cycle_hz": 1000.0, "bus": one_bus})
    bridge = DriveBridge(cfg)
    with pytest.raises(BusLoadError, match=r"265\.5 %"):
        bridge.start()
    assert bridge.lifecycle is Lifecycle.UNCONFIGURED and bridge.counters() == {}


def test_a_drive_that_does_not_boot_fails_the_start() -> None:
    r = Rig()
    r.sim.start()
    buses = r.config.model_dump()["bus"]
    buses[1]["node_ids"] = [1, 2, 3, 9]  # node 9 is not on can1
    cfg = DrivesConfig.model_validate({**r.config.model_dump(), "bus": buses, "boot_timeout_s": 1.0})
    bridge = DriveBridge(cfg)
    try:
        with pytest.raises(DrivesStartError, match=r"bus can1: no boot-up from node\(s\) \[9\]"):
            bridge.start()
    finally:
        bridge.stop()
        r.sim.stop()


def test_figures_for_a_summary(rig: Rig) -> None:
    rig.bridge.enable([0.0] * 8)
    time.sleep(0.3)
    fig = rig.bridge.figures()
    assert fig["cycle_hz"] == 250.0 and fig["cycles"] > 20
    assert fig["bus_load_pct"] == {"can0": 33.9, "can1": 33.9}  # 1355 bit x 250 Hz on 1 Mbit/s
    assert 0.0 < fig["complete_cycles_pct"] <= 100.0 and fig["faults"] == []
