"""What a robot accepts: payload limits found by bisection on the tension distribution, workspace, speeds.

The job service plans with the robot's *rated* model (:meth:`cspr.robot.Robot.rated`): a pose is accepted only if
its static wrench can be balanced with tensions in ``[t_min, t_max_rated]`` (CoGiRo: [100, 2500] N), a reserve in
the feasible set for the dynamics, disturbances and the feedback. The controller's own (centroid) distribution on
``[t_min, t_max]`` is another point of that set and may lie above the rating (CoGiRo at the rated payload limit:
largest static tension 2.5-3.2 kN, measured at three poses). The payload limit at a pose is the largest mass (at the
platform's centre of mass) for which the C tension distribution finds admissible tensions within those limits, with
the cable lengths in the winch limits; it is searched by bisection to within ``tol_kg``. The capability reports it
at the centre of the operating box (``CSPR_API_OPERATING_BOX``) and its minimum over a grid of the box; both are
computed once at startup and cached. For CoGiRo this finds about 600 kg and 350 kg: the published "more than 300 kg
over the whole workspace and 500 kg near its centre" follows from feasibility, no payload number is configured.
"""

from __future__ import annotations

import functools
import itertools
import logging
import math
import time

import numpy as np

from cspr import feasibility
from cspr.bus import contract
from cspr.feasibility import check_pose
from cspr.jobs.schemas import Capability, JobCreate, PayloadAt
from cspr.robot import Robot
from cspr.settings import Settings
from cspr.simulation import MotionLimits

log = logging.getLogger(__name__)

#: The bus contract's upper bound of command.load's payload_kg.
CONTRACT_PAYLOAD_MAX_KG = contract.PAYLOAD_MAX_KG
#: Actions a job may contain.
SUPPORTED_ACTIONS = ("pick_and_place",)


def feasible(robot: Robot, pose: np.ndarray, payload_kg: float) -> bool:
    """Pose limits, cable lengths within the winch limits and admissible static tensions with the payload at pose
    (m, rad): :func:`cspr.feasibility.check_pose`."""
    return check_pose(robot, pose, payload_kg).ok


def payload_limit(robot: Robot, pose: np.ndarray, hi_kg: float = CONTRACT_PAYLOAD_MAX_KG, tol_kg: float = 1.0) -> float:
    """Largest feasible payload [kg] at pose (m, rad), at most hi_kg; -1 if even the empty platform is infeasible
    (:func:`cspr.feasibility.payload_limit`)."""
    return feasibility.payload_limit(robot, pose, hi_kg, tol_kg)


def operating_box(settings: Settings) -> tuple[float, float, float, float, float, float]:
    """The operating box (x0, x1, y0, y1, z0, z1) in m from settings.api_operating_box."""
    vals = [float(v) for v in settings.api_operating_box.split(",")]
    if len(vals) != 6 or vals[0] >= vals[1] or vals[2] >= vals[3] or vals[4] >= vals[5]:
        raise ValueError(f"api_operating_box {settings.api_operating_box!r}: expected x0,x1,y0,y1,z0,z1 with x0<x1 ...")
    return tuple(vals)  # type: ignore[return-value]


def compute_capability(
    robot: Robot, robot_id: str, model: str, settings: Settings, control_t_max: float | None = None
) -> Capability:
    """The capability of one robot (about 0.15 s for a 5x5x5 grid). ``robot`` is the planning (rated) model;
    ``control_t_max`` the controller's largest t_max [N] (default: the model file's)."""
    if control_t_max is None:
        source = Robot.load(robot.source_path) if robot.source_path else robot
        control_t_max = float(source.t_max.max())
    t0 = time.perf_counter()
    x0, x1, y0, y1, z0, z1 = operating_box(settings)
    n = settings.api_capability_grid
    centre = np.array([(x0 + x1) / 2, (y0 + y1) / 2, (z0 + z1) / 2, 0, 0, 0], dtype=float)
    grid: list[PayloadAt] = []
    for x, y, z in itertools.product(np.linspace(x0, x1, n), np.linspace(y0, y1, n), np.linspace(z0, z1, n)):
        pose = np.array([x, y, z, 0, 0, 0], dtype=float)
        grid.append(PayloadAt(pose=[round(float(v), 4) for v in pose], payload_max_kg=payload_limit(robot, pose)))
    centre_kg = payload_limit(robot, centre)
    workspace_kg = min(p.payload_max_kg for p in grid)
    lim = MotionLimits.model_fields
    cap = Capability(
        robot_id=robot_id,
        robot_model=model,
        cables=robot.m,
        platform_mass_kg=robot.mass,
        units={"position": "m", "angle": "deg", "mass": "kg", "speed": "m/s", "tension": "N"},
        workspace_bounds={
            "min": [*robot.pose_min[:3].tolist(), *np.degrees(robot.pose_min[3:]).tolist()],
            "max": [*robot.pose_max[:3].tolist(), *np.degrees(robot.pose_max[3:]).tolist()],
        },
        operating_box={"min": [x0, y0, z0], "max": [x1, y1, z1]},
        payload_max_centre_kg=centre_kg,
        payload_max_centre_pose=[round(float(v), 4) for v in (*centre[:3], *np.degrees(centre[3:]))],
        payload_max_workspace_kg=workspace_kg,
        payload_contract_max_kg=CONTRACT_PAYLOAD_MAX_KG,
        payload_grid=grid,
        speed_limits={
            "speed_m_s_max": _bound(lim["v_max_lin"]),
            "default_speed_m_s": _default(JobCreate, "speed_m_s"),
            "a_max_lin_m_s2": MotionLimits().a_max_lin,
            "v_max_ang_rad_s": MotionLimits().v_max_ang,
        },
        max_tilt_deg=settings.api_max_tilt_deg,
        cable_length_limits_m=[robot.cable_length_min, robot.cable_length_max],
        tension_limits_newton=[float(robot.t_min.min()), float(robot.t_max.max())],
        tension_limits_control_newton=[float(robot.t_min.min()), control_t_max],
        supported_actions=list(SUPPORTED_ACTIONS),
        robot_commands=list(contract.ROBOT_COMMAND_VERBS),
    )
    log.info(
        "capability of %s: payload %g kg at the centre, %g kg over the operating box (%d points, %.2f s)",
        robot_id,
        centre_kg,
        workspace_kg,
        len(grid),
        time.perf_counter() - t0,
    )
    return cap


def _default(model: type, name: str) -> float:
    return float(model.model_fields[name].default)


def _bound(field: object) -> float:
    for m in getattr(field, "metadata", []):
        if hasattr(m, "le"):
            return float(m.le)
    return math.inf


@functools.lru_cache(maxsize=8)
def planning_robot(model: str) -> Robot:
    """The job service's planning model of a robot (cached): the model file with ``t_max`` = its rated limit
    (:meth:`Robot.rated`). Paths, payload limits and the workspace endpoint use it; the controller does not."""
    return Robot.load(model).rated()
