"""The bus contract (shared/schemas/bus/v1, cspr.bus.contract) and the Zenoh session set-up (cspr.bus.zenoh_config).

The last tests open real Zenoh sessions on 127.0.0.1 (free ports, no multicast, bounded waits): no router needed.
"""

from __future__ import annotations

import copy
import json
import math
import shutil
import socket
import time
from pathlib import Path

import numpy as np
import pytest
import zenoh
from cspr import _core
from cspr.bus import contract as bus
from cspr.bus import zenoh_config
from cspr.bus.zenoh_config import DEFAULT_LISTEN, BusConfig, BusError, check_endpoint, open_session
from cspr.settings import DEFAULT_SCHEMAS_DIR, Settings, get_settings
from cspr.tension_distribution import METHODS
from hypothesis import given, settings
from hypothesis import strategies as st
from jsonschema import Draft202012Validator

SCHEMA_DIR = DEFAULT_SCHEMAS_DIR / "bus" / "v1"
ID_BASE = "https://cspr.invalid/schemas/bus/v1/"
RID = "cogiro"
M = 8


# --- examples of every message kind -----------------------------------------------------------------------------
def telemetry_example(m: int = M) -> dict:
    return bus.make_telemetry(**telemetry_args(m))


def telemetry_args(m: int = M) -> dict:
    return dict(
        robot_id=RID,
        seq=41,
        t=12.345,
        wall_time=1_760_000_000.25,
        mode="running",
        pose_desired=[0.5, 0.5, 2.0, 0.0, 0.01, -0.02],
        pose_actual=[0.5004, 0.4998, 2.0001, 0.0001, 0.0099, -0.0201],
        velocity_desired=[0.1, 0.1, 0.0, 0.0, 0.0, 0.0],
        velocity_actual=[0.0999, 0.1001, 0.0002, 0.0, 0.0, 0.0],
        cable_lengths=[7.0 + 0.1 * i for i in range(m)],
        tensions_commanded=[900.0 + 10 * i for i in range(m)],
        tensions_simulated=[905.0 + 10 * i for i in range(m)],
        t_min=[100.0] * m,
        t_max=[5000.0] * m,
        td_status="ok",
        td_vertices=[[-500.0, -300.0], [800.0, -250.0], [600.0, 700.0], [-400.0, 500.0]],
        td_centroid=[120.5, 160.25],
        td_margin_N=310.0,
        td_tp=[950.0 + 5 * i for i in range(m)],
        # the C core's layout: m x 2 row-major, flat
        td_nullspace=[v for i in range(m) for v in (0.5 * (-1) ** i, 0.25 if i < m // 2 else -0.25)],
        position_error_mm=0.6,
        orientation_error_deg=0.01,
        faults=0b100,  # td_hold
        stop_reasons=0,
        motion_id=3,
        job_id="job-42",
        progress=0.25,
        segment=1,
        payload_kg=20.0,
        rate_hz=2000.0,
        tick_us_max=14.2,
        jitter_us_max=35.0,
        overruns=0,
        telemetry_dropped=0,
    )


def state_example() -> dict:
    return bus.make_state(**_STATE_ARGS)


_STATE_ARGS: dict = dict(
    robot_id=RID,
    t=12.345,
    wall_time=1_760_000_000.25,
    mode="ready",
    valid_commands=["start", "load", "home", "estop"],
    robot_name="cogiro",
    t_min=[100.0] * M,
    t_max=[5000.0] * M,
    zenoh=BusConfig().describe(),
    uptime_s=60.0,
    job_id=None,
    motion_id=3,
    progress=0.0,
    segment=0,
    faults=[],
    stop_reasons=["requested"],
    last_motion_id=2,
    last_motion_job_id="job-41",
    last_motion_outcome="completed",
    last_motion_t=10.5,
    lost_motion={"id": 4, "job_id": "job-40.1", "t": 1_760_000_000.0},
    link={
        "on_loss": "stop",
        "timeout_s": 2.0,
        "up": True,
        "losses": 1,
        "last_loss": {"wall_time": 1_760_000_030.0, "duration_s": 4.5, "action": "paused", "motion_id": 3},
    },
)
_TELEMETRY_ARGS: dict = telemetry_args()


def event_example() -> dict:
    return bus.make_event(RID, 7, 12.345, "completed", "ready", "motion 3 completed", "job-42", 3, 1_760_000_000.25)


def reply_example() -> dict:
    return bus.make_reply(RID, "start", True, "", "ready", "running", 12.345, request_id="r-1")


def command_example(verb: str) -> dict:
    if verb == "load":
        return bus.make_command(
            "load",
            RID,
            "r-2",
            waypoints=[[0, 0, 2, 0, 0, 0], [0.5, 0.5, 2, 0, 0, 10], [0.5, 0.5, 1.5, 5, 0, 0]],
            angle_unit="deg",
            payload_kg=20,
            limits={"v_max_lin": 0.3, "dwell_s": 0.0},
            job_id="job-42",
        )
    if verb == "home":
        return bus.make_command("home", RID, "r-3", payload_kg=0, limits={"v_max_lin": 0.2})
    return bus.make_command(verb, RID, f"r-{verb}")


def example(kind: str) -> dict:
    if kind.startswith("command."):
        return command_example(kind.split(".", 1)[1])
    return {"telemetry": telemetry_example, "state": state_example, "event": event_example, "reply": reply_example}[
        kind
    ]()


# --- schema files -------------------------------------------------------------------------------------------------
def test_schema_files_are_valid_draft_2020_12():
    files = sorted(SCHEMA_DIR.glob("*.schema.json"))
    names = {p.name.removesuffix(".schema.json") for p in files}
    assert names == {*bus.KINDS, "common"}
    for path in files:
        doc = json.loads(path.read_text(encoding="utf-8"))
        Draft202012Validator.check_schema(doc)
        assert doc["$schema"] == "https://json-schema.org/draft/2020-12/schema", path.name
        assert doc["$id"] == ID_BASE + path.name, path.name


def test_settings_locate_the_schemas(monkeypatch, tmp_path):
    assert DEFAULT_SCHEMAS_DIR == Path(__file__).resolve().parents[1] / "shared" / "schemas"
    assert bus.schema_dir() == Path(get_settings().schemas_dir) / "bus" / "v1"
    assert bus.schema("telemetry")["title"] == "cspr.telemetry/1"
    monkeypatch.setenv("CSPR_SCHEMAS_DIR", str(tmp_path))
    get_settings.cache_clear()
    try:
        assert bus.schema_dir() == tmp_path / "bus" / "v1"
        with pytest.raises(FileNotFoundError, match="CSPR_SCHEMAS_DIR"):
            bus.schema("telemetry")
    finally:
        monkeypatch.undo()
        get_settings.cache_clear()


def test_python_constants_match_the_schemas():
    defs = json.loads((SCHEMA_DIR / "common.schema.json").read_text())["$defs"]
    assert tuple(defs["mode"]["enum"]) == bus.MODES
    assert tuple(defs["verb"]["enum"]) == bus.VERBS
    assert tuple(defs["faults"]["items"]["enum"]) == bus.FAULTS
    assert tuple(defs["stop_reasons"]["items"]["enum"]) == bus.STOP_REASONS
    assert tuple(bus.schema("event")["properties"]["kind"]["enum"]) == bus.EVENT_KINDS
    for kind in bus.KINDS:
        assert bus.schema(kind)["properties"]["schema"]["const"] == bus.schema_name(kind) == f"cspr.{kind}/1"


def test_names_come_from_the_c_core():
    names = _core.names()
    assert (bus.VERBS, bus.MODES, bus.FAULTS, bus.STOP_REASONS) == (
        names["commands"],
        names["modes"],
        names["faults"],
        names["stop_reasons"],
    )
    # the control service's own kinds: "command", its link to the bus, a motion lost by a restart
    assert bus.EVENT_KINDS == (*names["event_kinds"], "command", "link_lost", "link_restored", "motion_lost")
    assert bus.TD_METHODS == names["td_methods"] == METHODS
    assert bus.STATUSES == names["statuses"] and bus.STATUSES[0] == "ok"
    # the verb codes the control service sends are the C enum's (load = 1 ... home = 8)
    assert [bus.VERBS.index(v) + 1 for v in ("load", "estop", "home")] == [1, 6, 8]


def test_verb_lists_for_the_job_service():
    assert bus.ROBOT_COMMAND_VERBS == ("pause", "resume", "abort", "estop", "reset", "home")
    assert bus.STOP_VERBS == ("pause", "abort", "estop")
    assert set(bus.STOP_VERBS) <= set(bus.ROBOT_COMMAND_VERBS) <= set(bus.VERBS)


def test_schemas_agree_with_the_core_and_the_constants():
    schemas, _ = bus._load(SCHEMA_DIR)
    assert bus.schema_mismatches(schemas) == []
    common = schemas["common"]["$defs"]
    assert common["robot_id"]["pattern"] == bus.ROBOT_ID_PATTERN
    assert common["payload_kg"]["maximum"] == bus.PAYLOAD_MAX_KG == 1000.0
    outcome = schemas["state"]["properties"]["last_motion"]["properties"]["outcome"]["enum"]
    assert tuple(outcome) == bus.MOTION_OUTCOMES
    bus.check_schemas()


def test_a_verb_added_in_c_without_its_schema_is_caught():
    schemas, _ = bus._load(SCHEMA_DIR)
    names = {**_core.names(), "commands": (*bus.VERBS, "jog")}
    problems = bus.schema_mismatches(schemas, names)
    assert any("verb/enum" in p and "'jog'" in p for p in problems), problems
    assert "no command.jog.schema.json for the C core's verb 'jog'" in problems
    fewer = {**_core.names(), "faults": bus.FAULTS[:-1], "modes": (*bus.MODES, "homing")}
    problems = bus.schema_mismatches(schemas, fewer)
    assert len(problems) == 2 and "mode/enum" in problems[0] and "faults/items/enum" in problems[1], problems


def test_schemas_missing_a_core_verb_refuse_to_load(monkeypatch, tmp_path):
    """The schema folder of a deployment lacks a verb the C core has: the contract refuses to load (and the
    control service to start) naming it, rather than rejecting that verb's commands as malformed."""
    target = tmp_path / "bus" / "v1"
    shutil.copytree(SCHEMA_DIR, target)
    (target / "command.home.schema.json").unlink()
    monkeypatch.setenv("CSPR_SCHEMAS_DIR", str(tmp_path))
    get_settings.cache_clear()
    try:
        with pytest.raises(bus.SchemaMismatchError, match=r"no command\.home\.schema\.json"):
            bus.check_schemas()
        with pytest.raises(bus.SchemaMismatchError):
            bus.validate("reply", reply_example())
    finally:
        monkeypatch.undo()
        get_settings.cache_clear()
    bus.check_schemas()


def test_flag_names_match_the_simulation():
    sim = pytest.importorskip("cspr.simulation")
    bits = [
        sim.FAULT_TD_FAILED,
        sim.FAULT_PID_DROPPED,
        sim.FAULT_TD_HOLD,
        sim.FAULT_TORQUE_LIMIT,
        sim.FAULT_KINEMATICS,
        sim.FAULT_PID_SCALED,
    ]
    assert bits == [1 << i for i in range(len(bus.FAULTS))]
    assert sim.STOP_REASONS == {1 << i: name for i, name in enumerate(bus.STOP_REASONS)}
    assert bus.names_from_bits(sim.FAULT_TD_HOLD | sim.FAULT_KINEMATICS, bus.FAULTS) == ["td_hold", "kinematics"]


def test_limits_bounds_match_motion_limits():
    sim = pytest.importorskip("cspr.simulation")
    ours = json.loads((SCHEMA_DIR / "common.schema.json").read_text())["$defs"]["limits"]["properties"]
    theirs = sim.MotionLimits.model_json_schema()["properties"]
    assert set(ours) == set(theirs)
    for name, spec in theirs.items():
        for key in ("minimum", "exclusiveMinimum", "maximum", "exclusiveMaximum", "default"):
            assert ours[name].get(key) == spec.get(key), (name, key)


# --- valid messages ----------------------------------------------------------------------------------------------
@pytest.mark.parametrize("kind", bus.KINDS)
def test_example_of_every_kind_validates_and_round_trips(kind):
    msg = example(kind)
    assert bus.validate(kind, msg) is msg
    payload = bus.encode(msg)
    assert bus.decode(payload) == json.loads(payload) == msg
    assert bus.validate(kind, bus.decode(payload.decode("utf-8"))) == msg


@pytest.mark.parametrize("m", [6, 7, 16])
def test_telemetry_any_cable_count(m):
    msg = telemetry_example(m)
    msg["td"].update(vertices=[], centroid=None)
    bus.validate("telemetry", msg)


def test_telemetry_carries_the_td_particular_solution_and_nullspace():
    msg = telemetry_example()
    assert msg["td"]["tp"] == [950.0 + 5 * i for i in range(M)]
    assert msg["td"]["nullspace"][:2] == [[0.5, 0.25], [-0.5, 0.25]] and len(msg["td"]["nullspace"]) == M
    rows = telemetry_example()["td"]["nullspace"]
    built = bus.make_telemetry(**{**_TELEMETRY_ARGS, "td_nullspace": rows})  # rows of 2 give the same rows
    assert built["td"]["nullspace"] == rows


def test_telemetry_and_state_of_older_producers_still_validate():
    """tp, nullspace and last_motion are additive (v1): a message without them is valid, and the builders leave
    them out when not given."""
    old = bus.make_telemetry(**{**_TELEMETRY_ARGS, "td_tp": None, "td_nullspace": None})
    assert "tp" not in old["td"] and "nullspace" not in old["td"]
    bus.validate("telemetry", old)
    st = state_example()
    del st["last_motion"]
    del st["motion"]
    del st["lost_motion"]
    del st["link"]
    bus.validate("state", st)
    assert "link" not in bus.make_state(**{**_STATE_ARGS, "link": None})


def test_state_lost_motion_and_link():
    st = state_example()
    assert st["lost_motion"] == {"id": 4, "job_id": "job-40.1", "t": 1_760_000_000.0}
    assert st["link"]["last_loss"] == {
        "wall_time": 1_760_000_030.0,
        "duration_s": 4.5,
        "action": "paused",
        "motion_id": 3,
        "job_id": None,
    }
    bus.validate("state", st)
    for action in bus.LINK_LOSS_ACTIONS:  # the builder's names are the schema's
        link = {**_STATE_ARGS["link"], "last_loss": {**_STATE_ARGS["link"]["last_loss"], "action": action}}
        bus.validate("state", bus.make_state(**{**_STATE_ARGS, "link": link}))
    still_down = {**_STATE_ARGS["link"], "up": False, "last_loss": {**_STATE_ARGS["link"]["last_loss"]}}
    still_down["last_loss"]["duration_s"] = None
    bus.validate("state", bus.make_state(**{**_STATE_ARGS, "lost_motion": None, "link": still_down}))
    for kind in ("link_lost", "link_restored", "motion_lost"):
        bus.validate("event", bus.make_event(RID, 1, 1.0, kind, "idle", "why", None, 0))


def test_state_last_motion():
    assert state_example()["last_motion"] == {"id": 2, "job_id": "job-41", "outcome": "completed", "t": 10.5}
    none_yet = bus.make_state(**{**_STATE_ARGS, "last_motion_id": 0, "last_motion_outcome": ""})
    assert none_yet["last_motion"] is None
    bus.validate("state", none_yet)
    for outcome in bus.MOTION_OUTCOMES:
        bus.validate("state", bus.make_state(**{**_STATE_ARGS, "last_motion_outcome": outcome}))


def test_state_motion_is_the_planned_path_of_the_current_motion():
    path = [[0.0, 0.0, 2.0, 0.0, 0.0, 0.0], [0.5, 0.2, 1.8, 0.0, 0.0, 0.17]]
    st = bus.make_state(**{**_STATE_ARGS, "motion_path_id": 3, "motion_waypoints": path})
    assert st["motion"] == {"id": 3, "waypoints": path}
    bus.validate("state", st)
    # no motion, or its waypoints unknown: null
    assert bus.make_state(**{**_STATE_ARGS, "motion_path_id": 0, "motion_waypoints": path})["motion"] is None
    assert bus.make_state(**{**_STATE_ARGS, "motion_path_id": 3})["motion"] is None
    bad = copy.deepcopy(st)
    bad["motion"]["waypoints"][1].append(0.0)  # 7 numbers: not a pose
    with pytest.raises(bus.ContractError):
        bus.validate("state", bad)


def test_builders_clip_progress_and_segment():
    msg = bus.make_telemetry(**{**_TELEMETRY_ARGS, "progress": 1.0000000002, "segment": -1})
    assert (msg["progress"], msg["segment"]) == (1.0, 0)
    bus.validate("telemetry", msg)
    st = bus.make_state(**{**_STATE_ARGS, "progress": -1e-12})
    assert st["job"]["progress"] == 0.0


def test_telemetry_is_compact_json():
    payload = bus.encode(telemetry_example())
    assert b" " not in payload.replace(b"motion 3", b"")
    assert 800 < len(payload) < 2500


def test_encode_accepts_numpy():
    np = pytest.importorskip("numpy")
    msg = telemetry_example()
    msg["cable_lengths"] = np.linspace(7.0, 8.0, M)
    msg["seq"] = np.int64(5)
    out = bus.decode(bus.encode(msg))
    assert out["cable_lengths"][-1] == 8.0 and out["seq"] == 5


def test_empty_command_payload_means_empty_object():
    for payload in (b"", None, "  ", bytearray(), zenoh.ZBytes(b"")):
        assert bus.parse_command(RID, "start", payload) == {"request_id": None}
    with pytest.raises(bus.ContractError, match=r"command.load: /waypoints: required field missing"):
        bus.parse_command(RID, "load", b"")


def test_parse_command_fills_defaults_and_converts_degrees():
    cmd = bus.parse_command(RID, "load", bus.encode({"waypoints": [[0, 0, 2, 0, 0, 90]]}))
    assert cmd == {
        "request_id": None,
        "waypoints": [[0, 0, 2, 0, 0, 90]],
        "angle_unit": "deg",
        "payload_kg": 0,
        "limits": {},
        "job_id": None,
    }
    assert bus.waypoints_rad(cmd) == [[0.0, 0.0, 2.0, 0.0, 0.0, math.pi / 2]]
    rad = bus.parse_command(RID, "load", {"waypoints": [[0, 0, 2, 0, 0, 1.5]], "angle_unit": "rad"})
    assert bus.waypoints_rad(rad) == [[0.0, 0.0, 2.0, 0.0, 0.0, 1.5]]
    home = bus.parse_command(RID, "home", zenoh.ZBytes(b'{"request_id": "h1"}'))
    assert home == {"request_id": "h1", "payload_kg": 0, "limits": {}, "job_id": None}


def test_reply_builder_normalises_reason():
    assert bus.make_reply(RID, "start", True, "fine", "ready", "running", 1.0)["reason"] == ""
    rejected = bus.make_reply(RID, "fly", False, "", "idle", "idle", 1.0)
    assert rejected["reason"] and bus.validate("reply", rejected)


# --- malformed messages --------------------------------------------------------------------------------------------
def _set(path: str, value: object):
    def mutate(msg: dict) -> None:
        *parents, last = [int(p) if p.isdigit() else p for p in path.strip("/").split("/")]
        node = msg
        for p in parents:
            node = node[p]
        node[last] = value

    return mutate


def _drop(path: str):
    def mutate(msg: dict) -> None:
        *parents, last = path.strip("/").split("/")
        node = msg
        for p in parents:
            node = node[p]
        del node[last]

    return mutate


MALFORMED = [
    # (id, kind, mutation, expected path, expected text in the message)
    ("missing-seq", "telemetry", _drop("/seq"), "/seq", "required field missing"),
    ("missing-nested", "telemetry", _drop("/tensions/t_max"), "/tensions/t_max", "required field missing"),
    ("wrong-type", "telemetry", _set("/tensions/commanded/3", "abc"), "/tensions/commanded/3", "not of type"),
    ("bool-is-not-int", "telemetry", _set("/seq", True), "/seq", "not of type 'integer'"),
    ("bad-mode", "telemetry", _set("/mode", "flying"), "/mode", "is not one of"),
    ("short-pose", "telemetry", _set("/pose/actual", [0.0] * 5), "/pose/actual", "5 items, expected at least 6"),
    ("too-few-cables", "telemetry", _set("/cable_lengths", [1.0] * 5), "/cable_lengths", "at least 6"),
    ("unequal-cables", "telemetry", _set("/tensions/simulated", [1.0] * 7), "/tensions/simulated", "expected"),
    ("progress>1", "telemetry", _set("/progress", 1.5), "/progress", "maximum"),
    ("unknown-fault", "telemetry", _set("/faults", ["on_fire"]), "/faults/0", "is not one of"),
    ("extra-telemetry", "telemetry", _set("/loop/cpu", 3), "/loop/cpu", "unexpected field"),
    ("inf", "telemetry", _set("/td/margin_N", math.inf), "/td/margin_N", "not a finite number"),
    ("nan-in-list", "telemetry", _set("/pose/desired/2", math.nan), "/pose/desired/2", "not a finite number"),
    ("bad-version", "telemetry", _set("/schema", "cspr.telemetry/2"), "/schema", "unsupported schema version"),
    ("wrong-kind", "telemetry", _set("/schema", "cspr.event/1"), "/schema", "wrong message kind"),
    ("robot-id-slash", "telemetry", _set("/robot_id", "a/b"), "/robot_id", "invalid robot id"),
    ("robot-id-newline", "event", _set("/robot_id", "abc\n"), "/robot_id", "invalid robot id"),
    ("state-m", "state", _set("/robot/t_max", [1.0] * 9), "/robot/t_max", "expected m = 8"),
    ("tp-cables", "telemetry", _set("/td/tp", [1.0] * 7), "/td/tp", "7 entries, expected 8"),
    ("nullspace-cables", "telemetry", _set("/td/nullspace", [[0.0, 0.0]] * 9), "/td/nullspace", "9 entries"),
    ("nullspace-row", "telemetry", _set("/td/nullspace/2", [0.0, 1.0, 2.0]), "/td/nullspace/2", "3 items"),
    ("last-outcome", "state", _set("/last_motion/outcome", "exploded"), "/last_motion/outcome", "is not one of"),
    ("last-id-0", "state", _set("/last_motion/id", 0), "/last_motion/id", "minimum"),
    ("last-extra", "state", _set("/last_motion/why", "x"), "/last_motion/why", "unexpected field"),
    ("lost-extra", "state", _set("/lost_motion/outcome", "x"), "/lost_motion/outcome", "unexpected field"),
    ("lost-id-0", "state", _set("/lost_motion/id", 0), "/lost_motion/id", "minimum"),
    ("link-policy", "state", _set("/link/on_loss", "panic"), "/link/on_loss", "is not one of"),
    ("link-action", "state", _set("/link/last_loss/action", "fled"), "/link/last_loss/action", "is not one of"),
    ("link-duration", "state", _set("/link/last_loss/duration_s", -1.0), "/link/last_loss/duration_s", "minimum"),
    ("state-verb", "state", _set("/valid_commands", ["fly"]), "/valid_commands/0", "is not one of"),
    ("event-kind", "event", _set("/kind", "party"), "/kind", "is not one of"),
    ("reply-reason", "reply", _set("/reason", "because"), "/reason", "is not ''"),
    ("reply-no-reason", "reply", lambda m: m.update(accepted=False), "/reason", "should be non-empty"),
    ("cmd-extra", "command.load", _set("/speed", 2), "/speed", "unexpected field (allowed: schema, robot_id"),
    ("angle-unit", "command.load", _set("/angle_unit", "grad"), "/angle_unit", "'grad' is not one of ['deg', 'rad']"),
    ("65-waypoints", "command.load", _set("/waypoints", [[0] * 6] * 65), "/waypoints", "65 items, expected at most"),
    ("0-waypoints", "command.load", _set("/waypoints", []), "/waypoints", "0 items, expected at least 1"),
    ("5-number-wp", "command.load", _set("/waypoints/1", [0, 0, 2, 0, 0]), "/waypoints/1", "5 items"),
    ("string-in-wp", "command.load", _set("/waypoints/0/2", "2"), "/waypoints/0/2", "not of type 'number'"),
    ("nan-in-wp", "command.load", _set("/waypoints/0/3", math.nan), "/waypoints/0/3", "not a finite number"),
    ("payload<0", "command.load", _set("/payload_kg", -1), "/payload_kg", "minimum"),
    ("limit-0", "command.load", _set("/limits/v_max_lin", 0), "/limits/v_max_lin", "or equal to the minimum"),
    ("limit-high", "command.load", _set("/limits/a_max_ang", 11), "/limits/a_max_ang", "maximum"),
    ("limit-unknown", "command.load", _set("/limits/jerk", 1), "/limits/jerk", "unexpected field"),
    ("long-request-id", "command.start", _set("/request_id", "x" * 65), "/request_id", "too long"),
    ("start-extra", "command.start", _set("/waypoints", [[0] * 6]), "/waypoints", "unexpected field"),
    ("home-waypoints", "command.home", _set("/waypoints", [[0] * 6]), "/waypoints", "unexpected field"),
    ("home-angle-unit", "command.home", _set("/angle_unit", "deg"), "/angle_unit", "unexpected field"),
    ("cmd-schema", "command.pause", _set("/schema", "cspr.command.start/1"), "/schema", "wrong message kind"),
]


@pytest.mark.parametrize(("kind", "mutate", "path", "text"), [c[1:] for c in MALFORMED], ids=[c[0] for c in MALFORMED])
def test_malformed_message_is_rejected_naming_the_field(kind, mutate, path, text):
    msg = copy.deepcopy(example(kind))
    mutate(msg)
    with pytest.raises(bus.ContractError) as info:
        bus.validate(kind, msg)
    err = info.value
    assert (err.kind, err.path) == (kind, path), str(err)
    assert str(err).startswith(f"{kind}: {path}: ")
    assert text in str(err), str(err)
    assert len(str(err)) < 300


def test_error_message_format():
    msg = telemetry_example()
    msg["tensions"]["commanded"][3] = "abc"
    with pytest.raises(bus.ContractError) as info:
        bus.validate("telemetry", msg)
    assert str(info.value) == "telemetry: /tensions/commanded/3: 'abc' is not of type 'number'"
    assert isinstance(info.value, ValueError) and info.value.reason == "'abc' is not of type 'number'"


def test_encode_refuses_nan_naming_the_field():
    msg = telemetry_example()
    msg["tensions"]["commanded"][2] = math.nan
    with pytest.raises(bus.ContractError) as info:
        bus.encode(msg)
    assert (info.value.kind, info.value.path) == ("telemetry", "/tensions/commanded/2")
    with pytest.raises(bus.ContractError, match="cannot encode"):
        bus.encode({"x": object()})


@pytest.mark.parametrize(
    ("where", "value"),
    [
        ("a lone float", math.inf),
        ("a float list", -math.inf),
        ("a mixed list", math.nan),
        ("a numpy array", math.nan),
        ("a numpy scalar", math.inf),
    ],
)
def test_encode_fast_path_still_refuses_every_non_finite_number(where: str, value: float):
    """The msgspec encoder writes NaN as null: encode's own check must find it in every kind of container."""
    msg = telemetry_example()
    if where == "a lone float":
        msg["td"]["margin_N"] = value
        path = "/td/margin_N"
    elif where == "a float list":
        msg["cable_lengths"][5] = value
        path = "/cable_lengths/5"
    elif where == "a mixed list":
        msg["x"] = [1, "a", value]
        path = "/x/2"
    elif where == "a numpy array":
        msg["x"] = np.array([1.0, value])
        path = "/x/1"
    else:
        msg["x"] = {"y": np.float64(value)}
        path = "/x/y"
    with pytest.raises(bus.ContractError) as info:
        bus.encode(msg)
    assert info.value.path == path, (where, info.value)


def test_encode_fast_path_is_the_same_json():
    """msgspec's output decodes to what json.dumps wrote (floats to the last bit), numpy values converted; a sum
    that overflows (finite terms) is no error."""
    msg = telemetry_example()
    msg["x"] = {"arr": np.arange(3.0) / 7.0, "big": [1.7e308, 1.7e308], "t": (1, 2.5), "s": "é"}
    out = bus.encode(msg)
    ref = json.dumps(msg, default=lambda o: o.tolist() if hasattr(o, "tolist") else list(o), ensure_ascii=False)
    assert json.loads(out) == json.loads(ref)
    assert "é".encode() in out


@pytest.mark.parametrize(
    ("payload", "text"),
    [
        (b"\xff\xfe{}", "not valid UTF-8"),
        (b'{"a": ', "invalid JSON"),
        (b"[1, 2]", "expected a JSON object, got list"),
        (b'"text"', "expected a JSON object, got str"),
        (b'{"x": NaN}', "non-finite numbers are not allowed"),
        (b'{"x": -Infinity}', "non-finite numbers are not allowed"),
        (b'{"a": 1, "a": 2}', "duplicate field 'a'"),
        (b"", "empty payload"),
        (b"[" * 100_000 + b"]" * 100_000, "invalid JSON"),
        (b" " * (bus.MAX_PAYLOAD_BYTES + 1), "exceeds"),
    ],
    ids=["utf8", "json", "array", "string", "nan", "inf", "duplicate", "empty", "deep", "huge"],
)
def test_decode_rejects_malformed_payloads(payload, text):
    with pytest.raises(bus.ContractError, match=text) as info:
        bus.decode(payload)
    assert info.value.kind == "payload"


def test_unknown_kind_and_verb():
    with pytest.raises(bus.ContractError, match=r"unknown command verb 'fly'") as info:
        bus.validate("command.fly", {})
    assert info.value.kind == "command.fly"
    with pytest.raises(bus.ContractError, match=r"unknown command verb 'fly'"):
        bus.parse_command(RID, "fly", b"")
    with pytest.raises(bus.ContractError, match="unknown message kind 'status'"):
        bus.schema("status")
    with pytest.raises(bus.ContractError, match="expected an object"):
        bus.validate("event", [1])


def test_parse_command_errors_name_the_field():
    with pytest.raises(bus.ContractError, match=r"command.load: invalid JSON"):
        bus.parse_command(RID, "load", b"{waypoints: 1}")
    with pytest.raises(bus.ContractError, match=r"command.start: /robot_id: addressed to robot 'other'"):
        bus.parse_command(RID, "start", b'{"robot_id": "other"}')
    with pytest.raises(bus.ContractError, match=r"command.load: /waypoints/0/5: 'x' is not of type 'number'"):
        bus.parse_command(RID, "load", b'{"waypoints": [[0, 0, 2, 0, 0, "x"]]}')
    with pytest.raises(bus.ContractError, match=r"command.load: invalid JSON: NaN"):
        bus.parse_command(RID, "load", b'{"waypoints": [[0, 0, 2, 0, 0, NaN]]}')


# --- key expressions -------------------------------------------------------------------------------------------------
def test_key_builders():
    assert bus.key_telemetry(RID) == "cspr/cogiro/telemetry"
    assert bus.key_state(RID) == "cspr/cogiro/state"
    assert bus.key_events(RID) == "cspr/cogiro/events"
    assert bus.key_cmd(RID, "load") == "cspr/cogiro/cmd/load"
    assert bus.key_cmd_all(RID) == "cspr/cogiro/cmd/*"
    assert bus.key_alive(RID) == "cspr/cogiro/alive"
    assert bus.KEY_ALIVE_ALL == "cspr/*/alive"
    assert [bus.key_cmd("r-2_b", v).rsplit("/", 1)[1] for v in bus.VERBS] == list(bus.VERBS)
    for key in (bus.key_telemetry(RID), bus.key_cmd(RID, "estop"), bus.key_alive(RID)):
        zenoh.KeyExpr(key)  # canonical key expressions
    assert zenoh.KeyExpr(bus.key_cmd_all(RID)).intersects(zenoh.KeyExpr(bus.key_cmd(RID, "home")))
    assert zenoh.KeyExpr(bus.KEY_ALIVE_ALL).intersects(zenoh.KeyExpr(bus.key_alive("robot-2")))
    assert bus.parse_key("cspr/cogiro/cmd/load") == ("cogiro", "cmd/load")
    assert bus.parse_key("cspr/r2/alive") == ("r2", "alive")
    with pytest.raises(ValueError, match="unknown command verb"):
        bus.key_cmd(RID, "fly")
    for bad in ("cspr/cogiro/other", "ros/cogiro/state", "cspr/cogiro", "cspr/Bad/state"):
        with pytest.raises(ValueError):
            bus.parse_key(bad)


@pytest.mark.parametrize("robot_id", ["a/b", "*", "**", "a*", "$x", "a#b", "a?b", "", "A", "-a", "a b", "x" * 64, "é"])
def test_invalid_robot_ids(robot_id):
    with pytest.raises(ValueError, match="invalid robot id"):
        bus.check_robot_id(robot_id)
    with pytest.raises(ValueError):
        bus.key_state(robot_id)


@pytest.mark.parametrize("robot_id", ["cogiro", "0", "robot_2", "plant-a-robot-1", "x" * 63])
def test_valid_robot_ids(robot_id):
    assert bus.check_robot_id(robot_id) == robot_id


# --- BusConfig ----------------------------------------------------------------------------------------------------
@pytest.fixture
def clean_env(monkeypatch):
    for name in ("CSPR_ZENOH_MODE", "CSPR_ZENOH_LISTEN", "CSPR_ZENOH_CONNECT", "CSPR_ZENOH_MULTICAST"):
        monkeypatch.delenv(name, raising=False)
    get_settings.cache_clear()
    yield monkeypatch
    get_settings.cache_clear()


def test_bus_config_defaults(clean_env):
    cfg = BusConfig.from_settings()
    assert cfg == BusConfig() == BusConfig.from_settings(Settings())
    assert (cfg.mode, cfg.listen, cfg.connect, cfg.multicast) == ("peer", ("tcp/127.0.0.1:7447",), (), False)
    assert cfg.describe() == {"mode": "peer", "listen": ["tcp/127.0.0.1:7447"], "connect": [], "multicast": False}


def test_bus_config_settings_and_argument_precedence(clean_env):
    s = Settings(
        zenoh_listen="tcp/127.0.0.1:7500, tcp/[::1]:7500",
        zenoh_connect="tcp/10.0.0.2:7447,,udp/plant-pc:7447",
        zenoh_multicast=True,
    )
    cfg = BusConfig.from_settings(s)
    assert cfg.listen == ("tcp/127.0.0.1:7500", "tcp/[::1]:7500")
    assert cfg.connect == ("tcp/10.0.0.2:7447", "udp/plant-pc:7447")
    assert cfg.multicast is True
    cfg = BusConfig.from_settings(s, listen=["tcp/127.0.0.1:7600"], connect=[], multicast=False)
    assert (cfg.listen, cfg.connect, cfg.multicast) == (("tcp/127.0.0.1:7600",), (), False)
    assert BusConfig.from_settings(Settings(zenoh_listen="")).listen == ()  # empty: a peer that only connects
    client = Settings(zenoh_mode="client", zenoh_connect=s.zenoh_connect)
    cfg = BusConfig.from_settings(client)
    assert (cfg.mode, cfg.listen, cfg.connect) == ("client", (), ("tcp/10.0.0.2:7447", "udp/plant-pc:7447"))
    assert BusConfig.from_settings(client, mode="peer").mode == "peer"


def test_bus_config_comes_from_the_environment_through_settings(clean_env):
    clean_env.setenv("CSPR_ZENOH_LISTEN", "tcp/127.0.0.1:7500")
    clean_env.setenv("CSPR_ZENOH_CONNECT", "tcp/127.0.0.1:7501")
    clean_env.setenv("CSPR_ZENOH_MULTICAST", "yes")
    cfg = BusConfig.from_settings()  # get_settings(): the one reader of the environment
    assert (cfg.listen, cfg.connect, cfg.multicast) == (("tcp/127.0.0.1:7500",), ("tcp/127.0.0.1:7501",), True)
    clean_env.setenv("CSPR_ZENOH_LISTEN", "")
    assert Settings().zenoh_listen == "" and BusConfig.from_settings(Settings()).listen == ()
    clean_env.setenv("CSPR_ZENOH_MULTICAST", "maybe")
    with pytest.raises(ValueError, match="zenoh_multicast"):
        Settings()


def test_zenoh_config_reads_no_environment():
    source = Path(zenoh_config.__file__).read_text(encoding="utf-8")
    assert "os.environ" not in source and "getenv" not in source and "import os" not in source


def test_bus_config_validation(clean_env):
    for bad in ("127.0.0.1:7447", "tcp/127.0.0.1", "tcp/:7447", "http/host:80", "tcp/host:70000", "tcp/a b:1"):
        with pytest.raises(ValueError, match="invalid connect endpoint") as info:
            BusConfig(connect=(bad,))
        assert repr(bad) in str(info.value)
    with pytest.raises(ValueError, match="port 0"):
        BusConfig(connect=("tcp/127.0.0.1:0",))
    assert BusConfig(listen=("tcp/127.0.0.1:0",)).listen == ("tcp/127.0.0.1:0",)
    assert check_endpoint("tcp/[fe80::1%eth0]:7447") == "tcp/[fe80::1%eth0]:7447"
    with pytest.raises(ValueError, match=r"invalid listen endpoint 'tcp/0\.0\.0\.0'"):
        BusConfig.from_settings(listen=["tcp/0.0.0.0"])
    with pytest.raises(ValueError, match="invalid Zenoh mode 'router'"):
        BusConfig(mode="router")
    with pytest.raises(ValueError, match="needs a router"):
        BusConfig(mode="client")
    with pytest.raises(ValueError, match="does not listen"):
        BusConfig(mode="client", listen=("tcp/127.0.0.1:7000",), connect=("tcp/127.0.0.1:7447",))
    assert BusConfig(mode="client", connect=("tcp/r:7447",)).listen == ()
    with pytest.raises(ValueError, match="sequence of endpoints"):
        BusConfig(connect="tcp/127.0.0.1:7447")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="invalid Zenoh mode 'router'"):
        BusConfig.from_settings(Settings(zenoh_mode="router"))


def test_to_zenoh_sets_everything_explicitly():
    cfg = BusConfig(listen=("tcp/127.0.0.1:7001",), connect=("tcp/127.0.0.1:7002",)).to_zenoh()
    get = lambda key: json.loads(cfg.get_json(key))  # noqa: E731
    assert get("mode") == "peer"
    assert get("listen/endpoints") == ["tcp/127.0.0.1:7001"]
    assert get("connect/endpoints") == ["tcp/127.0.0.1:7002"]
    assert get("scouting/multicast/enabled") is False
    assert get("scouting/gossip/enabled") is False
    assert get("connect/retry")["period_init_ms"] == 100 and get("connect/retry")["period_max_ms"] == 500
    assert json.loads(BusConfig(listen=()).to_zenoh().get_json("listen/endpoints")) == []
    client = BusConfig(mode="client", connect=("tcp/router:7447",)).to_zenoh()
    assert json.loads(client.get_json("mode")) == "client"
    assert json.loads(client.get_json("listen/endpoints")) == []
    assert json.loads(BusConfig(multicast=True).to_zenoh().get_json("scouting/multicast/enabled")) is True


# --- real sessions on loopback ---------------------------------------------------------------------------------------
def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _until(predicate, timeout: float = 5.0, step: float = 0.02):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(step)
    raise AssertionError(f"not within {timeout} s")


@pytest.fixture
def service_session():
    port = _free_port()
    cfg = BusConfig(listen=(f"tcp/127.0.0.1:{port}",))
    session = open_session(cfg)
    yield session, port
    session.close()


@pytest.mark.parametrize("mode", ["peer", "client"])
def test_real_sessions_put_get_and_liveliness(service_session, mode):
    service, port = service_session
    received: list[dict] = []
    sub = service.declare_subscriber(
        bus.key_telemetry(RID), lambda s: received.append(bus.validate("telemetry", bus.decode(s.payload)))
    )

    def on_command(query: zenoh.Query) -> None:
        _, topic = bus.parse_key(str(query.key_expr))
        verb = topic.removeprefix("cmd/")
        try:
            cmd = bus.parse_command(RID, verb, query.payload)
            reply = bus.make_reply(RID, verb, True, "", "idle", "ready", 1.0, cmd["request_id"])
        except bus.ContractError as exc:
            reply = bus.make_reply(RID, verb, False, str(exc), "idle", "idle", 1.0)
        query.reply(query.key_expr, bus.encode(reply), encoding=bus.ENCODING)

    queryable = service.declare_queryable(bus.key_cmd_all(RID), on_command)
    token = service.liveliness().declare_token(bus.key_alive(RID))
    if mode == "peer":
        cfg = BusConfig(listen=(), connect=(f"tcp/127.0.0.1:{port}",))
    else:
        cfg = BusConfig(mode="client", connect=(f"tcp/127.0.0.1:{port}",), connect_timeout_ms=3000)
    client = open_session(cfg)
    try:
        _until(lambda: list(client.info.peers_zid()) + list(client.info.routers_zid()))

        def get(verb: str, payload: bytes) -> dict | None:
            for reply in client.get(bus.key_cmd(RID, verb), payload=payload, timeout=1.0):
                return bus.validate("reply", bus.decode(reply.ok.payload))
            return None

        load = bus.make_command("load", RID, "q-1", waypoints=[[0, 0, 2, 0, 0, 0]])
        answer = _until(lambda: get("load", bus.encode(load)))
        assert answer["accepted"] and answer["request_id"] == "q-1" and answer["verb"] == "load"
        bad = get("load", b'{"waypoints": [[0, 0, 2]]}')
        assert bad is not None and not bad["accepted"] and "/waypoints/0" in bad["reason"]

        tel = bus.encode(telemetry_example())

        def put_and_check() -> bool:
            client.put(bus.key_telemetry(RID), tel, encoding=bus.ENCODING)
            time.sleep(0.02)
            return bool(received)

        _until(put_and_check)
        assert received[0] == telemetry_example()

        alive = _until(lambda: [str(r.ok.key_expr) for r in client.liveliness().get(bus.KEY_ALIVE_ALL, timeout=1.0)])
        assert alive == [bus.key_alive(RID)]
    finally:
        client.close()
        token.undeclare()
        queryable.undeclare()
        sub.undeclare()


def test_open_session_errors_are_clear():
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        with pytest.raises(BusError, match=f"tcp/127.0.0.1:{port}"):
            open_session(BusConfig(listen=(f"tcp/127.0.0.1:{port}",)))
    port = _free_port()
    started = time.monotonic()
    with pytest.raises(BusError, match="client"):
        open_session(BusConfig(mode="client", connect=(f"tcp/127.0.0.1:{port}",), connect_timeout_ms=200))
    assert time.monotonic() - started < 5


def test_default_listen_is_loopback_only():
    assert all(ep.startswith("tcp/127.0.0.1:") for ep in DEFAULT_LISTEN)


def test_settings_of_the_link_loss(clean_env):
    """CSPR_CORE_ON_LINK_LOSS: finish (default) or stop, case-insensitive, anything else refused at start; the
    timeout in (0.1, 600] s."""
    assert Settings().core_on_link_loss == "finish" and Settings().core_link_timeout_s == 2.0
    clean_env.setenv("CSPR_CORE_ON_LINK_LOSS", "Stop")
    clean_env.setenv("CSPR_CORE_LINK_TIMEOUT_S", "0.5")
    s = Settings()
    assert s.core_on_link_loss == "stop" and s.core_link_timeout_s == 0.5
    clean_env.setenv("CSPR_CORE_ON_LINK_LOSS", "abort")
    with pytest.raises(ValueError, match="finish"):
        Settings()
    clean_env.setenv("CSPR_CORE_ON_LINK_LOSS", "finish")
    clean_env.setenv("CSPR_CORE_LINK_TIMEOUT_S", "0")
    with pytest.raises(ValueError):
        Settings()


_ID_TEXT = st.one_of(
    st.text(max_size=70),
    st.text(alphabet="abz09_-", min_size=1, max_size=66),
    st.sampled_from(["", "cogiro-1", "Cogiro", "-x", "a" * 63, "a" * 64, "r\x7f", "r\n", "é", "\u2028"]),
)
_VALUE = st.one_of(st.none(), st.integers(), st.floats(allow_nan=False), st.booleans(), _ID_TEXT, st.lists(st.none()))


@settings(max_examples=400, deadline=None)
@given(
    verb=st.sampled_from(["start", "pause", "resume", "abort", "estop", "reset"]),
    fields=st.dictionaries(
        st.sampled_from(["schema", "robot_id", "request_id", "payload_kg", "x"]), _VALUE, max_size=4
    ),
    right_schema=st.booleans(),
)
def test_simple_command_fast_path_accepts_only_what_the_schema_accepts(verb: str, fields: dict, right_schema: bool):
    """parse_command skips jsonschema for the field-less commands when its own check says valid: that check must
    never accept a message the schema refuses (and it does accept the ordinary valid ones)."""
    kind = f"command.{verb}"
    if right_schema and "schema" in fields:
        fields["schema"] = bus.schema_name(kind)
    if bus._simple_command_valid(kind, fields):
        bus.validate(kind, fields)  # raises if the fast path was wrong
    valid = {"schema": bus.schema_name(kind), "robot_id": "cogiro-1", "request_id": "r-1"}
    assert bus._simple_command(kind) and bus._simple_command_valid(kind, valid)
    assert bus.parse_command("cogiro-1", verb, json.dumps(valid).encode())["request_id"] == "r-1"
