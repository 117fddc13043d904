"""Simulated CoGiRo under the dual-space feedforward controller: the Pythonic layer over the C simulation.

The C core runs everything per tick (trajectory with path-time scaling, controller, plant, supervisor); this module
builds its parameters from a :class:`cspr.robot.Robot`, validates the motion before it starts, runs it with the GIL
released (offline, as fast as possible, or in the real-time loop thread) and returns the log as numpy arrays.
Units: poses in m and rad (the CLI and waypoint files take degrees), tensions in N, torques in N m.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator

from cspr import _core
from cspr.errors import CsprError
from cspr.feasibility import DEFAULT_STEP_RAD, Feasibility, check_path, check_poses
from cspr.robot import Robot

log = logging.getLogger(__name__)

#: The reference paper's Table I: first, intermediate and final points [m, deg] (z from the ground).
TABLE1_WAYPOINTS_DEG: tuple[tuple[float, ...], ...] = (
    (0, 0, 0, 0, 0, 0),
    (0.5, 0.5, 2, 0, 0, 0),
    (2.5, 2.5, 2, 0, 0, 0),
    (3, 3, 0, 0, 0, 0),
    (3, 2.5, 2, 0, 0, 0),
    (2.5, -2.5, 2, 0, 0, 0),
    (2.5, -3, 2, 0, 0, 0),
    (-3, -3, 0, 0, 0, 0),
    (-2.5, -2.5, 2, 0, 0, 0),
    (-0.5, -0.5, 2, 0, 0, 0),
)
SCENARIOS: dict[str, tuple[tuple[float, ...], ...]] = {"table1": TABLE1_WAYPOINTS_DEG}
# The controller's fault bits and the supervisor's stop reasons: the C core's name tables (bit i is names[i]).
_FAULT_NAMES: tuple[str, ...] = tuple(_core.names()["faults"])
FAULT_TD_FAILED = 1 << _FAULT_NAMES.index("td_failed")
FAULT_PID_DROPPED = 1 << _FAULT_NAMES.index("pid_dropped")
FAULT_TD_HOLD = 1 << _FAULT_NAMES.index("td_hold")
FAULT_TORQUE_LIMIT = 1 << _FAULT_NAMES.index("torque_limit")
FAULT_KINEMATICS = 1 << _FAULT_NAMES.index("kinematics")
FAULT_PID_SCALED = 1 << _FAULT_NAMES.index("pid_scaled")
#: Stop reason bit -> name.
STOP_REASONS: dict[int, str] = {1 << i: name for i, name in enumerate(_core.names()["stop_reasons"])}


class SimulationInputError(CsprError, ValueError):
    """A motion or a parameter the simulator refuses before anything moves; says which and why.

    When a pose check refused the motion, ``feasibility`` is the verdict (kind, axis or cable, value, bounds, TD
    status) and ``pose`` the pose concerned (m, rad); both are None for other refusals."""

    def __init__(self, message: str, feasibility: Feasibility | None = None, pose: np.ndarray | None = None) -> None:
        super().__init__(message)
        self.feasibility = feasibility
        self.pose = pose


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


def _six(name: str, lo: float, hi: float) -> Callable[[Sequence[float]], list[float]]:
    def check(v: Sequence[float]) -> list[float]:
        vals = [float(x) for x in v]
        if len(vals) != 6:
            raise ValueError(f"{name}: expected 6 values (x, y, z, rx, ry, rz), got {len(vals)}")
        for i, x in enumerate(vals):
            if not math.isfinite(x) or not lo <= x <= hi:
                raise ValueError(f"{name}[{i}] = {x!r} outside [{lo:g}, {hi:g}]")
        return vals

    return check


class ControllerGains(_Strict):
    """Cartesian PID gains per axis (translations then rotations) and feedforward switches.

    Units: kp [N/m] x3 then [N m/rad] x3; ki [N/(m s)], [N m/(rad s)]; kd [N s/m], [N m s/rad];
    integral_limit [N] x3 then [N m] x3 (anti-windup clamp on the integral term).
    """

    # Defaults: tuned on the simulated CoGiRo over Table I (docs/control.md); the same as the C core's.
    kp: list[float] = Field(default=[4.0e4] * 3 + [2.0e4] * 3)
    ki: list[float] = Field(default=[5.0e4] * 3 + [2.5e4] * 3)
    kd: list[float] = Field(default=[3.2e3] * 3 + [1.6e3] * 3)
    integral_limit: list[float] = Field(default=[600.0] * 3 + [300.0] * 3)
    derivative_cutoff_hz: float = Field(default=60.0, gt=0.0, le=1000.0)
    friction_epsilon: float = Field(default=0.02, gt=0.0, le=10.0)  # [rad/s] smoothing of sgn(q')
    friction_error_gain: float = Field(default=5.0, ge=0.0, le=1000.0)  # [1/s] sgn(q'_d + gain * dq) at rest
    inertia_ff: bool = True
    viscous_ff: bool = True
    dry_friction_ff: bool = True
    elasticity_ff: bool = True
    stretch_cutoff_hz: float = Field(default=20.0, gt=0.0, le=1000.0)  # low-pass of the tension for the stretch
    # [-] the PID remainder the TD cannot balance goes to the motors (W+ of it, outside the TD) up to this fraction
    # of each winch's dry friction torque; 0 drops it (the correction is only scaled)
    motor_side_limit: float = Field(default=1.0, ge=0.0, le=10.0)

    _kp = field_validator("kp")(classmethod(lambda cls, v: _six("kp", 0.0, 1e8)(v)))
    _ki = field_validator("ki")(classmethod(lambda cls, v: _six("ki", 0.0, 1e9)(v)))
    _kd = field_validator("kd")(classmethod(lambda cls, v: _six("kd", 0.0, 1e6)(v)))
    _il = field_validator("integral_limit")(classmethod(lambda cls, v: _six("integral_limit", 0.0, 1e5)(v)))


class MotionLimits(_Strict):
    """Speed and acceleration limits of the planned motion."""

    v_max_lin: float = Field(default=0.5, gt=0.0, le=5.0)  # [m/s]
    a_max_lin: float = Field(default=0.5, gt=0.0, le=10.0)  # [m/s^2]
    v_max_ang: float = Field(default=0.3, gt=0.0, le=3.0)  # [rad/s]
    a_max_ang: float = Field(default=0.3, gt=0.0, le=10.0)  # [rad/s^2]
    dwell_s: float = Field(default=0.5, ge=0.0, le=60.0)  # pause at each intermediate waypoint [s]


class Mismatch(_Strict):
    """True robot vs the controller's model: factors on the plant's parameters, and a geometry error."""

    mass: float = Field(default=1.0, gt=0.1, le=10.0)  # plant mass = factor x model mass
    friction: float = Field(default=1.0, ge=0.0, le=10.0)  # plant viscous and dry friction factor
    inertia: float = Field(default=1.0, gt=0.1, le=10.0)  # plant motor inertia factor
    stiffness: float = Field(default=1.0, gt=0.1, le=10.0)  # plant cable axial stiffness EA factor
    geometry_mm: float = Field(default=0.0, ge=0.0, le=100.0)  # random frame-point error (seeded) [mm]
    seed: int = 1

    @classmethod
    def parse(cls, text: str | None) -> Mismatch:
        """Parse "mass=1.1,friction=1.2" (the CLI's form)."""
        if not text:
            return cls()
        values: dict[str, float] = {}
        for part in text.split(","):
            key, sep, val = part.partition("=")
            if not sep:
                raise SimulationInputError(f"--mismatch: expected key=value, got {part!r}")
            try:
                values[key.strip()] = float(val)
            except ValueError:
                raise SimulationInputError(f"--mismatch {key}: {val!r} is not a number") from None
        try:
            return cls(**values)
        except Exception as exc:
            raise SimulationInputError(f"--mismatch: {exc}") from exc


class SimConfig(_Strict):
    """Loop and supervisor settings."""

    rate_hz: float = Field(default=2000.0, ge=100.0, le=20000.0)
    n_substeps: int = Field(default=1, ge=1, le=64)  # plant integration steps per tick (converged at 1)
    stop_time_s: float = Field(default=0.5, gt=0.0, le=10.0)  # controlled stop / resume ramp [s]
    max_position_error_m: float = Field(default=0.05, gt=0.0, le=1.0)  # supervisor threshold [m]
    path_check_step_m: float = Field(default=0.05, gt=0.0, le=1.0)  # sampling of the pre-motion check [m]
    # at each start from rest, the static wrench the model misses (payload, mass error) from the measured tensions
    estimate_bias: bool = True
    # the tracking governor: the path slows when the controller's error estimate |J+ dq| exceeds governor_start_m
    # (0: off), down to governor_min_rate of its speed at governor_full_m [m]
    governor_start_m: float = Field(default=0.005, ge=0.0, le=1.0)
    governor_full_m: float = Field(default=0.02, gt=0.0, le=1.0)
    governor_min_rate: float = Field(default=0.05, gt=0.0, le=1.0)


def model_dict(robot: Robot, payload_kg: float = 0.0, home_pose: Sequence[float] = (0, 0, 2, 0, 0, 0)) -> dict:
    """The C core's robot model (cspr_robot_model) from a robot config; payload at the platform COM."""
    m = robot.m
    w = robot.winch
    lengths_home = robot.cable_lengths(np.asarray(home_pose, dtype=float))
    return {
        "m": m,
        "a": robot.frame_points.ravel().tolist(),
        "b": robot.platform_points.ravel().tolist(),
        "mass": robot.mass + payload_kg,
        "com": robot.com.tolist(),
        "inertia_com": robot.inertia.ravel().tolist(),
        "gravity": [0.0, 0.0, -9.81],
        "t_min": robot.t_min.tolist(),
        "t_max": robot.t_max.tolist(),
        "r": [w.cable_per_motor_radian] * m,
        "l0": lengths_home.tolist(),  # motor angle 0 at the home pose (homing)
        "motor_inertia": [w.inertia_motor_side_kgm2] * m,
        "viscous": [w.viscous_friction_Nms_per_rad] * m,
        "dry": [w.dry_friction_Nm] * m,
        "torque_max": [w.torque_max_Nm] * m,
        "cable_EA": robot.cable.axial_stiffness_N,
        "cable_damping_ratio": robot.cable.damping_ratio,
        "encoder_counts_per_rev": w.encoder_counts_per_rev,
    }


def apply_mismatch(model: dict, mismatch: Mismatch) -> dict:
    """The plant's ("true") model: the controller's with the mismatch applied."""
    true = dict(model)
    true["mass"] = model["mass"] * mismatch.mass
    true["viscous"] = [v * mismatch.friction for v in model["viscous"]]
    true["dry"] = [v * mismatch.friction for v in model["dry"]]
    true["motor_inertia"] = [v * mismatch.inertia for v in model["motor_inertia"]]
    true["cable_EA"] = model["cable_EA"] * mismatch.stiffness
    if mismatch.geometry_mm > 0.0:
        rng = np.random.default_rng(mismatch.seed)
        a = np.asarray(model["a"]).reshape(-1, 3)
        a = a + rng.normal(scale=mismatch.geometry_mm * 1e-3 / math.sqrt(3), size=a.shape)
        true["a"] = a.ravel().tolist()
    return true


def waypoints_from_degrees(rows: Sequence[Sequence[float]]) -> np.ndarray:
    """Poses given as [x y z] m and [rx ry rz] degrees -> (n, 6) in m and rad."""
    arr = np.asarray(rows, dtype=float)
    if arr.ndim != 2 or arr.shape[1] != 6:
        raise SimulationInputError(f"waypoints: expected a list of poses of 6 numbers, got shape {arr.shape}")
    out = arr.copy()
    out[:, 3:] = np.radians(arr[:, 3:])
    return out


def random_rotated_waypoints(seed: int, n: int = 4) -> np.ndarray:
    """A seeded random motion for the stability checks (tests and bench/control_oscillation.py): from
    (0, 0, 2.2 m, level), n waypoints with x, y uniform in [-1, 1] m, z one of 1.8 / 2.2 / 2.6 m and the three
    angles uniform in [-10, 10] deg; returned in m and rad, (n + 1, 6)."""
    rng = np.random.default_rng(seed)
    rows = [(0.0, 0.0, 2.2, 0.0, 0.0, 0.0)]
    for _ in range(n):
        rows.append(
            (
                float(rng.uniform(-1.0, 1.0)),
                float(rng.uniform(-1.0, 1.0)),
                float(rng.choice([1.8, 2.2, 2.6])),
                *(float(a) for a in rng.uniform(-10.0, 10.0, 3)),
            )
        )
    return waypoints_from_degrees(rows)


def _pose_for_humans(p: np.ndarray) -> np.ndarray:
    q = np.array(p, dtype=float)
    q[3:] = np.degrees(q[3:])
    return q


def check_motion(
    robot: Robot, waypoints: np.ndarray, payload_kg: float = 0.0, step_m: float = 0.05, from_current: bool = False
) -> None:
    """Reject an unreachable or statically infeasible motion before it starts, naming the waypoint (1-based) or the
    path segment, the pose and the reason (:func:`cspr.feasibility.check_pose`: non-finite values, pose limits,
    cable length limits, admissible static tensions for the platform plus payload) at every waypoint, then along
    each straight segment sampled by :func:`cspr.feasibility.sample_path` (every ``step_m`` [m] and 3 deg).
    With ``from_current`` the first row is the robot's current pose (named so), the others are numbered from 1.
    The error carries the verdict as data (``SimulationInputError.feasibility``)."""

    def name(i: int) -> str:
        return "the current pose" if from_current and i == 0 else f"waypoint {i + (0 if from_current else 1)}"

    def where(p: np.ndarray) -> str:
        return f"{np.array2string(_pose_for_humans(p), precision=3)} (m, deg)"

    wp = np.asarray(waypoints, dtype=float)
    for i, v in enumerate(check_poses(robot, wp, payload_kg)):
        if not v.ok:
            raise SimulationInputError(f"{name(i)} {where(wp[i])}: {v.reason()}", v, wp[i].copy())
    for i in range(len(wp) - 1):
        path = check_path(robot, wp[i], wp[i + 1], payload_kg, step_m, DEFAULT_STEP_RAD)
        k = path.first_failure
        if k is not None:
            seg = f"{name(i)}->{name(i + 1)}".replace("waypoint ", "").replace("the current pose", "current pose")
            p = path.poses[k]
            raise SimulationInputError(f"segment {seg} at {where(p)}: {path.verdicts[k].reason()}", path.verdicts[k], p)


@dataclass
class SimulationResult:
    """What a run produced: the log (every log_every-th tick), per-tick controller times and the summary."""

    columns: dict[str, np.ndarray]
    ctrl_ns: np.ndarray
    summary: dict
    period_ns: np.ndarray | None = None
    rt_report: dict = field(default_factory=dict)
    #: with realtime=True: the whole of each tick in the loop [ns] (ctrl_ns is the controller's own part of it)
    tick_ns: np.ndarray | None = None


def _layout(m: int) -> list[tuple[str, int, int]]:
    """Log columns: (name, offset, length) with per-cable blocks cut to m."""
    out = []
    for name, off, length in _core.sim_fields():
        if length == _core.MAX_CABLES and name in {"t_cmd", "t_sim", "torque", "q_d", "q_meas"}:
            length = m
        out.append((name, off, length))
    return out


class Simulator:
    """A simulated robot following a waypoint motion under the dual-space feedforward controller."""

    def __init__(
        self,
        robot: Robot,
        waypoints: np.ndarray,
        payload_kg: float = 0.0,
        gains: ControllerGains | None = None,
        limits: MotionLimits | None = None,
        mismatch: Mismatch | None = None,
        config: SimConfig | None = None,
    ) -> None:
        self.robot = robot
        self.gains = gains or ControllerGains()
        self.limits = limits or MotionLimits()
        self.mismatch = mismatch or Mismatch()
        self.config = config or SimConfig()
        if not math.isfinite(payload_kg) or payload_kg < 0.0:
            raise SimulationInputError(f"payload: {payload_kg!r} kg must be finite and >= 0")
        self.payload_kg = payload_kg
        wp = np.asarray(waypoints, dtype=float)
        if wp.ndim != 2 or wp.shape[1] != 6 or not 1 <= len(wp) <= 64:
            raise SimulationInputError(f"waypoints: expected 1 to 64 poses of 6 numbers, got shape {wp.shape}")
        self.waypoints = wp
        self.check_motion()
        self.ctrl_model = model_dict(robot, payload_kg)
        self.plant_model = apply_mismatch(self.ctrl_model, self.mismatch)
        g = self.gains
        ctrl_cfg = {
            "kp": g.kp,
            "ki": g.ki,
            "kd": g.kd,
            "integral_limit": g.integral_limit,
            "derivative_cutoff_hz": g.derivative_cutoff_hz,
            "friction_epsilon": g.friction_epsilon,
            "inertia_ff": int(g.inertia_ff),
            "viscous_ff": int(g.viscous_ff),
            "dry_friction_ff": int(g.dry_friction_ff),
            "elasticity_ff": int(g.elasticity_ff),
            "stretch_cutoff_hz": g.stretch_cutoff_hz,
            "friction_error_gain": g.friction_error_gain,
            "motor_side_limit": g.motor_side_limit,
        }
        c = self.config
        sim_cfg = {
            "dt": 1.0 / c.rate_hz,
            "n_substeps": c.n_substeps,
            "stop_time_s": c.stop_time_s,
            "max_position_error_m": c.max_position_error_m,
            "estimate_bias": int(c.estimate_bias),
            "governor_start_m": c.governor_start_m,
            "governor_full_m": c.governor_full_m,
            "governor_min_rate": c.governor_min_rate,
        }
        status, handle = _core.sim_new(
            self.ctrl_model, ctrl_cfg, self.plant_model, sim_cfg, wp.tolist(), self.limits.model_dump()
        )
        if status != 0:
            raise SimulationInputError(f"simulator initialisation failed: {_core.status_message(status)}")
        self._sim = handle
        self.duration_s = _core.sim_state(handle)["duration"]

    def attach_drives(self, ring: object) -> None:
        """Run on external drives through the core's drive rings (``cspr.drives.link``) instead of the in-C plant;
        before ``run``. The log's pose columns then hold no measured pose (the drives measure none)."""
        _core.sim_attach_drives(self._sim, ring)

    def hold_realtime(self, seconds: float) -> None:
        """Run the real-time loop at rest for ``seconds`` [s] before ``run`` (the motion not started): external
        drives are enabled meanwhile on the loop's holding torques."""
        rate = self.config.rate_hz
        n = max(1, math.ceil(seconds * rate))
        log = np.zeros((2, _core.SIM_SAMPLE_DOUBLES))
        ns = np.zeros((3, n), dtype=np.int64)
        _core.rt_run(self._sim, rate, n, 0, -1, 0, n + 1, log, ns[0], ns[1], ns[2])

    # --- validation before motion -------------------------------------------------------------------------
    def check_motion(self) -> None:
        """Reject an unreachable or statically infeasible motion before it starts (see :func:`check_motion`)."""
        check_motion(self.robot, self.waypoints, self.payload_kg, self.config.path_check_step_m)

    # --- commands and running --------------------------------------------------------------------------------
    def start(self) -> None:
        """Start the motion (the platform starts at rest at the first waypoint)."""
        _core.sim_command(self._sim, "start")

    def pause(self) -> None:
        """Smooth stop on the path."""
        _core.sim_command(self._sim, "pause")

    def resume(self) -> None:
        """Resume along the path."""
        _core.sim_command(self._sim, "resume")

    def state(self) -> dict:
        """Time, path time, phase, stop reasons and counters of the C simulation."""
        return _core.sim_state(self._sim)

    def run(
        self,
        log_every: int = 10,
        hold_s: float = 1.0,
        max_s: float | None = None,
        realtime: bool = False,
        fifo_priority: int = 0,
        cpu: int = -1,
        lock_memory: bool = False,
        progress: Callable[[float, float], None] | None = None,
    ) -> SimulationResult:
        """Start and run to the end of the motion (+ hold_s at rest). Offline by default (as fast as the machine
        allows); with realtime=True in the C loop thread at rate_hz on absolute deadlines."""
        rate = self.config.rate_hz
        total_s = (max_s if max_s is not None else self.duration_s + hold_s + 2 * self.config.stop_time_s) + 0.01
        n_total = math.ceil(total_s * rate)
        hold_ticks = int(hold_s * rate)
        D = _core.SIM_SAMPLE_DOUBLES
        rows = n_total // log_every + 2
        buf = np.zeros((rows, D))
        ctrl_ns = np.zeros(n_total, dtype=np.int64)
        self.start()
        import time

        t0 = time.perf_counter()
        report: dict = {}
        period = tick_ns = None
        best_chunk_s = math.inf  # wall time per tick of the fastest whole chunk [s] (offline)
        if realtime:
            period = np.zeros(n_total, dtype=np.int64)
            tick_ns = np.zeros(n_total, dtype=np.int64)  # the whole tick: controller, plant, drive I/O, logging
            report = _core.rt_run(
                self._sim, rate, n_total, fifo_priority, cpu, int(lock_memory), log_every, buf, period, ctrl_ns, tick_ns
            )
            ran, logged = report["ticks"], report["logged"]
            for key in ("fifo", "mlock", "affinity"):
                log.info("real-time loop: %s", report[key])
        else:
            chunk = int(rate)  # one simulated second per call, for progress
            ran = logged = 0
            while ran < n_total:
                n = min(chunk, n_total - ran)
                view = buf[logged:]
                c0 = time.perf_counter()
                k, lg = _core.sim_run(self._sim, n, hold_ticks, log_every, view, ctrl_ns[ran:])
                # a whole chunk (a few ms of wall time): the least preempted one gives the machine's speed
                if k == chunk:
                    best_chunk_s = min(best_chunk_s, (time.perf_counter() - c0) / k)
                ran += k
                logged += lg
                if progress:
                    progress(ran / rate, n_total / rate)
                if k < n:  # finished and held
                    break
        wall = time.perf_counter() - t0
        ctrl_ns = ctrl_ns[:ran]
        columns = self._columns(buf[:logged])
        summary = self._summary(
            columns,
            ctrl_ns,
            ran,
            wall,
            report,
            period[:ran] if period is not None else None,
            tick_ns[:ran] if tick_ns is not None else None,
            best_chunk_s,
        )
        return SimulationResult(
            columns,
            ctrl_ns,
            summary,
            period[:ran] if period is not None else None,
            report,
            tick_ns[:ran] if tick_ns is not None else None,
        )

    def _columns(self, rows: np.ndarray) -> dict[str, np.ndarray]:
        cols: dict[str, np.ndarray] = {}
        for name, off, length in _layout(self.robot.m):
            block = rows[:, off : off + length]
            cols[name] = block[:, 0] if length == 1 else block
        return cols

    def _summary(
        self,
        c: dict,
        ctrl_ns: np.ndarray,
        ticks: int,
        wall: float,
        report: dict,
        period: np.ndarray | None,
        tick_ns: np.ndarray | None = None,
        best_chunk_s: float = math.inf,
    ) -> dict:
        st = self.state()
        k = st["stats"]  # every-tick figures, computed in C (the logged rows are a decimated view)
        dt = 1.0 / self.config.rate_hz
        t_cmd = c["t_cmd"]
        steps = np.abs(np.diff(t_cmd, axis=0)).max() if len(t_cmd) > 1 else 0.0
        log_every_ticks = max(1, round((c["t"][1] - c["t"][0]) / dt)) if len(c["t"]) > 1 else 1
        faults = c["faults"].astype(int)
        n_err = max(1, int(k["err_ticks"]))
        t_min = np.asarray(self.ctrl_model["t_min"], dtype=float)
        summary = {
            "duration_s": float(st["t"]),
            "motion_duration_s": float(self.duration_s),
            "steps": int(ticks),
            "wall_s": float(wall),
            "realtime_factor": float(st["t"] / wall) if wall > 0 else float("inf"),
            # offline: the same from the fastest one-simulated-second chunk (minimum-of-chunks: the run's speed
            # without the preemptions of a shared machine); absent when the run was shorter than one chunk
            **({"realtime_factor_best_chunk": float(dt / best_chunk_s)} if math.isfinite(best_chunk_s) else {}),
            "td_failures": int(st["td_failures"]),
            "min_tension_N": float(t_cmd.min()),
            "max_tension_N": float(t_cmd.max()),
            "min_simulated_tension_N": float(k["min_sim_tension"]),
            "min_margin_to_t_min_N": float(k["min_margin_tmin"]),
            "min_margin_to_t_max_N": float(k["min_margin_tmax"]),
            "max_tension_step_N": float(k["max_tension_step"]),
            "max_tension_step_logged_N": float(steps),
            "tracking_error_max_mm": float(k["err_pos_max"] * 1e3),
            "tracking_error_rms_mm": float(math.sqrt(k["err_pos_sq_sum"] / n_err) * 1e3),
            "orientation_error_max_deg": float(math.degrees(k["err_ori_max"])),
            "slack_ticks": int(k["slack_ticks"]),
            "pid_scaled_ticks": int(k["pid_scaled_ticks"]),
            "governor_ticks": int(k["governor_ticks"]),
            "motor_side_ticks": int(k["motor_side_ticks"]),
            "dt_s": dt,
            "t_min_N": t_min.tolist(),
            "t_max_N": list(self.ctrl_model["t_max"]),
            "tick_us_p50": float(np.percentile(ctrl_ns, 50) / 1e3),
            "tick_us_p99": float(np.percentile(ctrl_ns, 99) / 1e3),
            "tick_us_max": float(ctrl_ns.max() / 1e3),
            "torque_limit_ticks": int(st["torque_limit_ticks"]),
            "slack_substeps": int(st["slack_events"]),
            "pid_dropped_samples": int(np.count_nonzero(faults & FAULT_PID_DROPPED)),
            "stop_reasons": [name for bit, name in STOP_REASONS.items() if st["stop_reasons"] & bit],
            "finished": bool(st["finished"]),
            "payload_kg": self.payload_kg,
            "mismatch": self.mismatch.model_dump(),
            "dry_friction_ff": self.gains.dry_friction_ff,
            "min_polygon_margin_N": float(c["margin_lambda"].min()),
            "log_every_ticks": int(log_every_ticks),
        }
        if period is not None and len(period) > 1:
            per = period[1:] / 1e3
            nominal = 1e6 / self.config.rate_hz
            jitter = np.abs(per - nominal)
            summary.update(
                {
                    "rt_overruns": int(report.get("overruns", 0)),
                    "rt_skipped_periods": int(report.get("skipped", 0)),
                    "rt_period_us_p50": float(np.percentile(per, 50)),
                    "rt_jitter_us_p50": float(np.percentile(jitter, 50)),
                    "rt_jitter_us_p99": float(np.percentile(jitter, 99)),
                    "rt_jitter_us_max": float(jitter.max()),
                    "rt_fifo": report.get("fifo", ""),
                    "rt_mlock": report.get("mlock", ""),
                    "rt_affinity": report.get("affinity", ""),
                }
            )
        if tick_ns is not None and len(tick_ns):
            # the loop's whole tick beside the controller's own time (tick_us_*): what the plant step, the drive I/O,
            # the supervisor and the logging add, per tick [us]
            summary.update(
                {
                    "rt_tick_us_p50": float(np.percentile(tick_ns, 50) / 1e3),
                    "rt_tick_us_p99": float(np.percentile(tick_ns, 99) / 1e3),
                    "rt_tick_us_max": float(tick_ns.max() / 1e3),
                    "rt_outside_controller_us_p50": float(np.percentile(tick_ns - ctrl_ns, 50) / 1e3),
                }
            )
        return summary
