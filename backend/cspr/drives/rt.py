"""Real-time placement of the CAN path's Python threads: SCHED_FIFO priorities and one CPU for all of them.

Every Python thread of a process shares one GIL. Two facts measured here (docs/drives.md, "The GIL on one CPU"):

- A SCHED_FIFO CAN thread that wants the GIL waits for whichever thread holds it. If that thread runs at normal
  priority, a busy process can preempt it while it holds the GIL (priority inversion); so every Python thread the
  CAN path can wait on runs SCHED_FIFO too, under the CAN threads' priority (:meth:`GilThreads.apply`).
- Spread over two cores, the threads hand the GIL to each other across cores at every frame (a wake-up on the other
  core, the woken thread then waits for the GIL the first one still holds): the CAN path of ``cspr core --drives
  simulated-can`` took ~0.9 core of CPU and 89-98 % complete cycles. On one CPU a SCHED_FIFO thread runs until it
  blocks, so the GIL is free whenever the next one is scheduled: 315-405 us of cyclic-thread CPU per cycle instead of
  550-700, 99.7-100 % complete cycles. So they all run on one CPU (``[drives] rt_cpu``); the C control loop is no
  Python thread and keeps its own affinity (``--cpu``).

Nothing here runs in a control tick: these are start-up calls (a few syscalls per thread).
"""

from __future__ import annotations

import dataclasses
import logging
import os
import threading
from collections.abc import Sequence

__all__ = ["CAN_THREAD_PREFIXES", "GilThreads", "fifo_can_threads", "pin_threads", "resolve_cpu", "set_fifo"]

logger = logging.getLogger(__name__)

#: Names of the threads of the CAN path: the bridge's, python-can's notifiers (canopen's networks: the bridge's
#: services and, simulated, the drives') and cyclic send tasks (simulated drives' heartbeats).
CAN_THREAD_PREFIXES = ("cspr-can-", "Notifier for bus", "Cyclic send task")

#: How far under the CAN threads' priority the process's other Python threads run (``GilThreads``): a CAN thread
#: woken on the shared CPU preempts them at once and waits at most one switch interval for the GIL.
OTHERS_BELOW = 10


def set_fifo(native_ids: Sequence[int], priority: int, what: str) -> bool:
    """SCHED_FIFO ``priority`` for each thread (Linux thread ids, ``threading.Thread.native_id``); False, with one
    logged warning, if the kernel refuses it (no CAP_SYS_NICE / rtprio limit) or the platform has no SCHED_FIFO:
    the threads then keep normal scheduling. A thread that ended meanwhile is skipped. ``priority`` 0: nothing
    asked, False."""
    if priority <= 0:
        return False
    try:
        for tid in native_ids:
            try:
                os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(priority))
            except ProcessLookupError:
                continue  # the thread ended
    except (PermissionError, OSError, AttributeError) as exc:
        logger.warning("%s: SCHED_FIFO %d refused (%s); normal scheduling", what, priority, exc)
        return False
    return True


def fifo_can_threads(priority: int) -> bool:
    """SCHED_FIFO ``priority`` for every thread of the CAN path in this process (:data:`CAN_THREAD_PREFIXES`).
    All of them, not the bridge's alone: they share one GIL, and a bridge thread that preempts the simulated
    drive (or canopen notifier) that must answer it, or waits for the GIL a starved normal thread holds, gains
    nothing (bench/bench_drives.py, docs/drives.md)."""
    return set_fifo(can_thread_ids(), priority, "drives") if priority > 0 else False


def can_thread_ids() -> list[int]:
    """Linux thread ids of this process's CAN-path threads (:data:`CAN_THREAD_PREFIXES`)."""
    return [t.native_id for t in threading.enumerate() if t.name.startswith(CAN_THREAD_PREFIXES) and t.native_id]


def resolve_cpu(setting: str | int, avoid: int = -1) -> int | None:
    """The CPU for a ``[drives] rt_cpu`` setting: ``"off"`` -> None (no affinity); a number -> that CPU;
    ``"auto"`` -> the highest-numbered CPU this thread may run on other than ``avoid`` (the control loop's
    ``--cpu``; -1: none), or the only one."""
    if setting == "off":
        return None
    if setting != "auto":
        return int(setting)
    try:
        allowed = sorted(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return None  # no affinity on this platform
    others = [c for c in allowed if c != avoid]
    return (others or allowed)[-1]


def pin_threads(native_ids: Sequence[int], cpu: int, what: str) -> bool:
    """Affinity {``cpu``} for each thread; False, with one logged warning, if refused (a CPU outside the
    cgroup's set, a platform without affinity). A thread that ended meanwhile is skipped."""
    try:
        for tid in native_ids:
            try:
                os.sched_setaffinity(tid, {cpu})
            except ProcessLookupError:
                continue
    except (OSError, AttributeError, ValueError) as exc:
        logger.warning("%s: CPU %d refused (%s); no affinity", what, cpu, exc)
        return False
    return True


@dataclasses.dataclass
class _Saved:
    policy: int
    priority: int
    affinity: set[int]


class GilThreads:
    """Every Python thread of this process on one CPU, the CAN path's at SCHED_FIFO ``priority`` and the others at
    ``priority - OTHERS_BELOW`` (see the module doc); :meth:`restore` puts back what each had (a service started
    inside another program, e.g. a test, must not leave that program's threads real-time).

    Threads created later by these threads inherit their CPU and policy (Linux ``clone``), so apply once every
    long-lived thread is up (``ControlService.start``'s end) and again after starting more, if any.
    """

    def __init__(self, priority: int, cpu: int | None) -> None:
        self.priority = priority
        self.others_priority = max(1, priority - OTHERS_BELOW) if priority > 0 else 0
        self.cpu = cpu
        self._saved: dict[int, _Saved] = {}
        self.report: dict[str, object] = {}

    def apply(self) -> dict[str, object]:
        """Place every Python thread alive now; returns (and keeps in ``report``) what was granted."""
        threads = [t for t in threading.enumerate() if t.native_id]
        can = [t.native_id for t in threads if t.name.startswith(CAN_THREAD_PREFIXES)]
        others = [t.native_id for t in threads if not t.name.startswith(CAN_THREAD_PREFIXES)]
        for tid in can + others:
            if tid not in self._saved:
                try:
                    self._saved[tid] = _Saved(
                        os.sched_getscheduler(tid), os.sched_getparam(tid).sched_priority, os.sched_getaffinity(tid)
                    )
                except (OSError, AttributeError):
                    continue
        pinned = self.cpu is not None and pin_threads(can + others, self.cpu, "python threads")
        can_fifo = set_fifo(can, self.priority, "drives") if can else False
        others_fifo = set_fifo(others, self.others_priority, "python threads") if others else False
        self.report = {
            "cpu": self.cpu if pinned else None,
            "threads": len(threads),
            "can_threads": len(can),
            "can_fifo": self.priority if can_fifo else 0,
            "others_fifo": self.others_priority if others_fifo else 0,
        }
        return self.report

    def restore(self) -> None:
        """Each placed thread still alive back to its policy, priority and CPUs from before :meth:`apply`."""
        for tid, s in self._saved.items():
            try:
                os.sched_setscheduler(tid, s.policy, os.sched_param(s.priority))
                os.sched_setaffinity(tid, s.affinity)
            except (OSError, AttributeError):
                continue  # ended, or not ours to change any more
        self._saved.clear()
