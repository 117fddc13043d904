"""cspr: real-time control software for cable-suspended parallel robots.

The numeric core is C (``cspr._core``); this package is its Pythonic layer.
"""

import os as _os

# Before numpy is imported: OpenBLAS starts one thread per core that spins after every BLAS call. cspr's numeric
# work is in its C core, one thread each; on the 2-core machines it runs on, those spinning threads took the CPU
# from the control loop, the bus threads and the simulator (bench_control.py: whole Table I runs 268-351x real
# time with them, 406-431x without). A value set by the user wins; numpy imported before cspr keeps its own.
_os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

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
