"""The fault-injection soak: the whole system under repeated faults, with loss counts.

It starts, all on 127.0.0.1: a throw-away PostgreSQL server (or uses ``--database-url``), one Zenoh router
(``python -m cspr.bus.router``), two simulated robots (``cspr core --mode client``; robot 2 reaches the router
through a TCP proxy of this process, so that its link can be cut), and two job-service instances (``cspr api``) on
the one database. Jobs stream in through both instances while a seeded random schedule injects, one at a time:
``kill_core`` (SIGKILL a control service, restart it), ``kill_api`` (SIGKILL a job-service instance, restart it),
``kill_router`` (SIGKILL the router, restart it), ``cut_link`` (robot 2's link to the router dropped, then
restored), ``flood`` (malformed and unauthorised requests), ``estop`` (an e-stop on the bus directly, then a
reset). An "operator" loop acknowledges held queues, resets faulted robots and requeues some interrupted jobs.

At the end (``--seconds``, then a bounded drain) it prints one JSON line (its last line) and writes it to
``--out``. How the counts are measured:

- ``lost``: jobs the API acknowledged (201/200 with an id) that the store no longer knows at the end;
  ``unfinished``: known jobs still queued/dispatched/running after the drain.
- ``run_twice``: jobs whose history (the store's transitions) entered ``running`` more often than 1 + the number of
  operator requeues; ``motions_loaded_twice``: bus motions ``<job>.<leg>`` loaded (``mode ready`` event) more often
  than 1 + the job's requeues (a lower bound: the soak's own subscriber misses events while the router is down).
- ``tension_out_of_bounds``: telemetry samples whose commanded tension of some cable lies outside
  [t_min - 1e-6, t_max + 1e-6] N of that sample (``tension_samples`` of them checked).
- ``estops_sent``: e-stops sent on ``cspr/<id>/cmd/estop`` to a running control service with its link up;
  ``estops_honoured``: those acknowledged (accepted, mode ``estopped``) and seen as mode ``estopped`` in telemetry.
- ``api_5xx``: responses with a status >= 500 from either instance (refused connections while an instance is down
  are ``api_unreachable``).
- ``longest_undispatched_s``: the longest time a robot had no live dispatch-lease holder (polled every 0.25 s in
  the database: lease unexpired and its holder one of the running instances).
"""

from __future__ import annotations

import argparse
import contextlib
import datetime as dt
import glob
import json
import logging
import os
import random
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections import Counter
from pathlib import Path

import httpx

log = logging.getLogger("cspr.soak")

ROBOTS = ("soak-1", "soak-2")
LEASE_S = 5.0
DONE = {"succeeded", "failed", "cancelled", "interrupted"}
TENSION_EPS_N = 1e-6
FAULT_KINDS = ("kill_core", "kill_api", "kill_router", "cut_link", "flood", "estop")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def child_env(**extra: str) -> dict[str, str]:
    """This process's environment without CSPR_* variables, plus extra (each child gets exactly its settings)."""
    e = {k: v for k, v in os.environ.items() if not k.startswith("CSPR_")}
    e["PYTHONUNBUFFERED"] = "1"
    e.update(extra)
    return e


class Proc:
    """A child process with a log file; ``kill()`` is SIGKILL (a crash), ``stop()`` SIGTERM then SIGKILL."""

    def __init__(self, name: str, argv: list[str], env: dict[str, str], logdir: Path) -> None:
        self.name, self.argv, self.env = name, argv, env
        self.log = logdir / f"{name}.log"
        self.p: subprocess.Popen | None = None

    def start(self) -> None:
        with self.log.open("ab") as fh:
            self.p = subprocess.Popen(
                self.argv, env=self.env, stdout=fh, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL
            )

    def alive(self) -> bool:
        return self.p is not None and self.p.poll() is None

    def kill(self) -> None:
        if self.alive():
            assert self.p is not None
            self.p.kill()
            self.p.wait(10)

    def stop(self) -> None:
        if self.alive():
            assert self.p is not None
            self.p.terminate()
            try:
                self.p.wait(10)
            except subprocess.TimeoutExpired:
                self.p.kill()
                self.p.wait(5)


class Postgres:
    """A throw-away PostgreSQL server (Debian's binaries), trust auth, 127.0.0.1 only."""

    def __init__(self, root: Path) -> None:
        found = sorted(glob.glob("/usr/lib/postgresql/*/bin/initdb"), key=lambda p: int(Path(p).parent.parent.name))
        if not found:
            raise RuntimeError("PostgreSQL is not installed (make system-deps installs Debian's postgresql)")
        self.bin = Path(found[-1]).parent
        self.root, self.port = root, free_port()
        self.user = "postgres" if os.geteuid() == 0 else None
        self.p: subprocess.Popen | None = None

    def _run(self, *argv: str | Path) -> None:
        subprocess.run([str(a) for a in argv], user=self.user, capture_output=True, timeout=120, check=True)

    def start(self) -> str:
        data, sock = self.root / "pgdata", self.root / "pgsock"
        sock.mkdir()
        if self.user:
            shutil.chown(self.root, self.user)
            shutil.chown(sock, self.user)
        self._run(self.bin / "initdb", "-D", data, "-U", "cspr", "--auth=trust", "-E", "UTF8", "--no-sync")
        with (self.root / "postgres.log").open("ab") as fh:
            self.p = subprocess.Popen(
                [
                    str(self.bin / "postgres"),
                    "-D",
                    str(data),
                    "-h",
                    "127.0.0.1",
                    "-p",
                    str(self.port),
                    "-k",
                    str(sock),
                    "-c",
                    "max_connections=200",
                ],
                user=self.user,
                stdout=fh,
                stderr=subprocess.STDOUT,
            )
        end = time.monotonic() + 30
        ready = [str(self.bin / "pg_isready"), "-h", "127.0.0.1", "-p", str(self.port)]
        while subprocess.run(ready, capture_output=True).returncode:
            if time.monotonic() > end or self.p.poll() is not None:
                raise RuntimeError("postgres did not start (see its log in the soak's folder)")
            time.sleep(0.1)
        self._run(self.bin / "createdb", "-h", "127.0.0.1", "-p", str(self.port), "-U", "cspr", "soak")
        return f"postgresql+psycopg://cspr@127.0.0.1:{self.port}/soak"

    def stop(self) -> None:
        if self.p and self.p.poll() is None:
            self.p.send_signal(signal.SIGINT)
            try:
                self.p.wait(20)
            except subprocess.TimeoutExpired:
                self.p.kill()


class LinkProxy:
    """A TCP proxy 127.0.0.1:port -> the router; ``cut()`` closes every connection and refuses new ones until
    ``restore()`` (the robot's link to the router is dropped as a pulled cable would)."""

    def __init__(self, target_port: int) -> None:
        self.port, self.target = free_port(), target_port
        self._conns: list[socket.socket] = []
        self._lock = threading.Lock()
        self._srv: socket.socket | None = None
        self._stop = threading.Event()

    def restore(self) -> None:
        srv = socket.socket()
        srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        srv.bind(("127.0.0.1", self.port))
        srv.listen(8)
        self._srv = srv
        threading.Thread(target=self._accept, args=(srv,), daemon=True).start()

    def cut(self) -> None:
        srv, self._srv = self._srv, None
        if srv is not None:
            with contextlib.suppress(OSError):
                srv.shutdown(socket.SHUT_RDWR)
            srv.close()
        with self._lock:
            conns, self._conns = self._conns, []
        for c in conns:
            with contextlib.suppress(OSError):
                c.shutdown(socket.SHUT_RDWR)
            c.close()

    def _accept(self, srv: socket.socket) -> None:
        while True:
            try:
                a, _ = srv.accept()
            except OSError:
                return
            try:
                b = socket.create_connection(("127.0.0.1", self.target), timeout=2)
                b.settimeout(None)
            except OSError:
                a.close()
                continue
            with self._lock:
                self._conns += [a, b]
            for x, y in ((a, b), (b, a)):
                threading.Thread(target=self._pipe, args=(x, y), daemon=True).start()

    @staticmethod
    def _pipe(src: socket.socket, dst: socket.socket) -> None:
        try:
            while data := src.recv(65536):
                dst.sendall(data)
        except OSError:
            pass
        for s in (src, dst):
            with contextlib.suppress(OSError):
                s.shutdown(socket.SHUT_RDWR)


class Soak:
    def __init__(
        self,
        seconds: float,
        seed: int,
        workdir: Path,
        database_url: str | None,
        max_requests: int,
        gap_s: tuple[float, float] = (3.0, 8.0),
    ) -> None:
        self.seconds, self.rng, self.workdir = seconds, random.Random(seed), workdir
        self.gap_s = gap_s
        self.seed = seed
        self.database_url = database_url
        self.max_requests = max_requests
        self.requests = 0
        self.lock = threading.Lock()
        self.stop_faults = threading.Event()
        self.stop_all = threading.Event()
        self.faults: Counter[str] = Counter()
        self.job_ids: set[str] = set()
        self.requeues: Counter[str] = Counter()
        self.api_5xx = 0
        self.api_5xx_examples: list[str] = []
        self.api_unreachable = 0
        self.estops_sent = 0
        self.estops_honoured = 0
        self.tension_samples = 0
        self.tension_oob = 0
        self.tension_oob_examples: list[dict] = []
        self.loads: Counter[str] = Counter()  # bus job id "<job>.<leg>" -> mode-ready events
        self.estopped_seen: dict[str, float] = {}
        self.undispatched_since: dict[str, float | None] = dict.fromkeys(ROBOTS)
        self.longest_undispatched = 0.0
        self.link_cut = threading.Event()
        self.estop_active: set[str] = set()  # robots an e-stop fault holds stopped right now (no operator reset)
        self.lease_polls = 0
        self.lease_poll_errors = 0
        self.down: set[str] = set()  # processes currently killed by the soak

    # --- set-up ---------------------------------------------------------------------------------------------------
    def start(self) -> None:
        logs = self.workdir
        if self.database_url is None:
            self.pg: Postgres | None = Postgres(self.workdir)
            self.database_url = self.pg.start()
        else:
            self.pg = None
        self.rport = free_port()
        router_ep = f"tcp/127.0.0.1:{self.rport}"
        py = sys.executable
        self.router = Proc("router", [py, "-m", "cspr.bus.router", "--listen", router_ep], child_env(), logs)
        self.router.start()
        self.proxy = LinkProxy(self.rport)
        self.proxy.restore()
        self.cores = {}
        for rid, port in zip(ROBOTS, (self.rport, self.proxy.port), strict=True):
            argv = [py, "-m", "cspr", "core", "--robot-id", rid, "--mode", "client"]
            argv += ["--connect", f"tcp/127.0.0.1:{port}", "--telemetry-hz", "50"]
            # its own data dir (the motion file a restart reports from), kept across its restarts
            self.cores[rid] = Proc(f"core-{rid}", argv, child_env(CSPR_DATA_DIR=str(self.workdir / rid)), logs)
            self.cores[rid].start()
        self.ports = [free_port(), free_port()]
        self.urls = [f"http://127.0.0.1:{p}" for p in self.ports]
        self.apis = [
            Proc(
                f"api{i}",
                [py, "-m", "cspr.jobs", "api", "--port", str(port)],
                child_env(
                    CSPR_DATA_DIR=str(self.workdir / f"api{i}"),
                    CSPR_DATABASE_URL=self.database_url,
                    CSPR_API_ZENOH_CONNECT=router_ep,
                    CSPR_API_ROBOTS=",".join(ROBOTS),
                    CSPR_API_WRITE_RATE_PER_S="1000",
                    CSPR_API_WRITE_BURST="1000",
                    CSPR_API_DISPATCH_LEASE_S=str(LEASE_S),
                ),
                logs,
            )
            for i, port in enumerate(self.ports)
        ]
        from cspr.bus.client import BusClient
        from cspr.bus.zenoh_config import BusConfig

        self.bus = BusClient(BusConfig(listen=(), connect=(router_ep,)))
        for rid in ROBOTS:
            self.bus.subscribe(rid, "telemetry", lambda m, rid=rid: self._on_telemetry(rid, m))
            self.bus.subscribe(rid, "events", self._on_event)
        end = time.monotonic() + 60
        while set(self.bus.robots(timeout=0.5)) != set(ROBOTS):
            if time.monotonic() > end:
                raise RuntimeError(f"control services not alive within 60 s (logs in {self.workdir})")
            time.sleep(0.2)
        for api in self.apis:  # both at once: they migrate the empty database together
            api.start()
        for i in range(2):
            self._wait_healthy(i, 60)
        from cspr.jobs.db import Database
        from cspr.jobs.security import create_token

        self.db = Database(self.database_url, run_migrations=False)
        self.op = {"Authorization": f"Bearer {create_token(self.db, 'operator', 'soak')}"}
        self.http = httpx.Client(timeout=5.0)

    def _wait_healthy(self, i: int, timeout: float) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            try:
                if httpx.get(f"{self.urls[i]}/health", timeout=1).status_code == 200:
                    return True
            except httpx.HTTPError:
                pass
            time.sleep(0.2)
        return False

    def close(self) -> None:
        self.stop_all.set()
        with contextlib.suppress(Exception):
            self.bus.close()
        for p in [*self.apis, *self.cores.values(), self.router]:
            p.stop()
        self.proxy.cut()
        if self.pg:
            self.pg.stop()

    # --- bus observers (zenoh callback threads) -------------------------------------------------------------------
    def _on_telemetry(self, rid: str, m: dict) -> None:
        t = m.get("tensions") or {}
        cmd, lo, hi = t.get("commanded"), t.get("t_min"), t.get("t_max")
        with self.lock:
            if m.get("mode") == "estopped":
                self.estopped_seen[rid] = time.monotonic()
            if not cmd or not lo or not hi:
                return
            self.tension_samples += 1
            bad = [
                i
                for i, (c, a, b) in enumerate(zip(cmd, lo, hi, strict=True))
                if not a - TENSION_EPS_N <= c <= b + TENSION_EPS_N
            ]
            if bad:
                self.tension_oob += 1
                if len(self.tension_oob_examples) < 5:
                    self.tension_oob_examples.append({"robot": rid, "mode": m.get("mode"), "cables": bad, "t": cmd})

    def _on_event(self, e: dict) -> None:
        if e.get("kind") == "mode" and e.get("mode") == "ready" and e.get("job_id"):
            with self.lock:
                self.loads[e["job_id"]] += 1

    # --- HTTP with accounting -------------------------------------------------------------------------------------
    def request(self, method: str, path: str, i: int | None = None, **kw: object) -> httpx.Response | None:
        with self.lock:
            if self.requests >= self.max_requests:
                return None
            self.requests += 1
        i = self.rng.randrange(2) if i is None else i
        try:
            r = self.http.request(method, f"{self.urls[i]}{path}", **kw)  # type: ignore[arg-type]
        except httpx.HTTPError:
            with self.lock:
                self.api_unreachable += 1
            return None
        if r.status_code >= 500:
            with self.lock:
                self.api_5xx += 1
                if len(self.api_5xx_examples) < 5:
                    self.api_5xx_examples.append(f"{method} {path} -> {r.status_code} {r.text[:200]}")
        return r

    # --- the loops ------------------------------------------------------------------------------------------------
    def submitter(self) -> None:
        """Keep about two jobs waiting per robot; each submission retried with its client_ref until acknowledged."""
        k = 0
        while not self.stop_faults.is_set():
            for rid in ROBOTS:
                r = self.request("GET", f"/api/v1/robots/{rid}/queue", headers=self.op)
                if r is None or r.status_code != 200 or len(r.json().get("queued", [])) >= 2:
                    continue
                k += 1
                body = small_job(f"soak-{self.seed}-{k}", rid, self.rng)
                for _ in range(20):  # idempotent: the same client_ref is the same job
                    r = self.request("POST", "/api/v1/jobs", json=body, headers=self.op)
                    if r is not None and r.status_code in (200, 201):
                        with self.lock:
                            self.job_ids.add(r.json()["id"])
                        break
                    if self.stop_all.is_set():
                        return
                    time.sleep(0.5)
            self.stop_faults.wait(0.5)

    def operator(self) -> None:
        """What the operator at the console does: reset a stopped robot, requeue some interrupted jobs, acknowledge
        the holds (after checking the robot)."""
        while not self.stop_all.is_set():
            for rid in ROBOTS:
                if rid in self.down or (rid == ROBOTS[1] and self.link_cut.is_set()):
                    continue
                try:
                    mode = self.bus.state(rid, timeout=1.0)["mode"]
                    if mode in ("faulted", "estopped") and rid not in self.estop_active:
                        self.bus.command(rid, "reset", timeout=2.0)
                except (TimeoutError, KeyError, Exception):  # the robot or the router may be down right now
                    pass
                r = self.request("GET", f"/api/v1/robots/{rid}/queue", headers=self.op)
                if r is None or r.status_code != 200 or not r.json().get("held_by"):
                    continue
                held = r.json()["held_by"]
                j = self.request("GET", f"/api/v1/jobs/{held}", headers=self.op)
                if (
                    j is not None
                    and j.status_code == 200
                    and j.json()["state"] == "interrupted"
                    and self.rng.random() < 0.5
                ):
                    rq = self.request("POST", f"/api/v1/jobs/{held}/requeue", headers=self.op)
                    if rq is not None and rq.status_code == 200:
                        with self.lock:
                            self.requeues[held] += 1
                        continue
                self.request(
                    "POST", f"/api/v1/robots/{rid}/queue/acknowledge", params={"job_id": held}, headers=self.op
                )
            self.stop_all.wait(1.0)

    def lease_watch(self) -> None:
        from cspr.jobs.models import QueueState

        while not self.stop_all.is_set():
            now_m = time.monotonic()
            now = dt.datetime.now(dt.UTC)
            pids = {str(a.p.pid) for a in self.apis if a.alive() and a.p is not None}
            try:
                with self.db.read_session() as s:
                    rows = {q.robot_id: q for q in s.query(QueueState).all()}
            except Exception as exc:  # the database is not one of the processes the soak kills: say so
                self.lease_poll_errors += 1
                log.warning("lease poll failed: %s", exc)
                rows = None
            if rows is not None:
                self.lease_polls += 1
                for rid in ROBOTS:
                    q = rows.get(rid)
                    until = q.lease_until if q else None
                    if until is not None and until.tzinfo is None:
                        until = until.replace(tzinfo=dt.UTC)
                    ok = bool(q and q.leader and until and until > now and q.leader.split(":")[-2] in pids)
                    since = self.undispatched_since[rid]
                    if ok:
                        self.undispatched_since[rid] = None
                    elif since is None:
                        self.undispatched_since[rid] = now_m
                    else:
                        self.longest_undispatched = max(self.longest_undispatched, now_m - since)
            self.stop_all.wait(0.25)

    def inject(self) -> None:
        end = time.monotonic() + self.seconds
        plan: list[str] = []
        while time.monotonic() < end and not self.stop_all.is_set():
            if self.stop_faults.wait(self.rng.uniform(*self.gap_s)) or time.monotonic() >= end:
                break
            # every kind once in a seeded shuffled order (a one-minute run sees them all), then at random
            if not plan:
                plan = (
                    self.rng.sample(FAULT_KINDS, len(FAULT_KINDS))
                    if not self.faults
                    else [self.rng.choice(FAULT_KINDS)]
                )
            kind = plan.pop(0)
            self.faults[kind] += 1
            log.info("fault %s", kind)
            getattr(self, f"_fault_{kind}")()

    def _restart_later(self, proc: Proc, after: float, name: str) -> None:
        self.down.add(name)
        time.sleep(after)
        proc.start()
        self.down.discard(name)

    def _fault_kill_core(self) -> None:
        rid = self.rng.choice(ROBOTS)
        self.cores[rid].kill()
        self._restart_later(self.cores[rid], self.rng.uniform(1.0, 3.0), rid)

    def _fault_kill_api(self) -> None:
        i = self.rng.randrange(2)
        self.apis[i].kill()
        self._restart_later(self.apis[i], self.rng.uniform(1.0, 4.0), f"api{i}")
        self._wait_healthy(i, 60)

    def _fault_kill_router(self) -> None:
        self.router.kill()
        self._restart_later(self.router, self.rng.uniform(1.0, 3.0), "router")

    def _fault_cut_link(self) -> None:
        self.link_cut.set()
        self.proxy.cut()
        time.sleep(self.rng.uniform(2.0, 6.0))
        self.proxy.restore()
        time.sleep(1.0)  # the client reconnects within its 0.5 s back-off
        self.link_cut.clear()

    def _fault_flood(self) -> None:
        bad_auth = [{}, {"Authorization": "Bearer nope"}, {"Authorization": "Basic Zm9vOmJhcg=="}]
        bodies: list[dict] = [
            {"content": b"{not json", "headers": {**self.op, "Content-Type": "application/json"}},
            {"json": {"pick": "here"}, "headers": self.op},
            {"json": small_job("x", "no-such-robot", self.rng), "headers": self.op},
            {"json": {**small_job("y", ROBOTS[0], self.rng), "payload_kg": -5}, "headers": self.op},
            {"content": b"\xff\xfe" * 100, "headers": {**self.op, "Content-Type": "application/json"}},
        ]
        for _ in range(40):
            if self.rng.random() < 0.4:
                self.request(
                    "POST", "/api/v1/jobs", json=small_job("z", ROBOTS[0], self.rng), headers=self.rng.choice(bad_auth)
                )
            elif self.rng.random() < 0.7:
                self.request("POST", "/api/v1/jobs", **self.rng.choice(bodies))
            else:
                path = self.rng.choice(
                    ["/api/v1/jobs/nope", "/api/v1/robots/nope/queue", "/api/v1/jobs?limit=-1", "/api/v1/../etc"]
                )
                self.request("GET", path, headers=self.rng.choice([self.op, *bad_auth]))

    def _fault_estop(self) -> None:
        rid = self.rng.choice(ROBOTS)
        if rid in self.down or "router" in self.down or (rid == ROBOTS[1] and self.link_cut.is_set()):
            self.faults["estop_skipped"] += 1
            self.faults["estop"] -= 1
            return
        sent_at = time.monotonic()
        self.estop_active.add(rid)
        self.estops_sent += 1
        try:
            reply = self.bus.command(rid, "estop", timeout=2.0)
        except Exception:
            reply = {}
        end = time.monotonic() + 2.0
        while time.monotonic() < end and self.estopped_seen.get(rid, 0) < sent_at:
            time.sleep(0.02)
        if reply.get("accepted") and reply.get("mode") == "estopped" and self.estopped_seen.get(rid, 0) >= sent_at:
            self.estops_honoured += 1
        time.sleep(self.rng.uniform(0.5, 1.5))
        with contextlib.suppress(Exception):
            self.bus.command(rid, "reset", timeout=2.0)
        self.estop_active.discard(rid)  # if that reset got lost, the operator loop resets the robot

    # --- the run --------------------------------------------------------------------------------------------------
    def run(self, drain_s: float) -> dict:
        t0 = time.monotonic()
        threads = [threading.Thread(target=f, daemon=True) for f in (self.submitter, self.operator, self.lease_watch)]
        for t in threads:
            t.start()
        self.inject()
        self.stop_faults.set()
        # every process back up, then a bounded drain: the operator loop releases holds, the queues empty
        for proc in [self.router, *self.cores.values(), *self.apis]:
            if not proc.alive():
                proc.start()
        self.proxy.restore() if self.proxy._srv is None else None
        for i in range(2):
            self._wait_healthy(i, 60)
        end = time.monotonic() + drain_s
        states: dict[str, str | None] = {}
        while time.monotonic() < end:
            states = self.job_states()
            if all(s in DONE for s in states.values()):
                break
            time.sleep(1.0)
        jobs = self.jobs_final()
        self.stop_all.set()
        for t in threads:
            t.join(10)
        return self.summary(jobs, time.monotonic() - t0)

    def job_states(self) -> dict[str, str | None]:
        out: dict[str, str | None] = {}
        for jid in sorted(self.job_ids):
            r = self.request("GET", f"/api/v1/jobs/{jid}", i=0, headers=self.op)
            out[jid] = r.json()["state"] if r is not None and r.status_code == 200 else None
        return out

    def jobs_final(self) -> dict[str, dict | None]:
        """Every acknowledged job read back from the store through either instance (None: not found)."""
        out: dict[str, dict | None] = {}
        for jid in sorted(self.job_ids):
            got = None
            for i in (0, 1):
                try:
                    r = self.http.get(f"{self.urls[i]}/api/v1/jobs/{jid}", headers=self.op)
                except httpx.HTTPError:
                    continue
                if r.status_code == 200:
                    got = r.json()
                    break
            out[jid] = got
        return out

    def summary(self, jobs: dict[str, dict | None], elapsed: float) -> dict:
        states = Counter(j["state"] for j in jobs.values() if j)
        run_twice = 0
        for j in jobs.values():
            if j is None:
                continue
            runs = sum(1 for t in j["transitions"] if t["to_state"] == "running")
            requeued = sum(1 for t in j["transitions"] if t["to_state"] == "queued") - 1
            if runs > 1 + requeued:
                run_twice += 1
        # why jobs were interrupted (every interruption in the histories, requeued runs included)
        causes: Counter[str] = Counter()
        for j in jobs.values():
            for t in j["transitions"] if j else ():
                if t["to_state"] == "interrupted":
                    causes[interruption_cause(t.get("reason", ""))] += 1
        twice_motions = 0
        for key, n in self.loads.items():
            jid = key.rsplit(".", 1)[0]
            if n > 1 + self.requeues.get(jid, 0):
                twice_motions += 1
        return {
            "seconds": round(elapsed, 1),
            "seed": self.seed,
            "submitted": len(jobs),
            "succeeded": states["succeeded"],
            "failed": states["failed"],
            "interrupted": states["interrupted"],
            "cancelled": states["cancelled"],
            "requeued": sum(self.requeues.values()),
            "lost": sum(1 for j in jobs.values() if j is None),
            "unfinished": sum(1 for j in jobs.values() if j and j["state"] not in DONE),
            "run_twice": run_twice,
            "motions_loaded_twice": twice_motions,
            "tension_out_of_bounds": self.tension_oob,
            "tension_samples": self.tension_samples,
            "estops_sent": self.estops_sent,
            "estops_honoured": self.estops_honoured,
            "api_5xx": self.api_5xx,
            "api_unreachable": self.api_unreachable,
            "api_requests": self.requests,
            "longest_undispatched_s": round(self.longest_undispatched, 2),
            "lease_polls": self.lease_polls,
            "lease_poll_errors": self.lease_poll_errors,
            "faults": dict(sorted((k, v) for k, v in self.faults.items() if v)),
            "interruptions": dict(sorted(causes.items())),
            "examples": {"api_5xx": self.api_5xx_examples, "tension": self.tension_oob_examples},
        }


def interruption_cause(reason: str) -> str:
    """The cause of an interruption from its reason (backend/cspr/jobs/scheduler.py's texts): the control service
    reported the motion it lost at a restart, the idle watchdog found the outcome lost, a job service's
    reconciliation could not follow the job, or something else."""
    if "restarted while leg" in reason:
        return "control_service_restart"
    if "outcome lost" in reason:
        return "outcome_lost"
    if "job service restarted" in reason:
        return "job_service_reconciliation"
    return "other"


def small_job(ref: str, robot_id: str, rng: random.Random) -> dict:
    """A short pick-and-place near the centre (30 kg, 10 cm heights, 0.5 m/s): three motions of about a second."""
    dx = rng.uniform(-0.1, 0.1)
    return {
        "client_ref": ref,
        "robot_id": robot_id,
        "pick": {"x": 0.1 + dx, "y": 0.0, "z": 1.9},
        "place": {"x": -0.1 + dx, "y": 0.0, "z": 1.9},
        "payload_kg": 30,
        "approach_height_m": 0.1,
        "lift_height_m": 0.1,
        "retreat_height_m": 0.1,
        "speed_m_s": 0.5,
        "dwell_s": 0.1,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m cspr.soak", description="the fault-injection soak (docs/operations.md)"
    )
    ap.add_argument("--seconds", type=float, default=float(os.environ.get("SOAK_S", "180")), help="fault phase [s]")
    ap.add_argument("--drain", type=float, default=90.0, help="bounded drain after the faults [s]")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--max-requests", type=int, default=200_000, help="bound on the HTTP requests of the run")
    ap.add_argument("--database-url", default=None, help="an existing database (default: a throw-away PostgreSQL)")
    ap.add_argument(
        "--gap", type=float, nargs=2, default=(3.0, 8.0), metavar=("MIN", "MAX"), help="quiet time between faults [s]"
    )
    ap.add_argument("--out", type=Path, default=Path("out/soak.json"))
    ap.add_argument("--keep", action="store_true", help="keep the work folder (logs) after the run")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    logging.getLogger("httpx").setLevel(logging.WARNING)  # one line per request otherwise
    workdir = Path(tempfile.mkdtemp(prefix="cspr-soak-"))
    soak = Soak(args.seconds, args.seed, workdir, args.database_url, args.max_requests, tuple(args.gap))
    try:
        soak.start()
        result = soak.run(args.drain)
    finally:
        soak.close()
        if not args.keep:
            shutil.rmtree(workdir, ignore_errors=True)
    result["workdir"] = str(workdir) if args.keep else None
    line = json.dumps(result, sort_keys=False)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(line + "\n")
    sys.stdout.write(line + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
