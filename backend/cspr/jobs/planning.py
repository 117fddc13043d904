"""The pick-and-place path and its physics check.

Path (poses in m and rad internally; the API speaks degrees)::

    A1 = pick + approach_height  --approach-->  P = pick  --lift-->  L = pick + lift_height
       --transfer-->  A2 = place + approach_height  --place-->  Q = place  --retreat-->  R = place + retreat_height

The payload is on the platform (at its centre of mass) on lift, transfer and place only. The motion runs as legs,
one bus ``load`` + ``start`` each: leg 0 "to_pick" [A1, P] empty, leg 1 "carry" [L, A2, Q] with the payload,
leg 2 "retreat" [R] empty; the scheduler waits ``dwell_s`` between legs (grip, release). The move from wherever the
robot is to A1 is checked by the control service when leg 0 is loaded (it knows the current pose).

The five segments are checked with dynamics in one C call (:func:`cspr.feasibility.check_segments_dynamic`): each
is timed by the trajectory generator the robot runs with the limits its leg sends (:func:`job_limits`: the job's
speed, the other limits of the control service's defaults), sampled in time (at most ``step_m`` and 3 deg apart,
ends and the instants of peak acceleration included), and every sample is checked for the pose limits, the cable
lengths within the winch limits, admissible tensions of the C tension distribution for the platform plus the
payload at rest, and for the wrench of the planned motion (inverse dynamics, eqs. (18)-(20)). The first failure of
a segment becomes an :class:`ErrorItem` built from the verdict's fields (kind, axis or cable, value, limit), naming
the segment, the pose, the cable or axis, the limit, the value and a hint; a job feasible at rest but not at its
speed (``infeasible_dynamics``) gets the highest speed (0.01 m/s steps) at which the whole path passes, searched by
bisection (:func:`dynamic_speed_limit`). :func:`profile_job` returns the same errors with the tension margins at
rest and in motion of every sample (the console's preview and ``POST /api/v1/jobs/validate``); :func:`plan_job`
shares its code and adds the legs.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import numpy as np

from cspr.errors import CoreStatusError, CsprError
from cspr.feasibility import (
    AXES,
    DEFAULT_STEP_RAD,
    DynamicPathCheck,
    Feasibility,
    PathCheck,
    check_path,
    check_segments_dynamic,
    unwrap_angles,
)
from cspr.jobs.capability import payload_limit
from cspr.jobs.schemas import (
    ErrorItem,
    ErrorReference,
    JobCreate,
    JobProfile,
    PoseDeg,
    ProfileSample,
    SegmentProfile,
    WeakestPoint,
)
from cspr.robot import Robot
from cspr.simulation import MotionLimits
from cspr.tension_distribution import TDStatus

log = logging.getLogger(__name__)

#: Angular sampling of a segment [rad] (3 deg).
ANGLE_STEP_RAD = DEFAULT_STEP_RAD
#: Slowest speed the speed hint considers [m/s], and its resolution.
SPEED_HINT_MIN_M_S = 0.01


class JobRejectedError(CsprError, ValueError):
    """The job cannot run; ``errors`` say where and why."""

    def __init__(self, errors: list[ErrorItem]) -> None:
        self.errors = errors
        super().__init__("; ".join(e.error_description for e in errors))


@dataclass
class Segment:
    """One straight segment of the path (m, rad)."""

    name: str
    start: np.ndarray
    end: np.ndarray
    payload_kg: float


@dataclass
class Leg:
    """One motion sent to the control service: waypoints (m, deg, the bus's default unit) and its payload."""

    name: str
    waypoints_deg: list[list[float]]
    payload_kg: float
    limits: dict[str, float]
    dwell_before_s: float = 0.0


@dataclass
class Plan:
    """The planned path of a job."""

    segments: list[Segment]
    legs: list[Leg]
    samples: int = 0
    timings: dict[str, float] = field(default_factory=dict)

    def to_json(self) -> dict:
        """The plan as stored with the job (JSON; built once per plan and shared: do not modify it)."""
        if self._stored is None:
            deg = _deg_memo()
            self._stored = {
                "segments": [
                    {"name": s.name, "start": deg(s.start), "end": deg(s.end), "payload_kg": s.payload_kg}
                    for s in self.segments
                ],
                "legs": [
                    {
                        "name": leg.name,
                        "waypoints_deg": leg.waypoints_deg,
                        "payload_kg": leg.payload_kg,
                        "limits": leg.limits,
                        "dwell_before_s": leg.dwell_before_s,
                    }
                    for leg in self.legs
                ],
            }
        return self._stored

    _stored: dict | None = field(default=None, init=False, repr=False, compare=False)


def _deg(p: np.ndarray) -> list[float]:
    return [round(v, 6) for v in (*p[:3].tolist(), *np.degrees(p[3:]).tolist())]


def _deg_memo() -> Callable[[np.ndarray], list[float]]:
    """:func:`_deg`, computed once per pose array (by identity: a job's segments and legs share their six poses);
    each call returns a new list."""
    memo: dict[int, tuple[np.ndarray, list[float]]] = {}

    def deg(p: np.ndarray) -> list[float]:
        hit = memo.get(id(p))
        if hit is None or hit[0] is not p:
            hit = memo[id(p)] = (p, _deg(p))
        return list(hit[1])

    return deg


def fmt_pose(p: np.ndarray) -> str:
    """``x=0.500 y=0.200 z=1.800 m, rx=0.0 ry=0.0 rz=10.0 deg``."""
    d = _deg(p)
    return f"x={d[0]:.3f} y={d[1]:.3f} z={d[2]:.3f} m, rx={d[3]:.1f} ry={d[4]:.1f} rz={d[5]:.1f} deg"


def _refs(**kv: object) -> list[ErrorReference]:
    return [ErrorReference(reference_key=k, reference_value=str(v)) for k, v in kv.items() if v is not None]


def _check_named_poses(robot: Robot, job: JobCreate, max_tilt_deg: float) -> list[ErrorItem]:
    errors = []
    lo = [*robot.pose_min[:3], *np.degrees(robot.pose_min[3:])]
    hi = [*robot.pose_max[:3], *np.degrees(robot.pose_max[3:])]
    for name in ("pick", "place"):
        pose: PoseDeg = getattr(job, name)
        vals = pose.as_list()
        for k, axis in enumerate(AXES):
            if not lo[k] <= vals[k] <= hi[k]:
                unit = "m" if k < 3 else "deg"
                errors.append(
                    ErrorItem(
                        error_type="pose_limit",
                        error_description=f"{name}.{axis} = {vals[k]:g} {unit} is outside the robot's workspace "
                        f"[{lo[k]:g}, {hi[k]:g}] {unit}",
                        error_references=_refs(field=f"{name}.{axis}", value=vals[k]),
                        hint=f"choose {axis} within [{lo[k]:g}, {hi[k]:g}] {unit} (see the capability endpoint)",
                    )
                )
        for axis in ("rx", "ry"):
            v = getattr(pose, axis)
            if abs(v) > max_tilt_deg:
                errors.append(
                    ErrorItem(
                        error_type="orientation_limit",
                        error_description=f"{name}.{axis} = {v:g} deg exceeds the tilt limit of {max_tilt_deg:g} deg",
                        error_references=_refs(field=f"{name}.{axis}", value=v),
                        hint=f"keep |rx| and |ry| within {max_tilt_deg:g} deg; rz is free",
                    )
                )
    return errors


def _limit_text(lo: float, hi: float, unit: str) -> str:
    return f"[{lo:g}, {hi:g}] {unit}"


def error_item(
    robot: Robot,
    seg: Segment,
    pose: np.ndarray,
    fraction: float,
    v: Feasibility,
    speed_m_s: float | None = None,
    speed_ok_m_s: float | None = None,
) -> ErrorItem:
    """The ErrorItem of a failed verdict at ``pose`` (m, rad), ``fraction`` along ``seg``: built from the verdict's
    fields (kind, axis or cable, value, limit), never from a message. An ``infeasible_dynamics`` verdict names the
    requested speed ``speed_m_s`` [m/s] and, when one exists, the slower speed ``speed_ok_m_s`` at which the job
    passes."""
    where = f"{seg.name} segment at {fmt_pose(pose)}"
    refs: dict[str, object] = {"segment": seg.name, "pose": _deg(pose), "fraction": round(fraction, 3)}
    if v.kind == "cable_length" and v.cable is not None and v.bounds is not None and v.value is not None:
        limit = _limit_text(*v.bounds, "m")
        refs.update(cable=v.cable + 1, value=round(v.value, 4), limit=limit)
        return ErrorItem(
            error_type="cable_length",
            error_description=f"{where}: cable {v.cable + 1} would be {v.value:.3f} m long, outside the winch "
            f"limits {limit}",
            error_references=_refs(**refs),
            hint="move the pose away from that cable's exit point (or lower it)",
        )
    if v.kind == "pose_limit" and v.axis is not None and v.bounds is not None and v.value is not None:
        k = v.axis
        unit, scale = ("m", 1.0) if k < 3 else ("deg", 180.0 / math.pi)
        value = v.value * scale
        limit = _limit_text(v.bounds[0] * scale, v.bounds[1] * scale, unit)
        refs.update(axis=AXES[k], value=round(value, 6), limit=limit)
        return ErrorItem(
            error_type="pose_limit",
            error_description=f"{where}: {AXES[k]} = {value:g} {unit} is outside the robot's pose limits {limit}",
            error_references=_refs(**refs),
            hint="reduce the approach, lift or retreat height, or move the pose inside the workspace",
        )
    if v.kind == "infeasible_tensions":
        refs["payload_kg"] = seg.payload_kg
        if v.td_status is not None:
            refs["td_status"] = v.td_status.label
        tmin, tmax = float(robot.t_min.min()), float(robot.t_max.max())
        bounds = f"in [{tmin:g}, {tmax:g}] N"
        best = payload_limit(robot, pose) if seg.payload_kg > 0 else -1.0
        if best >= 0:
            # the empty platform holds this pose: the payload is what makes it infeasible
            description = (
                f"{where}: no admissible tensions {bounds} with {seg.payload_kg:g} kg payload "
                f"({robot.mass + seg.payload_kg:g} kg with the platform)"
            )
            hint = (
                f"at most about {best:g} kg is feasible at this pose (z = {pose[2]:.2f} m); reduce the payload, "
                "lower the path (lift, approach heights) or move it towards the centre: the capability's payload "
                "at the centre holds at the operating box's centre height only"
            )
        else:
            carried = f"; this segment carries {seg.payload_kg:g} kg" if seg.payload_kg > 0 else ""
            description = (
                f"{where}: no admissible tensions {bounds} even for the empty platform ({robot.mass:g} kg){carried}"
            )
            hint = "even the empty platform cannot hold this pose: move it towards the workspace centre"
        return ErrorItem(
            error_type="infeasible_tensions",
            error_description=description,
            error_references=_refs(**refs),
            hint=hint,
        )
    if v.kind == "infeasible_dynamics":
        refs["payload_kg"] = seg.payload_kg
        if v.td_status is not None:
            refs["td_status"] = v.td_status.label
        refs["speed_m_s"] = speed_m_s
        refs["speed_ok_m_s"] = speed_ok_m_s
        tmin, tmax = float(robot.t_min.min()), float(robot.t_max.max())
        at = f" at {speed_m_s:g} m/s" if speed_m_s is not None else ""
        if speed_ok_m_s is not None:
            hint = f"lower speed_m_s to {speed_ok_m_s:g} m/s or less (the whole path passes at that speed)"
        else:
            hint = "no slower speed passes (the rotation or acceleration limits bind): move the pose inwards"
        return ErrorItem(
            error_type="infeasible_dynamics",
            error_description=f"{where}: feasible at rest but no admissible tensions in [{tmin:g}, {tmax:g}] N for "
            f"the planned motion{at} with {seg.payload_kg:g} kg payload (inertia of "
            f"{robot.mass + seg.payload_kg:g} kg at the planned acceleration)",
            error_references=_refs(**refs),
            hint=hint,
        )
    if v.core_status is not None:
        refs["core_status"] = v.core_status
    return ErrorItem(
        error_type="kinematics",
        error_description=f"{where}: {v.reason()}",
        error_references=_refs(**refs),
        hint="move the pose inside the workspace",
    )


def check_segment(robot: Robot, seg: Segment, step_m: float) -> tuple[ErrorItem | None, PathCheck]:
    """Check every sample of a segment (:func:`cspr.feasibility.sample_path`, ends included): the first failure as
    an ErrorItem (None when all hold), and the verdicts of every sample."""
    path = check_path(robot, seg.start, seg.end, seg.payload_kg, step_m, ANGLE_STEP_RAD)
    k = path.first_failure
    if k is None:
        return None, path
    return error_item(robot, seg, path.poses[k], float(path.s[k]), path.verdicts[k]), path


def job_segments(job: JobCreate) -> list[Segment]:
    """The five straight segments of a pick-and-place job (m, rad), with the payload each carries. The angles are
    unwrapped along the path so that it turns the short way (pick rz 179 deg to place rz -179 deg turns 2 deg,
    reaching rz 181 deg: the same orientation as -179)."""
    kg = job.payload_kg
    pick, place = job.pick, job.place
    poses = np.array(
        [
            [pick.x, pick.y, pick.z + job.approach_height_m, pick.rx, pick.ry, pick.rz],
            [pick.x, pick.y, pick.z, pick.rx, pick.ry, pick.rz],
            [pick.x, pick.y, pick.z + job.lift_height_m, pick.rx, pick.ry, pick.rz],
            [place.x, place.y, place.z + job.approach_height_m, place.rx, place.ry, place.rz],
            [place.x, place.y, place.z, place.rx, place.ry, place.rz],
            [place.x, place.y, place.z + job.retreat_height_m, place.rx, place.ry, place.rz],
        ],
        dtype=float,
    )
    poses[:, 3:] = np.radians(poses[:, 3:])
    A1, P, L, A2, Q, R = unwrap_angles(poses)
    return [
        Segment("approach", A1, P, 0.0),
        Segment("lift", P, L, kg),
        Segment("transfer", L, A2, kg),
        Segment("place", A2, Q, kg),
        Segment("retreat", Q, R, 0.0),
    ]


def job_limits(job: JobCreate, base: MotionLimits | None = None) -> dict[str, float]:
    """The limits every leg of the job sends with its ``load`` (and the path check times the path with): the job's
    speed as v_max_lin [m/s], no dwell inside a leg, the other limits those of ``base`` (default: the control
    service's defaults, :class:`cspr.simulation.MotionLimits`)."""
    limits = (base or MotionLimits()).model_dump()
    limits.update(v_max_lin=float(job.speed_m_s), dwell_s=0.0)
    return limits


def _run_check(robot: Robot, segments: list[Segment], limits: Mapping[str, float], step_m: float) -> DynamicPathCheck:
    try:
        return check_segments_dynamic(
            robot,
            [seg.start for seg in segments],
            [seg.end for seg in segments],
            [seg.payload_kg for seg in segments],
            limits,
            step_m,
            ANGLE_STEP_RAD,
        )
    except CoreStatusError as exc:  # values the core cannot time or sample: a refusal, never a server error
        raise JobRejectedError(
            [
                ErrorItem(
                    error_type="kinematics",
                    error_description=f"the path check refused the job's values: {exc.name}: {exc.message}",
                    error_references=_refs(core_status=exc.code, speed_m_s=limits.get("v_max_lin")),
                    hint="use speeds, heights and poses within the documented ranges (see the capability endpoint)",
                )
            ]
        ) from None


def dynamic_speed_limit(
    robot: Robot, segments: list[Segment], limits: Mapping[str, float], step_m: float
) -> float | None:
    """The highest speed limit v_max_lin [m/s] (a multiple of 0.01 m/s, at most the one in ``limits``) at which no
    sample of the path is ``infeasible_dynamics``; None when even 0.01 m/s does not pass. The sampled poses do not
    depend on the speed (the samples are at fixed fractions of each segment's time), so the other verdicts do not
    change with it. Bisection on v: the inertial wrench falls with the acceleration, which falls with v while v
    binds; the result is checked, not assumed."""

    def passes(v: float) -> bool:
        check = _run_check(robot, segments, {**limits, "v_max_lin": v}, step_m)
        return not bool((check.kind_code == 5).any())

    lo, hi = SPEED_HINT_MIN_M_S, float(limits["v_max_lin"])
    if hi <= lo or not passes(lo):
        return None
    while hi - lo > 0.5 * SPEED_HINT_MIN_M_S:
        mid = 0.5 * (lo + hi)
        if passes(mid):
            lo = mid
        else:
            hi = mid
    rounded = math.floor(lo / SPEED_HINT_MIN_M_S + 1e-9) * SPEED_HINT_MIN_M_S
    if rounded >= SPEED_HINT_MIN_M_S and passes(rounded):
        return round(rounded, 2)
    return round(lo, 4)


class SpeedSearchNeededError(Exception):
    """Raised by :func:`plan_job` with ``search_speed=False`` for a job refused at its speed in motion: the refusal's
    hint (the speed that would pass) costs about a dozen more path checks, which the caller runs where that may
    take milliseconds (the API: on a worker thread, not on its event loop)."""


@dataclass
class _Checked:
    segments: list[Segment]
    check: DynamicPathCheck | None
    errors: list[ErrorItem]
    limits: dict[str, float]


def _check_job(
    robot: Robot,
    job: JobCreate,
    step_m: float,
    max_tilt_deg: float,
    base: MotionLimits | None,
    search_speed: bool = True,
) -> _Checked:
    """The checks a submission gets, in order: the named poses, then (if they pass) every segment's samples, at rest
    and in motion. A sample infeasible in motion raises SpeedSearchNeededError unless ``search_speed``."""
    errors = _check_named_poses(robot, job, max_tilt_deg)
    segments = job_segments(job)
    limits = job_limits(job, base)
    if errors:
        return _Checked(segments, None, errors, limits)
    check = _run_check(robot, segments, limits, step_m)
    speed_ok: float | None = None
    if bool((check.kind_code == 5).any()):
        if not search_speed:
            raise SpeedSearchNeededError
        speed_ok = dynamic_speed_limit(robot, segments, limits, step_m)
    for k, seg in enumerate(segments) if check.kind_code.any() else ():  # a feasible path: nothing to look up
        j = check.first_failure(k)
        if j is not None:
            v = check.verdict(robot, j)
            errors.append(error_item(robot, seg, check.x[j], float(check.s[j]), v, job.speed_m_s, speed_ok))
    return _Checked(segments, check, errors, limits)


def _samples(check: DynamicPathCheck) -> list[ProfileSample]:
    """Every sample of the check as the profile's ProfileSample (rounded as :func:`_deg`: 6 decimals, margins 3),
    the arrays converted in bulk (a Python round per number cost more than the C check)."""
    poses = np.round(np.concatenate([check.x[:, :3], np.degrees(check.x[:, 3:])], axis=1), 6).tolist()
    s, t = np.round(check.s, 6).tolist(), np.round(check.t, 6).tolist()
    ms, md = np.round(check.static_margin_N, 3).tolist(), np.round(check.dyn_margin_N, 3).tolist()
    st, dt = check.static_status.tolist(), check.dyn_status.tolist()
    sw, dw = check.static_weakest.tolist(), check.dyn_weakest.tolist()
    labels = {int(v): v.label for v in TDStatus}
    out = []
    for j in range(len(s)):
        ok_s, ok_d = st[j] in (0, 1), dt[j] in (0, 1)
        out.append(
            ProfileSample(
                s=s[j],
                pose=poses[j],
                kind=check.kind(j),
                margin_N=ms[j] if ok_s else None,
                cable=sw[j] + 1 if ok_s and sw[j] >= 0 else None,
                td_status=labels.get(st[j]) if st[j] >= 0 else None,
                t_s=t[j],
                dynamic_margin_N=md[j] if ok_d else None,
                dynamic_cable=dw[j] + 1 if ok_d and dw[j] >= 0 else None,
            )
        )
    return out


def _weakest(
    check: DynamicPathCheck, segments: list[Segment], margins: np.ndarray, status: np.ndarray, weakest: np.ndarray
) -> WeakestPoint | None:
    usable = np.where((status == 0) | (status == 1), margins, np.nan)
    if np.isnan(usable).all():
        return None
    j = int(np.nanargmin(usable))
    return WeakestPoint(
        segment=segments[int(check.segment[j])].name,
        s=round(float(check.s[j]), 6),
        pose=_deg(check.x[j]),
        cable=int(weakest[j]) + 1,
        margin_N=round(float(usable[j]), 3),
    )


def profile_job(
    robot: Robot,
    job: JobCreate,
    step_m: float = 0.05,
    max_tilt_deg: float = 15.0,
    limits: MotionLimits | None = None,
) -> JobProfile:
    """The job's feasibility profile: the errors a submission would get and the margins at rest and in motion of
    every sample (``limits``: the control service's motion limits, :func:`job_limits`)."""
    checked = _check_job(robot, job, step_m, max_tilt_deg, limits)
    segments: list[SegmentProfile] = []
    weakest = weakest_dynamic = None
    duration = None
    check = checked.check
    if check is not None:
        every = _samples(check)
        for k, seg in enumerate(checked.segments):
            samples = [every[int(j)] for j in check.rows(k)]
            segments.append(SegmentProfile(name=seg.name, payload_kg=seg.payload_kg, samples=samples))
        weakest = _weakest(check, checked.segments, check.static_margin_N, check.static_status, check.static_weakest)
        weakest_dynamic = _weakest(check, checked.segments, check.dyn_margin_N, check.dyn_status, check.dyn_weakest)
        duration = round(float(check.durations_s.sum()), 6)
    return JobProfile(
        feasible=not checked.errors,
        errors=checked.errors,
        segments=segments,
        weakest=weakest,
        weakest_dynamic=weakest_dynamic,
        duration_s=duration,
        t_min_N=float(robot.t_min.min()),
        t_max_N=float(robot.t_max.max()),
    )


def plan_job(
    robot: Robot,
    job: JobCreate,
    step_m: float = 0.05,
    max_tilt_deg: float = 15.0,
    limits: MotionLimits | None = None,
    search_speed: bool = True,
) -> Plan:
    """Plan and check a pick-and-place job; raises JobRejectedError with every problem found (one per segment).
    ``limits``: the control service's motion limits (:func:`job_limits`); the legs send them with the job's speed.
    ``search_speed=False``: a job infeasible in motion raises SpeedSearchNeededError instead (the refusal's speed
    hint not searched; see there)."""
    checked = _check_job(robot, job, step_m, max_tilt_deg, limits, search_speed)
    if checked.errors:
        raise JobRejectedError(checked.errors)
    assert checked.check is not None  # no errors: the segments were checked
    segments = checked.segments
    samples = len(checked.check.t)
    A1, P = segments[0].start, segments[0].end
    L, A2, Q = segments[1].end, segments[2].end, segments[3].end
    R = segments[4].end
    kg = job.payload_kg
    limits = checked.limits

    deg = _deg_memo()

    def rows(*poses: np.ndarray, after: np.ndarray | None = None) -> list[list[float]]:
        out: list[list[float]] = []
        prev = after
        for p in poses:
            if prev is None or float(np.abs(p - prev).max()) > 1e-9:
                out.append(deg(p))
            prev = p
        return out

    legs = [Leg("to_pick", rows(A1, P), 0.0, limits)]
    carry = rows(L, A2, Q, after=P)
    if carry:
        legs.append(Leg("carry", carry, kg, limits, dwell_before_s=job.dwell_s))
    retreat = rows(R, after=Q if carry else P)
    if retreat:
        legs.append(Leg("retreat", retreat, 0.0, limits, dwell_before_s=job.dwell_s))
    timings = {"path_check_ms": checked.check.compute_ns * 1e-6}
    return Plan(segments=segments, legs=legs, samples=samples, timings=timings)
