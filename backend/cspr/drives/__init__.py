"""cspr's winch drives over CAN: the CiA 402 bridge, simulated drives and the drives' configuration (docs/drives.md).

python-can and canopen are imported only when this package is (the rest of cspr does not need them).
"""

from __future__ import annotations

from cspr.drives.bridge import DriveBridge, DriveFault, DrivesStartError, FaultReason, Lifecycle, Measurement
from cspr.drives.config import BusLoadError, DrivesConfig, DrivesConfigError, check_bus_load, load_drives_config
from cspr.drives.simdrive import IntegratorShafts, ShaftModel, SimulatedDrives

__all__ = [
    "BusLoadError",
    "DriveBridge",
    "DriveFault",
    "DrivesConfig",
    "DrivesConfigError",
    "DrivesStartError",
    "FaultReason",
    "IntegratorShafts",
    "Lifecycle",
    "Measurement",
    "ShaftModel",
    "SimulatedDrives",
    "check_bus_load",
    "load_drives_config",
]
