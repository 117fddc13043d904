"""The routes' dependencies, as ``Annotated`` aliases: the :class:`~cspr.jobs.service.Service` (``Svc``, from
``app.state``), the caller (``Caller``) and the caller checked against a permission of
:data:`cspr.jobs.security.PERMISSIONS` (``Reader``, ``JobWriter``, ``QueueWriter``, ``Requeuer``), the path
parameters, and the small checks the handlers share (:func:`known_robot`, :func:`job_or_404`)."""

from __future__ import annotations

import asyncio
from collections.abc import Callable
from typing import Annotated

from fastapi import Depends, Path, Request, Response
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from pydantic import BaseModel
from starlette.concurrency import run_in_threadpool

from cspr.bus import contract
from cspr.jobs.api.errors import ApiError, err
from cspr.jobs.schemas import JobPublic
from cspr.jobs.security import PERMISSIONS, Principal
from cspr.jobs.service import Service
from cspr.jobs.store import InvalidTransitionError, JobNotFoundError

bearer = HTTPBearer(auto_error=False, description="an API token from `cspr token create`")

#: Robot ids as the bus contract allows them (cspr.bus.contract.check_robot_id).
ROBOT_ID_PATTERN = contract.ROBOT_ID_PATTERN


async def get_service(request: Request) -> Service:
    """The app's Service (set by the lifespan)."""
    return request.app.state.svc


Svc = Annotated[Service, Depends(get_service)]


def _principal(
    svc: Service, request: Request, cred: HTTPAuthorizationCredentials | None, known: tuple[bool, Principal | None]
) -> Principal:
    """The caller from the token's lookup ``known`` ((found in the cache or the database, its principal)):
    ``anonymous`` (with the anonymous role) without a token; 401 for a malformed header or an unknown or revoked
    token."""
    if cred is None:
        if request.headers.get("authorization"):
            raise ApiError(
                401,
                "malformed Authorization header",
                [err("unauthorized", "expected 'Bearer <token>'")],
                {"WWW-Authenticate": "Bearer"},
            )
        host = request.client.host if request.client else "?"
        return Principal(
            name="anonymous", role=svc.settings.api_anonymous_role.replace("none", "anonymous"), key=f"ip:{host}"
        )
    p = known[1]
    if p is None:
        raise ApiError(
            401,
            "unknown or revoked token",
            [err("unauthorized", "the token is not valid", "create one with `cspr token create --role ROLE`")],
            {"WWW-Authenticate": "Bearer"},
        )
    return p


async def get_principal(
    svc: Svc, request: Request, cred: Annotated[HTTPAuthorizationCredentials | None, Depends(bearer)]
) -> Principal:
    """The caller (see :func:`_principal`). On the event loop: a token looked up in the last seconds comes from
    the cache without leaving the loop (a sync dependency would cost a round trip through the thread pool, two
    thread switches per request); a miss is looked up in the database on the thread pool."""
    known: tuple[bool, Principal | None] = (False, None)
    if cred is not None:
        known = svc.tokens.cached(cred.credentials)
        if not known[0]:
            known = (True, await run_in_threadpool(svc.tokens.lookup, cred.credentials))
    return _principal(svc, request, cred, known)


Caller = Annotated[Principal, Depends(get_principal)]


async def get_principal_now(
    svc: Svc, request: Request, cred: Annotated[HTTPAuthorizationCredentials | None, Depends(bearer)]
) -> Principal:
    """:func:`get_principal` for the robot commands: a token the cache misses is looked up on the commands' own
    threads, never waiting for the thread pool the reads and writes queue for."""
    known: tuple[bool, Principal | None] = (False, None)
    if cred is not None:
        known = svc.tokens.cached(cred.credentials)
        if not known[0]:
            loop = asyncio.get_running_loop()
            known = (True, await loop.run_in_executor(svc.command_pool, svc.tokens.lookup, cred.credentials))
    return _principal(svc, request, cred, known)


CallerNow = Annotated[Principal, Depends(get_principal_now)]


def check_write_rate(svc: Service, p: Principal, reads: bool = False) -> None:
    """429 with Retry-After when the token's write bucket (``reads``: its read bucket) is empty."""
    ok, wait = (svc.read_limiter if reads else svc.limiter).allow(p.key)
    if not ok:
        raise ApiError(
            429,
            "too many reads" if reads else "too many writes",
            [err("rate_limited", f"retry in {wait:.2f} s")],
            {"Retry-After": str(max(1, round(wait + 0.5)))},
        )


def authorize(svc: Service, p: Principal, permission: str, what: str = "") -> Principal:
    """The caller if its role has the permission (401 without a token, else 403 naming the role needed), after
    the write rate check (429) if the permission is rate-limited."""
    perm = PERMISSIONS[permission]
    what = what or perm.covers
    if not p.may(permission):
        if p.role == "anonymous":
            raise ApiError(
                401,
                "authentication required",
                [err("unauthorized", "send Authorization: Bearer <token>", f"a {perm.lowest} token is needed")],
                {"WWW-Authenticate": "Bearer"},
            )
        needed = " or ".join(perm.roles)
        raise ApiError(
            403,
            f"role {p.role} may not {what}: it needs role {needed}",
            [
                err(
                    "forbidden",
                    f"{what} needs role {needed}, the token's role is {p.role}",
                    f"use a token with role {needed}",
                    role=perm.lowest,
                    allowed_roles=",".join(perm.roles),
                )
            ],
        )
    if perm.rate_limited:
        check_write_rate(svc, p, reads=permission == "read")
    return p


def require(permission: str) -> Callable[..., Principal]:
    """A dependency: the caller, authorized for ``permission``."""

    async def dep(svc: Svc, p: Caller) -> Principal:  # on the event loop: no thread hop (a few µs of work)
        return authorize(svc, p, permission)

    return dep


# who may do what is PERMISSIONS in cspr.jobs.security; the robot commands check their verb's in the route
Reader = Annotated[Principal, Depends(require("read"))]
JobWriter = Annotated[Principal, Depends(require("jobs"))]
QueueWriter = Annotated[Principal, Depends(require("queue"))]
Requeuer = Annotated[Principal, Depends(require("requeue"))]

JobIdPath = Annotated[str, Path(min_length=1, max_length=32, pattern=r"^[a-z0-9]+$", description="job id")]
RobotIdPath = Annotated[str, Path(pattern=ROBOT_ID_PATTERN, description="robot id")]


def known_robot(svc: Service, robot_id: str) -> str:
    """robot_id if the service schedules for it, else 404 naming the known robots."""
    if robot_id not in svc.robot_ids:
        raise ApiError(
            404,
            f"unknown robot {robot_id}",
            [
                err(
                    "unknown_robot",
                    f"no robot {robot_id!r}",
                    f"known robots: {', '.join(svc.robot_ids)}",
                    robot_id=robot_id,
                )
            ],
        )
    return robot_id


def json_response(model: BaseModel, status_code: int = 200) -> Response:
    """``model`` as the route's JSON answer (``model_dump_json``: the bytes FastAPI would send for it). For a
    route whose ``response_model`` is the model's class: FastAPI passes a returned Response through, where a
    returned model is validated again (a sync route does that on another trip through the thread pool)."""
    return Response(
        model.__pydantic_serializer__.to_json(model), status_code=status_code, media_type="application/json"
    )


def job_or_404(fn: Callable[[], JobPublic]) -> JobPublic:
    """fn()'s job; 404 for an unknown job, 409 for a transition its state does not allow."""
    try:
        return fn()
    except JobNotFoundError as exc:
        raise ApiError(
            404, f"no job {exc.args[0]}", [err("unknown_job", f"no job {exc.args[0]!r}", job_id=exc.args[0])]
        ) from None
    except InvalidTransitionError as exc:
        raise ApiError(409, str(exc), [err("invalid_transition", str(exc))]) from None
