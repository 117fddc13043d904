"""The job service's FastAPI application: ``create_app(settings)``.

REST API under ``/api/v1`` (OpenAPI at ``/openapi.json``, docs at ``/docs``); every route declares its error
responses, whose body is :class:`ErrorResponse`. Units: m, degrees, kg, m/s, s.
"""

import asyncio
import contextlib
import logging
import re
import time
from collections.abc import AsyncIterator, Callable
from typing import Annotated, Any, Literal, get_args

import numpy as np
from fastapi import Depends, FastAPI, Path, Query, Request, WebSocket, WebSocketDisconnect
from fastapi.exceptions import RequestValidationError
from fastapi.middleware.cors import CORSMiddleware
from fastapi.responses import JSONResponse, Response
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from cspr.bus import contract
from cspr.jobs.capability import compute_capability, planning_robot
from cspr.jobs.db import Database, database_url
from cspr.jobs.planning import JobRejectedError, plan_job
from cspr.jobs.schemas import (
    Capability,
    CommandReply,
    ErrorItem,
    ErrorReference,
    ErrorResponse,
    JobCreate,
    JobPublic,
    JobsPage,
    JobState,
    PriorityUpdate,
    QueueStatePublic,
    QueueUpdate,
    RobotPublic,
    TokenInfo,
    WorkspacePublic,
)
from cspr.jobs.security import (
    PERMISSIONS,
    ROBOT_COMMANDS,
    ROLES,
    Principal,
    RateLimiter,
    TokenCache,
    origin_allowed,
    parse_origins,
    roles_doc,
    roles_table,
)
from cspr.jobs.store import IdempotencyConflictError, InvalidTransitionError, JobNotFoundError, JobStore
from cspr.settings import Settings
from cspr.workspace import static_workspace

log = logging.getLogger(__name__)

API = "/api/v1"
RobotVerb = Literal["pause", "resume", "abort", "estop", "reset", "home"]
assert set(get_args(RobotVerb)) == set(ROBOT_COMMANDS)


class ApiError(Exception):
    """An error answered as ErrorResponse with a status code."""

    def __init__(self, status: int, message: str, errors: list[ErrorItem] | None = None, headers: dict | None = None):
        self.status = status
        self.message = message
        self.errors = errors or []
        self.headers = headers
        super().__init__(message)


def _err(error_type: str, description: str, hint: str = "", **refs: object) -> ErrorItem:
    return ErrorItem(
        error_type=error_type,
        error_description=description,
        error_references=[ErrorReference(reference_key=k, reference_value=str(v)) for k, v in refs.items()],
        hint=hint,
    )


_STATUS_TEXT = {
    400: "Malformed request: the body could not be read (e.g. not UTF-8)",
    401: "Missing, malformed, unknown or revoked token",
    403: "The token's role may not do this",
    404: "No such job or robot",
    409: "Conflict: the job's state does not allow it, or the client_ref was used for another request",
    413: "Request body too large (with a Content-Length or chunked)",
    422: "Invalid request: the field, path segment, pose and reason in `errors`",
    429: "Too many writes: retry after the Retry-After header's seconds",
    503: "The robot's control service does not answer",
}


def _responses(
    *permissions: str, codes: tuple[int, ...] = (), body: bool = False, text: dict[int, str] | None = None
) -> dict[int | str, dict[str, Any]]:
    """The error responses a route can really give (OpenAPI ``responses``).

    From the permissions the route checks: 401 always (a malformed, unknown or revoked token is refused whatever
    the anonymous role), 403 if some role lacks one of them, 429 if one is rate-limited. From ``body``: 400, 413 and
    422. Then the route's own ``codes`` (404, 409, 422 of a path or query, 503); ``text`` overrides descriptions."""
    out = {401, *codes}
    if any(set(ROLES) - set(PERMISSIONS[k].roles) for k in permissions):
        out.add(403)
    if any(PERMISSIONS[k].rate_limited for k in permissions):
        out.add(429)
    if body:
        out |= {400, 413, 422}
    desc = dict(_STATUS_TEXT)
    if len(permissions) == 1:
        desc[403] = f"The token's role may not do this: it needs {' or '.join(PERMISSIONS[permissions[0]].roles)}"
    desc.update(text or {})
    return {c: {"model": ErrorResponse, "description": desc[c]} for c in sorted(out)}


class BodyLimit:
    """ASGI middleware: 413 (an ErrorResponse) for a request body over ``max_bytes``, with a Content-Length or
    chunked (no Content-Length) alike.

    The limit applies where a body is read. A route that takes a body reads it first, before the token is
    checked, and its first read past the limit fails: at once for a Content-Length over the limit (before a
    byte is read), at the chunk that passes it otherwise. Whatever the app answers after that (FastAPI turns a
    failed read into a 400) is replaced by the 413, so no route acts on such a request. The 413 closes the
    connection (``Connection: close``) rather than reading the rest of the body. Routes without a body never read
    one and never answer 413."""

    def __init__(self, app: ASGIApp, max_bytes: int) -> None:
        self.app = app
        self.max_bytes = max_bytes

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        declared = None
        for k, v in scope.get("headers", []):
            if k == b"content-length":
                with contextlib.suppress(ValueError):
                    declared = int(v)
        seen = 0
        over = False  # the app tried to read past the limit: its answer is replaced by the 413
        started = False  # the app's answer went out before that (not the case for any route here)
        rejected = False  # the 413 went out

        async def limited_receive() -> Message:
            nonlocal seen, over
            if over or (declared is not None and declared > self.max_bytes):
                over = True
                raise _TooLargeError
            msg = await receive()
            if msg["type"] == "http.request":
                seen += len(msg.get("body", b""))
                if seen > self.max_bytes:
                    over = True
                    raise _TooLargeError
            return msg

        async def guarded_send(msg: Message) -> None:
            nonlocal started, rejected
            if over and not started:
                if not rejected:
                    rejected = True
                    await self._reject(send)
                return
            if msg["type"] == "http.response.start":
                started = True
            await send(msg)

        try:
            await self.app(scope, limited_receive, guarded_send)
        except _TooLargeError:
            if started:
                raise
        if over and not started and not rejected:
            await self._reject(send)

    async def _reject(self, send: Send) -> None:
        body = ErrorResponse(
            message=f"request body larger than {self.max_bytes} bytes",
            errors=[_err("request_too_large", f"the body exceeds {self.max_bytes} bytes", "send a smaller request")],
        ).model_dump_json()
        await send(
            {
                "type": "http.response.start",
                "status": 413,
                "headers": [
                    (b"content-type", b"application/json"),
                    (b"content-length", str(len(body)).encode()),
                    (b"connection", b"close"),
                ],
            }
        )
        await send({"type": "http.response.body", "body": body.encode()})


class _TooLargeError(Exception):
    pass


class Service:
    """Everything one running app holds: settings, database, store, bus, scheduler, hub, capability cache."""

    def __init__(self, settings: Settings, bus: object | None, start_scheduler: bool) -> None:
        self.settings = settings
        self.robot_ids = [contract.check_robot_id(r.strip()) for r in settings.api_robots.split(",") if r.strip()]
        self.db = Database(database_url(settings))
        self.store = JobStore(self.db)
        self.tokens = TokenCache(self.db)
        self.limiter = RateLimiter(settings.api_write_rate_per_s, settings.api_write_burst)
        self.robot = planning_robot(settings.api_robot_model)
        t0 = time.perf_counter()
        self.capabilities = {
            rid: compute_capability(self.robot, rid, settings.api_robot_model, settings) for rid in self.robot_ids
        }
        log.info("capabilities computed in %.2f s", time.perf_counter() - t0)
        self.bus = bus
        self.scheduler = None
        self.hub = None
        if bus is not None:
            from cspr.jobs.scheduler import Scheduler
            from cspr.jobs.stream import Hub

            self.hub = Hub(bus, self.robot_ids)
            if start_scheduler:
                self.scheduler = Scheduler(
                    self.db,
                    bus,  # type: ignore[arg-type]
                    self.robot_ids,
                    lease_s=settings.api_dispatch_lease_s,
                )

    def close(self) -> None:
        if self.scheduler:
            self.scheduler.stop()
        if self.bus is not None and hasattr(self.bus, "close"):
            self.bus.close()
        self.db.close()


def open_bus(settings: Settings) -> object:
    """A BusClient connecting to settings.api_zenoh_connect (listening nowhere)."""
    from cspr.bus.client import BusClient
    from cspr.bus.zenoh_config import BusConfig

    connect = tuple(e.strip() for e in settings.api_zenoh_connect.split(",") if e.strip())
    return BusClient(BusConfig(listen=(), connect=connect))


class _RedactTokens(logging.Filter):
    """Hide bearer tokens that travel in a URL (the stream's ?token=) from uvicorn's log lines."""

    _pattern = re.compile(r"(token=)[^&\s\"']+")

    def filter(self, record: logging.LogRecord) -> bool:
        msg = record.getMessage()
        if "token=" in msg:
            record.msg = self._pattern.sub(r"\1<redacted>", msg)
            record.args = ()
        return True


def _install_log_redaction() -> None:
    for name in ("uvicorn", "uvicorn.error", "uvicorn.access"):
        lg = logging.getLogger(name)
        if not any(isinstance(f, _RedactTokens) for f in lg.filters):
            lg.addFilter(_RedactTokens())


def create_app(
    settings: Settings, bus: object | Literal["auto"] | None = "auto", start_scheduler: bool = True
) -> FastAPI:
    """The job service app. bus: a BusClient-like object, None (no robots: robot routes answer 503), or "auto"
    (connect to settings.api_zenoh_connect at startup)."""
    _install_log_redaction()
    origins = parse_origins(settings.api_console_origin)  # CORS and the stream's Origin rule

    @contextlib.asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        the_bus = open_bus(settings) if bus == "auto" else bus
        svc = Service(settings, the_bus, start_scheduler)
        app.state.svc = svc
        if svc.scheduler:
            svc.scheduler.start()
        log.info("job service up: robots %s, database %s", ", ".join(svc.robot_ids), svc.db.url)
        try:
            yield
        finally:
            svc.close()

    app = FastAPI(
        title="cspr job service",
        version="1.0.0",
        description="Validates, queues and dispatches pick-and-place jobs to cable-suspended parallel robots. "
        "Units: positions m, angles degrees (XYZ Euler rx, ry, rz), masses kg, speeds m/s, times s. "
        "Authorization: Bearer <token> (`cspr token create --role ROLE`).\n\n"
        "Roles: a **viewer** reads; an **integrator** (a plant system driving the robot through this API) also runs "
        "jobs and queues and may stop the robot; an **operator** (a human at the console) may also restart it "
        "(resume, reset, home): restarting motion after a stop is a deliberate human action at the machine. A "
        "request its role does not allow gets 403, whose error names the role needed (reference `role`).\n\n"
        + roles_table()
        + "\n\nThe live stream (WebSocket `/api/v1/robots/{robot_id}/stream`, not in this description) needs the "
        "read permission, and refuses a handshake whose `Origin` header is not one of the origins CORS allows.",
        lifespan=lifespan,
    )
    app.add_middleware(
        CORSMiddleware,
        allow_origins=origins,
        allow_methods=["GET", "POST", "PATCH", "DELETE"],
        allow_headers=["Authorization", "Content-Type"],
    )
    app.add_middleware(BodyLimit, max_bytes=settings.api_max_body_bytes)

    # --- errors -------------------------------------------------------------------------------------------------
    @app.exception_handler(ApiError)
    async def _api_error(_req: Request, exc: ApiError) -> JSONResponse:
        body = ErrorResponse(message=exc.message, errors=exc.errors)
        return JSONResponse(body.model_dump(mode="json"), status_code=exc.status, headers=exc.headers)

    @app.exception_handler(RequestValidationError)
    async def _validation_error(_req: Request, exc: RequestValidationError) -> JSONResponse:
        items = []
        for e in exc.errors():
            loc = [str(p) for p in e.get("loc", ())]
            where = ".".join(loc[1:] if loc and loc[0] in ("body", "query", "path", "header") else loc)
            kind = e.get("type", "value_error")
            hint = {
                "missing": "add the field",
                "extra_forbidden": "remove the field (see the OpenAPI schema for the allowed ones)",
                "json_invalid": "send valid JSON",
            }.get(kind, "see the OpenAPI schema for the field's type, range and unit")
            items.append(
                _err(
                    "validation_error",
                    f"{where or 'request'}: {e.get('msg', 'invalid')}",
                    hint,
                    field=where,
                    location=loc[0] if loc else "",
                    kind=kind,
                )
            )
        body = ErrorResponse(message="invalid request", errors=items)
        return JSONResponse(body.model_dump(mode="json"), status_code=422)

    @app.exception_handler(StarletteHTTPException)
    async def _http_error(_req: Request, exc: StarletteHTTPException) -> JSONResponse:
        body = ErrorResponse(message=str(exc.detail), errors=[_err("http_error", str(exc.detail))])
        return JSONResponse(body.model_dump(mode="json"), status_code=exc.status_code, headers=exc.headers)

    # --- dependencies -------------------------------------------------------------------------------------------
    bearer = HTTPBearer(auto_error=False, description="an API token from `cspr token create`")

    def svc_of(request: Request) -> Service:
        return request.app.state.svc

    def principal(request: Request, cred: Annotated[HTTPAuthorizationCredentials | None, Depends(bearer)]) -> Principal:
        svc = svc_of(request)
        if cred is None:
            if request.headers.get("authorization"):
                raise ApiError(
                    401,
                    "malformed Authorization header",
                    [_err("unauthorized", "expected 'Bearer <token>'")],
                    {"WWW-Authenticate": "Bearer"},
                )
            host = request.client.host if request.client else "?"
            return Principal(
                name="anonymous", role=svc.settings.api_anonymous_role.replace("none", "anonymous"), key=f"ip:{host}"
            )
        p = svc.tokens.lookup(cred.credentials)
        if p is None:
            raise ApiError(
                401,
                "unknown or revoked token",
                [_err("unauthorized", "the token is not valid", "create one with `cspr token create --role ROLE`")],
                {"WWW-Authenticate": "Bearer"},
            )
        return p

    def check_write_rate(svc: Service, p: Principal) -> None:
        """429 with Retry-After when the token's write bucket is empty."""
        ok, wait = svc.limiter.allow(p.key)
        if not ok:
            raise ApiError(
                429,
                "too many writes",
                [_err("rate_limited", f"retry in {wait:.2f} s")],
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
                    [_err("unauthorized", "send Authorization: Bearer <token>", f"a {perm.lowest} token is needed")],
                    {"WWW-Authenticate": "Bearer"},
                )
            needed = " or ".join(perm.roles)
            raise ApiError(
                403,
                f"role {p.role} may not {what}: it needs role {needed}",
                [
                    _err(
                        "forbidden",
                        f"{what} needs role {needed}, the token's role is {p.role}",
                        f"use a token with role {needed}",
                        role=perm.lowest,
                        allowed_roles=",".join(perm.roles),
                    )
                ],
            )
        if perm.rate_limited:
            check_write_rate(svc, p)
        return p

    def require(permission: str) -> Callable[..., Principal]:
        def dep(request: Request, p: Annotated[Principal, Depends(principal)]) -> Principal:
            return authorize(svc_of(request), p, permission)

        return dep

    # who may do what is PERMISSIONS in cspr.jobs.security; the robot commands check their verb's in the route
    Reader = Annotated[Principal, Depends(require("read"))]
    JobWriter = Annotated[Principal, Depends(require("jobs"))]
    QueueWriter = Annotated[Principal, Depends(require("queue"))]
    Requeuer = Annotated[Principal, Depends(require("requeue"))]
    Caller = Annotated[Principal, Depends(principal)]
    Svc = Annotated[Service, Depends(svc_of)]
    JobIdPath = Annotated[str, Path(min_length=1, max_length=32, pattern=r"^[a-z0-9]+$", description="job id")]
    RobotIdPath = Annotated[str, Path(pattern=r"^[a-z0-9][a-z0-9_-]{0,62}$", description="robot id")]

    def known_robot(svc: Service, robot_id: str) -> str:
        if robot_id not in svc.robot_ids:
            raise ApiError(
                404,
                f"unknown robot {robot_id}",
                [
                    _err(
                        "unknown_robot",
                        f"no robot {robot_id!r}",
                        f"known robots: {', '.join(svc.robot_ids)}",
                        robot_id=robot_id,
                    )
                ],
            )
        return robot_id

    def job_or_404(fn: Callable[[], JobPublic]) -> JobPublic:
        try:
            return fn()
        except JobNotFoundError as exc:
            raise ApiError(
                404, f"no job {exc.args[0]}", [_err("unknown_job", f"no job {exc.args[0]!r}", job_id=exc.args[0])]
            ) from None
        except InvalidTransitionError as exc:
            raise ApiError(409, str(exc), [_err("invalid_transition", str(exc))]) from None

    def wake(svc: Service) -> None:
        if svc.scheduler:
            svc.scheduler.wake()

    # --- routes -------------------------------------------------------------------------------------------------
    @app.get("/health", tags=["service"], summary="Liveness of the job service (no auth)")
    def health() -> dict[str, str]:
        return {"status": "ok"}

    @app.get(
        f"{API}/whoami",
        tags=["service"],
        responses=_responses("read"),
        summary="The caller's token name and role",
        description=roles_doc("read"),
    )
    def whoami(p: Reader) -> TokenInfo:
        return TokenInfo(name=p.name, role=p.role)  # type: ignore[arg-type]

    @app.post(
        f"{API}/jobs",
        status_code=201,
        tags=["jobs"],
        summary="Submit a pick-and-place job (validated: types, ranges, then the physics of the whole path)",
        responses={
            200: {"model": JobPublic, "description": "Resubmission of a known client_ref: the same job"},
            **_responses("jobs", body=True, codes=(404, 409)),
        },
        description=roles_doc("jobs"),
    )
    def submit_job(body: JobCreate, p: JobWriter, svc: Svc, response: Response) -> JobPublic:
        robot_id = known_robot(svc, body.robot_id or svc.robot_ids[0])
        t0 = time.perf_counter()
        try:
            plan = plan_job(svc.robot, body, svc.settings.api_path_step_m, svc.settings.api_max_tilt_deg)
        except JobRejectedError as exc:
            raise ApiError(422, "the job is not feasible", exc.errors) from None
        dt_ms = (time.perf_counter() - t0) * 1e3
        try:
            job, created = svc.store.submit(body, robot_id, plan, p.name)
        except IdempotencyConflictError as exc:
            raise ApiError(
                409,
                str(exc),
                [
                    _err(
                        "idempotency_conflict",
                        str(exc),
                        "use a new client_ref",
                        client_ref=body.client_ref,
                        job_id=exc.job_id,
                    )
                ],
            ) from None
        log.info(
            "job %s %s (%s, validated in %.1f ms)",
            job.id,
            "created" if created else "resubmitted",
            body.client_ref,
            dt_ms,
        )
        if created:
            wake(svc)
        else:
            response.status_code = 200
        return job

    @app.get(
        f"{API}/jobs",
        tags=["jobs"],
        responses=_responses("read", codes=(422,)),
        summary="List jobs, newest first",
        description=roles_doc("read"),
    )
    def list_jobs(
        _p: Reader,
        svc: Svc,
        state: Annotated[JobState | None, Query()] = None,
        robot_id: Annotated[str | None, Query(pattern=r"^[a-z0-9][a-z0-9_-]{0,62}$")] = None,
        offset: Annotated[int, Query(ge=0, le=1_000_000)] = 0,
        limit: Annotated[int, Query(ge=1, le=500)] = 50,
    ) -> JobsPage:
        return svc.store.list(state, robot_id, offset, limit)

    @app.get(
        f"{API}/jobs/export.csv",
        tags=["jobs"],
        summary="Job history as CSV (one row per transition)",
        response_class=Response,
        responses={
            200: {"content": {"text/csv": {"schema": {"type": "string"}}}, "description": "CSV"},
            **_responses("read", codes=(422,)),
        },
        description=roles_doc("read"),
    )
    def export_jobs(
        _p: Reader,
        svc: Svc,
        state: Annotated[JobState | None, Query()] = None,
        robot_id: Annotated[str | None, Query(pattern=r"^[a-z0-9][a-z0-9_-]{0,62}$")] = None,
    ) -> Response:
        return Response(
            svc.store.export_csv(state, robot_id),
            media_type="text/csv",
            headers={"Content-Disposition": 'attachment; filename="cspr-jobs.csv"'},
        )

    @app.get(
        f"{API}/jobs/{{job_id}}",
        tags=["jobs"],
        responses=_responses("read", codes=(404, 422)),
        summary="One job",
        description=roles_doc("read"),
    )
    def get_job(job_id: JobIdPath, _p: Reader, svc: Svc) -> JobPublic:
        return job_or_404(lambda: svc.store.get(job_id))

    @app.post(
        f"{API}/jobs/{{job_id}}/cancel",
        tags=["jobs"],
        responses=_responses("jobs", codes=(404, 409, 422)),
        summary="Cancel a job (queued: at once; running: the robot is aborted, then the job is cancelled)",
        description=roles_doc("jobs"),
    )
    def cancel_job(job_id: JobIdPath, p: JobWriter, svc: Svc) -> JobPublic:
        out = job_or_404(lambda: svc.store.cancel(job_id, f"cancelled by {p.name}"))
        wake(svc)
        return out

    @app.post(
        f"{API}/jobs/{{job_id}}/requeue",
        tags=["jobs"],
        responses=_responses("requeue", codes=(404, 409, 422)),
        summary="Put a failed or interrupted job back in the queue (runs again from its first motion)",
        description="Never automatic: what happened to an interrupted job while nobody followed it is unknown, so "
        "an operator decides after checking the robot and the part. The job keeps its id, client_ref, priority and "
        "history; it is queued behind the jobs of its priority. " + roles_doc("requeue"),
    )
    def requeue_job(job_id: JobIdPath, p: Requeuer, svc: Svc) -> JobPublic:
        out = job_or_404(lambda: svc.store.requeue(job_id, f"requeued by {p.name}"))
        wake(svc)
        return out

    @app.delete(
        f"{API}/jobs/{{job_id}}",
        tags=["queue"],
        responses=_responses("jobs", codes=(404, 409, 422)),
        summary="Remove a queued job from the queue (it stays in the history as cancelled)",
        description=roles_doc("jobs"),
    )
    def remove_job(job_id: JobIdPath, p: JobWriter, svc: Svc) -> JobPublic:
        return job_or_404(lambda: svc.store.remove(job_id, f"removed from the queue by {p.name}"))

    @app.patch(
        f"{API}/jobs/{{job_id}}",
        tags=["queue"],
        responses=_responses("jobs", body=True, codes=(404, 409)),
        summary="Change a queued job's priority",
        description=roles_doc("jobs"),
    )
    def patch_job(job_id: JobIdPath, body: PriorityUpdate, _p: JobWriter, svc: Svc) -> JobPublic:
        return job_or_404(lambda: svc.store.set_priority(job_id, body.priority))

    @app.post(
        f"{API}/jobs/{{job_id}}/move-to-front",
        tags=["queue"],
        responses=_responses("jobs", codes=(404, 409, 422)),
        summary="Make a queued job the next of its robot",
        description=roles_doc("jobs"),
    )
    def front_job(job_id: JobIdPath, _p: JobWriter, svc: Svc) -> JobPublic:
        return job_or_404(lambda: svc.store.move_to_front(job_id))

    @app.get(
        f"{API}/robots/{{robot_id}}/queue",
        tags=["queue"],
        responses=_responses("read", codes=(404, 422)),
        summary="A robot's queue: switches, queued jobs in dispatch order, the active job",
        description=roles_doc("read"),
    )
    def get_queue(robot_id: RobotIdPath, _p: Reader, svc: Svc) -> QueueStatePublic:
        rid = known_robot(svc, robot_id)
        out = svc.store.queue_state(rid)
        if svc.scheduler is not None:
            out.dispatching_here = svc.scheduler.leads(rid)
        return out

    @app.patch(
        f"{API}/robots/{{robot_id}}/queue",
        tags=["queue"],
        responses=_responses("queue", body=True, codes=(404,)),
        summary="Pause/resume dispatching (the running job goes on) or switch auto-advance",
        description=roles_doc("queue"),
    )
    def patch_queue(robot_id: RobotIdPath, body: QueueUpdate, _p: QueueWriter, svc: Svc) -> QueueStatePublic:
        out = svc.store.update_queue(known_robot(svc, robot_id), body.paused, body.auto_advance)
        wake(svc)
        return out

    @app.post(
        f"{API}/robots/{{robot_id}}/queue/advance",
        tags=["queue"],
        responses=_responses(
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
            raise ApiError(409, str(exc), [_err("invalid_transition", str(exc), robot_id=rid)]) from None
        wake(svc)
        return out

    def robot_public(svc: Service, rid: str) -> RobotPublic:
        if svc.bus is None:
            return RobotPublic(robot_id=rid, alive=False, state=None)
        try:
            st = svc.bus.state(rid, timeout=1.0)  # type: ignore[attr-defined]
            return RobotPublic(robot_id=rid, alive=True, state=st)
        except (TimeoutError, ValueError):
            return RobotPublic(robot_id=rid, alive=False, state=None)

    @app.get(
        f"{API}/robots",
        tags=["robots"],
        responses=_responses("read"),
        summary="The robots and their live state",
        description=roles_doc("read"),
    )
    async def list_robots(_p: Reader, svc: Svc) -> list[RobotPublic]:
        return list(await asyncio.gather(*(asyncio.to_thread(robot_public, svc, r) for r in svc.robot_ids)))

    @app.get(
        f"{API}/robots/{{robot_id}}",
        tags=["robots"],
        responses=_responses("read", codes=(404, 422)),
        summary="One robot's live state",
        description=roles_doc("read"),
    )
    def get_robot(robot_id: RobotIdPath, _p: Reader, svc: Svc) -> RobotPublic:
        return robot_public(svc, known_robot(svc, robot_id))

    @app.get(
        f"{API}/robots/{{robot_id}}/capability",
        tags=["robots"],
        responses=_responses("read", codes=(404, 422)),
        summary="What the robot accepts: payload limits (from feasibility), workspace, speeds, actions",
        description=roles_doc("read"),
    )
    def get_capability(robot_id: RobotIdPath, _p: Reader, svc: Svc) -> Capability:
        return svc.capabilities[known_robot(svc, robot_id)]

    @app.get(
        f"{API}/robots/{{robot_id}}/workspace",
        tags=["robots"],
        responses=_responses("read", codes=(404, 422)),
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
        payload_kg: Annotated[float, Query(ge=0.0, le=1000.0, description="payload at the platform COM [kg]")] = 0.0,
        nx: Annotated[int, Query(ge=2, le=201, description="samples along x")] = 41,
        ny: Annotated[int, Query(ge=2, le=201, description="samples along y")] = 31,
    ) -> WorkspacePublic:
        known_robot(svc, robot_id)
        robot = svc.robot
        lo = [*robot.pose_min[:3], *np.degrees(robot.pose_min[3:])]
        hi = [*robot.pose_max[:3], *np.degrees(robot.pose_max[3:])]
        errors = [
            _err(
                "pose_limit",
                f"{name} = {value:g} {unit} is outside the robot's workspace [{lo[k]:g}, {hi[k]:g}] {unit}",
                f"choose {name} within [{lo[k]:g}, {hi[k]:g}] {unit} (see the capability endpoint)",
                field=name,
                location="query",
                value=value,
            )
            for k, name, value, unit in (
                (2, "z", z, "m"),
                (3, "rx", rx, "deg"),
                (4, "ry", ry, "deg"),
                (5, "rz", rz, "deg"),
            )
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

    @app.post(
        f"{API}/robots/{{robot_id}}/commands/{{verb}}",
        tags=["robots"],
        responses=_responses(
            "robot_stop",
            "robot_restart",
            codes=(404, 409, 422, 503),
            text={
                403: "The token's role may not send this command: "
                + "; ".join(
                    f"{', '.join(v for v, k in ROBOT_COMMANDS.items() if k == perm)} need "
                    + " or ".join(PERMISSIONS[perm].roles)
                    for perm in ("robot_stop", "robot_restart")
                ),
                409: "The robot refused the command in its mode",
                429: "Too many writes (resume, reset and home only): retry after the Retry-After header's seconds",
            },
        ),
        summary="pause, resume, abort, estop, reset or home the robot (409 if the robot refuses)",
        description=roles_doc("robot_stop", "robot_restart"),
    )
    def robot_command(robot_id: RobotIdPath, verb: RobotVerb, p: Caller, svc: Svc) -> CommandReply:
        authorize(svc, p, ROBOT_COMMANDS[verb], f"send the robot command {verb}")
        known_robot(svc, robot_id)
        if svc.bus is None:
            raise ApiError(503, "no bus", [_err("robot_unreachable", "the job service has no bus connection")])
        try:
            reply = svc.bus.command(robot_id, verb, {}, timeout=3.0)  # type: ignore[attr-defined]
        except (TimeoutError, ValueError) as exc:
            raise ApiError(
                503,
                str(exc),
                [_err("robot_unreachable", str(exc), "is the control service running?", robot_id=robot_id)],
            ) from None
        log.info("%s sent %s to %s: %s", p.name, verb, robot_id, "accepted" if reply["accepted"] else reply["reason"])
        out = CommandReply(**{k: reply[k] for k in CommandReply.model_fields})
        if not reply["accepted"]:
            raise ApiError(
                409,
                f"{verb} rejected: {reply['reason']}",
                [
                    _err(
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

    @app.websocket(f"{API}/robots/{{robot_id}}/stream")
    async def stream(websocket: WebSocket, robot_id: str, token: str | None = None) -> None:
        """Telemetry (coalesced to CSPR_API_STREAM_HZ) and events. Auth: ?token=... or Authorization header, the
        read permission. A handshake with an Origin header not allowed by CORS (CSPR_API_CONSOLE_ORIGIN) is refused
        and logged; one without Origin (not a browser) is judged by its token alone."""
        from cspr.jobs.stream import relay

        svc: Service = websocket.app.state.svc
        # browsers do not apply CORS to WebSockets, but always send Origin: only the origins CORS allows may connect
        origin = websocket.headers.get("origin")
        if not origin_allowed(origin, origins):
            client = websocket.client.host if websocket.client else "?"
            log.warning("stream of %r refused: Origin %r is not an allowed origin (from %s)", robot_id, origin, client)
            await websocket.close(code=1008, reason="origin not allowed")
            return
        raw = token
        auth = websocket.headers.get("authorization", "")
        if not raw and auth.lower().startswith("bearer "):
            raw = auth[7:].strip()
        p = svc.tokens.lookup(raw) if raw else None
        # a token that was sent but is unknown or revoked is refused, as on the REST routes (no anonymous fallback)
        role = p.role if p else ("none" if raw else svc.settings.api_anonymous_role)
        if role not in PERMISSIONS["read"].roles:
            await websocket.close(code=1008, reason="authentication required")
            return
        if robot_id not in svc.robot_ids or svc.hub is None:
            await websocket.close(code=1008, reason=f"unknown robot {robot_id}")
            return
        await websocket.accept()
        with contextlib.suppress(WebSocketDisconnect):
            await relay(websocket, svc.hub, robot_id, svc.settings.api_stream_hz)

    return app
