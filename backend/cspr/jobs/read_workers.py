"""The job service's heavy reads in worker processes (issue 12: a robot stop command that no read load can delay).

A page of 500 jobs builds ~100 000 Python objects (ORM rows, their requests and plans, the API models) and then
~0.6 MB of JSON. In the service's own process that work competes with the event loop, where the robot commands
are served, for the interpreter lock; worse, the garbage collector's full collections that such allocation
triggers stop every thread at once (0.3-0.7 s measured under 120 concurrent heavy reads). Here the pages of
jobs, the queue pages and the CSV export's chunks are read and rendered by :class:`ReadWorkers`' processes, each
with its own database connection, interpreter lock and collector, run ``nice`` steps nicer than the service: the
service's process only parses requests and copies the rendered bytes to the sockets.

With ``processes`` 0 (``CSPR_API_READ_PROCESSES=0``) or an in-memory SQLite database the reads run in the
service's own threads as before (same answers); so do the reads that come while the workers start or after one
died (new ones are then started).
"""

from __future__ import annotations

import asyncio
import gc
import logging
import multiprocessing
import os
import threading
import time
from collections.abc import AsyncIterator, Callable
from concurrent.futures import Future, ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from typing import Any, TypeVar

from cspr.jobs.schemas import QueueStatePublic
from cspr.jobs.store import EXPORT_CSV_HEADER, JobStore

log = logging.getLogger(__name__)

T = TypeVar("T")

#: The worker process's store (set by :func:`_start_worker`).
_store: JobStore | None = None


#: How often a worker checks that the service that started it is still its parent [s].
PARENT_CHECK_S = 1.0


def _exit_with_parent(parent: int) -> None:
    """End this worker once the service that started it is gone. A service killed with SIGKILL cannot stop its
    pool, and the workers would wait for reads forever (each holding its ~90 MB and a database connection); the
    kernel re-parents them, which this sees."""
    while True:
        if os.getppid() != parent:
            os._exit(0)
        time.sleep(PARENT_CHECK_S)


def _start_worker(url: str, nice: int, parent: int) -> None:
    """Initialiser of a worker process: lower its priority, open its own database connection, and end with the
    service (:func:`_exit_with_parent`)."""
    global _store
    from cspr.jobs.db import Database

    # the service's pid from the service: a worker still starting when the service is killed is already
    # re-parented here
    threading.Thread(target=_exit_with_parent, args=(parent,), name="exit-with-parent", daemon=True).start()

    if nice > 0:
        try:
            os.nice(nice)
        except OSError as exc:  # a sandbox refusing it: the reads then compete at the service's priority
            log.warning("read worker: could not lower its priority: %s", exc)
    _store = JobStore(Database(url, run_migrations=False))
    _warm_up(_store)
    # what lives as long as the worker (modules, compiled statements: ~200 000 objects) is never traversed by the
    # garbage collector again: its first full collection, in the first read, took ~50 ms
    gc.collect()
    gc.freeze()


def _warm_up(store: JobStore) -> None:
    """Run each kind of page once (with the state and robot filters and without): a worker's first execution of a
    statement compiles it, ~20-50 ms that the first reads it served after a start would otherwise wait for."""
    try:
        for state, robot_id in ((None, None), ("queued", None), (None, "-"), ("queued", "-")):
            store.list_json(state, robot_id, 0, 1)
        store.export_csv_chunk(None, None, None, 1)
    except Exception as exc:  # a database not ready: the first reads compile instead
        log.warning("read worker: warm-up read failed: %s", exc)


def _worker_store() -> JobStore:
    assert _store is not None, "read worker not initialised"
    return _store


def jobs_page_json(store: JobStore, state: str | None, robot_id: str | None, offset: int, limit: int) -> bytes:
    """A page of jobs (newest first) as the API's JSON."""
    return store.list_json(state, robot_id, offset, limit)


def queue_page(store: JobStore, robot_id: str, offset: int, limit: int) -> QueueStatePublic:
    """A robot's queue state with a page of its queued ids."""
    return store.queue_state(robot_id, offset, limit)


def export_chunk(
    store: JobStore, state: str | None, robot_id: str | None, after: tuple | None
) -> tuple[str, tuple | None]:
    """A chunk of the CSV export and the cursor of the next (see :meth:`JobStore.export_csv_chunk`)."""
    return store.export_csv_chunk(state, robot_id, after)


def _ready() -> bool:
    return _store is not None


def _in_worker(fn: Callable[..., T], *args: Any) -> T:
    return fn(_worker_store(), *args)


class ReadWorkers:
    """Runs the heavy reads in ``processes`` worker processes, or in the service's own threads if ``processes`` is
    0, the database is in memory, or the workers are not ready: while they start (~1-2 s), after one died (new
    ones are started), or for good if they cannot start (logged). A read never fails because of a worker."""

    def __init__(self, store: JobStore, processes: int, nice: int) -> None:
        self.store = store
        url = store.db.url
        in_memory = url.startswith("sqlite") and (":memory:" in url or url in ("sqlite://", "sqlite:///"))
        self.processes = 0 if in_memory else processes
        self.nice = nice
        self._url = url
        self._pool: ProcessPoolExecutor | None = None
        self._warm: list[Future] = []

    def start(self) -> None:
        """Start the worker processes, without waiting for them (each takes ~1-2 s to import and connect)."""
        if not self.processes or self._pool is not None:
            return
        # spawn, not fork: the service has threads (uvicorn, the scheduler, Zenoh's) that fork would not copy
        self._pool = ProcessPoolExecutor(
            self.processes,
            mp_context=multiprocessing.get_context("spawn"),
            initializer=_start_worker,
            initargs=(self._url, self.nice, os.getpid()),
        )
        self._warm = [self._pool.submit(_ready) for _ in range(self.processes)]
        log.info("heavy reads in %d worker processes (nice +%d)", self.processes, self.nice)

    def ready(self) -> bool:
        """Whether the reads go to the worker processes now."""
        if self._pool is None or not all(f.done() for f in self._warm):
            return False
        if any(f.exception() is not None for f in self._warm):
            log.error(
                "the read workers could not start (%s): the heavy reads stay in the service's threads",
                next(f.exception() for f in self._warm if f.exception() is not None),
            )
            self.processes = 0
            self._reset()
            return False
        return True

    async def run(self, fn: Callable[..., T], *args: Any) -> T:
        """``fn(store, *args)`` in a worker process (in the service's thread pool if none is ready)."""
        if self.ready():
            assert self._pool is not None
            try:
                return await asyncio.wrap_future(self._pool.submit(_in_worker, fn, *args))
            except BrokenProcessPool:
                log.error("a read worker died: this read runs in the service, new workers are starting")
                self._reset()
                self.start()
        return await asyncio.to_thread(fn, self.store, *args)

    async def export_csv(self, state: str | None, robot_id: str | None) -> AsyncIterator[str]:
        """The CSV export, chunk by chunk, each chunk read by a worker (the header first)."""
        yield EXPORT_CSV_HEADER
        after: tuple | None = None
        while True:
            text, after = await self.run(export_chunk, state, robot_id, after)
            if after is None:
                return
            yield text

    def _reset(self) -> None:
        pool, self._pool, self._warm = self._pool, None, []
        if pool is not None:
            pool.shutdown(wait=False, cancel_futures=True)

    def close(self) -> None:
        """Stop the worker processes (a running read is abandoned)."""
        self._reset()
