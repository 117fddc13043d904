"""The request body limit (``CSPR_API_MAX_BODY_BYTES``) on a real server, with a Content-Length and chunked.

Regression of a defect: a body over the limit sent with ``Transfer-Encoding: chunked`` (no Content-Length) was
answered 400 ``http_error`` ("There was an error parsing the body"; FastAPI turns the middleware's failed read into
a 400). It must be the same 413 ``request_too_large`` as with a Content-Length, on every route that takes a body,
and nothing of such a request may be stored.
"""

from __future__ import annotations

import json
import tempfile
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest
from cspr.jobs.app import create_app
from cspr.jobs.db import Database
from cspr.jobs.security import create_token
from cspr.settings import Settings
from net_helpers import serve_in_thread

LIMIT = 4096  # bytes (the smallest CSPR_API_MAX_BODY_BYTES allowed is 1024)
ROBOT = "cogiro-1"


@pytest.fixture(scope="module")
def server():
    tmp = Path(tempfile.mkdtemp(prefix="cspr-jobs-body-"))
    settings = Settings(data_dir=tmp, api_write_rate_per_s=1000, api_write_burst=1000, api_max_body_bytes=LIMIT)
    app = create_app(settings, bus=None, start_scheduler=False)
    with serve_in_thread(app) as port:
        db = Database(f"sqlite:///{tmp / 'cspr-jobs.sqlite'}")
        token = create_token(db, "operator")
        db.close()
        yield {"api": f"http://127.0.0.1:{port}/api/v1", "h": {"Authorization": f"Bearer {token}"}}


def job_body(ref: str, size: int | None = None) -> bytes:
    """A valid JobCreate as JSON, padded with whitespace to exactly ``size`` bytes if given."""
    raw = json.dumps(
        {
            "client_ref": ref,
            "pick": {"x": 0.5, "y": 0.2, "z": 1.5},
            "place": {"x": -0.5, "y": 0, "z": 1.5},
            "payload_kg": 30,
        }
    ).encode()
    return padded(raw, size)


def padded(raw: bytes, size: int | None) -> bytes:
    if size is None:
        return raw
    assert len(raw) < size
    return raw[:-1] + b" " * (size - len(raw)) + b"}"


def chunked(data: bytes, chunk: int = 1000) -> Iterator[bytes]:
    """The body as an iterator: httpx then sends it with Transfer-Encoding: chunked and no Content-Length."""
    for i in range(0, len(data), chunk):
        yield data[i : i + chunk]


def send(server, method: str, path: str, data: bytes, stream: bool) -> httpx.Response:
    headers = {**server["h"], "Content-Type": "application/json"}
    r = httpx.request(method, server["api"] + path, content=chunked(data) if stream else data, headers=headers)
    if stream:  # the request really went out chunked
        assert r.request.headers.get("transfer-encoding") == "chunked" and "content-length" not in r.request.headers
    else:
        assert r.request.headers["content-length"] == str(len(data))
    return r


def refs(server) -> list[str]:
    page = httpx.get(f"{server['api']}/jobs", params={"limit": 500}, headers=server["h"]).json()
    return [j["client_ref"] for j in page["items"]]


def test_chunked_body_over_the_limit_is_413_and_not_stored(server):
    r = send(server, "POST", "/jobs", job_body("chunked-big", LIMIT + 1000), stream=True)
    assert r.status_code == 413, r.text
    assert r.headers["content-type"] == "application/json"
    err = r.json()["errors"][0]
    assert err["error_type"] == "request_too_large" and str(LIMIT) in err["error_description"]
    assert "chunked-big" not in refs(server)
    # the same job within the limit is new (201), not the resubmission of a stored one (200)
    assert send(server, "POST", "/jobs", job_body("chunked-big"), stream=True).status_code == 201


@pytest.mark.parametrize(
    ("method", "path", "raw"),
    [
        ("POST", "/jobs", None),
        ("PATCH", "/jobs/j0000000000000000", b'{"priority": 5}'),
        ("PATCH", f"/robots/{ROBOT}/queue", b'{"paused": true}'),
    ],
    ids=["submit", "priority", "queue"],
)
def test_chunked_and_content_length_answered_alike_on_every_body_route(server, method, path, raw):
    data = job_body("alike", LIMIT + 1) if raw is None else padded(raw, LIMIT + 1)
    with_length = send(server, method, path, data, stream=False)
    streamed = send(server, method, path, data, stream=True)
    assert with_length.status_code == streamed.status_code == 413
    assert streamed.json() == with_length.json()
    assert streamed.headers["content-type"] == with_length.headers["content-type"] == "application/json"


def test_chunked_queue_update_over_the_limit_changes_nothing(server):
    before = httpx.get(f"{server['api']}/robots/{ROBOT}/queue", headers=server["h"]).json()
    assert before["paused"] is False
    r = send(server, "PATCH", f"/robots/{ROBOT}/queue", padded(b'{"paused": true}', 3 * LIMIT), stream=True)
    assert r.status_code == 413
    assert httpx.get(f"{server['api']}/robots/{ROBOT}/queue", headers=server["h"]).json() == before


@pytest.mark.parametrize("stream", [False, True], ids=["content-length", "chunked"])
def test_limit_is_the_body_size(server, stream):
    """Exactly LIMIT bytes are read and accepted; one more byte is refused."""
    ok = send(server, "POST", "/jobs", job_body(f"edge-{stream}", LIMIT), stream=stream)
    assert ok.status_code == 201, ok.text
    over = send(server, "POST", "/jobs", job_body(f"edge-over-{stream}", LIMIT + 1), stream=stream)
    assert over.status_code == 413
    assert f"edge-over-{stream}" not in refs(server)


def test_large_chunked_upload_refused_without_reading_it_all(server):
    """A client streaming far more than the limit gets the 413 (and the connection is closed, not drained)."""
    big = job_body("huge", 4_000_000)
    r = send(server, "POST", "/jobs", big, stream=True)
    assert r.status_code == 413 and r.headers.get("connection") == "close"
    assert "huge" not in refs(server)
