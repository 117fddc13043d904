"""Typed settings of cspr, read from the environment (prefix ``CSPR_``).

Example: ``CSPR_ROBOTS_DIR=/etc/cspr/robots CSPR_LOG_LEVEL=debug cspr ...``.
"""

from __future__ import annotations

import functools
import logging
from pathlib import Path
from typing import Literal

from pydantic import Field, field_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

#: The repository's robot model folder: <repo>/shared/robots (this file is <repo>/backend/cspr/settings.py).
DEFAULT_ROBOTS_DIR: Path = Path(__file__).resolve().parents[2] / "shared" / "robots"
#: The repository's schema folder: <repo>/shared/schemas (the bus contract is under bus/v<N>/).
DEFAULT_SCHEMAS_DIR: Path = Path(__file__).resolve().parents[2] / "shared" / "schemas"
#: Where the job service keeps its SQLite database by default: <repo>/var.
DEFAULT_DATA_DIR: Path = Path(__file__).resolve().parents[2] / "var"
#: Where the built operator console is by default: <repo>/frontend/dist (``npm run build`` in frontend/).
DEFAULT_CONSOLE_DIR: Path = Path(__file__).resolve().parents[2] / "frontend" / "dist"

_LOG_LEVELS: tuple[str, ...] = ("CRITICAL", "ERROR", "WARNING", "INFO", "DEBUG", "NOTSET")


class Settings(BaseSettings):
    """All configuration of cspr in one place; each field can be set by the variable ``CSPR_<FIELD>``."""

    model_config = SettingsConfigDict(env_prefix="CSPR_", extra="ignore", frozen=True)

    #: Folder holding the robot model files ``<name>.toml``.
    robots_dir: Path = DEFAULT_ROBOTS_DIR
    #: Folder holding the JSON Schemas (``bus/v1/<kind>.schema.json`` for the Zenoh bus contract).
    schemas_dir: Path = DEFAULT_SCHEMAS_DIR
    #: Level name of the ``logging`` root logger (CRITICAL, ERROR, WARNING, INFO, DEBUG), case-insensitive.
    log_level: str = "INFO"

    # --- the Zenoh bus (cspr.bus.zenoh_config.BusConfig.from_settings; docs/bus.md) -------------------------------
    #: Zenoh session mode of ``cspr core`` and ``cspr bus``: "peer" (default) or "client" (through a zenohd router).
    zenoh_mode: str = "peer"
    #: Endpoints to listen on, comma-separated; empty: listen nowhere; unset: ``tcp/127.0.0.1:7447`` for a peer.
    zenoh_listen: str | None = None
    #: Endpoints to connect to, comma-separated (other peers, or a client's router).
    zenoh_connect: str = ""
    #: Multicast scouting (off: every endpoint is explicit).
    zenoh_multicast: bool = False

    # --- control service (``cspr core``; backend/cspr/core_service.py, docs/operations.md) ---------------------------
    #: What the control service does when it loses its link to the bus (no router and no peer or client session
    #: connected for ``core_link_timeout_s``): "finish" (default) lets the current motion run to its end and hold;
    #: "stop" pauses it (a controlled stop along the path, tensions kept in [t_min, t_max]; resumable, never by
    #: itself).
    core_on_link_loss: Literal["finish", "stop"] = "finish"
    #: How long the link must stay down before it counts as lost [s] (shorter drops are ridden out).
    core_link_timeout_s: float = Field(default=2.0, ge=0.1, le=600.0)

    # --- job service (``cspr api``; backend/cspr/jobs) -----------------------------------------------------------
    #: Folder of the services' files: the job service's default SQLite database ``cspr-jobs.sqlite``, and the control
    #: service's record of its active motion ``core-<robot-id>.motion.json`` (what a restart reports as lost).
    data_dir: Path = DEFAULT_DATA_DIR
    #: SQLAlchemy URL of the job database (e.g. ``postgresql+psycopg://u:p@host/cspr``); empty: SQLite in data_dir.
    database_url: str = ""
    #: Address and port ``cspr api`` binds (loopback by default).
    api_host: str = "127.0.0.1"
    api_port: int = Field(default=8000, ge=0, le=65535)
    #: The operator console's origin, the only one CORS allows (comma-separated for several).
    api_console_origin: str = "http://127.0.0.1:5173"
    #: Folder of the built operator console the job service serves at ``/`` (its index.html and assets/); when
    #: it holds no index.html, ``/`` answers a page saying how to build it.
    api_console_dir: Path = DEFAULT_CONSOLE_DIR
    #: The live 3D view the console links to (``cspr viz``); empty: http://<viz_host>:<viz_port>/.
    api_viewer_url: str = ""
    #: Largest request body accepted [bytes] (413 above).
    api_max_body_bytes: int = Field(default=65536, ge=1024)
    #: Write rate limit per token (token bucket): sustained writes per second and burst.
    api_write_rate_per_s: float = Field(default=20.0, gt=0.0)
    api_write_burst: int = Field(default=40, ge=1)
    #: Read rate limit per token (a bucket of its own): sustained reads per second and burst.
    api_read_rate_per_s: float = Field(default=100.0, gt=0.0)
    api_read_burst: int = Field(default=200, ge=1)
    #: Database reads of the API served at once (more wait their turn, holding no CPU): a flood of heavy reads
    #: then cannot starve the robot commands, which have their own path, of the interpreter.
    api_read_concurrency: int = Field(default=2, ge=1, le=64)
    #: Processes that serve the heavy reads (pages of jobs, the queue; 0: the service's own threads). They hold
    #: their own interpreter lock and garbage collector, so a read flood cannot keep the event loop, where the
    #: robot commands are served, from running (in one process a full collection under such a flood stopped every
    #: thread for 0.3-0.7 s).
    api_read_processes: int = Field(default=2, ge=0, le=64)
    #: Niceness added to the read processes (0-19): when the CPU is short, the kernel runs the job service's own
    #: process first, so a read flood slows the reads, not an e-stop.
    api_read_nice: int = Field(default=10, ge=0, le=19)
    #: Role granted without a token: "none" (default: every request needs a token) or "viewer" (anonymous reads).
    api_anonymous_role: str = "none"
    #: Robot ids the job service schedules for (comma-separated), and the robot model (shared/robots) they run.
    api_robots: str = "cogiro-1"
    api_robot_model: str = "cogiro"
    #: Zenoh endpoints the job service connects to (comma-separated; the control services' listen endpoints).
    api_zenoh_connect: str = "tcp/127.0.0.1:7447"
    #: Largest telemetry rate relayed to a browser on the stream [Hz].
    api_stream_hz: float = Field(default=20.0, gt=0.0, le=200.0)
    #: Sampling step of the job path check [m].
    api_path_step_m: float = Field(default=0.05, gt=0.0, le=1.0)
    #: Largest platform tilt |rx|, |ry| a job may ask for [deg].
    api_max_tilt_deg: float = Field(default=15.0, ge=0.0, le=90.0)
    #: Operating box for the capability's "whole workspace" payload (x0,x1,y0,y1,z0,z1 in m): where pick-and-place
    #: work happens (the platform's origin, the bottom face of CoGiRo's cube, 0.5 m to 2 m above the floor).
    api_operating_box: str = "-4,4,-3,3,0.5,2"
    #: Grid points per axis of the capability's payload search.
    api_capability_grid: int = Field(default=5, ge=2, le=21)
    #: Group commit of the submissions: the most jobs stored in one transaction, and how long the writer waits
    #: for more after the first one arrives [ms] (0: none; it takes what is waiting, and while it commits the
    #: next batch gathers). A 201 is always sent after the commit that holds the job.
    api_submit_batch_max: int = Field(default=200, ge=1, le=5000)
    api_submit_batch_window_ms: float = Field(default=0.0, ge=0.0, le=1000.0)
    #: Dispatch lease [s] of an instance over its robots when several share the database: how long a dead
    #: instance's robots wait before another instance takes them over (it renews every second).
    api_dispatch_lease_s: float = Field(default=10.0, ge=2.0, le=600.0)
    #: uvicorn's access log, one line per request (off by default: at hundreds of requests per second it is a
    #: good part of each request's CPU; every job submission and transition keeps its own log line).
    api_access_log: bool = False
    #: Processes of ``cspr api`` serving the API on the one port (uvicorn workers), each a job-service instance
    #: of its own (its group commit, rate limits, read workers and scheduler; one of them dispatches each robot,
    #: under the dispatch lease). 1: one process (default).
    api_workers: int = Field(default=1, ge=1, le=16)

    # --- live 3D view (``cspr viz``; backend/cspr/viz) -------------------------------------------------------------
    #: Address and port of the viewer's page and websocket (one port; loopback by default). A busy port makes
    #: viser take the next free one: ``cspr viz`` prints the URL it really serves.
    viz_host: str = "127.0.0.1"
    viz_port: int = Field(default=8080, ge=0, le=65535)
    #: Zenoh endpoints the viewer connects to (comma-separated; the control services' listen endpoints).
    viz_zenoh_connect: str = "tcp/127.0.0.1:7447"
    #: Robot ids to show (comma-separated); empty: every robot whose liveliness token appears on the bus.
    viz_robot_ids: str = ""
    #: Robot model (shared/robots name or .toml path) for the geometry; empty: the name in the robot's state reply.
    viz_robot_model: str = ""
    #: Scene redraw rate [Hz] (viser coalesces faster updates itself) and polygon panel rate [Hz] (25: 20 Hz or more
    #: is the aim, with room for a loaded machine).
    viz_fps: float = Field(default=30.0, gt=0.0, le=120.0)
    viz_polygon_hz: float = Field(default=25.0, gt=0.0, le=60.0)
    #: Points kept in the travelled trace (one every 2 mm of motion).
    viz_trace_points: int = Field(default=2000, ge=2, le=100_000)
    #: The console the viewer links to; empty: http://<api_host>:<api_port>/ (the job service serves it at /).
    viz_console_url: str = ""

    @field_validator("log_level")
    @classmethod
    def _check_log_level(cls, value: str) -> str:
        """Normalise the level name to upper case and refuse unknown names (fail fast)."""
        level = value.strip().upper()
        if level not in _LOG_LEVELS:
            raise ValueError(f"unknown log level {value!r}; expected one of {', '.join(_LOG_LEVELS)}")
        return level

    @field_validator("core_on_link_loss", mode="before")
    @classmethod
    def _lower_on_link_loss(cls, value: object) -> object:
        return value.strip().lower() if isinstance(value, str) else value

    @field_validator("api_anonymous_role")
    @classmethod
    def _check_anonymous_role(cls, value: str) -> str:
        role = value.strip().lower()
        if role not in ("none", "viewer"):
            raise ValueError(f"api_anonymous_role {value!r}: expected 'none' or 'viewer'")
        return role

    @property
    def log_level_number(self) -> int:
        """The ``logging`` module's numeric value of ``log_level``."""
        return logging.getLevelNamesMapping()[self.log_level]


@functools.lru_cache(maxsize=1)
def get_settings() -> Settings:
    """Return the process-wide settings, read from the environment once (call ``get_settings.cache_clear()``
    to re-read them, e.g. in tests)."""
    return Settings()
