"""The C core's binding surface: its name tables and the one exception type for core statuses."""

from __future__ import annotations

from cspr import _core
from cspr.bus import contract


def test_names_come_from_the_c_tables_and_match_the_bus_contract() -> None:
    names = _core.names()
    assert names["commands"] == contract.VERBS
    assert names["modes"] == contract.MODES
    assert names["faults"] == contract.FAULTS
    assert names["stop_reasons"] == contract.STOP_REASONS
    # "command" is an event the Python service emits about a command it handled; the loop itself never does
    assert names["event_kinds"] + ("command",) == contract.EVENT_KINDS
    assert names["td_methods"] == ("centroid", "enumeration", "closed_form")
    assert names["statuses"] == tuple(_core.status_name(i) for i in range(_core.STATUS_COUNT))
    assert all(isinstance(v, tuple) for v in names.values())
