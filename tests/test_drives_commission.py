"""The read-only commissioning check against simulated drives."""

from __future__ import annotations

import json

import pytest
from cspr.drives import commission


def test_read_only_commissioning_run(capsys: pytest.CaptureFixture[str]) -> None:
    # 100 Hz and 25 missing cycles: a loaded CI machine stalls for tens of milliseconds
    argv = ["--simulated", "--seconds", "0.8", "--json", "--cycle-hz", "100", "--missing-tpdo-limit", "25"]
    assert commission.main(argv) == 0
    report = json.loads(capsys.readouterr().out)
    assert [c["cable"] for c in report["cables"]] == list(range(8))
    assert [(c["bus"], c["node_id"]) for c in report["cables"][3:5]] == [("can0", 4), ("can1", 1)]
    # read only: power stages off, nothing moves
    assert report["drive_states"] == ["switch on disabled"] * 8
    assert all(c["angle_change_rad"] == 0.0 and c["velocity_rad_s"] == 0.0 for c in report["cables"])
    assert report["cycles"] > 40 and report["faults"] == [] and report["bus_load_pct"] == {"can0": 13.6, "can1": 13.6}


def test_unknown_robot_is_a_configuration_error() -> None:
    assert commission.main(["--robot", "no-such-robot", "--simulated", "--seconds", "0"]) == 2
