"""Typed settings of cspr, read from the environment (prefix ``CSPR_``).

Example: ``CSPR_ROBOTS_DIR=/etc/cspr/robots CSPR_LOG_LEVEL=debug cspr ...``.
"""

from __future__ import annotations

import functools
import logging
from pathlib import Path

from pydantic import field_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

#: The repository's robot model folder: <repo>/shared/robots (this file is <repo>/backend/cspr/settings.py).
DEFAULT_ROBOTS_DIR: Path = Path(__file__).resolve().parents[2] / "shared" / "robots"
#: The repository's schema folder: <repo>/shared/schemas (the bus contract is under bus/v<N>/).
DEFAULT_SCHEMAS_DIR: Path = Path(__file__).resolve().parents[2] / "shared" / "schemas"

_LOG_LEVELS: tuple[str, ...] = ("CRITICAL", "ERROR", "WARNING", "INFO", "DEBUG", "NOTSET")


class Settings(BaseSettings):
    """All configuration of cspr in one place; each field can be set by the variable ``CSPR_<FIELD>``."""

    model_config = SettingsConfigDict(env_prefix="CSPR_", extra="ignore", frozen=True)

    #: Folder holding the robot model files ``<name>.toml``.
    robots_dir: Path = DEFAULT_ROBOTS_DIR
    #: Folder holding the JSON Schemas (``bus/v1/<kind>.schema.json`` for the Zenoh bus contract).
    schemas_dir: Path = DEFAULT_SCHEMAS_DIR
    #: Level name of the ``logging`` root logger (CRITICAL, ERROR, WARNING, INFO, DEBUG), case-insensitive.
    log_level: str = "INFO"

    @field_validator("log_level")
    @classmethod
    def _check_log_level(cls, value: str) -> str:
        """Normalise the level name to upper case and refuse unknown names (fail fast)."""
        level = value.strip().upper()
        if level not in _LOG_LEVELS:
            raise ValueError(f"unknown log level {value!r}; expected one of {', '.join(_LOG_LEVELS)}")
        return level

    @property
    def log_level_number(self) -> int:
        """The ``logging`` module's numeric value of ``log_level``."""
        return logging.getLevelNamesMapping()[self.log_level]


@functools.lru_cache(maxsize=1)
def get_settings() -> Settings:
    """Return the process-wide settings, read from the environment once (call ``get_settings.cache_clear()``
    to re-read them, e.g. in tests)."""
    return Settings()
