"""A robot's queue: ``/api/v1/robots/{robot_id}/queue`` (switches, order, advance) and the queue operations on a
queued job (``/api/v1/jobs/{job_id}``: remove, reprioritise, move to the front)."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query

from cspr.jobs.api import API
from cspr.jobs.api.deps import (
    JobIdPath,
    JobWriter,
    QueueWriter,
    Reader,
    Requeuer,
    RobotIdPath,
    Svc,
    job_or_404,
    known_robot,
)
from cspr.jobs.api.errors import ApiError, err, responses
from cspr.jobs.read_workers import queue_page
from cspr.jobs.schemas import JobPublic, PriorityUpdate, QueueStatePublic, QueueUpdate
from cspr.jobs.security import roles_doc
from cspr.jobs.store import QUEUE_PAGE_MAX, InvalidTransitionError

router = APIRouter(prefix=API, tags=["queue"])


@router.delete(
    "/jobs/{job_id}",
    responses=responses("jobs", codes=(404, 409, 422)),
    summary="Remove a queued job from the queue (it stays in the history as cancelled)",
    description=roles_doc("jobs"),
)
def remove_job(job_id: JobIdPath, p: JobWriter, svc: Svc) -> JobPublic:
    return job_or_404(lambda: svc.store.remove(job_id, f"removed from the queue by {p.name}"))


@router.patch(
    "/jobs/{job_id}",
    responses=responses("jobs", body=True, codes=(404, 409)),
    summary="Change a queued job's priority",
    description=roles_doc("jobs"),
)
def patch_job(job_id: JobIdPath, body: PriorityUpdate, _p: JobWriter, svc: Svc) -> JobPublic:
    return job_or_404(lambda: svc.store.set_priority(job_id, body.priority))


@router.post(
    "/jobs/{job_id}/move-to-front",
    responses=responses("jobs", codes=(404, 409, 422)),
    summary="Make a queued job the next of its robot",
    description=roles_doc("jobs"),
)
def front_job(job_id: JobIdPath, _p: JobWriter, svc: Svc) -> JobPublic:
    return job_or_404(lambda: svc.store.move_to_front(job_id))


@router.get(
    "/robots/{robot_id}/queue",
    responses=responses("read", codes=(404, 422)),
    summary="A robot's queue: switches, a page of the queued jobs in dispatch order, the active job, the hold",
    description=roles_doc("read"),
)
async def get_queue(
    robot_id: RobotIdPath,
    _p: Reader,
    svc: Svc,
    offset: Annotated[int, Query(ge=0, le=1_000_000, description="first position of the page of queued ids")] = 0,
    limit: Annotated[int, Query(ge=1, le=QUEUE_PAGE_MAX, description="queued ids at most")] = QUEUE_PAGE_MAX,
) -> QueueStatePublic:
    rid = known_robot(svc, robot_id)
    out = await svc.reads.run(queue_page, rid, offset, limit)  # in a read worker process: see list_jobs
    if svc.scheduler is not None:
        out.dispatching_here = svc.scheduler.leads(rid)
    return out


@router.patch(
    "/robots/{robot_id}/queue",
    responses=responses("queue", body=True, codes=(404,)),
    summary="Pause/resume dispatching (the running job goes on) or switch auto-advance",
    description=roles_doc("queue"),
)
def patch_queue(robot_id: RobotIdPath, body: QueueUpdate, _p: QueueWriter, svc: Svc) -> QueueStatePublic:
    out = svc.store.update_queue(known_robot(svc, robot_id), body.paused, body.auto_advance)
    svc.wake()
    return out


@router.post(
    "/robots/{robot_id}/queue/advance",
    responses=responses(
        "queue", codes=(404, 409, 422), text={409: "The queue's auto-advance is on: there is nothing to advance"}
    ),
    summary="With auto-advance off: dispatch the next job once the robot is idle",
    description=roles_doc("queue"),
)
def advance_queue(robot_id: RobotIdPath, _p: QueueWriter, svc: Svc) -> QueueStatePublic:
    rid = known_robot(svc, robot_id)
    try:
        out = svc.store.update_queue(rid, advance=True)
    except InvalidTransitionError as exc:
        raise ApiError(409, str(exc), [err("invalid_transition", str(exc), robot_id=rid)]) from None
    svc.wake()
    return out


@router.post(
    "/robots/{robot_id}/queue/acknowledge",
    responses=responses(
        "requeue",
        codes=(404, 409, 422),
        text={409: "The queue is not held, or held by another job than the job_id given"},
    ),
    summary="Release a queue held by a failed or interrupted job, after checking the robot and the part",
    description="A job that ends failed or interrupted (a fault, an e-stop, an abort by the robot, a lost "
    "outcome, a restart that could not follow it) holds its robot's queue: the payload may hang half-gripped and "
    "the robot may be anywhere, so nothing more is dispatched until an operator has looked (`held_by`, "
    "`held_reason` in the queue's state). Requeueing the holding job also releases the hold. `job_id` (optional): "
    "the job the operator checked; 409 if another job holds the queue. " + roles_doc("requeue"),
)
def acknowledge_queue(
    robot_id: RobotIdPath,
    p: Requeuer,
    svc: Svc,
    job_id: Annotated[str | None, Query(min_length=1, max_length=32, pattern=r"^[a-z0-9]+$")] = None,
) -> QueueStatePublic:
    rid = known_robot(svc, robot_id)
    try:
        out = svc.store.acknowledge(rid, p.name, job_id)
    except InvalidTransitionError as exc:
        raise ApiError(409, str(exc), [err("invalid_transition", str(exc), robot_id=rid)]) from None
    svc.wake()
    return out
