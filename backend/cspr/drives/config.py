"""Drives as data: the ``[drives]`` table of a robot model file, its validation and the bus-load check.

Example (``shared/robots/cogiro.toml``)::

    [drives]
    eds = "../drives/cspr-winch-cia402.eds"   # relative to the robot file
    mode = "cst"                               # cyclic synchronous torque; "csp": position (alternative)
    cycle_hz = 500.0
    [[drives.bus]]
    name = "can0"
    interface = "socketcan"
    channel = "can0"
    bitrate = 1000000
    node_ids = [1, 2, 3, 4]
    cables = [0, 1, 2, 3]

Scaling (counts <-> rad, per mille of rated torque <-> N m, gear ratio) is in ``[drives.scaling]``; missing keys
come from ``[winch]`` (``encoder_counts_per_rev``, ``gear_ratio``). Positions and velocities are those of the motor
shaft (the encoder is on the motor); the drum angle is the motor angle / ``gear_ratio`` (eq. (16) of the 2013 paper).
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from pathlib import Path
from typing import Annotated, Any, Literal, Self

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from cspr.drives.od import DEFAULT_EDS, PDO_OBJECTS

__all__ = [
    "BusConfig",
    "BusLoad",
    "BusLoadError",
    "DrivesConfig",
    "DrivesConfigError",
    "PdoConfig",
    "ScalingConfig",
    "bus_loads",
    "check_bus_load",
    "frame_bits",
    "load_drives_config",
]

#: Classic CAN frame overhead with 11-bit ids [bit]: SOF 1, id 11, RTR 1, IDE 1, r0 1, DLC 4, CRC 15, CRC
#: delimiter 1, ACK 2, EOF 7, interframe space 3.
_FRAME_OVERHEAD_BITS = 47
#: Bits of an 11-bit frame exposed to bit stuffing besides the data: SOF .. CRC = 34 [bit].
_STUFFED_OVERHEAD_BITS = 34


def frame_bits(data_bytes: int, *, worst_case: bool = True) -> int:
    """Bits on the wire of a classic CAN frame with an 11-bit id and ``data_bytes`` data bytes.

    Worst-case bit stuffing adds one bit per 4 bits after the first 5 of the stuffed region
    (``floor((34 + 8 n - 1) / 4)``): an 8-byte frame is 111 bits unstuffed, 135 bits worst case.
    """
    if not 0 <= data_bytes <= 8:
        raise ValueError(f"classic CAN carries 0 to 8 data bytes, got {data_bytes}")
    bits = _FRAME_OVERHEAD_BITS + 8 * data_bytes
    if worst_case:
        bits += (_STUFFED_OVERHEAD_BITS + 8 * data_bytes - 1) // 4
    return bits


class _Table(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


NodeId = Annotated[int, Field(ge=1, le=127)]


class BusConfig(_Table):
    """One CAN bus and the drives on it."""

    name: str  # cspr's name of the bus (events, counters)
    interface: str = "socketcan"  # python-can interface ("socketcan" on the plant; "virtual" in simulation)
    channel: str  # python-can channel ("can0")
    bitrate: int = Field(default=1_000_000, gt=0, le=1_000_000)  # nominal bit rate [bit/s] (classic CAN)
    node_ids: list[NodeId]  # CANopen node id of each drive on this bus
    cables: list[Annotated[int, Field(ge=0)]]  # cable index (0-based, the robot file's order) of each drive

    @model_validator(mode="after")
    def _check(self) -> Self:
        if len(self.node_ids) != len(self.cables):
            raise ValueError(
                f"bus {self.name}: {len(self.node_ids)} node_ids but {len(self.cables)} cables (one of each per drive)"
            )
        if len(set(self.node_ids)) != len(self.node_ids):
            raise ValueError(f"bus {self.name}: node_ids {self.node_ids} repeat a node id")
        if not self.node_ids:
            raise ValueError(f"bus {self.name}: no drives")
        return self


class PdoConfig(_Table):
    """Which objects travel in each PDO (names of :data:`cspr.drives.od.PDO_OBJECTS`), per drive.

    RPDOs go master -> drive, TPDOs drive -> master; each is sent on every SYNC (transmission type 1).
    """

    rpdo: list[list[str]] = [["controlword", "target_torque"]]
    tpdo: list[list[str]] = [["statusword", "position_actual"], ["velocity_actual", "torque_actual"]]

    @model_validator(mode="after")
    def _check(self) -> Self:
        problems = []
        for kind, pdos in (("rpdo", self.rpdo), ("tpdo", self.tpdo)):
            if not 1 <= len(pdos) <= 4:
                problems.append(f"{kind}: {len(pdos)} PDOs, expected 1 to 4")
            for k, names in enumerate(pdos):
                unknown = [n for n in names if n not in PDO_OBJECTS]
                if unknown:
                    problems.append(f"{kind}[{k}]: unknown objects {unknown}; known: {sorted(PDO_OBJECTS)}")
                    continue
                size = sum(PDO_OBJECTS[n].bits for n in names) // 8
                if size > 8:
                    problems.append(f"{kind}[{k}]: {size} bytes, a classic CAN frame carries 8")
        if problems:
            raise ValueError("; ".join(problems))
        return self

    def rpdo_bytes(self) -> list[int]:
        return [sum(PDO_OBJECTS[n].bits for n in names) // 8 for names in self.rpdo]

    def tpdo_bytes(self) -> list[int]:
        return [sum(PDO_OBJECTS[n].bits for n in names) // 8 for names in self.tpdo]


class ScalingConfig(_Table):
    """Drive units <-> SI, the same for every drive."""

    counts_per_rev: int = Field(gt=0)  # position counts per MOTOR revolution [counts/rev] (0x608F)
    rated_torque_Nm: float = Field(gt=0.0, allow_inf_nan=False)  # noqa: N815  # 1000 per mille [N m] (0x6076)
    gear_ratio: float = Field(gt=0.0, allow_inf_nan=False)  # motor turns per drum turn [-] (0x6091)
    max_torque_Nm: float = Field(gt=0.0, allow_inf_nan=False)  # noqa: N815  # drive torque limit [N m] (0x6072)

    @property
    def rad_per_count(self) -> float:
        """Motor angle per position count [rad]."""
        return 2.0 * math.pi / self.counts_per_rev

    @property
    def nm_per_unit(self) -> float:
        """Torque per torque unit (one per mille of the rated torque) [N m]."""
        return self.rated_torque_Nm / 1000.0


class DrivesConfig(_Table):
    """The ``[drives]`` table: every drive of the robot, its buses, the cycle and the supervision limits."""

    eds: Path = DEFAULT_EDS  # the drives' EDS (a relative path in the file is relative to the robot file)
    mode: Literal["cst", "csp"] = "cst"  # cyclic synchronous torque (cspr's controller) or position (alternative)
    cycle_hz: float = Field(default=500.0, gt=0.0, le=8000.0)  # SYNC rate [Hz]
    #: Share of the cycle after SYNC in which every TPDO must have arrived [-]; the RPDOs go out after it.
    tpdo_window: float = Field(default=0.6, gt=0.05, lt=0.95)
    #: Missing TPDO cycles in a row (any drive) that stop the bridge [-]; each one is counted anyway. 10 (20 ms at
    #: 500 Hz): runs of up to 5 were measured at 500 Hz under SCHED_FIFO on a loaded VM (docs/drives.md).
    missing_tpdo_limit: int = Field(default=10, ge=1)
    heartbeat_producer_ms: int = Field(default=100, ge=1, le=65535)  # drive heartbeat period (0x1017) [ms]
    heartbeat_timeout_ms: int = Field(default=350, ge=1)  # no heartbeat for this long: drive lost [ms]
    #: Largest worst-case bus load accepted at start [-] (headroom for SDO, EMCY, heartbeats, retransmissions).
    max_bus_load: float = Field(default=0.8, gt=0.0, le=1.0)
    boot_timeout_s: float = Field(default=2.0, gt=0.0)  # boot-up / SDO answer wait at start [s]
    enable_timeout_s: float = Field(default=1.0, gt=0.0)  # CiA 402 walk to operation enabled [s]
    #: SCHED_FIFO priority (1-99) of the bridge's cyclic and receiver threads (and, simulated, of the drives'
    #: threads); 0: normal scheduling. Refused (no CAP_SYS_NICE / rtprio limit): a logged warning, normal
    #: scheduling. Under the 2 kHz loop's priority (the loop preempts the bus, never the reverse).
    rt_priority: int = Field(default=40, ge=0, le=99)
    #: The one CPU of every Python thread of the CAN path (the bridge's, the drives', and in ``cspr core`` /
    #: ``cspr simulate`` every Python thread of the process: they share one GIL). ``"auto"``: the highest-numbered
    #: CPU the process may use, other than the control loop's ``--cpu``; a number: that CPU; ``"off"``: no
    #: affinity. Spread over 2 cores, the threads hand the GIL to each other across cores, and every hand-over
    #: is a wake-up on the other core: the CAN path then took twice the CPU per cycle and 89-98 % complete cycles
    #: here, against 99.7-100 % on one core (docs/drives.md, "The GIL on one CPU"). The C control loop keeps its
    #: own affinity.
    rt_cpu: Literal["auto", "off"] | Annotated[int, Field(ge=0)] = "auto"
    bus: list[BusConfig]
    pdo: PdoConfig = PdoConfig()
    scaling: ScalingConfig

    @model_validator(mode="after")
    def _check(self) -> Self:
        problems = []
        names = [b.name for b in self.bus]
        if len(set(names)) != len(names):
            problems.append(f"bus names {names} repeat")
        cables = sorted(c for b in self.bus for c in b.cables)
        if cables != list(range(len(cables))):
            problems.append(f"cables {cables}: every cable 0..m-1 must have exactly one drive")
        target = "target_torque" if self.mode == "cst" else "target_position"
        rx = {n for names in self.pdo.rpdo for n in names}
        tx = {n for names in self.pdo.tpdo for n in names}
        for need in ("controlword", target):
            if need not in rx:
                problems.append(f"pdo.rpdo must map {need} (mode {self.mode})")
        for need in ("statusword", "position_actual", "velocity_actual"):
            if need not in tx:
                problems.append(f"pdo.tpdo must map {need}")
        if self.heartbeat_timeout_ms <= self.heartbeat_producer_ms:
            problems.append(
                f"heartbeat_timeout_ms {self.heartbeat_timeout_ms} must exceed heartbeat_producer_ms "
                f"{self.heartbeat_producer_ms} (3 periods or more is usual)"
            )
        if problems:
            raise ValueError("; ".join(problems))
        return self

    @property
    def m(self) -> int:
        """Number of drives (= cables)."""
        return sum(len(b.cables) for b in self.bus)

    @property
    def period_s(self) -> float:
        return 1.0 / self.cycle_hz

    def simulated(self, prefix: str) -> DrivesConfig:
        """The same drives on python-can ``virtual`` buses named ``<prefix>-<bus name>`` (one process)."""
        buses = [b.model_copy(update={"interface": "virtual", "channel": f"{prefix}-{b.name}"}) for b in self.bus]
        return self.model_copy(update={"bus": buses})

    def with_cycle(self, cycle_hz: float) -> DrivesConfig:
        return DrivesConfig.model_validate({**self.model_dump(), "cycle_hz": cycle_hz})


class DrivesConfigError(ValueError):
    """The ``[drives]`` table is missing or invalid; the message names the file and the keys."""


class BusLoadError(DrivesConfigError):
    """The buses cannot carry the cyclic traffic; the message has the arithmetic."""

    def __init__(self, message: str, loads: list[BusLoad]) -> None:
        super().__init__(message)
        self.loads = loads


@dataclasses.dataclass(frozen=True)
class BusLoad:
    """Worst-case cyclic load of one bus."""

    bus: str
    bitrate: int  # [bit/s]
    drives: int
    cycle_hz: float
    frames_per_cycle: int  # SYNC + RPDOs + TPDOs
    bits_per_cycle: int  # worst-case bit stuffing [bit]
    best_bits_per_cycle: int  # no stuffing [bit]

    @property
    def load(self) -> float:
        """Worst-case share of the bus [-]."""
        return self.bits_per_cycle * self.cycle_hz / self.bitrate

    @property
    def best_load(self) -> float:
        return self.best_bits_per_cycle * self.cycle_hz / self.bitrate

    @property
    def frames_per_s(self) -> float:
        return self.frames_per_cycle * self.cycle_hz

    def arithmetic(self, config: DrivesConfig) -> str:
        """The computation in words, e.g. for the refusal message."""
        rx, tx = config.pdo.rpdo_bytes(), config.pdo.tpdo_bytes()
        parts = [f"1 SYNC x {frame_bits(0)} bit"]
        parts += [f"{self.drives} RPDO{k + 1} ({n} B) x {frame_bits(n)} bit" for k, n in enumerate(rx)]
        parts += [f"{self.drives} TPDO{k + 1} ({n} B) x {frame_bits(n)} bit" for k, n in enumerate(tx)]
        return (
            f"bus {self.bus}: {self.drives} drives at {self.cycle_hz:g} Hz: " + " + ".join(parts) + f" = "
            f"{self.bits_per_cycle} bit per cycle worst case ({self.frames_per_cycle} frames); x {self.cycle_hz:g} Hz "
            f"= {self.bits_per_cycle * self.cycle_hz / 1e3:.1f} kbit/s on {self.bitrate / 1e3:g} kbit/s = "
            f"{100 * self.load:.1f} % ({100 * self.best_load:.1f} % without stuffing)"
        )


def bus_loads(config: DrivesConfig) -> list[BusLoad]:
    """The worst-case cyclic load of every bus: per cycle one SYNC, every RPDO and every TPDO of each drive."""
    rx, tx = config.pdo.rpdo_bytes(), config.pdo.tpdo_bytes()
    out = []
    for b in config.bus:
        n = len(b.node_ids)
        worst = frame_bits(0) + n * (sum(frame_bits(k) for k in rx) + sum(frame_bits(k) for k in tx))
        best = frame_bits(0, worst_case=False) + n * sum(frame_bits(k, worst_case=False) for k in rx + tx)
        out.append(BusLoad(b.name, b.bitrate, n, config.cycle_hz, 1 + n * (len(rx) + len(tx)), worst, best))
    return out


def check_bus_load(config: DrivesConfig) -> list[BusLoad]:
    """Refuse (BusLoadError) a configuration whose worst-case cyclic load exceeds ``max_bus_load`` on any bus."""
    loads = bus_loads(config)
    over = [ld for ld in loads if ld.load > config.max_bus_load]
    if over:
        lines = [ld.arithmetic(config) for ld in over]
        raise BusLoadError(
            "the CAN buses cannot carry this drive configuration: "
            + "; ".join(lines)
            + f"; the limit is {100 * config.max_bus_load:.0f} % (drives.max_bus_load, headroom for SDO, EMCY, "
            "heartbeats and retransmissions). Lower drives.cycle_hz, spread the drives over more buses, map fewer "
            "PDO bytes, or use CAN FD (not supported by canopen).",
            loads,
        )
    return loads


def _winch_defaults(raw: dict[str, Any]) -> dict[str, Any]:
    winch = raw.get("winch", {})
    defaults: dict[str, Any] = {}
    if winch.get("encoder_counts_per_rev"):
        defaults["counts_per_rev"] = int(winch["encoder_counts_per_rev"])
    if "gear_ratio" in winch:
        defaults["gear_ratio"] = winch["gear_ratio"]
    if "torque_max_Nm" in winch:
        defaults["max_torque_Nm"] = winch["torque_max_Nm"]
    return defaults


def load_drives_config(robot_file: Path | str) -> DrivesConfig:
    """Read and validate the ``[drives]`` table of a robot model file (TOML).

    Raises:
        DrivesConfigError: no ``[drives]`` table, or an invalid one (the message names the file and the keys).
    """
    path = Path(robot_file)
    try:
        with path.open("rb") as fh:
            raw = tomllib.load(fh)
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise DrivesConfigError(f"{path.name}: cannot read the drives: {exc}") from exc
    table = raw.get("drives")
    if not isinstance(table, dict):
        raise DrivesConfigError(f"{path.name}: no [drives] table (the robot's CAN drives are not configured)")
    table = dict(table)
    table["scaling"] = {**_winch_defaults(raw), **table.get("scaling", {})}
    if "eds" in table:
        eds = Path(table["eds"])
        table["eds"] = eds if eds.is_absolute() else (path.parent / eds).resolve()
    try:
        config = DrivesConfig.model_validate(table)
    except ValidationError as exc:
        problems = []
        for err in exc.errors():
            loc = ".".join(str(p) for p in ("drives", *err["loc"]))
            problems.append(f"{loc}: {err['msg']}")
        raise DrivesConfigError(f"{path.name}: " + "; ".join(problems)) from None
    m = len(raw.get("frame_points_m", []))
    if m and config.m != m:
        raise DrivesConfigError(f"{path.name}: [drives] has {config.m} drives for {m} cables")
    if not config.eds.is_file():
        raise DrivesConfigError(f"{path.name}: drives.eds {config.eds} does not exist")
    return config
