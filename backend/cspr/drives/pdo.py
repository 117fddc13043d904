"""PDO layouts as precompiled structs: what the bridge and the simulated drive pack and unpack each cycle.

Raw python-can frames, not canopen's PdoVariable objects: canopen's object API saturates near 500 Hz with 8
drives (issue #13), a struct per PDO costs about a microsecond.
"""

from __future__ import annotations

import dataclasses
import struct
from collections.abc import Sequence

from cspr.drives.od import PDO_OBJECTS, PdoObject, mapping_entry

__all__ = ["SYNC_COB_ID", "PdoLayout", "rpdo_cob_id", "tpdo_cob_id"]

#: COB-ID of the SYNC object (0x1005 default).
SYNC_COB_ID: int = 0x080


def rpdo_cob_id(channel: int, node_id: int) -> int:
    """CiA 301 pre-defined connection set: RPDO channel k (0-based) of a node."""
    return 0x200 + 0x100 * channel + node_id


def tpdo_cob_id(channel: int, node_id: int) -> int:
    """CiA 301 pre-defined connection set: TPDO channel k (0-based) of a node."""
    return 0x180 + 0x100 * channel + node_id


@dataclasses.dataclass(frozen=True)
class PdoLayout:
    """The objects of one PDO in frame order."""

    objects: tuple[PdoObject, ...]
    codec: struct.Struct

    @classmethod
    def of(cls, names: Sequence[str]) -> PdoLayout:
        objs = tuple(PDO_OBJECTS[n] for n in names)
        return cls(objs, struct.Struct("<" + "".join(o.fmt for o in objs)))

    @classmethod
    def from_entries(cls, entries: Sequence[int]) -> PdoLayout:
        """From 32-bit mapping entries (what a drive holds in 0x1600.. / 0x1A00..); unknown entries raise."""
        objs = []
        for entry in entries:
            found = [o for o in PDO_OBJECTS.values() if mapping_entry(o) == entry]
            if not found:
                raise ValueError(f"mapping entry 0x{entry:08X} names no known object")
            objs.append(found[0])
        return cls(tuple(objs), struct.Struct("<" + "".join(o.fmt for o in objs)))

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(o.name for o in self.objects)

    @property
    def size(self) -> int:
        """Data bytes [B]."""
        return self.codec.size

    @property
    def entries(self) -> list[int]:
        return [mapping_entry(o) for o in self.objects]
