"""The access log of the real service (``python -m cspr.jobs api`` as a subprocess) with a token in the URL.

Regression (issue 12, defect 7): the token redaction flattened uvicorn's access record (its message and its five
arguments) into one string, so the access formatter failed on every REST request carrying ``?token=``: an 83-line
``Logging error`` traceback, the access line lost, a log any client could flood. Now the access line is written
with the token replaced by ``<redacted>``, and the secret is nowhere in the log.
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

import httpx
from net_helpers import free_port
from service_procs import Proc, env


def test_token_in_the_url_is_redacted_and_the_access_line_kept():
    tmp = Path(tempfile.mkdtemp(prefix="cspr-jobs-log-"))
    port = free_port()
    api = Proc(
        [sys.executable, "-m", "cspr.jobs", "api", "--port", str(port)],
        env(CSPR_DATA_DIR=str(tmp), CSPR_API_ZENOH_CONNECT=f"tcp/127.0.0.1:{free_port()}", CSPR_API_ACCESS_LOG="true"),
        "api-log",
    )
    api.start()
    try:
        base = f"http://127.0.0.1:{port}"
        api.wait_healthy(base, timeout=60)
        secret = "cspr_SECRETxyz0123456789"
        for path in (
            f"/api/v1/jobs?token={secret}",
            f"/health?x=1&token={secret}&y=2",
            f"/api/v1/whoami?token={secret}",
        ):
            httpx.get(base + path)
        httpx.get(f"{base}/health?marker=done")
        end = time.monotonic() + 10
        while "marker=done" not in api.log.read_text(errors="replace") and time.monotonic() < end:
            time.sleep(0.1)
    finally:
        api.stop()
    text = api.log.read_text(errors="replace")
    assert "Logging error" not in text and "Traceback" not in text, text[-3000:]
    assert secret not in text
    access = [line for line in text.splitlines() if "token=<redacted>" in line]
    assert len(access) == 3, text[-3000:]
    assert any('"GET /api/v1/jobs?token=<redacted> HTTP/1.1" 401' in line for line in access), access
    assert any("x=1&token=<redacted>&y=2" in line and " 200" in line for line in access), access
    # the service does not log alembic's plugin set-up at every start (seven INFO lines before)
    assert "alembic.runtime.plugins" not in text and "setup plugin" not in text


def test_no_access_line_by_default_and_the_jobs_own_lines_kept():
    """Without CSPR_API_ACCESS_LOG uvicorn writes no line per request (at hundreds of requests per second it was
    a good part of each one's CPU); the service's own lines (start-up, each job) are still written."""
    tmp = Path(tempfile.mkdtemp(prefix="cspr-jobs-log-"))
    port = free_port()
    api = Proc(
        [sys.executable, "-m", "cspr.jobs", "api", "--port", str(port)],
        env(CSPR_DATA_DIR=str(tmp), CSPR_API_ZENOH_CONNECT=f"tcp/127.0.0.1:{free_port()}"),
        "api-nolog",
    )
    api.start()
    try:
        base = f"http://127.0.0.1:{port}"
        api.wait_healthy(base, timeout=60)
        for _ in range(3):
            assert httpx.get(f"{base}/health?marker=quiet").status_code == 200
            assert httpx.get(f"{base}/api/v1/jobs?marker=quiet").status_code == 401
    finally:
        api.stop()  # its shutdown lines come after every request's
    text = api.log.read_text(errors="replace")
    assert "Application shutdown complete" in text, text[-3000:]
    assert "marker=quiet" not in text and "GET /health" not in text, text[-3000:]
    assert "job service up" in text
