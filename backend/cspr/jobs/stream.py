"""Telemetry and events for browsers: ``WS /api/v1/robots/{robot_id}/stream``.

The bus carries telemetry at 200 Hz; a browser draws at most a few tens of frames per second. The hub keeps the
latest telemetry message per robot and each WebSocket sends it at most ``CSPR_API_STREAM_HZ`` times per second
(20 by default, only when a newer one arrived), plus every event as it comes. Messages are JSON text frames:
``{"type": "telemetry", "data": <cspr.telemetry/1>}`` and ``{"type": "event", "data": <cspr.event/1>}``.

Each frame is encoded once, whatever the number of clients: an event when it arrives, a telemetry message when
the first client sends it (most of the 200 Hz messages are never sent, so never encoded); every client sends the
same text.
"""

from __future__ import annotations

import asyncio
import json
import logging
import threading
from collections.abc import Sequence

log = logging.getLogger(__name__)


class Hub:
    """Fan-out of one bus subscription per robot to any number of WebSocket clients."""

    def __init__(self, bus: object, robot_ids: Sequence[str]) -> None:
        self._latest: dict[str, dict] = {}
        # the latest telemetry's frame, encoded by the first client that sends it: robot -> (message, text)
        self._frames: dict[str, tuple[dict, str]] = {}
        self._lock = threading.Lock()
        self._clients: dict[str, set[tuple[asyncio.AbstractEventLoop, asyncio.Queue]]] = {r: set() for r in robot_ids}
        for rid in robot_ids:
            bus.subscribe(rid, "telemetry", lambda m, rid=rid: self._on_telemetry(rid, m))  # type: ignore[attr-defined]
            bus.subscribe(rid, "events", lambda m, rid=rid: self._on_event(rid, m))  # type: ignore[attr-defined]

    def _on_telemetry(self, robot_id: str, msg: dict) -> None:
        with self._lock:
            self._latest[robot_id] = msg

    def _on_event(self, robot_id: str, msg: dict) -> None:
        with self._lock:
            clients = list(self._clients.get(robot_id, ()))
        if not clients:
            return
        text = frame("event", msg)  # once for all the clients
        for loop, q in clients:
            try:
                loop.call_soon_threadsafe(q.put_nowait, text)
            except RuntimeError:  # loop closed
                pass

    def latest(self, robot_id: str) -> dict | None:
        """The newest telemetry message of a robot."""
        with self._lock:
            return self._latest.get(robot_id)

    def latest_frame(self, robot_id: str) -> tuple[object, str] | None:
        """The newest telemetry message's ``seq`` and its frame as text (encoded once, on the first call)."""
        with self._lock:
            msg = self._latest.get(robot_id)
            if msg is None:
                return None
            cached = self._frames.get(robot_id)
            if cached is not None and cached[0] is msg:
                return msg.get("seq"), cached[1]
        text = frame("telemetry", msg)  # outside the lock: the bus thread does not wait for the encoding
        with self._lock:
            self._frames[robot_id] = (msg, text)
        return msg.get("seq"), text

    def register(self, robot_id: str) -> tuple[asyncio.AbstractEventLoop, asyncio.Queue]:
        """A new client's event queue (call from the event loop)."""
        entry = (asyncio.get_running_loop(), asyncio.Queue(maxsize=1000))
        with self._lock:
            self._clients.setdefault(robot_id, set()).add(entry)
        return entry

    def unregister(self, robot_id: str, entry: tuple[asyncio.AbstractEventLoop, asyncio.Queue]) -> None:
        """Forget a client."""
        with self._lock:
            self._clients.get(robot_id, set()).discard(entry)


def frame(kind: str, data: dict) -> str:
    """A stream frame as text (the encoding Starlette's ``send_json`` uses)."""
    return json.dumps({"type": kind, "data": data}, separators=(",", ":"), ensure_ascii=False)


async def relay(websocket: object, hub: Hub, robot_id: str, hz: float) -> None:
    """Send coalesced telemetry and every event to one WebSocket until it closes.

    Telemetry goes out on a fixed clock (at most ``hz`` per second, only when newer), whatever the event rate;
    events go out as they come. A reader task watches the socket, so a client that leaves is released at once
    (and the server's shutdown does not wait for it)."""
    entry = hub.register(robot_id)
    _, q = entry
    period = 1.0 / hz
    last_seq = None
    loop = asyncio.get_running_loop()
    next_tel = loop.time()

    async def read_until_closed() -> None:
        while True:
            msg = await websocket.receive()  # type: ignore[attr-defined]
            if msg.get("type") == "websocket.disconnect":
                return

    reader = asyncio.ensure_future(read_until_closed())
    getter: asyncio.Future | None = None  # the wait for the next event, kept across telemetry ticks
    try:
        while not reader.done():
            timeout = max(0.0, next_tel - loop.time())
            if getter is None:
                getter = asyncio.ensure_future(q.get())
            done, _ = await asyncio.wait({getter, reader}, timeout=timeout, return_when=asyncio.FIRST_COMPLETED)
            if getter in done:
                await websocket.send_text(getter.result())  # type: ignore[attr-defined]
                getter = None
            if reader.done():
                break
            now = loop.time()
            if now >= next_tel:
                # on a fixed clock: a tick a little late does not push the next ones back (the rate stays hz on a
                # busy event loop); one more than a period late starts the clock again (no burst to catch up)
                next_tel = next_tel + period if now - next_tel < period else now + period
                tel = hub.latest_frame(robot_id)
                if tel is not None and tel[0] != last_seq:
                    last_seq = tel[0]
                    await websocket.send_text(tel[1])  # type: ignore[attr-defined]
    finally:
        reader.cancel()
        if getter is not None:
            getter.cancel()
        hub.unregister(robot_id, entry)
