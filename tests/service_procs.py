"""Service processes for the end-to-end tests: ``cspr core`` and ``cspr.jobs api`` as real subprocesses, each
logging to its own temporary file (its tail goes into assertion messages)."""

from __future__ import annotations

import os
import signal
import subprocess
import tempfile
from pathlib import Path


def env(**extra: str) -> dict[str, str]:
    """This process's environment without any CSPR_* variable, plus ``extra``."""
    e = {k: v for k, v in os.environ.items() if not k.startswith("CSPR_")}
    e["PYTHONUNBUFFERED"] = "1"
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

    def tail(self) -> str:
        return self.log.read_text(errors="replace")[-3000:]
