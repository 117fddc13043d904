"""The winch drive's CANopen object dictionary (CiA 301 communication objects + the CiA 402 objects cspr uses).

canopen ships no CiA 402 EDS, so the dictionary is built here with canopen's :class:`ObjectDictionary` and
committed as an EDS file (``shared/drives/cspr-winch-cia402.eds``); ``tests/test_drives_od.py`` checks the file
equals what this module builds and that it round-trips through ``import_od``. Regenerate it with::

    python -m cspr.drives.od shared/drives/cspr-winch-cia402.eds

The simulated drive loads the EDS (a ``LocalNode``); the bridge uses it for its ``RemoteNode`` (SDO by name).
A real drive's vendor EDS replaces it for the bridge: only the objects of :data:`PDO_OBJECTS` and the scaling
objects must exist with these indices and types.
"""

from __future__ import annotations

import dataclasses
import logging
import struct
import sys
from pathlib import Path

from canopen import objectdictionary as odm
from canopen.objectdictionary import ObjectDictionary, ODArray, ODRecord, ODVariable

__all__ = [
    "DEFAULT_EDS",
    "PDO_OBJECTS",
    "PdoObject",
    "build_object_dictionary",
    "mapping_entry",
    "parse_mapping_entry",
    "write_eds",
]

logger = logging.getLogger(__name__)

#: The committed EDS file (<repo>/shared/drives/; this file is <repo>/backend/cspr/drives/od.py).
DEFAULT_EDS: Path = Path(__file__).resolve().parents[3] / "shared" / "drives" / "cspr-winch-cia402.eds"

#: PDO channels of the dictionary (4 receive, 4 transmit, CiA 301 pre-defined connection set).
N_PDO: int = 4


@dataclasses.dataclass(frozen=True)
class PdoObject:
    """A process-data object that may be mapped into a PDO."""

    name: str  # cspr's name (used in the robot config's [drives.pdo] lists)
    index: int  # object index
    subindex: int
    data_type: int  # canopen data type constant
    fmt: str  # struct format of the value (little endian, no prefix)
    unit: str  # the drive's unit

    @property
    def bits(self) -> int:
        return 8 * struct.calcsize("<" + self.fmt)


#: The CiA 402 objects cspr maps into PDOs, by cspr name.
PDO_OBJECTS: dict[str, PdoObject] = {
    o.name: o
    for o in (
        PdoObject("controlword", 0x6040, 0, odm.UNSIGNED16, "H", "bits"),
        PdoObject("statusword", 0x6041, 0, odm.UNSIGNED16, "H", "bits"),
        PdoObject("modes_display", 0x6061, 0, odm.INTEGER8, "b", "mode"),
        PdoObject("error_code", 0x603F, 0, odm.UNSIGNED16, "H", "code"),
        PdoObject("position_actual", 0x6064, 0, odm.INTEGER32, "i", "counts"),
        PdoObject("velocity_actual", 0x606C, 0, odm.INTEGER32, "i", "counts/s"),
        PdoObject("torque_actual", 0x6077, 0, odm.INTEGER16, "h", "per mille of rated torque"),
        PdoObject("target_torque", 0x6071, 0, odm.INTEGER16, "h", "per mille of rated torque"),
        PdoObject("target_position", 0x607A, 0, odm.INTEGER32, "i", "counts"),
    )
}


def mapping_entry(obj: PdoObject) -> int:
    """The 32-bit PDO mapping entry (index << 16 | subindex << 8 | length in bits) of an object."""
    return obj.index << 16 | obj.subindex << 8 | obj.bits


def parse_mapping_entry(entry: int) -> PdoObject | None:
    """The object a mapping entry names (None: not one of :data:`PDO_OBJECTS` or a wrong length)."""
    index, subindex, bits = entry >> 16, (entry >> 8) & 0xFF, entry & 0xFF
    for obj in PDO_OBJECTS.values():
        if (obj.index, obj.subindex, obj.bits) == (index, subindex, bits):
            return obj
    return None


def _var(
    name: str,
    index: int,
    subindex: int,
    data_type: int,
    access: str,
    default: int | str | None = None,
    *,
    pdo: bool = False,
    description: str = "",
    unit: str = "",
) -> ODVariable:
    var = ODVariable(name, index, subindex)
    var.data_type = data_type
    var.access_type = access
    var.pdo_mappable = pdo
    var.description = description
    var.unit = unit
    if isinstance(default, str):  # "$NODEID+0x180": resolved by import_od(node_id=...)
        var.default_raw = default
        var.relative = True
    elif default is not None:
        var.default = default
    return var


def _record(od: ObjectDictionary, name: str, index: int, members: list[ODVariable], *, array: bool = False) -> None:
    rec: ODRecord | ODArray = ODArray(name, index) if array else ODRecord(name, index)
    for var in members:
        rec.add_member(var)
    od.add_object(rec)


def _pdo_comm(od: ObjectDictionary, index: int, name: str, cob_id: str | int) -> None:
    u8, u16, u32 = odm.UNSIGNED8, odm.UNSIGNED16, odm.UNSIGNED32
    _record(
        od,
        name,
        index,
        [
            _var("Highest sub-index supported", index, 0, u8, "const", 5),
            _var("COB-ID", index, 1, u32, "rw", cob_id, description="bit 31 set: PDO not valid"),
            _var("Transmission type", index, 2, u8, "rw", 1, description="1: on every SYNC; 254/255: event"),
            _var("Inhibit time", index, 3, u16, "rw", 0, unit="100 us"),
            _var("Event timer", index, 5, u16, "rw", 0, unit="ms"),
        ],
    )


def _pdo_map(od: ObjectDictionary, index: int, name: str, entries: list[int]) -> None:
    u8, u32 = odm.UNSIGNED8, odm.UNSIGNED32
    members = [_var("Number of mapped objects", index, 0, u8, "rw", len(entries))]
    for k in range(8):
        default = entries[k] if k < len(entries) else 0
        members.append(_var(f"Mapped object {k + 1}", index, k + 1, u32, "rw", default))
    _record(od, name, index, members)


def build_object_dictionary() -> ObjectDictionary:
    """The winch drive's object dictionary (defaults: the CiA 301 pre-defined connection set, CST mode)."""
    u8, u16, u32 = odm.UNSIGNED8, odm.UNSIGNED16, odm.UNSIGNED32
    i8, i16, i32 = odm.INTEGER8, odm.INTEGER16, odm.INTEGER32
    od = ObjectDictionary()
    info = od.device_information
    info.vendor_name = "cspr"
    info.product_name = "cspr winch servo drive (CiA 402, cyclic synchronous torque)"
    info.product_number = 1
    info.revision_number = 1
    info.nr_of_RXPDO = N_PDO
    info.nr_of_TXPDO = N_PDO
    info.simple_boot_up_slave = True
    info.granularity = 8

    add = od.add_object
    add(_var("Device type", 0x1000, 0, u32, "ro", 0x00020192, description="CiA 402 (0x0192), servo drive (bit 17)"))
    add(_var("Error register", 0x1001, 0, u8, "ro", 0, pdo=True, description="CiA 301 bit 0 generic error"))
    add(_var("COB-ID SYNC", 0x1005, 0, u32, "rw", 0x80))
    add(_var("Communication cycle period", 0x1006, 0, u32, "rw", 0, unit="us"))
    _record(
        od,
        "Consumer heartbeat time",
        0x1016,
        [
            _var("Number of entries", 0x1016, 0, u8, "const", 1),
            _var("Consumer heartbeat time 1", 0x1016, 1, u32, "rw", 0, description="node id << 16 | time [ms]"),
        ],
        array=True,
    )
    add(_var("Producer heartbeat time", 0x1017, 0, u16, "rw", 0, unit="ms"))
    _record(
        od,
        "Identity object",
        0x1018,
        [
            _var("Highest sub-index supported", 0x1018, 0, u8, "const", 4),
            _var("Vendor-ID", 0x1018, 1, u32, "ro", 0),
            _var("Product code", 0x1018, 2, u32, "ro", 1),
            _var("Revision number", 0x1018, 3, u32, "ro", 1),
            _var("Serial number", 0x1018, 4, u32, "ro", 0),
        ],
    )
    p = PDO_OBJECTS
    default_rpdo = [[mapping_entry(p["controlword"]), mapping_entry(p["target_torque"])], [], [], []]
    default_tpdo = [
        [mapping_entry(p["statusword"]), mapping_entry(p["position_actual"])],
        [mapping_entry(p["velocity_actual"]), mapping_entry(p["torque_actual"])],
        [],
        [],
    ]
    for k in range(N_PDO):
        # Pre-defined connection set: RPDO k at 0x200 + 0x100 k + node id, TPDO k at 0x180 + 0x100 k + node id;
        # channels beyond the second start disabled (bit 31).
        rx = f"$NODEID+0x{0x200 + 0x100 * k:X}" if k < 2 else 0x80000000 | (0x200 + 0x100 * k)
        tx = f"$NODEID+0x{0x180 + 0x100 * k:X}" if k < 2 else 0x80000000 | (0x180 + 0x100 * k)
        _pdo_comm(od, 0x1400 + k, f"RPDO {k + 1} communication parameter", rx)
        _pdo_map(od, 0x1600 + k, f"RPDO {k + 1} mapping parameter", default_rpdo[k])
        _pdo_comm(od, 0x1800 + k, f"TPDO {k + 1} communication parameter", tx)
        _pdo_map(od, 0x1A00 + k, f"TPDO {k + 1} mapping parameter", default_tpdo[k])

    add(_var("Error code", 0x603F, 0, u16, "ro", 0, pdo=True, description="last fault (CiA 402 / 301 EMCY codes)"))
    add(_var("Controlword", 0x6040, 0, u16, "rw", 0, pdo=True))
    add(_var("Statusword", 0x6041, 0, u16, "ro", 0, pdo=True))
    add(_var("Quick stop option code", 0x605A, 0, i16, "rw", 2, description="2: slow down on quick stop ramp"))
    add(_var("Modes of operation", 0x6060, 0, i8, "rw", 0, pdo=True, description="8 CSP, 10 CST"))
    add(_var("Modes of operation display", 0x6061, 0, i8, "ro", 0, pdo=True))
    add(_var("Position actual value", 0x6064, 0, i32, "ro", 0, pdo=True, unit="counts"))
    add(_var("Velocity actual value", 0x606C, 0, i32, "ro", 0, pdo=True, unit="counts/s"))
    add(_var("Target torque", 0x6071, 0, i16, "rw", 0, pdo=True, unit="per mille of rated torque"))
    add(_var("Max torque", 0x6072, 0, u16, "rw", 4000, unit="per mille of rated torque"))
    add(_var("Motor rated torque", 0x6076, 0, u32, "rw", 30000, unit="mN m"))
    add(_var("Torque actual value", 0x6077, 0, i16, "ro", 0, pdo=True, unit="per mille of rated torque"))
    add(_var("Target position", 0x607A, 0, i32, "rw", 0, pdo=True, unit="counts"))
    _record(
        od,
        "Position encoder resolution",
        0x608F,
        [
            _var("Highest sub-index supported", 0x608F, 0, u8, "const", 2),
            _var("Encoder increments", 0x608F, 1, u32, "rw", 1 << 20),
            _var("Motor revolutions", 0x608F, 2, u32, "rw", 1),
        ],
    )
    _record(
        od,
        "Gear ratio",
        0x6091,
        [
            _var("Highest sub-index supported", 0x6091, 0, u8, "const", 2),
            _var("Motor revolutions", 0x6091, 1, u32, "rw", 3),
            _var("Shaft revolutions", 0x6091, 2, u32, "rw", 1),
        ],
    )
    add(_var("Supported drive modes", 0x6502, 0, u32, "ro", (1 << 7) | (1 << 9), description="bit 7 CSP, 9 CST"))
    return od


#: Fixed file info so that the committed EDS is reproducible byte for byte (export_od stamps the date otherwise).
_FILE_INFO: dict[str, str] = {
    "FileName": "cspr-winch-cia402.eds",
    "FileVersion": "1",
    "FileRevision": "1",
    "EdsVersion": "4.0",
    "Description": "cspr winch servo drive, CiA 402 (generated by python -m cspr.drives.od)",
    "CreationDate": "12-17-2026",
    "CreationTime": "12:00AM",
    "CreatedBy": "cspr",
    "ModificationDate": "12-17-2026",
    "ModificationTime": "12:00AM",
    "ModifiedBy": "cspr",
}


def write_eds(path: Path) -> None:
    """Export :func:`build_object_dictionary` as an EDS file."""
    from canopen.objectdictionary import eds

    with path.open("w", encoding="ascii") as fh:
        eds.export_eds(build_object_dictionary(), fh, file_info=dict(_FILE_INFO))


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    target = Path(args[0]) if args else DEFAULT_EDS
    target.parent.mkdir(parents=True, exist_ok=True)
    write_eds(target)
    logger.info("wrote %s", target)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
