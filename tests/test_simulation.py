"""The simulated CoGiRo under the dual-space feedforward controller, end to end through cspr.simulation (the real
C trajectory, controller, plant and supervisor): static hold, a pure vertical move against the analytic quintic and
the inverse dynamics, the paper's Table I sequence (nominal, 300 kg payload, model mismatch, the dry-friction
ablation), seeded determinism, pause / resume, and the motions refused before they start.

Measured figures are printed (``pytest -s`` shows them).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from cspr import _core
from cspr.robot import Robot
from cspr.simulation import (
    FAULT_TD_FAILED,
    TABLE1_WAYPOINTS_DEG,
    ControllerGains,
    Mismatch,
    MotionLimits,
    SimConfig,
    SimulationInputError,
    Simulator,
    waypoints_from_degrees,
)
from cspr.tension_distribution import distribute
from pydantic import ValidationError

HOME = (0.0, 0.0, 2.0, 0.0, 0.0, 0.0)
RATE_HZ = SimConfig().rate_hz
DT = 1.0 / RATE_HZ
PER_CABLE = {"t_cmd", "t_sim", "torque", "q_d", "q_meas"}
PHASE_HOLD, PHASE_RUN, PHASE_RAMP_DOWN, PHASE_RAMP_UP = 0, 1, 2, 3


@pytest.fixture(scope="module")
def robot() -> Robot:
    return Robot.load("cogiro")


# --- running the C simulation tick by tick -------------------------------------------------------------------------
def _columns(rows: np.ndarray, m: int) -> dict[str, np.ndarray]:
    """Log rows (n, SIM_SAMPLE_DOUBLES) -> named columns, per-cable blocks cut to m (the layout of sim.h)."""
    out = {}
    for name, off, length in _core.sim_fields():
        if length == _core.MAX_CABLES and name in PER_CABLE:
            length = m
        block = rows[:, off : off + length]
        out[name] = block[:, 0] if length == 1 else block
    return out


def run_ticks(sim: Simulator, n: int) -> dict[str, np.ndarray]:
    """Run exactly n ticks (no early stop) logging every tick, with cspr._core.sim_run on the simulator's handle."""
    buf = np.zeros((n, _core.SIM_SAMPLE_DOUBLES))
    ran, logged = _core.sim_run(sim._sim, n, 10**12, 1, buf, None)
    assert ran == n and logged == n
    return _columns(buf, sim.robot.m)


def concat(parts: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}


@dataclasses.dataclass
class RunStats:
    """Per-tick figures of a whole run, accumulated chunk by chunk (a full per-tick log of Table I is 340 MB)."""

    ticks: int = 0
    t_cmd_min: float = math.inf
    t_cmd_max: float = -math.inf
    t_sim_min: float = math.inf
    max_step: float = 0.0  # [N per tick]
    err_max_mm: float = 0.0
    err_sq_sum: float = 0.0
    ori_max_deg: float = 0.0
    td_failed_ticks: int = 0
    slack_ticks: int = 0

    @property
    def err_rms_mm(self) -> float:
        return math.sqrt(self.err_sq_sum / self.ticks)


def run_streaming(sim: Simulator, hold_s: float = 1.0, chunk: int = 10000) -> tuple[RunStats, dict]:
    """Start and run for as long as Simulator.run does (motion + hold_s + two stop ramps + 10 ms), accumulating
    per-tick statistics."""
    n_total = math.ceil((sim.duration_s + hold_s + 2 * sim.config.stop_time_s + 0.01) * RATE_HZ)
    stats = RunStats()
    last_t = None
    sim.start()
    while stats.ticks < n_total:
        n = min(chunk, n_total - stats.ticks)
        c = run_ticks(sim, n)
        t_cmd = c["t_cmd"] if last_t is None else np.vstack([last_t, c["t_cmd"]])
        stats.max_step = max(stats.max_step, float(np.abs(np.diff(t_cmd, axis=0)).max(initial=0.0)))
        last_t = c["t_cmd"][-1:]
        stats.t_cmd_min = min(stats.t_cmd_min, float(c["t_cmd"].min()))
        stats.t_cmd_max = max(stats.t_cmd_max, float(c["t_cmd"].max()))
        stats.t_sim_min = min(stats.t_sim_min, float(c["t_sim"].min()))
        err_mm = c["err_pos"] * 1e3
        stats.err_max_mm = max(stats.err_max_mm, float(err_mm.max()))
        stats.err_sq_sum += float(np.sum(err_mm**2))
        stats.ori_max_deg = max(stats.ori_max_deg, float(np.degrees(c["err_ori"].max())))
        stats.td_failed_ticks += int(np.count_nonzero(c["faults"].astype(int) & FAULT_TD_FAILED))
        stats.slack_ticks += int(np.count_nonzero(c["slack_mask"]))
        stats.ticks += n
    return stats, sim.state()


# --- static hold ---------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("n_waypoints", [1, 2])
def test_static_hold(robot: Robot, n_waypoints: int) -> None:
    sim = Simulator(robot, np.array([HOME] * n_waypoints))
    assert sim.duration_s == 0.0
    res = sim.run(log_every=1, hold_s=3.0)
    c = res.columns
    assert c["t"][-1] >= 3.0
    x = c["x"]
    drift_mm = np.abs(x[:, :3] - np.array(HOME[:3])).max() * 1e3
    ori_deg = np.degrees(c["err_ori"].max())
    W = robot.wrench_matrix(HOME)
    td = distribute(W, robot.static_wrench(HOME), robot.t_min, robot.t_max)
    assert td.ok
    dt_sim = np.abs(c["t_sim"] - td.tensions).max()
    dt_cmd = np.abs(c["t_cmd"] - td.tensions).max()
    print(
        f"\nstatic hold ({n_waypoints} waypoint(s), {c['t'][-1]:.2f} s): drift {drift_mm:.3g} mm, "
        f"{ori_deg:.3g} deg; |t_sim - TD| {dt_sim:.3g} N, |t_cmd - TD| {dt_cmd:.3g} N"
    )
    assert drift_mm < 0.1
    assert c["err_pos"].max() < 0.1e-3
    assert ori_deg < 0.01
    assert dt_sim < 3.0 and dt_cmd < 3.0
    assert res.summary["td_failures"] == 0 and res.summary["finished"]
    assert np.all(c["xd_d"] == 0.0) and np.all(c["x_d"] == np.array(HOME))


# --- pure vertical move --------------------------------------------------------------------------------------------
def test_vertical_move(robot: Robot) -> None:
    z0, z1 = 1.5, 2.5
    sim = Simulator(robot, np.array([[0, 0, z0, 0, 0, 0], [0, 0, z1, 0, 0, 0]], dtype=float))
    lim = MotionLimits()
    dz = z1 - z0
    # cspr/trajectory.h: T = max(|d| 1.875 / v_max, sqrt(|d| 5.7735 / a_max)) (10 / sqrt(3) = 5.7735)
    T = max(dz * 1.875 / lim.v_max_lin, math.sqrt(dz * (10.0 / math.sqrt(3.0)) / lim.a_max_lin))
    assert sim.duration_s == pytest.approx(T, rel=1e-12)
    sim.start()
    c = run_ticks(sim, round((T + 1.0) * RATE_HZ))
    assert sim.state()["finished"]
    # desired trajectory vs the analytic quintic (at nominal speed the path time is the time)
    sigma = c["sigma"]
    np.testing.assert_allclose(sigma, np.minimum(c["t"], T), rtol=0, atol=1e-9)
    tau = sigma / T
    z_d = z0 + dz * (10 * tau**3 - 15 * tau**4 + 6 * tau**5)
    zd_d = dz * (30 * tau**2 - 60 * tau**3 + 30 * tau**4) / T
    zdd_d = dz * (60 * tau - 180 * tau**2 + 120 * tau**3) / T**2
    np.testing.assert_allclose(c["x_d"][:, 2], z_d, rtol=0, atol=1e-12)
    np.testing.assert_allclose(c["xd_d"][:, 2], zd_d, rtol=0, atol=1e-12)
    assert np.all(c["x_d"][:, [0, 1, 3, 4, 5]] == 0.0)
    # tracking
    e = c["x"] - c["x_d"]
    ez_mm = np.abs(e[:, 2]).max() * 1e3
    exy_mm = np.abs(e[:, :2]).max() * 1e3
    ori_deg = np.degrees(c["err_ori"].max())
    # the feedforward: F = M (a_c - g) with a_c = (0, 0, zdd) exactly (no rotation, so the COM offset only adds the
    # moment (R c) x F about P, R = I)
    M = robot.mass
    F = np.zeros((len(z_d), 3))
    F[:, 2] = M * (9.81 + zdd_d)
    ff = c["f_ff"]
    rel_fz = np.abs(ff[:, 2] - F[:, 2]).max() / F[:, 2].min()
    np.testing.assert_allclose(ff[:, 3:], np.cross(robot.com, F), rtol=0, atol=1e-9 * M * 9.81)
    np.testing.assert_allclose(ff[:, :2], 0.0, rtol=0, atol=1e-9 * M * 9.81)  # the bias estimate: rounding only
    pid_rel = np.abs(c["f"][:, 2] - ff[:, 2]).max() / F[:, 2].min()
    print(
        f"\nvertical move {z0} -> {z1} m in T = {T:.4f} s: |z - z_d| max {ez_mm:.3g} mm, xy {exy_mm:.3g} mm, "
        f"orientation {ori_deg:.3g} deg; f_ff_z vs M (g + zdd_d) {rel_fz:.2g} relative; PID share of f_z up to "
        f"{100 * pid_rel:.2f} %; |z_d - quintic| {np.abs(c['x_d'][:, 2] - z_d).max():.2g} m"
    )
    assert rel_fz < 1e-6
    assert ez_mm < 1.0
    assert exy_mm < 0.1
    assert ori_deg < 0.01
    assert pid_rel < 0.05
    assert np.abs(c["x"][-1, 2] - z1) < 0.5e-3


# --- the paper's Table I sequence ----------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def table1() -> np.ndarray:
    return waypoints_from_degrees(TABLE1_WAYPOINTS_DEG)


@pytest.fixture(scope="module")
def table1_nominal(robot: Robot, table1: np.ndarray) -> tuple[RunStats, dict]:
    return run_streaming(Simulator(robot, table1))


def _bounds_ok(robot: Robot, lo: float, hi: float) -> bool:
    return lo >= robot.t_min.min() and hi <= robot.t_max.max()


def test_table1_nominal(robot: Robot, table1_nominal: tuple[RunStats, dict]) -> None:
    s, st = table1_nominal
    print(
        f"\nTable I nominal ({s.ticks * DT:.1f} s, per tick): TD failures {st['td_failures']}, tensions "
        f"[{s.t_cmd_min:.1f}, {s.t_cmd_max:.1f}] N, max step {s.max_step:.3f} N/tick, tracking error max "
        f"{s.err_max_mm:.3f} mm rms {s.err_rms_mm:.3f} mm, orientation max {s.ori_max_deg:.4f} deg, simulated "
        f"tension min {s.t_sim_min:.1f} N, slack ticks {s.slack_ticks}"
    )
    assert st["td_failures"] == 0 and s.td_failed_ticks == 0
    assert _bounds_ok(robot, s.t_cmd_min, s.t_cmd_max)
    assert s.max_step < 2.0
    assert s.err_max_mm < 1.5
    assert s.err_rms_mm < 0.5
    assert st["finished"] and st["stop_reasons"] == 0
    assert s.slack_ticks == 0 and st["slack_events"] == 0


@pytest.mark.parametrize(
    ("label", "kwargs"),
    [
        ("payload 300 kg", {"payload_kg": 300.0}),
        ("mismatch mass 1.1 friction 1.2", {"mismatch": Mismatch(mass=1.1, friction=1.2)}),
    ],
)
def test_table1_robust(robot: Robot, table1: np.ndarray, label: str, kwargs: dict) -> None:
    res = Simulator(robot, table1, **kwargs).run()
    sm = res.summary
    print(
        f"\nTable I {label}: TD failures {sm['td_failures']}, tensions [{sm['min_tension_N']:.1f}, "
        f"{sm['max_tension_N']:.1f}] N (simulated min {sm['min_simulated_tension_N']:.1f} N), tracking error max "
        f"{sm['tracking_error_max_mm']:.3f} mm rms {sm['tracking_error_rms_mm']:.3f} mm, slack substeps "
        f"{sm['slack_substeps']}, finished {sm['finished']}"
    )
    assert sm["td_failures"] == 0
    assert _bounds_ok(robot, sm["min_tension_N"], sm["max_tension_N"])
    assert sm["slack_substeps"] == 0 and sm["min_simulated_tension_N"] > 0.0
    assert sm["tracking_error_max_mm"] < 15.0
    assert sm["finished"] and sm["stop_reasons"] == []


def test_table1_without_dry_friction_feedforward(
    robot: Robot, table1: np.ndarray, table1_nominal: tuple[RunStats, dict]
) -> None:
    """The paper (Sec. IV-B): neglecting the winches' dry friction gives a large tracking error."""
    nominal, _ = table1_nominal
    s, st = run_streaming(Simulator(robot, table1, gains=ControllerGains(dry_friction_ff=False)))
    ratio = s.err_rms_mm / nominal.err_rms_mm
    print(
        f"\nTable I without dry-friction feedforward: rms {s.err_rms_mm:.3f} mm vs nominal {nominal.err_rms_mm:.3f} "
        f"mm ({ratio:.1f}x), max {s.err_max_mm:.3f} mm; TD failures {st['td_failures']} ticks, stop reasons "
        f"{st['stop_reasons']}, finished {bool(st['finished'])}; tensions [{s.t_cmd_min:.1f}, {s.t_cmd_max:.1f}] N"
    )
    assert ratio >= 3.0
    # whatever happens, the controller never commands a tension outside the bounds
    assert _bounds_ok(robot, s.t_cmd_min, s.t_cmd_max)


# --- determinism ---------------------------------------------------------------------------------------------------
SHORT = np.array([HOME, (0.5, 0.3, 2.2, math.radians(5.0), 0.0, math.radians(-3.0))])


def _log(robot: Robot, **kwargs) -> dict[str, np.ndarray]:
    cols = Simulator(robot, SHORT, **kwargs).run(log_every=1).columns
    del cols["ctrl_ns"]  # the controller's wall-clock compute time, the only non-simulated column
    return cols


@pytest.mark.parametrize("mismatch", [None, Mismatch(mass=1.05, friction=0.8, geometry_mm=5.0, seed=7)])
def test_seeded_determinism(robot: Robot, mismatch: Mismatch | None) -> None:
    a, b = _log(robot, mismatch=mismatch), _log(robot, mismatch=mismatch)
    assert a.keys() == b.keys()
    for name in a:
        assert a[name].shape == b[name].shape
        assert a[name].tobytes() == b[name].tobytes(), f"column {name} differs between identical runs"
    print(f"\ndeterminism (mismatch {mismatch is not None}): {len(a['t'])} ticks x {len(a)} columns bit-identical")
    if mismatch is not None:  # another seed draws another geometry error, hence another run
        c = _log(robot, mismatch=mismatch.model_copy(update={"seed": 8}))
        assert c["x"].tobytes() != a["x"].tobytes()


# --- pause / resume ------------------------------------------------------------------------------------------------
def test_pause_resume(robot: Robot) -> None:
    d = 2.0
    sim = Simulator(robot, np.array([HOME, (d, 0.0, 2.0, 0.0, 0.0, 0.0)]))
    lim, Ts = MotionLimits(), sim.config.stop_time_s
    T = sim.duration_s
    assert T == pytest.approx(max(d * 1.875 / lim.v_max_lin, math.sqrt(d * 10.0 / math.sqrt(3.0) / lim.a_max_lin)))
    sim.start()
    parts = [run_ticks(sim, round(0.4 * T * RATE_HZ))]  # well into the segment, near top speed
    v_at_pause = parts[0]["xd_d"][-1, 0]
    sim.pause()
    pause = run_ticks(sim, round((Ts + 1.0) * RATE_HZ))
    parts.append(pause)
    st = sim.state()
    assert st["phase"] == PHASE_HOLD and not st["finished"]
    sim.resume()
    while not sim.state()["finished"]:
        parts.append(run_ticks(sim, 2000))
        assert len(parts) < 50
    parts.append(run_ticks(sim, 2000))
    c = concat(parts)
    phase = c["phase"].astype(int)
    assert {PHASE_RUN, PHASE_RAMP_DOWN, PHASE_HOLD, PHASE_RAMP_UP} <= set(phase.tolist())

    # desired acceleration by differences of the logged desired velocity: continuous, its per-tick change bounded
    # by the jerk of x(sigma(t)) = j sigma'^3 + 3 a sigma' sigma'' + v sigma''' with the quintic's peaks
    # (v 1.875 d / T, a 5.7735 d / T^2, j 60 d / T^3) and the raised-cosine ramp's (sigma'' pi / (2 Ts),
    # sigma''' pi^2 / (2 Ts^2)); an abrupt stop would jump by v / dt
    acc = np.diff(c["xd_d"][:, 0]) / DT
    jump = np.abs(np.diff(acc)).max()
    v_pk, a_pk, j_pk = 1.875 * d / T, 10 / math.sqrt(3) * d / T**2, 60 * d / T**3
    jerk_bound = j_pk + 3 * a_pk * math.pi / (2 * Ts) + v_pk * math.pi**2 / (2 * Ts**2)
    assert jump <= 1.01 * jerk_bound * DT
    assert np.abs(acc).max() <= a_pk + v_pk * math.pi / (2 * Ts) + 1e-9

    # while paused: the reference is at rest, the path time stands still, the platform stops
    held = pause["phase"].astype(int) == PHASE_HOLD
    assert held.sum() >= 0.9 * RATE_HZ
    assert np.all(pause["xd_d"][held] == 0.0) and np.ptp(pause["sigma"][held]) == 0.0
    ramp_s = np.flatnonzero(held)[0] * DT
    late = held & (pause["t"] > pause["t"][held][0] + 0.5)
    speed_mm_s = np.abs(pause["xd"][late, :3]).max() * 1e3
    creep_mm = np.ptp(pause["x"][late, :3], axis=0).max() * 1e3
    stop_dist_mm = (pause["x_d"][held][0, 0] - parts[0]["x_d"][-1, 0]) * 1e3
    # the raised-cosine ramp covers Ts / 2 of path time: at most v_peak Ts / 2
    assert abs(ramp_s - Ts) <= 2 * DT
    assert 0.0 < stop_dist_mm <= v_pk * Ts / 2 * 1e3
    assert speed_mm_s < 1.0 and creep_mm < 0.05
    # resumed and finished at the last waypoint
    final_err_mm = np.abs(c["x"][-1, :3] - np.array([d, 0.0, 2.0])).max() * 1e3
    print(
        f"\npause at v = {v_at_pause:.3f} m/s: reference at rest after {ramp_s:.3f} s, {stop_dist_mm:.1f} mm later; "
        f"max |xdd_d| {np.abs(acc).max():.3f} m/s^2, max change {jump:.2e} m/s^2 per tick (bound "
        f"{jerk_bound * DT:.2e}); paused platform speed {speed_mm_s:.3f} mm/s, creep {creep_mm:.4f} mm; finished "
        f"after resume at {c['t'][-1]:.2f} s, final error {final_err_mm:.3f} mm, tracking max "
        f"{c['err_pos'].max() * 1e3:.3f} mm"
    )
    assert final_err_mm < 0.5
    assert sim.state()["td_failures"] == 0 and sim.state()["stop_reasons"] == 0


# --- motions refused before they start -----------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("waypoints", "expected"),
    [
        ([HOME, (8.0, 0, 2, 0, 0, 0)], r"waypoint 2 .*coordinate 0 outside the pose limits"),
        ([(0, 0, -0.5, 0, 0, 0), HOME], r"waypoint 1 .*coordinate 2 outside the pose limits"),
        ([HOME, (0, 0, 5.5, 0, 0, 0)], r"waypoint 2 .*coordinate 2 outside the pose limits"),
        ([HOME, (6.5, 4.5, 0.5, 0, 0, 0)], r"waypoint 2 .*no admissible tensions with 91.058 kg \(infeasible\)"),
        # both ends statically feasible; the straight line between them passes the infeasible middle of y = 4 m
        ([HOME, (-4.5, 4.0, 2.0, 0, 0, 0), (4.5, 4.0, 2.0, 0, 0, 0)], r"segment 2->3 at .*no admissible tensions"),
        ([HOME, (0, 0, math.nan, 0, 0, 0)], r"waypoint 2 .*non-finite value"),
        ([HOME, (0, math.inf, 2, 0, 0, 0)], r"waypoint 2 .*non-finite value"),
    ],
)
def test_refused_motion(robot: Robot, waypoints: list, expected: str) -> None:
    for pose in waypoints:  # the premise of the segment case: every waypoint that is finite and in range is feasible
        p = np.asarray(pose, dtype=float)
        if "segment" in expected:
            assert distribute(robot.wrench_matrix(p), robot.static_wrench(p), robot.t_min, robot.t_max).ok
    with pytest.raises(SimulationInputError, match=expected) as err:
        Simulator(robot, np.array(waypoints, dtype=float))
    print(f"\nrefused: {err.value}")


def test_refused_cable_length(robot: Robot) -> None:
    # the config's 20 m limit covers the whole pose box, so shorten it: (-3, -3, 0.5) needs 14.2 m of cable 5
    short = dataclasses.replace(robot, cable_length_max=12.0)
    with pytest.raises(SimulationInputError, match=r"waypoint 2 .*cable 5 length 14.20\d m outside \[0.5, 12\] m"):
        Simulator(short, np.array([HOME, (-3.0, -3.0, 0.5, 0, 0, 0)]))
    # the minimum length too (0.5 m from the exit points; lengths are convex along a translation, so a segment
    # can only exceed a limit that one of its ends exceeds)
    near = dataclasses.replace(robot, cable_length_min=1.0)
    with pytest.raises(SimulationInputError, match=r"waypoint 2 .*cable 5 length 0.85\d m outside \[1, 20\] m"):
        Simulator(near, np.array([HOME, (7.0, 5.0, 5.0, 0, 0, 0)]))


@pytest.mark.parametrize("payload", [-1.0, -1e-9, math.nan, math.inf])
def test_refused_payload(robot: Robot, payload: float) -> None:
    with pytest.raises(SimulationInputError, match="payload"):
        Simulator(robot, np.array([HOME]), payload_kg=payload)


def test_refused_heavy_payload(robot: Robot) -> None:
    # statically infeasible with the payload only: named with the total mass
    with pytest.raises(SimulationInputError, match=r"waypoint 1 .*no admissible tensions with 5091.06 kg"):
        Simulator(robot, np.array([HOME]), payload_kg=5000.0)


def test_refusal_carries_the_verdict_as_data(robot: Robot) -> None:
    # the error is data first: kind, axis or cable, value, limit and the pose, read without parsing the message
    with pytest.raises(SimulationInputError) as err:
        Simulator(robot, np.array([HOME, (0, 0, 5.5, 0, 0, 0)]))
    v = err.value.feasibility
    assert v is not None and (v.kind, v.axis, v.value) == ("pose_limit", 2, 5.5)
    assert v.bounds == (float(robot.pose_min[2]), float(robot.pose_max[2]))
    np.testing.assert_array_equal(err.value.pose, [0, 0, 5.5, 0, 0, 0])
    # on a segment: the first infeasible sample, whose pose lies strictly between the (feasible) waypoints
    a, b = np.array([-4.5, 4.0, 2.0, 0, 0, 0]), np.array([4.5, 4.0, 2.0, 0, 0, 0])
    with pytest.raises(SimulationInputError, match="segment 2->3") as err:
        Simulator(robot, np.array([HOME, a, b]))
    v, p = err.value.feasibility, err.value.pose
    assert v is not None and v.kind == "infeasible_tensions" and v.td_status is not None and not v.td_status.is_success
    assert -4.5 < p[0] < 4.5 and p[1] == 4.0
    assert not distribute(robot.wrench_matrix(p), robot.static_wrench(p), robot.t_min, robot.t_max).ok
    before = p.copy()
    before[0] -= 0.05  # one sampling step (5 cm) back along x: still feasible
    assert distribute(robot.wrench_matrix(before), robot.static_wrench(before), robot.t_min, robot.t_max).ok
    # no verdict on refusals that are not about a pose
    with pytest.raises(SimulationInputError) as err:
        Simulator(robot, np.array([HOME]), payload_kg=-1.0)
    assert err.value.feasibility is None and err.value.pose is None


@pytest.mark.parametrize(
    ("field", "value", "expected"),
    [
        ("kp", [-1.0] + [4e4] * 5, r"kp\[0\] = -1.0 outside"),
        ("ki", [5e4] * 3 + [math.nan] + [2.5e4] * 2, r"ki\[3\] = nan outside"),
        ("kd", [3.2e3] * 5 + [math.inf], r"kd\[5\] = inf outside"),
        ("integral_limit", [600.0] * 5, r"integral_limit: expected 6 values"),
        ("derivative_cutoff_hz", 0.0, r"derivative_cutoff_hz"),
        ("friction_epsilon", math.nan, r"friction_epsilon"),
    ],
)
def test_refused_gains(field: str, value: object, expected: str) -> None:
    with pytest.raises(ValidationError, match=expected):
        ControllerGains(**{field: value})


@pytest.mark.parametrize(
    ("model", "kwargs"),
    [
        (MotionLimits, {"v_max_lin": 0.0}),
        (MotionLimits, {"a_max_ang": math.nan}),
        (MotionLimits, {"dwell_s": -1.0}),
        (Mismatch, {"mass": -1.0}),
        (SimConfig, {"rate_hz": math.inf}),
        (ControllerGains, {"kp_typo": [1.0] * 6}),
    ],
)
def test_refused_settings(model: type, kwargs: dict) -> None:
    with pytest.raises(ValidationError, match=next(iter(kwargs))):
        model(**kwargs)


def test_run_honours_hold(robot: Robot) -> None:
    res = Simulator(robot, np.array([HOME])).run(hold_s=1.0)
    assert res.summary["duration_s"] == pytest.approx(1.0, abs=2 * DT)


def test_realtime_run_reports_the_controller_apart_from_the_whole_tick(robot: Robot) -> None:
    # 0.3 s of Table I in the C loop thread at 2 kHz: per tick, the controller's own clock (ctrl_ns) is part of the
    # loop's whole tick (tick_ns: drive read, controller, drive write with the simulated plant's step, logging), and
    # the plant step makes the whole tick longer than the controller alone
    sim = Simulator(robot, waypoints_from_degrees(TABLE1_WAYPOINTS_DEG))
    r = sim.run(realtime=True, max_s=0.3, log_every=50)
    s = r.summary
    n = s["steps"]
    assert r.tick_ns is not None and len(r.tick_ns) == len(r.ctrl_ns) == n >= 500
    assert np.all(r.ctrl_ns[:-1] > 0)  # the controller ran on every tick (no brake)
    assert np.all(r.tick_ns[:-1] >= r.ctrl_ns[:-1])
    assert np.median(r.tick_ns - r.ctrl_ns) > 0
    assert s["rt_tick_us_p50"] > s["tick_us_p50"] > 0
    assert s["rt_outside_controller_us_p50"] > 0
    print(
        f"\nreal-time 2 kHz: controller p50 {s['tick_us_p50']:.2f} us, whole tick p50 {s['rt_tick_us_p50']:.2f} us, "
        f"outside the controller p50 {s['rt_outside_controller_us_p50']:.2f} us"
    )


def test_offline_run_reports_its_fastest_chunk(robot: Robot) -> None:
    # minimum-of-chunks: the fastest whole one-simulated-second chunk is at least as fast as the run on average
    s = Simulator(robot, waypoints_from_degrees(TABLE1_WAYPOINTS_DEG)).run(log_every=50, max_s=3.0).summary
    assert s["realtime_factor_best_chunk"] >= s["realtime_factor"] > 0
    short = Simulator(robot, waypoints_from_degrees(TABLE1_WAYPOINTS_DEG)).run(log_every=50, max_s=0.5).summary
    assert "realtime_factor_best_chunk" not in short  # no whole chunk ran
