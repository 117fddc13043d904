"""cspr: real-time control software for cable-suspended parallel robots.

The numeric core is C (``cspr._core``); this package is its Pythonic layer.
"""

from cspr.errors import CoreStatusError, CsprError
from cspr.tension_distribution import (
    CoreError,
    TDBatchResult,
    TDResult,
    TDStatus,
    TensionDistributor,
    distribute,
    distribute_batch,
)

__all__ = [
    "CoreError",
    "CoreStatusError",
    "CsprError",
    "Robot",
    "TDBatchResult",
    "TDResult",
    "TDStatus",
    "TensionDistributor",
    "distribute",
    "distribute_batch",
]
__version__ = "0.1.0"


def __getattr__(name: str) -> object:
    # Robot is imported lazily so that the TD layer does not depend on the config loader.
    if name == "Robot":
        from cspr.robot import Robot

        return Robot
    raise AttributeError(f"module 'cspr' has no attribute {name!r}")
