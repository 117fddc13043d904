"""API tokens, roles and what each role may do, the stream's Origin rule, and the write rate limit.

Tokens are ``cspr_`` + 32 random bytes (``secrets.token_urlsafe``), shown once at creation; only their SHA-256 is
stored. Requests carry ``Authorization: Bearer <token>``; without one a request gets ``CSPR_API_ANONYMOUS_ROLE``
("none": 401).

Roles: :data:`PERMISSIONS` is the one table of who may do what; the API checks it (``cspr.jobs.app``) and writes it
into the OpenAPI descriptions. Each role may do all that the roles before it in :data:`ROLES` may:

- ``viewer``: read (jobs, queues, robots, capability, workspace, the live stream);
- ``integrator`` (a plant system driving the robot through the REST API): read, every job and queue operation, and
  the robot stop commands pause, abort and estop;
- ``operator`` (a human at the console): all of that, the commands that restart motion after a stop (resume,
  reset, home), requeueing a failed or interrupted job and acknowledging the hold such a job puts on its
  robot's queue. Restarting a machine after a stop is a deliberate
  human action at the machine, as industrial robot safety practice requires, so a plant system may stop the
  robot but not restart it.

Tokens are managed only with ``cspr token``, which needs access to the database, never through the API.
"""

from __future__ import annotations

import hashlib
import secrets
import threading
import time
from dataclasses import dataclass

from sqlalchemy import select

from cspr.bus import contract
from cspr.jobs.db import Database
from cspr.jobs.models import ApiToken, utcnow

ROLES = ("viewer", "integrator", "operator")  # each may do all that the ones before it may
TOKEN_PREFIX = "cspr_"


@dataclass(frozen=True)
class Permission:
    """A group of API operations, the roles allowed them and whether they count against the write rate limit."""

    roles: tuple[str, ...]  # lowest first
    covers: str  # what it allows, for error messages and the OpenAPI descriptions
    rate_limited: bool

    @property
    def lowest(self) -> str:
        """The lowest role allowed."""
        return self.roles[0]


#: Who may do what: the API's only role check.
PERMISSIONS: dict[str, Permission] = {
    "read": Permission(
        ("viewer", "integrator", "operator"),
        "read jobs, queues, robots, capability and workspace, and open the live stream",
        rate_limited=False,
    ),
    "jobs": Permission(
        ("integrator", "operator"),
        "submit, cancel, remove, reprioritise and move jobs to the front",
        rate_limited=True,
    ),
    "queue": Permission(
        ("integrator", "operator"),
        "pause or resume dispatching, switch auto-advance and advance a queue",
        rate_limited=True,
    ),
    "requeue": Permission(
        ("operator",),
        "requeue a failed or interrupted job, to run again from its first motion, and acknowledge the hold it put "
        "on its robot's queue, after checking the robot",
        rate_limited=True,
    ),
    "robot_stop": Permission(
        ("integrator", "operator"),
        "stop the robot with pause, abort or estop, never rate-limited",
        rate_limited=False,
    ),
    "robot_restart": Permission(
        ("operator",),
        "restart the robot's motion after a stop with resume, reset or home, a deliberate human action at the machine",
        rate_limited=True,
    ),
}

#: The robot commands the API relays (``POST /robots/{id}/commands/{verb}``): the bus contract's verbs but the two
#: that run jobs (load, start: the scheduler's alone). The one list: the route's verb type, the capability's
#: ``robot_commands`` and :data:`ROBOT_COMMANDS` come from it.
ROBOT_COMMAND_VERBS: tuple[str, ...] = getattr(
    contract, "ROBOT_COMMAND_VERBS", tuple(v for v in contract.VERBS if v not in ("load", "start"))
)
#: The commands that stop motion (any role that may run jobs may send them, never rate-limited).
STOP_VERBS: tuple[str, ...] = getattr(contract, "STOP_VERBS", ("pause", "abort", "estop"))

#: The permission each robot command needs: a stop command robot_stop, the others (restarting motion) robot_restart.
ROBOT_COMMANDS: dict[str, str] = {v: "robot_stop" if v in STOP_VERBS else "robot_restart" for v in ROBOT_COMMAND_VERBS}

assert all(r in ROLES for p in PERMISSIONS.values() for r in p.roles)
assert set(ROBOT_COMMANDS.values()) <= set(PERMISSIONS)
assert set(STOP_VERBS) <= set(ROBOT_COMMAND_VERBS)


def roles_doc(*permissions: str) -> str:
    """One line per permission for an OpenAPI description: the roles allowed and what it covers."""
    return "\n\n".join(f"**Roles:** {', '.join(PERMISSIONS[k].roles)} ({PERMISSIONS[k].covers})." for k in permissions)


def roles_table() -> str:
    """The roles and what each may do, as a Markdown table (for the API's description)."""
    rows = ["| role | may |", "|---|---|"]
    for role in ROLES:
        rows.append(f"| {role} | " + "; ".join(p.covers for p in PERMISSIONS.values() if role in p.roles) + " |")
    return "\n".join(rows)


@dataclass(frozen=True)
class Principal:
    """Who is calling: the token's name and role (``anonymous`` without a token)."""

    name: str
    role: str
    key: str  # rate-limit key

    def may(self, permission: str) -> bool:
        """True if this principal's role has ``permission`` (a key of :data:`PERMISSIONS`)."""
        return self.role in PERMISSIONS[permission].roles


def hash_token(token: str) -> str:
    """SHA-256 hex digest of a token (what the database stores)."""
    return hashlib.sha256(token.encode("utf-8")).hexdigest()


def create_token(db: Database, role: str, name: str = "") -> str:
    """Create a token with a role; returns the token itself (it cannot be recovered later)."""
    if role not in ROLES:
        raise ValueError(f"unknown role {role!r}; expected one of {', '.join(ROLES)}")
    token = TOKEN_PREFIX + secrets.token_urlsafe(32)
    with db.session() as s:
        s.add(ApiToken(name=name or role, role=role, token_sha256=hash_token(token), prefix=token[:10]))
        s.commit()
    return token


def revoke_token(db: Database, prefix: str) -> int:
    """Revoke the tokens starting with prefix (at least 10 characters); returns how many."""
    if len(prefix) < 10:
        raise ValueError("give at least the first 10 characters of the token")
    with db.session() as s:
        rows = s.scalars(select(ApiToken).where(ApiToken.prefix == prefix[:10], ApiToken.revoked_at.is_(None))).all()
        for row in rows:
            row.revoked_at = utcnow()
        s.commit()
        return len(rows)


def list_tokens(db: Database) -> list[dict]:
    """Tokens without their secret: id, name, role, prefix, created_at, revoked_at."""
    with db.session() as s:
        return [
            {
                "id": t.id,
                "name": t.name,
                "role": t.role,
                "prefix": t.prefix,
                "created": str(t.created_at),
                "revoked": str(t.revoked_at) if t.revoked_at else "",
            }
            for t in s.scalars(select(ApiToken).order_by(ApiToken.id))
        ]


class TokenCache:
    """Looks tokens up by hash (cached for ``ttl_s`` so a request costs no database round trip)."""

    def __init__(self, db: Database, ttl_s: float = 5.0) -> None:
        self.db = db
        self.ttl_s = ttl_s
        self._cache: dict[str, tuple[float, Principal | None]] = {}
        self._lock = threading.Lock()

    def lookup(self, token: str) -> Principal | None:
        """The principal of a token, or None if unknown or revoked."""
        digest = hash_token(token)
        now = time.monotonic()
        with self._lock:
            hit = self._cache.get(digest)
            if hit and now - hit[0] < self.ttl_s:
                return hit[1]
        with self.db.read_session() as s:
            row = s.scalar(select(ApiToken).where(ApiToken.token_sha256 == digest, ApiToken.revoked_at.is_(None)))
            principal = Principal(name=row.name, role=row.role, key=f"token:{row.id}") if row else None
        with self._lock:
            if len(self._cache) > 10000:
                self._cache.clear()
            self._cache[digest] = (now, principal)
        return principal


class RateLimiter:
    """Token bucket per key: ``rate`` writes per second sustained, ``burst`` at once."""

    def __init__(self, rate: float, burst: int) -> None:
        self.rate = rate
        self.burst = float(burst)
        self._buckets: dict[str, tuple[float, float]] = {}
        self._lock = threading.Lock()

    def allow(self, key: str) -> tuple[bool, float]:
        """Take one token from key's bucket: (allowed, seconds until the next token if not)."""
        now = time.monotonic()
        with self._lock:
            level, last = self._buckets.get(key, (self.burst, now))
            level = min(self.burst, level + (now - last) * self.rate)
            if level >= 1.0:
                self._buckets[key] = (level - 1.0, now)
                return True, 0.0
            self._buckets[key] = (level, now)
            return False, (1.0 - level) / self.rate


def parse_origins(text: str) -> list[str]:
    """The browser origins a comma-separated setting allows (``CSPR_API_CONSOLE_ORIGIN``): the CORS middleware's
    ``allow_origins`` and the stream's Origin rule."""
    return [o.strip() for o in text.split(",") if o.strip()]


def origin_allowed(origin: str | None, allowed: list[str]) -> bool:
    """The stream's Origin rule. Browsers do not apply CORS to WebSockets, but they always send ``Origin`` on one:
    a handshake with an Origin is allowed only from the origins CORS allows (compared exactly, ``*`` allows any, as
    Starlette's CORS middleware does). A handshake without one (not a browser: a script, a plant system) passes
    here, and the token rules still apply."""
    return origin is None or "*" in allowed or origin in allowed
