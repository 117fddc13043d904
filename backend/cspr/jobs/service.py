"""What one running job service holds (:class:`Service`): settings, database, store, token cache, rate limiter,
bus, scheduler, stream hub and the capability cache. The app keeps it in ``app.state.svc``; the routes reach it
through :data:`cspr.jobs.api.deps.Svc`."""

from __future__ import annotations

import logging
import time
from concurrent.futures import ThreadPoolExecutor

from cspr.bus import contract
from cspr.jobs.capability import compute_capability, planning_robot
from cspr.jobs.db import Database, database_url
from cspr.jobs.read_workers import ReadWorkers
from cspr.jobs.security import RateLimiter, TokenCache
from cspr.jobs.store import JobStore
from cspr.settings import Settings

log = logging.getLogger(__name__)


class Service:
    """Everything one running app holds: settings, database, store, bus, scheduler, hub, capability cache."""

    def __init__(self, settings: Settings, bus: object | None, start_scheduler: bool) -> None:
        self.settings = settings
        self.robot_ids = robot_ids(settings)
        self.db = Database(database_url(settings), read_concurrency=settings.api_read_concurrency)
        self.store = JobStore(self.db, settings.api_submit_batch_max, settings.api_submit_batch_window_ms / 1000.0)
        # the heavy reads (pages of jobs, the queue) in their own processes: see cspr.jobs.read_workers
        self.reads = ReadWorkers(self.store, settings.api_read_processes, settings.api_read_nice)
        self.reads.start()
        self.tokens = TokenCache(self.db)
        self.limiter = RateLimiter(settings.api_write_rate_per_s, settings.api_write_burst)
        self.read_limiter = RateLimiter(settings.api_read_rate_per_s, settings.api_read_burst)
        # The robot commands' own path to the bus: their blocking bus call (and a token lookup the cache misses)
        # runs on these threads, never on the thread pool the reads and writes queue for.
        self.command_pool = ThreadPoolExecutor(max_workers=4, thread_name_prefix="cspr-robot-cmd")
        self.robot = planning_robot(settings.api_robot_model)
        t0 = time.perf_counter()
        self.capabilities = {
            rid: compute_capability(self.robot, rid, settings.api_robot_model, settings) for rid in self.robot_ids
        }
        log.info("capabilities computed in %.2f s", time.perf_counter() - t0)
        self.bus = bus
        self.scheduler = None
        self.hub = None
        if bus is not None:
            from cspr.jobs.scheduler import Scheduler
            from cspr.jobs.stream import Hub

            self.hub = Hub(bus, self.robot_ids)
            if start_scheduler:
                self.scheduler = Scheduler(
                    self.db,
                    bus,  # type: ignore[arg-type]
                    self.robot_ids,
                    lease_s=settings.api_dispatch_lease_s,
                )

    def wake(self) -> None:
        """Let the scheduler look at the queues now (after a write that may start a job)."""
        if self.scheduler:
            self.scheduler.wake()

    def wake_for_submission(self, robot_id: str) -> None:
        """A job was queued for ``robot_id``: the scheduler looks now if that can start it."""
        if self.scheduler:
            self.scheduler.wake_for_submission(robot_id)

    def close(self) -> None:
        self.command_pool.shutdown(wait=False, cancel_futures=True)
        self.reads.close()
        if self.scheduler:
            self.scheduler.stop()
        if self.bus is not None and hasattr(self.bus, "close"):
            self.bus.close()
        self.store.close()
        self.db.close()


def robot_ids(settings: Settings) -> list[str]:
    """The robot ids of settings.api_robots (comma-separated), each checked."""
    return [contract.check_robot_id(r.strip()) for r in settings.api_robots.split(",") if r.strip()]


def open_bus(settings: Settings) -> object:
    """A BusClient connecting to settings.api_zenoh_connect (listening nowhere). It takes in each robot's telemetry
    at twice the stream's rate at most (settings.api_stream_hz): the stream is all the job service uses telemetry
    for, its frames are then at most half a stream period old, and the rest (a control service publishes at 200 Hz
    or more) is dropped by Zenoh before it costs this process anything: ~0.6 ms of CPU a message, 0.12 of a core
    at rest at 200 Hz (docs/benchmarks.md), taken from the submissions."""
    from cspr.bus.client import BusClient
    from cspr.bus.zenoh_config import BusConfig

    connect = tuple(e.strip() for e in settings.api_zenoh_connect.split(",") if e.strip())
    intake = tuple((contract.key_telemetry(rid), 2.0 * settings.api_stream_hz) for rid in robot_ids(settings))
    return BusClient(BusConfig(listen=(), connect=connect, intake_hz=intake))
