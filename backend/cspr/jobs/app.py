"""The job service's FastAPI application: ``create_app(settings)``.

REST API under ``/api/v1`` (OpenAPI at ``/openapi.json``, docs at ``/docs``), its routes one module per resource in
:mod:`cspr.jobs.api`; the operator console at ``/``. Every route declares its error responses, whose body is
:class:`ErrorResponse`. Units: m, degrees, kg, m/s, s.
"""

import contextlib
import gc
import logging
import os
import re
import signal
import sys
import threading
import time
from collections.abc import AsyncIterator
from typing import Literal

from fastapi import FastAPI
from fastapi.middleware.cors import CORSMiddleware
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from cspr.jobs.api import console, health, jobs, queue, robots, stream
from cspr.jobs.api.conformance import AllowedMethods, publish_limits
from cspr.jobs.api.errors import err, install_error_handlers
from cspr.jobs.schemas import ErrorResponse
from cspr.jobs.security import parse_origins, roles_table
from cspr.jobs.service import Service, open_bus
from cspr.settings import Settings, get_settings

__all__ = ["BodyLimit", "Service", "create_app", "create_worker_app", "open_bus"]

log = logging.getLogger(__name__)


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
            errors=[err("request_too_large", f"the body exceeds {self.max_bytes} bytes", "send a smaller request")],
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


class _RedactTokens(logging.Filter):
    """Hide bearer tokens that travel in a URL (``?token=``, the stream's and any a client adds to a REST URL)
    from uvicorn's log lines.

    The record keeps its shape: uvicorn's access formatter reads its five arguments (client, method, path, HTTP
    version, status), so the token is replaced in each string argument and in the message, never by flattening
    the record into one string (which broke every access line carrying a token)."""

    _pattern = re.compile(r"(token=)[^&\s\"']+")

    def _redact(self, value: object) -> object:
        return self._pattern.sub(r"\1<redacted>", value) if isinstance(value, str) and "token=" in value else value

    def filter(self, record: logging.LogRecord) -> bool:
        record.msg = self._redact(record.msg)
        if isinstance(record.args, tuple):
            record.args = tuple(self._redact(a) for a in record.args)
        elif isinstance(record.args, dict):
            record.args = {k: self._redact(v) for k, v in record.args.items()}
        return True


def _install_log_redaction() -> None:
    for name in ("uvicorn", "uvicorn.error", "uvicorn.access"):
        lg = logging.getLogger(name)
        if not any(isinstance(f, _RedactTokens) for f in lg.filters):
            lg.addFilter(_RedactTokens())


def _end_with_supervisor(parent: int) -> None:
    """In a worker process: stop (SIGTERM to itself: the lifespan's shutdown releases the dispatch leases) once
    the supervisor that started it is gone. A supervisor killed with SIGKILL cannot stop its workers, which
    would go on serving the port; the kernel re-parents them, which this sees within a second."""
    while os.getppid() == parent:
        time.sleep(1.0)
    log.warning("the job service's supervisor (pid %d) is gone: this worker stops", parent)
    os.kill(os.getpid(), signal.SIGTERM)


def create_worker_app() -> FastAPI:
    """The app of one worker process of ``cspr api`` with ``CSPR_API_WORKERS`` > 1 (uvicorn's factory, in a
    fresh interpreter): the settings from the environment, the logging and thread switch interval of ``cspr api``,
    and an end with the supervisor."""
    from cspr.jobs.cli_commands import SWITCH_INTERVAL_S

    settings = get_settings()
    logging.basicConfig(level=settings.log_level, format="%(levelname)s %(name)s: %(message)s")
    sys.setswitchinterval(SWITCH_INTERVAL_S)
    supervisor = os.getppid()
    threading.Thread(target=_end_with_supervisor, args=(supervisor,), name="end-with-supervisor", daemon=True).start()
    return create_app(settings)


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
        # what lives as long as the service (modules, the robot model, the capabilities: ~130 000 objects) is
        # never traversed by the garbage collector again, which shortens each collection's stop of every thread
        gc.freeze()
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
        + "\n\nThe operator console is served at `/` (from `CSPR_API_CONSOLE_DIR`); `GET /api/v1/session` tells it "
        "the caller's role and what it may do.\n\n"
        "The live stream (WebSocket `/api/v1/robots/{robot_id}/stream`, not in this description) needs the "
        "read permission, and refuses a handshake whose `Origin` header is not one of the origins CORS allows.",
        lifespan=lifespan,
    )
    app.add_middleware(AllowedMethods, fastapi_app=app)  # inside CORS: a preflight is CORS's to answer
    app.add_middleware(
        CORSMiddleware,
        allow_origins=origins,
        allow_methods=["GET", "POST", "PATCH", "DELETE"],
        allow_headers=["Authorization", "Content-Type"],
    )
    app.add_middleware(BodyLimit, max_bytes=settings.api_max_body_bytes)

    install_error_handlers(app)
    publish_limits(app, settings)
    # the console's catch-all route comes last: every API route matches first
    for module in (health, jobs, queue, robots, stream, console):
        app.include_router(module.router)
    return app
