"""``/api/v1/robots/{robot_id}/stream``: the live telemetry and events over a WebSocket."""

from __future__ import annotations

import contextlib
import logging

from fastapi import APIRouter, WebSocket, WebSocketDisconnect

from cspr.jobs.api import API
from cspr.jobs.security import PERMISSIONS, origin_allowed, parse_origins
from cspr.jobs.service import Service

log = logging.getLogger(__name__)

router = APIRouter(prefix=API)


@router.websocket("/robots/{robot_id}/stream")
async def stream(websocket: WebSocket, robot_id: str, token: str | None = None) -> None:
    """Telemetry (coalesced to CSPR_API_STREAM_HZ) and events. Auth: ?token=... or Authorization header, the
    read permission. A handshake with an Origin header not allowed by CORS (CSPR_API_CONSOLE_ORIGIN) is refused
    and logged; one without Origin (not a browser) is judged by its token alone."""
    from cspr.jobs.stream import relay

    svc: Service = websocket.app.state.svc
    # browsers do not apply CORS to WebSockets, but always send Origin: only the origins CORS allows may connect
    origin = websocket.headers.get("origin")
    if not origin_allowed(origin, parse_origins(svc.settings.api_console_origin)):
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
