"""Zenoh session set-up of cspr: explicit endpoints, no multicast scouting, fast reconnection.

Default: a peer listening on ``tcp/127.0.0.1:7447`` only (nothing listens on other interfaces unless configured),
no scouting (multicast and gossip off), so processes on one host find each other by explicit endpoints. Plants
with several hosts run a ``zenohd`` router (deploy/zenohd.json5) and the services in client mode connecting to it.

Precedence of the settings: arguments (the CLI's ``--mode/--listen/--connect``) > the Settings object
(:class:`cspr.settings.Settings` fields ``zenoh_mode``, ``zenoh_listen``, ``zenoh_connect``: comma-separated
endpoints, an empty value meaning none; ``zenoh_multicast``; from the variables ``CSPR_ZENOH_*``) > defaults. This
module reads no environment itself. See docs/bus.md.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass

import zenoh

from cspr.settings import Settings, get_settings

__all__ = [
    "DEFAULT_LISTEN",
    "MODES",
    "QUERY_OPTIONS",
    "SEND_OPTIONS",
    "BusConfig",
    "BusError",
    "check_endpoint",
    "open_session",
]

#: Options of a get on a command or state key. One queryable answers each, so consolidation NONE hands its reply
#: over as it arrives: Zenoh's default (latest per key) holds the replies until the query's final message, which
#: costs a command ~0.3 ms at p50 on loopback (docs/benchmarks.md). Express: sent at once, not held for a batch.
QUERY_OPTIONS: dict = {"consolidation": zenoh.ConsolidationMode.NONE, "express": True}
#: Options of what the control service sends (replies, telemetry, events): express, not held for a batch.
SEND_OPTIONS: dict = {"express": True}
#: Session modes cspr runs in (a router is zenohd's job).
MODES = ("peer", "client")
#: Where a peer listens by default: loopback only.
DEFAULT_LISTEN: tuple[str, ...] = ("tcp/127.0.0.1:7447",)
#: Reconnection back-off (the zenoh default backs off to seconds).
RETRY_PERIOD_INIT_MS = 100
RETRY_PERIOD_MAX_MS = 500

_ENDPOINT = re.compile(
    r"(?P<proto>tcp|udp)/(?P<host>\[[0-9A-Fa-f:.]+(?:%[A-Za-z0-9_.-]+)?\]|[A-Za-z0-9](?:[A-Za-z0-9.-]*[A-Za-z0-9])?)"
    r":(?P<port>[0-9]{1,5})"
)


class BusError(RuntimeError):
    """The Zenoh session could not be opened (the message says which configuration and why)."""


def check_endpoint(endpoint: str, role: str = "endpoint") -> str:
    """Return endpoint if it looks like ``tcp/HOST:PORT`` or ``udp/HOST:PORT`` (HOST a name, an IPv4 address or
    a bracketed IPv6 address; PORT 0-65535, 0 only to listen), else raise ValueError naming it."""
    match = _ENDPOINT.fullmatch(endpoint) if isinstance(endpoint, str) else None
    if match is None:
        raise ValueError(f"invalid {role} {endpoint!r}: expected tcp/HOST:PORT or udp/HOST:PORT")
    port = int(match["port"])
    if port > 65535 or (port == 0 and role != "listen endpoint"):
        raise ValueError(f"invalid {role} {endpoint!r}: port {port} out of range")
    return endpoint


def _split(value: str) -> tuple[str, ...]:
    return tuple(part.strip() for part in value.split(",") if part.strip())


@dataclass(frozen=True)
class BusConfig:
    """How a cspr process joins the bus.

    Attributes:
        mode: ``"peer"`` (default: direct links to the endpoints) or ``"client"`` (through a zenohd router).
        listen: endpoints to listen on (peer only; a client never listens). Default loopback 7447.
        connect: endpoints to connect to (other peers, or the router for a client; a client needs one).
        multicast: enable multicast scouting (off: endpoints are explicit).
        connect_timeout_ms: how long a client waits for its router when opening the session.
        intake_hz: (key expression, largest rate [Hz]) pairs: the session takes in at most that many samples a
            second on each key (Zenoh's ingress downsampling: the rest is dropped before Python sees it). A rule per
            key: one rule's budget is shared by every key it matches.
    """

    mode: str = "peer"
    listen: tuple[str, ...] = DEFAULT_LISTEN
    connect: tuple[str, ...] = ()
    multicast: bool = False
    connect_timeout_ms: int = 10_000
    intake_hz: tuple[tuple[str, float], ...] = ()

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"invalid Zenoh mode {self.mode!r}: expected one of {', '.join(MODES)}")
        for name in ("listen", "connect"):
            value = getattr(self, name)
            if isinstance(value, str):
                raise ValueError(f"{name}: expected a sequence of endpoints, got the string {value!r}")
            object.__setattr__(self, name, tuple(value))
        object.__setattr__(self, "intake_hz", tuple((str(k), float(hz)) for k, hz in self.intake_hz))
        for key, hz in self.intake_hz:
            if not (hz > 0.0 and math.isfinite(hz)):
                raise ValueError(f"intake rate of {key}: expected a rate > 0 Hz, got {hz}")
        if self.mode == "client":
            if self.listen == DEFAULT_LISTEN:
                object.__setattr__(self, "listen", ())
            if self.listen:
                raise ValueError(f"client mode does not listen: drop the listen endpoints {list(self.listen)}")
            if not self.connect:
                raise ValueError("client mode needs a router to connect to (--connect tcp/ROUTER:7447)")
        for ep in self.listen:
            check_endpoint(ep, "listen endpoint")
        for ep in self.connect:
            check_endpoint(ep, "connect endpoint")
        if not isinstance(self.connect_timeout_ms, int) or self.connect_timeout_ms < 0:
            raise ValueError(f"connect_timeout_ms: {self.connect_timeout_ms!r} must be an integer >= 0")

    @classmethod
    def from_settings(
        cls,
        settings: Settings | None = None,
        *,
        listen: Sequence[str] | None = None,
        connect: Sequence[str] | None = None,
        mode: str | None = None,
        multicast: bool | None = None,
    ) -> BusConfig:
        """The configuration from arguments (not None: they win, e.g. the CLI's ``--listen``), else the settings
        (default :func:`cspr.settings.get_settings`: ``zenoh_listen``/``zenoh_connect`` comma-separated, empty =
        none, ``zenoh_listen`` unset = the default for the mode; ``zenoh_mode``; ``zenoh_multicast``), else the
        defaults. Raises ValueError for a bad value."""
        s = settings if settings is not None else get_settings()
        if mode is None:
            mode = s.zenoh_mode
        if listen is None and s.zenoh_listen is not None:
            listen = _split(s.zenoh_listen)
        if connect is None:
            connect = _split(s.zenoh_connect)
        if multicast is None:
            multicast = s.zenoh_multicast
        if listen is None:
            listen = () if mode == "client" else DEFAULT_LISTEN
        return cls(mode=mode, listen=tuple(listen), connect=tuple(connect), multicast=bool(multicast))

    def to_zenoh(self) -> zenoh.Config:
        """The zenoh.Config: mode, scouting off (multicast only if enabled, gossip never), listen endpoints always
        explicit (a client's: none), connect endpoints, reconnection every 100 ms backing off to 500 ms."""
        cfg = zenoh.Config()
        cfg.insert_json5("mode", json.dumps(self.mode))
        cfg.insert_json5("scouting/multicast/enabled", json.dumps(self.multicast))
        cfg.insert_json5("scouting/gossip/enabled", "false")
        cfg.insert_json5("listen/endpoints", json.dumps(list(self.listen) if self.mode == "peer" else []))
        cfg.insert_json5("connect/endpoints", json.dumps(list(self.connect)))
        retry = {"period_init_ms": RETRY_PERIOD_INIT_MS, "period_max_ms": RETRY_PERIOD_MAX_MS}
        cfg.insert_json5("connect/retry", json.dumps({**retry, "period_increase_factor": 2}))
        if self.mode == "client":
            cfg.insert_json5("connect/timeout_ms", str(self.connect_timeout_ms))
        if self.intake_hz:
            rules = [{"key_expr": key, "freq": hz} for key, hz in self.intake_hz]
            cfg.insert_json5("downsampling", json.dumps([{"messages": ["put"], "flows": ["ingress"], "rules": rules}]))
        return cfg

    def describe(self) -> dict:
        """A JSON-ready summary (the ``zenoh`` object of the state message, and for logs)."""
        return {
            "mode": self.mode,
            "listen": list(self.listen),
            "connect": list(self.connect),
            "multicast": self.multicast,
            **({"intake_hz": dict(self.intake_hz)} if self.intake_hz else {}),
        }


def open_session(cfg: BusConfig) -> zenoh.Session:
    """Open a Zenoh session with cfg; raise BusError naming the configuration and zenoh's reason (e.g. the listen
    port is taken, or a client's router did not answer within connect_timeout_ms)."""
    try:
        return zenoh.open(cfg.to_zenoh())
    except zenoh.ZError as exc:
        reason = str(exc).split(" at /", 1)[0]  # drop zenoh's Rust source location
        raise BusError(f"cannot open the Zenoh session {json.dumps(cfg.describe())}: {reason}") from exc
