"""Helpers of the bus tests and the bus benchmark: real control service processes (``cspr core``) and a real
Zenoh client session.

Nothing here is a pytest fixture (tests/test_core_service.py declares those), so bench/bench_bus.py can use the
same code. Everything is on loopback, every wait is bounded.

- :func:`free_port` picks a free TCP port on 127.0.0.1;
- :class:`ServiceProc` runs ``python -m cspr core --robot-id ID --listen tcp/127.0.0.1:PORT`` as a subprocess
  (output to a log file) and stops it with SIGTERM, then SIGKILL;
- :func:`client` opens a peer session connecting to the control services' ports (listening nowhere);
- :class:`Collector` is a subscriber callback that decodes each sample and records its receive time;
- :func:`command` and :func:`get_state` are a get on ``cspr/<id>/cmd/<verb>`` / ``cspr/<id>/state`` with a timeout,
  returning the decoded reply and the round trip.
"""

from __future__ import annotations

import itertools
import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterable
from pathlib import Path

import numpy as np
import zenoh
from cspr.bus import contract
from cspr.bus.zenoh_config import QUERY_OPTIONS, BusConfig, open_session
from net_helpers import free_port

#: How long a control service may take to declare its liveliness token after its process starts (imports + robot + bus).
SERVICE_START_TIMEOUT_S = 20.0
#: Timeout of one command or state get.
GET_TIMEOUT_S = 3.0


def endpoint(port: int) -> str:
    return f"tcp/127.0.0.1:{port}"


def service_argv(robot_id: str, port: int | None, *extra: str) -> list[str]:
    argv = [sys.executable, "-m", "cspr", "core", "--robot-id", robot_id]
    if port is not None:
        argv += ["--listen", endpoint(port)]
    return argv + list(extra)


def service_env(data_dir: str | None = None) -> dict[str, str]:
    """The environment of a control service subprocess: no inherited Zenoh settings (the CLI arguments say it all),
    and a data dir of its own for the motion file (``data_dir``, else a fresh temporary folder)."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("CSPR_ZENOH_")}
    env["PYTHONUNBUFFERED"] = "1"
    env["CSPR_DATA_DIR"] = data_dir or tempfile.mkdtemp(prefix="cspr-data-")
    return env


class ServiceProc:
    """One ``cspr core`` subprocess. ``start()``, ``wait_alive(session)``, ``stop()`` (idempotent)."""

    def __init__(self, robot_id: str, port: int | None = None, extra: Iterable[str] = ()) -> None:
        self.robot_id = robot_id
        self.port = port if port is not None else free_port()
        self.extra = tuple(extra)
        self.proc: subprocess.Popen | None = None
        self._log = tempfile.NamedTemporaryFile(prefix=f"cspr-service-{robot_id}-", suffix=".log", delete=False)
        self.log_path = Path(self._log.name)
        self.started_at = 0.0
        self.data_dir = tempfile.mkdtemp(prefix=f"cspr-data-{robot_id}-")  # kept across restarts

    @property
    def endpoint(self) -> str:
        return endpoint(self.port)

    def start(self) -> ServiceProc:
        assert self.proc is None or self.proc.poll() is not None, "already running"
        self.started_at = time.monotonic()
        self.proc = subprocess.Popen(
            service_argv(self.robot_id, self.port, *self.extra),
            stdin=subprocess.DEVNULL,
            stdout=self._log,
            stderr=subprocess.STDOUT,
            env=service_env(self.data_dir),
        )
        return self

    def wait_alive(self, session: zenoh.Session, timeout: float = SERVICE_START_TIMEOUT_S) -> float:
        """Wait for the control service's liveliness token; return the seconds since start(). Raises if the process
        died or the token did not appear in time (with the service's log)."""
        deadline = time.monotonic() + timeout
        key = contract.key_alive(self.robot_id)
        while time.monotonic() < deadline:
            if self.proc is not None and self.proc.poll() is not None:
                raise RuntimeError(f"control service {self.robot_id} exited with {self.proc.returncode}:\n{self.log()}")
            if alive_tokens(session, key, timeout=0.3):
                return time.monotonic() - self.started_at
            time.sleep(0.05)
        raise TimeoutError(
            f"control service {self.robot_id} not alive on {self.endpoint} within {timeout} s:\n{self.log()}"
        )

    def stop(self, timeout: float = 5.0) -> int | None:
        """SIGTERM, wait up to timeout, then SIGKILL. Returns the exit code (None if never started)."""
        if self.proc is None:
            return None
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5.0)
        return self.proc.returncode

    def log(self) -> str:
        self._log.flush()
        try:
            return self.log_path.read_text(errors="replace")[-4000:]
        except OSError:
            return ""

    def errors(self, limit: int = 40) -> str:
        """The log's lines from ERROR on (with their tracebacks), whatever their place in the log."""
        self._log.flush()
        try:
            lines = self.log_path.read_text(errors="replace").splitlines()
        except OSError:
            return ""
        first = next((i for i, line in enumerate(lines) if "ERROR" in line or "Traceback" in line), len(lines))
        return "\n".join(lines[first : first + limit])

    def close(self) -> None:
        self.stop()
        self._log.close()
        self.log_path.unlink(missing_ok=True)


def client(*ports: int) -> zenoh.Session:
    """A client-side peer session: listens nowhere, connects to the given control services' ports."""
    return open_session(BusConfig(mode="peer", listen=(), connect=tuple(endpoint(p) for p in ports)))


def alive_tokens(session: zenoh.Session, key: str = contract.KEY_ALIVE_ALL, timeout: float = 1.0) -> list[str]:
    """The keys of the liveliness tokens matching key (a liveliness get)."""
    out = []
    for r in session.liveliness().get(key, timeout=timeout):
        if r.ok is not None:
            out.append(str(r.ok.key_expr))
    return out


class Collector:
    """A subscriber callback keeping (receive wall time, message) pairs; thread-safe waits on them.

    Decodes in the callback (cheap: ~0.04 ms per telemetry message) and nothing else."""

    def __init__(self) -> None:
        self.items: list[tuple[float, dict]] = []
        self.keys: list[str] = []
        self.errors: list[str] = []
        self._cond = threading.Condition()

    def __call__(self, sample: zenoh.Sample) -> None:
        t = time.time()
        try:
            msg = json.loads(sample.payload.to_bytes())
        except Exception as exc:  # recorded, the test fails on it
            with self._cond:
                self.errors.append(repr(exc))
            return
        with self._cond:
            self.items.append((t, msg))
            self.keys.append(str(sample.key_expr))
            self._cond.notify_all()

    def __len__(self) -> int:
        with self._cond:
            return len(self.items)

    def snapshot(self, start: int = 0) -> list[tuple[float, dict]]:
        with self._cond:
            return list(self.items[start:])

    def messages(self, start: int = 0) -> list[dict]:
        return [m for _, m in self.snapshot(start)]

    def keyed(self) -> list[tuple[str, dict]]:
        """(key expression, message) pairs, taken together under the lock (the callback keeps appending)."""
        with self._cond:
            return [(k, m) for k, (_, m) in zip(self.keys, self.items, strict=True)]

    def last(self) -> dict | None:
        with self._cond:
            return self.items[-1][1] if self.items else None

    def wait_for(self, predicate: Callable[[dict], bool], timeout: float, start: int = 0) -> tuple[float, dict] | None:
        """The first (receive time, message) at index >= start satisfying predicate, waiting up to timeout."""
        deadline = time.monotonic() + timeout
        i = start
        with self._cond:
            while True:
                while i < len(self.items):
                    if predicate(self.items[i][1]):
                        return self.items[i]
                    i += 1
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                self._cond.wait(left)

    def wait_count(self, n: int, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        with self._cond:
            while len(self.items) < n:
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._cond.wait(left)
            return True


def get_json(session: zenoh.Session, key: str, payload: bytes | None = None, timeout: float = GET_TIMEOUT_S):
    """One get; returns (decoded first ok reply or None, round trip in s)."""
    t0 = time.perf_counter()
    kwargs = {"timeout": timeout, **QUERY_OPTIONS}  # as cspr.bus.client sends them
    if payload is not None:
        kwargs["payload"] = payload
    for r in session.get(key, **kwargs):
        if r.ok is not None:
            rtt = time.perf_counter() - t0
            return json.loads(r.ok.payload.to_bytes()), rtt
    return None, time.perf_counter() - t0


def command(
    session: zenoh.Session,
    robot_id: str,
    verb: str,
    body: dict | bytes | str | None = None,
    timeout: float = GET_TIMEOUT_S,
) -> tuple[dict, float]:
    """Send one command (a dict is JSON-encoded, bytes/str go as they are, None: empty payload); returns
    (reply, round trip in s). Fails if no reply arrives within timeout."""
    if isinstance(body, dict):
        payload = json.dumps(body).encode()
    elif isinstance(body, str):
        payload = body.encode()
    else:
        payload = body
    reply, rtt = get_json(session, contract.key_cmd(robot_id, verb), payload, timeout)
    assert reply is not None, f"no reply to {verb} from {robot_id} within {timeout} s"
    return reply, rtt


def get_state(session: zenoh.Session, robot_id: str, timeout: float = GET_TIMEOUT_S) -> tuple[dict, float]:
    reply, rtt = get_json(session, contract.key_state(robot_id), None, timeout)
    assert reply is not None, f"no state from {robot_id} within {timeout} s"
    return reply, rtt


def percentiles_ms(seconds: Iterable[float]) -> dict[str, float]:
    """p50/p99/max in ms of a list of durations in s."""
    a = np.asarray(list(seconds), dtype=float) * 1e3
    if a.size == 0:
        return {"n": 0, "p50": float("nan"), "p99": float("nan"), "max": float("nan")}
    return {
        "n": int(a.size),
        "p50": float(np.percentile(a, 50)),
        "p99": float(np.percentile(a, 99)),
        "max": float(a.max()),
    }


def seq_gaps(messages: list[dict]) -> tuple[int, int]:
    """(messages missing, non-increasing steps) from the seq field of consecutive messages."""
    missing = bad = 0
    for a, b in itertools.pairwise(messages):
        d = b["seq"] - a["seq"]
        if d > 1:
            missing += d - 1
        elif d < 1:
            bad += 1
    return missing, bad


HOME = (0.0, 0.0, 2.0, 0.0, 0.0, 0.0)


class Rig:
    """A control service, a client session connected to it, and collectors on its telemetry and events.

    ``cmd()`` validates every reply against the contract (``reply``) before returning it."""

    def __init__(self, svc: ServiceProc, session: zenoh.Session | None = None, own_session: bool = True) -> None:
        self.service = svc
        self.rid = svc.robot_id
        self.session = session if session is not None else client(svc.port)
        self.own_session = own_session and session is None
        self.tel = Collector()
        self.events = Collector()
        self._subs = [
            self.session.declare_subscriber(contract.key_telemetry(self.rid), self.tel),
            self.session.declare_subscriber(contract.key_events(self.rid), self.events),
        ]
        self.replies: list[dict] = []

    @classmethod
    def start(cls, robot_id: str, port: int | None = None, extra: Iterable[str] = ()) -> Rig:
        svc = ServiceProc(robot_id, port, extra).start()
        try:
            rig = cls(svc)
            svc.wait_alive(rig.session)
            if not rig.tel.wait_count(1, 5.0):
                raise TimeoutError(f"no telemetry from {robot_id} within 5 s:\n{svc.log()}")
        except BaseException:
            svc.close()
            raise
        return rig

    def close(self) -> None:
        for sub in self._subs:
            try:
                sub.undeclare()
            except Exception:  # the session may be closed already
                pass
        if self.own_session:
            self.session.close()
        self.service.close()

    # --- commands -------------------------------------------------------------------------------------------------
    def cmd(self, verb: str, body: dict | bytes | str | None = None, timeout: float = GET_TIMEOUT_S) -> dict:
        reply, _ = self.cmd_rtt(verb, body, timeout)
        return reply

    def cmd_rtt(self, verb: str, body: dict | bytes | str | None = None, timeout: float = GET_TIMEOUT_S):
        reply, rtt = command(self.session, self.rid, verb, body, timeout)
        contract.validate("reply", reply)
        assert reply["robot_id"] == self.rid and reply["verb"] == verb, reply
        self.replies.append(reply)
        return reply, rtt

    def ok(self, verb: str, body: dict | None = None, before: str | None = None, after: str | None = None) -> dict:
        """A command that must be accepted (optionally from mode before to mode after)."""
        r = self.cmd(verb, body)
        assert r["accepted"], f"{verb} rejected: {r}"
        assert r["reason"] == ""
        if before is not None:
            assert r["mode_before"] == before, r
        if after is not None:
            assert r["mode"] == after, r
        return r

    def state(self) -> dict:
        st, _ = get_state(self.session, self.rid)
        return st

    # --- waiting --------------------------------------------------------------------------------------------------
    def wait_tel(self, predicate: Callable[[dict], bool], timeout: float = 5.0, start: int | None = None):
        """The first telemetry (receive time, message) after index start (default: from now) satisfying predicate."""
        hit = self.tel.wait_for(predicate, timeout, len(self.tel) if start is None else start)
        assert hit is not None, f"telemetry condition not met within {timeout} s (last: {self.last_summary()})"
        return hit

    def wait_mode(self, mode: str, timeout: float = 5.0, start: int | None = None) -> dict:
        return self.wait_tel(lambda m: m["mode"] == mode, timeout, start)[1]

    def wait_event(self, predicate: Callable[[dict], bool], timeout: float = 5.0, start: int = 0) -> dict:
        hit = self.events.wait_for(predicate, timeout, start)
        assert hit is not None, f"event not seen within {timeout} s; events: {self.event_summary(start)}"
        return hit[1]

    def last_summary(self) -> str:
        m = self.tel.last()
        if m is None:
            return "none"
        return f"mode {m['mode']}, stop_reasons {m['stop_reasons']}, pose {np.round(m['pose']['actual'], 4).tolist()}"

    def event_summary(self, start: int = 0) -> list[tuple[str, str, str]]:
        return [(e["kind"], e["mode"], e["detail"]) for e in self.events.messages(start)]

    def to_idle(self, timeout: float = 10.0) -> None:
        """Bring the control service back to idle from any mode (abort a motion, reset a fault or an e-stop)."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            mode = self.state()["mode"]
            if mode == "idle":
                return
            if mode in ("ready", "running", "paused"):
                self.cmd("abort")
            elif mode in ("faulted", "estopped"):
                self.cmd("reset")
            time.sleep(0.05)
        raise TimeoutError(f"{self.rid} not back to idle within {timeout} s: {self.last_summary()}")

    def pose(self) -> np.ndarray:
        return np.asarray(self.tel.last()["pose"]["actual"], dtype=float)

    def goto(self, pose: Iterable[float] = HOME, timeout: float = 15.0, **limits: float) -> None:
        """From idle: move to pose (m, deg); wait until the motion completed and the control service is idle again."""
        target = [float(v) for v in pose]
        here = self.tel.last()["pose"]["desired"]
        if np.allclose(here[:3], target[:3], atol=1e-4) and np.allclose(np.degrees(here[3:]), target[3:], atol=1e-3):
            return
        n = len(self.events)
        body: dict = {"waypoints": [target]}
        if limits:
            body["limits"] = limits
        self.ok("load", body, after="ready")
        self.ok("start", after="running")
        self.wait_event(lambda e: e["kind"] == "completed", timeout, n)
        self.wait_event(lambda e: e["kind"] == "mode" and e["mode"] == "idle", 2.0, n)
