"""Controller robustness and honest figures (issue #11), end to end through cspr.simulation with the real C
trajectory, controller, plant and supervisor:

- the same-tick error: the logged error is |p_d(t_k) - p(t_k)| of the row's own desired pose, and the every-tick
  figures computed in C (peak error, max tension step per tick) agree with an every-tick log;
- the 300 kg payload with 10 % mass / 20 % friction mismatch: peak error <= 5 mm, no slack, tensions in bounds
  (the static wrench bias estimated from the measured tensions at the start);
- seeded random rotated waypoint sequences (tilts up to +-10 deg, several heights): no growing oscillation (the
  3-20 Hz band of the simulated tensions) and tracking within limits;
- without dry-friction feedforward: Table I finishes, worse tracked, with W t = f and t in [t_min, t_max] (the PID
  remainder the TD cannot balance applied at the motors); without that share, a controlled stop with its reason,
  never a silent hold and never a tension out of bounds.

Measured figures are printed (``pytest -s``). Kept short: a few simulated minutes in total.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from cspr import _core
from cspr.robot import Robot
from cspr.simulation import (
    FAULT_PID_SCALED,
    FAULT_TD_FAILED,
    FAULT_TD_HOLD,
    TABLE1_WAYPOINTS_DEG,
    ControllerGains,
    Mismatch,
    SimConfig,
    Simulator,
    random_rotated_waypoints,
    waypoints_from_degrees,
)
from scipy.signal import butter, sosfiltfilt

DT = 1.0 / SimConfig().rate_hz


@pytest.fixture(scope="module")
def robot() -> Robot:
    return Robot.load("cogiro")


def _every_tick(sim: Simulator, n: int) -> dict[str, np.ndarray]:
    """Start and run exactly n ticks logging every tick (named columns, per-cable blocks cut to m)."""
    sim.start()
    buf = np.zeros((n, _core.SIM_SAMPLE_DOUBLES))
    ran, logged = _core.sim_run(sim._sim, n, 10**12, 1, buf, None)
    assert ran == n and logged == n
    m = sim.robot.m
    out: dict[str, np.ndarray] = {}
    for name, off, length in _core.sim_fields():
        if length == _core.MAX_CABLES:
            length = m
        block = buf[:, off : off + length]
        out[name] = block[:, 0] if length == 1 else block
    return out


def test_error_is_against_the_desired_pose_of_the_same_tick(robot: Robot) -> None:
    """Row k holds the measurement of t_k and the desired state of the same tick: the logged error is recomputed
    from the row's own x_d and x, its time is k dt, and the C figures over every tick match the log."""
    wp = np.array([(0, 0, 2, 0, 0, 0), (0.6, -0.4, 2.3, math.radians(4), 0, math.radians(-6))])
    sim = Simulator(robot, wp)
    n = int((sim.duration_s + 0.3) / DT)
    c = _every_tick(sim, n)
    np.testing.assert_allclose(c["t"], np.arange(n) * DT, atol=1e-9)
    err = np.linalg.norm(c["x_d"][:, :3] - c["x"][:, :3], axis=1)
    np.testing.assert_allclose(c["err_pos"], err, rtol=0, atol=1e-12)
    # against the desired pose one tick later or earlier, the error of a moving platform is larger: the row is
    # synchronous (the old log compared p(t_k+1) with p_d(t_k+2) in effect)
    shifted = np.linalg.norm(c["x_d"][1:, :3] - c["x"][:-1, :3], axis=1)
    moving = np.linalg.norm(c["xd_d"][:-1, :3], axis=1) > 0.2
    assert np.sqrt(np.mean(err[:-1][moving] ** 2)) < np.sqrt(np.mean(shifted[moving] ** 2))
    # xdd_d is the derivative of xd_d
    fd = np.diff(c["xd_d"], axis=0) / DT
    np.testing.assert_allclose(fd, 0.5 * (c["xdd_d"][1:] + c["xdd_d"][:-1]), atol=2e-3)
    st = sim.state()["stats"]
    step = np.abs(np.diff(c["t_cmd"], axis=0)).max()
    print(
        f"\nsame-tick error: max {err.max() * 1e3:.3f} mm, rms {np.sqrt(np.mean(err**2)) * 1e3:.4f} mm; max "
        f"tension step per tick {step:.3f} N (C: {st['max_tension_step']:.3f} N)"
    )
    assert st["err_pos_max"] == pytest.approx(err.max(), rel=1e-12)
    assert st["max_tension_step"] == pytest.approx(step, rel=1e-9)
    assert st["err_ticks"] == n


def test_payload_300kg_with_mass_and_friction_mismatch(robot: Robot) -> None:
    """Issue #11 item 1: 300 kg, plant mass x1.1 and friction x1.2: peak error <= 5 mm, no slack or pushing cable."""
    wp = waypoints_from_degrees(TABLE1_WAYPOINTS_DEG)
    s = Simulator(robot, wp, payload_kg=300.0, mismatch=Mismatch(mass=1.1, friction=1.2)).run(log_every=100).summary
    print(
        f"\n300 kg, mass x1.1, friction x1.2: peak {s['tracking_error_max_mm']:.2f} mm, rms "
        f"{s['tracking_error_rms_mm']:.2f} mm, min margin to t_min {s['min_margin_to_t_min_N']:.1f} N, max step "
        f"{s['max_tension_step_N']:.2f} N/tick, simulated tension min {s['min_simulated_tension_N']:.1f} N"
    )
    assert s["tracking_error_max_mm"] <= 5.0
    assert s["slack_ticks"] == 0 and s["slack_substeps"] == 0 and s["min_simulated_tension_N"] > 0.0
    assert s["min_margin_to_t_min_N"] >= 0.0 and s["min_margin_to_t_max_N"] >= 0.0
    assert s["td_failures"] == 0 and s["finished"] and s["stop_reasons"] == []


def test_bias_estimate_off_sags_at_start(robot: Robot) -> None:
    """The same start without the static wrench estimate sags by centimetres (what the estimate removes): the test
    can fail in both directions."""
    wp = np.array([(0, 0, 2, 0, 0, 0), (0.1, 0, 2, 0, 0, 0)])
    kw = {"payload_kg": 300.0, "mismatch": Mismatch(mass=1.1)}
    on = Simulator(robot, wp, **kw).run(log_every=100, hold_s=0.5).summary
    off = Simulator(robot, wp, config=SimConfig(estimate_bias=False), **kw).run(log_every=100, hold_s=0.5).summary
    print(
        f"\nstart with 300 kg and mass x1.1: peak {on['tracking_error_max_mm']:.2f} mm, "
        f"without the estimate {off['tracking_error_max_mm']:.2f} mm"
    )
    assert on["tracking_error_max_mm"] < 2.0
    assert off["tracking_error_max_mm"] > 3.0 * on["tracking_error_max_mm"]


BAND = butter(4, [3.0, 20.0], btype="band", fs=1.0 / DT, output="sos")


def _band_ptp(robot: Robot, columns: dict[str, np.ndarray]) -> np.ndarray:
    """Largest peak-to-peak [N] over the cables of the 3-20 Hz band of the simulated tensions (every tick), per
    second of the run (the first and the last second left out: the zero-phase filter's edges)."""
    band = sosfiltfilt(BAND, columns["t_sim"][:, : robot.m], axis=0)
    sec = int(1.0 / DT)
    return np.array([np.ptp(band[k : k + sec], axis=0).max() for k in range(sec, len(band) - sec, sec)])


OSC_LIMIT_N = 25.0  # 3-20 Hz tension amplitude p-p per second; the growing oscillation of the issue reached 54 N


@pytest.mark.parametrize("seed", [11, 12])
def test_random_rotated_waypoints_no_oscillation(robot: Robot, seed: int) -> None:
    """Issue #11 item 3: seeded random rotated waypoints (tilts up to +-10 deg, heights 1.8 / 2.2 / 2.6 m). Fails on
    oscillation (peak-to-peak of the 3-20 Hz band of the simulated tensions, per second, and its growth towards a
    waypoint) or on tracking above the limits."""
    wp = random_rotated_waypoints(seed)
    sim = Simulator(robot, wp)
    res = sim.run(log_every=1, hold_s=0.5)
    c, s = res.columns, res.summary
    ptp = _band_ptp(robot, c)
    print(
        f"\nrandom rotated waypoints (seed {seed}): peak {s['tracking_error_max_mm']:.3f} mm, rms "
        f"{s['tracking_error_rms_mm']:.3f} mm, orientation {s['orientation_error_max_deg']:.3f} deg; 3-20 Hz "
        f"tension amplitude p-p per second: max {ptp.max():.1f} N, last {ptp[-1]:.1f} N"
    )
    assert s["td_failures"] == 0 and s["finished"] and s["stop_reasons"] == []
    assert s["tracking_error_max_mm"] < 1.0 and s["orientation_error_max_deg"] < 0.05
    assert ptp.max() < OSC_LIMIT_N
    assert ptp[-1] < 5.0  # and at rest it is gone


def test_oscillation_check_fails_with_a_bad_gain(robot: Robot) -> None:
    """The check above can fail: the same seeded motion (seed 11) with Kp, Ki, Kd all x10 (20 dB, just under the
    linearised loop's least margin at rest, 21.3 dB: in motion, with Coulomb friction and the TD's bounds, the
    margin is smaller) grows a 6 Hz oscillation far above the limit (measured 613 N p-p; 8.5 N with the defaults)."""
    g = ControllerGains()
    bad = ControllerGains(kp=[10 * v for v in g.kp], ki=[10 * v for v in g.ki], kd=[10 * v for v in g.kd])
    res = Simulator(robot, random_rotated_waypoints(11), gains=bad).run(log_every=1, hold_s=0.5)
    ptp = _band_ptp(robot, res.columns)
    k = int(np.argmax(ptp)) + 1  # that second of the run (the first is left out)
    sec = int(1.0 / DT)
    seg = res.columns["t_sim"][k * sec : (k + 1) * sec, : robot.m]
    cable = int(np.argmax(np.ptp(seg, axis=0)))
    spectrum = np.abs(np.fft.rfft(seg[:, cable] - seg[:, cable].mean()))
    f_peak = float(np.fft.rfftfreq(sec, DT)[np.argmax(spectrum)])
    print(f"\ngains x10, seed 11: 3-20 Hz tension amplitude p-p up to {ptp.max():.0f} N at {f_peak:.1f} Hz")
    assert ptp.max() > 4 * OSC_LIMIT_N and 3.0 <= f_peak <= 20.0


def test_without_dry_friction_feedforward_finishes(robot: Robot) -> None:
    """Issue #11 item 2: without dry-friction feedforward Table I finishes, worse tracked (the paper's observation,
    Sec. IV-B), not failed. Every logged tick's commanded tensions balance the TD's wrench (W(x_d) t = f) within
    [t_min, t_max]; the part of the correction the cables cannot carry went to the motors (within F_s each), no
    cable went slack. Bounds: peak < 15 mm, rms < 2.5 mm (measured 11.2 / 1.67 mm), and at least 10x the peak with
    the feedforward (0.24 mm)."""
    wp = waypoints_from_degrees(TABLE1_WAYPOINTS_DEG)
    res = Simulator(robot, wp, gains=ControllerGains(dry_friction_ff=False)).run(log_every=20)
    s, c = res.summary, res.columns
    with_ff = Simulator(robot, wp).run(log_every=200).summary
    faults = c["faults"].astype(int)
    print(
        f"\nTable I without dry-friction feedforward: peak {s['tracking_error_max_mm']:.2f} mm, rms "
        f"{s['tracking_error_rms_mm']:.2f} mm (with it {with_ff['tracking_error_max_mm']:.2f} / "
        f"{with_ff['tracking_error_rms_mm']:.2f} mm); PID saturated {s['pid_scaled_ticks']} ticks, motor-side share "
        f"{s['motor_side_ticks']} ticks, min simulated tension {s['min_simulated_tension_N']:.0f} N, max step "
        f"{s['max_tension_step_N']:.1f} N/tick"
    )
    assert s["finished"] and s["stop_reasons"] == [] and s["td_failures"] == 0
    assert s["tracking_error_max_mm"] < 15.0 and s["tracking_error_rms_mm"] < 2.5
    assert s["tracking_error_max_mm"] > 10.0 * with_ff["tracking_error_max_mm"]
    assert s["min_margin_to_t_min_N"] >= 0.0 and s["min_margin_to_t_max_N"] >= 0.0
    assert s["slack_ticks"] == 0 and s["min_simulated_tension_N"] > 0.0
    assert not np.any(faults & (FAULT_TD_HOLD | FAULT_TD_FAILED))
    # most saturated ticks used the motor-side share (the others: a winding winch near t_min, whose cable the share
    # would have taken below t_min, blocked it); without it the same run does not finish (the test below)
    assert 0.5 * s["pid_scaled_ticks"] < s["motor_side_ticks"] <= s["pid_scaled_ticks"]
    t_cmd, f = c["t_cmd"], c["f"]
    assert np.all(t_cmd >= robot.t_min - 1e-9) and np.all(t_cmd <= robot.t_max + 1e-9)
    worst = 0.0
    for k in range(0, len(t_cmd), 5):
        W = robot.wrench_matrix(c["x_d"][k])
        worst = max(worst, float(np.abs(W @ t_cmd[k] - f[k]).max() / max(1.0, np.abs(f[k]).max())))
    assert worst < 1e-9, f"W t != f: relative residual {worst:.3g}"


def test_without_dry_friction_feedforward_nor_motor_side_share_stops_defined(robot: Robot) -> None:
    """The cause, shown: with the remainder dropped instead (motor_side_limit 0, the policy before), the unwinding
    winches stick at Table I's corner and the motion ends in a controlled stop on tracking_error: a defined end
    (the path at rest, the correction saturated rather than dropped, tensions in bounds), never a silent hold."""
    wp = waypoints_from_degrees(TABLE1_WAYPOINTS_DEG)
    gains = ControllerGains(dry_friction_ff=False, motor_side_limit=0.0)
    res = Simulator(robot, wp, gains=gains).run(log_every=20)
    s = res.summary
    faults = res.columns["faults"].astype(int)
    print(
        f"\nwithout the feedforward nor the motor-side share: peak {s['tracking_error_max_mm']:.1f} mm, stop reasons "
        f"{s['stop_reasons']}, finished {s['finished']}"
    )
    assert not s["finished"] and s["stop_reasons"] == ["tracking_error"] and s["motor_side_ticks"] == 0
    assert s["min_tension_N"] >= robot.t_min.min() - 1e-9 and s["max_tension_N"] <= robot.t_max.max() + 1e-9
    assert s["min_margin_to_t_min_N"] >= 0.0 and s["slack_ticks"] == 0
    assert not np.any(faults & FAULT_TD_HOLD)  # never the silent hold of old
    assert res.columns["phase"][-1] == 0 and not res.columns["xd_d"][-1].any()
    assert s["governor_ticks"] > 0 and s["pid_scaled_ticks"] > 0 and np.any(faults & FAULT_PID_SCALED)
    assert s["tracking_error_max_mm"] < 80.0
