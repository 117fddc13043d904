"""``/api/v1/robots``: the robots' live state, capability, workspace and the robot commands."""

from __future__ import annotations

import asyncio
import functools
import logging
from typing import Annotated, Literal

import numpy as np
from fastapi import APIRouter, Query

from cspr.bus import contract
from cspr.jobs.api import API
from cspr.jobs.api.deps import CallerNow, Reader, RobotIdPath, Svc, authorize, known_robot
from cspr.jobs.api.errors import ApiError, err, responses
from cspr.jobs.schemas import Capability, CommandReply, RobotPublic, WorkspacePublic
from cspr.jobs.security import PERMISSIONS, ROBOT_COMMAND_VERBS, ROBOT_COMMANDS, roles_doc
from cspr.jobs.service import Service
from cspr.workspace import static_workspace

log = logging.getLogger(__name__)

router = APIRouter(prefix=f"{API}/robots", tags=["robots"])

RobotVerb = Literal[ROBOT_COMMAND_VERBS]  # type: ignore[valid-type]


def robot_public(svc: Service, rid: str) -> RobotPublic:
    """The robot's live state from its control service (alive false if it does not answer within 1 s)."""
    if svc.bus is None:
        return RobotPublic(robot_id=rid, alive=False, state=None)
    try:
        st = svc.bus.state(rid, timeout=1.0)  # type: ignore[attr-defined]
        return RobotPublic(robot_id=rid, alive=True, state=st)
    except (TimeoutError, ValueError):
        return RobotPublic(robot_id=rid, alive=False, state=None)


@router.get("", responses=responses("read"), summary="The robots and their live state", description=roles_doc("read"))
async def list_robots(_p: Reader, svc: Svc) -> list[RobotPublic]:
    return list(await asyncio.gather(*(asyncio.to_thread(robot_public, svc, r) for r in svc.robot_ids)))


@router.get(
    "/{robot_id}",
    responses=responses("read", codes=(404, 422)),
    summary="One robot's live state",
    description=roles_doc("read"),
)
def get_robot(robot_id: RobotIdPath, _p: Reader, svc: Svc) -> RobotPublic:
    return robot_public(svc, known_robot(svc, robot_id))


@router.get(
    "/{robot_id}/capability",
    responses=responses("read", codes=(404, 422)),
    summary="What the robot accepts: payload limits (from feasibility), workspace, speeds, actions",
    description=roles_doc("read"),
)
def get_capability(robot_id: RobotIdPath, _p: Reader, svc: Svc) -> Capability:
    return svc.capabilities[known_robot(svc, robot_id)]


@router.get(
    "/{robot_id}/workspace",
    responses=responses("read", codes=(404, 422)),
    summary="Static wrench-feasible workspace on an x-y grid at one height, orientation (deg) and payload",
    description=roles_doc("read")
    + "\n\nThe grid spans the robot model's pose limits in x and y (see the capability's workspace_bounds); z "
    "must lie within them. Angles in DEGREES (XYZ Euler rx, ry, rz). At most 201 x 201 points. The layout of "
    "`feasible` and `margin_N` is described in the response schema.",
)
def get_workspace(
    robot_id: RobotIdPath,
    _p: Reader,
    svc: Svc,
    z: Annotated[float, Query(ge=-100.0, le=100.0, description="platform height [m]")],
    rx: Annotated[float, Query(ge=-180.0, le=180.0, description="rotation about x [deg]")] = 0.0,
    ry: Annotated[float, Query(ge=-180.0, le=180.0, description="rotation about y [deg]")] = 0.0,
    rz: Annotated[float, Query(ge=-180.0, le=180.0, description="rotation about z [deg]")] = 0.0,
    payload_kg: Annotated[
        float, Query(ge=0.0, le=contract.PAYLOAD_MAX_KG, description="payload at the platform COM [kg]")
    ] = 0.0,
    nx: Annotated[int, Query(ge=2, le=201, description="samples along x")] = 41,
    ny: Annotated[int, Query(ge=2, le=201, description="samples along y")] = 31,
) -> WorkspacePublic:
    known_robot(svc, robot_id)
    robot = svc.robot
    lo = [*robot.pose_min[:3], *np.degrees(robot.pose_min[3:])]
    hi = [*robot.pose_max[:3], *np.degrees(robot.pose_max[3:])]
    errors = [
        err(
            "pose_limit",
            f"{name} = {value:g} {unit} is outside the robot's workspace [{lo[k]:g}, {hi[k]:g}] {unit}",
            f"choose {name} within [{lo[k]:g}, {hi[k]:g}] {unit} (see the capability endpoint)",
            field=name,
            location="query",
            value=value,
        )
        for k, name, value, unit in ((2, "z", z, "m"), (3, "rx", rx, "deg"), (4, "ry", ry, "deg"), (5, "rz", rz, "deg"))
        if not lo[k] <= value <= hi[k]
    ]
    if errors:
        raise ApiError(422, "invalid request", errors)
    grid = static_workspace(robot, z, rpy=np.radians([rx, ry, rz]), payload_kg=payload_kg, nx=nx, ny=ny)
    return WorkspacePublic(
        robot_id=robot_id,
        robot_model=svc.settings.api_robot_model,
        z_m=z,
        rx_deg=rx,
        ry_deg=ry,
        rz_deg=rz,
        payload_kg=payload_kg,
        total_mass_kg=robot.mass + payload_kg,
        tension_limits_newton=[float(robot.t_min.min()), float(robot.t_max.max())],
        nx=nx,
        ny=ny,
        xs=grid.xs.tolist(),
        ys=grid.ys.tolist(),
        feasible=grid.feasible_rows(),
        margin_N=np.round(grid.margin_N, 1).tolist(),
        feasible_fraction=grid.feasible_fraction,
        compute_ms=grid.compute_ns * 1e-6,
    )


def _verbs_of(permission: str) -> list[str]:
    return [v for v, k in ROBOT_COMMANDS.items() if k == permission]


@router.post(
    "/{robot_id}/commands/{verb}",
    responses=responses(
        "robot_stop",
        "robot_restart",
        codes=(404, 409, 422, 503),
        text={
            403: "The token's role may not send this command: "
            + "; ".join(
                f"{', '.join(_verbs_of(perm))} need " + " or ".join(PERMISSIONS[perm].roles)
                for perm in ("robot_stop", "robot_restart")
            ),
            409: "The robot refused the command in its mode",
            429: f"Too many writes ({', '.join(_verbs_of('robot_restart'))} only): retry after the Retry-After "
            "header's seconds",
        },
    ),
    summary=f"{', '.join(ROBOT_COMMAND_VERBS[:-1])} or {ROBOT_COMMAND_VERBS[-1]} the robot (409 if the robot refuses)",
    description=roles_doc("robot_stop", "robot_restart"),
)
async def robot_command(robot_id: RobotIdPath, verb: RobotVerb, p: CallerNow, svc: Svc) -> CommandReply:
    # The robot commands' own path: on the event loop, no database (the token from the cache), the bus call on
    # the commands' own threads. A flood of reads or writes queues for the thread pool and the database; an
    # e-stop never waits behind them (nor behind the scheduler, which has its own thread and bus calls).
    authorize(svc, p, ROBOT_COMMANDS[verb], f"send the robot command {verb}")
    known_robot(svc, robot_id)
    if svc.bus is None:
        raise ApiError(503, "no bus", [err("robot_unreachable", "the job service has no bus connection")])
    loop = asyncio.get_running_loop()
    try:
        reply = await loop.run_in_executor(
            svc.command_pool,
            functools.partial(svc.bus.command, robot_id, verb, {}, timeout=3.0),  # type: ignore[attr-defined]
        )
    except (TimeoutError, ValueError) as exc:
        raise ApiError(
            503, str(exc), [err("robot_unreachable", str(exc), "is the control service running?", robot_id=robot_id)]
        ) from None
    log.info("%s sent %s to %s: %s", p.name, verb, robot_id, "accepted" if reply["accepted"] else reply["reason"])
    out = CommandReply(**{k: reply[k] for k in CommandReply.model_fields})
    if not reply["accepted"]:
        raise ApiError(
            409,
            f"{verb} rejected: {reply['reason']}",
            [
                err(
                    "command_rejected",
                    reply["reason"],
                    f"valid in mode {reply['mode']}: see the robot's valid_commands",
                    robot_id=robot_id,
                    verb=verb,
                    mode=reply["mode"],
                )
            ],
        )
    return out
