"""The pick-and-place path and its physics check.

Path (poses in m and rad internally; the API speaks degrees)::

    A1 = pick + approach_height  --approach-->  P = pick  --lift-->  L = pick + lift_height
       --transfer-->  A2 = place + approach_height  --place-->  Q = place  --retreat-->  R = place + retreat_height

The payload is on the platform (at its centre of mass) on lift, transfer and place only. The motion runs as legs,
one bus ``load`` + ``start`` each: leg 0 "to_pick" [A1, P] empty, leg 1 "carry" [L, A2, Q] with the payload,
leg 2 "retreat" [R] empty; the scheduler waits ``dwell_s`` between legs (grip, release). The move from wherever the
robot is to A1 is checked by the control service when leg 0 is loaded (it knows the current pose).

Every segment is sampled every ``step_m`` (and every ~3 deg) and each sample is checked with
:func:`cspr.simulation.check_motion` (pose limits, cable lengths within the winch limits, admissible tensions with
the C tension distribution for the platform plus the payload); a failure becomes an :class:`ErrorItem` naming the
segment, the pose, the cable when there is one, the reason and a hint.
"""

from __future__ import annotations

import logging
import math
import re
from dataclasses import dataclass, field

import numpy as np

from cspr.jobs.capability import payload_limit
from cspr.jobs.schemas import ErrorItem, ErrorReference, JobCreate, PoseDeg
from cspr.robot import Robot
from cspr.simulation import SimulationInputError, check_motion

log = logging.getLogger(__name__)

ANGLE_STEP_RAD = math.radians(3.0)
_CABLE = re.compile(r"cable (\d+) length ([-0-9.e]+) m outside \[([-0-9.e]+), ([-0-9.e]+)\] m")
_COORD = re.compile(r"coordinate (\d) outside the pose limits")
_AXES = ("x", "y", "z", "rx", "ry", "rz")


class JobRejectedError(ValueError):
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
        for k, axis in enumerate(_AXES):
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


def _item_from_reason(robot: Robot, seg: Segment, pose: np.ndarray, fraction: float, reason: str) -> ErrorItem:
    where = f"{seg.name} segment at {fmt_pose(pose)}"
    refs: dict[str, object] = {"segment": seg.name, "pose": _deg(pose), "fraction": round(fraction, 3)}
    m = _CABLE.search(reason)
    if m:
        k = int(m.group(1))
        refs["cable"] = k
        return ErrorItem(
            error_type="cable_length",
            error_description=f"{where}: cable {k} would be {float(m.group(2)):.3f} m long, outside the winch "
            f"limits [{m.group(3)}, {m.group(4)}] m",
            error_references=_refs(**refs),
            hint="move the pose away from that cable's exit point (or lower it)",
        )
    m = _COORD.search(reason)
    if m:
        k = int(m.group(1))
        refs["axis"] = _AXES[k]
        return ErrorItem(
            error_type="pose_limit",
            error_description=f"{where}: {_AXES[k]} is outside the robot's pose limits",
            error_references=_refs(**refs),
            hint="reduce the approach, lift or retreat height, or move the pose inside the workspace",
        )
    if "no admissible tensions" in reason:
        refs["payload_kg"] = seg.payload_kg
        best = payload_limit(robot, pose)
        if best < 0:
            hint = "even the empty platform cannot hold this pose: move it towards the workspace centre"
        elif seg.payload_kg > 0:
            hint = f"at most about {best:g} kg is feasible at this pose; reduce the payload or move the pose"
        else:
            hint = "move the pose towards the workspace centre"
        return ErrorItem(
            error_type="infeasible_tensions",
            error_description=f"{where}: no admissible tensions with {seg.payload_kg:g} kg payload "
            f"({robot.mass + seg.payload_kg:g} kg with the platform)",
            error_references=_refs(**refs),
            hint=hint,
        )
    return ErrorItem(
        error_type="kinematics",
        error_description=f"{where}: {reason}",
        error_references=_refs(**refs),
        hint="move the pose inside the workspace",
    )


def check_segment(robot: Robot, seg: Segment, step_m: float) -> tuple[ErrorItem | None, int]:
    """Check every sample of a segment (ends included); the first failure as an ErrorItem, and the sample count."""
    a, b = seg.start, seg.end
    dist = max(float(np.linalg.norm(b[:3] - a[:3])) / step_m, float(np.abs(b[3:] - a[3:]).max()) / ANGLE_STEP_RAD)
    n = max(2, math.ceil(dist) + 1)
    for i, s in enumerate(np.linspace(0.0, 1.0, n)):
        p = a + s * (b - a)
        try:
            check_motion(robot, p[None, :], seg.payload_kg, step_m)
        except SimulationInputError as exc:
            reason = str(exc).split("(m, deg): ", 1)[-1]
            return _item_from_reason(robot, seg, p, float(s), reason), i + 1
    return None, n


def plan_job(robot: Robot, job: JobCreate, step_m: float = 0.05, max_tilt_deg: float = 15.0) -> Plan:
    """Plan and check a pick-and-place job; raises JobRejectedError with every problem found (one per segment)."""
    errors = _check_named_poses(robot, job, max_tilt_deg)
    if errors:
        raise JobRejectedError(errors)
    kg = job.payload_kg
    A1 = _rad(job.pick, job.approach_height_m)
    P = _rad(job.pick)
    L = _rad(job.pick, job.lift_height_m)
    A2 = _rad(job.place, job.approach_height_m)
    Q = _rad(job.place)
    R = _rad(job.place, job.retreat_height_m)
    segments = [
        Segment("approach", A1, P, 0.0),
        Segment("lift", P, L, kg),
        Segment("transfer", L, A2, kg),
        Segment("place", A2, Q, kg),
        Segment("retreat", Q, R, 0.0),
    ]
    samples = 0
    for seg in segments:
        item, n = check_segment(robot, seg, step_m)
        samples += n
        if item is not None:
            errors.append(item)
    if errors:
        raise JobRejectedError(errors)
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
