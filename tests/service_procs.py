"""Service processes for the end-to-end tests: ``cspr core`` and ``cspr.jobs api`` as real subprocesses, each
logging to its own temporary file (its tail goes into assertion messages)."""

from __future__ import annotations

import os
import signal
import subprocess
import tempfile
import time
from pathlib import Path

import httpx


def env(**extra: str) -> dict[str, str]:
    """This process's environment without any CSPR_* variable, plus ``extra``; a data dir of its own (a fresh
    temporary folder, unless ``extra`` names one), so that no test reads another's files (a control service's motion
    file) or writes into the repository's var/."""
    e = {k: v for k, v in os.environ.items() if not k.startswith("CSPR_")}
    e["PYTHONUNBUFFERED"] = "1"
    e["CSPR_DATA_DIR"] = tempfile.mkdtemp(prefix="cspr-data-")
    e.update(extra)
    return e


class Proc:
    """A service subprocess: ``start()``, ``stop(sig)`` (SIGKILL for a crash), ``tail()`` of its log."""

    def __init__(self, argv: list[str], environ: dict[str, str], name: str) -> None:
        self.argv, self.env = argv, environ
        self.log = Path(tempfile.mkstemp(prefix=f"cspr-{name}-", suffix=".log")[1])
        self.p: subprocess.Popen | None = None

    def start(self) -> None:
        fh = self.log.open("ab")
        self.p = subprocess.Popen(self.argv, env=self.env, stdout=fh, stderr=subprocess.STDOUT)

    def stop(self, sig: int = signal.SIGTERM) -> None:
        if self.p and self.p.poll() is None:
            self.p.send_signal(sig)
            try:
                self.p.wait(10)
            except subprocess.TimeoutExpired:
                self.p.kill()
                self.p.wait(5)

    def wait_healthy(self, url: str, timeout: float = 20.0) -> None:
        """Wait until ``url``/health answers 200 (an assertion with the log's tail if the process dies or times out)."""
        end = time.monotonic() + timeout
        while True:
            try:
                if httpx.get(f"{url}/health", timeout=0.5).status_code == 200:
                    return
            except httpx.HTTPError:
                pass
            assert time.monotonic() < end and self.p is not None and self.p.poll() is None, self.tail()
            time.sleep(0.1)

    def tail(self) -> str:
        return self.log.read_text(errors="replace")[-3000:]


def small_job(ref: str, **kw: object) -> dict:
    """A short pick-and-place job near the centre (30 kg, 10 cm heights, 0.5 m/s): three motions of about a second."""
    body = {
        "client_ref": ref,
        "pick": {"x": 0.1, "y": 0.0, "z": 1.9},
        "place": {"x": -0.1, "y": 0.0, "z": 1.9},
        "payload_kg": 30,
        "approach_height_m": 0.1,
        "lift_height_m": 0.1,
        "retreat_height_m": 0.1,
        "speed_m_s": 0.5,
        "dwell_s": 0.1,
    }
    body.update(kw)
    return body


def loads_of(source: object, job_id: str) -> list[str]:
    """Bus job ids of the motions loaded for a job (one 'mode ready' event per accepted load), from the event list
    of ``source`` (an object with ``events``: the bus events received so far)."""
    return [
        e["job_id"]
        for e in source.events  # type: ignore[attr-defined]
        if e["kind"] == "mode" and e["mode"] == "ready" and (e["job_id"] or "").startswith(job_id + ".")
    ]
