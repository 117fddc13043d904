"""The control service: one robot's real-time loop (the C core) as a process on the Zenoh bus (``cspr core``).

The C loop thread (``cspr/robot_service.h``) owns the controller, the simulated plant and the mode state machine;
this module only moves data between its lock-free rings and the bus:

- a pump thread, woken by the loop whenever it pushes something (``svc_wait``: a futex, no polling), drains
  command replies, events (``cspr/<id>/events``) and telemetry (published on ``cspr/<id>/telemetry`` at the loop's
  telemetry rate, 200 Hz by default, ``--telemetry-hz`` up to the loop rate);
- queryables ``cspr/<id>/cmd/<verb>`` validate a request against the bus contract, check a motion before it is
  loaded (pose and cable limits, admissible tensions with the payload), hand it to the loop and answer with the
  loop's own decision (accepted, or rejected with the reason and the current mode);
- the queryable ``cspr/<id>/state`` answers mode, job progress, faults and the last finished motion;
- a liveliness token ``cspr/<id>/alive`` lets services see the control service appear and vanish;
- a link watch (Zenoh transport events, no polling) declares the service's link to the bus lost after
  ``link_timeout_s`` with no router and no peer or client session connected, and then lets the motion finish
  (``on_link_loss = "finish"``) or pauses it (``"stop"``), with the events ``link_lost`` and ``link_restored``;
- the motion file ``core-<id>.motion.json`` in the data dir names the motion under way (written when a motion is
  loaded, removed when it ends, by the Python side, never the loop): a restarted service reports it as
  ``lost_motion`` in its state, with the event ``motion_lost``.
"""

from __future__ import annotations

import itertools
import json
import logging
import math
import os
import signal
import threading
import time
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import zenoh

from cspr import _core
from cspr.bus import contract
from cspr.bus.zenoh_config import SEND_OPTIONS, BusConfig, open_session
from cspr.feasibility import unwrap_angles
from cspr.robot import Robot
from cspr.simulation import (
    ControllerGains,
    Mismatch,
    MotionLimits,
    SimConfig,
    SimulationInputError,
    apply_mismatch,
    check_motion,
    model_dict,
)

log = logging.getLogger(__name__)

#: The C core's status names by code (the telemetry's ``td.status``).
TD_STATUS = dict(enumerate(contract.STATUSES))
#: Commands valid in each mode: the loop's own table (robot_service.c), the one source of truth.
VALID_COMMANDS: dict[str, tuple[str, ...]] = {mode: tuple(v) for mode, v in _core.svc_names()["valid"].items()}
REPLY_TIMEOUT_S = 1.0
#: Longest single wait of a command for the loop's wake-up [s] (the loop wakes its waiters at every push).
REPLY_WAIT_SLICE_S = 0.05
#: The control service's thread switch interval [s] (Python's default 0.005): a command's thread, woken by Zenoh
#: or by the loop, waits at most about this long for the pump to hand over the interpreter.
SWITCH_INTERVAL_S = 0.0005
#: Longest sleep of the pump with nothing pushed [s]: only bounds how late it sees stop(); data wakes it at once.
PUMP_IDLE_WAIT_S = 0.2
MOTION_JOBS_KEPT = 256
# Modes with a current motion (loaded, running, paused or stopping): the state carries its planned path.
MOTION_MODES = frozenset({"ready", "running", "paused", "stopping"})
#: After the link comes back, how long the link events wait before they are published [s]: a put before the other
#: side's subscriptions have reached this session goes nowhere (docs/bus.md).
LINK_SETTLE_S = 0.5


def motion_file(data_dir: Path, robot_id: str) -> Path:
    """The control service's record of its active motion in its data dir (one file per robot id)."""
    return Path(data_dir) / f"core-{robot_id}.motion.json"


class MotionRecord:
    """The motion under way, kept in a small JSON file ``{"id", "job_id", "t"}`` (t: Unix time of the load [s]) so
    that a restarted process can report the motion its predecessor lost. Written atomically (a temporary file,
    fsync, rename, fsync of the folder), so a crash or a power loss leaves the old record or the new one, never a
    torn one. ``path`` None: nothing is kept (in-process tests)."""

    def __init__(self, path: Path | None) -> None:
        self.path = path

    def read(self) -> dict | None:
        """The recorded motion, or None (no file; an unreadable file is logged and ignored)."""
        if self.path is None or not self.path.exists():
            return None
        try:
            rec = json.loads(self.path.read_text())
            return {"id": int(rec["id"]), "job_id": rec.get("job_id"), "t": float(rec["t"])}
        except (OSError, ValueError, KeyError, TypeError) as exc:
            log.warning("motion file %s unreadable (%s): ignored", self.path, exc)
            return None

    def write(self, rec: dict | None) -> None:
        """Record ``rec`` (None: remove the record)."""
        if self.path is None:
            return
        if rec is None:
            try:
                self.path.unlink()
            except FileNotFoundError:
                return
            self._sync_dir()
            return
        self.path.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.path.with_name(f".{self.path.name}.{os.getpid()}.tmp")
        with open(tmp, "w") as fh:
            fh.write(json.dumps(rec))
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, self.path)
        self._sync_dir()

    def _sync_dir(self) -> None:
        fd = os.open(self.path.parent, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


@dataclass
class ServiceOptions:
    """Settings of one control service process."""

    robot_id: str = "cogiro-1"
    rate_hz: float = 2000.0
    telemetry_hz: float = 200.0
    home: tuple[float, ...] = (0.0, 0.0, 2.0, 0.0, 0.0, 0.0)  # [m, rad]
    start_pose: tuple[float, ...] | None = None  # default: home
    fifo_priority: int = 0
    cpu: int = -1
    lock_memory: bool = False
    gains: ControllerGains = field(default_factory=ControllerGains)
    limits: MotionLimits = field(default_factory=MotionLimits)
    mismatch: Mismatch = field(default_factory=Mismatch)
    sim: SimConfig = field(default_factory=SimConfig)
    #: the winches: "simulated" (the in-C plant), "simulated-can" (simulated CiA 402 drives on python-can virtual
    #: buses moved by the C plant, through the CAN bridge) or "can" (the robot file's [drives] buses: SocketCAN)
    drives: str = "simulated"
    #: the [drives] table (default: the robot file's); only for "simulated-can" and "can"
    drives_config: object | None = None
    #: folder of the motion file (Settings.data_dir for ``cspr core``); None: no record kept
    data_dir: Path | None = None
    #: on a lost link: "finish" the motion under way and hold, or "stop" it (pause); Settings.core_on_link_loss
    on_link_loss: str = "finish"
    #: how long the link must stay down to count as lost [s]; Settings.core_link_timeout_s
    link_timeout_s: float = 2.0


DRIVES_CHOICES = ("simulated", "simulated-can", "can")


class ControlService:
    """One robot's control loop on the bus. ``start()``, then ``stop()`` (or ``run_forever()``)."""

    def __init__(self, robot: Robot, bus: BusConfig, options: ServiceOptions | None = None) -> None:
        self.robot = robot
        self.bus = bus
        self.opt = options or ServiceOptions()
        self.robot_id = contract.check_robot_id(self.opt.robot_id)
        contract.check_schemas()  # fail at start, not at the first command, if the schemas disagree with the core
        home = np.asarray(self.opt.home, dtype=float)
        x0 = np.asarray(self.opt.start_pose if self.opt.start_pose is not None else self.opt.home, dtype=float)
        check_motion(robot, np.vstack([x0, home]))  # both statically feasible before anything starts
        self.ctrl_model = model_dict(robot)
        self.plant_model = apply_mismatch(self.ctrl_model, self.opt.mismatch)
        g = self.opt.gains
        ctrl_cfg = {k: (int(v) if isinstance(v, bool) else v) for k, v in g.model_dump().items()}
        sim_cfg = {
            "dt": 1.0 / self.opt.rate_hz,
            "n_substeps": self.opt.sim.n_substeps,
            "stop_time_s": self.opt.sim.stop_time_s,
            "max_position_error_m": self.opt.sim.max_position_error_m,
        }
        rt = {
            "rate_hz": self.opt.rate_hz,
            "fifo_priority": self.opt.fifo_priority,
            "cpu": self.opt.cpu,
            "lock_memory": int(self.opt.lock_memory),
        }
        every = max(1, round(self.opt.rate_hz / self.opt.telemetry_hz))
        status, handle = _core.svc_new(
            self.ctrl_model, ctrl_cfg, self.plant_model, sim_cfg, x0.tolist(), home.tolist(), rt, every
        )
        if status != 0:
            raise SimulationInputError(f"control service initialisation failed: {_core.status_message(status)}")
        if self.opt.on_link_loss not in contract.LINK_LOSS_POLICIES:
            raise ValueError(f"on_link_loss: {self.opt.on_link_loss!r} is not one of finish, stop")
        if not self.opt.link_timeout_s > 0.0:
            raise ValueError(f"link_timeout_s must be > 0, got {self.opt.link_timeout_s}")
        self._svc = handle
        self._drives = self._make_drives(x0)
        # the C core's verb codes: VERBS is its table in enum order, from 1 (0 is no command)
        self._verb_code = {name: i + 1 for i, name in enumerate(contract.VERBS)}
        self._ids = itertools.count(1)
        self._send_lock = threading.Lock()  # the command ring has one producer: serialise zenoh's threads
        self._pending: dict[int, threading.Event] = {}
        self._replies: dict[int, dict] = {}
        # e-stops from the bus answered by whichever thread drains the loop's reply (the pump, mostly): their
        # queries wait here, so no thread sleeps on them and the reply leaves one wake-up after the loop braked
        self._estop_queries: dict[int, _EstopQuery] = {}
        # the reply ring has one consumer at a time: the pump, or a waiting command whose pump is held up
        self._reply_lock = threading.Lock()
        # job id of each motion (load/home command id), for telemetry and events; bounded: a motion is long gone
        # after MOTION_JOBS_KEPT later loads
        self._motion_jobs: OrderedDict[int, str | None] = OrderedDict()
        # motion id -> its waypoints [m, rad], the first the held pose it starts from (the state's planned path)
        self._motion_paths: OrderedDict[int, list[list[float]]] = OrderedDict()
        self._loaded_motion = 0  # the motion of the last accepted load or home
        self._latest: dict | None = None
        self._latest_lock = threading.Lock()
        self._stop = threading.Event()
        self._seq_tel = 0
        self._seq_ev = 0
        self._t_start = time.time()
        self._session = None
        self._entities: list = []
        self._pump: threading.Thread | None = None
        self.rt_report: dict = {}
        self._ev_lock = threading.Lock()  # events come from the pump and from the link and motion threads
        # the motion file: what the previous process had under way, then the motion under way in this one
        self._record = MotionRecord(
            motion_file(self.opt.data_dir, self.robot_id) if self.opt.data_dir is not None else None
        )
        self.lost_motion = self._record.read()
        if self.lost_motion is not None:
            log.warning(
                "the previous control service of '%s' ended with motion %d (job %s, loaded at %s) under way: lost",
                self.robot_id,
                self.lost_motion["id"],
                self.lost_motion["job_id"],
                time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(self.lost_motion["t"])),
            )
        self._active: dict | None = None  # the record of the motion under way in this process
        self._record_lock = threading.Lock()
        self._record_wake = threading.Event()  # set by the pump when the loop pushed events (a motion may have ended)
        self._recorder: threading.Thread | None = None
        # the link to the bus: the sessions connected to this one (Zenoh transport events), and the declared loss
        self._link = threading.Condition()
        self._transports: set[str] = set()
        self._link_ever_up = False
        self._down_since: float | None = None  # monotonic [s]
        self._down_wall = 0.0
        self._up_wall = 0.0  # Unix time the link last came back [s]
        self._down_t = 0.0  # loop time the link last went down [s]
        self._loss: dict | None = None  # the declared loss not yet reported as restored
        self._losses = 0
        self._last_loss: dict | None = None
        self._link_thread: threading.Thread | None = None
        self._gil_threads: object | None = None  # cspr.drives.rt.GilThreads on CAN drives
        # the motion_lost event goes out once the link is up (the state reports the lost motion all along)
        self._lost_event_due = self.lost_motion is not None

    def _make_drives(self, x0: np.ndarray) -> object | None:
        """The CAN drives in the loop's place of the plant (cspr.drives.link), or None for the in-C plant."""
        kind = self.opt.drives
        if kind not in DRIVES_CHOICES:
            raise ValueError(f"drives: {kind!r} is not one of {', '.join(DRIVES_CHOICES)}")
        self.drive_faults: list = []  # DriveFault of the bridge, newest last (named in the fault events)
        if kind == "simulated":
            return None
        from cspr.drives.config import load_drives_config
        from cspr.drives.link import DriveLink, SimulatedCan

        cfg = self.opt.drives_config or load_drives_config(self.robot.source_path)
        if kind == "simulated-can":
            drives: object = SimulatedCan(
                cfg,
                self.plant_model,
                x0.tolist(),
                self.opt.rate_hz,
                prefix=f"cspr-{self.robot_id}",
                n_substeps=self.opt.sim.n_substeps,
                on_fault=self.drive_faults.append,
            )
            ring = drives.ring
        else:
            drives = DriveLink(cfg, self.opt.rate_hz, on_fault=self.drive_faults.append)
            ring = drives.ring
        _core.svc_attach_drives(self._svc, ring)
        return drives

    def _place_gil_threads(self) -> None:
        """On CAN drives, every Python thread of this process (the CAN path's, the pump, the recorder, the link
        watch, Zenoh's callback thread, the main thread) on one CPU and SCHED_FIFO, the CAN path's at ``[drives]
        rt_priority`` and the others under it: they all share the GIL the CAN threads wait for, and spread over
        cores at normal priority they stalled the CAN cycle (cspr.drives.rt, docs/drives.md). The C loop is no
        Python thread: it keeps its own priority and ``--cpu``."""
        if self.drive_link is None:
            return
        from cspr.drives.rt import GilThreads, resolve_cpu

        cfg = self.drive_link.config
        self._gil_threads = GilThreads(cfg.rt_priority, resolve_cpu(cfg.rt_cpu, avoid=self.opt.cpu))
        log.info("python threads: %s", self._gil_threads.apply())

    @property
    def drive_link(self) -> object | None:
        """The DriveLink of CAN drives (None with the in-C plant)."""
        d = self._drives
        return None if d is None else getattr(d, "link", d)

    # --- lifecycle --------------------------------------------------------------------------------------------
    def start(self) -> None:
        """Open the bus, declare everything, start the loop thread and the pump."""
        self._session = open_session(self.bus)
        s = self._session
        rid = self.robot_id
        # BLOCK, not Zenoh's default DROP for puts: after a stall of the host, the burst of records the pump then
        # publishes can fill Zenoh's transmit queue, and DROP loses them silently (seq gaps seen at 500 Hz on a
        # loaded machine). Blocked, the pump lets the loop's ring buffer them (256 records), and a real overflow is
        # counted there (loop.telemetry_dropped) instead of vanishing.
        self._pub_tel = s.declare_publisher(
            contract.key_telemetry(rid),
            encoding=contract.ENCODING,
            congestion_control=zenoh.CongestionControl.BLOCK,
            **SEND_OPTIONS,
        )
        self._pub_ev = s.declare_publisher(
            contract.key_events(rid),
            encoding=contract.ENCODING,
            congestion_control=zenoh.CongestionControl.BLOCK,
            **SEND_OPTIONS,
        )
        self._entities += [self._pub_tel, self._pub_ev]
        # one queryable for every verb, so that an unknown verb gets a reasoned rejection rather than silence
        self._entities.append(s.declare_queryable(contract.key_cmd_all(rid), self._on_command))
        self._entities.append(s.declare_queryable(contract.key_state(rid), self._on_state))
        if self._drives is not None:
            self._drives.start()  # CONFIGURED: samples flow into the ring before the loop reads it
        self.rt_report = _core.svc_start(self._svc)
        if self.drive_link is not None:
            self.drive_link.enable()  # on the loop's first holding torques
        for key in ("fifo", "mlock", "affinity"):
            log.info("control loop: %s", self.rt_report[key])
        self._pump = threading.Thread(target=self._pump_loop, name=f"cspr-pump-{rid}", daemon=True)
        self._pump.start()
        self._recorder = threading.Thread(target=self._record_loop, name=f"cspr-motion-file-{rid}", daemon=True)
        self._recorder.start()
        # history: the sessions already connected (a client's router) come first, as PUT events
        self._entities.append(s.info.declare_transport_events_listener(self._on_transport, history=True))
        self._link_thread = threading.Thread(target=self._link_loop, name=f"cspr-link-{rid}", daemon=True)
        self._link_thread.start()
        # the token last: a control service is "alive" once it answers
        self._token = s.liveliness().declare_token(contract.key_alive(rid))
        self._place_gil_threads()

        log.info(
            "control service '%s' up: robot %s, %g Hz loop, telemetry %g Hz, bus %s",
            rid,
            self.robot.name,
            self.opt.rate_hz,
            self.opt.telemetry_hz,
            self.bus.describe(),
        )

    def stop(self) -> None:
        """Withdraw from the bus and stop the loop thread."""
        self._stop.set()
        self._record_wake.set()
        with self._link:
            self._link.notify_all()
        for th in (self._pump, self._recorder, self._link_thread):
            if th:
                th.join(timeout=2.0)
        self._answer_open_estops()
        if self._session is not None:
            try:
                self._token.undeclare()
            except Exception:  # the session may already be closing
                log.debug("liveliness token already gone")
            for ent in self._entities:
                try:
                    ent.undeclare()
                except Exception:
                    log.debug("entity already undeclared")
            self._session.close()
            self._session = None
        _core.svc_stop(self._svc)
        if self._gil_threads is not None:
            self._gil_threads.restore()
            self._gil_threads = None
        if self._drives is not None:
            log.info("drives at stop: %s", self._drives.figures())  # the CAN figures of the run (docs/drives.md)
            self._drives.stop()
        log.info("control service '%s' stopped", self.robot_id)

    def run_forever(self) -> None:
        """Start, then serve until SIGINT or SIGTERM."""
        done = threading.Event()

        def _signal(signum: int, _frame: object) -> None:
            log.info("signal %d: stopping", signum)
            done.set()

        signal.signal(signal.SIGINT, _signal)
        signal.signal(signal.SIGTERM, _signal)
        self.start()
        try:
            while not done.wait(0.5):
                pass
        finally:
            self.stop()

    # --- the pump: rings -> bus ---------------------------------------------------------------------------------
    def _pump_loop(self) -> None:
        """Rings -> bus, woken by the loop: it blocks in svc_wait (GIL released) until the loop pushes a reply, an
        event or telemetry, then drains all three. Read the sequence before draining: a push during the drain moves
        it and the next wait returns at once, so nothing waits for a later push."""
        seen = _core.svc_wake_seq(self._svc)
        while not self._stop.is_set():
            try:
                self._drain()
            except Exception:  # the bus must not kill the loop's outlet
                log.exception("pump error")
            seen = _core.svc_wait(self._svc, seen, PUMP_IDLE_WAIT_S)

    def _drain(self) -> None:
        """Replies first (a command's caller is waiting on its event), then events, then telemetry."""
        self._hand_over_replies()
        events = _core.svc_poll_events(self._svc)
        for e in events:
            self._publish_event(e)
        if events and self._active is not None:
            self._record_wake.set()  # a motion may have ended: the recorder looks (the file I/O is its, not ours)
        records = _core.svc_poll_telemetry(self._svc, 256)
        if records:
            info = _core.svc_info(self._svc)
            for rec in records:
                self._publish_telemetry(rec, info)
                if self._estop_queries:  # an e-stop came in meanwhile: its reply goes before the next record
                    self._hand_over_replies()

    def _hand_over_replies(self) -> None:
        """Drain the loop's replies: set the event of each waiting command, answer each e-stop query (after the
        lock: a Zenoh reply is I/O), and refuse the e-stop queries the loop has not answered in time."""
        answer: list[tuple[_EstopQuery, dict | None]] = []
        with self._reply_lock:
            for rep in _core.svc_poll_replies(self._svc):
                q = self._estop_queries.get(rep["id"])
                if q is not None:
                    if q.take(rep):
                        answer.append((q, rep))
                        del self._estop_queries[rep["id"]]
                    continue
                ev = self._pending.pop(rep["id"], None)
                if ev is not None:  # a reply nobody waits for any more (timed out) is not kept
                    self._replies[rep["id"]] = rep
                    ev.set()
            if self._estop_queries:
                now = time.monotonic()
                for cid, q in list(self._estop_queries.items()):
                    if now > q.deadline and q.take(None):
                        answer.append((q, None))
                        del self._estop_queries[cid]
        for q, rep in answer:
            self._answer_estop(q, rep)

    def _answer_estop(self, q: _EstopQuery, rep: dict | None) -> None:
        """Reply to an e-stop query: the loop's reply, or its absence after REPLY_TIMEOUT_S."""
        if rep is None:
            reply = self._reject("estop", "no reply from the control loop within 1 s", q.request_id)
        else:
            reply = self._reply_of("estop", rep, q.request_id)
        self._send_estop_reply(q, reply)

    def _send_estop_reply(self, q: _EstopQuery, reply: dict) -> None:
        try:
            q.query.reply(q.query.key_expr, contract.encode(reply), encoding=contract.ENCODING, **SEND_OPTIONS)
        except Exception:
            log.exception("could not reply to an e-stop")
        q.query = None  # Zenoh's final message for the query goes when the query is dropped: now
        _log_reply(reply)

    def _telemetry_message(self, r: dict, info: dict) -> dict:
        """The telemetry message of one C record (svc_poll_telemetry) through the contract's builder."""
        has_polygon = bool(r["vertices"])
        # the C core zeroes tp and N on a tick without a TD solution (tensions held, or e-stopped on the brakes):
        # nothing to draw, left out
        has_basis = any(r["nullspace"])
        return contract.make_telemetry(
            self.robot_id,
            seq=self._seq_tel,
            t=r["t"],
            mode=r["mode"],
            motion_id=r["motion_id"],
            job_id=self._motion_jobs.get(r["motion_id"]),
            progress=r["progress"],
            segment=r["segment"],
            payload_kg=r["payload_kg"],
            pose_desired=r["x_d"],
            pose_actual=r["x"],
            velocity_desired=r["xd_d"],
            velocity_actual=r["xd"],
            cable_lengths=r["lengths"],
            tensions_commanded=r["t_cmd"],
            tensions_simulated=r["t_sim"],
            t_min=r["t_min"],
            t_max=r["t_max"],
            td_status=TD_STATUS.get(r["td_status"], "unknown"),
            td_vertices=r["vertices"],  # flat [l1, l2, l1, l2, ...] [N]
            td_centroid=r["centroid"] if has_polygon else None,
            td_margin_N=r["margin_lambda"],
            td_tp=r["tp"] if has_basis else None,  # t = tp + N lambda [N]: with N, the limit lines in the lambda plane
            td_nullspace=r["nullspace"] if has_basis else None,  # flat row-major m x 2
            position_error_mm=r["err_pos"] * 1e3,  # [m] -> [mm]
            orientation_error_deg=math.degrees(r["err_ori"]),
            faults=r["faults"],
            stop_reasons=r["stop_reasons"],
            rate_hz=self.opt.rate_hz,
            tick_us_max=r["tick_us_max"],
            jitter_us_max=r["jitter_us_max"],
            overruns=r["overruns"],
            telemetry_dropped=info["telemetry_dropped"],
            wall_time=r["wall_time"],  # when the loop sampled it, not when the pump published it
        )

    def _publish_telemetry(self, rec: dict, info: dict) -> None:
        msg = self._telemetry_message(rec, info)
        self._seq_tel += 1
        with self._latest_lock:
            self._latest = msg
        self._pub_tel.put(contract.encode(msg))

    def _publish_event(self, e: dict) -> None:
        detail = str(e["detail"])
        if e["kind"] == "fault":
            detail = ",".join(contract.names_from_bits(e["detail"], contract.STOP_REASONS)) or detail
            if self.drive_faults:  # which drive and why, from the CAN bridge
                detail = f"{detail}: {'; '.join(map(str, self.drive_faults[-4:]))}"[:1024]
        elif e["kind"] == "mode":
            detail = e["mode"]
        self._put_event(
            t=e["t"],
            kind=e["kind"],
            mode=e["mode"],
            detail=detail,
            job_id=self._motion_jobs.get(e["motion_id"]),
            motion_id=e["motion_id"],
            wall_time=e["wall_time"],  # when the loop emitted it (an e-stop's: when the loop braked)
        )

    def _put_event(self, **fields: object) -> None:
        with self._ev_lock:  # one seq order for the pump's events and the service's own
            msg = contract.make_event(robot_id=self.robot_id, seq=self._seq_ev, **fields)
            self._seq_ev += 1
            self._pub_ev.put(contract.encode(msg))

    def _loop_time(self) -> float:
        """The loop's time now [s] (its tick count over its rate)."""
        return _core.svc_info(self._svc)["ticks"] / self.opt.rate_hz

    def _publish_service_event(
        self,
        kind: str,
        detail: str,
        *,
        job_id: str | None = None,
        motion_id: int = 0,
        t: float | None = None,
        wall_time: float | None = None,
    ) -> None:
        """An event of the service itself (contract._SERVICE_EVENT_KINDS), logged as well: it may reach nobody."""
        log.warning("event %s: %s", kind, detail)
        try:
            self._put_event(
                t=self._loop_time() if t is None else t,
                kind=kind,
                mode=self._mode(),
                detail=detail[:1024],
                job_id=job_id,
                motion_id=motion_id,
                wall_time=wall_time,
            )
        except Exception:  # the session may be closing
            log.exception("could not publish the %s event", kind)

    # --- the motion file ---------------------------------------------------------------------------------------
    def _record_motion(self, rec: dict | None) -> dict | None:
        """Make ``rec`` the motion under way and write it to the motion file; returns the previous record."""
        with self._record_lock:
            prev, self._active = self._active, rec
            try:
                self._record.write(rec)
            except OSError:
                log.exception("motion file %s not written", self._record.path)
            return prev

    def _record_loop(self) -> None:
        """Clear the motion file once the recorded motion has ended (the loop's last finished motion is it, or a later
        one). Woken by the pump when the loop pushed events; the file I/O stays off the pump."""
        while not self._stop.is_set():
            self._record_wake.wait()
            self._record_wake.clear()
            with self._record_lock:
                rec = self._active
                if rec is None or _core.svc_info(self._svc)["last_motion_id"] < rec["id"]:
                    continue
                self._active = None
                try:
                    self._record.write(None)
                except OSError:
                    log.exception("motion file %s not removed", self._record.path)
            log.debug("motion %d ended: motion file cleared", rec["id"])

    # --- the link to the bus -----------------------------------------------------------------------------------
    def _on_transport(self, ev: object) -> None:
        """Zenoh transport event (a session connected to this one opened, PUT, or closed, DELETE): Zenoh's thread."""
        zid = str(ev.transport.zid)  # type: ignore[attr-defined]
        with self._link:
            if ev.kind == zenoh.SampleKind.PUT:  # type: ignore[attr-defined]
                self._transports.add(zid)
            else:
                self._transports.discard(zid)
            up = bool(self._transports)
            if up:
                if self._down_since is not None:
                    self._up_wall = time.time()
                self._link_ever_up = True
                self._down_since = None
            elif self._down_since is None:
                self._down_since = time.monotonic()
                self._down_wall = time.time()
                self._down_t = self._loop_time()  # the loop's clock lags the wall clock under load: read it now
            self._link.notify_all()

    def link_state(self) -> dict:
        """The state's ``link`` object."""
        with self._link:
            return {
                "on_loss": self.opt.on_link_loss,
                "timeout_s": self.opt.link_timeout_s,
                "up": bool(self._transports),
                "losses": self._losses,
                "last_loss": dict(self._last_loss) if self._last_loss else None,
            }

    def _link_loop(self) -> None:
        """Declare the link lost once it has been down for link_timeout_s (after it was up once: a service nobody
        has reached yet has nothing to lose), act on it, and report the loss once the link is back. Sleeps on the
        transport events' condition until the next deadline: no polling."""
        while True:
            with self._link:
                while True:
                    if self._stop.is_set():
                        return
                    now = time.monotonic()
                    if self._loss is None and self._down_since is not None and self._link_ever_up:
                        left = self._down_since + self.opt.link_timeout_s - now
                        if left <= 0.0:
                            todo, down_wall, down_t = "lose", self._down_wall, self._down_t
                            break
                        self._link.wait(left)
                    elif self._loss is not None and self._down_since is None:
                        todo = "restore"
                        break
                    elif self._lost_event_due and self._transports:
                        todo = "lost_motion"
                        break
                    else:
                        self._link.wait()
            if todo == "lose":
                self._declare_loss(down_wall, down_t)
            elif todo == "lost_motion":
                if self._stop.wait(LINK_SETTLE_S):  # let the other side's subscriptions arrive
                    return
                self._lost_event_due = False
                lm = self.lost_motion
                self._publish_service_event(
                    "motion_lost",
                    f"the previous control service process ended with motion {lm['id']} under way (loaded at "  # type: ignore[index]
                    f"{time.strftime('%Y-%m-%dT%H:%M:%SZ', time.gmtime(lm['t']))}): it is not resumed",  # type: ignore[index]
                    job_id=lm["job_id"],  # type: ignore[index]
                )
            else:
                if self._stop.wait(LINK_SETTLE_S):  # let the other side's subscriptions arrive
                    return
                with self._link:
                    if self._down_since is not None:  # down again meanwhile: the loss goes on
                        continue
                    loss, self._loss = self._loss, None
                    self._last_loss["duration_s"] = max(self._up_wall - loss["wall_time"], 0.0)  # type: ignore[index]
                    last = dict(self._last_loss)  # type: ignore[arg-type]
                self._report_loss(loss, last)

    def _declare_loss(self, down_wall: float, down_t: float) -> None:
        """The link is lost: pause the motion under way ("stop") or let it run ("finish")."""
        mode = self._mode()
        tel = self._current()
        motion_id = int(tel["motion_id"]) if tel and mode in MOTION_MODES else 0
        job_id = self._motion_jobs.get(motion_id) if motion_id else None
        # moving: running, or stopping (an abort or a fault's stop, which ends at rest by itself)
        action = "finish" if mode in ("running", "stopping") else "none"
        if mode == "running" and self.opt.on_link_loss == "stop":
            reply = self.command("pause")
            if reply["accepted"]:
                action = "paused"
            elif self._mode() == "running":
                action = "pause_refused"
                log.error("link lost: the pause was refused: %s", reply["reason"])
            # else the motion ended between the look and the pause: it finished
        loss = {
            "wall_time": down_wall,
            "t": down_t,  # the loop time it went down [s]
            "action": action,
            "motion_id": motion_id,
            "job_id": job_id,
            "mode": mode,
        }
        with self._link:
            self._loss = loss
            self._losses += 1
            self._last_loss = {
                "wall_time": down_wall,
                "duration_s": None,
                "action": action,
                "motion_id": motion_id,
                "job_id": job_id,
            }
        # no session is connected, so nobody could receive an event now: logged now, kept in the state's
        # link.last_loss, and published as the event link_lost when the link is back
        loss["detail"] = self._loss_detail(loss)
        log.warning("link lost: %s", loss["detail"])

    def _loss_detail(self, loss: dict) -> str:
        what = {
            "none": f"nothing was moving (mode {loss['mode']})",
            "finish": f"motion {loss['motion_id']} runs on to its end and holds (on_link_loss finish)",
            "paused": f"motion {loss['motion_id']} paused: a controlled stop on its path (on_link_loss stop)",
            "pause_refused": f"motion {loss['motion_id']}: the pause was refused",
        }[loss["action"]]
        return f"no router, peer or client connected for {self.opt.link_timeout_s:g} s: link lost; {what}"

    def _report_loss(self, loss: dict, last: dict) -> None:
        """The link is back: the loss event, stamped with the loop and wall times at which the link went down, then
        the restoration."""
        self._publish_service_event(
            "link_lost",
            loss["detail"],
            job_id=loss["job_id"],
            motion_id=loss["motion_id"],
            t=loss["t"],
            wall_time=loss["wall_time"],
        )
        self._publish_service_event(
            "link_restored",
            f"link back after {last['duration_s']:.1f} s down; mode {self._mode()}"
            + (" (nothing resumes by itself: 'resume' or 'abort')" if self._mode() == "paused" else ""),
            job_id=loss["job_id"],
            motion_id=loss["motion_id"],
        )

    # --- queryables ------------------------------------------------------------------------------------------
    def _current(self) -> dict | None:
        with self._latest_lock:
            return self._latest

    def _mode(self) -> str:
        """The loop's mode now (its atomic mirror), not the last telemetry's."""
        return _core.svc_info(self._svc)["mode"]

    def state_message(self) -> dict:
        """The reply of the state queryable (the mode and the last finished motion from the loop now, the job
        progress and faults from the last telemetry)."""
        tel = self._current()
        info = _core.svc_info(self._svc)
        mode = info["mode"]
        last_id = info["last_motion_id"]  # 0 until a motion has finished
        return contract.make_state(
            self.robot_id,
            t=tel["t"] if tel else 0.0,
            mode=mode,
            valid_commands=VALID_COMMANDS[mode],
            job_id=tel["job_id"] if tel else None,
            motion_id=tel["motion_id"] if tel else 0,
            progress=tel["progress"] if tel else 0.0,
            segment=tel["segment"] if tel else 0,
            faults=tel["faults"] if tel else (),
            stop_reasons=tel["stop_reasons"] if tel else (),
            uptime_s=time.time() - self._t_start,
            robot_name=self.robot.name,
            t_min=self.robot.t_min,
            t_max=self.robot.t_max,
            zenoh=self.bus.describe(),
            last_motion_id=last_id,
            last_motion_job_id=self._motion_jobs.get(last_id),
            last_motion_outcome=info["last_motion_outcome"],
            last_motion_t=info["last_motion_t"],
            # the planned path while a motion is loaded or under way (the loop's mode now, not the last telemetry's)
            motion_path_id=self._loaded_motion if mode in MOTION_MODES else 0,
            motion_waypoints=self._motion_paths.get(self._loaded_motion),
            loop=info,  # ticks, overruns, skipped_periods (after overruns, never run back to back)
            lost_motion=self.lost_motion,
            link=self.link_state(),
        )

    def _on_state(self, query: object) -> None:
        try:
            query.reply(
                query.key_expr, contract.encode(self.state_message()), encoding=contract.ENCODING, **SEND_OPTIONS
            )
        except Exception:
            log.exception("state query failed")

    def _on_command(self, query: object) -> None:
        key = str(query.key_expr)
        verb = key.rsplit("/", 1)[-1]
        if verb == "estop":
            try:
                self._estop_query(query)
                return
            except Exception:  # answered as any command below (the loop may have braked already: it stays so)
                log.exception("e-stop failed")
        try:
            reply = self.command(verb, query.payload, log_reply=False)
        except Exception as exc:  # never let a malformed request harm the control service
            log.exception("command %s failed", verb)
            reply = self._reject(verb, f"internal error: {exc}", None)
        try:
            query.reply(query.key_expr, contract.encode(reply), encoding=contract.ENCODING, **SEND_OPTIONS)
        except Exception:
            log.exception("could not reply to %s", key)
        _log_reply(reply)  # after the reply: the log's write is not in the caller's round trip

    def _reject(self, verb: str, reason: str, request_id: str | None) -> dict:
        tel = self._current()
        mode = self._mode()
        return contract.make_reply(
            robot_id=self.robot_id,
            verb=verb[:64] or "?",
            accepted=False,
            reason=reason,
            mode_before=mode,
            mode=mode,
            t=tel["t"] if tel else 0.0,
            request_id=request_id,
        )

    def command(self, verb: str, payload: object = b"", log_reply: bool = True) -> dict:
        """Validate and execute one command; returns the reply message (accepted or rejected with a reason), logged
        unless log_reply is False (the bus's queryable logs it once the reply is sent)."""
        reply = self._command(verb, payload)
        if log_reply:
            _log_reply(reply)
        return reply

    def _command(self, verb: str, payload: object) -> dict:
        if verb not in contract.VERBS:
            return self._reject(verb, f"unknown command '{verb}' (valid: {', '.join(contract.VERBS)})", None)
        if verb == "estop":
            return self._estop(payload)
        try:
            req = contract.parse_command(self.robot_id, verb, payload)
        except contract.ContractError as exc:
            return self._reject(verb, f"malformed request: {exc}", None)
        request_id = req.get("request_id")
        waypoints = None
        limits = None
        payload_kg = float(req.get("payload_kg") or 0.0)
        if verb in ("load", "home"):
            try:
                waypoints, limits = self._plan_inputs(verb, req, payload_kg)
            except SimulationInputError as exc:
                return self._reject(verb, str(exc), request_id)
        if verb == "reset" and self.drive_link is not None and self.drive_link.bridge.lifecycle.value == "error":
            try:  # the drives first (CiA 402 fault reset), so that the loop's next samples are clean
                self.drive_link.reset()
            except RuntimeError as exc:
                return self._reject(verb, f"drive fault reset failed: {exc}", request_id)
            self.drive_faults.clear()
        cid = next(self._ids)
        if verb in ("load", "home"):
            self._motion_jobs[cid] = req.get("job_id")
            self._motion_paths[cid] = waypoints
            while len(self._motion_jobs) > MOTION_JOBS_KEPT:
                self._motion_jobs.popitem(last=False)
            while len(self._motion_paths) > MOTION_JOBS_KEPT:
                self._motion_paths.popitem(last=False)
        # a motion is on record before the loop can move it (a home starts at once), so that a crash from here on
        # is reported by the next process; a refusal puts the previous record back
        prev_record = (
            self._record_motion({"id": cid, "job_id": req.get("job_id"), "t": time.time()})
            if verb in ("load", "home")
            else None
        )
        done = threading.Event()
        self._pending[cid] = done
        seen = _core.svc_wake_seq(self._svc)  # before the send: the loop's wake-up for the reply is not missed
        try:
            with self._send_lock:
                ok = _core.svc_send(self._svc, cid, self._verb_code[verb], waypoints, limits, payload_kg)
        except _core.CoreError as exc:  # the core could not plan the motion (a status, read as data)
            self._pending.pop(cid, None)
            self._unrecord(verb, cid, prev_record)
            return self._reject(verb, f"the core refused the motion: {exc.name}: {exc.message}", request_id)
        if not ok:
            self._pending.pop(cid, None)
            self._unrecord(verb, cid, prev_record)
            return self._reject(verb, "command queue full: the control loop is not keeping up", request_id)
        rep = self._await_reply(cid, done, seen)
        if rep is None:  # the loop may still take it: the record stays (a false report, not a miss)
            return self._reject(verb, "no reply from the control loop within 1 s", request_id)
        if rep["accepted"] and verb in ("load", "home"):
            self._loaded_motion = cid
        elif verb in ("load", "home"):
            self._unrecord(verb, cid, prev_record)
        link = self.drive_link
        if verb == "reset" and rep["accepted"] and link is not None and link.bridge.lifecycle.value == "configured":
            # the drives back to operation enabled on the loop's holding torques (the walk takes a few cycles)
            threading.Thread(target=self._enable_drives, name="cspr-drives-enable", daemon=True).start()
        return self._reply_of(verb, rep, request_id)

    def _estop(self, payload: object) -> dict:
        """The e-stop's own path: handed to the loop first, its request read afterwards (for its request_id: an
        e-stop is honoured whatever came with it), so that the loop brakes without waiting for the validation."""
        cid = next(self._ids)
        done = threading.Event()
        self._pending[cid] = done
        seen = _core.svc_wake_seq(self._svc)
        with self._send_lock:
            ok = _core.svc_send(self._svc, cid, self._verb_code["estop"], None, None, 0.0)
        request_id = self._estop_request_id(payload)
        if not ok:
            self._pending.pop(cid, None)
            return self._reject("estop", "command queue full: the control loop is not keeping up", request_id)
        rep = self._await_reply(cid, done, seen)
        if rep is None:
            return self._reject("estop", "no reply from the control loop within 1 s", request_id)
        return self._reply_of("estop", rep, request_id)

    def _estop_request_id(self, payload: object) -> str | None:
        """The request_id of an e-stop already handed to the loop: it is honoured whatever came with it, so a
        malformed request is only logged."""
        try:
            return contract.parse_command(self.robot_id, "estop", payload).get("request_id")
        except contract.ContractError as exc:
            log.warning("e-stop with a malformed request (%s): honoured", exc)
            return None

    def _estop_query(self, query: object) -> None:
        """An e-stop from the bus: handed to the loop, its request read (for its request_id), and the query left
        for the thread that drains the loop's reply to answer (``_hand_over_replies``), so that Zenoh's thread
        returns at once and the reply needs no further wake-up. If the loop answered before the request was read,
        this thread answers."""
        cid = next(self._ids)
        q = _EstopQuery(query, time.monotonic() + REPLY_TIMEOUT_S)
        with self._reply_lock:
            self._estop_queries[cid] = q
        try:
            self._estop_query_sent(cid, q, query)
        except BaseException:  # the caller answers it: not left for the pump to answer a second time
            with self._reply_lock:
                self._estop_queries.pop(cid, None)
            raise

    def _estop_query_sent(self, cid: int, q: _EstopQuery, query: object) -> None:
        with self._send_lock:
            ok = _core.svc_send(self._svc, cid, self._verb_code["estop"], None, None, 0.0)
        request_id = self._estop_request_id(query.payload)
        if not ok:
            with self._reply_lock:
                self._estop_queries.pop(cid, None)
            q.request_id = request_id
            self._answer_reject(q, "command queue full: the control loop is not keeping up")
            return
        rep = q.read(request_id)
        if rep is not _EstopQuery.WAITING:
            with self._reply_lock:
                self._estop_queries.pop(cid, None)
            self._answer_estop(q, rep)
        try:
            self._hand_over_replies()  # the pump may be busy: whoever drains first answers
        except Exception:  # the pump drains them too: the e-stop is answered all the same
            log.exception("draining the replies after an e-stop")

    def _answer_open_estops(self) -> None:
        """At stop, with the pump gone: the e-stops the loop answered meanwhile get their reply, the others (if any)
        a refusal that says why, rather than no reply at all."""
        try:
            self._hand_over_replies()
        except Exception:  # the loop may be gone: nothing more to drain
            log.exception("draining the replies at stop")
        with self._reply_lock:
            left, self._estop_queries = list(self._estop_queries.values()), {}
        for q in left:
            if q.read(q.request_id) is _EstopQuery.WAITING:  # not answered by the callback's thread either
                try:
                    self._answer_reject(q, "the control service is stopping")
                except Exception:
                    log.exception("could not refuse an open e-stop at stop")

    def _answer_reject(self, q: _EstopQuery, reason: str) -> None:
        self._send_estop_reply(q, self._reject("estop", reason, q.request_id))

    def _await_reply(self, cid: int, done: threading.Event, seen: int) -> dict | None:
        """The loop's reply to command ``cid``, or None after REPLY_TIMEOUT_S. The caller's thread waits on the
        loop's wake-up itself (``svc_wait``, the GIL released) and drains the replies, rather than wait for the
        pump to be scheduled and hand it over (the pump, busy with telemetry, may also hand it over first)."""
        deadline = time.monotonic() + REPLY_TIMEOUT_S
        while True:
            self._hand_over_replies()
            if done.is_set():
                return self._replies.pop(cid)
            left = deadline - time.monotonic()
            if left <= 0.0:
                self._hand_over_replies()  # a reply that came in the meantime is not left behind
                with self._reply_lock:
                    self._pending.pop(cid, None)
                    return self._replies.pop(cid, None)
            seen = _core.svc_wait(self._svc, seen, min(left, REPLY_WAIT_SLICE_S))

    def _reply_of(self, verb: str, rep: dict, request_id: str | None) -> dict:
        """The reply message of the loop's reply ``rep``."""
        return contract.make_reply(
            robot_id=self.robot_id,
            verb=verb,
            accepted=bool(rep["accepted"]),
            reason=rep["reason"],
            mode_before=rep["mode_before"],
            mode=rep["mode_after"],
            t=rep["t"],
            request_id=request_id,
        )

    def _unrecord(self, verb: str, cid: int, prev: dict | None) -> None:
        """A load or home the loop did not take: the motion file names the motion under way before it again."""
        with self._record_lock:
            if self._active is None or self._active["id"] != cid:
                return
        if prev is not None and _core.svc_info(self._svc)["last_motion_id"] >= prev["id"]:
            prev = None  # it ended meanwhile
        self._record_motion(prev)
        log.debug("%s %d not taken: motion file back to %s", verb, cid, prev)

    def _enable_drives(self) -> None:
        try:
            self.drive_link.enable()
        except RuntimeError:
            log.exception("drives not enabled after the reset")

    def _plan_inputs(self, verb: str, req: dict, payload_kg: float) -> tuple[list, dict]:
        """Waypoints in rad starting at the held pose, checked before motion, and the limits."""
        # the loop's own held pose (updated every tick), so a motion always starts exactly there
        here = np.asarray(_core.svc_held_pose(self._svc), dtype=float)
        if verb == "home":
            target = [np.asarray(self.opt.home, dtype=float)]
        else:
            wp = np.asarray(req["waypoints"], dtype=float)
            if req.get("angle_unit", "deg") == "deg":
                wp[:, 3:] = np.radians(wp[:, 3:])
            target = list(wp)
        rows = [here, *target]  # the motion starts where the robot holds
        if len(rows) > _core.MAX_WAYPOINTS:
            raise SimulationInputError(f"{len(rows) - 1} waypoints: at most {_core.MAX_WAYPOINTS - 1}")
        # each angle turns the short way from the pose before it (rz 179 -> -179 deg is a 2 deg turn, not 358)
        waypoints = unwrap_angles(np.vstack(rows))
        check_motion(self.robot, waypoints, payload_kg, self.opt.sim.path_check_step_m, from_current=True)
        limits = self.opt.limits.model_dump()
        if req.get("limits"):
            try:
                limits = MotionLimits(**{**limits, **req["limits"]}).model_dump()
            except Exception as exc:
                raise SimulationInputError(f"limits: {exc}") from None
        return waypoints.tolist(), limits


class _EstopQuery:
    """An e-stop query waiting for the loop's reply. Two parties finish it: the thread that read the request
    (``read``: its request_id) and the one that drained the loop's reply (``take``); the second one answers."""

    WAITING = object()  # read(): the loop's reply has not come yet

    __slots__ = ("_lock", "_read", "_rep", "deadline", "query", "request_id")

    def __init__(self, query: object, deadline: float) -> None:
        self.query = query
        self.deadline = deadline  # [s] monotonic: refused after it
        self.request_id: str | None = None
        self._lock = threading.Lock()
        self._read = False
        self._rep: object = _EstopQuery.WAITING

    def read(self, request_id: str | None) -> object:
        """The request is read: the loop's reply if it came first (this thread answers), else WAITING."""
        with self._lock:
            self.request_id = request_id
            self._read = True
            return self._rep

    def take(self, rep: dict | None) -> bool:
        """The loop's reply (None: timed out); True if the request is read, so the caller answers now."""
        with self._lock:
            if rep is not None or self._rep is _EstopQuery.WAITING:  # a timeout does not undo a reply
                self._rep = rep
            return self._read


def _log_reply(reply: dict) -> None:
    if reply["accepted"]:
        log.info("command %s accepted (%s -> %s)", reply["verb"], reply["mode_before"], reply["mode"])
    else:
        log.info("command %s rejected: %s", reply["verb"], reply["reason"])


def parse_endpoints(values: Sequence[str] | None) -> list[str] | None:
    """`--listen a,b --listen c` -> [a, b, c]; None when not given."""
    if not values:
        return None
    out: list[str] = []
    for v in values:
        out += [x.strip() for x in v.split(",") if x.strip()]
    return out
