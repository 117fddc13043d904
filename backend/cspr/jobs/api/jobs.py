"""``/api/v1/jobs``: submit, validate (dry run), list, export, read, cancel and requeue jobs."""

from __future__ import annotations

import logging
import time
from typing import Annotated

from fastapi import APIRouter, Query, Response
from fastapi.responses import StreamingResponse
from starlette.concurrency import run_in_threadpool

from cspr.jobs.api import API
from cspr.jobs.api.deps import (
    ROBOT_ID_PATTERN,
    JobIdPath,
    JobWriter,
    Reader,
    Requeuer,
    Svc,
    job_or_404,
    json_response,
    known_robot,
)
from cspr.jobs.api.errors import ApiError, err, responses
from cspr.jobs.planning import JobRejectedError, SpeedSearchNeededError, plan_job, profile_job
from cspr.jobs.read_workers import jobs_page_json
from cspr.jobs.schemas import JobCreate, JobProfile, JobPublic, JobsPage, JobState
from cspr.jobs.security import roles_doc
from cspr.jobs.store import IdempotencyConflictError

log = logging.getLogger(__name__)

router = APIRouter(prefix=f"{API}/jobs", tags=["jobs"])


@router.post(
    "",
    status_code=201,
    response_model=JobPublic,
    summary="Submit a pick-and-place job (validated: types, ranges, then the physics of the whole path)",
    responses={
        200: {"model": JobPublic, "description": "Resubmission of a known client_ref: the same job"},
        **responses("jobs", body=True, codes=(404, 409)),
    },
    description=roles_doc("jobs"),
)
async def submit_job(body: JobCreate, p: JobWriter, svc: Svc) -> Response:
    # On the event loop, without a request thread: the path check (~0.5 ms) runs here and the coroutine awaits the
    # group commit (the writer thread wakes the loop), so a submission costs two thread switches (loop to writer
    # and back) where a sync route's trip through the thread pool cost four. A refusal in motion searches the
    # speed that would pass (a dozen more checks: milliseconds) on the thread pool, not here. The answer is
    # rendered here as JSON bytes from the JobPublic just built (pydantic-validated when built): a returned model
    # would be validated again against the response model.
    robot_id = known_robot(svc, body.robot_id or svc.robot_ids[0])
    step_m, max_tilt_deg = svc.settings.api_path_step_m, svc.settings.api_max_tilt_deg
    t0 = time.perf_counter()
    try:
        try:
            plan = plan_job(svc.robot, body, step_m, max_tilt_deg, search_speed=False)
        except SpeedSearchNeededError:
            plan = await run_in_threadpool(plan_job, svc.robot, body, step_m, max_tilt_deg)
    except JobRejectedError as exc:
        raise ApiError(422, "the job is not feasible", exc.errors) from None
    dt_ms = (time.perf_counter() - t0) * 1e3
    try:
        job, created, batch, commit_ms = await svc.store.submit_detailed_async(body, robot_id, plan, p.name)
    except IdempotencyConflictError as exc:
        raise ApiError(
            409,
            str(exc),
            [
                err(
                    "idempotency_conflict",
                    str(exc),
                    "use a new client_ref",
                    client_ref=body.client_ref,
                    job_id=exc.job_id,
                )
            ],
        ) from None
    log.info(
        "job %s %s (%s, validated in %.1f ms, committed with %d in %.1f ms)",
        job.id,
        "created" if created else "resubmitted",
        body.client_ref,
        dt_ms,
        batch,
        commit_ms,
    )
    if created:
        svc.wake_for_submission(robot_id)
    return json_response(job, 201 if created else 200)


@router.post(
    "/validate",
    summary="Dry run: check a job as a submission would, store nothing; the tension margin along its path",
    responses=responses("jobs", body=True, codes=(404,)),
    description="The same body and the same checks as `POST /api/v1/jobs`, nothing stored or queued. Answers "
    "200 with the verdict (`feasible`), the errors a submission would get (422 there), and the tension margin "
    "of every sample of every segment (`segments`) and the weakest point (`weakest`), for the console's preview. "
    "422 only for a body that is not a valid JobCreate. Who may submit may validate (and at the same write "
    "rate: the check costs what a submission's does). " + roles_doc("jobs"),
)
def validate_job(body: JobCreate, _p: JobWriter, svc: Svc) -> JobProfile:
    known_robot(svc, body.robot_id or svc.robot_ids[0])
    t0 = time.perf_counter()
    profile = profile_job(svc.robot, body, svc.settings.api_path_step_m, svc.settings.api_max_tilt_deg)
    log.debug(
        "dry run %s: %s, %d errors (%.1f ms)",
        body.client_ref,
        "feasible" if profile.feasible else "infeasible",
        len(profile.errors),
        (time.perf_counter() - t0) * 1e3,
    )
    return profile


@router.get(
    "",
    response_model=JobsPage,
    responses=responses("read", codes=(422,)),
    summary="List jobs, newest first",
    description=roles_doc("read"),
)
async def list_jobs(
    _p: Reader,
    svc: Svc,
    state: Annotated[JobState | None, Query()] = None,
    robot_id: Annotated[str | None, Query(pattern=ROBOT_ID_PATTERN)] = None,
    offset: Annotated[int, Query(ge=0, le=1_000_000)] = 0,
    limit: Annotated[int, Query(ge=1, le=500)] = 50,
) -> Response:
    # read and rendered in a read worker process (cspr.jobs.read_workers): a page of 500 jobs is ~100 000
    # objects and ~0.6 MB of JSON, work that here would keep the event loop, where the robot commands are
    # served, from the interpreter lock
    body = await svc.reads.run(jobs_page_json, state, robot_id, offset, limit)
    return Response(body, media_type="application/json")


@router.get(
    "/export.csv",
    summary="Job history as CSV (one row per transition)",
    response_class=Response,
    responses={
        200: {"content": {"text/csv": {"schema": {"type": "string"}}}, "description": "CSV"},
        **responses("read", codes=(422,)),
    },
    description=roles_doc("read"),
)
async def export_jobs(
    _p: Reader,
    svc: Svc,
    state: Annotated[JobState | None, Query()] = None,
    robot_id: Annotated[str | None, Query(pattern=ROBOT_ID_PATTERN)] = None,
) -> Response:
    # streamed: chunks of EXPORT_PAGE_JOBS jobs, each read in its own short session by a read worker process
    return StreamingResponse(
        svc.reads.export_csv(state, robot_id),
        media_type="text/csv",
        headers={"Content-Disposition": 'attachment; filename="cspr-jobs.csv"'},
    )


@router.get(
    "/{job_id}",
    response_model=JobPublic,
    responses=responses("read", codes=(404, 422)),
    summary="One job",
    description=roles_doc("read"),
)
def get_job(job_id: JobIdPath, _p: Reader, svc: Svc) -> Response:
    return json_response(job_or_404(lambda: svc.store.get(job_id)))


@router.post(
    "/{job_id}/cancel",
    responses=responses("jobs", codes=(404, 409, 422)),
    summary="Cancel a job (queued: at once; running: the robot is aborted, then the job is cancelled)",
    description=roles_doc("jobs"),
)
def cancel_job(job_id: JobIdPath, p: JobWriter, svc: Svc) -> JobPublic:
    out = job_or_404(lambda: svc.store.cancel(job_id, f"cancelled by {p.name}"))
    svc.wake()
    return out


@router.post(
    "/{job_id}/requeue",
    responses=responses("requeue", codes=(404, 409, 422)),
    summary="Put a failed or interrupted job back in the queue (runs again from its first motion)",
    description="Never automatic: what happened to an interrupted job while nobody followed it is unknown, so "
    "an operator decides after checking the robot and the part. The job keeps its id, client_ref, priority and "
    "history; it is queued behind the jobs of its priority. " + roles_doc("requeue"),
)
def requeue_job(job_id: JobIdPath, p: Requeuer, svc: Svc) -> JobPublic:
    out = job_or_404(lambda: svc.store.requeue(job_id, f"requeued by {p.name}"))
    svc.wake()
    return out
