"""``cspr api`` and ``cspr token``: wire into cspr.cli with ``add_api_parsers(sub)`` (they set ``func``)."""

from __future__ import annotations

import argparse
import logging
import os
import sys
from typing import Any

from cspr.settings import Settings, get_settings

log = logging.getLogger(__name__)

#: The interpreter's thread switch interval in the job service [s] (Python's default: 0.005).
SWITCH_INTERVAL_S = 0.001


#: The command-line flags of ``cspr api`` and the settings they override.
_FLAGS = (
    ("host", "api_host"),
    ("port", "api_port"),
    ("robots", "api_robots"),
    ("connect", "api_zenoh_connect"),
    ("database_url", "database_url"),
    ("workers", "api_workers"),
)


def _overrides(args: argparse.Namespace) -> dict[str, Any]:
    return {field: getattr(args, name) for name, field in _FLAGS if getattr(args, name, None) is not None}


def _settings(args: argparse.Namespace) -> Settings:
    return get_settings().model_copy(update=_overrides(args))


def _run_workers(settings: Settings, overrides: dict[str, Any]) -> None:
    """``settings.api_workers`` uvicorn worker processes on one socket, each running
    :func:`cspr.jobs.app.create_worker_app`. A worker is a fresh interpreter that reads its settings as this
    process did: the command-line overrides are handed to it as their ``CSPR_*`` variables."""
    import uvicorn

    for field, value in overrides.items():
        os.environ[f"CSPR_{field.upper()}"] = str(value)
    log.info(
        "job service on http://%s:%d in %d worker processes (OpenAPI at /openapi.json)",
        settings.api_host,
        settings.api_port,
        settings.api_workers,
    )
    uvicorn.run(
        "cspr.jobs.app:create_worker_app", factory=True, workers=settings.api_workers, **_uvicorn_options(settings)
    )


def cmd_api(args: argparse.Namespace) -> int:
    """Run the job service (FastAPI under uvicorn) until SIGINT / SIGTERM."""
    import uvicorn

    from cspr.jobs.app import create_app

    settings = _settings(args)
    if settings.api_workers > 1:
        _run_workers(settings, _overrides(args))
        return 0
    # Hand the interpreter over every 1 ms instead of 5: a thread rendering a heavy read then keeps the event loop,
    # where the robot commands are served, waiting at most about that long at each step of a command.
    sys.setswitchinterval(SWITCH_INTERVAL_S)
    app = create_app(settings)
    log.info("job service on http://%s:%d (OpenAPI at /openapi.json)", settings.api_host, settings.api_port)
    uvicorn.run(app, **_uvicorn_options(settings))
    return 0


def _uvicorn_options(settings: Settings) -> dict[str, object]:
    """uvicorn's options from the settings, the same for one process and for workers."""
    return {
        "host": settings.api_host,
        "port": settings.api_port,
        "log_level": settings.log_level.lower(),
        "proxy_headers": False,
        "server_header": False,
        "access_log": settings.api_access_log,
    }


def cmd_token(args: argparse.Namespace) -> int:
    """Create, list or revoke API tokens in the job database."""
    from cspr.jobs.db import Database, database_url
    from cspr.jobs.security import create_token, list_tokens, revoke_token

    db = Database(database_url(_settings(args)))
    try:
        if args.action == "create":
            token = create_token(db, args.role, args.name or "")
            print(token)
            log.info("token created (role %s); it is shown once, store it now", args.role)
            return 0
        if args.action == "list":
            for t in list_tokens(db):
                state = f"revoked {t['revoked']}" if t["revoked"] else "active"
                print(f"{t['id']}\t{t['prefix']}...\t{t['role']}\t{t['name']}\t{t['created']}\t{state}")
            return 0
        if args.action == "revoke":
            n = revoke_token(db, args.prefix)
            print(f"{n} token(s) revoked")
            return 0 if n else 2
    finally:
        db.close()
    return 1


def add_api_parsers(sub: Any) -> None:
    """Add the ``api`` and ``token`` subcommands to the ``cspr`` parser's subparsers."""
    api = sub.add_parser(
        "api",
        help="run the job service (REST API + WebSocket) that validates, queues and dispatches jobs",
        description="The job service: REST API under /api/v1 (OpenAPI at /openapi.json, docs at /docs), persistent "
        "queue (SQLite in CSPR_DATA_DIR or CSPR_DATABASE_URL), dispatch over the Zenoh bus. Binds 127.0.0.1 by "
        "default.",
    )
    api.add_argument("--host", default=None, help="address to bind (default CSPR_API_HOST or 127.0.0.1)")
    api.add_argument("--port", type=int, default=None, help="port (default CSPR_API_PORT or 8000)")
    api.add_argument("--robots", default=None, help="robot ids, comma-separated (default CSPR_API_ROBOTS)")
    api.add_argument(
        "--connect", default=None, help="Zenoh endpoints of the control services (default CSPR_API_ZENOH_CONNECT)"
    )
    api.add_argument("--database-url", default=None, help="SQLAlchemy URL (default CSPR_DATABASE_URL or SQLite)")
    api.add_argument(
        "--workers", type=int, default=None, help="worker processes on the one port (default CSPR_API_WORKERS or 1)"
    )
    api.set_defaults(func=cmd_api)

    tok = sub.add_parser("token", help="API tokens of the job service: create (printed once), list, revoke")
    tsub = tok.add_subparsers(dest="action", required=True)
    create = tsub.add_parser("create", help="create a token and print it (only its hash is stored)")
    create.add_argument("--role", required=True, choices=["viewer", "operator", "integrator"])
    create.add_argument("--name", default=None, help="a label (who or what uses it)")
    lst = tsub.add_parser("list", help="list tokens (prefix, role, name; never the secret)")
    revoke = tsub.add_parser("revoke", help="revoke a token by its first 10+ characters")
    revoke.add_argument("prefix")
    url_help = "SQLAlchemy URL (default CSPR_DATABASE_URL or SQLite)"
    tok.add_argument("--database-url", default=None, help=url_help)
    # on the subcommands too, without a default of their own, so that `token --database-url X create` is kept
    for p in (create, lst, revoke):
        p.add_argument("--database-url", default=argparse.SUPPRESS, help=url_help)
    tok.set_defaults(func=cmd_token)
