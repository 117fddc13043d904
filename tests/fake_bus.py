"""One stand-in for :class:`cspr.bus.client.BusClient` in the job-service tests that need no real control service
(the real one runs in tests/test_jobs_e2e.py and tests/test_jobs_instances.py).

The robot is idle. ``accept``: the verbs it accepts (None: all); ``silent``: robot ids whose control service never
answers (TimeoutError, as the real client raises); ``job_id``/``progress``: the job its state reports;
``on_state``: called at each state query (to make something happen meanwhile). Commands are recorded in ``got``
as (robot_id, verb) and their bodies in ``bodies``. After an accepted ``load`` the reply's mode is ``ready``,
after ``start`` ``running``, else ``idle``.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Collection


class FakeBus:
    def __init__(
        self,
        accept: Collection[str] | None = None,
        silent: Collection[str] = (),
        job_id: str | None = None,
        progress: float = 0.0,
        on_state: Callable[[], None] | None = None,
    ) -> None:
        self.accept = None if accept is None else set(accept)
        self.silent = set(silent)
        self.job = {"job_id": job_id, "motion_id": 0, "progress": progress, "segment": 0}
        self.on_state = on_state
        self.got: list[tuple[str, str]] = []
        self.bodies: list[dict] = []
        self._lock = threading.Lock()

    @property
    def sent(self) -> list[str]:
        """The verbs received, in order."""
        return [verb for _, verb in self.got]

    def state(self, robot_id: str, timeout: float = 1.0) -> dict:
        if self.on_state:
            self.on_state()
        if robot_id in self.silent:
            raise TimeoutError(f"{robot_id}: no answer")
        valid = sorted(self.accept) if self.accept is not None else ["load", "home", "estop"]
        return {"robot_id": robot_id, "mode": "idle", "valid_commands": valid, "job": dict(self.job)}

    def command(self, robot_id: str, verb: str, body: dict | None = None, timeout: float = 3.0) -> dict:
        if robot_id in self.silent:
            raise TimeoutError(f"{robot_id}: no reply to {verb}")
        with self._lock:
            self.got.append((robot_id, verb))
            self.bodies.append(body or {})
        ok = self.accept is None or verb in self.accept
        mode = {"load": "ready", "start": "running"}.get(verb, "idle") if ok else "idle"
        return {
            "robot_id": robot_id,
            "verb": verb,
            "accepted": ok,
            "reason": "" if ok else f"{verb} not valid in idle",
            "mode_before": "idle",
            "mode": mode,
        }

    def subscribe(self, robot_id: str, what: str, callback: Callable[[dict], None]) -> None:
        pass
