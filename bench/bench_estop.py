"""REST e-stop latency under a flood of heavy reads (issue 12, defect 2): a real ``cspr core`` and a real
``cspr.jobs api`` on loopback, a temporary SQLite file holding ``--jobs`` queued jobs (the queue paused: the robot
does not move).

A flood process keeps ``--readers`` requests in flight at once (asyncio, HTTP/1.1 keep-alive), cycling over the
heavy reads ``GET /robots/{id}/queue``, ``GET /jobs?limit=500`` and ``GET /jobs/export.csv``; meanwhile this
process sends ``--probes`` ``POST /robots/{id}/commands/estop`` one after the other (0.1 s apart) and times each
round trip (the robot's answer included: 200, or 409 once it is e-stopped). The same probes are timed before the
flood. The read rate limit is off for the run (``CSPR_API_READ_RATE_PER_S``), so that the flood reaches the
service: with it on, one token's flood is mostly answered 429 at once. Prints p50 / p99 / max [ms] and the flood's
request count; ``--json`` writes them.

Usage: python bench/bench_estop.py [--jobs 1500] [--readers 120] [--probes 50] [--json out/bench_estop.json]
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import httpx

ROBOT = "cogiro-1"
HEAVY = ("/api/v1/robots/{robot}/queue", "/api/v1/jobs?limit=500", "/api/v1/jobs/export.csv")


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def fill(data_dir: Path, jobs: int) -> str:
    """A job database with ``jobs`` queued jobs (one plan, computed once) and an operator token."""
    from cspr.jobs.capability import planning_robot
    from cspr.jobs.db import Database, database_url
    from cspr.jobs.planning import plan_job
    from cspr.jobs.schemas import JobCreate
    from cspr.jobs.security import create_token
    from cspr.jobs.store import JobStore
    from cspr.settings import Settings

    db = Database(database_url(Settings(data_dir=data_dir)))
    store = JobStore(db)
    store.ensure_queue_rows([ROBOT])
    store.update_queue(ROBOT, paused=True)
    body = {
        "client_ref": "x",
        "pick": {"x": 0.5, "y": 0.2, "z": 1.5},
        "place": {"x": -0.5, "y": 0.0, "z": 1.5},
        "payload_kg": 30.0,
    }
    plan = plan_job(planning_robot("cogiro"), JobCreate(**body))
    for i in range(jobs):
        store.submit(JobCreate(**{**body, "client_ref": f"flood-{i}"}), ROBOT, plan, "bench")
    token = create_token(db, "operator", "bench")
    db.close()
    return token


async def _flood(base: str, token: str, readers: int, seconds: float) -> dict:
    h = {"Authorization": f"Bearer {token}"}
    counts: dict[str, int] = {}
    end = time.monotonic() + seconds
    limits = httpx.Limits(max_connections=readers, max_keepalive_connections=readers)
    async with httpx.AsyncClient(base_url=base, headers=h, timeout=120.0, limits=limits) as client:

        async def reader(k: int) -> None:
            i = k
            while time.monotonic() < end:
                path = HEAVY[i % len(HEAVY)].format(robot=ROBOT)
                i += 1
                try:
                    r = await client.get(path)
                    counts[str(r.status_code)] = counts.get(str(r.status_code), 0) + 1
                except httpx.HTTPError as exc:
                    counts[type(exc).__name__] = counts.get(type(exc).__name__, 0) + 1

        await asyncio.gather(*(reader(k) for k in range(readers)))
    return counts


def probe(base: str, token: str, n: int) -> list[float]:
    """``n`` e-stops one after the other: round-trip times [s]."""
    out = []
    with httpx.Client(base_url=base, headers={"Authorization": f"Bearer {token}"}, timeout=120.0) as c:
        for _ in range(n):
            t0 = time.perf_counter()
            r = c.post(f"/api/v1/robots/{ROBOT}/commands/estop")
            out.append(time.perf_counter() - t0)
            assert r.status_code in (200, 409), (r.status_code, r.text)
            time.sleep(0.1)
    return out


def stats(xs: list[float]) -> dict:
    ys = sorted(xs)
    return {
        "n": len(ys),
        "p50_ms": round(ys[len(ys) // 2] * 1e3, 1),
        "p99_ms": round(ys[min(len(ys) - 1, int(0.99 * len(ys)))] * 1e3, 1),
        "max_ms": round(ys[-1] * 1e3, 1),
    }


def run(jobs: int, readers: int, probes: int) -> dict:
    tmp = Path(tempfile.mkdtemp(prefix="cspr-bench-estop-"))
    t0 = time.monotonic()
    token = fill(tmp, jobs)
    fill_s = time.monotonic() - t0
    zport, hport = _free_port(), _free_port()
    env = {k: v for k, v in os.environ.items() if not k.startswith("CSPR_")}
    env.update(
        PYTHONUNBUFFERED="1",
        CSPR_DATA_DIR=str(tmp),
        CSPR_API_ZENOH_CONNECT=f"tcp/127.0.0.1:{zport}",
        CSPR_API_ROBOTS=ROBOT,
        CSPR_API_READ_RATE_PER_S="100000",
        CSPR_API_READ_BURST="100000",
        CSPR_LOG_LEVEL="WARNING",
    )
    logs = [open(tmp / f"{n}.log", "wb") for n in ("core", "api")]
    core = subprocess.Popen(
        [sys.executable, "-m", "cspr", "core", "--robot-id", ROBOT, "--listen", f"tcp/127.0.0.1:{zport}"],
        env=env,
        stdout=logs[0],
        stderr=subprocess.STDOUT,
    )
    api = subprocess.Popen(
        [sys.executable, "-m", "cspr.jobs", "api", "--port", str(hport)],
        env=env,
        stdout=logs[1],
        stderr=subprocess.STDOUT,
    )
    base = f"http://127.0.0.1:{hport}"
    try:
        end = time.monotonic() + 90
        while True:
            try:
                r = httpx.post(
                    f"{base}/api/v1/robots/{ROBOT}/commands/estop",
                    headers={"Authorization": f"Bearer {token}"},
                    timeout=5,
                )
                if r.status_code in (200, 409):
                    break
            except httpx.HTTPError:
                pass
            assert time.monotonic() < end and api.poll() is None, (tmp / "api.log").read_text()[-2000:]
            time.sleep(0.2)
        quiet = probe(base, token, max(10, probes // 2))
        seconds = 3.0 + probes * 0.15
        flood = subprocess.Popen(
            [sys.executable, __file__, "--flood", base, token, str(readers), str(seconds)],
            stdout=subprocess.PIPE,
            text=True,
        )
        time.sleep(2.0)  # the flood builds up
        loaded = probe(base, token, probes)
        counts = json.loads(flood.communicate(timeout=seconds + 180)[0] or "{}")
    finally:
        for p in (api, core):
            p.terminate()
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                p.kill()
        for f in logs:
            f.close()
    return {
        "jobs_queued": jobs,
        "fill_s": round(fill_s, 1),
        "readers": readers,
        "estop_quiet": stats(quiet),
        "estop_under_flood": stats(loaded),
        "flood_answers": counts,
        "load_average": os.getloadavg(),
    }


def main() -> None:
    if len(sys.argv) > 1 and sys.argv[1] == "--flood":
        _, _, base, token, readers, seconds = sys.argv
        print(json.dumps(asyncio.run(_flood(base, token, int(readers), float(seconds)))))
        return
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--jobs", type=int, default=1500)
    ap.add_argument("--readers", type=int, default=120)
    ap.add_argument("--probes", type=int, default=50)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()
    out = run(args.jobs, args.readers, args.probes)
    print(json.dumps(out, indent=2))
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
