"""The exception family of cspr: one base class, and one class for every status of the C core.

Every exception the package raises on purpose derives from :class:`CsprError`, so a caller can catch all of them
with one ``except``. The older names keep their builtin bases (``ValueError``/``RuntimeError``), so code that
caught those keeps working:

- ``cspr._core.CoreError`` (``ValueError``): what the C binding itself raises for a core status (``code``,
  ``name``, ``message``); :meth:`CoreStatusError.from_core` maps it when a caller wants the Python class.
- :class:`CoreStatusError` (``RuntimeError``): a status of the C core, with ``code``, ``name`` and ``message``
  from the core's table (``status.c``). :class:`cspr.tension_distribution.CoreError` (TD, workspace grid) and
  :class:`cspr.robot.KinematicsError` (also a ``ValueError``) are its subclasses.
- :class:`cspr.robot.RobotConfigError` (``ValueError``): a robot model file is missing or invalid.
- :class:`cspr.simulation.SimulationInputError` (``ValueError``): a motion or parameter refused before it starts;
  when a pose check refused it, ``feasibility`` holds the verdict as data (:class:`cspr.feasibility.Feasibility`).
- :class:`cspr.jobs.planning.JobRejectedError` (``ValueError``): a job that cannot run, with its ``errors``.

Callers read the attributes, never the message text: messages are for people.
"""

from __future__ import annotations

__all__ = ["CoreStatusError", "CsprError"]


class CsprError(Exception):
    """Base class of every exception cspr raises on purpose."""


def _core_text(code: int) -> tuple[str, str]:
    """(name, message) of a core status from the C core's table; placeholders when the core is not built."""
    try:
        from cspr import _core  # imported here so that this module loads without the C extension
    except ImportError:  # pragma: no cover - the extension is part of every install
        return f"status_{code}", f"core status {code}"
    return str(_core.status_name(int(code))), str(_core.status_message(int(code)))


class CoreStatusError(CsprError, RuntimeError):
    """A failure status of the C core.

    Attributes:
        code: the status code (``cspr/status.h``; 0 is success and never raised).
        name: its short name, e.g. ``"infeasible"``.
        message: its sentence from the core's message table.
        context: what was being done, e.g. ``"workspace grid"`` ("" when not given).
    """

    def __init__(
        self, code: int, name: str | None = None, message: str | None = None, *, context: str = "", text: str = ""
    ) -> None:
        looked_up = _core_text(code) if name is None or message is None else ("", "")
        self.code = int(code)
        self.name = name if name is not None else looked_up[0]
        self.message = message if message is not None else looked_up[1]
        self.context = context
        default = f"{self.name}: {self.message}"
        super().__init__(text or (f"{context}: {default}" if context else default))

    @classmethod
    def from_core(cls, exc: BaseException, context: str = "") -> CoreStatusError:
        """The family's error for an exception raised by the C binding (``cspr._core.CoreError``, which carries
        ``code``, ``name`` and ``message``); read as attributes, never parsed from the text."""
        code = int(getattr(exc, "code", -1))
        return cls(code, getattr(exc, "name", None), getattr(exc, "message", None), context=context)
