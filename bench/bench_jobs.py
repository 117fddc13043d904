"""Benchmark of the job service (``make bench``): a real ``cspr core`` and a real ``cspr api`` on loopback.

Starts ``python -m cspr core`` (Zenoh on a free port) and ``python -m cspr.jobs api`` (uvicorn on a free port, a
temporary SQLite file: WAL, synchronous=FULL), creates an operator token with ``cspr token create``, pauses the
robot's queue (so every job stays queued and the robot does not move), then measures over HTTP/1.1 keep-alive
(the submitting clients with ``http.client``, the reads with httpx):

- job submissions (``POST /api/v1/jobs``, each validated in full: types and ranges, then the physics of the whole
  path at rest and in motion in one C call (cspr/path_check.h), then committed to disk before the 201) with 1
  client and with 8 concurrent clients, ``--seconds`` each: jobs per second and latency p50/p99/max; the server's
  own validation time is read from its log ("validated in X ms");
- ``GET /api/v1/robots/{id}/capability`` (cached at startup: serialisation only) and ``GET /api/v1/jobs`` (first
  page of 50 with the thousands of jobs just submitted), ``--reads`` requests each; ``GET /health`` as the
  framework's floor.

The write and read rate limits are raised for the run (CSPR_API_WRITE_RATE_PER_S, CSPR_API_WRITE_BURST and the
READ ones): they would otherwise cap one token at 20 writes and 100 reads per second. The clients run in this
process (the stream clients in a child process), on the same machine as the service: on a small machine they take
CPU from it. The machine (CPU model, cores, load average before and after) is printed with the table; the figures
are written to ``out/bench_jobs.json``.

Phases added for issue 15, item 4: the stream (the API's latency, one client submitting and one reading the first
page of jobs, without and then with ``--stream-clients`` WebSocket clients of the robot's stream, and the
telemetry rate each client got) and the list (the database filled to ``--list-jobs`` jobs, then pages of 50 and
500, a deep page and a filtered page).

With ``--database postgresql`` (or ``both``, the default) the same run is made against a throw-away PostgreSQL
server on 127.0.0.1 (tests/pg_server.py: Debian's PostgreSQL, ``make test`` installs it), one after the other.

Usage: python bench/bench_jobs.py [--seconds S] [--clients N] [--reads N] [--database sqlite|postgresql|both]
       [--out out/bench_jobs.json]
       python bench/bench_jobs.py --validation-only N   (plan_job in this process only: N repeats, no service)
"""

from __future__ import annotations

import argparse
import http.client
import itertools
import json
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import httpx
import numpy as np
from bench_machine import machine

ROBOT = "bench-1"
START_TIMEOUT_S = 30.0
#: A feasible job with a 30 kg payload across 1 m: 5 segments, about 100 samples checked at rest and in motion.
JOB = {
    "pick": {"x": 0.5, "y": 0.2, "z": 1.5},
    "place": {"x": -0.5, "y": 0.0, "z": 1.5, "rz": 10},
    "payload_kg": 30,
}


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _children(pid: int) -> list[int]:
    try:
        kids = [int(x) for x in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]
    except OSError:
        return []
    return kids + [g for k in kids for g in _children(k)]


def tree_cpu_s(pid: int) -> float:
    """CPU time [s] (user + system) used so far by process ``pid`` and every process under it (the service's
    worker processes, its read workers), from /proc; 0 where /proc does not tell."""
    tick = os.sysconf("SC_CLK_TCK")
    total = 0.0
    for p in [pid, *_children(pid)]:
        try:
            fields = Path(f"/proc/{p}/stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        total += (int(fields[11]) + int(fields[12])) / tick
    return total


def percentiles_ms(samples_s: list[float]) -> dict:
    a = np.asarray(samples_s) * 1e3
    return {
        "n": len(a),
        "p50": float(np.percentile(a, 50)),
        "p99": float(np.percentile(a, 99)),
        "max": float(a.max()),
    }


class Proc:
    """A subprocess with its output in a log file; stopped with SIGTERM, then SIGKILL."""

    def __init__(self, argv: list[str], env: dict[str, str], log: Path) -> None:
        self.log = log
        self.fh = log.open("wb")
        self.p = subprocess.Popen(argv, env=env, stdout=self.fh, stderr=subprocess.STDOUT)

    def alive(self) -> bool:
        return self.p.poll() is None

    def stop(self) -> None:
        if self.alive():
            self.p.send_signal(signal.SIGTERM)
            try:
                self.p.wait(10)
            except subprocess.TimeoutExpired:
                self.p.kill()
                self.p.wait(5)
        self.fh.close()

    def tail(self) -> str:
        return self.log.read_text(errors="replace")[-3000:]


def wait_until(what: str, check, procs: list[Proc]) -> None:
    end = time.monotonic() + START_TIMEOUT_S
    while True:
        try:
            if check():
                return
        except httpx.HTTPError:
            pass
        for p in procs:
            if not p.alive():
                raise RuntimeError(f"{p.log.name} exited while waiting for {what}:\n{p.tail()}")
        if time.monotonic() > end:
            raise RuntimeError(f"timeout waiting for {what}:\n" + "\n".join(p.tail() for p in procs))
        time.sleep(0.1)


def submit_loop(url: str, headers: dict, prefix: str, until: float, lat: list, codes: dict, lock) -> None:
    """One client: submit jobs back to back until ``until`` (monotonic), over one keep-alive connection of the
    standard library's ``http.client`` (about a third of httpx's CPU per request: the clients share the
    service's 2 cores, and a client's own cost is part of each latency)."""
    mine, mine_codes = [], {}
    host, port = url.removeprefix("http://").split(":")
    conn = http.client.HTTPConnection(host, int(port), timeout=30)
    head = {**headers, "Content-Type": "application/json"}
    try:
        for i in itertools.count():
            if time.monotonic() >= until:
                break
            body = json.dumps({"client_ref": f"{prefix}-{i}", **JOB})
            t0 = time.perf_counter()
            conn.request("POST", "/api/v1/jobs", body=body, headers=head)
            r = conn.getresponse()
            r.read()
            mine.append(time.perf_counter() - t0)
            mine_codes[r.status] = mine_codes.get(r.status, 0) + 1
    finally:
        conn.close()
    with lock:
        lat.extend(mine)
        for k, v in mine_codes.items():
            codes[k] = codes.get(k, 0) + v


def submissions(url: str, headers: dict, clients: int, seconds: float, tag: str, service_pid: int = 0) -> dict:
    """``clients`` concurrent clients submitting for ``seconds``; with ``service_pid``, the CPU the service's
    processes used per request (all their threads and child processes, from /proc)."""
    lat: list[float] = []
    codes: dict[int, int] = {}
    lock = threading.Lock()
    cpu0 = tree_cpu_s(service_pid) if service_pid else 0.0
    t0 = time.monotonic()
    until = t0 + seconds
    threads = [
        threading.Thread(target=submit_loop, args=(url, headers, f"{tag}-c{k}", until, lat, codes, lock))
        for k in range(clients)
    ]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    wall = time.monotonic() - t0
    cpu = tree_cpu_s(service_pid) - cpu0 if service_pid else float("nan")
    created = codes.get(201, 0)
    return {
        "clients": clients,
        "seconds": wall,
        "requests": len(lat),
        "status_codes": {str(k): v for k, v in sorted(codes.items())},
        "jobs_per_s": created / wall,
        "latency_ms": percentiles_ms(lat),
        "service_cpu_ms_per_request": cpu / max(1, len(lat)) * 1e3,
        "service_cpu_cores": cpu / wall,
    }


def idle_cpu_cores(service_pid: int, seconds: float = 3.0) -> float:
    """The service's CPU at rest [cores]: its scheduler's ticks, the telemetry it takes in (40 of the 200 Hz)."""
    cpu0 = tree_cpu_s(service_pid)
    time.sleep(seconds)
    return (tree_cpu_s(service_pid) - cpu0) / seconds


class RawClient:
    """GET over one keep-alive connection of ``http.client`` (a fraction of httpx's CPU per request, which would
    be in each latency and taken from the service's 2 cores)."""

    def __init__(self, url: str, headers: dict) -> None:
        host, port = url.removeprefix("http://").split(":")
        self.conn = http.client.HTTPConnection(host, int(port), timeout=30)
        self.headers = headers

    def get(self, path: str) -> bytes:
        self.conn.request("GET", path, headers=self.headers)
        r = self.conn.getresponse()
        body = r.read()
        if r.status != 200:
            raise RuntimeError(f"GET {path}: {r.status} {body[:300]!r}")
        return body

    def close(self) -> None:
        self.conn.close()


def reads(c: RawClient, path: str, n: int, max_s: float = 5.0, service_pid: int = 0) -> dict:
    """``n`` GETs of ``path`` one after the other (at most ``max_s``): latency, size, and with ``service_pid`` the
    service's CPU per request (its read workers included)."""
    lat = []
    end = time.monotonic() + max_s
    size = 0
    cpu0 = tree_cpu_s(service_pid) if service_pid else 0.0
    for _ in range(n):
        t0 = time.perf_counter()
        body = c.get(path)
        lat.append(time.perf_counter() - t0)
        size = len(body)
        if time.monotonic() > end:
            break
    cpu = tree_cpu_s(service_pid) - cpu0 if service_pid else float("nan")
    return {
        "path": path,
        "bytes": size,
        "latency_ms": percentiles_ms(lat),
        "service_cpu_ms_per_request": cpu / len(lat) * 1e3,
    }


def validation_times_ms(api_log: Path, skip: int, counts: list[int]) -> list[dict]:
    """The server's own "validated in X ms" figures (one line per 201), split in phases of ``counts`` lines after
    the first ``skip`` (the warm-up); with each phase's group commits ("committed with N in Y ms": the jobs per
    transaction, mean over the jobs, and the transaction's time from BEGIN to COMMIT returned)."""
    text = api_log.read_text(errors="replace")
    found = [
        (float(v), int(n), float(c))
        for v, n, c in re.findall(r"validated in ([0-9.]+) ms, committed with (\d+) in ([0-9.]+) ms", text)
    ]
    if not found:  # a service from before the group commit
        found = [(float(v), 1, float("nan")) for v in re.findall(r"validated in ([0-9.]+) ms", text)]
    out, i = [], skip
    for n in counts:
        ph = found[i : i + n]
        i += n
        if not ph:
            out.append({"n": 0})
            continue
        fig = percentiles_ms([v / 1e3 for v, _, _ in ph])
        fig["jobs_per_commit_mean"] = float(np.mean([b for _, b, _ in ph]))
        fig["commit_ms"] = percentiles_ms([c / 1e3 for _, _, c in ph])
        out.append(fig)
    return out


def in_process_validation_ms(repeats: int = 30) -> dict:
    """plan_job of the same job in this process (no HTTP, no database): the reference for the server's figure.
    ``path_check_ms``: the C path check alone (cspr/path_check.h: timing, inverse dynamics and both tension
    distributions of every sample, one call)."""
    from cspr.jobs.capability import planning_robot
    from cspr.jobs.planning import plan_job
    from cspr.jobs.schemas import JobCreate

    robot = planning_robot("cogiro")
    job = JobCreate.model_validate({"client_ref": "ref", **JOB})
    plan = plan_job(robot, job)
    ts, cs = [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        p = plan_job(robot, job)
        ts.append(time.perf_counter() - t0)
        cs.append(p.timings["path_check_ms"] * 1e-3)
    return {**percentiles_ms(ts), "poses_checked": plan.samples, "path_check_ms": percentiles_ms(cs)}


def dynamic_refusal_ms(repeats: int = 10) -> dict:
    """plan_job of a job feasible at rest but not at its speed (500 kg at 1 m/s, a control service at 2 m/s^2):
    the refusal with its speed hint (bisection over the speed: about a dozen path checks)."""
    from cspr.jobs.capability import planning_robot
    from cspr.jobs.planning import JobRejectedError, plan_job
    from cspr.jobs.schemas import JobCreate
    from cspr.simulation import MotionLimits

    robot = planning_robot("cogiro")
    body = {**JOB, "place": {"x": -0.5, "y": -0.3, "z": 1.6, "rz": 10}, "payload_kg": 500, "speed_m_s": 1.0}
    job = JobCreate.model_validate({"client_ref": "ref", **body})
    ts, hint = [], ""
    for _ in range(repeats):
        t0 = time.perf_counter()
        try:
            plan_job(robot, job, limits=MotionLimits(a_max_lin=2.0))
        except JobRejectedError as exc:
            hint = exc.errors[0].hint
        ts.append(time.perf_counter() - t0)
    return {**percentiles_ms(ts), "hint": hint}


def validation_only(repeats: int) -> int:
    """``--validation-only``: the in-process figures alone (no service, no database)."""
    host = machine()
    ok = in_process_validation_ms(repeats)
    refused = dynamic_refusal_ms(max(3, repeats // 50))
    host["loadavg_after"] = [round(x, 2) for x in os.getloadavg()]

    def lat(p: dict) -> str:
        return f"p50 {p['p50']:.3f} ms  p99 {p['p99']:.3f} ms  max {p['max']:.3f} ms  (n={p['n']})"

    print(f"machine: {host['cpu']}, {host['cores']} cores, load {host['loadavg_before']} -> {host['loadavg_after']}")
    print(f"validation in-process (plan_job, 5 segments, {ok['poses_checked']} samples): {lat(ok)}")
    print(f"  of which the C path check: {lat(ok['path_check_ms'])}")
    print(f"refusal at speed with the speed hint: {lat(refused)}  ({refused['hint']})")
    return 0


def seed_jobs(database_url: str, total: int) -> float:
    """Fill the job database up to ``total`` jobs (the bench job, queued), in transactions of 500 through the
    store's group commit (from this process, while the service runs); the seconds it took."""
    from cspr.jobs.capability import planning_robot
    from cspr.jobs.db import Database
    from cspr.jobs.planning import plan_job
    from cspr.jobs.schemas import JobCreate
    from cspr.jobs.store import JobStore

    t0 = time.monotonic()
    db = Database(database_url, run_migrations=False)
    try:
        with db.read_session() as s:
            from cspr.jobs.models import Job
            from sqlalchemy import func, select

            have = s.scalar(select(func.count()).select_from(Job)) or 0
        plan = plan_job(planning_robot("cogiro"), JobCreate.model_validate({"client_ref": "seed", **JOB}))
        try:
            from cspr.jobs.store import GroupCommitter
        except ImportError:  # a service from before the group commit (the bench's "before" runs): one by one
            store = JobStore(db)
            for i in range(have, total):
                store.submit(JobCreate.model_validate({"client_ref": f"seed-{i}", **JOB}), ROBOT, plan, "bench")
            return time.monotonic() - t0
        committer = GroupCommitter(db)
        try:
            for start in range(have, total, 500):
                batch = [
                    JobStore.pending(JobCreate.model_validate({"client_ref": f"seed-{i}", **JOB}), ROBOT, plan, "bench")
                    for i in range(start, min(total, start + 500))
                ]
                committer.commit_batch(batch)
                assert all(it.outcome and it.outcome[0] == "created" for it in batch)
        finally:
            committer.stop()
    finally:
        db.close()
    return time.monotonic() - t0


def list_reads(c: RawClient, n: int, service_pid: int) -> dict:
    """``GET /api/v1/jobs`` pages on the full database: the first page (50), 500 per page, a deep page, a
    filtered page; ``n`` requests each (at most 5 s each)."""
    return {
        "page_50": reads(c, "/api/v1/jobs", n, service_pid=service_pid),
        "page_500": reads(c, "/api/v1/jobs?limit=500", max(10, n // 10), service_pid=service_pid),
        "page_50_offset_5000": reads(c, "/api/v1/jobs?offset=5000", n, service_pid=service_pid),
        "page_50_queued_of_robot": reads(c, f"/api/v1/jobs?state=queued&robot_id={ROBOT}", n, service_pid=service_pid),
    }


async def _stream_clients(url: str, token: str, clients: int, seconds: float) -> list[dict]:
    """``clients`` WebSocket clients of the robot's stream for ``seconds``: frames and bytes each received."""
    import asyncio

    from websockets.asyncio.client import connect

    ws_url = url.replace("http://", "ws://") + f"/api/v1/robots/{ROBOT}/stream?token={token}"

    async def one() -> dict:
        n_tel = n_ev = size = 0
        async with connect(ws_url, max_size=None) as ws:
            end = time.monotonic() + seconds
            t_first = None
            while (left := end - time.monotonic()) > 0:
                try:
                    raw = await asyncio.wait_for(ws.recv(), timeout=left)
                except TimeoutError:
                    break
                size += len(raw)
                if t_first is None:
                    t_first = time.monotonic()
                if json.loads(raw)["type"] == "telemetry":
                    n_tel += 1
                else:
                    n_ev += 1
            span = end - (t_first or end)
        return {"telemetry": n_tel, "events": n_ev, "bytes": size, "telemetry_per_s": n_tel / span if span else 0.0}

    return list(await asyncio.gather(*(one() for _ in range(clients))))


def stream_worker(argv: list[str]) -> int:
    """``--stream-worker URL TOKEN CLIENTS SECONDS``: the stream clients in a process of their own (their
    decoding does not take the measuring process's interpreter); prints their figures as JSON."""
    import asyncio

    url, token, clients, seconds = argv[0], argv[1], int(argv[2]), float(argv[3])
    print(json.dumps(asyncio.run(_stream_clients(url, token, clients, seconds))), flush=True)
    return 0


def api_probe(url: str, headers: dict, seconds: float, tag: str) -> dict:
    """The API under test while something else runs: one client submitting, one reading the first page of
    jobs, for ``seconds``."""
    lat: list[float] = []
    codes: dict[int, int] = {}
    lock = threading.Lock()
    until = time.monotonic() + seconds
    t_sub = threading.Thread(target=submit_loop, args=(url, headers, tag, until, lat, codes, lock))
    t_sub.start()
    read_lat: list[float] = []
    with httpx.Client(base_url=url, headers=headers, timeout=30) as c:
        while time.monotonic() < until:
            t0 = time.perf_counter()
            c.get("/api/v1/jobs").raise_for_status()
            read_lat.append(time.perf_counter() - t0)
    t_sub.join()
    return {
        "submit_jobs_per_s": codes.get(201, 0) / seconds,
        "submit_latency_ms": percentiles_ms(lat),
        "list_latency_ms": percentiles_ms(read_lat),
    }


def stream_phase(url: str, headers: dict, token: str, clients: int, seconds: float) -> dict:
    """The API's latency without, then with ``clients`` stream clients (in a subprocess), and the stream's
    delivered rate per client."""
    quiet = api_probe(url, headers, seconds, "probe-quiet")
    worker = subprocess.Popen(
        [sys.executable, __file__, "--stream-worker", url, token, str(clients), str(seconds + 2.0)],
        stdout=subprocess.PIPE,
        text=True,
    )
    time.sleep(1.5)  # the clients connect
    loaded = api_probe(url, headers, seconds, "probe-stream")
    out, _ = worker.communicate(timeout=seconds + 60)
    per_client = json.loads(out)
    rates = [c["telemetry_per_s"] for c in per_client]
    return {
        "clients": clients,
        "without_stream": quiet,
        "with_stream": loaded,
        "telemetry_per_s_per_client": {"min": min(rates), "mean": float(np.mean(rates)), "max": max(rates)},
        "bytes_per_s_all_clients": sum(c["bytes"] for c in per_client) / (seconds + 0.5),
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=10.0, help="duration of each submission phase [s]")
    ap.add_argument("--clients", type=int, default=8, help="concurrent clients of the second phase")
    ap.add_argument("--reads", type=int, default=300, help="requests of each read kind (at most 5 s each)")
    ap.add_argument("--warmup", type=int, default=20, help="submissions before measuring")
    ap.add_argument("--database", choices=("sqlite", "postgresql", "both"), default="both")
    ap.add_argument("--workers", type=int, default=1, help="worker processes of the job service (CSPR_API_WORKERS)")
    ap.add_argument("--list-jobs", type=int, default=10000, help="jobs stored for the list phase (0: no phase)")
    ap.add_argument("--stream-clients", type=int, default=20, help="stream clients of the stream phase (0: none)")
    ap.add_argument("--stream-seconds", type=float, default=5.0, help="duration of each stream phase [s]")
    ap.add_argument("--out", type=Path, default=Path("out/bench_jobs.json"))
    ap.add_argument(
        "--validation-only", type=int, metavar="N", default=0, help="only the in-process validation, N repeats"
    )
    if sys.argv[1:2] == ["--stream-worker"]:
        return stream_worker(sys.argv[2:])
    args = ap.parse_args()
    if args.validation_only:
        return validation_only(args.validation_only)
    kinds = ("sqlite", "postgresql") if args.database == "both" else (args.database,)
    results = {}
    for kind in kinds:
        if kind == "postgresql":
            sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
            from pg_server import PostgresServer

            with PostgresServer() as pg:
                results[kind] = measure(args, kind, pg.create_database("bench"))
        else:
            results[kind] = measure(args, kind, None)
    out = results[kinds[0]] if len(kinds) == 1 else {"by_database": results}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=2) + "\n")
    print(f"\nwritten {args.out}")
    return 0


def measure(args: argparse.Namespace, kind: str, database_url: str | None) -> dict:
    """One whole run against one database; prints its table, returns its figures."""
    t_start = time.monotonic()
    host = machine()
    tmp = Path(tempfile.mkdtemp(prefix="cspr-bench-jobs-"))
    zport, hport = free_port(), free_port()
    base_env = {k: v for k, v in os.environ.items() if not k.startswith("CSPR_")}
    base_env["PYTHONUNBUFFERED"] = "1"
    api_env = {
        **base_env,
        "CSPR_DATA_DIR": str(tmp),
        "CSPR_API_ZENOH_CONNECT": f"tcp/127.0.0.1:{zport}",
        "CSPR_API_ROBOTS": ROBOT,
        "CSPR_API_WRITE_RATE_PER_S": "100000",
        "CSPR_API_WRITE_BURST": "100000",
        "CSPR_API_READ_RATE_PER_S": "100000",  # the read limit too: it would cap the read phases at 100 /s
        "CSPR_API_READ_BURST": "100000",
        "CSPR_API_WORKERS": str(args.workers),
    }
    if database_url:
        api_env["CSPR_DATABASE_URL"] = database_url
    url = f"http://127.0.0.1:{hport}"
    procs: list[Proc] = []
    try:
        core = Proc(
            [sys.executable, "-m", "cspr", "core", "--robot-id", ROBOT, "--listen", f"tcp/127.0.0.1:{zport}"],
            base_env,
            tmp / "core.log",
        )
        procs.append(core)
        token = subprocess.run(
            [sys.executable, "-m", "cspr", "token", "create", "--role", "operator", "--name", "bench"],
            env=api_env,
            capture_output=True,
            text=True,
            check=True,
            timeout=60,
        ).stdout.strip()
        assert token.startswith("cspr_"), token
        api = Proc([sys.executable, "-m", "cspr.jobs", "api", "--port", str(hport)], api_env, tmp / "api.log")
        procs.append(api)
        h = {"Authorization": f"Bearer {token}"}
        wait_until("the job service", lambda: httpx.get(f"{url}/health", timeout=0.5).status_code == 200, procs)
        # every worker up (each logs it), so that none is still starting (and taking CPU) while measuring
        up = lambda: api.log.read_text(errors="replace").count("job service up") >= args.workers  # noqa: E731
        wait_until("every worker", up, procs)
        wait_until(
            "the robot",
            lambda: httpx.get(f"{url}/api/v1/robots/{ROBOT}", headers=h, timeout=3).json()["alive"],
            procs,
        )
        t_ready = time.monotonic() - t_start
        with httpx.Client(base_url=url, headers=h, timeout=30) as c:
            q = c.patch(f"/api/v1/robots/{ROBOT}/queue", json={"paused": True})
            q.raise_for_status()
            assert q.json()["paused"], q.text
            for i in range(args.warmup):
                r = c.post("/api/v1/jobs", json={"client_ref": f"warm-{i}", **JOB})
                assert r.status_code == 201, r.text
            time.sleep(3.0)  # the read worker processes finish starting (each imports for ~1-2 s of CPU)
            idle = idle_cpu_cores(api.p.pid)
            single = submissions(url, h, 1, args.seconds, "one", api.p.pid)
            multi = submissions(url, h, args.clients, args.seconds, "many", api.p.pid)
            raw = RawClient(url, h)
            read = {
                "health": reads(raw, "/health", args.reads),
                "capability": reads(raw, f"/api/v1/robots/{ROBOT}/capability", args.reads),
                "job_list": reads(raw, "/api/v1/jobs", args.reads, service_pid=api.p.pid),
            }
            raw.close()
            queue = c.get(f"/api/v1/robots/{ROBOT}/queue").json()
            robot = c.get(f"/api/v1/robots/{ROBOT}").json()
            total = c.get("/api/v1/jobs", params={"limit": 1}).json()["total"]
        created = args.warmup + single["status_codes"].get("201", 0) + multi["status_codes"].get("201", 0)
        checks = {
            "jobs_in_database": total,
            "jobs_created": created,
            "queued": queue["queued_total"],
            "active": queue["active"],
            "robot_mode_after": robot["state"]["mode"] if robot["state"] else None,
        }
        assert total == created == queue["queued_total"] and queue["active"] is None, checks
        n1, n8 = single["status_codes"].get("201", 0), multi["status_codes"].get("201", 0)
        single["server_validation_ms"], multi["server_validation_ms"] = validation_times_ms(
            api.log, args.warmup, [n1, n8]
        )
        reference = in_process_validation_ms()  # the core still runs: same conditions
        stream = stream_phase(url, h, token, args.stream_clients, args.stream_seconds) if args.stream_clients else None
        listing = None
        if args.list_jobs:
            seed_s = seed_jobs(database_url or f"sqlite:///{tmp / 'cspr-jobs.sqlite'}", args.list_jobs)
            raw = RawClient(url, h)
            listing = {"seed_s": seed_s, **list_reads(raw, args.reads, api.p.pid)}
            listing["total"] = json.loads(raw.get("/api/v1/jobs?limit=1"))["total"]
            raw.close()
    finally:
        for p in reversed(procs):
            p.stop()
    host["loadavg_after"] = [round(x, 2) for x in os.getloadavg()]
    shutil.rmtree(tmp, ignore_errors=True)

    def lat(p: dict) -> str:
        return f"p50 {p['p50']:.2f} ms  p99 {p['p99']:.2f} ms  max {p['max']:.2f} ms  (n={p['n']})"

    rows = [
        ("machine", f"{host['cpu']}, {host['cores']} cores, load {host['loadavg_before']} -> {host['loadavg_after']}"),
        ("start-up", f"core + job service ready in {t_ready:.1f} s"),
    ]
    for name, ph in (("submit, 1 client", single), (f"submit, {args.clients} clients", multi)):
        codes = ", ".join(f"{k}: {v}" for k, v in ph["status_codes"].items())
        rows.append((name, f"{ph['jobs_per_s']:.1f} jobs/s over {ph['seconds']:.1f} s  ({codes})"))
        rows.append(("  latency", lat(ph["latency_ms"])))
        rows.append(
            (
                "  service CPU",
                f"{ph['service_cpu_ms_per_request']:.2f} ms per request, {ph['service_cpu_cores']:.2f} cores "
                f"(at rest {idle:.2f} cores)",
            )
        )
        if ph["server_validation_ms"].get("n"):
            v = ph["server_validation_ms"]
            rows.append(("  of which validation", lat(v) + "  (the server's log)"))
            rows.append(
                ("  group commit", f"{v['jobs_per_commit_mean']:.1f} jobs per transaction, " + lat(v["commit_ms"]))
            )
    rows += [
        ("validation in-process", lat(reference) + f"  ({reference['poses_checked']} poses; no HTTP, no database)"),
        ("  of which the C path check", lat(reference["path_check_ms"])),
        ("GET capability", lat(read["capability"]["latency_ms"]) + f"  {read['capability']['bytes']} B"),
        (
            "GET job list",
            lat(read["job_list"]["latency_ms"]) + f"  50 of {total} jobs, {read['job_list']['bytes'] / 1e3:.0f} kB",
        ),
        ("GET health", lat(read["health"]["latency_ms"])),
        ("after", f"{checks['queued']} jobs queued, none dispatched, robot {checks['robot_mode_after']}"),
    ]
    if stream:
        for name, key in (
            ("without stream", "without_stream"),
            (f"with {stream['clients']} stream clients", "with_stream"),
        ):
            ph = stream[key]
            rows.append((name, f"submit 1 client {ph['submit_jobs_per_s']:.1f} jobs/s, {lat(ph['submit_latency_ms'])}"))
            rows.append(("  GET job list meanwhile", lat(ph["list_latency_ms"])))
        r = stream["telemetry_per_s_per_client"]
        rows.append(
            (
                "  stream delivered",
                f"telemetry per client min {r['min']:.1f} mean {r['mean']:.1f} max {r['max']:.1f} /s, "
                f"{stream['bytes_per_s_all_clients'] / 1e3:.0f} kB/s to all",
            )
        )
    if listing:
        rows.append(("list phase", f"{listing['total']} jobs stored (seeded in {listing['seed_s']:.1f} s)"))
        for key in ("page_50", "page_500", "page_50_offset_5000", "page_50_queued_of_robot"):
            ph = listing[key]
            rows.append(
                (
                    f"  GET {ph['path']}",
                    lat(ph["latency_ms"])
                    + f"  {ph['bytes'] / 1e3:.0f} kB, service CPU {ph['service_cpu_ms_per_request']:.1f} ms",
                )
            )
    width = max(len(k) for k, _ in rows)
    store = "SQLite WAL + synchronous=FULL" if kind == "sqlite" else "PostgreSQL 15 on 127.0.0.1 (fsync on)"
    procs_text = f"{args.workers} worker processes" if args.workers > 1 else "one process"
    print(f"\nJob service (uvicorn, {procs_text}, {store}, loopback HTTP/1.1 keep-alive, queue paused):")
    for k, v in rows:
        print(f"  {k:<{width}}  {v}")
    result = {
        "database": kind,
        "machine": host,
        "startup_s": t_ready,
        "workers": args.workers,
        "service_idle_cpu_cores": idle,
        "job": JOB,
        "submit_1_client": single,
        f"submit_{args.clients}_clients": multi,
        "validation_in_process_ms": reference,
        "reads": read,
        "stream": stream,
        "list": listing,
        "checks": checks,
        "total_s": time.monotonic() - t_start,
    }
    print(f"  (whole run {result['total_s']:.0f} s)")
    return result


if __name__ == "__main__":
    raise SystemExit(main())
