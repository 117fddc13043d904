"""A real ``cspr core`` and a real job service (``cspr api``, which serves the built console ``frontend/dist`` at
``/``), on free loopback ports, with a temporary SQLite database and a token of each role: what the browser tests
and bench/bench_console.py run against."""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

import httpx
from cspr.jobs.db import Database
from cspr.jobs.security import create_token
from net_helpers import free_port
from service_procs import Proc, env

ROBOT = "cogiro-1"
HERE = Path(__file__).resolve().parent
DIST = HERE.parents[1] / "frontend" / "dist"


class ConsoleStack:
    def __init__(self, tmp: Path | None = None, stream_hz: float = 20.0) -> None:
        assert (DIST / "index.html").is_file(), "frontend/dist is missing: build the console first (make console)"
        self.tmp = tmp or Path(tempfile.mkdtemp(prefix="cspr-console-"))
        self.zport, self.hport = free_port(), free_port()
        self.url = f"http://127.0.0.1:{self.hport}"
        self.core = self._core()
        self.api = Proc(
            [sys.executable, "-m", "cspr.jobs", "api", "--port", str(self.hport)],
            env(
                CSPR_API_CONSOLE_DIR=str(DIST),
                CSPR_DATA_DIR=str(self.tmp),
                CSPR_API_ZENOH_CONNECT=f"tcp/127.0.0.1:{self.zport}",
                CSPR_API_ROBOTS=ROBOT,
                CSPR_API_WRITE_RATE_PER_S="1000",
                CSPR_API_WRITE_BURST="1000",
                CSPR_API_CONSOLE_ORIGIN=self.url,  # the page's own origin: the stream checks Origin
                CSPR_API_STREAM_HZ=str(stream_hz),
            ),
            "console-api",
        )
        db = Database(f"sqlite:///{self.tmp / 'cspr-jobs.sqlite'}")
        self.tokens = {r: create_token(db, r, f"console-{r}") for r in ("viewer", "integrator", "operator")}
        db.close()

    def _core(self) -> Proc:
        return Proc(
            [sys.executable, "-m", "cspr", "core", "--robot-id", ROBOT, "--listen", f"tcp/127.0.0.1:{self.zport}"],
            env(),
            "console-core",
        )

    def h(self, role: str = "operator") -> dict[str, str]:
        return {"Authorization": f"Bearer {self.tokens[role]}"}

    def robot(self) -> dict:
        return httpx.get(f"{self.url}/api/v1/robots/{ROBOT}", headers=self.h(), timeout=5).json()

    def wait_robot(self, alive: bool = True, timeout: float = 30.0) -> dict:
        end = time.monotonic() + timeout
        while True:
            r = self.robot()
            if r["alive"] == alive and (not alive or r["state"]):
                return r
            assert time.monotonic() < end, f"robot alive={r['alive']} after {timeout} s\n{self.core.tail()}"
            time.sleep(0.2)

    def start(self) -> ConsoleStack:
        self.core.start()
        self.api.start()
        self.api.wait_healthy(self.url, timeout=60)
        self.wait_robot(True)
        return self

    def kill_core(self) -> None:
        self.core.stop()

    def restart_core(self) -> None:
        self.core = self._core()
        self.core.start()
        self.wait_robot(True)

    def stop(self) -> None:
        self.api.stop()
        self.core.stop()
