"""Engine, sessions and migrations of the job database.

SQLite file ``<data_dir>/cspr-jobs.sqlite`` by default (WAL journal, a busy timeout so that concurrent writers wait
instead of failing); ``CSPR_DATABASE_URL`` selects another database, PostgreSQL
(``postgresql+psycopg://user:password@host:5432/cspr``) for a plant with several service instances. The schema is
created and kept up to date by the Alembic migrations in ``cspr/jobs/migrations``, applied by :func:`migrate` at
startup (on PostgreSQL under an advisory lock, so that instances starting together migrate once).

Sessions: :meth:`Database.session` for work that writes (SQLite: ``BEGIN IMMEDIATE``, so writers queue for the
lock instead of failing on upgrade), :meth:`Database.read_session` for reads (SQLite: a deferred ``BEGIN``, a
consistent WAL snapshot that does not wait for writers).
"""

from __future__ import annotations

import fcntl
import logging
import os
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from sqlalchemy import Connection, Engine, create_engine, event
from sqlalchemy.orm import Session, sessionmaker

from cspr.settings import Settings

# alembic logs its plugin registry (seven "setup plugin" INFO lines of alembic.runtime.plugins) when it is first
# imported, and each migration step at every start: keep its loggers at WARNING, set before the import below
for _name in ("alembic", "alembic.runtime.plugins", "alembic.runtime.migration"):
    logging.getLogger(_name).setLevel(logging.WARNING)

from alembic import command  # noqa: E402  (after the levels above)
from alembic.config import Config  # noqa: E402

log = logging.getLogger(__name__)

MIGRATIONS_DIR = Path(__file__).resolve().parent / "migrations"
SQLITE_BUSY_TIMEOUT_MS = 10000
#: pg_advisory_lock key held while migrating (any constant shared by every instance).
PG_MIGRATION_LOCK = 0x63737072  # "cspr"


def database_url(settings: Settings) -> str:
    """The SQLAlchemy URL: settings.database_url, else the SQLite file in settings.data_dir (folder created)."""
    if settings.database_url:
        return settings.database_url
    settings.data_dir.mkdir(parents=True, exist_ok=True)
    return f"sqlite:///{(settings.data_dir / 'cspr-jobs.sqlite').resolve()}"


def make_engine(url: str, read_only: bool = False) -> Engine:
    """An engine; for SQLite: WAL, synchronous=FULL (a 201 means the job is on disk), foreign keys, busy timeout,
    and transactions that begin IMMEDIATE (writers) or deferred (``read_only``: readers never wait for writers)."""
    if url.startswith("sqlite"):
        engine = create_engine(
            url, connect_args={"check_same_thread": False, "timeout": SQLITE_BUSY_TIMEOUT_MS / 1000}, pool_size=20
        )

        @event.listens_for(engine, "connect")
        def _pragmas(dbapi_conn: object, _record: object) -> None:
            cur = dbapi_conn.cursor()  # type: ignore[attr-defined]
            cur.execute("PRAGMA journal_mode=WAL")
            cur.execute("PRAGMA synchronous=FULL")
            cur.execute("PRAGMA foreign_keys=ON")
            cur.execute(f"PRAGMA busy_timeout={SQLITE_BUSY_TIMEOUT_MS}")
            cur.close()
            # let SQLAlchemy's "begin" open an IMMEDIATE transaction: writers queue instead of deadlocking
            dbapi_conn.isolation_level = None  # type: ignore[attr-defined]

        begin = "BEGIN" if read_only else "BEGIN IMMEDIATE"

        @event.listens_for(engine, "begin")
        def _begin(conn: object) -> None:
            conn.exec_driver_sql(begin)  # type: ignore[attr-defined]

        return engine
    # PostgreSQL (or another server): READ COMMITTED; queue operations lock their rows (SELECT ... FOR UPDATE)
    return create_engine(url, pool_pre_ping=True, pool_size=10, max_overflow=20)


def alembic_config(url: str) -> Config:
    """The Alembic configuration of the job database (no alembic.ini needed)."""
    cfg = Config()
    cfg.set_main_option("script_location", str(MIGRATIONS_DIR))
    cfg.set_main_option("sqlalchemy.url", url.replace("%", "%%"))
    return cfg


def migrate(engine: Engine) -> None:
    """Apply the migrations up to head on the engine's database (idempotent)."""
    cfg = alembic_config(str(engine.url.render_as_string(hide_password=False)))
    with engine.connect() as conn:
        postgres = engine.dialect.name == "postgresql"
        if postgres:  # instances starting together: one migrates, the others wait and find it done
            conn.exec_driver_sql(f"SELECT pg_advisory_lock({PG_MIGRATION_LOCK})")
            conn.commit()
        try:
            cfg.attributes["connection"] = conn
            command.upgrade(cfg, "head")
            conn.commit()
        finally:
            if postgres:
                conn.rollback()  # after a failed upgrade the transaction is aborted: unlock in a fresh one
                conn.exec_driver_sql(f"SELECT pg_advisory_unlock({PG_MIGRATION_LOCK})")
                conn.commit()
    log.info("job database at %s is up to date", engine.url.render_as_string(hide_password=True))


def sqlite_file(url: str) -> Path | None:
    """The database file of a ``sqlite:///PATH`` URL; None for an in-memory database or another kind."""
    if not url.startswith("sqlite"):
        return None
    path = url.split("///", 1)[1].split("?", 1)[0] if "///" in url else ""
    return None if path in ("", ":memory:") else Path(path)


class WriteLock:
    """The SQLite writers' turn: one writing transaction at a time, on the threads of this process and, through
    an ``flock`` on ``<database>.writelock``, of every process on this host that opens the file through
    :class:`Database` (several ``cspr api`` workers, ``CSPR_API_WORKERS``). A writer waiting for it sleeps in the
    kernel and is woken the moment the lock is free, where SQLite's own busy handler polls by sleeping (1, 2, 5,
    ... up to 100 ms at a time: the tail of concurrent writers). Re-entrant on one thread. Writers that do not
    take it (another program, the migrations at start-up) still meet SQLite's busy timeout."""

    def __init__(self, lock_file: Path | None) -> None:
        self._lock = threading.RLock()
        self._depth = 0
        self._fd = -1
        if lock_file is not None:
            self._fd = os.open(lock_file, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o600)

    def __enter__(self) -> None:
        self._lock.acquire()
        if self._depth == 0 and self._fd >= 0:
            try:
                fcntl.flock(self._fd, fcntl.LOCK_EX)  # releases the interpreter lock while it waits
            except BaseException:
                self._lock.release()
                raise
        self._depth += 1

    def __exit__(self, *exc: object) -> None:
        self._depth -= 1
        if self._depth == 0 and self._fd >= 0:
            fcntl.flock(self._fd, fcntl.LOCK_UN)
        self._lock.release()

    def close(self) -> None:
        """Close the lock file (the lock is released with it)."""
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1


class Database:
    """The job database of one service: engine + session factory (migrated on creation)."""

    def __init__(self, url: str, run_migrations: bool = True, read_concurrency: int = 2) -> None:
        self.url = url
        self.engine = make_engine(url)
        if run_migrations:
            migrate(self.engine)
        self.sessions = sessionmaker(self.engine, expire_on_commit=False)
        # SQLite: a second engine whose transactions begin deferred; elsewhere the same engine
        self.read_engine = make_engine(url, read_only=True) if self.engine.dialect.name == "sqlite" else self.engine
        self.read_sessions = sessionmaker(self.read_engine, expire_on_commit=False)
        self.read_gate = threading.BoundedSemaphore(read_concurrency)
        # SQLite: writers take turns on a lock, woken at once when it is free, instead of SQLite's busy handler,
        # which polls by sleeping (up to 100 ms at a time: the tail under concurrency); across the processes on
        # this host too (WriteLock)
        self._write_lock: WriteLock | None = None
        if self.engine.dialect.name == "sqlite":
            db_file = sqlite_file(url)
            self._write_lock = WriteLock(db_file.with_name(db_file.name + ".writelock") if db_file else None)

    @property
    def dialect(self) -> str:
        """``sqlite`` or ``postgresql``."""
        return self.engine.dialect.name

    @contextmanager
    def session(self) -> Iterator[Session]:
        """A session for work that writes: ``with db.session() as s: ...; s.commit()`` (SQLite: one writer of this
        process at a time)."""
        if self._write_lock is None:
            with self.sessions() as s:
                yield s
            return
        with self._write_lock, self.sessions() as s:
            yield s

    @contextmanager
    def write_connection(self) -> Iterator[Connection]:
        """A Core connection in a transaction that writes (SQLite: BEGIN IMMEDIATE, one writer of this process at
        a time, as :meth:`session`): ``with db.write_connection() as conn: ...; conn.commit()`` (rolled back
        if not committed)."""
        if self._write_lock is None:
            with self.engine.connect() as conn:
                yield conn
            return
        with self._write_lock, self.engine.connect() as conn:
            yield conn

    def read_session(self) -> Session:
        """A new session for reads only (use as a context manager)."""
        return self.read_sessions()

    @contextmanager
    def gated_read_session(self) -> Iterator[Session]:
        """A read session taken in turn with the API's other heavy reads (at most ``read_gate``'s count at once;
        see :attr:`cspr.settings.Settings.api_read_concurrency`). The waiting threads hold no CPU."""
        with self.read_gate, self.read_sessions() as s:
            yield s

    def close(self) -> None:
        """Dispose of the engines' connections."""
        self.engine.dispose()
        if self.read_engine is not self.engine:
            self.read_engine.dispose()
        if self._write_lock is not None:
            self._write_lock.close()
