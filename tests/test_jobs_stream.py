"""The job service's WebSocket stream ``/api/v1/robots/{robot_id}/stream`` on a real server (uvicorn, real sockets,
the ``websockets`` client).

Most tests run the app in a thread with a bus whose ``subscribe`` callbacks the test calls itself, from other
threads, as Zenoh does: telemetry at 200 Hz, events when the test says. Checked: auth (no token, bad token, unknown
robot: refused with HTTP 403; a viewer token in the query or the Authorization header: accepted), coalescing (at
most about 20 Hz over 2 s, always the newest message, nothing resent when nothing new came), events relayed in
order and only to their robot's clients. One test runs a real ``cspr core`` over Zenoh behind the same app.

The last tests are regression tests of defects found here and fixed in backend/cspr/jobs: the token redacted
from the server log, a bad token refused even with anonymous reads, telemetry not starved by events, closed
clients released, a clean shutdown with a stream client connected, and the Origin check (browsers do not apply
CORS to WebSockets: a handshake from a page of another site is refused, with HTTP 403, and logged).
"""

from __future__ import annotations

import contextlib
import itertools
import json
import logging
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import httpx
import pytest
import uvicorn
from cspr.bus import contract
from cspr.jobs.app import create_app
from cspr.jobs.db import Database
from cspr.jobs.security import create_token
from cspr.settings import Settings
from net_helpers import free_port
from websockets.exceptions import InvalidStatus
from websockets.sync.client import ClientConnection, connect

ROBOT = "cogiro-1"
OTHER = "cogiro-2"
CONSOLE = "http://127.0.0.1:5173"  # the default CSPR_API_CONSOLE_ORIGIN, the only origin CORS allows
FOREIGN = ("http://evil.example", "null", "http://127.0.0.1:5174", "https://127.0.0.1:5173", "http://127.0.0.1")
STREAM_HZ = 20.0  # the default of CSPR_API_STREAM_HZ
TEL_HZ = 200.0  # the control service's telemetry rate


class InjectingBus:
    """Answers like an idle control service; telemetry and events are whatever the test publishes."""

    def __init__(self) -> None:
        self._subs: dict[tuple[str, str], list[Callable[[dict], None]]] = {}
        self._lock = threading.Lock()
        self._ev_seq = 0

    def state(self, robot_id, timeout=1.0):
        return {"robot_id": robot_id, "mode": "idle", "valid_commands": ["load", "home", "estop"], "job": {}}

    def command(self, robot_id, verb, body=None, timeout=3.0):
        raise TimeoutError("no control service in this test")

    def subscribe(self, robot_id, what, callback):
        with self._lock:
            self._subs.setdefault((robot_id, what), []).append(callback)

    def publish(self, robot_id: str, what: str, msg: dict) -> None:
        with self._lock:
            callbacks = list(self._subs.get((robot_id, what), ()))
        for cb in callbacks:
            cb(msg)

    def event(self, robot_id: str, kind: str = "mode", mode: str = "idle", detail: str = "") -> dict:
        self._ev_seq += 1
        msg = contract.make_event(robot_id, self._ev_seq, time.monotonic(), kind, mode, detail)
        self.publish(robot_id, "events", msg)
        return msg


class Telemetry(threading.Thread):
    """Publishes telemetry for one robot at about ``hz`` from its own thread (the way Zenoh's callbacks come)."""

    def __init__(self, bus: InjectingBus, robot_id: str = ROBOT, hz: float = TEL_HZ, events_hz: float = 0.0) -> None:
        super().__init__(daemon=True)
        self.bus, self.robot_id, self.period = bus, robot_id, 1.0 / hz
        self.events_every = round(hz / events_hz) if events_hz else 0
        self.seq = 0
        self.stop_flag = threading.Event()

    def run(self) -> None:
        next_t = time.monotonic()
        while not self.stop_flag.is_set():
            msg = {"schema": "cspr.telemetry/1", "robot_id": self.robot_id, "seq": self.seq, "t": time.monotonic()}
            self.bus.publish(self.robot_id, "telemetry", msg)
            if self.events_every and self.seq % self.events_every == 0:
                self.bus.event(self.robot_id, "progress", "running", str(self.seq))
            self.seq += 1
            next_t += self.period
            time.sleep(max(0.0, next_t - time.monotonic()))

    def stop(self) -> None:
        self.stop_flag.set()
        self.join(5)


@contextlib.contextmanager
def telemetry(bus: InjectingBus, **kw) -> Iterator[Telemetry]:
    pub = Telemetry(bus, **kw)
    pub.start()
    try:
        yield pub
    finally:
        pub.stop()


class Served:
    """uvicorn serving the app in a daemon thread on a free port (stop with ``stop()``)."""

    def __init__(self, settings: Settings, bus: object, graceful_s: float | None = 2.0) -> None:
        """graceful_s bounds uvicorn's graceful shutdown (None: unbounded, as ``cspr api`` runs it)."""
        self.port = free_port()
        self.app = create_app(settings, bus=bus, start_scheduler=False)
        config = uvicorn.Config(
            self.app, host="127.0.0.1", port=self.port, log_level="warning", timeout_graceful_shutdown=graceful_s
        )
        self.srv = uvicorn.Server(config)
        self.thread = threading.Thread(target=self.srv.run, daemon=True)
        self.thread.start()
        end = time.monotonic() + 20
        while not self.srv.started:
            assert time.monotonic() < end and self.thread.is_alive(), "uvicorn did not start"
            time.sleep(0.05)

    def stop(self, timeout: float = 10.0) -> bool:
        """Ask uvicorn to exit; True if it did within timeout."""
        self.srv.should_exit = True
        self.thread.join(timeout)
        return not self.thread.is_alive()


def viewer_token(data_dir: Path) -> str:
    db = Database(f"sqlite:///{data_dir / 'cspr-jobs.sqlite'}")
    try:
        return create_token(db, "viewer")
    finally:
        db.close()


@pytest.fixture(scope="module")
def server():
    tmp = Path(tempfile.mkdtemp(prefix="cspr-jobs-stream-"))
    settings = Settings(data_dir=tmp, api_robots=f"{ROBOT},{OTHER}")
    assert settings.api_stream_hz == STREAM_HZ
    bus = InjectingBus()
    # graceful shutdown bounded: the defect of test_closed_clients_released_without_telemetry would hang it
    served = Served(settings, bus)
    db = Database(f"sqlite:///{tmp / 'cspr-jobs.sqlite'}")
    tokens = {r: create_token(db, r, f"t-{r}") for r in ("viewer", "operator")}
    db.close()
    yield {"ws": f"ws://127.0.0.1:{served.port}", "bus": bus, "tokens": tokens, "app": served.app}
    served.stop()


def stream_url(server, robot_id: str = ROBOT, token: str | None = None) -> str:
    url = f"{server['ws']}/api/v1/robots/{robot_id}/stream"
    return f"{url}?token={token}" if token else url


def open_stream(url: str, headers: dict | None = None) -> ClientConnection:
    return connect(url, additional_headers=headers, proxy=None, open_timeout=5, close_timeout=2)


def refused_status(url: str, headers: dict | None = None) -> int:
    """The HTTP status of a refused handshake (fails if the handshake is accepted)."""
    with pytest.raises(InvalidStatus) as err:
        with open_stream(url, headers):
            pass
    return err.value.response.status_code


def collect(ws: ClientConnection, seconds: float) -> list[tuple[float, dict]]:
    """(receive time, message) for every message within the next ``seconds``."""
    out = []
    end = time.monotonic() + seconds
    while (left := end - time.monotonic()) > 0:
        try:
            raw = ws.recv(timeout=left)
        except TimeoutError:
            break
        out.append((time.monotonic(), json.loads(raw)))
    return out


def of_type(items: list[tuple[float, dict]], kind: str) -> list[tuple[float, dict]]:
    return [(t, m) for t, m in items if m["type"] == kind]


# --- auth ---------------------------------------------------------------------------------------------------------
def test_refused_without_a_valid_token_or_for_an_unknown_robot(server):
    """The app closes before accepting (code 1008): uvicorn answers the handshake with HTTP 403."""
    assert refused_status(stream_url(server)) == 403
    assert refused_status(stream_url(server, token="cspr_not-a-token")) == 403
    assert refused_status(stream_url(server), {"Authorization": "Bearer cspr_not-a-token"}) == 403
    assert refused_status(stream_url(server), {"Authorization": f"Basic {server['tokens']['viewer']}"}) == 403
    assert refused_status(stream_url(server, "no-such-robot", server["tokens"]["viewer"])) == 403


def test_viewer_token_accepted_in_query_or_header(server):
    viewer = server["tokens"]["viewer"]
    with telemetry(server["bus"]):
        for url, headers in (
            (stream_url(server, token=viewer), None),
            (stream_url(server), {"Authorization": f"Bearer {viewer}"}),
            (stream_url(server, token=server["tokens"]["operator"]), None),
        ):
            with open_stream(url, headers) as ws:
                msg = json.loads(ws.recv(timeout=2))
                assert msg["type"] == "telemetry" and msg["data"]["robot_id"] == ROBOT


# --- telemetry ----------------------------------------------------------------------------------------------------
def test_telemetry_coalesced_to_stream_rate_newest_first(server):
    with telemetry(server["bus"]) as pub, open_stream(stream_url(server, token=server["tokens"]["viewer"])) as ws:
        collect(ws, 0.3)  # settle
        seq0 = pub.seq
        tel = of_type(collect(ws, 2.0), "telemetry")
        published = pub.seq - seq0
    rate = (len(tel) - 1) / (tel[-1][0] - tel[0][0])
    print(f"stream: {len(tel)} telemetry messages in 2 s ({rate:.1f} Hz) of {published} published")
    assert published > 300  # the bus side really ran at ~200 Hz
    assert 10.0 <= rate <= STREAM_HZ * 1.1
    assert len(tel) <= 2.0 * STREAM_HZ * 1.1 + 1
    seqs = [m["data"]["seq"] for _, m in tel]
    assert seqs == sorted(set(seqs)), "telemetry resent or out of order"
    gaps = sorted(b - a for a, b in itertools.pairwise(seqs))
    assert gaps[len(gaps) // 2] >= TEL_HZ / STREAM_HZ / 2, "not the newest message: a backlog is being drained"


def test_nothing_resent_when_no_new_telemetry(server):
    bus = server["bus"]
    with open_stream(stream_url(server, token=server["tokens"]["viewer"])) as ws:
        with telemetry(bus):
            assert of_type(collect(ws, 0.5), "telemetry")
        collect(ws, 0.2)  # what was in flight
        assert collect(ws, 0.6) == []


# --- events -------------------------------------------------------------------------------------------------------
def test_events_relayed_in_order_to_their_robot_only(server):
    bus, viewer = server["bus"], server["tokens"]["viewer"]
    with (
        telemetry(bus),
        open_stream(stream_url(server, token=viewer)) as ws,
        open_stream(stream_url(server, token=viewer)) as ws2,
        open_stream(stream_url(server, OTHER, viewer)) as other,
    ):
        collect(ws, 0.2)
        sent = [bus.event(ROBOT, "mode", m, f"step {i}") for i, m in enumerate(("ready", "running", "paused") * 3)]
        sent.append(bus.event(ROBOT, "completed", "idle", "motion 1 completed"))
        bus.event(OTHER, "fault", "faulted", "td_failure")
        got = [m["data"] for _, m in of_type(collect(ws, 1.0), "event")]
        got2 = [m["data"] for _, m in of_type(collect(ws2, 0.3), "event")]
        got_other = [m["data"] for _, m in of_type(collect(other, 0.3), "event")]
    assert got == sent  # every event, unchanged, in order (not coalesced)
    assert got2 == sent  # fan-out: each client has its own queue
    assert [e["kind"] for e in got_other] == ["fault"] and got_other[0]["robot_id"] == OTHER


def test_events_and_telemetry_interleave(server):
    bus = server["bus"]
    with telemetry(bus, events_hz=5.0), open_stream(stream_url(server, token=server["tokens"]["viewer"])) as ws:
        items = collect(ws, 2.0)
    n_tel, n_ev = len(of_type(items, "telemetry")), len(of_type(items, "event"))
    assert 7 <= n_ev <= 11
    assert 20 <= n_tel <= 2.0 * STREAM_HZ * 1.1 + 1


# --- with a real control service ----------------------------------------------------------------------------------
def test_real_core_over_zenoh():
    """``cspr core`` (subprocess, Zenoh on a free loopback port) behind the app with its real bus client."""
    zport = free_port()
    tmp = Path(tempfile.mkdtemp(prefix="cspr-jobs-stream-core-"))
    env = {k: v for k, v in os.environ.items() if not k.startswith("CSPR_")}
    log = (tmp / "core.log").open("wb")
    core = subprocess.Popen(
        [sys.executable, "-m", "cspr", "core", "--robot-id", ROBOT, "--listen", f"tcp/127.0.0.1:{zport}"],
        env=env,
        stdout=log,
        stderr=subprocess.STDOUT,
    )
    served = None
    try:
        settings = Settings(data_dir=tmp, api_robots=ROBOT, api_zenoh_connect=f"tcp/127.0.0.1:{zport}")
        served = Served(settings, "auto")
        url = f"ws://127.0.0.1:{served.port}/api/v1/robots/{ROBOT}/stream?token={viewer_token(tmp)}"
        end = time.monotonic() + 30
        while True:  # until the core is up and its telemetry reaches the app
            assert time.monotonic() < end and core.poll() is None, (tmp / "core.log").read_text()[-2000:]
            with open_stream(url) as ws:
                if of_type(collect(ws, 0.5), "telemetry"):
                    break
        with open_stream(url) as ws:
            tel = of_type(collect(ws, 2.0), "telemetry")
        rate = (len(tel) - 1) / (tel[-1][0] - tel[0][0])
        print(f"real core: {len(tel)} telemetry messages in 2 s ({rate:.1f} Hz)")
        assert 10.0 <= rate <= STREAM_HZ * 1.1
        for _, m in tel[:3]:
            contract.validate("telemetry", m["data"])
        seqs = [m["data"]["seq"] for _, m in tel]
        assert seqs == sorted(set(seqs)) and (seqs[-1] - seqs[0]) / (len(seqs) - 1) > 5  # the core publishes 200 Hz
    finally:
        if served is not None:
            served.stop()
        core.send_signal(signal.SIGTERM)
        try:
            core.wait(10)
        except subprocess.TimeoutExpired:
            core.kill()
            core.wait(5)
        log.close()


# --- defects (reported) -------------------------------------------------------------------------------------------
def test_token_not_written_to_the_server_log(server):
    records: list[logging.LogRecord] = []
    handler = logging.Handler(logging.DEBUG)
    handler.emit = records.append  # type: ignore[method-assign]
    loggers = [logging.getLogger(n) for n in ("uvicorn", "uvicorn.error", "uvicorn.access")]
    levels = [lg.level for lg in loggers]
    for lg in loggers:
        lg.addHandler(handler)
        lg.setLevel(logging.INFO)  # what `cspr api` runs with (CSPR_LOG_LEVEL=INFO)
    token = server["tokens"]["viewer"]
    try:
        with telemetry(server["bus"]), open_stream(stream_url(server, token=token)) as ws:
            ws.recv(timeout=2)
    finally:
        for lg, level in zip(loggers, levels, strict=True):
            lg.removeHandler(handler)
            lg.setLevel(level)
    assert records, "nothing logged: the check would prove nothing"
    leaked = [r.getMessage() for r in records if token in r.getMessage()]
    assert not leaked, leaked


def test_telemetry_not_starved_by_frequent_events(server):
    with (
        telemetry(server["bus"], events_hz=50.0),
        open_stream(stream_url(server, token=server["tokens"]["viewer"])) as ws,
    ):
        items = collect(ws, 2.0)
    assert len(of_type(items, "event")) > 60
    assert len(of_type(items, "telemetry")) >= 20  # at least half the stream rate


def test_closed_clients_released_without_telemetry(server):
    hub = server["app"].state.svc.hub
    url = stream_url(server, OTHER, server["tokens"]["viewer"])  # nothing publishes OTHER's telemetry here
    before = len(hub._clients[OTHER])
    for _ in range(5):
        with open_stream(url):
            time.sleep(0.1)
    time.sleep(1.0)
    assert len(hub._clients[OTHER]) == before


def test_server_stops_with_a_stream_client_and_no_telemetry():
    tmp = Path(tempfile.mkdtemp(prefix="cspr-jobs-stream-stop-"))
    served = Served(Settings(data_dir=tmp, api_robots=ROBOT), InjectingBus(), graceful_s=None)
    try:
        url = f"ws://127.0.0.1:{served.port}/api/v1/robots/{ROBOT}/stream?token={viewer_token(tmp)}"
        with open_stream(url):
            time.sleep(0.2)
        stopped = served.stop(timeout=5.0)
    finally:
        served.srv.force_exit = True  # let the daemon thread end whatever happened
        served.thread.join(5)
    assert stopped, "uvicorn still shutting down 5 s after should_exit"


def test_bad_token_refused_even_with_anonymous_reads():
    tmp = Path(tempfile.mkdtemp(prefix="cspr-jobs-stream-anon-"))
    served = Served(Settings(data_dir=tmp, api_robots=ROBOT, api_anonymous_role="viewer"), InjectingBus())
    try:
        url = f"ws://127.0.0.1:{served.port}/api/v1/robots/{ROBOT}/stream"
        with open_stream(url):  # anonymous reads: accepted without a token, as intended
            pass
        assert refused_status(f"{url}?token=cspr_revoked-or-mistyped") == 403
    finally:
        served.stop()


@contextlib.contextmanager
def app_log() -> Iterator[list[logging.LogRecord]]:
    """The records of the job service's loggers (cspr.jobs, the routes' included) while the block runs."""
    records: list[logging.LogRecord] = []
    handler = logging.Handler(logging.DEBUG)
    handler.emit = records.append  # type: ignore[method-assign]
    lg = logging.getLogger("cspr.jobs")
    level = lg.level
    lg.addHandler(handler)
    lg.setLevel(logging.INFO)
    try:
        yield records
    finally:
        lg.removeHandler(handler)
        lg.setLevel(level)


def test_foreign_origin_refused_and_logged(server):
    """A page of another site opening the stream (its browser sends its Origin): refused before accepting (HTTP
    403 on the handshake) whatever the token, and logged with the origin."""
    viewer = server["tokens"]["viewer"]
    with app_log() as records:
        for origin in FOREIGN:
            assert refused_status(stream_url(server, token=viewer), {"Origin": origin}) == 403, origin
        header = {"Origin": "http://evil.example", "Authorization": f"Bearer {server['tokens']['operator']}"}
        assert refused_status(stream_url(server), header) == 403
    warned = [r.getMessage() for r in records if r.levelno == logging.WARNING and "Origin" in r.getMessage()]
    for origin in FOREIGN:
        assert any(repr(origin) in m for m in warned), (origin, warned)
    assert not any(viewer in m for m in warned)


def test_console_origin_and_no_origin_accepted(server):
    """The console's own origin, and clients without an Origin header (not browsers), subject to the token."""
    viewer = server["tokens"]["viewer"]
    with telemetry(server["bus"]):
        for headers in ({"Origin": CONSOLE}, None):
            with open_stream(stream_url(server, token=viewer), headers) as ws:
                assert json.loads(ws.recv(timeout=2))["type"] == "telemetry"
    # the allowed origin does not replace the token
    assert refused_status(stream_url(server), {"Origin": CONSOLE}) == 403
    assert refused_status(stream_url(server, token="cspr_not-a-token"), {"Origin": CONSOLE}) == 403


def test_origin_rule_follows_the_cors_setting_with_anonymous_reads():
    """With anonymous reads (no token needed) the Origin is what keeps other sites out; the allowed origins are
    CSPR_API_CONSOLE_ORIGIN's, as for CORS."""
    tmp = Path(tempfile.mkdtemp(prefix="cspr-jobs-stream-origin-"))
    console = "https://console.plant.example"
    settings = Settings(
        data_dir=tmp, api_robots=ROBOT, api_anonymous_role="viewer", api_console_origin=f"{console}, {CONSOLE}"
    )
    served = Served(settings, InjectingBus())
    try:
        url = f"ws://127.0.0.1:{served.port}/api/v1/robots/{ROBOT}/stream"
        for headers in ({"Origin": console}, {"Origin": CONSOLE}, None):
            with open_stream(url, headers):
                pass
        for origin in FOREIGN:
            assert refused_status(url, {"Origin": origin}) == 403, origin
        # the CORS middleware answers the same origins
        http = f"http://127.0.0.1:{served.port}/api/v1/jobs"
        pre = {"Access-Control-Request-Method": "GET"}
        for origin in (console, CONSOLE):
            r = httpx.options(http, headers={**pre, "Origin": origin})
            assert r.headers.get("access-control-allow-origin") == origin
        assert "access-control-allow-origin" not in httpx.options(http, headers={**pre, "Origin": FOREIGN[0]}).headers
    finally:
        served.stop()


def test_the_job_service_takes_in_telemetry_at_twice_its_stream_rate(tmp_path):
    """The job service's session drops each robot's telemetry beyond twice the stream's rate before Python sees it
    (cspr.jobs.service.open_bus; the drop itself: test_core_service.py::test_a_session_takes_in_telemetry_at_its_
    intake_rate), one rule per robot (one rule's budget would be shared by the robots it matches)."""
    from cspr.jobs.service import open_bus

    settings = Settings(
        data_dir=tmp_path, api_robots="r-1,r-2", api_stream_hz=15.0, api_zenoh_connect=f"tcp/127.0.0.1:{free_port()}"
    )
    bus = open_bus(settings)
    try:
        assert bus.bus.intake_hz == (("cspr/r-1/telemetry", 30.0), ("cspr/r-2/telemetry", 30.0))
    finally:
        bus.close()
