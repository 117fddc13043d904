"""cspr's winch drives over CAN: the CiA 402 bridge, simulated drives and the drives' configuration (docs/drives.md).

The names below are imported lazily (python-can and canopen load only when one is used; ``python -m
cspr.drives.od`` runs without importing the bridge first).
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS: dict[str, str] = {
    "DriveBridge": "cspr.drives.bridge",
    "DriveFault": "cspr.drives.bridge",
    "DrivesStartError": "cspr.drives.bridge",
    "FaultReason": "cspr.drives.bridge",
    "Lifecycle": "cspr.drives.bridge",
    "Measurement": "cspr.drives.bridge",
    "BusLoadError": "cspr.drives.config",
    "DrivesConfig": "cspr.drives.config",
    "DrivesConfigError": "cspr.drives.config",
    "check_bus_load": "cspr.drives.config",
    "load_drives_config": "cspr.drives.config",
    "DriveLink": "cspr.drives.link",
    "PlantShafts": "cspr.drives.link",
    "SimulatedCan": "cspr.drives.link",
    "IntegratorShafts": "cspr.drives.simdrive",
    "ShaftModel": "cspr.drives.simdrive",
    "SimulatedDrives": "cspr.drives.simdrive",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name not in _EXPORTS:
        raise AttributeError(f"module 'cspr.drives' has no attribute {name!r}")
    return getattr(importlib.import_module(_EXPORTS[name]), name)
