"""Drives as data: the EDS round trip, the [drives] table, the bus-load arithmetic, the CiA 402 tables."""

from __future__ import annotations

import filecmp
import os
from pathlib import Path

import canopen
import pytest
from cspr.drives import cia402
from cspr.drives.cia402 import State
from cspr.drives.config import BusLoadError, DrivesConfig, check_bus_load, frame_bits, load_drives_config
from cspr.drives.od import DEFAULT_EDS, PDO_OBJECTS, mapping_entry, write_eds
from cspr.drives.rt import resolve_cpu
from cspr.robot import Robot

ROBOT_FILE = Robot.load("cogiro").source_path


def _config(**changes: object) -> DrivesConfig:
    base = load_drives_config(ROBOT_FILE).model_dump()
    base.update(changes)
    return DrivesConfig.model_validate(base)


def test_committed_eds_is_what_the_code_builds(tmp_path: Path) -> None:
    fresh = tmp_path / "fresh.eds"
    write_eds(fresh)
    assert filecmp.cmp(fresh, DEFAULT_EDS, shallow=False), "regenerate: python -m cspr.drives.od"


def test_eds_round_trips_through_import_od() -> None:
    od = canopen.import_od(str(DEFAULT_EDS), node_id=5)
    for obj in PDO_OBJECTS.values():
        var = od[obj.index]
        assert var.pdo_mappable and len(var) == obj.bits, obj.name
    assert od[0x1800][1].default == 0x185 and od[0x1401][1].default == 0x305  # $NODEID relative COB-IDs
    assert od[0x1A00][1].default == mapping_entry(PDO_OBJECTS["statusword"])
    assert od[0x1600][2].default == mapping_entry(PDO_OBJECTS["target_torque"])
    assert od[0x1017].data_type == canopen.objectdictionary.UNSIGNED16
    assert od[0x6077].unit == "per mille of rated torque"
    for index in (0x1001, 0x1016, 0x603F, 0x6040, 0x6041, 0x6060, 0x6061, 0x6064, 0x606C, 0x6071, 0x608F, 0x6091):
        assert index in od


def test_cogiro_drives_table() -> None:
    cfg = load_drives_config(ROBOT_FILE)
    assert cfg.m == 8 and [b.name for b in cfg.bus] == ["can0", "can1"]
    assert sorted(c for b in cfg.bus for c in b.cables) == list(range(8))
    # scaling from [winch]: 2^20 counts per motor turn, gear 3, 120 N m limit
    assert cfg.scaling.counts_per_rev == 1 << 20 and cfg.scaling.gear_ratio == 3.0
    assert cfg.scaling.nm_per_unit == pytest.approx(0.030)
    assert cfg.eds == DEFAULT_EDS


def test_frame_bits_classic_worst_case() -> None:
    assert frame_bits(8, worst_case=False) == 111 and frame_bits(8) == 135  # issue #13: 111-135 us at 1 Mbit/s
    assert frame_bits(0) == 55


def test_bus_load_refuses_8_drives_at_1khz_on_one_bus() -> None:
    one_bus = [{"name": "can0", "channel": "can0", "node_ids": list(range(1, 9)), "cables": list(range(8))}]
    cfg = _config(cycle_hz=1000.0, bus=one_bus)
    with pytest.raises(BusLoadError) as err:
        check_bus_load(cfg)
    msg = str(err.value)
    # the arithmetic is in the message: 55 + 8 x (95 + 115 + 115) = 2655 bit per cycle
    assert "2655 bit per cycle" in msg and "265.5 %" in msg and "8 drives at 1000 Hz" in msg
    (load,) = err.value.loads
    assert load.load == pytest.approx(2655 * 1000 / 1e6)
    # the 1 kHz refusal holds with CAN's best case too (no stuffing): 219.9 %
    assert load.best_load > 1.0


def test_bus_load_accepts_2_buses_of_4_at_500hz() -> None:
    loads = check_bus_load(_config(cycle_hz=500.0))
    assert [round(ld.load, 4) for ld in loads] == [0.6775, 0.6775]
    with pytest.raises(BusLoadError):
        check_bus_load(_config(cycle_hz=1000.0))  # 135.5 % each


def test_config_refusals() -> None:
    with pytest.raises(ValueError, match="exactly one drive"):
        _config(bus=[{"name": "can0", "channel": "c", "node_ids": [1, 2], "cables": [0, 2]}])
    with pytest.raises(ValueError, match="must map target_position"):
        _config(mode="csp")
    with pytest.raises(ValueError, match="8"):
        _config(pdo={"rpdo": [["controlword", "target_position", "target_torque", "controlword"]]})
    with pytest.raises(ValueError, match="heartbeat_timeout_ms"):
        _config(heartbeat_timeout_ms=50)


def test_statusword_table_decodes_what_the_drive_sends() -> None:
    for state in State:
        assert cia402.decode_statusword(cia402.statusword_of(state)) is state
    assert cia402.decode_statusword(0x0237) is State.OPERATION_ENABLED  # bit 4 voltage, bit 9 remote


def test_state_walk_reaches_operation_enabled_and_back() -> None:
    """The master's walk (WALK) driving the drive's table (TRANSITIONS): 2, 3, 4 then quick stop 11, 12."""
    state, cw, taken = State.SWITCH_ON_DISABLED, 0, []
    for _ in range(5):
        new_cw = cia402.controlword_toward(State.OPERATION_ENABLED, state)
        state, t = cia402.next_state(state, new_cw, cw)
        cw = new_cw
        if t is not None:
            taken.append(t)
    assert state is State.OPERATION_ENABLED and taken == [2, 3, 4]
    for wanted in (State.QUICK_STOP_ACTIVE, State.SWITCH_ON_DISABLED):
        new_cw = cia402.controlword_toward(wanted, state)
        state, t = cia402.next_state(state, new_cw, cw)
        cw = new_cw
        taken.append(t)
    assert state is State.SWITCH_ON_DISABLED and taken[-2:] == [11, 12]
    # a fault is left only by a rising edge of bit 7; holding bit 7 high does nothing more
    assert cia402.next_state(State.FAULT, 0x0080, 0x0000) == (State.SWITCH_ON_DISABLED, 15)
    assert cia402.next_state(State.FAULT, 0x0080, 0x0080) == (State.FAULT, None)
    assert cia402.controlword_toward(State.OPERATION_ENABLED, State.FAULT) == 0x0000  # the walk never resets


def test_rt_cpu_setting_and_its_resolution() -> None:
    """``[drives] rt_cpu``: "auto" (default) is the highest-numbered CPU allowed other than the loop's, a number is
    that CPU, "off" no affinity; anything else is refused at load."""
    assert _config().rt_cpu == "auto"
    assert _config(rt_cpu=0).rt_cpu == 0 and _config(rt_cpu="off").rt_cpu == "off"
    for bad in (-1, "any", 1.5):
        with pytest.raises(ValueError, match="rt_cpu"):
            _config(rt_cpu=bad)
    allowed = sorted(os.sched_getaffinity(0))
    assert resolve_cpu("auto") == allowed[-1]
    assert resolve_cpu("auto", avoid=allowed[-1]) == (allowed[-2] if len(allowed) > 1 else allowed[-1])
    assert resolve_cpu(0) == 0 and resolve_cpu("off") is None
