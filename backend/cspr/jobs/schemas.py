"""The REST API's pydantic models (requests, responses, errors).

Units: positions in m, angles in DEGREES (XYZ Euler angles rx, ry, rz, the convention of the C core), masses in kg,
speeds in m/s, times in s. Errors follow the spirit of VDA 5050's error model: a type, a level, references (field,
path segment, pose, cable) and a human description plus a hint.
"""

from __future__ import annotations

import datetime as dt
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator

from cspr.bus import contract

RobotId = Annotated[str, Field(pattern=contract.ROBOT_ID_PATTERN, description="robot id on the bus")]
ClientRef = Annotated[
    str,
    Field(
        min_length=1,
        max_length=64,
        pattern=r"^[A-Za-z0-9][A-Za-z0-9._:-]{0,63}$",
        description="the client's reference of the job, used as idempotency key (unique over all jobs)",
    ),
]
JobState = Literal["queued", "dispatched", "running", "succeeded", "failed", "cancelled", "interrupted"]
Role = Literal["viewer", "integrator", "operator"]  # in the order of their rights (cspr.jobs.security.PERMISSIONS)


class _In(BaseModel):
    """A request body: closed (an unknown field is a 422) and strict: a number must be a JSON number (not a bool,
    not a string such as ``"3"`` or ``" 7e1 "``; an integer is a number where a float is expected), an integer a
    JSON integer, a bool a JSON ``true``/``false`` (not ``"on"``, ``1`` or ``0``)."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, strict=True)


class PoseDeg(_In):
    """A platform pose: position in m (base frame, z up from the ground), orientation in degrees (XYZ Euler)."""

    x: float = Field(ge=-100.0, le=100.0, description="x [m]")
    y: float = Field(ge=-100.0, le=100.0, description="y [m]")
    z: float = Field(ge=-100.0, le=100.0, description="z [m]")
    rx: float = Field(default=0.0, ge=-180.0, le=180.0, description="rotation about x [deg]")
    ry: float = Field(default=0.0, ge=-180.0, le=180.0, description="rotation about y [deg]")
    rz: float = Field(default=0.0, ge=-180.0, le=180.0, description="rotation about z [deg]")

    def as_list(self) -> list[float]:
        """[x, y, z, rx, ry, rz] (m, deg)."""
        return [self.x, self.y, self.z, self.rx, self.ry, self.rz]


class JobCreate(_In):
    """A pick-and-place job. The path: approach above the pick pose (approach_height_m), descend to pick, grip
    (dwell_s), lift (lift_height_m), transfer to above the place pose (approach_height_m), descend to place,
    release (dwell_s), retreat up (retreat_height_m). The payload is carried from pick to place."""

    client_ref: ClientRef
    robot_id: RobotId | None = Field(default=None, description="robot to run it (default: the service's first)")
    pick: PoseDeg = Field(description="platform pose at the grasp (m, deg)")
    place: PoseDeg = Field(description="platform pose at the release (m, deg)")
    payload_kg: float = Field(
        ge=0.0, le=contract.PAYLOAD_MAX_KG, description="payload mass [kg], at the platform's centre of mass"
    )
    approach_height_m: float = Field(default=0.3, ge=0.0, le=2.0, description="approach above pick/place [m]")
    lift_height_m: float = Field(default=0.3, ge=0.0, le=2.0, description="lift above the pick pose [m]")
    retreat_height_m: float = Field(default=0.3, ge=0.0, le=2.0, description="retreat above the place pose [m]")
    # at least 1 mm/s: a slower speed is no motion, and a subnormal one overflows the path's duration
    speed_m_s: float = Field(default=0.3, ge=0.001, le=5.0, description="linear speed limit [m/s], 0.001 to 5")
    dwell_s: float = Field(default=0.5, ge=0.0, le=10.0, description="pause to grip and release [s]")
    priority: int = Field(default=0, ge=-100, le=100, description="higher first; equal priorities by age")


class PriorityUpdate(_In):
    """Change the priority of a queued job."""

    priority: int = Field(ge=-100, le=100)


class ErrorReference(BaseModel):
    """What an error is about (VDA 5050 errorReference)."""

    reference_key: str = Field(description="e.g. field, segment, pose, cable, robot_id, job_id")
    reference_value: str


class ErrorItem(BaseModel):
    """One error: machine-readable type and references, human description and hint."""

    error_type: str = Field(description="e.g. validation_error, infeasible_tensions, cable_length, pose_limit")
    error_level: Literal["WARNING", "FATAL"] = "FATAL"
    error_description: str
    error_references: list[ErrorReference] = Field(default_factory=list)
    hint: str = ""


class ErrorResponse(BaseModel):
    """The body of every 4xx/5xx answer."""

    message: str
    errors: list[ErrorItem] = Field(default_factory=list)


class Transition(BaseModel):
    """One state change of a job."""

    from_state: JobState | None
    to_state: JobState
    at: dt.datetime
    reason: str


class PlannedSegment(BaseModel):
    """One segment of the planned path (poses in m and deg)."""

    name: str
    start: list[float]
    end: list[float]
    payload_kg: float


class JobPublic(BaseModel):
    """A job as the API shows it."""

    id: str
    client_ref: str
    robot_id: str
    state: JobState
    priority: int
    payload_kg: float
    reason: str = Field(description="reason of the last transition")
    leg: int = Field(description="motion being executed (0: to pick, 1: carry, 2: retreat)")
    legs_total: int
    created_by: str
    created_at: dt.datetime
    updated_at: dt.datetime
    started_at: dt.datetime | None
    finished_at: dt.datetime | None
    request: JobCreate
    segments: list[PlannedSegment]
    transitions: list[Transition]


class JobsPage(BaseModel):
    """A page of jobs, newest first."""

    items: list[JobPublic]
    total: int
    offset: int
    limit: int

    def render_json(self) -> bytes:
        """The page as JSON, the same bytes as ``model_dump_json()``, rendered a job at a time: one serializer
        call over 500 jobs holds the interpreter lock for ~10 ms (native code does not hand it over), a job's
        for ~20 µs, so the event loop and the robot commands' threads get it between jobs."""
        one = JobPublic.__pydantic_serializer__.to_json
        items = b",".join(one(item) for item in self.items)
        tail = f',"total":{self.total},"offset":{self.offset},"limit":{self.limit}}}'.encode()
        return b'{"items":[' + items + b"]" + tail


class QueueStatePublic(BaseModel):
    """A robot's queue switches and its queued jobs in dispatch order."""

    robot_id: str
    paused: bool
    auto_advance: bool
    queued: list[str] = Field(description="ids of the queued jobs in dispatch order (the page offset, limit)")
    queued_total: int = Field(default=0, description="how many jobs are queued")
    offset: int = Field(default=0, description="the page's first position in the dispatch order")
    limit: int = Field(default=1000, description="the page's size at most")
    active: str | None = Field(description="the dispatched or running job")
    dispatcher: str | None = Field(
        default=None,
        description="the service instance holding this robot's dispatch lease (host:pid:id), if any and unexpired",
    )
    dispatching_here: bool | None = Field(
        default=None, description="whether the instance that answered dispatches this robot's jobs"
    )
    held_by: str | None = Field(
        default=None,
        description="the failed or interrupted job that holds the queue: nothing is dispatched until an operator "
        "acknowledges (POST .../queue/acknowledge) or requeues that job",
    )
    held_reason: str | None = Field(default=None, description="why the job ended (its last transition's reason)")
    held_since: dt.datetime | None = Field(default=None, description="when the hold began (UTC)")


class QueueUpdate(_In):
    """Change a queue's switches (fields left out are unchanged)."""

    paused: bool | None = Field(default=None, description="true: dispatch nothing new; false: dispatch again")
    auto_advance: bool | None = Field(
        default=None, description="false: dispatch each next job only on POST .../queue/advance"
    )

    @field_validator("paused", "auto_advance", mode="before")
    @classmethod
    def _given_means_a_bool(cls, value: object) -> object:
        # leaving a switch out keeps it; an explicit null is a client bug (what did it mean?), not "unchanged"
        if value is None:
            raise ValueError("must be true or false (leave the field out to keep the switch as it is)")
        return value


class ProfileSample(BaseModel):
    """One sample of a segment's profile."""

    s: float = Field(description="position along the segment, 0 at its start, 1 at its end")
    pose: list[float] = Field(description="x, y, z [m], rx, ry, rz [deg]")
    kind: str = Field(
        description="the verdict: ok, pose_limit, kinematics, cable_length, infeasible_tensions (at rest), "
        "infeasible_dynamics (feasible at rest, not at the planned speed)"
    )
    margin_N: float | None = Field(  # noqa: N815
        description="min over cables of min(t - t_min, t_max - t) [N] of the centroid tensions; null if infeasible"
    )
    cable: int | None = Field(description="the weakest cable (1-based, smallest margin); null if infeasible")
    td_status: str | None = Field(description="status of the tension distribution (null when it did not run)")
    t_s: float | None = Field(default=None, description="planned time since the segment's start [s]")
    dynamic_margin_N: float | None = Field(  # noqa: N815
        default=None,
        description="the same margin [N] for the wrench of the planned motion (gravity, payload, inertia at the "
        "planned velocity and acceleration); null if infeasible or not solved",
    )
    dynamic_cable: int | None = Field(default=None, description="the weakest cable in motion (1-based)")


class SegmentProfile(BaseModel):
    """The samples of one segment (see docs/jobs.md for the sampling rule)."""

    name: str
    payload_kg: float
    samples: list[ProfileSample]


class WeakestPoint(BaseModel):
    """The feasible sample of the whole path with the smallest tension margin."""

    segment: str
    s: float
    pose: list[float] = Field(description="x, y, z [m], rx, ry, rz [deg]")
    cable: int = Field(description="1-based")
    margin_N: float  # noqa: N815


class JobProfile(BaseModel):
    """What a submission of this job would get, without storing it: the verdict, the errors, the tension margin
    along every segment and the weakest point."""

    feasible: bool
    errors: list[ErrorItem] = Field(description="the errors a submission would get (empty when feasible)")
    segments: list[SegmentProfile] = Field(description="empty when a pick or place pose itself is refused")
    weakest: WeakestPoint | None
    weakest_dynamic: WeakestPoint | None = Field(
        default=None, description="the sample with the smallest tension margin in motion (planned speed)"
    )
    duration_s: float | None = Field(
        default=None, description="planned motion time of the five segments at the job's speed, dwells excluded [s]"
    )
    t_min_N: float = Field(description="lowest tension bound used (the rated planning model) [N]")  # noqa: N815
    t_max_N: float = Field(description="highest tension bound used (the rated limit) [N]")  # noqa: N815


class PayloadAt(BaseModel):
    """The largest feasible payload at a pose (bisection on the tension distribution)."""

    pose: list[float] = Field(description="[x, y, z, rx, ry, rz] (m, deg)")
    payload_max_kg: float


class Capability(BaseModel):
    """What a robot accepts, found from its model (not hard-coded)."""

    robot_id: str
    robot_model: str
    cables: int
    platform_mass_kg: float
    units: dict[str, str]
    workspace_bounds: dict[str, list[float]] = Field(description="pose limits of the model (m, deg): min, max")
    operating_box: dict[str, list[float]] = Field(description="box over which payload_max_workspace_kg holds (m)")
    payload_max_centre_kg: float = Field(
        description="largest feasible payload at the centre of the operating box (payload_max_centre_pose), level. "
        "It holds at that pose only: the limit falls with height and distance from the centre, and a job is checked "
        "along its whole path (the lift and approach heights too), so a job at the centre's x, y with nearly this "
        "payload can be refused where its path rises above that height"
    )
    payload_max_centre_pose: list[float] = Field(
        description="the pose payload_max_centre_kg is computed at: x, y, z [m], rx, ry, rz [deg]"
    )
    payload_max_workspace_kg: float = Field(description="largest payload feasible at every grid point of the box")
    payload_contract_max_kg: float = Field(description="bus contract upper bound of payload_kg")
    payload_grid: list[PayloadAt]
    speed_limits: dict[str, float]
    max_tilt_deg: float
    cable_length_limits_m: list[float]
    tension_limits_newton: list[float] = Field(
        description="[t_min, rated t_max] [N]: the static tension limits jobs are checked and payloads rated with"
    )
    tension_limits_control_newton: list[float] = Field(
        description="[t_min, t_max] [N] of the controller: the rated limit leaves the rest for dynamics and feedback"
    )
    supported_actions: list[str]
    robot_commands: list[str]


class WorkspacePublic(BaseModel):
    """The static wrench-feasible workspace on an x-y grid at one height, orientation and payload (a browser
    overlay). A grid point is feasible when admissible cable tensions hold the platform and payload still there
    (centroid tension distribution of the C core; cable length limits are not part of the test).

    Grid layout: ``xs`` (nx) and ``ys`` (ny) are the samples [m], evenly spaced over the robot's pose limits (ends
    included). ``feasible`` has one string per row, row j for ``y = ys[j]``, with one character per column, character
    i for ``x = xs[i]``: ``"1"`` feasible, ``"0"`` not. A browser decodes it with ``row.charCodeAt(i) === 49`` (a row
    string is smaller and parses faster than a list of booleans). ``margin_N[j][i]`` is the tension margin [N] of the
    same point, rounded to 0.1 N, 0 where infeasible."""

    robot_id: str
    robot_model: str
    z_m: float = Field(description="platform height [m]")
    rx_deg: float = Field(description="rotation about x [deg] (XYZ Euler angles)")
    ry_deg: float = Field(description="rotation about y [deg]")
    rz_deg: float = Field(description="rotation about z [deg]")
    payload_kg: float = Field(description="payload at the platform's centre of mass [kg]")
    total_mass_kg: float = Field(description="platform + payload [kg]")
    tension_limits_newton: list[float] = Field(description="[t_min, t_max] [N] used")
    nx: int = Field(description="samples along x (columns)")
    ny: int = Field(description="samples along y (rows)")
    xs: list[float] = Field(description="grid x [m], nx values, increasing")
    ys: list[float] = Field(description="grid y [m], ny values, increasing")
    feasible: list[str] = Field(description="ny strings of nx characters '0'/'1'; feasible[j][i] is (xs[i], ys[j])")
    margin_N: list[list[float]] = Field(  # noqa: N815 (unit suffix)
        description="ny rows of nx tension margins [N] (0.1 N), 0 where infeasible"
    )
    feasible_fraction: float = Field(description="share of the grid points that are feasible [0, 1]")
    compute_ms: float = Field(description="time of the grid computation in the C core [ms]")


class RobotPublic(BaseModel):
    """A robot as the job service sees it."""

    robot_id: str
    alive: bool
    state: dict[str, Any] | None = Field(description="the control service's cspr.state/1 message, if reachable")


class CommandReply(BaseModel):
    """The control service's reply to a command (cspr.reply/1)."""

    robot_id: str
    verb: str
    accepted: bool
    reason: str
    mode_before: str
    mode: str


class TokenInfo(BaseModel):
    """Who is calling."""

    name: str
    role: Role | Literal["anonymous"]


class PermissionPublic(BaseModel):
    """One permission of :data:`cspr.jobs.security.PERMISSIONS` as it applies to the caller."""

    permission: str = Field(description="its key: read, jobs, queue, requeue, robot_stop, robot_restart")
    covers: str = Field(description="what it allows")
    roles: list[Role] = Field(description="the roles that have it, lowest first")
    allowed: bool = Field(description="whether the caller's role has it")
    reason: str = Field(description="empty if allowed, else the role needed, in an operator's words")


class SessionPublic(BaseModel):
    """The caller's role and what it may do: a console disables what the role may not do, with the reason."""

    name: str = Field(description="the token's name (anonymous without a token)")
    role: Role | Literal["anonymous"]
    permissions: list[PermissionPublic]
    robot_commands: dict[str, str] = Field(description="robot command verb -> the permission it needs")
    viewer_url: str = Field(description="the live 3D view (cspr viz) the console links to (CSPR_API_VIEWER_URL)")
