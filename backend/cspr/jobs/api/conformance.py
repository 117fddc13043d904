"""HTTP conformance the router does not give by itself: ``OPTIONS`` and ``405`` with the whole ``Allow`` set, and
the robot's real pose limits in the OpenAPI ranges.

Starlette answers a method no route of a path has with the ``Allow`` of the *first* route of that path
(``OPTIONS /api/v1/jobs``: ``Allow: POST``, GET missing), and a static path that a parametrised one also matches
(``PATCH /api/v1/jobs/export.csv``, matched by ``PATCH /jobs/{job_id}``) reached the parametrised route's
validation (422). :class:`AllowedMethods` answers both from every route of the path, a static path's own routes
first, as RFC 9110 §9.3.7 and §15.5.6 ask. CORS preflights (an ``Origin`` with ``Access-Control-Request-Method``)
are answered before it, by the CORS middleware.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from fastapi import FastAPI
from fastapi.openapi.utils import get_openapi
from fastapi.routing import iter_route_contexts
from starlette.routing import BaseRoute, Match
from starlette.types import ASGIApp, Receive, Scope, Send

from cspr.jobs.api.errors import err
from cspr.jobs.schemas import ErrorResponse
from cspr.settings import Settings


def allowed_methods(routes: list[BaseRoute], scope: Scope) -> set[str]:
    """The methods the app serves at the request's path (HTTP routes only): those of the routes written
    without parameters if one matches the path (a static path is its own resource), else of all that match.
    ``routes``: the app's, included routers flattened (FastAPI keeps an included router as one route)."""
    static: set[str] = set()
    dynamic: set[str] = set()
    for route in iter_route_contexts(routes):
        match, _ = route.matches(scope)
        methods = getattr(route, "methods", None)
        if match == Match.NONE or not methods:
            continue
        (dynamic if "{" in getattr(route, "path", "{") else static).update(methods)
    return static or dynamic


class AllowedMethods:
    """ASGI middleware: ``OPTIONS`` answers 204 with the path's ``Allow``; a method the path does not serve
    answers 405 (an ErrorResponse) with that ``Allow``; a path no route serves goes on to the router (404)."""

    #: Paths whose methods are remembered (matching every route costs about 0.1 ms a request; a job's own
    #: paths are many, so the memory is forgotten whole when it is full).
    CACHE_PATHS = 4096

    def __init__(self, app: ASGIApp, fastapi_app: FastAPI) -> None:
        self.app = app
        self.fastapi_app = fastapi_app
        self._allowed: dict[str, frozenset[str]] = {}

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        # the routes are fixed once the app serves, and a route's match depends on the path alone
        allowed = self._allowed.get(scope["path"])
        if allowed is None:
            if len(self._allowed) >= self.CACHE_PATHS:
                self._allowed.clear()
            allowed = frozenset(allowed_methods(self.fastapi_app.router.routes, scope))
            self._allowed[scope["path"]] = allowed
        method = scope["method"]
        if not allowed or (method in allowed and method != "OPTIONS"):
            await self.app(scope, receive, send)
            return
        allow = ", ".join(sorted(allowed | {"OPTIONS"}))
        if method == "OPTIONS":
            await _answer(send, 204, b"", allow)
            return
        body = ErrorResponse(
            message=f"method {method} not allowed here",
            errors=[err("method_not_allowed", f"{method} is not a method of this path", f"use one of: {allow}")],
        ).model_dump_json()
        await _answer(send, 405, body.encode(), allow)


async def _answer(send: Send, status: int, body: bytes, allow: str) -> None:
    headers = [(b"allow", allow.encode())]
    if body:
        headers += [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())]
    await send({"type": "http.response.start", "status": status, "headers": headers})
    await send({"type": "http.response.body", "body": body})


def pose_ranges(settings: Settings, tilt: bool = True) -> dict[str, tuple[float, float]]:
    """The ranges a job's pick and place poses may take: the planning model's pose limits (x, y, z in m; rx, ry,
    rz in degrees), with ``tilt`` rx and ry within the tilt limit (CSPR_API_MAX_TILT_DEG)."""
    from cspr.jobs.capability import planning_robot

    robot = planning_robot(settings.api_robot_model)
    lo = [*robot.pose_min[:3], *np.degrees(robot.pose_min[3:])]
    hi = [*robot.pose_max[:3], *np.degrees(robot.pose_max[3:])]
    out = {}
    for k, name in enumerate(("x", "y", "z", "rx", "ry", "rz")):
        a, b = float(lo[k]), float(hi[k])
        if k >= 3:  # the schema's ±180 deg is the angle's own range: a limit of pi rad rounds just past it
            cap = settings.api_max_tilt_deg if tilt and name in ("rx", "ry") else 180.0
            a, b = max(a, -cap), min(b, cap)
        out[name] = (a, b)
    return out


def publish_limits(app: FastAPI, settings: Settings) -> None:
    """Write the robot's real pose ranges into the OpenAPI document (the pose schemas and the workspace query),
    so that a schema-valid pose is one the robot's limits allow; the models' own bounds stay loose sanity bounds."""
    ranges = pose_ranges(settings)
    grid_ranges = pose_ranges(settings, tilt=False)  # the workspace endpoint takes any orientation in the limits

    def openapi() -> dict[str, Any]:
        if app.openapi_schema:
            return app.openapi_schema
        doc = get_openapi(
            title=app.title, version=app.version, description=app.description, routes=app.routes, tags=app.openapi_tags
        )
        for name, schema in doc.get("components", {}).get("schemas", {}).items():
            if name.split("-")[0] == "PoseDeg":
                for axis, (a, b) in ranges.items():
                    prop = schema["properties"][axis]
                    prop["minimum"], prop["maximum"] = a, b
        for path, item in doc.get("paths", {}).items():
            if path.endswith("/workspace"):
                for p in item["get"]["parameters"]:
                    if p["name"] in ("z", "rx", "ry", "rz"):
                        p["schema"]["minimum"], p["schema"]["maximum"] = grid_ranges[p["name"]]
        app.openapi_schema = doc
        return doc

    app.openapi = openapi  # type: ignore[method-assign]
