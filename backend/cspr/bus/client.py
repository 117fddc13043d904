"""A small client of the cspr bus: list robots, query state, send commands, watch telemetry and events.

Used by integrators from Python and by ``cspr bus`` on the command line; any Zenoh client in any language can do
the same with the key expressions and JSON messages of docs/bus.md.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Callable

import zenoh

from cspr.bus import contract
from cspr.bus.zenoh_config import QUERY_OPTIONS, BusConfig, open_session

log = logging.getLogger(__name__)


class BusClient:
    """One Zenoh session speaking the cspr bus contract."""

    def __init__(self, bus: BusConfig) -> None:
        self.bus = bus
        self.session = open_session(bus)
        self._subs: list = []

    def close(self) -> None:
        """Undeclare subscriptions and close the session."""
        for sub in self._subs:
            try:
                sub.undeclare()
            except Exception:
                log.debug("subscriber already gone")
        self.session.close()

    def __enter__(self) -> BusClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def robots(self, timeout: float = 1.0) -> list[str]:
        """Robot ids whose control service is alive (liveliness tokens)."""
        ids = set()
        for reply in self.session.liveliness().get(contract.KEY_ALIVE_ALL, timeout=timeout):
            if reply.ok:
                ids.add(contract.parse_key(str(reply.ok.key_expr))[0])
        return sorted(ids)

    def _query(self, key: str, payload: bytes | None, timeout: float) -> dict:
        for reply in self.session.get(key, payload=payload, timeout=timeout, **QUERY_OPTIONS):
            if reply.ok:
                return contract.decode(reply.ok.payload.to_bytes())
        raise TimeoutError(f"no reply on {key} within {timeout:g} s (is the control service running?)")

    def state(self, robot_id: str, timeout: float = 2.0) -> dict:
        """The robot's state message (mode, valid commands, job progress, faults)."""
        return self._query(contract.key_state(contract.check_robot_id(robot_id)), None, timeout)

    def command(self, robot_id: str, verb: str, body: dict | None = None, timeout: float = 3.0) -> dict:
        """Send a command; returns the reply (accepted, or rejected with the reason and the mode)."""
        key = contract.key_cmd(contract.check_robot_id(robot_id), verb)
        return self._query(key, contract.encode(body or {}), timeout)

    def subscribe(self, robot_id: str, what: str, callback: Callable[[dict], None]) -> None:
        """Call callback(message) for each telemetry ("telemetry") or event ("events") message."""
        key = contract.key_telemetry(robot_id) if what == "telemetry" else contract.key_events(robot_id)

        def on_sample(sample: zenoh.Sample) -> None:
            try:
                callback(contract.decode(sample.payload.to_bytes()))
            except contract.ContractError as exc:
                log.warning("undecodable message on %s: %s", key, exc)

        self._subs.append(self.session.declare_subscriber(key, on_sample))


def format_message(msg: dict) -> str:
    """Pretty JSON for the terminal."""
    return json.dumps(msg, indent=2, sort_keys=False)
