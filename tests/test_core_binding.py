"""The C core's binding surface: its name tables and the one exception type for core statuses."""

from __future__ import annotations

import ast
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from cspr import _core
from cspr.bus import contract


def test_names_come_from_the_c_tables_and_match_the_bus_contract() -> None:
    names = _core.names()
    assert names["commands"] == contract.VERBS
    assert names["modes"] == contract.MODES
    assert names["faults"] == contract.FAULTS
    assert names["stop_reasons"] == contract.STOP_REASONS
    # events the Python service emits (a command it handled, its link to the bus, a motion a restart lost); the loop
    # itself never does
    assert names["event_kinds"] + ("command", "link_lost", "link_restored", "motion_lost") == contract.EVENT_KINDS
    assert names["td_methods"] == ("centroid", "enumeration", "closed_form")
    assert names["statuses"] == tuple(_core.status_name(i) for i in range(_core.STATUS_COUNT))
    assert all(isinstance(v, tuple) for v in names.values())


def test_core_statuses_raise_one_exception_type_that_old_except_clauses_still_catch() -> None:
    with pytest.raises(_core.CoreError) as info:
        _core.check_status(2, "td")
    err = info.value
    assert isinstance(err, ValueError)  # today's callers catch ValueError
    assert (err.code, err.name) == (2, "infeasible")
    assert err.message == _core.status_message(2)
    assert str(err) == f"td: {_core.status_message(2)}"
    assert _core.check_status(0) is None and _core.check_status(1) is None  # ok, degenerate: success


def test_motion_planning_failure_is_a_core_error() -> None:
    svc = _service()
    bad_limits = {"v_max_lin": -1.0, "a_max_lin": 1.0, "v_max_ang": 1.0, "a_max_ang": 1.0, "dwell_s": 0.0}
    with pytest.raises(_core.CoreError) as info:
        _core.svc_send(svc, 1, 1, [list(HOME), [0.1, 0.0, 2.0, 0.0, 0.0, 0.0]], bad_limits, 0.0)
    assert info.value.name == "invalid_input" and str(info.value).startswith("motion planning: ")


HOME = (0.0, 0.0, 2.0, 0.0, 0.0, 0.0)


def _service():
    """A control service loop (not started) on the simulated CoGiRo, as `cspr core` builds it."""
    from cspr.bus import BusConfig
    from cspr.core_service import ControlService
    from cspr.robot import Robot

    return ControlService(Robot.load("cogiro"), BusConfig())._svc


def _wait(pred, timeout_s: float = 5.0) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.005)
    return False


def test_external_drives_through_the_ring_fault_without_samples_and_run_on_them() -> None:
    """The loop on ring drives: no sample -> drive fault, brakes commanded; samples from a bridge thread -> after a
    reset the loop holds the pose and commands finite torques (about r * t_static per motor)."""
    svc = _service()
    m = _core.svc_info(svc)["m"]
    ring = _core.drive_ring_new(m, 20)
    _core.svc_attach_drives(svc, ring)
    with pytest.raises(_core.CoreError):
        _core.svc_attach_drives(svc, ring)  # once only
    assert _core.svc_start(svc)["status"] == 0
    try:
        torque = np.zeros(m)
        assert _wait(lambda: _core.svc_info(svc)["mode"] == "faulted"), _core.svc_info(svc)
        assert _wait(lambda: _core.drive_ring_pop(ring, torque) == 1), "a brake command reaches the bridge"
        tel = _core.svc_poll_telemetry(svc, 256)
        assert "drive_fault" in contract.names_from_bits(tel[-1]["stop_reasons"], contract.STOP_REASONS)
        # a bridge: the drives hold the motors where the homing put them (q = 0 at home, no stretch)
        stop = threading.Event()
        zeros = np.zeros(m)

        def bridge() -> None:
            seq = 0
            while not stop.is_set():
                seq += 1
                _core.drive_ring_push(ring, seq, time.monotonic_ns(), zeros, zeros, None, 0)
                time.sleep(0.0005)

        th = threading.Thread(target=bridge, daemon=True)
        th.start()
        try:
            time.sleep(0.05)
            _core.svc_send(svc, 99, 7, None, None, 0.0)  # reset
            assert _wait(lambda: _core.svc_info(svc)["mode"] == "idle")
            got = []
            assert _wait(lambda: _core.drive_ring_pop(ring, torque) == 0 and got.append(torque.copy()) is None)
            # holding ~91 kg on 8 cables: every motor pulls (t >= t_min > 0), finite, within the torque limit
            assert np.all(np.isfinite(got[-1])) and np.all(got[-1] > 0.0), got[-1]
        finally:
            stop.set()
            th.join()
        info = _core.drive_ring_info(ring)
        assert info["m"] == m and info["stale_ticks"] > 0  # the first ticks ran without samples
    finally:
        _core.svc_stop(svc)


def test_the_stub_lists_every_function_of_the_module() -> None:
    """backend/cspr/_core.pyi is the typed surface of the binding: nothing missing, nothing stale."""
    stub = ast.parse((Path(__file__).parents[1] / "backend" / "cspr" / "_core.pyi").read_text())
    in_stub = {n.name for n in stub.body if isinstance(n, ast.FunctionDef)}
    in_module = {n for n in dir(_core) if not n.startswith("_") and callable(getattr(_core, n))}
    in_module -= {n for n in in_module if isinstance(getattr(_core, n), type)}  # CoreError is a class
    assert in_stub == in_module
    constants = {n.target.id for n in stub.body if isinstance(n, ast.AnnAssign) and isinstance(n.target, ast.Name)}
    assert constants == {n for n in dir(_core) if n.isupper()}
    assert {"drive_faults", "outcomes"} <= set(_core.names())
    assert _core.names()["outcomes"] == ("", "completed", "aborted", "fault", "estop")


def test_the_service_remembers_how_the_last_motion_ended_in_svc_info_and_the_state() -> None:
    from cspr.bus import BusConfig
    from cspr.core_service import ControlService
    from cspr.robot import Robot

    cs = ControlService(Robot.load("cogiro"), BusConfig())
    state = cs.state_message()
    contract.validate("state", state)
    assert state["last_motion"] is None  # no motion has finished yet
    svc = cs._svc
    assert _core.svc_start(svc)["status"] == 0
    try:
        quick = {"v_max_lin": 1.0, "a_max_lin": 2.0, "v_max_ang": 0.3, "a_max_ang": 0.3, "dwell_s": 0.0}
        here = _core.svc_held_pose(svc)
        there = [here[0] + 0.05, *here[1:]]
        home = _core.names()["commands"].index("home") + 1
        assert _core.svc_send(svc, 41, home, [here, there], quick, 0.0)
        assert _wait(lambda: _core.svc_info(svc)["last_motion_outcome"] == "completed", 10.0), _core.svc_info(svc)
        info = _core.svc_info(svc)
        assert info["last_motion_id"] == 41 and info["mode"] == "idle"
        assert 0.3 < info["last_motion_t"] < 10.0  # a 5 cm move: well under a second of loop time, plus start-up
        state = cs.state_message()
        contract.validate("state", state)
        assert state["last_motion"]["id"] == 41 and state["last_motion"]["outcome"] == "completed"
    finally:
        _core.svc_stop(svc)


def test_the_loop_counts_every_period_as_a_tick_or_a_skipped_one_in_svc_info_and_the_state() -> None:
    """Issue #11 item 5: after an overrun the loop skips the missed deadlines (counted), it does not run them back to
    back. Over a wall-clock interval of the running service loop, ticks + skipped_periods grows by the number of
    periods in it (on this loaded machine overruns happen; ticks alone would fall short of the periods then), and
    the state message carries the same counters."""
    from cspr.bus import BusConfig
    from cspr.core_service import ControlService
    from cspr.robot import Robot

    cs = ControlService(Robot.load("cogiro"), BusConfig())
    svc = cs._svc
    rate = cs.opt.rate_hz
    assert _core.svc_start(svc)["status"] == 0
    try:
        assert _wait(lambda: _core.svc_info(svc)["ticks"] > 100)
        a, t_a = _core.svc_info(svc), time.monotonic()
        time.sleep(1.0)
        b, t_b = _core.svc_info(svc), time.monotonic()
        state = cs.state_message()
    finally:
        _core.svc_stop(svc)
    periods = (t_b - t_a) * rate
    counted = (b["ticks"] + b["skipped_periods"]) - (a["ticks"] + a["skipped_periods"])
    skipped = b["skipped_periods"] - a["skipped_periods"]
    print(
        f"\nloop over {t_b - t_a:.3f} s: {b['ticks'] - a['ticks']} ticks, {skipped} skipped after "
        f"{b['overruns'] - a['overruns']} overruns, {periods:.0f} periods"
    )
    # the reads themselves are not atomic with the loop: a few periods either way, and a stall still under way at
    # the second read is counted only when it ends (up to 40 periods, 20 ms, allowed)
    assert abs(counted - periods) <= 0.01 * periods + 40
    assert b["skipped_periods"] >= b["overruns"] >= 0  # an overrun skips at least the deadline it ran over
    contract.validate("state", state)
    loop = state["loop"]
    assert set(loop) == {"ticks", "overruns", "skipped_periods"}
    assert loop["ticks"] >= b["ticks"] and loop["skipped_periods"] >= b["skipped_periods"]
