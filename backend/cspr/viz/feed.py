"""The viewer's side of the bus: robots by liveliness, their latest telemetry, their events, e-stop.

Zenoh's callbacks run on its threads and take the GIL, so they only store: the telemetry callback keeps the raw
payload of the newest sample per robot (one reference swap, no decode), and the render loop decodes the latest one
when it draws. Whatever the telemetry rate (200 Hz from ``cspr core``, or a burst), the view is never more than one
message behind and no queue builds up: that is the coalescing. Events are rare and are decoded in their callback.

The feed needs the bus only (never the job service): ``cspr/*/alive`` (liveliness, with history), ``cspr/*/telemetry``,
``cspr/*/events`` and the ``state`` and ``cmd/estop`` queryables of docs/bus.md.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field

import zenoh

from cspr.bus import contract
from cspr.bus.zenoh_config import QUERY_OPTIONS, BusConfig, open_session

log = logging.getLogger(__name__)

__all__ = ["BusFeed", "RobotLink"]

#: Events kept per robot for the event list of the view.
EVENTS_KEPT = 8


@dataclass
class RobotLink:
    """What the feed knows about one robot (written by zenoh's threads under BusFeed's lock)."""

    robot_id: str
    alive: bool = False
    #: monotonic time of the last liveliness change [s]
    alive_since: float = 0.0
    #: raw payload of the newest telemetry sample (decoded by the consumer)
    latest: bytes | None = None
    #: telemetry samples received so far (the consumer compares it to know if something new arrived)
    received: int = 0
    #: monotonic receive time of the newest telemetry sample [s]
    received_at: float = 0.0
    events: deque = field(default_factory=lambda: deque(maxlen=EVENTS_KEPT))


class BusFeed:
    """One Zenoh session feeding the viewer. ``start()``, read with ``latest()``/``links()``, ``close()``.

    Args:
        bus: how to join the bus (a peer that listens nowhere and connects to the control services, by default).
        robot_ids: the robots to follow; empty: every robot whose liveliness token appears.
    """

    def __init__(self, bus: BusConfig, robot_ids: Sequence[str] = ()) -> None:
        self.bus = bus
        self.only = {contract.check_robot_id(r) for r in robot_ids}
        self._lock = threading.Lock()
        self._links: dict[str, RobotLink] = {rid: RobotLink(rid) for rid in sorted(self.only)}
        self.session: zenoh.Session | None = None
        self._entities: list = []
        self.changed = threading.Event()  # set on every liveliness change (the view redraws its status)

    # --- lifecycle --------------------------------------------------------------------------------------------
    def start(self) -> BusFeed:
        self.session = s = open_session(self.bus)
        self._entities.append(s.declare_subscriber("cspr/*/telemetry", self._on_telemetry))
        self._entities.append(s.declare_subscriber("cspr/*/events", self._on_event))
        self._entities.append(s.liveliness().declare_subscriber(contract.KEY_ALIVE_ALL, self._on_alive, history=True))
        return self

    def close(self) -> None:
        for ent in self._entities:
            try:
                ent.undeclare()
            except Exception:  # the session may be closing already
                log.debug("entity already undeclared")
        self._entities.clear()
        if self.session is not None:
            self.session.close()
            self.session = None

    # --- zenoh callbacks: store and return -------------------------------------------------------------------------
    def _link(self, key: object) -> RobotLink | None:
        try:
            rid = contract.parse_key(str(key))[0]
        except ValueError:
            return None
        if self.only and rid not in self.only:
            return None
        link = self._links.get(rid)
        if link is None:
            link = self._links[rid] = RobotLink(rid)
        return link

    def _on_telemetry(self, sample: zenoh.Sample) -> None:
        payload = sample.payload.to_bytes()
        now = time.monotonic()
        with self._lock:
            link = self._link(sample.key_expr)
            if link is not None:
                link.latest = payload
                link.received += 1
                link.received_at = now

    def _on_event(self, sample: zenoh.Sample) -> None:
        try:
            msg = contract.decode(sample.payload.to_bytes())
        except contract.ContractError as exc:
            log.warning("undecodable event on %s: %s", sample.key_expr, exc)
            return
        with self._lock:
            link = self._link(sample.key_expr)
            if link is not None:
                link.events.append(msg)

    def _on_alive(self, sample: zenoh.Sample) -> None:
        alive = sample.kind == zenoh.SampleKind.PUT
        with self._lock:
            link = self._link(sample.key_expr)
            if link is None:
                return
            link.alive = alive
            link.alive_since = time.monotonic()
        log.info("robot %s %s", link.robot_id, "is alive" if alive else "went offline (liveliness lost)")
        self.changed.set()

    # --- readers -------------------------------------------------------------------------------------------------
    def robot_ids(self) -> list[str]:
        """The robots followed: the requested ones, or every one seen so far (alive or not)."""
        with self._lock:
            return sorted(self._links)

    def link(self, robot_id: str) -> RobotLink | None:
        """A copy of the robot's record (None if never seen)."""
        with self._lock:
            link = self._links.get(robot_id)
            if link is None:
                return None
            return RobotLink(
                link.robot_id,
                link.alive,
                link.alive_since,
                link.latest,
                link.received,
                link.received_at,
                deque(link.events, maxlen=EVENTS_KEPT),
            )

    def latest(self, robot_id: str) -> tuple[int, dict | None]:
        """(samples received, the newest telemetry decoded or None)."""
        with self._lock:
            link = self._links.get(robot_id)
            if link is None or link.latest is None:
                return 0, None
            received, payload = link.received, link.latest
        try:
            return received, contract.decode(payload)
        except contract.ContractError as exc:
            log.warning("undecodable telemetry of %s: %s", robot_id, exc)
            return received, None

    # --- queries -------------------------------------------------------------------------------------------------
    def _get(self, key: str, payload: bytes | None, timeout: float) -> dict | None:
        if self.session is None:
            return None
        kwargs: dict = {"timeout": timeout, **QUERY_OPTIONS}
        if payload is not None:
            kwargs["payload"] = payload
        for reply in self.session.get(key, **kwargs):
            if reply.ok is not None:
                try:
                    return contract.decode(reply.ok.payload.to_bytes())
                except contract.ContractError as exc:
                    log.warning("undecodable reply on %s: %s", key, exc)
        return None

    def state(self, robot_id: str, timeout: float = 1.0) -> dict | None:
        """The robot's state message, or None when it does not answer within timeout."""
        return self._get(contract.key_state(robot_id), None, timeout)

    def estop(self, robot_id: str, timeout: float = 1.0) -> dict | None:
        """Send the e-stop command straight to the robot's ``cmd/estop`` queryable; returns its reply (None: no
        reply within timeout, the robot is unreachable)."""
        body = contract.make_command("estop", robot_id=robot_id, request_id=f"viz-{time.time_ns()}")
        reply = self._get(contract.key_cmd(robot_id, "estop"), contract.encode(body), timeout)
        log.warning("e-stop of %s from the viewer: %s", robot_id, reply if reply is not None else "no reply")
        return reply
