"""A throw-away PostgreSQL server for the tests: initdb in a temporary folder, ``postgres`` on 127.0.0.1.

Debian's PostgreSQL (``make test`` installs it with apt-get when missing). ``initdb`` refuses to run as root: as
root the server runs as the ``postgres`` user the Debian package creates. Trust authentication, loopback only.
"""

from __future__ import annotations

import glob
import os
import shutil
import signal
import subprocess
import tempfile
import time
from pathlib import Path

from net_helpers import free_port


class PostgresUnavailableError(RuntimeError):
    """No PostgreSQL binaries on this machine."""


def bin_dir() -> Path:
    """The newest /usr/lib/postgresql/*/bin with initdb and postgres."""
    found = sorted(glob.glob("/usr/lib/postgresql/*/bin/initdb"), key=lambda p: int(Path(p).parent.parent.name))
    if not found:
        raise PostgresUnavailableError(
            "PostgreSQL is not installed (no /usr/lib/postgresql/*/bin/initdb): `make test` installs Debian's "
            "postgresql package; or apt-get install postgresql"
        )
    return Path(found[-1]).parent


class PostgresServer:
    """``with PostgresServer() as pg: pg.url("cspr")`` — a server on a free port, removed on exit."""

    def __init__(self) -> None:
        self.bin = bin_dir()
        self.port = free_port()
        self.root = Path(tempfile.mkdtemp(prefix="cspr-pg-"))
        self.data = self.root / "data"
        self.sock = self.root / "sock"
        self.log = self.root / "postgres.log"
        self.user = "postgres" if os.geteuid() == 0 else None
        self.proc: subprocess.Popen | None = None

    def _run(self, *argv: str | Path) -> subprocess.CompletedProcess:
        return subprocess.run(
            [str(a) for a in argv], user=self.user, capture_output=True, text=True, timeout=120, check=True
        )

    def start(self) -> PostgresServer:
        self.sock.mkdir()
        if self.user:
            shutil.chown(self.root, self.user)
            shutil.chown(self.sock, self.user)
        self._run(self.bin / "initdb", "-D", self.data, "-U", "cspr", "--auth=trust", "-E", "UTF8", "--no-sync")
        log = self.log.open("ab")
        self.proc = subprocess.Popen(
            [
                str(self.bin / "postgres"),
                "-D",
                str(self.data),
                "-h",
                "127.0.0.1",
                "-p",
                str(self.port),
                "-k",
                str(self.sock),
                "-c",
                "max_connections=200",
            ],
            user=self.user,
            stdout=log,
            stderr=subprocess.STDOUT,
        )
        end = time.monotonic() + 30
        while True:
            ready = subprocess.run(
                [str(self.bin / "pg_isready"), "-h", "127.0.0.1", "-p", str(self.port)], capture_output=True
            )
            if ready.returncode == 0:
                break
            if self.proc.poll() is not None or time.monotonic() > end:
                raise RuntimeError(f"postgres did not start:\n{self.log.read_text(errors='replace')[-3000:]}")
            time.sleep(0.1)
        return self

    def create_database(self, name: str) -> str:
        """Create a database; its SQLAlchemy URL (psycopg 3)."""
        self._run(self.bin / "createdb", "-h", "127.0.0.1", "-p", str(self.port), "-U", "cspr", name)
        return self.url(name)

    def url(self, name: str) -> str:
        return f"postgresql+psycopg://cspr@127.0.0.1:{self.port}/{name}"

    def stop(self) -> None:
        if self.proc and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)  # fast shutdown
            try:
                self.proc.wait(20)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        shutil.rmtree(self.root, ignore_errors=True)

    def __enter__(self) -> PostgresServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()
