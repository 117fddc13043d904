"""Reads that cannot delay a robot stop (issue 12, defect 2), on a real server.

Regressions: ``GET /robots/{id}/queue`` returned every queued id (reading each job's request and plan: p50 211 ms
with 1 113 jobs), ``export.csv`` was built whole in memory, reads had no rate limit, and a REST e-stop waited
behind a flood of such reads (10.6 s with 40, 40.1 s with 120 concurrent ``/queue`` reads). Now the queue is paged
(``offset``, ``limit``, ``queued_total``), the export is streamed in chunks, reads have a per-token bucket of their
own (429 with Retry-After), the heavy reads run in read worker processes (their own interpreter lock and garbage
collector), and the robot commands have their own path (event loop, token cache, their own threads to the bus):
``test_estop_under_a_read_flood`` runs bench/bench_estop.py (real ``cspr core`` and job
service, 1 500 queued jobs, 120 concurrent heavy reads).
"""

from __future__ import annotations

import csv
import io
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import httpx
import pytest
from cspr.jobs.app import create_app
from cspr.jobs.db import Database
from cspr.jobs.security import create_token
from cspr.jobs.store import EXPORT_PAGE_JOBS
from cspr.settings import Settings
from fake_bus import FakeBus
from net_helpers import serve_in_thread, wait_until_true

ROBOT = "cogiro-1"
N = EXPORT_PAGE_JOBS + 30  # more than one chunk of the export


@pytest.fixture(scope="module")
def server():
    tmp = Path(tempfile.mkdtemp(prefix="cspr-jobs-reads-"))
    settings = Settings(
        data_dir=tmp, api_write_rate_per_s=10000, api_write_burst=10000, api_read_rate_per_s=0.01, api_read_burst=30
    )
    with serve_in_thread(create_app(settings, bus=FakeBus(), start_scheduler=False)) as port:
        db = Database(f"sqlite:///{tmp / 'cspr-jobs.sqlite'}")
        token = create_token(db, "operator")
        db.close()
        h = {"Authorization": f"Bearer {token}"}
        api = f"http://127.0.0.1:{port}/api/v1"
        httpx.patch(f"{api}/robots/{ROBOT}/queue", json={"paused": True}, headers=h)
        body = {"pick": {"x": 0.5, "y": 0.2, "z": 1.5}, "place": {"x": -0.5, "y": 0, "z": 1.5}, "payload_kg": 30}
        ids = []
        with httpx.Client(headers=h) as c:
            for i in range(N):
                ids.append(c.post(f"{api}/jobs", json={**body, "client_ref": f"r-{i}", "priority": i % 3}).json()["id"])
        yield {"api": api, "h": h, "ids": ids}


def test_queue_is_paged_in_dispatch_order(server):
    api, h = server["api"], server["h"]
    whole = httpx.get(f"{api}/robots/{ROBOT}/queue", headers=h).json()
    assert whole["queued_total"] == N and len(whole["queued"]) == N
    assert sorted(whole["queued"]) == sorted(server["ids"])
    pages = []
    for offset in range(0, N, 100):
        page = httpx.get(f"{api}/robots/{ROBOT}/queue", params={"offset": offset, "limit": 100}, headers=h).json()
        assert page["queued_total"] == N and page["offset"] == offset and page["limit"] == 100
        pages += page["queued"]
    assert pages == whole["queued"]  # the pages are the dispatch order, cut
    r = httpx.get(f"{api}/robots/{ROBOT}/queue", params={"limit": 1001}, headers=h)
    assert r.status_code == 422


def test_export_is_streamed_and_complete(server):
    api, h = server["api"], server["h"]
    with httpx.stream("GET", f"{api}/jobs/export.csv", headers=h) as r:
        assert r.status_code == 200 and r.headers["content-type"].startswith("text/csv")
        assert "content-length" not in r.headers  # streamed (chunked), not built whole
        chunks = list(r.iter_raw())
    rows = list(csv.reader(io.StringIO(b"".join(chunks).decode())))
    assert rows[0][:3] == ["job_id", "client_ref", "robot_id"]
    assert [row[0] for row in rows[1:]] == server["ids"]  # one transition (queued) each, in creation order
    assert all(row[6] == "queued" for row in rows[1:])


def test_reads_are_rate_limited_per_token(server):
    """Sustained 0.01 reads per second, a burst of 30 (the tests above used part of it): then 429, Retry-After."""
    api, h = server["api"], server["h"]
    codes = []
    with httpx.Client(headers=h) as c:
        for _ in range(60):
            codes.append(c.get(f"{api}/whoami").status_code)
    assert codes[0] == 200 and codes[-1] == 429
    r = httpx.get(f"{api}/jobs", headers=h)
    assert r.status_code == 429 and int(r.headers["retry-after"]) >= 1
    assert r.json()["errors"][0]["error_type"] == "rate_limited" and r.json()["message"] == "too many reads"
    # the stop commands are not reads: never limited
    assert httpx.post(f"{api}/robots/{ROBOT}/commands/estop", headers=h).status_code == 200


def test_estop_under_a_read_flood():
    """1 500 queued jobs, 120 concurrent heavy reads (queue, a page of 500 jobs, the export), the read limit off:
    the e-stop's round trip stays short (it was 40.1 s with 120 concurrent /queue reads; 34 ms median, 233 ms p99
    with the reads in the service's threads on the quiet 2-core machine; 7 ms and 24 ms with the read worker
    processes at load 6). The bound here is loose for a shared machine:
    bench/bench_estop.py prints the figures."""
    bench = Path(__file__).resolve().parents[1] / "bench" / "bench_estop.py"
    out = subprocess.run(
        [sys.executable, str(bench), "--jobs", "1500", "--readers", "120", "--probes", "30"],
        capture_output=True,
        text=True,
        timeout=600,
        check=True,
    )
    res = json.loads(out.stdout)
    assert sum(v for k, v in res["flood_answers"].items() if k == "200") >= 60, res  # the flood was served
    # the median, not the tail: on a loaded shared machine the tail is the machine's (quiet p99 is 30-100 ms there)
    assert res["estop_under_flood"]["p50_ms"] < 1000, res


@pytest.mark.parametrize("processes", [2, 0])
def test_heavy_reads_in_worker_processes_answer_the_same(tmp_path, processes):
    """Pages of jobs and the queue read by the read worker processes (or, with 0, the service's own threads):
    the page is byte for byte pydantic's own rendering of the same jobs, a job at a time (so that no single
    native call holds the interpreter lock for milliseconds), and the queue is in dispatch order; a read worker
    killed mid-service is replaced (the next read succeeds)."""
    import os
    import signal

    from cspr.jobs.schemas import JobsPage

    settings = Settings(
        data_dir=tmp_path, api_write_rate_per_s=10000, api_write_burst=10000, api_read_processes=processes
    )
    app = create_app(settings, bus=FakeBus(), start_scheduler=False)
    with serve_in_thread(app) as port:
        db = Database(f"sqlite:///{tmp_path / 'cspr-jobs.sqlite'}")
        h = {"Authorization": f"Bearer {create_token(db, 'operator')}"}
        db.close()
        api = f"http://127.0.0.1:{port}/api/v1"
        body = {"pick": {"x": 0.5, "y": 0.2, "z": 1.5}, "place": {"x": -0.5, "y": 0, "z": 1.5}, "payload_kg": 30}
        with httpx.Client(headers=h, timeout=30) as c:
            c.patch(f"{api}/robots/{ROBOT}/queue", json={"paused": True})
            ids = [
                c.post(f"{api}/jobs", json={**body, "client_ref": f"w-{i}", "priority": i % 2}).json()["id"]
                for i in range(12)
            ]
            raw = c.get(f"{api}/jobs?limit=500").content
            page = JobsPage.model_validate_json(raw)
            assert [j.id for j in page.items] == ids[::-1] and page.total == 12
            assert page.render_json() == page.model_dump_json().encode() == raw
            q = c.get(f"{api}/robots/{ROBOT}/queue?limit=5").json()
            assert q["queued_total"] == 12 and q["queued"] == ([i for k, i in enumerate(ids) if k % 2] + ids[::2])[:5]
            reads = app.state.svc.reads
            assert not reads.ready() if not processes else wait_until_true(reads.ready, 60.0)
            if processes:
                raw = c.get(f"{api}/jobs?limit=500").content  # now from a worker process
                assert raw == page.model_dump_json().encode()
                for pid in list(reads._pool._processes):  # the workers die: this read is served here
                    os.kill(pid, signal.SIGKILL)
                assert c.get(f"{api}/jobs?limit=3").json()["total"] == 12
                assert wait_until_true(reads.ready, 60.0)  # and new workers serve the next ones
                assert c.get(f"{api}/robots/{ROBOT}/queue?limit=5").json()["queued"] == q["queued"]
    empty = JobsPage(items=[], total=0, offset=7, limit=3)
    assert json.loads(empty.render_json()) == {"items": [], "total": 0, "offset": 7, "limit": 3}
