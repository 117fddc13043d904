"""Type stub of ``cspr._core``, the thin CPython binding of the C real-time core (backend/core).

Arrays travel through the buffer protocol: C-contiguous float64 (``'d'``), int32 (``'i'``) or int64 (``'q'``)
buffers of the exact size (``ValueError`` otherwise, ``TypeError`` for a wrong format); ``*_out`` arguments are
written in place. Units: m, rad, N, N m, kg, s unless a name says otherwise. Status codes are ints of the C
``cspr_status`` table (``names()["statuses"]``); :class:`CoreError` carries one when the binding raises.
"""

from collections.abc import Sequence
from typing import Any, Final, Literal, TypedDict, final

from typing_extensions import Buffer

from cspr.errors import CsprError

MAX_CABLES: Final[int]  # 16
MAX_VERTICES: Final[int]  # 2 * MAX_CABLES
MAX_WAYPOINTS: Final[int]  # 64 waypoints of a job + the held pose
WARM_START_SIZE: Final[int]  # bytes of a TD warm-start buffer
TD_RESULT_SIZE: Final[int]  # bytes of a cspr_td_result (what td_solve_fast returns)
TD_RESULT_LAYOUT: Final[dict[str, int]]  # byte offset of each cspr_td_result field, and "size"
STATUS_COUNT: Final[int]
SIM_SAMPLE_DOUBLES: Final[int]  # float64 values per logged simulation sample

class CoreError(CsprError, ValueError):
    """A C core status that is not a success: ``code`` (int), ``name`` ("infeasible", ...), ``message``; one of the
    package's exception family (:class:`cspr.errors.CsprError`)."""

    code: int
    name: str
    message: str

@final
class SimHandle:
    """Opaque: a simulation (``sim_new``)."""

@final
class ServiceHandle:
    """Opaque: a control service loop (``svc_new``)."""

@final
class DriveRing:
    """Opaque: the rings to external drives (``drive_ring_new``)."""

@final
class PlantHandle:
    """Opaque: a simulated plant on its own (``plant_new``), the shafts of simulated CAN drives."""

_Pose = list[float] | tuple[float, ...]  # 6 values [m, rad]
_Waypoints = list[list[float]] | list[tuple[float, ...]]

class Names(TypedDict):
    modes: tuple[str, ...]
    commands: tuple[str, ...]  # bus verbs in C enum order (verb code = index + 1)
    faults: tuple[str, ...]  # controller fault bits, bit order
    stop_reasons: tuple[str, ...]  # CSPR_STOP_* bits, bit order
    event_kinds: tuple[str, ...]  # loop events (kind code = index + 1)
    td_methods: tuple[str, ...]  # method code = index
    statuses: tuple[str, ...]  # cspr_status code = index
    drive_faults: tuple[str, ...]  # CSPR_DRIVE_FAULT_* bits, bit order
    outcomes: tuple[str, ...]  # how a motion ended: "", "completed", "aborted", "fault", "estop"

class SvcNames(TypedDict):
    modes: list[str]
    commands: list[str]
    valid: dict[str, list[str]]

class RtReport(TypedDict):
    status: int
    fifo: str
    mlock: str
    affinity: str
    fifo_ok: int
    mlock_ok: int
    affinity_ok: int

class RtRunReport(RtReport):
    ticks: int
    overruns: int
    logged: int

class SimState(TypedDict):
    t: float
    sigma: float
    phase: int
    stop_reasons: int
    td_failures: int
    torque_limit_ticks: int
    slack_events: int
    finished: int
    duration: float
    tick: int

class SvcInfo(TypedDict):
    mode: str
    ticks: int
    overruns: int
    telemetry_dropped: int
    events_dropped: int
    replies_dropped: int
    commands_dropped: int
    m: int
    last_motion_id: int  # 0: no motion finished yet
    last_motion_outcome: Literal["", "completed", "aborted", "fault", "estop"]
    last_motion_t: float  # loop time it ended [s]

class Reply(TypedDict):
    id: int
    verb: str
    accepted: bool
    mode_before: str
    mode_after: str
    t: float
    reason: str

class Event(TypedDict):
    t: float
    kind: str
    mode: str
    detail: int
    motion_id: int
    wall_time: float  # when the loop emitted it [s since the Unix epoch]

class Telemetry(TypedDict):
    t: float
    tick: int
    mode: str
    motion_id: int
    progress: float
    segment: int
    payload_kg: float
    x_d: list[float]
    xd_d: list[float]
    x: list[float]
    xd: list[float]
    lengths: list[float]
    t_cmd: list[float]
    t_sim: list[float]
    t_min: list[float]
    t_max: list[float]
    td_status: int
    faults: int
    stop_reasons: int
    vertices: list[float]  # n_vertices x 2, row-major, lambda plane [N]
    centroid: list[float]
    margin_lambda: float
    err_pos: float
    err_ori: float
    tick_us_max: float
    jitter_us_max: float
    overruns: int
    tp: list[float]  # the TD's particular solution t_p [N] (m)
    nullspace: list[float]  # its nullspace basis N, m x 2 row-major: t = t_p + N lambda
    wall_time: float  # when the loop sampled it [s since the Unix epoch]

class PlantInfo(TypedDict):
    m: int
    slack_events: int  # integration substeps with a slack cable since init
    slack_mask: int  # bit i: cable i slack at the last substep
    brake: int  # 1: the brakes held the motor angles in the last step

class DriveRingInfo(TypedDict):
    m: int
    samples_dropped: int
    commands_dropped: int
    stale_ticks: int
    ticks: int  # control ticks the loop has run on the ring

# --- names and statuses --------------------------------------------------------------------------------------
def names() -> Names: ...
def status_name(code: int, /) -> str: ...
def status_message(code: int, /) -> str: ...
def check_status(code: int, context: str = "", /) -> None:
    """Raise CoreError unless code is a success (ok, degenerate)."""

# --- kinematics and tension distribution ---------------------------------------------------------------------
def wrench_matrix(a: Buffer, b: Buffer, pose: Buffer, W_out: Buffer, L_out: Buffer, /) -> int: ...
def static_wrench(mass: float, com: Buffer, pose: Buffer, gravity: Buffer, f_out: Buffer, /) -> int: ...
def td_solve(
    W: Buffer,
    f: Buffer,
    t_min: Buffer,
    t_max: Buffer,
    m: int,
    method: int,
    warm: Buffer | None,
    tensions_out: Buffer,
    tp_out: Buffer,
    N_out: Buffer,
    vertices_out: Buffer,
    lines_out: Buffer,
    /,
) -> tuple[int, int, float, float, float, float, float, int, int, int]:
    """-> (status, n_vertices, cx, cy, area, margin_lambda, margin_tension, iterations, warm_started, compute_ns)"""

def td_solve_fast(
    W: Buffer, f: Buffer, t_min: Buffer | float, t_max: Buffer | float, method: int, warm: bytearray | None, /
) -> bytes | None:
    """The fast path of cspr.distribute: W C-contiguous float64 (6, m), f (6,), bounds Python float/int or (m,)
    float64, warm None or a bytearray of WARM_START_SIZE. -> the raw cspr_td_result (offsets in TD_RESULT_LAYOUT,
    compute_ns timed by the binding), or None when an argument is not of these exact kinds (nothing raised)."""

def td_solve_batch(
    W: Buffer,
    f: Buffer,
    t_min: Buffer,
    t_max: Buffer,
    m: int,
    K: int,
    method: int,
    warm: Buffer | None,
    T_out: Buffer,
    status_out: Buffer,
    ns_out: Buffer,
    /,
) -> None: ...
def workspace_grid(
    a: Buffer,
    b: Buffer,
    m: int,
    mass: float,
    com: Buffer,
    gravity: Buffer,
    t_min: Buffer,
    t_max: Buffer,
    z: float,
    rpy: Buffer,
    x_min: float,
    x_max: float,
    nx: int,
    y_min: float,
    y_max: float,
    ny: int,
    feasible_out: Buffer,
    margin_out: Buffer | None,
    /,
) -> tuple[int, int]:
    """-> (status, compute_ns)"""

def path_check(
    model: dict[str, Any],
    starts: Buffer,
    ends: Buffer,
    payload_kg: Buffer,
    n_seg: int,
    limits: dict[str, float],
    pose_min: Buffer,
    pose_max: Buffer,
    length_min: float,
    length_max: float,
    step_m: float,
    step_rad: float,
    min_samples: int,
    ints_out: Buffer | None,
    doubles_out: Buffer | None,
    /,
) -> tuple[int, int, int]:
    """-> (status, n_samples, compute_ns); with None outputs it only counts the samples (path_check.h)."""

def bench(
    stage: int,
    W: Buffer,
    f: Buffer,
    t_min: Buffer,
    t_max: Buffer,
    a: Buffer,
    b: Buffer,
    poses: Buffer,
    m: int,
    K: int,
    passes: int,
    ns_out: Buffer,
    /,
) -> None:
    """Each call's own time [ns] into ns_out (passes * K, float64), the clock read around every call. stage: 0 wrench
    matrix, 1 nullspace, 2 centroid cold, 3 centroid warm, 4 enumeration, 5 closed form, 6 textbook enumeration,
    7 nothing (the clock pair's own cost)."""

# --- offline / real-time simulation --------------------------------------------------------------------------
def sim_new(
    ctrl_model: dict[str, Any],
    ctrl_cfg: dict[str, Any],
    plant_model: dict[str, Any],
    sim_cfg: dict[str, Any],
    waypoints: _Waypoints,
    limits: dict[str, float],
    /,
) -> tuple[int, SimHandle | None]: ...
def sim_command(sim: SimHandle, verb: Literal["start", "pause", "resume"], /) -> None: ...
def sim_run(
    sim: SimHandle, n: int, hold_ticks: int, log_every: int, log_out: Buffer, tick_ns_out: Buffer | None, /
) -> tuple[int, int]:
    """-> (ticks_run, rows_logged)"""

def sim_state(sim: SimHandle, /) -> SimState: ...
def sim_fields() -> list[tuple[str, int, int]]:
    """-> [(name, offset, length)] of a logged sample (offsets in float64 values)."""

def rt_run(
    sim: SimHandle,
    rate_hz: float,
    n: int,
    fifo_priority: int,
    cpu: int,
    lock_memory: int,
    log_every: int,
    log_out: Buffer,
    period_ns_out: Buffer,
    ctrl_ns_out: Buffer,
    tick_ns_out: Buffer,
    /,
) -> RtRunReport:
    """ctrl_ns_out: the controller's own time per tick [ns]; tick_ns_out: the whole tick in the loop [ns]."""

# --- the control service loop --------------------------------------------------------------------------------
def svc_new(
    ctrl_model: dict[str, Any],
    ctrl_cfg: dict[str, Any],
    plant_model: dict[str, Any],
    sim_cfg: dict[str, Any],
    x0: _Pose,
    home: _Pose,
    rt: dict[str, float],
    telemetry_every: int,
    /,
) -> tuple[int, ServiceHandle | None]: ...
def svc_start(svc: ServiceHandle, /) -> RtReport: ...
def svc_stop(svc: ServiceHandle, /) -> None: ...
def svc_send(
    svc: ServiceHandle,
    id: int,
    verb: int,
    waypoints: _Waypoints | None,
    limits: dict[str, float] | None,
    payload_kg: float,
    /,
) -> bool:
    """Queue a command (verb code = names()["commands"].index(verb) + 1); False if the ring is full.
    Raises CoreError when the motion cannot be planned."""

def svc_poll_replies(svc: ServiceHandle, /) -> list[Reply]: ...
def svc_poll_events(svc: ServiceHandle, /) -> list[Event]: ...
def svc_poll_telemetry(svc: ServiceHandle, max_n: int, /) -> list[Telemetry]: ...
def svc_info(svc: ServiceHandle, /) -> SvcInfo: ...
def svc_held_pose(svc: ServiceHandle, /) -> list[float]: ...
def svc_wake_seq(svc: ServiceHandle, /) -> int:
    """The loop's wake-up sequence now: read it before draining the rings, then svc_wait on it."""

def svc_wait(svc: ServiceHandle, seen: int, timeout_s: float, /) -> int:
    """Block (GIL released) until the loop pushes a reply, an event or telemetry after ``seen`` (at once if it
    already did), svc_stop, or ``timeout_s`` [s]; the sequence now (== seen: timed out)."""

def svc_names() -> SvcNames: ...
def svc_attach_drives(svc: ServiceHandle, ring: DriveRing, /) -> None:
    """External drives instead of the simulated plant; once, before svc_start (CoreError otherwise)."""

# --- external drives (the bridge side of the rings) ----------------------------------------------------------
# Single producer / single consumer: push and pop from one bridge thread only (the loop is the other side).
def drive_ring_new(m: int, max_stale_ticks: int, /) -> DriveRing: ...
def drive_ring_push(
    ring: DriveRing,
    seq: int,
    stamp_ns: int,
    q: Buffer,
    qd: Buffer,
    tension: Buffer | None,
    faults: int,
    pose: Buffer | None = None,
    /,
) -> bool:
    """One measurement sample (m float64 each: motor angles [rad], speeds [rad/s], tensions [N] or None); pose: 12
    float64, the platform's pose [m, rad] and its rate [m/s, rad/s] (a simulation's truth, for supervision and
    logs, never for control). False if the ring is full (dropped). GIL released."""

def drive_ring_pop(ring: DriveRing, torque_out: Buffer, /) -> Literal[-1, 0, 1]:
    """The newest command: -1 none since the last pop, 0 torques written to torque_out [N m], 1 brake."""

def drive_ring_info(ring: DriveRing, /) -> DriveRingInfo: ...
def drive_ring_ticks(ring: DriveRing, /) -> int:
    """The control ticks the loop has run on ring (commands written): its clock, readable from any thread."""

def drive_ring_set_extrapolation(ring: DriveRing, dt_s: float, max_ticks: int, /) -> None:
    """Between samples read gives q + qd * min(control ticks since the sample, max_ticks) * dt_s [s] (dt_s 0: the
    sample as it is); before the loop runs. CoreError unless dt_s >= 0 and max_ticks >= 0."""

def sim_attach_drives(sim: SimHandle, ring: DriveRing, /) -> None:
    """The simulation's control step on external drives through ring instead of its plant; once, before running."""

# --- the plant on its own (simulated drives' shafts) --------------------------------------------------------
def plant_new(model: dict, x0: Sequence[float], n_substeps: int, /) -> PlantHandle:
    """The plant of ``sim_new``'s plant_model at rest at x0 [m, rad], cables at the static (centroid TD) tensions."""

def plant_step(
    plant: PlantHandle,
    torque: Buffer,
    span_s: float,
    max_dt_s: float,
    brake: int,
    q_out: Buffer,
    qd_out: Buffer,
    tension_out: Buffer,
    pose_out: Buffer,
    /,
) -> int:
    """Advance span_s [s] with motor torques [N m] held (steps of at most max_dt_s; brake 1 holds the motors);
    writes encoder angles [rad], speeds [rad/s], tensions [N] (m float64 each) and the pose [m, rad] (6). Returns
    the steps taken. GIL released, no allocation."""

def plant_info(plant: PlantHandle, /) -> PlantInfo: ...
