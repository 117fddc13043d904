"""The pick-and-place path and its physics check.

Path (poses in m and rad internally; the API speaks degrees)::

    A1 = pick + approach_height  --approach-->  P = pick  --lift-->  L = pick + lift_height
       --transfer-->  A2 = place + approach_height  --place-->  Q = place  --retreat-->  R = place + retreat_height

The payload is on the platform (at its centre of mass) on lift, transfer and place only. The motion runs as legs,
one bus ``load`` + ``start`` each: leg 0 "to_pick" [A1, P] empty, leg 1 "carry" [L, A2, Q] with the payload,
leg 2 "retreat" [R] empty; the scheduler waits ``dwell_s`` between legs (grip, release). The move from wherever the
robot is to A1 is checked by the control service when leg 0 is loaded (it knows the current pose).

Every segment is sampled by :func:`cspr.feasibility.sample_path` (every ``step_m`` and every 3 deg, ends included)
and each sample is checked by :func:`cspr.feasibility.check_poses` (pose limits, cable lengths within the winch
limits, admissible tensions with the C tension distribution for the platform plus the payload, one batched call
per segment); the first failure of a segment becomes an :class:`ErrorItem` built from the verdict's fields (kind,
axis or cable, value, limit), naming the segment, the pose, the cable or axis, the limit, the value and a hint.
:func:`profile_job` returns the same errors with the tension margin of every sample (the console's preview and
``POST /api/v1/jobs/validate``); :func:`plan_job` shares its code and adds the legs.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field

import numpy as np

from cspr.errors import CsprError
from cspr.feasibility import AXES, DEFAULT_STEP_RAD, Feasibility, PathCheck, check_path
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

log = logging.getLogger(__name__)

#: Angular sampling of a segment [rad] (3 deg).
ANGLE_STEP_RAD = DEFAULT_STEP_RAD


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
        """The plan as stored with the job (JSON)."""
        return {
            "segments": [
                {"name": s.name, "start": _deg(s.start), "end": _deg(s.end), "payload_kg": s.payload_kg}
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


def _rad(p: PoseDeg, dz: float = 0.0) -> np.ndarray:
    return np.array([p.x, p.y, p.z + dz, *np.radians([p.rx, p.ry, p.rz])], dtype=float)


def _deg(p: np.ndarray) -> list[float]:
    return [round(float(v), 6) for v in (*p[:3], *np.degrees(p[3:]))]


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


def error_item(robot: Robot, seg: Segment, pose: np.ndarray, fraction: float, v: Feasibility) -> ErrorItem:
    """The ErrorItem of a failed verdict at ``pose`` (m, rad), ``fraction`` along ``seg``: built from the verdict's
    fields (kind, axis or cable, value, limit), never from a message."""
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
            hint = f"at most about {best:g} kg is feasible at this pose; reduce the payload or move the pose"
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
    """The five straight segments of a pick-and-place job (m, rad), with the payload each carries."""
    kg = job.payload_kg
    A1 = _rad(job.pick, job.approach_height_m)
    P = _rad(job.pick)
    L = _rad(job.pick, job.lift_height_m)
    A2 = _rad(job.place, job.approach_height_m)
    Q = _rad(job.place)
    R = _rad(job.place, job.retreat_height_m)
    return [
        Segment("approach", A1, P, 0.0),
        Segment("lift", P, L, kg),
        Segment("transfer", L, A2, kg),
        Segment("place", A2, Q, kg),
        Segment("retreat", Q, R, 0.0),
    ]


@dataclass
class _Checked:
    segments: list[Segment]
    paths: list[PathCheck]
    errors: list[ErrorItem]


def _check_job(robot: Robot, job: JobCreate, step_m: float, max_tilt_deg: float) -> _Checked:
    """The checks a submission gets, in order: the named poses, then (if they pass) every segment's samples."""
    errors = _check_named_poses(robot, job, max_tilt_deg)
    segments = job_segments(job)
    if errors:
        return _Checked(segments, [], errors)
    paths = []
    for seg in segments:
        item, path = check_segment(robot, seg, step_m)
        paths.append(path)
        if item is not None:
            errors.append(item)
    return _Checked(segments, paths, errors)


def _sample(s: float, pose: np.ndarray, v: Feasibility) -> ProfileSample:
    return ProfileSample(
        s=round(s, 6),
        pose=_deg(pose),
        kind=v.kind,
        margin_N=None if v.margin_N is None else round(v.margin_N, 3),
        cable=v.weakest_cable_1,
        td_status=v.td_status.label if v.td_status is not None else None,
    )


def profile_job(robot: Robot, job: JobCreate, step_m: float = 0.05, max_tilt_deg: float = 15.0) -> JobProfile:
    """The job's feasibility profile: the errors a submission would get and the margin of every sample."""
    checked = _check_job(robot, job, step_m, max_tilt_deg)
    segments: list[SegmentProfile] = []
    weakest: WeakestPoint | None = None
    for seg, path in zip(checked.segments, checked.paths, strict=False):
        samples = [_sample(float(s), p, v) for s, p, v in zip(path.s, path.poses, path.verdicts, strict=True)]
        segments.append(SegmentProfile(name=seg.name, payload_kg=seg.payload_kg, samples=samples))
        k = path.weakest()
        if k is not None:
            v = path.verdicts[k]
            assert v.margin_N is not None and v.weakest_cable_1 is not None  # a feasible verdict has both
            if weakest is None or v.margin_N < weakest.margin_N:
                weakest = WeakestPoint(
                    segment=seg.name,
                    s=round(float(path.s[k]), 6),
                    pose=_deg(path.poses[k]),
                    cable=v.weakest_cable_1,
                    margin_N=round(v.margin_N, 3),
                )
    return JobProfile(
        feasible=not checked.errors,
        errors=checked.errors,
        segments=segments,
        weakest=weakest,
        t_min_N=float(robot.t_min.min()),
        t_max_N=float(robot.t_max.max()),
    )


def plan_job(robot: Robot, job: JobCreate, step_m: float = 0.05, max_tilt_deg: float = 15.0) -> Plan:
    """Plan and check a pick-and-place job; raises JobRejectedError with every problem found (one per segment)."""
    checked = _check_job(robot, job, step_m, max_tilt_deg)
    if checked.errors:
        raise JobRejectedError(checked.errors)
    segments = checked.segments
    samples = sum(len(path.s) for path in checked.paths)
    A1, P = segments[0].start, segments[0].end
    L, A2, Q = segments[1].end, segments[2].end, segments[3].end
    R = segments[4].end
    kg = job.payload_kg
    limits = {"v_max_lin": job.speed_m_s, "dwell_s": 0.0}

    def rows(*poses: np.ndarray, after: np.ndarray | None = None) -> list[list[float]]:
        out: list[list[float]] = []
        prev = after
        for p in poses:
            if prev is None or not np.allclose(p, prev, atol=1e-9):
                out.append(_deg(p))
            prev = p
        return out

    legs = [Leg("to_pick", rows(A1, P), 0.0, limits)]
    carry = rows(L, A2, Q, after=P)
    if carry:
        legs.append(Leg("carry", carry, kg, limits, dwell_before_s=job.dwell_s))
    retreat = rows(R, after=Q if carry else P)
    if retreat:
        legs.append(Leg("retreat", retreat, 0.0, limits, dwell_before_s=job.dwell_s))
    return Plan(segments=segments, legs=legs, samples=samples)
