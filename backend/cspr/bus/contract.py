"""The bus contract: key expressions, message kinds and their validation, shared by every producer and consumer.

The messages are defined once, as JSON Schemas (Draft 2020-12) in ``shared/schemas/bus/v1/<kind>.schema.json``
(the folder comes from :attr:`cspr.settings.Settings.schemas_dir`, env ``CSPR_SCHEMAS_DIR``); this module loads
them, validates messages against them plus the checks JSON Schema cannot express (all per-cable arrays of a
message have the same length m, no NaN or infinity), and encodes/decodes the payloads (compact UTF-8 JSON).

Every message carries ``"schema": "cspr.<kind>/<version>"`` and ``"robot_id"``. Units: lengths m, angles rad
(unless the field name ends with ``_deg``), tensions N, times s, masses kg. See docs/bus.md.

Example::

    from cspr.bus import contract as bus

    session.put(bus.key_events("cogiro"), bus.encode(bus.make_event("cogiro", 0, 1.5, "mode", "ready")))
    cmd = bus.parse_command("cogiro", "load", query.payload)  # raises ContractError with the reason
"""

from __future__ import annotations

import functools
import json
import math
import operator
import re
import time
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import msgspec
from jsonschema import Draft202012Validator
from jsonschema.exceptions import ValidationError, best_match
from referencing import Registry, Resource
from referencing.jsonschema import DRAFT202012

from cspr import _core
from cspr.settings import get_settings

__all__ = [
    "ENCODING",
    "EVENT_KINDS",
    "FAULTS",
    "KEY_ALIVE_ALL",
    "KINDS",
    "MAX_PAYLOAD_BYTES",
    "MODES",
    "MOTION_OUTCOMES",
    "PAYLOAD_MAX_KG",
    "ROBOT_COMMAND_VERBS",
    "ROBOT_ID_PATTERN",
    "SCHEMA_VERSION",
    "STATUSES",
    "STOP_REASONS",
    "STOP_VERBS",
    "TD_METHODS",
    "VERBS",
    "ContractError",
    "SchemaMismatchError",
    "check_robot_id",
    "check_schemas",
    "decode",
    "encode",
    "key_alive",
    "key_cmd",
    "key_cmd_all",
    "key_events",
    "key_state",
    "key_telemetry",
    "make_command",
    "make_event",
    "make_reply",
    "make_state",
    "make_telemetry",
    "names_from_bits",
    "parse_command",
    "parse_key",
    "schema",
    "schema_dir",
    "schema_mismatches",
    "schema_name",
    "validate",
    "waypoints_rad",
]

#: Version of the bus contract (the ``/1`` of ``"cspr.telemetry/1"``; the folder ``shared/schemas/bus/v1``).
SCHEMA_VERSION = 1


def _core_names() -> dict[str, tuple[str, ...]]:
    """The name tables of the C core (``cspr._core.names()``): the one source of the names on the bus."""
    return {key: tuple(values) for key, values in _core.names().items()}


_NAMES = _core_names()
#: Command verbs, in the C core's enum order (code i + 1): the last chunk of ``cspr/<robot_id>/cmd/<verb>``.
VERBS: tuple[str, ...] = _NAMES["commands"]
#: Operating modes of the control service, in the C core's enum order.
MODES: tuple[str, ...] = _NAMES["modes"]
#: Fault flag names, in bit order (bit i of the C core's fault mask is ``FAULTS[i]``).
FAULTS: tuple[str, ...] = _NAMES["faults"]
#: Stop reason names, in bit order (bit i of the C core's CSPR_STOP_* mask is ``STOP_REASONS[i]``).
STOP_REASONS: tuple[str, ...] = _NAMES["stop_reasons"]
#: Event kinds the control service adds to the C loop's own, bus-side notices that the C loop never emits, so they
#: are declared here and only here: "command" (a command was accepted), "link_lost" / "link_restored" (the service's
#: own link to the bus; docs/operations.md) and "motion_lost" (a restart found a motion of the previous process
#: that never ended: the state's ``lost_motion``).
_SERVICE_EVENT_KINDS = ("command", "link_lost", "link_restored", "motion_lost")
#: What the control service does on a lost link (Settings.core_on_link_loss; the state's ``link.on_loss``).
LINK_LOSS_POLICIES: tuple[str, ...] = ("finish", "stop")
#: What it did about a declared loss (the state's ``link.last_loss.action``): nothing was moving ("none"), the
#: motion ran on ("finish"), it was paused ("paused"), or the pause was refused ("pause_refused").
LINK_LOSS_ACTIONS: tuple[str, ...] = ("none", "finish", "paused", "pause_refused")
#: Values of an event's ``kind``: the C loop's kinds, then the control service's.
EVENT_KINDS: tuple[str, ...] = (
    *_NAMES["event_kinds"],
    *(k for k in _SERVICE_EVENT_KINDS if k not in _NAMES["event_kinds"]),
)
#: Tension distribution methods, in the C core's enum order (code i is ``TD_METHODS[i]``).
TD_METHODS: tuple[str, ...] = _NAMES["td_methods"]
#: The C core's status names, in code order (telemetry ``td.status`` is one of them).
STATUSES: tuple[str, ...] = _NAMES["statuses"]
#: The verbs that stop a motion (a REST client's stop permission; never rate-limited).
STOP_VERBS: tuple[str, ...] = tuple(v for v in ("pause", "abort", "estop") if v in VERBS)
#: The verbs a REST client of the job service may send to a robot: every verb but load and start, which only the
#: job service's scheduler sends (a motion is a job).
ROBOT_COMMAND_VERBS: tuple[str, ...] = tuple(v for v in VERBS if v not in ("load", "start"))
#: Message kinds accepted by :func:`validate` and :func:`schema`.
KINDS = ("telemetry", "state", "event", "reply", *(f"command.{v}" for v in VERBS))
#: Outcomes of a finished motion (the state's ``last_motion.outcome``).
MOTION_OUTCOMES: tuple[str, ...] = tuple(o for o in _NAMES["outcomes"] if o)  # the C table less "" (none yet)
#: Zenoh encoding to put on every payload.
ENCODING = "application/json"
#: Largest payload :func:`decode` accepts (a 64-waypoint command is a few kB).
MAX_PAYLOAD_BYTES = 1 << 20
#: Pattern of a robot id: one safe key-expression chunk (also ``common.schema.json#/$defs/robot_id``; the schemas
#: are checked against it when loaded).
ROBOT_ID_PATTERN = r"^[a-z0-9][a-z0-9_-]{0,62}$"
#: Largest payload a command may carry [kg] (also ``common.schema.json#/$defs/payload_kg``, checked when loaded).
PAYLOAD_MAX_KG = 1000.0

KEY_PREFIX = "cspr"
#: Liveliness tokens of every robot (subscribe with history to see the robots on the bus).
KEY_ALIVE_ALL = f"{KEY_PREFIX}/*/alive"

_ROBOT_ID = re.compile(ROBOT_ID_PATTERN.removeprefix("^").removesuffix("$"))
_PER_CABLE_TELEMETRY = (
    ("cable_lengths",),
    ("tensions", "commanded"),
    ("tensions", "simulated"),
    ("tensions", "t_min"),
    ("tensions", "t_max"),
)
#: Optional per-cable fields of telemetry (absent from producers older than them): checked when present.
_PER_CABLE_TELEMETRY_OPTIONAL = (("td", "tp"), ("td", "nullspace"))


class ContractError(ValueError):
    """A message that breaks the bus contract.

    Attributes:
        kind: the message kind (``"telemetry"``, ``"command.load"``, ...; ``"payload"`` when unknown).
        path: JSON pointer of the offending field (``"/tensions/commanded/3"``; ``""`` for the whole message).
        reason: what is wrong with it. ``str(err)`` is ``"<kind>: <path>: <reason>"``.
    """

    def __init__(self, kind: str, path: str, reason: str) -> None:
        self.kind = kind
        self.path = path
        self.reason = reason
        super().__init__(f"{kind}: {path}: {reason}" if path else f"{kind}: {reason}")


class SchemaMismatchError(RuntimeError):
    """The JSON Schemas of the bus disagree with the C core's names (a verb, mode, fault ... added on one side
    only): a deployment error, not a bad message."""


# --- key expressions -------------------------------------------------------------------------------------------
def check_robot_id(robot_id: str) -> str:
    """Return robot_id if it is one safe key-expression chunk (``[a-z0-9][a-z0-9_-]{0,62}``), else raise
    ValueError (this refuses ``/``, ``*``, ``$``, ``#``, ``?``, upper case, spaces and empty ids)."""
    if not isinstance(robot_id, str) or not _ROBOT_ID.fullmatch(robot_id):
        raise ValueError(
            f"invalid robot id {robot_id!r}: expected 1 to 63 characters of a-z, 0-9, '_', '-', "
            "starting with a letter or digit"
        )
    return robot_id


def key_telemetry(robot_id: str) -> str:
    """``cspr/<robot_id>/telemetry``: telemetry publications (>= 100 Hz)."""
    return f"{KEY_PREFIX}/{check_robot_id(robot_id)}/telemetry"


def key_state(robot_id: str) -> str:
    """``cspr/<robot_id>/state``: the queryable answering a state snapshot."""
    return f"{KEY_PREFIX}/{check_robot_id(robot_id)}/state"


def key_events(robot_id: str) -> str:
    """``cspr/<robot_id>/events``: event publications."""
    return f"{KEY_PREFIX}/{check_robot_id(robot_id)}/events"


def key_cmd(robot_id: str, verb: str) -> str:
    """``cspr/<robot_id>/cmd/<verb>``: where to send (query) a command; verb must be one of VERBS."""
    if verb not in VERBS:
        raise ValueError(f"unknown command verb {verb!r}; expected one of {', '.join(VERBS)}")
    return f"{KEY_PREFIX}/{check_robot_id(robot_id)}/cmd/{verb}"


def key_cmd_all(robot_id: str) -> str:
    """``cspr/<robot_id>/cmd/*``: the key expression the service's command queryable declares."""
    return f"{KEY_PREFIX}/{check_robot_id(robot_id)}/cmd/*"


def key_alive(robot_id: str) -> str:
    """``cspr/<robot_id>/alive``: the service's liveliness token."""
    return f"{KEY_PREFIX}/{check_robot_id(robot_id)}/alive"


def parse_key(key: str) -> tuple[str, str]:
    """Split a concrete key ``cspr/<robot_id>/<topic>`` into (robot_id, topic), e.g. ``("cogiro", "cmd/load")``
    or ``("cogiro", "alive")``; raise ValueError for any other shape. The verb of a command key is not checked."""
    parts = str(key).split("/")
    if len(parts) < 3 or parts[0] != KEY_PREFIX:
        raise ValueError(f"not a cspr key: {key!r}")
    robot_id = check_robot_id(parts[1])
    topic = "/".join(parts[2:])
    if topic in ("telemetry", "state", "events", "alive") or (len(parts) == 4 and parts[2] == "cmd" and parts[3]):
        return robot_id, topic
    raise ValueError(f"not a cspr key: {key!r}")


# --- encoding ---------------------------------------------------------------------------------------------------
def schema_name(kind: str) -> str:
    """The ``schema`` field of a message kind: ``"cspr.<kind>/<SCHEMA_VERSION>"``."""
    return f"cspr.{kind}/{SCHEMA_VERSION}"


def _kind_of(message: object) -> str:
    name = message.get("schema") if isinstance(message, Mapping) else None
    if isinstance(name, str) and name.startswith("cspr.") and "/" in name:
        return name[5:].rsplit("/", 1)[0]
    return "message"


def _pointer(parts: Sequence[object]) -> str:
    return "".join("/" + str(p).replace("~", "~0").replace("/", "~1") for p in parts)


def _walk_nonfinite(value: object, path: list[object]) -> Iterator[list[object]]:
    if isinstance(value, float):
        if not math.isfinite(value):
            yield path
    elif isinstance(value, Mapping):
        for k, v in value.items():
            yield from _walk_nonfinite(v, [*path, k])
    elif isinstance(value, list | tuple):
        for i, v in enumerate(value):
            yield from _walk_nonfinite(v, [*path, i])
    elif hasattr(value, "tolist"):  # numpy arrays and scalars
        yield from _walk_nonfinite(value.tolist(), path)


def _nonfinite(kind: str, message: object) -> None:
    for path in _walk_nonfinite(message, []):
        value = message
        for p in path:
            value = value[p]  # type: ignore[index]
        raise ContractError(kind, _pointer(path), f"{float(value)!r} is not a finite number")


def _json_default(obj: object) -> object:
    if hasattr(obj, "tolist"):  # numpy arrays and scalars
        return obj.tolist()
    if isinstance(obj, tuple | set | frozenset):
        return list(obj)
    raise TypeError(f"{type(obj).__name__} is not JSON serialisable")


#: msgspec's JSON encoder: the same compact UTF-8 JSON as ``json.dumps`` (the same shortest round-trip floats; exponents
#: without "+" / leading zero, e.g. ``1e-7`` for ``1e-07``), ~15x faster on a telemetry message (bench_messages.py).
#: It writes non-finite floats as ``null``, so :func:`encode` checks them first.
_FAST_ENCODER = msgspec.json.Encoder(enc_hook=_json_default)


def _all_finite(obj: object) -> bool:
    """No NaN or infinity anywhere in a message (a fast test; :func:`_nonfinite` names the field). A list of floats is
    tested through its sum (finite terms with a non-finite sum is an overflow: a false alarm, which the exact
    check then clears)."""
    t = type(obj)
    if t is float:
        return obj - obj == 0.0  # type: ignore[operator]  # NaN and +-inf give NaN
    if t is dict:
        for v in obj.values():  # type: ignore[attr-defined]
            if not _all_finite(v):
                return False
        return True
    if t is list or t is tuple:
        if not obj:
            return True
        if type(obj[0]) is float:  # type: ignore[index]
            try:
                total = sum(obj)  # type: ignore[arg-type]
            except TypeError:
                pass  # mixed: element by element
            else:
                return total - total == 0.0
        for v in obj:  # type: ignore[attr-defined]
            if not _all_finite(v):
                return False
        return True
    if t is int or t is str or t is bool or obj is None:
        return True
    if hasattr(obj, "tolist"):  # numpy arrays and scalars
        return _all_finite(obj.tolist())  # type: ignore[attr-defined]
    return True  # other types: the encoder accepts or refuses them


def encode(message: dict) -> bytes:
    """Compact UTF-8 JSON of a message (numpy arrays and scalars are converted to lists and numbers).
    NaN or infinity anywhere -> ContractError naming the field; other unserialisable values -> ContractError."""
    if _all_finite(message):
        try:
            return _FAST_ENCODER.encode(message)
        except (TypeError, msgspec.EncodeError):
            pass  # what msgspec refuses (e.g. a non-string key), json.dumps decides below, as it always did
    try:
        text = json.dumps(message, separators=(",", ":"), ensure_ascii=False, allow_nan=False, default=_json_default)
    except ValueError:
        _nonfinite(_kind_of(message), message)
        raise  # pragma: no cover - json refused something that is not a non-finite float
    except TypeError as exc:
        raise ContractError(_kind_of(message), "", f"cannot encode: {exc}") from None
    return text.encode("utf-8")


def _reject_constant(name: str) -> None:
    raise ValueError(f"{name} is not valid JSON (non-finite numbers are not allowed)")


def _unique_keys(pairs: list[tuple[str, Any]]) -> dict:
    out: dict = {}
    for k, v in pairs:
        if k in out:
            raise ValueError(f"duplicate field {k!r}")
        out[k] = v
    return out


def decode(payload: bytes | str, kind: str | None = None) -> dict:
    """Parse a payload (bytes, str, or a zenoh.ZBytes) into a message dict. Invalid UTF-8, invalid JSON (including
    NaN/Infinity literals and duplicate fields), a payload over MAX_PAYLOAD_BYTES or a JSON value that is not an
    object -> ContractError (its kind is ``kind`` if given, else ``"payload"``). Does not validate: see validate()."""
    where = kind or "payload"
    if payload is not None and not isinstance(payload, bytes | bytearray | memoryview | str):
        to_bytes = getattr(payload, "to_bytes", None)  # zenoh.ZBytes
        if to_bytes is None:
            raise ContractError(where, "", f"payload of type {type(payload).__name__} is not bytes or str")
        payload = to_bytes()
    if payload is None:
        raise ContractError(where, "", "empty payload: expected a JSON object")
    if len(payload) > MAX_PAYLOAD_BYTES:
        raise ContractError(where, "", f"payload of {len(payload)} bytes exceeds {MAX_PAYLOAD_BYTES} bytes")
    if not isinstance(payload, str):
        try:
            payload = bytes(payload).decode("utf-8")
        except UnicodeDecodeError as exc:
            raise ContractError(where, "", f"payload is not valid UTF-8 ({exc.reason} at byte {exc.start})") from None
    if not payload.strip():
        raise ContractError(where, "", "empty payload: expected a JSON object")
    try:
        value = json.loads(payload, parse_constant=_reject_constant, object_pairs_hook=_unique_keys)
    except json.JSONDecodeError as exc:
        raise ContractError(where, "", f"invalid JSON: {exc.msg} (line {exc.lineno} column {exc.colno})") from None
    except ValueError as exc:
        raise ContractError(where, "", f"invalid JSON: {exc}") from None
    except RecursionError:
        raise ContractError(where, "", "invalid JSON: nested too deeply") from None
    if not isinstance(value, dict):
        raise ContractError(where, "", f"expected a JSON object, got {type(value).__name__}")
    return value


# --- schemas and validation -------------------------------------------------------------------------------------
def schema_dir() -> Path:
    """The folder of this version's schemas: ``<settings.schemas_dir>/bus/v<SCHEMA_VERSION>``."""
    return Path(get_settings().schemas_dir) / "bus" / f"v{SCHEMA_VERSION}"


@functools.lru_cache(maxsize=4)
def _load(directory: Path) -> tuple[dict[str, dict], Registry]:
    if not directory.is_dir():
        raise FileNotFoundError(f"bus schemas not found: {directory} is not a folder (set CSPR_SCHEMAS_DIR)")
    schemas: dict[str, dict] = {}
    resources = []
    for path in sorted(directory.glob("*.schema.json")):
        contents = json.loads(path.read_text(encoding="utf-8"))
        schemas[path.name.removesuffix(".schema.json")] = contents
        resources.append((contents["$id"], Resource.from_contents(contents, default_specification=DRAFT202012)))
    missing = [k for k in ("common", "telemetry", "state", "event", "reply") if k not in schemas]
    if missing:
        raise FileNotFoundError(f"bus schemas missing in {directory}: {', '.join(missing)}")
    problems = schema_mismatches(schemas)
    if problems:
        raise SchemaMismatchError(f"the bus schemas in {directory} disagree with the C core: " + "; ".join(problems))
    return schemas, Registry().with_resources(resources)


def _at(tree: Mapping[str, Any], *path: str) -> Any:
    node: Any = tree
    for part in path:
        if not isinstance(node, Mapping) or part not in node:
            return None
        node = node[part]
    return node


def schema_mismatches(
    schemas: Mapping[str, Mapping[str, Any]], names: Mapping[str, Sequence[str]] | None = None
) -> list[str]:
    """What the loaded schemas (kind -> schema, plus ``common``) say differently from the names of the C core
    (``names``: a ``cspr._core.names()`` dict; default the core's own) and from this module's constants: verbs,
    modes, faults, stop reasons, event kinds, motion outcomes, the robot-id pattern and the payload cap. Also a
    ``command.<verb>`` schema for each verb and none for another. Returns one sentence per difference ([] if none)."""
    n = {key: tuple(v) for key, v in (names or _NAMES).items()}
    verbs = n["commands"]
    event_kinds = (*n["event_kinds"], *(k for k in _SERVICE_EVENT_KINDS if k not in n["event_kinds"]))
    common = schemas.get("common", {})
    expected: list[tuple[str, Any, Any]] = [
        ("common.schema.json#/$defs/verb/enum", _at(common, "$defs", "verb", "enum"), verbs),
        ("common.schema.json#/$defs/mode/enum", _at(common, "$defs", "mode", "enum"), n["modes"]),
        ("common.schema.json#/$defs/faults/items/enum", _at(common, "$defs", "faults", "items", "enum"), n["faults"]),
        (
            "common.schema.json#/$defs/stop_reasons/items/enum",
            _at(common, "$defs", "stop_reasons", "items", "enum"),
            n["stop_reasons"],
        ),
        (
            "event.schema.json#/properties/kind/enum",
            _at(schemas.get("event", {}), "properties", "kind", "enum"),
            event_kinds,
        ),
        (
            "state.schema.json#/properties/last_motion/properties/outcome/enum",
            _at(schemas.get("state", {}), "properties", "last_motion", "properties", "outcome", "enum"),
            MOTION_OUTCOMES,
        ),
        (
            "state.schema.json#/properties/link/properties/on_loss/enum",
            _at(schemas.get("state", {}), "properties", "link", "properties", "on_loss", "enum"),
            LINK_LOSS_POLICIES,
        ),
        (
            "state.schema.json#/properties/link/properties/last_loss/properties/action/enum",
            _at(
                schemas.get("state", {}),
                "properties",
                "link",
                "properties",
                "last_loss",
                "properties",
                "action",
                "enum",
            ),
            LINK_LOSS_ACTIONS,
        ),
        ("common.schema.json#/$defs/robot_id/pattern", _at(common, "$defs", "robot_id", "pattern"), ROBOT_ID_PATTERN),
        ("common.schema.json#/$defs/payload_kg/maximum", _at(common, "$defs", "payload_kg", "maximum"), PAYLOAD_MAX_KG),
    ]
    out = []
    for where, got, want in expected:
        same = (tuple(got) == tuple(want)) if isinstance(want, tuple) and isinstance(got, list) else got == want
        if not same:
            out.append(f"{where} is {got!r}, expected {list(want) if isinstance(want, tuple) else want!r}")
    files = {k.removeprefix("command.") for k in schemas if k.startswith("command.")}
    for verb in verbs:
        if verb not in files:
            out.append(f"no command.{verb}.schema.json for the C core's verb {verb!r}")
    for verb in sorted(files - set(verbs)):
        out.append(f"command.{verb}.schema.json for a verb the C core does not have")
    return out


def check_schemas() -> None:
    """Load this version's schemas (once) and check them against the C core's names (see schema_mismatches);
    raise FileNotFoundError or SchemaMismatchError. The control service calls it before it starts."""
    _load(schema_dir())


@functools.lru_cache(maxsize=64)
def _validator(directory: Path, kind: str) -> Draft202012Validator:
    schemas, registry = _load(directory)
    return Draft202012Validator(schemas[kind], registry=registry)


def _check_kind(kind: str) -> None:
    if kind in KINDS:
        return
    if isinstance(kind, str) and kind.startswith("command."):
        raise ContractError(kind, "", f"unknown command verb {kind[8:]!r}; expected one of {', '.join(VERBS)}")
    raise ContractError(str(kind), "", f"unknown message kind {kind!r}; expected one of {', '.join(KINDS)}")


def schema(kind: str) -> dict:
    """The JSON Schema of a message kind, as loaded from ``shared/schemas/bus/v1/<kind>.schema.json``
    (the returned dict is shared: do not modify it)."""
    _check_kind(kind)
    return _load(schema_dir())[0][kind]


def _short(value: object, limit: int = 60) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 4] + "...]"


def _error(kind: str, err: ValidationError) -> ContractError:
    path = list(err.absolute_path)
    v = err.validator
    if v == "required":
        missing = [k for k in err.validator_value if isinstance(err.instance, dict) and k not in err.instance]
        name = missing[0] if missing else "?"
        return ContractError(kind, _pointer([*path, name]), "required field missing")
    if v == "additionalProperties" and isinstance(err.instance, dict):
        allowed = err.schema.get("properties", {})
        extras = [k for k in err.instance if k not in allowed]
        name = extras[0] if extras else "?"
        hint = f" (allowed: {', '.join(allowed)})" if allowed else ""
        return ContractError(kind, _pointer([*path, name]), f"unexpected field{hint}")
    if v == "type":
        types = err.validator_value if isinstance(err.validator_value, list) else [err.validator_value]
        return ContractError(
            kind, _pointer(path), f"{_short(err.instance)} is not of type {', '.join(map(repr, types))}"
        )
    if v in ("minItems", "maxItems") and isinstance(err.instance, list):
        bound = "at least" if v == "minItems" else "at most"
        return ContractError(kind, _pointer(path), f"{len(err.instance)} items, expected {bound} {err.validator_value}")
    if v == "const":
        return ContractError(kind, _pointer(path), f"{_short(err.instance)} is not {err.validator_value!r}")
    if v == "pattern" and path and path[-1] == "robot_id":
        try:
            check_robot_id(err.instance)
        except ValueError as exc:
            return ContractError(kind, _pointer(path), str(exc))
    message = err.message
    if len(message) > 200:
        message = message[:196] + " ..."
    return ContractError(kind, _pointer(path), message)


def _same_length(kind: str, message: dict, paths: Sequence[Sequence[str]], expected: int | None) -> None:
    m = expected
    first = None
    for parts in paths:
        value: Any = message
        for p in parts:
            value = value[p]
        if m is None:
            m, first = len(value), "/" + "/".join(parts)
        elif len(value) != m:
            ref = f"{m} like {first}" if first else f"m = {m}"
            raise ContractError(kind, _pointer(parts), f"{len(value)} entries, expected {ref} (one per cable)")


def validate(kind: str, message: dict) -> dict:
    """Check a message against the contract of its kind (one of KINDS: ``"telemetry"``, ``"state"``,
    ``"event"``, ``"reply"``, ``"command.<verb>"``) and return it unchanged. Raises ContractError naming the
    first offending field (JSON pointer) and the reason, e.g.
    ``telemetry: /tensions/commanded/3: 'abc' is not of type 'number'``."""
    _check_kind(kind)
    if not isinstance(message, dict):
        raise ContractError(kind, "", f"expected an object (dict), got {type(message).__name__}")
    _nonfinite(kind, message)
    expected = schema_name(kind)
    got = message.get("schema", expected)
    if got != expected:
        if isinstance(got, str) and got.rsplit("/", 1)[0] == expected.rsplit("/", 1)[0]:
            reason = f"unsupported schema version {got!r}; this contract is {expected!r}"
        else:
            reason = f"{_short(got)} is not {expected!r} (wrong message kind?)"
        raise ContractError(kind, "/schema", reason)
    validator = _validator(schema_dir(), kind)
    err = best_match(validator.iter_errors(message))
    if err is not None:
        raise _error(kind, err)
    if "robot_id" in message:
        try:
            check_robot_id(message["robot_id"])
        except ValueError as exc:
            raise ContractError(kind, "/robot_id", str(exc)) from None
    if kind == "telemetry":
        td = message["td"]
        present = tuple(p for p in _PER_CABLE_TELEMETRY_OPTIONAL if p[1] in td)
        _same_length(kind, message, _PER_CABLE_TELEMETRY + present, None)
    elif kind == "state":
        _same_length(kind, message, (("robot", "t_min"), ("robot", "t_max")), message["robot"]["m"])
    return message


# --- commands ---------------------------------------------------------------------------------------------------
def _empty(payload: object) -> bool:
    if payload is None:
        return True
    if isinstance(payload, str):
        return not payload.strip()
    if isinstance(payload, bytes | bytearray | memoryview):
        return not bytes(payload).strip()
    to_bytes = getattr(payload, "to_bytes", None)  # zenoh.ZBytes
    return to_bytes is not None and not to_bytes().strip()


#: The command kinds whose schema has only the optional schema, robot_id and request_id fields (start, pause, ...).
_SIMPLE_COMMAND_FIELDS = frozenset({"schema", "robot_id", "request_id"})
#: common.schema.json's request_id: 1 to 64 characters, no control character.
_REQUEST_ID = re.compile(r"[^\x00-\x1f\x7f]{1,64}")


@functools.cache
def _simple_command(kind: str) -> bool:
    s = schema(kind)
    return set(s["properties"]) == _SIMPLE_COMMAND_FIELDS and not s.get("required") and not s["additionalProperties"]


def _simple_command_valid(kind: str, message: dict) -> bool:
    """True only if the schema of a field-less command kind certainly accepts the message: jsonschema takes ~70 us
    for these (the e-stop's request is read on its reply's path, and every command's before the loop gets it);
    anything else (a wrong type, an unknown field, a bad id) goes through the full validation for its error."""
    if not _SIMPLE_COMMAND_FIELDS.issuperset(message):
        return False
    if "schema" in message and message["schema"] != schema_name(kind):
        return False
    rid = message.get("robot_id", "x")
    if type(rid) is not str or not _ROBOT_ID.fullmatch(rid):
        return False
    req = message.get("request_id")
    return req is None or (type(req) is str and _REQUEST_ID.fullmatch(req) is not None)


def parse_command(robot_id: str, verb: str, payload: bytes | str | dict | None) -> dict:
    """Decode and validate a command request for robot_id (the service's side of cspr/<robot_id>/cmd/<verb>).

    payload: the query payload (bytes, str, zenoh.ZBytes, None, or an already decoded dict); an empty payload
    means ``{}``. Returns a new dict with the defaults filled in: ``request_id`` (None), and for load/home the
    schema's defaults (``angle_unit`` "deg", ``payload_kg`` 0, ``limits`` {}, ``job_id`` None). Raises
    ContractError (kind ``command.<verb>``) for an unknown verb, a malformed payload, a field that breaks the
    schema, or a ``robot_id`` field naming another robot: ``str(err)`` is the reply's reason."""
    kind = f"command.{verb}"
    _check_kind(kind)
    if isinstance(payload, dict):
        message = payload
    elif _empty(payload):
        message = {}
    else:
        message = decode(payload, kind)  # type: ignore[arg-type]
    if not (isinstance(message, dict) and _simple_command(kind) and _simple_command_valid(kind, message)):
        validate(kind, message)
    if "robot_id" in message and message["robot_id"] != robot_id:
        raise ContractError(kind, "/robot_id", f"addressed to robot {message['robot_id']!r}, this is {robot_id!r}")
    out = {"request_id": None, **message}
    for name, prop in schema(kind)["properties"].items():
        if name not in out:
            if "default" in prop:
                out[name] = prop["default"]
            elif name == "limits":
                out[name] = {}
            elif name == "job_id":
                out[name] = None
    return out


def waypoints_rad(command: Mapping[str, Any]) -> list[list[float]]:
    """The waypoints of a (parsed) load command in m and rad, converting rx, ry, rz from degrees unless
    ``angle_unit`` is ``"rad"``."""
    rows = [[float(x) for x in row] for row in command["waypoints"]]
    if command.get("angle_unit", "deg") == "deg":
        rows = [row[:3] + [math.radians(a) for a in row[3:]] for row in rows]
    return rows


def make_command(verb: str, robot_id: str | None = None, request_id: str | None = None, **fields: Any) -> dict:
    """A command request (the client's side): ``{"schema": "cspr.command.<verb>/1", ...}`` with robot_id and
    request_id when given and the other fields as passed (e.g. ``waypoints=...``, ``angle_unit="rad"``)."""
    if verb not in VERBS:
        raise ValueError(f"unknown command verb {verb!r}; expected one of {', '.join(VERBS)}")
    msg: dict[str, Any] = {"schema": schema_name(f"command.{verb}")}
    if robot_id is not None:
        msg["robot_id"] = robot_id
    if request_id is not None:
        msg["request_id"] = request_id
    msg.update(fields)
    return msg


# --- builders of the service's messages -------------------------------------------------------------------------
def names_from_bits(bits: int | Sequence[str], names: Sequence[str]) -> list[str]:
    """Flag names of a bit mask (bit i -> names[i]; numpy integers too); a sequence of names is returned as a list."""
    try:
        mask = operator.index(bits)  # type: ignore[arg-type]
    except TypeError:
        return list(bits)
    return [name for i, name in enumerate(names) if mask & (1 << i)]


def _floats(values: Any) -> list[float]:
    """A flat list of floats from a sequence or numpy array (the hot path of telemetry: no recursion)."""
    if hasattr(values, "tolist"):
        values = values.tolist()
    return list(map(float, values))


def _pairs(values: Any) -> list[list[float]]:
    """Rows of 2 floats from rows of 2, or from a flat row-major sequence of 2 k numbers (the C core's layout)."""
    if hasattr(values, "tolist"):
        values = values.tolist()
    if len(values) and not isinstance(values[0], list | tuple):
        if len(values) % 2:
            raise ValueError(f"{len(values)} numbers are not rows of 2")
        flat = list(map(float, values))
        return [flat[i : i + 2] for i in range(0, len(flat), 2)]
    return [[float(a), float(b)] for a, b in values]


def make_reply(
    robot_id: str,
    verb: str,
    accepted: bool,
    reason: str,
    mode_before: str,
    mode: str,
    t: float,
    request_id: str | None = None,
) -> dict:
    """The reply to a command (the reason is forced to "" when accepted; a rejection without reason gets one)."""
    accepted = bool(accepted)
    return {
        "schema": schema_name("reply"),
        "robot_id": robot_id,
        "verb": verb,
        "request_id": request_id,
        "accepted": accepted,
        "reason": "" if accepted else (str(reason) or "rejected (no reason given)"),
        "mode_before": mode_before,
        "mode": mode,
        "t": float(t),
    }


def make_event(
    robot_id: str,
    seq: int,
    t: float,
    kind: str,
    mode: str,
    detail: str = "",
    job_id: str | None = None,
    motion_id: int = 0,
    wall_time: float | None = None,
) -> dict:
    """An event (kind one of EVENT_KINDS; mode: the mode after the event); wall_time defaults to now."""
    return {
        "schema": schema_name("event"),
        "robot_id": robot_id,
        "seq": int(seq),
        "t": float(t),
        "wall_time": time.time() if wall_time is None else float(wall_time),
        "kind": kind,
        "mode": mode,
        "detail": str(detail),
        "job_id": job_id,
        "motion_id": int(motion_id),
    }


def make_telemetry(
    robot_id: str,
    *,
    seq: int,
    t: float,
    mode: str,
    pose_desired: Sequence[float],
    pose_actual: Sequence[float],
    velocity_desired: Sequence[float],
    velocity_actual: Sequence[float],
    cable_lengths: Sequence[float],
    tensions_commanded: Sequence[float],
    tensions_simulated: Sequence[float],
    t_min: Sequence[float],
    t_max: Sequence[float],
    td_status: str = "ok",
    td_vertices: Sequence[Sequence[float]] = (),
    td_centroid: Sequence[float] | None = None,
    td_margin_N: float = 0.0,
    td_tp: Sequence[float] | None = None,
    td_nullspace: Sequence[Sequence[float]] | Sequence[float] | None = None,
    position_error_mm: float = 0.0,
    orientation_error_deg: float = 0.0,
    faults: int | Sequence[str] = 0,
    stop_reasons: int | Sequence[str] = 0,
    motion_id: int = 0,
    job_id: str | None = None,
    progress: float = 0.0,
    segment: int = 0,
    payload_kg: float = 0.0,
    rate_hz: float = 0.0,
    tick_us_max: float = 0.0,
    jitter_us_max: float = 0.0,
    overruns: int = 0,
    telemetry_dropped: int = 0,
    wall_time: float | None = None,
) -> dict:
    """A telemetry message from plain values or numpy arrays (converted to lists of floats). faults and
    stop_reasons may be the C core's bit masks (see FAULTS, STOP_REASONS) or lists of names. td_vertices and
    td_nullspace are rows of 2 or the C core's flat row-major arrays. td_tp (m values [N]) and td_nullspace (m x 2)
    are the TD's particular solution and nullspace basis (t = tp + N lambda); omitted from the message when None.
    progress is clipped to [0, 1] and segment to >= 0, so the message is valid by construction."""
    td: dict[str, Any] = {
        "status": td_status,
        "vertices": _pairs(td_vertices),
        "centroid": None if td_centroid is None else _floats(td_centroid),
        "margin_N": float(td_margin_N),
    }
    if td_tp is not None:
        td["tp"] = _floats(td_tp)
    if td_nullspace is not None:
        td["nullspace"] = _pairs(td_nullspace)
    return {
        "schema": schema_name("telemetry"),
        "robot_id": robot_id,
        "seq": int(seq),
        "t": float(t),
        "wall_time": time.time() if wall_time is None else float(wall_time),
        "mode": mode,
        "motion_id": int(motion_id),
        "job_id": job_id,
        "progress": min(max(float(progress), 0.0), 1.0),
        "segment": max(int(segment), 0),
        "payload_kg": float(payload_kg),
        "pose": {"desired": _floats(pose_desired), "actual": _floats(pose_actual)},
        "velocity": {"desired": _floats(velocity_desired), "actual": _floats(velocity_actual)},
        "cable_lengths": _floats(cable_lengths),
        "tensions": {
            "commanded": _floats(tensions_commanded),
            "simulated": _floats(tensions_simulated),
            "t_min": _floats(t_min),
            "t_max": _floats(t_max),
        },
        "td": td,
        "tracking_error": {"position_mm": float(position_error_mm), "orientation_deg": float(orientation_error_deg)},
        "faults": names_from_bits(faults, FAULTS),
        "stop_reasons": names_from_bits(stop_reasons, STOP_REASONS),
        "loop": {
            "rate_hz": float(rate_hz),
            "tick_us_max": float(tick_us_max),
            "jitter_us_max": float(jitter_us_max),
            "overruns": int(overruns),
            "telemetry_dropped": int(telemetry_dropped),
        },
    }


def make_state(
    robot_id: str,
    *,
    t: float,
    mode: str,
    valid_commands: Sequence[str],
    robot_name: str,
    t_min: Sequence[float],
    t_max: Sequence[float],
    zenoh: Mapping[str, Any],
    uptime_s: float,
    job_id: str | None = None,
    motion_id: int = 0,
    progress: float = 0.0,
    segment: int = 0,
    faults: int | Sequence[str] = 0,
    stop_reasons: int | Sequence[str] = 0,
    last_motion_id: int = 0,
    last_motion_job_id: str | None = None,
    last_motion_outcome: str = "",
    last_motion_t: float = 0.0,
    motion_path_id: int = 0,
    motion_waypoints: Sequence[Sequence[float]] | None = None,
    lost_motion: Mapping[str, Any] | None = None,
    link: Mapping[str, Any] | None = None,
    wall_time: float | None = None,
    loop: Mapping[str, int] | None = None,
) -> dict:
    """The state snapshot (the reply of the state queryable); zenoh is ``BusConfig.describe()``, m = len(t_min).
    ``last_motion`` is the last finished motion (id, its job id, outcome one of MOTION_OUTCOMES, loop time t [s]),
    or null while none has finished (last_motion_id 0 or last_motion_outcome "", as the C core reports it).
    ``motion`` is the current motion's planned path (motion ``motion_path_id``, its ``motion_waypoints`` in rad, the
    first row the pose it started from), or null without one. ``loop`` is the real-time loop's ``ticks``,
    ``overruns`` and ``skipped_periods`` since start (``_core.svc_info``), left out when not given.
    ``lost_motion`` is ``{id, job_id, t}`` (t: Unix time it was loaded [s]) of a motion the previous process had
    under way when it ended, read from the service's motion file at start, or None. ``link`` is the service's link
    to the bus ``{on_loss, timeout_s, up, losses, last_loss}`` (left out when None)."""
    last_motion = None
    if last_motion_id and last_motion_outcome:
        last_motion = {
            "id": int(last_motion_id),
            "job_id": last_motion_job_id,
            "outcome": last_motion_outcome,
            "t": float(last_motion_t),
        }
    msg = {
        "schema": schema_name("state"),
        "robot_id": robot_id,
        "t": float(t),
        "wall_time": time.time() if wall_time is None else float(wall_time),
        "mode": mode,
        "valid_commands": list(valid_commands),
        "job": {
            "job_id": job_id,
            "motion_id": int(motion_id),
            "progress": min(max(float(progress), 0.0), 1.0),
            "segment": max(int(segment), 0),
        },
        "faults": names_from_bits(faults, FAULTS),
        "stop_reasons": names_from_bits(stop_reasons, STOP_REASONS),
        "uptime_s": float(uptime_s),
        "robot": {"name": robot_name, "m": len(t_min), "t_min": _floats(t_min), "t_max": _floats(t_max)},
        "zenoh": dict(zenoh),
        "last_motion": last_motion,
        "motion": (
            {"id": int(motion_path_id), "waypoints": [_floats(row) for row in motion_waypoints]}
            if motion_path_id and motion_waypoints
            else None
        ),
        "lost_motion": (
            {"id": int(lost_motion["id"]), "job_id": lost_motion.get("job_id"), "t": float(lost_motion["t"])}
            if lost_motion
            else None
        ),
        **({"link": _link_dict(link)} if link is not None else {}),
    }
    if loop is not None:
        msg["loop"] = {k: int(loop[k]) for k in ("ticks", "overruns", "skipped_periods")}
    return msg


def _link_dict(link: Mapping[str, Any]) -> dict:
    last = link.get("last_loss")
    return {
        "on_loss": str(link["on_loss"]),
        "timeout_s": float(link["timeout_s"]),
        "up": bool(link["up"]),
        "losses": int(link["losses"]),
        "last_loss": (
            {
                "wall_time": float(last["wall_time"]),
                "duration_s": None if last.get("duration_s") is None else float(last["duration_s"]),
                "action": str(last["action"]),
                "motion_id": int(last.get("motion_id") or 0),
                "job_id": last.get("job_id"),
            }
            if last
            else None
        ),
    }
