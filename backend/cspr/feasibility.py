"""Static feasibility of poses and straight paths: the one check the simulator, the job service and its capability use.

A pose (m, rad) with a payload (kg, at the platform's centre of mass) is feasible when, in this order:

1. every coordinate is finite (``non_finite``) and within the model's pose limits ``[pose_min, pose_max]``
   (``pose_limit``), except an angle whose limits span a full turn: it is free (rz = 190 deg is the orientation of
   rz = -170 deg, and paths unwrap angles to turn the short way, :func:`unwrap_angles`);
2. the C core computes the wrench matrix and the cable lengths (``kinematics`` when it refuses, e.g. a cable of
   zero length);
3. every cable length is within the winch limits ``[cable_length_min, cable_length_max]`` (``cable_length``);
4. the C tension distribution (centroid) finds tensions in ``[robot.t_min, robot.t_max]`` balancing the static
   wrench of the platform plus the payload, status ok or degenerate (``infeasible_tensions`` otherwise).

The first failing test gives the verdict's ``kind``; the verdict is data (:class:`Feasibility`), never text to
parse. Which tension bounds apply is the robot's business: the job service passes the rated model
(:meth:`cspr.robot.Robot.rated`), the simulator and the control service the controller's.

**The sampler** (:func:`sample_path`), the only one: a straight segment a -> b in pose space is sampled at
``n = ceil(max(|Δxyz| / step_m, max_k |Δangle_k| / step_rad)) + 1`` evenly spaced points ``s = 0, 1/(n-1), ..., 1``,
both ends included, so that consecutive samples are at most ``step_m`` apart in position and ``step_rad`` in each
angle; a segment of zero length is one sample (s = 0). :func:`check_path` checks every sample and solves the tension
distributions of a segment in one batched, warm-started C call.

**With dynamics** (:func:`check_segments_dynamic`, the job service's check): the segments are timed by the C
trajectory generator the robot runs (quintic rest-to-rest, the same limits), sampled in time (every segment at
``N = max(ceil(1.875 spans) + 1, min_samples)`` even instants plus the two instants of peak acceleration, so that
consecutive samples stay within ``step_m`` and ``step_rad``), and every sample gets the tests above plus the
tension distribution of the inverse-dynamics wrench (eqs. (18)-(20)) at the planned velocity and acceleration
(``infeasible_dynamics`` when only that one fails): all segments in one C call (``cspr/path_check.h``).
"""

from __future__ import annotations

import math
import weakref
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
import numpy.typing as npt

from cspr import _core
from cspr.robot import KinematicsError, Robot
from cspr.tension_distribution import CoreError, TDStatus, distribute, distribute_batch

__all__ = [
    "AXES",
    "DEFAULT_STEP_M",
    "DEFAULT_STEP_RAD",
    "DynamicPathCheck",
    "Feasibility",
    "Kind",
    "PathCheck",
    "check_path",
    "check_pose",
    "check_poses",
    "check_segments_dynamic",
    "payload_limit",
    "sample_path",
]

#: Pose coordinates, in the order of a pose vector (m, m, m, rad, rad, rad).
AXES: tuple[str, ...] = ("x", "y", "z", "rx", "ry", "rz")
#: Default sampling of a path: 5 cm [m] and 3 deg [rad] between consecutive samples.
DEFAULT_STEP_M: float = 0.05
DEFAULT_STEP_RAD: float = math.radians(3.0)

Kind = Literal[
    "ok", "non_finite", "pose_limit", "kinematics", "cable_length", "infeasible_tensions", "infeasible_dynamics"
]


#: An angle whose pose limits span at least a full turn (less this tolerance [rad]) has no limit: any value is
#: the same orientation as one within them (each Euler angle of R = Rx Ry Rz is 2 pi periodic).
FULL_TURN_TOL_RAD = 1e-3


def limited_axes(robot: Robot) -> np.ndarray:
    """(6,) bool: the pose coordinates the limits bound (positions always; an angle unless its range is a full turn)."""
    span = robot.pose_max - robot.pose_min
    limited = np.ones(6, dtype=bool)
    limited[3:] = span[3:] < 2.0 * math.pi - FULL_TURN_TOL_RAD
    return limited


def unwrap_angles(poses: np.ndarray, start: np.ndarray | None = None) -> np.ndarray:
    """Poses (k, 6) [m, rad] whose angles are shifted by whole turns so that each step from the previous pose
    (``start`` first, if given) turns at most half a turn per angle: a path from rz 179 deg to rz -179 deg turns
    2 deg, not 358 (the orientation of every pose is unchanged)."""
    rows = np.asarray(poses, dtype=float).tolist()  # on Python floats: a job's few poses cost no array ops
    prev = None if start is None else np.asarray(start, dtype=float).tolist()
    turn = 2.0 * math.pi
    for row in rows:
        if prev is not None:
            for k in (3, 4, 5):
                row[k] -= turn * round((row[k] - prev[k]) / turn)  # round half to even, as np.round
        prev = row
    return np.array(rows, dtype=float).reshape(np.shape(poses))


@dataclass(frozen=True, eq=False)
class Feasibility:
    """The verdict on one pose. Indices are 0-based; units are the model's (m, rad, N).

    ``axis``/``value``/``bounds`` describe a ``non_finite`` or ``pose_limit`` failure (value and bounds in m or
    rad), ``cable``/``value``/``bounds`` a ``cable_length`` failure (m). ``td_status`` is set whenever the tension
    distribution ran; ``tensions``, ``margin_N`` and ``weakest_cable`` when it found admissible tensions.
    """

    ok: bool
    kind: Kind
    payload_kg: float  # payload at the platform's centre of mass [kg]
    mass_kg: float  # platform plus payload [kg]
    axis: int | None = None  # pose coordinate 0..5 (x, y, z, rx, ry, rz) of a non_finite or pose_limit failure
    cable: int | None = None  # cable of a cable_length failure
    value: float | None = None  # the offending coordinate [m or rad] or cable length [m]
    bounds: tuple[float, float] | None = None  # the limit it broke [m or rad]
    td_status: TDStatus | None = None  # the tension distribution's status (None: it did not run)
    tensions: np.ndarray | None = None  # (m,) admissible tensions [N] (centroid of the feasible polygon)
    margin_N: float | None = None  # noqa: N815 min over cables of min(t - t_min, t_max - t) [N]
    weakest_cable: int | None = None  # the cable with that smallest margin
    core_status: int | None = None  # kinematics: the core's status code (cspr/status.h)
    core_message: str = ""  # kinematics: the core's message

    @property
    def axis_name(self) -> str | None:
        """``"x"`` ... ``"rz"`` for an axis failure, else None."""
        return AXES[self.axis] if self.axis is not None else None

    def reason(self) -> str:
        """One human sentence (m, rad as in the model; angles in rad), for logs and for callers that only show text.
        Programs read the fields instead."""
        if self.kind == "ok":
            return f"feasible with {self.mass_kg:g} kg (margin {self.margin_N:.1f} N, cable {self.weakest_cable_1})"
        if self.kind == "non_finite":
            return f"non-finite value of {self.axis_name}"
        if self.kind == "pose_limit":
            lo, hi = self.bounds or (math.nan, math.nan)
            limits = f"the pose limits [{lo:g}, {hi:g}]"
            return f"coordinate {self.axis} outside {limits} ({self.axis_name} = {self.value:g})"
        if self.kind == "kinematics":
            return f"{self.core_message} (status {self.core_status})"
        if self.kind == "cable_length":
            lo, hi = self.bounds or (math.nan, math.nan)
            return f"cable {self.cable_1} length {self.value:.3f} m outside [{lo:g}, {hi:g}] m"
        label = self.td_status.label if self.td_status is not None else "not solved"
        if self.kind == "infeasible_dynamics":
            return f"no admissible tensions for the planned motion with {self.mass_kg:g} kg ({label})"
        return f"no admissible tensions with {self.mass_kg:g} kg ({label})"

    @property
    def cable_1(self) -> int | None:
        """The failing cable, 1-based (as operators number them)."""
        return self.cable + 1 if self.cable is not None else None

    @property
    def weakest_cable_1(self) -> int | None:
        """The weakest cable, 1-based."""
        return self.weakest_cable + 1 if self.weakest_cable is not None else None


#: Gravity in the base frame [m/s^2], z up: the default of :meth:`cspr.robot.Robot.static_wrench`.
GRAVITY = np.array([0.0, 0.0, -9.81])


def _static_wrenches(R: np.ndarray, com: np.ndarray, mass_kg: float) -> np.ndarray:
    """(K, 6) wrenches [N, N m] the cables must apply at K orientations R (K, 3, 3), the payload at the platform's
    centre of mass ``com`` (3,) [m]: :meth:`cspr.robot.Robot.static_wrench` for K poses at once (one cross product
    instead of K; tests/test_feasibility.py checks they agree)."""
    force = mass_kg * GRAVITY
    moment = np.cross(R @ com, force)
    return -np.concatenate([np.broadcast_to(force, moment.shape), moment], axis=1)


def _pose_rows(poses: npt.ArrayLike) -> np.ndarray:
    P = np.asarray(poses, dtype=float)
    if P.ndim == 1:
        P = P[None, :]
    if P.ndim != 2 or P.shape[1] != 6:
        raise ValueError(f"poses: expected shape (6,) or (K, 6) [m, rad], got {np.shape(poses)}")
    return P


def check_poses(robot: Robot, poses: npt.ArrayLike, payload_kg: float = 0.0) -> list[Feasibility]:
    """The verdict on each of K poses (K, 6) [m, rad] with the same payload [kg], in order. The tension
    distributions of the poses that pass the geometric tests are solved in one C call, warm-started from one pose
    to the next (the rows of a path); the verdicts are those of independent calls.

    Raises:
        ValueError: poses of the wrong shape, or a negative or non-finite payload.
    """
    P = _pose_rows(poses)
    if not math.isfinite(payload_kg) or payload_kg < 0.0:
        raise ValueError(f"payload_kg = {payload_kg!r}: must be finite and >= 0 kg")
    mass = robot.mass + payload_kg
    base = {"payload_kg": float(payload_kg), "mass_kg": float(mass)}
    m = robot.m
    K = len(P)
    verdicts: list[Feasibility | None] = [None] * K
    W = np.empty((K, 6, m))
    R = np.empty((K, 3, 3))
    passed: list[int] = []
    lmin, lmax = robot.cable_length_min, robot.cable_length_max
    limited = limited_axes(robot)
    for i, p in enumerate(P):
        finite = np.isfinite(p)
        if not finite.all():
            k = int(np.flatnonzero(~finite)[0])
            verdicts[i] = Feasibility(False, "non_finite", axis=k, value=float(p[k]), **base)
            continue
        out = np.flatnonzero(((p < robot.pose_min) | (p > robot.pose_max)) & limited)
        if out.size:
            k = int(out[0])
            bounds = (float(robot.pose_min[k]), float(robot.pose_max[k]))
            verdicts[i] = Feasibility(False, "pose_limit", axis=k, value=float(p[k]), bounds=bounds, **base)
            continue
        try:
            Wi, lengths = robot.wrench_and_lengths(p)
        except KinematicsError as exc:
            verdicts[i] = Feasibility(
                False, "kinematics", core_status=exc.code, core_message=exc.message or str(exc), **base
            )
            continue
        bad = np.flatnonzero((lengths < lmin) | (lengths > lmax))
        if bad.size:
            k = int(bad[0])
            verdicts[i] = Feasibility(
                False, "cable_length", cable=k, value=float(lengths[k]), bounds=(float(lmin), float(lmax)), **base
            )
            continue
        W[len(passed)] = Wi
        R[len(passed)] = robot.rotation(p)
        passed.append(i)
    if passed:
        n = len(passed)
        F = _static_wrenches(R[:n], robot.com, mass)
        res = distribute_batch(W[:n], F[:n], robot.t_min, robot.t_max)
        for j, i in enumerate(passed):
            status = TDStatus(int(res.status[j]))
            if not status.is_success:
                verdicts[i] = Feasibility(False, "infeasible_tensions", td_status=status, **base)
                continue
            t = res.tensions[j].copy()
            margins = np.minimum(t - robot.t_min, robot.t_max - t)
            k = int(np.argmin(margins))
            verdicts[i] = Feasibility(
                True, "ok", td_status=status, tensions=t, margin_N=float(margins[k]), weakest_cable=k, **base
            )
    done = [v for v in verdicts if v is not None]
    assert len(done) == K  # every pose got exactly one verdict above
    return done


def check_pose(robot: Robot, pose: npt.ArrayLike, payload_kg: float = 0.0) -> Feasibility:
    """The verdict on one pose (6,) [m, rad] with a payload [kg] at the platform's centre of mass (see the module)."""
    P = _pose_rows(pose)
    if len(P) != 1:
        raise ValueError(f"pose: expected shape (6,), got {np.shape(pose)}")
    return check_poses(robot, P, payload_kg)[0]


def sample_path(
    a: npt.ArrayLike, b: npt.ArrayLike, step_m: float = DEFAULT_STEP_M, step_rad: float = DEFAULT_STEP_RAD
) -> tuple[np.ndarray, np.ndarray]:
    """The samples of the straight segment a -> b (6,) [m, rad]: ``(s, poses)``, s (n,) in [0, 1] and poses (n, 6).

    ``n = ceil(max(|Δxyz| / step_m, max_k |Δangle_k| / step_rad)) + 1``, both ends included; one sample when
    a == b. Consecutive samples are at most step_m [m] apart in position and step_rad [rad] in each angle.

    Raises:
        ValueError: ends not finite (6,) poses, or steps not finite and > 0.
    """
    pa, pb = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if pa.shape != (6,) or pb.shape != (6,) or not (np.isfinite(pa).all() and np.isfinite(pb).all()):
        raise ValueError(f"sample_path: the ends must be finite poses of 6 numbers, got {pa.tolist()}, {pb.tolist()}")
    if not (math.isfinite(step_m) and step_m > 0 and math.isfinite(step_rad) and step_rad > 0):
        raise ValueError(f"sample_path: steps must be finite and > 0, got {step_m!r} m, {step_rad!r} rad")
    d = pb - pa
    spans = max(float(np.linalg.norm(d[:3])) / step_m, float(np.abs(d[3:]).max()) / step_rad)
    n = math.ceil(spans) + 1
    s = np.linspace(0.0, 1.0, n) if n > 1 else np.zeros(1)
    return s, pa + s[:, None] * d


@dataclass(frozen=True, eq=False)
class PathCheck:
    """The verdicts along one sampled segment (see :func:`sample_path`)."""

    s: np.ndarray  # (n,) position along the segment, 0 at a, 1 at b
    poses: np.ndarray  # (n, 6) the samples [m, rad]
    verdicts: tuple[Feasibility, ...]  # one per sample
    payload_kg: float  # [kg]

    @property
    def ok(self) -> bool:
        """Every sample is feasible."""
        return all(v.ok for v in self.verdicts)

    @property
    def first_failure(self) -> int | None:
        """Index of the first infeasible sample, None when all are feasible."""
        return next((i for i, v in enumerate(self.verdicts) if not v.ok), None)

    @property
    def margins_N(self) -> np.ndarray:
        """(n,) tension margin of each sample [N], NaN where there are no admissible tensions."""
        return np.array([v.margin_N if v.margin_N is not None else math.nan for v in self.verdicts])

    def weakest(self) -> int | None:
        """Index of the feasible sample with the smallest tension margin, None when none is feasible."""
        margins = self.margins_N
        if np.isnan(margins).all():
            return None
        return int(np.nanargmin(margins))


def check_path(
    robot: Robot,
    a: npt.ArrayLike,
    b: npt.ArrayLike,
    payload_kg: float = 0.0,
    step_m: float = DEFAULT_STEP_M,
    step_rad: float = DEFAULT_STEP_RAD,
) -> PathCheck:
    """Check every sample of the straight segment a -> b (m, rad) with a payload [kg]; one batched TD call."""
    s, poses = sample_path(a, b, step_m, step_rad)
    return PathCheck(s=s, poses=poses, verdicts=tuple(check_poses(robot, poses, payload_kg)), payload_kg=payload_kg)


def payload_limit(robot: Robot, pose: npt.ArrayLike, hi_kg: float, tol_kg: float = 1.0) -> float:
    """Largest payload [kg] (at the platform's centre of mass, rounded down to whole kg) with which ``pose`` (m, rad)
    is feasible, at most ``hi_kg``; -1 when even the empty platform is not. Bisection to within ``tol_kg`` [kg] on
    the tension distribution alone: the geometric tests do not depend on the payload."""
    p = np.asarray(pose, dtype=float)
    empty = check_pose(robot, p, 0.0)
    if not empty.ok:
        return -1.0
    W = robot.wrench_matrix(p)
    R = robot.rotation(p)[None]

    def holds(kg: float) -> bool:
        return distribute(W, _static_wrenches(R, robot.com, robot.mass + kg)[0], robot.t_min, robot.t_max).ok

    if holds(hi_kg):
        return float(hi_kg)
    lo, hi = 0.0, float(hi_kg)
    while hi - lo > tol_kg:
        mid = 0.5 * (lo + hi)
        if holds(mid):
            lo = mid
        else:
            hi = mid
    return float(math.floor(lo))


#: The C path check's verdict codes (cspr_path_kind) as :data:`Kind`.
_PATH_KINDS: tuple[Kind, ...] = (
    "ok",
    "pose_limit",
    "kinematics",
    "cable_length",
    "infeasible_tensions",
    "infeasible_dynamics",
)
#: Pose "limit" of an axis that has none [rad] (the C check wants finite limits).
_UNBOUNDED = 1e300
#: Evenly spaced instants per segment at least (short, fast segments): a 9-point grid in time plus the two peaks.
DEFAULT_MIN_SAMPLES = 9

_models: weakref.WeakKeyDictionary[Robot, dict] = weakref.WeakKeyDictionary()


def _core_model(robot: Robot) -> dict:
    """The C core's model of the robot (no payload), built once per Robot (it is frozen)."""
    model = _models.get(robot)
    if model is None:
        # imported here: cspr.simulation imports this module
        from cspr.simulation import model_dict

        model = model_dict(robot)
        _models[robot] = model
    return model


@dataclass(frozen=True, eq=False)
class DynamicPathCheck:
    """Every sample of a checked path, in segment then time order (n samples). Units: s, m, rad, N, N m.

    ``static_*`` are the tension distribution of the platform plus payload at rest, ``dyn_*`` that of the
    inverse-dynamics wrench at the planned velocity and acceleration; statuses are -1 where it did not run, margins
    NaN where it found no admissible tensions (or did not run). ``x``, ``xd``, ``xdd`` are the planned pose,
    Euler-rate velocity and acceleration (as the trajectory generator gives them), ``wrench`` the inverse-dynamics
    wrench the cables must apply.
    """

    segment: np.ndarray  # (n,) segment index
    t: np.ndarray  # (n,) time since the segment's start [s]
    s: np.ndarray  # (n,) position along the segment in [0, 1]
    kind_code: np.ndarray  # (n,) cspr_path_kind
    index: np.ndarray  # (n,) axis or cable of a pose_limit or cable_length failure, else -1
    value: np.ndarray  # (n,) the offending coordinate [m, rad], cable length [m] or core status
    x: np.ndarray  # (n, 6) [m, rad]
    xd: np.ndarray  # (n, 6) [m/s, rad/s]
    xdd: np.ndarray  # (n, 6) [m/s^2, rad/s^2]
    wrench: np.ndarray  # (n, 6) [N, N m]
    static_status: np.ndarray  # (n,)
    static_margin_N: np.ndarray  # noqa: N815  (n,) [N]
    static_weakest: np.ndarray  # (n,)
    dyn_status: np.ndarray  # (n,)
    dyn_margin_N: np.ndarray  # noqa: N815  (n,) [N]
    dyn_weakest: np.ndarray  # (n,)
    t_static: np.ndarray  # (n, m) [N]
    t_dyn: np.ndarray  # (n, m) [N]
    payload_kg: np.ndarray  # (segments,) [kg]
    durations_s: np.ndarray  # (segments,) time of each segment [s]
    compute_ns: int  # wall time of the C call [ns]

    @property
    def ok(self) -> bool:
        """Every sample is feasible, at rest and in motion."""
        return bool((self.kind_code == 0).all())

    def kind(self, j: int) -> Kind:
        """The verdict of sample j."""
        return _PATH_KINDS[int(self.kind_code[j])]

    def rows(self, k: int) -> np.ndarray:
        """Indices of segment k's samples."""
        return np.flatnonzero(self.segment == k)

    def first_failure(self, k: int) -> int | None:
        """Index (into all samples) of segment k's first infeasible sample, None when all hold."""
        bad = np.flatnonzero((self.segment == k) & (self.kind_code != 0))
        return int(bad[0]) if bad.size else None

    def verdict(self, robot: Robot, j: int) -> Feasibility:
        """Sample j's verdict as the static check's :class:`Feasibility` (margin and tensions: those in motion
        when feasible)."""
        kg = float(self.payload_kg[int(self.segment[j])])
        base = {"payload_kg": kg, "mass_kg": float(robot.mass + kg)}
        kind = self.kind(j)
        if kind == "pose_limit":
            k = int(self.index[j])
            bounds = (float(robot.pose_min[k]), float(robot.pose_max[k]))
            return Feasibility(False, kind, axis=k, value=float(self.value[j]), bounds=bounds, **base)
        if kind == "kinematics":
            code = int(self.value[j])
            return Feasibility(False, kind, core_status=code, core_message=_core.status_message(code), **base)
        if kind == "cable_length":
            bounds = (float(robot.cable_length_min), float(robot.cable_length_max))
            k = int(self.index[j])
            return Feasibility(False, kind, cable=k, value=float(self.value[j]), bounds=bounds, **base)
        if kind == "infeasible_tensions":
            return Feasibility(False, kind, td_status=TDStatus(int(self.static_status[j])), **base)
        if kind == "infeasible_dynamics":
            return Feasibility(False, kind, td_status=TDStatus(int(self.dyn_status[j])), **base)
        return Feasibility(
            True,
            "ok",
            td_status=TDStatus(int(self.dyn_status[j])),
            tensions=self.t_dyn[j].copy(),
            margin_N=float(self.dyn_margin_N[j]),
            weakest_cable=int(self.dyn_weakest[j]),
            **base,
        )


def check_segments_dynamic(
    robot: Robot,
    starts: npt.ArrayLike,
    ends: npt.ArrayLike,
    payload_kg: Sequence[float] | npt.ArrayLike,
    limits: Mapping[str, float],
    step_m: float = DEFAULT_STEP_M,
    step_rad: float = DEFAULT_STEP_RAD,
    min_samples: int = DEFAULT_MIN_SAMPLES,
) -> DynamicPathCheck:
    """Check the straight segments starts[k] -> ends[k] (S, 6) [m, rad], each carrying payload_kg[k] [kg] at the
    platform's centre of mass, timed by the trajectory generator with ``limits`` (the keys of
    :class:`cspr.simulation.MotionLimits`: v_max_lin [m/s], a_max_lin [m/s^2], v_max_ang [rad/s], a_max_ang
    [rad/s^2], dwell_s [s]): pose and cable-length limits, tensions at rest and in motion, in one C call.

    Raises:
        ValueError: starts, ends and payloads of different lengths.
        CoreError: the core refuses the inputs (a negative payload, limits or steps out of range: invalid_input;
            m != 8, the centroid TD: unsupported).
    """
    A = np.ascontiguousarray(starts, dtype=np.float64).reshape(-1, 6)
    B = np.ascontiguousarray(ends, dtype=np.float64).reshape(-1, 6)
    kg = np.ascontiguousarray(payload_kg, dtype=np.float64).reshape(-1)
    if len(A) != len(B) or len(kg) != len(A) or len(A) == 0:
        raise ValueError(f"check_segments_dynamic: {len(A)} starts, {len(B)} ends, {len(kg)} payloads")
    model = _core_model(robot)
    lim = {k: float(limits[k]) for k in ("v_max_lin", "a_max_lin", "v_max_ang", "a_max_ang", "dwell_s")}
    # an angle whose limits span a full turn bounds nothing (limited_axes): a finite range no pose reaches
    limited = limited_axes(robot)
    lo = np.ascontiguousarray(np.where(limited, robot.pose_min, -_UNBOUNDED))
    hi = np.ascontiguousarray(np.where(limited, robot.pose_max, _UNBOUNDED))
    lmin, lmax = float(robot.cable_length_min), float(robot.cable_length_max)
    S, m = len(A), robot.m
    common = (model, A, B, kg, S, lim, lo, hi, lmin, lmax, float(step_m), float(step_rad), int(min_samples))
    st, n, _ = _core.path_check(*common, None, None)
    if st != 0:
        raise CoreError(st, "path check")
    ints = np.empty((7, n), dtype=np.int32)
    dbl = np.empty(n * (29 + 2 * m))
    st, n2, ns = _core.path_check(*common, ints, dbl)
    if st != 0:
        raise CoreError(st, "path check")
    assert n2 == n  # the same inputs count the same samples

    def block(start: int, width: int) -> np.ndarray:
        return dbl[start * n : (start + width) * n].reshape(n, width) if width > 1 else dbl[start * n : (start + 1) * n]

    static_margin, dyn_margin = block(3, 1), block(4, 1)
    seg = ints[0]
    t = block(0, 1)
    # every segment has at least one sample and ends at tau = 1 (t = its duration): the last sample of each
    durations = t[np.r_[np.flatnonzero(np.diff(seg)), n - 1]]
    return DynamicPathCheck(
        segment=seg,
        t=t,
        s=block(1, 1),
        kind_code=ints[1],
        index=ints[2],
        value=block(2, 1),
        x=block(5, 6),
        xd=block(11, 6),
        xdd=block(17, 6),
        wrench=block(23, 6),
        static_status=ints[3],
        static_margin_N=np.where((ints[3] == 0) | (ints[3] == 1), static_margin, np.nan),
        static_weakest=ints[4],
        dyn_status=ints[5],
        dyn_margin_N=np.where((ints[5] == 0) | (ints[5] == 1), dyn_margin, np.nan),
        dyn_weakest=ints[6],
        t_static=block(29, m),
        t_dyn=block(29 + m, m),
        payload_kg=kg,
        durations_s=durations,
        compute_ns=int(ns),
    )
