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
- a liveliness token ``cspr/<id>/alive`` lets services see the control service appear and vanish.
"""

from __future__ import annotations

import itertools
import logging
import math
import signal
import threading
import time
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import zenoh

from cspr import _core
from cspr.bus import contract
from cspr.bus.zenoh_config import BusConfig, open_session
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
#: How long a command waits for the pump to hand its reply over before draining the reply ring itself [s].
REPLY_PUMP_GRACE_S = 0.01
#: Longest sleep of the pump with nothing pushed [s]: only bounds how late it sees stop(); data wakes it at once.
PUMP_IDLE_WAIT_S = 0.2
MOTION_JOBS_KEPT = 256
# Modes with a current motion (loaded, running, paused or stopping): the state carries its planned path.
MOTION_MODES = frozenset({"ready", "running", "paused", "stopping"})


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
        self._svc = handle
        self._drives = self._make_drives(x0)
        # the C core's verb codes: VERBS is its table in enum order, from 1 (0 is no command)
        self._verb_code = {name: i + 1 for i, name in enumerate(contract.VERBS)}
        self._ids = itertools.count(1)
        self._send_lock = threading.Lock()  # the command ring has one producer: serialise zenoh's threads
        self._pending: dict[int, threading.Event] = {}
        self._replies: dict[int, dict] = {}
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
            contract.key_telemetry(rid), encoding=contract.ENCODING, congestion_control=zenoh.CongestionControl.BLOCK
        )
        self._pub_ev = s.declare_publisher(
            contract.key_events(rid), encoding=contract.ENCODING, congestion_control=zenoh.CongestionControl.BLOCK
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
        # the token last: a control service is "alive" once it answers
        self._token = s.liveliness().declare_token(contract.key_alive(rid))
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
        if self._pump:
            self._pump.join(timeout=2.0)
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
        for e in _core.svc_poll_events(self._svc):
            self._publish_event(e)
        records = _core.svc_poll_telemetry(self._svc, 256)
        if records:
            info = _core.svc_info(self._svc)
            for rec in records:
                self._publish_telemetry(rec, info)

    def _hand_over_replies(self) -> None:
        """Drain the loop's replies and set the event of each waiting command."""
        with self._reply_lock:
            for rep in _core.svc_poll_replies(self._svc):
                self._replies[rep["id"]] = rep
                ev = self._pending.pop(rep["id"], None)
                if ev is not None:
                    ev.set()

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
        msg = contract.make_event(
            robot_id=self.robot_id,
            seq=self._seq_ev,
            t=e["t"],
            kind=e["kind"],
            mode=e["mode"],
            detail=detail,
            job_id=self._motion_jobs.get(e["motion_id"]),
            motion_id=e["motion_id"],
            wall_time=e["wall_time"],  # when the loop emitted it (an e-stop's: when the loop braked)
        )
        self._seq_ev += 1
        self._pub_ev.put(contract.encode(msg))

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
        )

    def _on_state(self, query: object) -> None:
        try:
            query.reply(query.key_expr, contract.encode(self.state_message()), encoding=contract.ENCODING)
        except Exception:
            log.exception("state query failed")

    def _on_command(self, query: object) -> None:
        key = str(query.key_expr)
        verb = key.rsplit("/", 1)[-1]
        try:
            reply = self.command(verb, query.payload)
        except Exception as exc:  # never let a malformed request harm the control service
            log.exception("command %s failed", verb)
            reply = self._reject(verb, f"internal error: {exc}", None)
        try:
            query.reply(query.key_expr, contract.encode(reply), encoding=contract.ENCODING)
        except Exception:
            log.exception("could not reply to %s", key)

    def _reject(self, verb: str, reason: str, request_id: str | None) -> dict:
        tel = self._current()
        mode = self._mode()
        log.info("command %s rejected: %s", verb, reason)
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

    def command(self, verb: str, payload: object = b"") -> dict:
        """Validate and execute one command; returns the reply message (accepted or rejected with a reason)."""
        if verb not in contract.VERBS:
            return self._reject(verb, f"unknown command '{verb}' (valid: {', '.join(contract.VERBS)})", None)
        try:
            req = contract.parse_command(self.robot_id, verb, payload)
        except contract.ContractError as exc:
            if verb != "estop":
                return self._reject(verb, f"malformed request: {exc}", None)
            # an e-stop is honoured whatever came with it
            log.warning("e-stop with a malformed request (%s): honoured", exc)
            req = {"request_id": None}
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
        done = threading.Event()
        self._pending[cid] = done
        try:
            with self._send_lock:
                ok = _core.svc_send(self._svc, cid, self._verb_code[verb], waypoints, limits, payload_kg)
        except _core.CoreError as exc:  # the core could not plan the motion (a status, read as data)
            self._pending.pop(cid, None)
            return self._reject(verb, f"the core refused the motion: {exc.name}: {exc.message}", request_id)
        if not ok:
            self._pending.pop(cid, None)
            return self._reject(verb, "command queue full: the control loop is not keeping up", request_id)
        # the pump sets the event as soon as the loop has answered (it is woken by the loop); should the pump be held
        # up in a publish blocked by a slow consumer, the command drains the reply ring itself after a while
        if not done.wait(REPLY_PUMP_GRACE_S):
            self._hand_over_replies()
        if not done.wait(REPLY_TIMEOUT_S):
            self._pending.pop(cid, None)
            return self._reject(verb, "no reply from the control loop within 1 s", request_id)
        rep = self._replies.pop(cid)
        if rep["accepted"] and verb in ("load", "home"):
            self._loaded_motion = cid
        link = self.drive_link
        if verb == "reset" and rep["accepted"] and link is not None and link.bridge.lifecycle.value == "configured":
            # the drives back to operation enabled on the loop's holding torques (the walk takes a few cycles)
            threading.Thread(target=self._enable_drives, name="cspr-drives-enable", daemon=True).start()
        if rep["accepted"]:
            log.info("command %s accepted (%s -> %s)", verb, rep["mode_before"], rep["mode_after"])
        else:
            log.info("command %s rejected: %s", verb, rep["reason"])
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


def parse_endpoints(values: Sequence[str] | None) -> list[str] | None:
    """`--listen a,b --listen c` -> [a, b, c]; None when not given."""
    if not values:
        return None
    out: list[str] = []
    for v in values:
        out += [x.strip() for x in v.split(",") if x.strip()]
    return out
