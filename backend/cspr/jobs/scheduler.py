"""The dispatcher: one thread that runs, per robot, one job at a time by priority then age, over the bus.

Per robot, when no job is active, the queue is not paused, auto-advance is on (or one manual step was allowed) and
the robot is idle: the next queued job becomes ``dispatched`` (committed), its first leg is sent (``load`` with
``job_id = "<job id>.<leg>"``, then ``start``) and it becomes ``running``. The robot's events drive the rest:
``completed`` of the last leg -> succeeded, of another leg -> the next leg after the dwell; ``aborted`` ->
cancelled (if we asked) or failed; ``fault`` or an e-stop -> failed. A rejected load or start fails the job with the
control service's reason.

At startup, jobs left dispatched/running are reconciled with the robot's state: if the robot is still on the
job's current leg, the scheduler follows it again; if it is idle at the end of that leg (progress 1), or its last
finished motion (the state's ``last_motion``) is that leg completed, the leg is taken as completed; a last motion
of that leg that ended otherwise ends the job with that outcome; otherwise the job is ``interrupted`` (never
re-run automatically: what happened while the service was down is unknown). A job whose leg the robot's state
names as its ``lost_motion`` (the control service restarted while the leg was under way: it reports the motion its
previous process lost) is ``interrupted`` at once, at reconciliation and while following it, with the restart as
its reason (no wait for the idle watchdog). While following a job, a robot seen at rest (idle, faulted,
e-stopped) whose last finished motion is the job's leg (its outcome event was lost, e.g. while the robot's link to
the bus was down) is taken as that event. A job that ends failed or interrupted holds its robot's queue until an
operator acknowledges (:meth:`JobStore.acknowledge`) or requeues it.

Several instances may share one database (PostgreSQL, or one SQLite file on one host): per robot, only the holder
of the dispatch lease (``queue_state.leader`` / ``lease_until``, renewed every ``LEASE_RENEW_S``) dispatches and
follows the robot's jobs; the others serve the API and drop the robot's events. When the holder stops it releases
the lease; when it dies the lease runs out (``lease_s``) and another instance takes it, reconciles the active job
as at a restart and goes on. Every tick that acts for a robot (commands, job writes) runs in a transaction that
first locks the robot's queue row and checks the lease (:meth:`Scheduler._fence`); the robot's state is polled
before that transaction, holding no lock.
Instances compare lease times on their own clocks: hosts sharing a database must be NTP-synchronised.
"""

from __future__ import annotations

import datetime as dt
import logging
import os
import queue
import socket
import threading
import time
import uuid
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Protocol

from sqlalchemy import bindparam, select

from cspr.jobs.db import Database
from cspr.jobs.models import ACTIVE_STATES, Job, QueueState, as_utc, utcnow
from cspr.jobs.store import JobStore, transition

log = logging.getLogger(__name__)

#: The queue's switches and whether a job is active, for :meth:`Scheduler._nothing_to_do`.
_IDLE_QUERY = select(
    QueueState.paused,
    QueueState.held_by,
    QueueState.auto_advance,
    QueueState.advance_credits,
    select(Job.id).where(Job.robot_id == QueueState.robot_id, Job.state.in_(ACTIVE_STATES)).exists().label("active"),
).where(QueueState.robot_id == bindparam("robot_id"))


def may_dispatch(paused: bool, held_by: str | None, auto_advance: bool, advance_credits: int) -> bool:
    """Whether the queue's switches let the next job go: not paused, not held, and automatic or with a step
    granted (the one rule for the tick's fast path and for the dispatch, which reads it again under the lock)."""
    return not paused and not held_by and (auto_advance or advance_credits > 0)


TICK_S = 0.05
STATE_POLL_S = 1.0
#: An active job whose robot is seen idle without the job for this long, with no outcome event, is interrupted.
LOST_OUTCOME_S = 3.0
#: Default dispatch lease [s]: how long a dead instance keeps its robots before another one takes them over.
LEASE_S = 10.0
#: The holder renews its lease this often [s] (at most a third of the lease); a follower looks this often.
LEASE_RENEW_S = 1.0


class Bus(Protocol):
    """What the scheduler needs of the bus (cspr.bus.client.BusClient has it)."""

    def state(self, robot_id: str, timeout: float = ...) -> dict: ...
    def command(self, robot_id: str, verb: str, body: dict | None = ..., timeout: float = ...) -> dict: ...
    def subscribe(self, robot_id: str, what: str, callback: Callable[[dict], None]) -> None: ...


def bus_job_id(job_id: str, leg: int) -> str:
    """The job id sent on the bus for one leg of a job."""
    return f"{job_id}.{leg}"


def _last_motion(st: dict) -> dict | None:
    """The state's last finished motion ``{id, job_id, outcome, t}``, or None (none finished since the control
    service started, or a control service older than the field)."""
    last = st.get("last_motion")
    return last if isinstance(last, dict) and last.get("job_id") else None


#: Clock tolerance between the control service's host and this one [s] when matching a lost motion to the dispatch
#: of its job (hosts are NTP-synchronised; a stale report of an earlier run is older by far more: a restart takes
#: seconds, and so do an interruption and a requeue).
LOST_MOTION_CLOCK_S = 1.0


def _lost_leg(st: dict, job: Job) -> dict | None:
    """The state's ``lost_motion {id, job_id, t}`` if it is the job's current leg of its current run: the control
    service restarted while that leg was loaded or under way. A requeued job reuses its bus job ids, so the lost
    motion must have been loaded after the job's last dispatch (t, Unix time [s])."""
    lost = st.get("lost_motion")
    if not isinstance(lost, dict) or lost.get("job_id") != bus_job_id(job.id, job.leg):
        return None
    dispatched = [as_utc(tr.at) for tr in job.transitions if tr.to_state == "dispatched"]
    if not dispatched or float(lost["t"]) < max(dispatched).timestamp() - LOST_MOTION_CLOCK_S:  # type: ignore[union-attr]
        return None
    return lost


def _lost_reason(robot_id: str, job: Job, lost: dict) -> str:
    at = dt.datetime.fromtimestamp(float(lost["t"]), dt.UTC).strftime("%H:%M:%S")
    return (
        f"the control service of {robot_id} restarted while leg {job.leg} was under way (its motion {lost['id']}, "
        f"loaded at {at} UTC, was lost with the process): interrupted, not re-run"
    )


def _holder_is_dead_here(leader: str) -> bool:
    """Whether a lease holder id (``host:pid:uuid``) names a process of this host that no longer exists: its
    lease need not be waited out (a restart on the same host takes over at once). Any doubt: False."""
    parts = leader.split(":")
    if len(parts) < 3 or ":".join(parts[:-2]) != socket.gethostname()[:40] or not parts[-2].isdigit():
        return False
    try:
        os.kill(int(parts[-2]), 0)
    except ProcessLookupError:
        return True
    except OSError:  # exists, someone else's
        return False
    return False


def parse_bus_job_id(value: str | None) -> tuple[str, int] | None:
    """(job id, leg) of a bus job id, or None."""
    if not value or "." not in value:
        return None
    jid, _, leg = value.rpartition(".")
    return (jid, int(leg)) if leg.isdigit() else None


@dataclass
class RobotTrack:
    """What the scheduler knows of one robot."""

    robot_id: str
    mode: str | None = None
    reachable: bool = False
    last_poll: float = 0.0
    next_leg_at: float | None = None
    abort_sent: bool = False
    idle_without_job_since: float | None = None
    reconciled: bool = False
    leader: bool = False
    renew_at: float = 0.0  # monotonic time of the next renewal (holder) or look at the lease (follower)
    # the last tick found nothing but an empty queue in the way of a dispatch (switches on, no job active, the
    # lease ours): only then can a new submission start a job before the next periodic tick
    waiting_for_jobs: bool = True
    events: queue.Queue = field(default_factory=queue.Queue)


class Scheduler:
    """Dispatches queued jobs to the robots and follows their events. ``start()``, ``stop()``."""

    def __init__(self, db: Database, bus: Bus, robot_ids: Sequence[str], lease_s: float = LEASE_S) -> None:
        self.db = db
        self.store = JobStore(db)
        self.bus = bus
        self.robots = {rid: RobotTrack(rid) for rid in robot_ids}
        self.lease_s = float(lease_s)
        self.renew_s = min(LEASE_RENEW_S, self.lease_s / 3.0)
        self.instance_id = f"{socket.gethostname()[:40]}:{os.getpid()}:{uuid.uuid4().hex[:8]}"
        self.store.ensure_queue_rows(list(self.robots))
        self._stop = threading.Event()
        self._wake = threading.Event()
        self._thread: threading.Thread | None = None
        for rid, track in self.robots.items():
            bus.subscribe(rid, "events", track.events.put)

    def start(self) -> None:
        """Start the dispatcher thread."""
        self._thread = threading.Thread(target=self._run, name="cspr-jobs-scheduler", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Stop the dispatcher thread; it releases its leases as it ends (jobs stay as they are; whoever dispatches
        next reconciles them). Waits for the tick in progress (its bus commands time out within seconds)."""
        self._stop.set()
        self._wake.set()
        if self._thread:
            self._thread.join(timeout=30.0)
            if self._thread.is_alive():
                log.error("scheduler: the dispatcher thread did not end; its leases run out on their own")
        else:
            self._release_leases()

    def leads(self, robot_id: str) -> bool:
        """Whether this instance holds the robot's dispatch lease."""
        return self.robots[robot_id].leader

    # --- the dispatch lease ------------------------------------------------------------------------------------
    def _hold_lease(self, track: RobotTrack) -> bool:
        """Take or renew the robot's lease if free, ours or run out; whether we hold it. Never once stopping."""
        if self._stop.is_set():
            return False
        if time.monotonic() < track.renew_at:  # holder: renewed recently; follower: looked recently
            return track.leader
        with self.db.session() as s:
            qs = self.store.queue_row(s, track.robot_id, lock=True)
            now = utcnow()
            until = as_utc(qs.lease_until)
            if track.leader and (qs.leader != self.instance_id or until is None or until < now):
                # ours ran out (a stall): whoever held it since may have moved the robot; start afresh
                log.warning("robot %s: %s's dispatch lease had run out; re-taking it", track.robot_id, self.instance_id)
                track.leader = False
            dead_here = qs.leader not in (None, self.instance_id) and _holder_is_dead_here(qs.leader)
            if qs.leader in (None, self.instance_id) or until is None or until < now or dead_here:
                if qs.leader not in (None, self.instance_id):
                    log.warning(
                        "robot %s: the dispatch lease of %s %s; %s takes over",
                        track.robot_id,
                        qs.leader,
                        "is held by a process of this host that has ended" if dead_here else f"ran out at {until}",
                        self.instance_id,
                    )
                qs.leader = self.instance_id
                qs.lease_until = now + dt.timedelta(seconds=self.lease_s)
                s.commit()
                if not track.leader:
                    log.info("robot %s: %s dispatches (lease %.1f s)", track.robot_id, self.instance_id, self.lease_s)
                    track.leader = True
                    track.reconciled = False  # follow what the previous holder left
                    track.next_leg_at = None
                    track.abort_sent = False
                    track.idle_without_job_since = None
                track.renew_at = time.monotonic() + self.renew_s
                return True
            s.commit()
        if track.leader:
            log.warning("robot %s: lost the dispatch lease to %s", track.robot_id, qs.leader)
        track.leader = False
        track.renew_at = time.monotonic() + self.renew_s
        return False

    def _fence(self, s: object, track: RobotTrack) -> bool:
        """In the transaction that is about to act for a robot (send commands, write its jobs): lock the queue row
        (SELECT ... FOR UPDATE, fresh values) and check that the lease is still ours and running. The row stays
        locked until the transaction ends, so no other instance can take the lease over meanwhile: it waits, then
        sees the lease renewed here. False (and we no longer lead) otherwise."""
        qs = self.store.queue_row(s, track.robot_id, lock=True)  # type: ignore[arg-type]
        until = as_utc(qs.lease_until)
        now = utcnow()
        if qs.leader == self.instance_id and until is not None and until > now:
            if until - now < dt.timedelta(seconds=self.lease_s - self.renew_s):
                qs.lease_until = now + dt.timedelta(seconds=self.lease_s)  # committed with the transaction
            return True
        log.warning("robot %s: the dispatch lease is no longer ours (holder %s)", track.robot_id, qs.leader)
        track.leader = False
        track.renew_at = 0.0
        return False

    def _release_leases(self) -> None:
        try:
            with self.db.session() as s:
                for track in self.robots.values():
                    if not track.leader:
                        continue
                    qs = s.get(QueueState, track.robot_id, with_for_update=True)
                    if qs is not None and qs.leader == self.instance_id:
                        qs.leader = None
                        qs.lease_until = None
                    track.leader = False
                s.commit()
        except Exception:  # the database may be gone at shutdown: the lease then runs out
            log.exception("scheduler: could not release the dispatch leases")

    def wake(self) -> None:
        """Look at the queues now (after a submission or a queue change)."""
        self._wake.set()

    def wake_for_submission(self, robot_id: str) -> None:
        """A job was queued for ``robot_id``: look now if that can start it, i.e. if the last tick found the
        robot waiting for jobs. Otherwise (paused, held, a job active, another instance's robot, the queue not
        empty) the new job changes nothing before the next periodic tick; a tick per submission would only
        compete with the submissions for the database's write lock (SQLite)."""
        track = self.robots.get(robot_id)
        if track is None or track.waiting_for_jobs:
            self._wake.set()

    # --- the loop --------------------------------------------------------------------------------------------
    def _run(self) -> None:
        try:
            while not self._stop.is_set():
                for track in self.robots.values():
                    try:
                        self._tick(track)
                    except Exception:
                        log.exception("scheduler: robot %s", track.robot_id)
                self._wake.wait(TICK_S)
                self._wake.clear()
        finally:
            self._release_leases()  # by the thread itself, after its last tick

    def _poll(self, track: RobotTrack, force: bool = False) -> dict | None:
        now = time.monotonic()
        if not force and now - track.last_poll < STATE_POLL_S:
            return None
        track.last_poll = now
        try:
            st = self.bus.state(track.robot_id, timeout=1.0)
        except (TimeoutError, ValueError) as exc:
            if track.reachable:
                log.warning("robot %s unreachable: %s", track.robot_id, exc)
            track.reachable = False
            return None
        track.reachable = True
        track.mode = st["mode"]
        return st

    def _nothing_to_do(self, robot_id: str) -> bool:
        """Whether this tick has nothing to do for the robot: no active job to follow and a queue that may not
        dispatch (paused, held, or manual with no step pending). Read in one statement on a read connection,
        without the write lock: a paused robot's ticks (20 a second) no longer take the write lock from the
        submissions' group commit, each for an ORM transaction of a few ms on a busy interpreter. Any change
        (resume, acknowledge, step) is seen by the next tick; the lease is renewed by :meth:`_hold_lease`."""
        with self.db.read_engine.connect() as conn:
            row = conn.execute(_IDLE_QUERY, {"robot_id": robot_id}).first()
        if row is None:
            return False  # no queue row yet: the full tick creates it
        paused, held_by, auto_advance, credits, active = row
        return not active and not may_dispatch(paused, held_by, auto_advance, credits)

    def _active(self, s: object, robot_id: str) -> Job | None:
        return s.scalar(select(Job).where(Job.robot_id == robot_id, Job.state.in_(ACTIVE_STATES)))  # type: ignore[attr-defined]

    def _tick(self, track: RobotTrack) -> None:
        track.waiting_for_jobs = False  # set again below if an empty queue is all that stops a dispatch
        if not self._hold_lease(track):
            while not track.events.empty():  # another instance follows this robot
                track.events.get_nowait()
            return
        # Ask the robot's state before the transaction (up to 1 s when it does not answer): no lock is held
        # meanwhile, so the API's writes do not wait for it. Forced while reconciling, else once a second; the
        # robot's events keep track.mode current in between.
        st = self._poll(track, force=not track.reconciled)
        if track.reconciled and track.events.empty() and self._nothing_to_do(track.robot_id):
            return
        with self.db.session() as s:
            # everything this tick does for the robot (commands, job writes) happens under the lease row's lock
            if not self._fence(s, track):
                return
            if not track.reconciled:
                self._reconcile(track, s, st)
                s.commit()
                return
            while True:
                try:
                    ev = track.events.get_nowait()
                except queue.Empty:
                    break
                self._on_event(track, ev, s)
            job = self._active(s, track.robot_id)
            if job is not None:
                self._follow(track, s, job, st)
            else:
                self._maybe_dispatch(track, s)
            s.commit()

    # --- reconciliation --------------------------------------------------------------------------------------
    def _reconcile(self, track: RobotTrack, s: object, st: dict | None) -> None:
        job = self._active(s, track.robot_id)
        if job is None:
            track.reconciled = True
            return
        if st is None:
            return  # wait for the robot; nothing else is dispatched to it meanwhile
        on = parse_bus_job_id(st["job"]["job_id"])
        mode = st["mode"]
        if on == (job.id, job.leg) and mode in ("running", "paused", "stopping"):
            log.info("job %s: robot %s still on leg %d (%s): following it again", job.id, track.robot_id, job.leg, mode)
            if job.state == "dispatched":
                transition(s, job, "running", f"reconciled at restart: robot {mode} on leg {job.leg}")
        elif on == (job.id, job.leg) and mode == "ready":
            self._send(track, s, job, "start")
        elif (
            on == (job.id, job.leg)
            and mode == "idle"
            and st["job"]["progress"] >= 1.0 - 1e-9
            and job.state == "running"  # started in this run (a requeued job reuses its bus job ids)
        ):
            # the leg completed while nobody followed it: go on from there
            if job.leg + 1 >= job.legs_total:
                self._finish(s, job, "succeeded", f"completed ({job.legs_total} motions; seen at reconciliation)")
            else:
                job.leg += 1
                track.next_leg_at = time.monotonic() + job.plan["legs"][job.leg].get("dwell_before_s", 0.0)
                log.info("job %s: leg %d completed unseen; leg %d next", job.id, job.leg - 1, job.leg)
        elif on == (job.id, job.leg - 1) and mode == "idle" and st["job"]["progress"] >= 1.0 - 1e-9:
            # the previous holder saw leg - 1 complete and was waiting the dwell before this leg
            track.next_leg_at = time.monotonic() + job.plan["legs"][job.leg].get("dwell_before_s", 0.0)
            log.info("job %s: reconciled between legs %d and %d", job.id, job.leg - 1, job.leg)
        elif (last := _last_motion(st)) is not None and last["job_id"] == bus_job_id(job.id, job.leg):
            self._reconcile_finished(track, s, job, last, mode)
        elif (lost := _lost_leg(st, job)) is not None:
            self._finish(s, job, "interrupted", _lost_reason(track.robot_id, job, lost))
        else:
            self._finish(
                s,
                job,
                "interrupted",
                f"job service restarted while the job was {job.state} (leg {job.leg}); the robot is {mode} "
                f"with {'job ' + st['job']['job_id'] if st['job']['job_id'] else 'no job'}: not re-run",
            )
        track.reconciled = True

    def _reconcile_finished(
        self,
        track: RobotTrack,
        s: object,
        job: Job,
        last: dict,
        mode: str,
        unseen: str = "while the job service was down",
    ) -> None:
        """The robot's last finished motion (its state's ``last_motion``) is the job's current leg: it finished
        while nobody followed it (``unseen`` says why). Completed: go on from there, as if its event had been seen;
        ended otherwise (aborted, fault, e-stop): the job ends with that outcome, which is known, not lost."""
        outcome, leg = last["outcome"], job.leg
        if outcome == "completed" and job.state == "running":
            if leg + 1 >= job.legs_total:
                self._finish(s, job, "succeeded", f"completed ({job.legs_total} motions; the last seen at restart)")
            else:
                job.leg = leg + 1
                track.next_leg_at = time.monotonic() + job.plan["legs"][job.leg].get("dwell_before_s", 0.0)
                log.info(
                    "job %s: leg %d completed while nobody followed it (the robot's last motion); leg %d next",
                    job.id,
                    leg,
                    job.leg,
                )
        elif outcome == "aborted" and job.cancel_requested:
            self._finish(s, job, "cancelled", f"cancelled while running (aborted on leg {leg}, seen at restart)")
        elif outcome == "completed":  # dispatched, never seen running: a rerun's bus id met an older motion
            self._finish(
                s,
                job,
                "interrupted",
                f"leg {leg} was dispatched, the robot is {mode}: its outcome is unknown, not re-run",
            )
        else:
            self._finish(s, job, "failed", f"{outcome} on leg {leg} {unseen} (robot {mode})")

    # --- events ----------------------------------------------------------------------------------------------
    def _on_event(self, track: RobotTrack, ev: dict, s: object) -> None:
        track.mode = ev.get("mode", track.mode)
        kind = ev.get("kind")
        ref = parse_bus_job_id(ev.get("job_id"))
        if ref is None or kind not in ("completed", "aborted", "fault", "mode"):
            return
        jid, leg = ref
        job = s.get(Job, jid)  # type: ignore[attr-defined]
        if job is None or job.state not in ACTIVE_STATES or leg != job.leg:
            return
        if kind == "completed":
            if leg + 1 >= job.legs_total:
                self._finish(s, job, "succeeded", f"completed ({job.legs_total} motions)")
            else:
                job.leg = leg + 1
                dwell = job.plan["legs"][job.leg].get("dwell_before_s", 0.0)
                track.next_leg_at = time.monotonic() + dwell
                log.info("job %s: leg %d done, leg %d in %.2f s", jid, leg, job.leg, dwell)
        elif kind == "aborted":
            if job.cancel_requested:
                self._finish(s, job, "cancelled", f"cancelled while running (aborted on leg {leg})")
            else:
                self._finish(s, job, "failed", f"aborted on leg {leg}: {ev.get('detail') or 'by the robot'}")
        elif kind == "fault":
            self._finish(s, job, "failed", f"fault on leg {leg}: {ev.get('detail') or 'fault'}")
        elif kind == "mode" and ev.get("mode") in ("estopped", "faulted"):
            self._finish(s, job, "failed", f"robot {ev['mode']} on leg {leg}")
        elif kind == "mode" and ev.get("mode") == "running" and job.state == "dispatched":
            transition(s, job, "running", f"robot running leg {leg}")  # type: ignore[arg-type]

    def _finish(self, s: object, job: Job, state: str, reason: str) -> None:
        transition(s, job, state, reason)  # type: ignore[arg-type]
        if state in ("failed", "interrupted"):
            # the robot stopped mid-job or never answered: the payload may hang half-gripped; an operator looks
            self.store.hold(s, job, reason)  # type: ignore[arg-type]
        track = self.robots.get(job.robot_id)
        if track:
            track.next_leg_at = None
            track.abort_sent = False
            track.idle_without_job_since = None

    # --- active job --------------------------------------------------------------------------------------------
    def _follow(self, track: RobotTrack, s: object, job: Job, st: dict | None) -> None:
        """``st``: the robot's state if it was polled this tick, else None."""
        now = time.monotonic()
        if job.cancel_requested:
            if track.next_leg_at is not None or track.mode in ("idle", None):
                self._finish(s, job, "cancelled", f"cancelled between motions (before leg {job.leg})")
                return
            if not track.abort_sent:
                track.abort_sent = True
                reply = self._command(track, "abort", {})
                if reply is not None and not reply["accepted"]:
                    log.warning("abort of job %s rejected: %s", job.id, reply["reason"])
                    track.abort_sent = False
            return
        if track.next_leg_at is not None:
            if now >= track.next_leg_at and track.mode == "idle":
                track.next_leg_at = None
                self._dispatch_leg(track, s, job)
            return
        # watchdog: an outcome event may have been lost
        if st is not None:
            on = parse_bus_job_id(st["job"]["job_id"])
            if on != (job.id, job.leg) and (lost := _lost_leg(st, job)) is not None:
                # the control service restarted under the job: known at once, no need to wait for the watchdog
                self._finish(s, job, "interrupted", _lost_reason(track.robot_id, job, lost))
                return
            last = _last_motion(st)
            if (
                st["mode"] in ("idle", "faulted", "estopped")
                and on != (job.id, job.leg)
                and job.state == "running"
                and last is not None
                and last["job_id"] == bus_job_id(job.id, job.leg)
            ):
                # the leg ended and its event never came (the robot's link was down: events are not replayed); the
                # robot's last finished motion is this leg, and says how it ended
                log.info(
                    "job %s: leg %d ended unseen (%s); taken from the robot's state", job.id, job.leg, last["outcome"]
                )
                self._reconcile_finished(track, s, job, last, st["mode"], "with its event lost")
                return
            if st["mode"] == "idle" and on != (job.id, job.leg):
                track.idle_without_job_since = track.idle_without_job_since or now
                if now - track.idle_without_job_since > LOST_OUTCOME_S:
                    self._finish(s, job, "interrupted", f"robot idle without the job on leg {job.leg}: outcome lost")
            else:
                track.idle_without_job_since = None

    def _maybe_dispatch(self, track: RobotTrack, s: object) -> None:
        qs = self.store.queue_row(s, track.robot_id)  # type: ignore[arg-type]
        if not may_dispatch(qs.paused, qs.held_by, qs.auto_advance, qs.advance_credits):
            return
        order = self.store.queue_ids(s, track.robot_id, 0, 1)  # type: ignore[arg-type]  (the next job's id only)
        if not order:
            track.waiting_for_jobs = True
            return
        if track.mode != "idle":  # polled once a second and set by the robot's events
            return
        # Take the job's row lock and read it (and the switches) afresh, so that a cancel, a removal or a pause
        # committed since the queue was read wins over the dispatch.
        qs = self.store.queue_row(s, track.robot_id, lock=True)  # type: ignore[arg-type]
        if not may_dispatch(qs.paused, qs.held_by, qs.auto_advance, qs.advance_credits):
            return
        job = s.get(Job, order[0], with_for_update=True, populate_existing=True)  # type: ignore[attr-defined]
        if job is None or job.state != "queued":
            return  # the next tick looks at the queue again
        if not qs.auto_advance:
            qs.advance_credits = 0
        transition(s, job, "dispatched", f"dispatched to {track.robot_id}")  # type: ignore[arg-type]
        s.commit()  # type: ignore[attr-defined]
        if not self._fence(s, track):  # the commit released the lease row: take it again before any command
            return  # the job stays dispatched; the lease's holder reconciles it
        self._dispatch_leg(track, s, job)

    def _dispatch_leg(self, track: RobotTrack, s: object, job: Job) -> None:
        leg = job.plan["legs"][job.leg]
        body = {
            "waypoints": leg["waypoints_deg"],
            "angle_unit": "deg",
            "payload_kg": leg["payload_kg"],
            "limits": leg["limits"],
            "job_id": bus_job_id(job.id, job.leg),
        }
        if self._send(track, s, job, "load", body):
            self._send(track, s, job, "start")

    def _send(self, track: RobotTrack, s: object, job: Job, verb: str, body: dict | None = None) -> bool:
        reply = self._command(track, verb, body or {})
        leg_name = job.plan["legs"][job.leg]["name"]
        if reply is None:
            self._finish(s, job, "failed", f"{verb} of leg {job.leg} ({leg_name}): control service unreachable")
            return False
        if not reply["accepted"]:
            self._finish(s, job, "failed", f"{verb} of leg {job.leg} ({leg_name}) rejected: {reply['reason']}")
            return False
        track.mode = reply["mode"]
        if verb == "start" and job.state == "dispatched":
            transition(s, job, "running", f"started leg {job.leg} ({leg_name})")  # type: ignore[arg-type]
        return True

    def _command(self, track: RobotTrack, verb: str, body: dict) -> dict | None:
        try:
            return self.bus.command(track.robot_id, verb, body, timeout=3.0)
        except (TimeoutError, ValueError) as exc:
            log.warning("robot %s: %s failed: %s", track.robot_id, verb, exc)
            return None
