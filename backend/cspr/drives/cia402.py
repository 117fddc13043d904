"""The CiA 402 drive state machine as data, shared by the bridge (:mod:`cspr.drives.bridge`) and the simulated
drive (:mod:`cspr.drives.simdrive`).

CiA 402 (IEC 61800-7-201) "power drive system" state machine: the master writes a controlword (0x6040) and reads a
statusword (0x6041). Three tables say everything:

- :data:`STATUSWORD_PATTERNS`: statusword (mask, value) -> state (the bridge decodes the drive's state);
- :data:`COMMAND_PATTERNS`: controlword (mask, value) -> command (the drive decodes the master's command);
- :data:`TRANSITIONS`: (state, command) -> (next state, transition number of the standard).

The walk toward a wanted state (:func:`controlword_toward`) is a fourth table: :data:`WALK`.
"""

from __future__ import annotations

import enum

__all__ = [
    "COMMAND_PATTERNS",
    "CONTROLWORD",
    "STATUSWORD_PATTERNS",
    "SW_FAULT",
    "SW_QUICK_STOP",
    "SW_REMOTE",
    "SW_TARGET_REACHED",
    "SW_VOLTAGE_ENABLED",
    "SW_WARNING",
    "TRANSITIONS",
    "WALK",
    "Command",
    "Mode",
    "State",
    "controlword_toward",
    "decode_command",
    "decode_statusword",
    "next_state",
    "statusword_of",
]


class State(enum.Enum):
    """The eight states of the CiA 402 power state machine."""

    NOT_READY_TO_SWITCH_ON = "not ready to switch on"
    SWITCH_ON_DISABLED = "switch on disabled"
    READY_TO_SWITCH_ON = "ready to switch on"
    SWITCHED_ON = "switched on"
    OPERATION_ENABLED = "operation enabled"
    QUICK_STOP_ACTIVE = "quick stop active"
    FAULT_REACTION_ACTIVE = "fault reaction active"
    FAULT = "fault"


class Command(enum.Enum):
    """Device control commands carried by controlword bits 0-3 and 7."""

    SHUTDOWN = "shutdown"
    SWITCH_ON = "switch on"
    ENABLE_OPERATION = "enable operation"  # also "switch on + enable operation" (0x000F)
    DISABLE_VOLTAGE = "disable voltage"
    QUICK_STOP = "quick stop"
    DISABLE_OPERATION = "disable operation"  # same bits as SWITCH_ON; meaning depends on the state
    FAULT_RESET = "fault reset"  # rising edge of bit 7


class Mode(enum.IntEnum):
    """Modes of operation (0x6060 / 0x6061) that cspr uses."""

    CYCLIC_SYNC_POSITION = 8  # CSP: target position 0x607A each cycle (the documented alternative)
    CYCLIC_SYNC_TORQUE = 10  # CST: target torque 0x6071 each cycle (what the cspr controller commands)


#: The controlword each command is sent as (bits 0 switch on, 1 enable voltage, 2 quick stop (active low),
#: 3 enable operation, 7 fault reset).
CONTROLWORD: dict[Command, int] = {
    Command.SHUTDOWN: 0x0006,
    Command.SWITCH_ON: 0x0007,
    Command.ENABLE_OPERATION: 0x000F,
    Command.DISABLE_VOLTAGE: 0x0000,
    Command.QUICK_STOP: 0x0002,
    Command.DISABLE_OPERATION: 0x0007,
    Command.FAULT_RESET: 0x0080,
}

#: Controlword (mask, value) -> command, first match wins (bit 7 is handled as an edge by the drive).
COMMAND_PATTERNS: tuple[tuple[int, int, Command], ...] = (
    (0x0082, 0x0000, Command.DISABLE_VOLTAGE),  # bit 1 = 0
    (0x0086, 0x0002, Command.QUICK_STOP),  # bit 1 = 1, bit 2 = 0
    (0x0087, 0x0006, Command.SHUTDOWN),  # 0bx110
    (0x008F, 0x0007, Command.SWITCH_ON),  # 0b0111 (DISABLE_OPERATION in operation enabled)
    (0x008F, 0x000F, Command.ENABLE_OPERATION),  # 0b1111
)

#: Statusword (mask, value) -> state (bits 0 ready to switch on, 1 switched on, 2 operation enabled, 3 fault,
#: 5 quick stop (active low), 6 switch on disabled).
STATUSWORD_PATTERNS: tuple[tuple[int, int, State], ...] = (
    (0x004F, 0x0000, State.NOT_READY_TO_SWITCH_ON),
    (0x004F, 0x0040, State.SWITCH_ON_DISABLED),
    (0x006F, 0x0021, State.READY_TO_SWITCH_ON),
    (0x006F, 0x0023, State.SWITCHED_ON),
    (0x006F, 0x0027, State.OPERATION_ENABLED),
    (0x006F, 0x0007, State.QUICK_STOP_ACTIVE),
    (0x004F, 0x000F, State.FAULT_REACTION_ACTIVE),
    (0x004F, 0x0008, State.FAULT),
)

#: Statusword bits besides the state bits.
SW_VOLTAGE_ENABLED = 0x0010  # bit 4: high voltage applied
SW_QUICK_STOP = 0x0020  # bit 5: quick stop NOT active (active low)
SW_FAULT = 0x0008  # bit 3
SW_WARNING = 0x0080  # bit 7
SW_REMOTE = 0x0200  # bit 9: the drive follows the controlword
SW_TARGET_REACHED = 0x0400  # bit 10

#: The statusword state bits a drive reports in each state (plus SW_REMOTE and SW_VOLTAGE_ENABLED as applicable).
_STATE_BITS: dict[State, int] = {
    State.NOT_READY_TO_SWITCH_ON: 0x0000,
    State.SWITCH_ON_DISABLED: 0x0040,
    State.READY_TO_SWITCH_ON: 0x0021,
    State.SWITCHED_ON: 0x0023,
    State.OPERATION_ENABLED: 0x0027,
    State.QUICK_STOP_ACTIVE: 0x0007,
    State.FAULT_REACTION_ACTIVE: 0x000F,
    State.FAULT: 0x0008,
}

#: (state, command) -> (next state, transition number in CiA 402). Pairs not listed leave the state unchanged.
#: Transitions 0, 1 (power-up), 13 (fault detected) and 14 (fault reaction done) are internal to the drive.
TRANSITIONS: dict[tuple[State, Command], tuple[State, int]] = {
    (State.SWITCH_ON_DISABLED, Command.SHUTDOWN): (State.READY_TO_SWITCH_ON, 2),
    (State.READY_TO_SWITCH_ON, Command.SWITCH_ON): (State.SWITCHED_ON, 3),
    (State.SWITCHED_ON, Command.ENABLE_OPERATION): (State.OPERATION_ENABLED, 4),
    (State.OPERATION_ENABLED, Command.SWITCH_ON): (State.SWITCHED_ON, 5),  # disable operation
    (State.SWITCHED_ON, Command.SHUTDOWN): (State.READY_TO_SWITCH_ON, 6),
    (State.READY_TO_SWITCH_ON, Command.DISABLE_VOLTAGE): (State.SWITCH_ON_DISABLED, 7),
    (State.READY_TO_SWITCH_ON, Command.QUICK_STOP): (State.SWITCH_ON_DISABLED, 7),
    (State.OPERATION_ENABLED, Command.SHUTDOWN): (State.READY_TO_SWITCH_ON, 8),
    (State.OPERATION_ENABLED, Command.DISABLE_VOLTAGE): (State.SWITCH_ON_DISABLED, 9),
    (State.SWITCHED_ON, Command.DISABLE_VOLTAGE): (State.SWITCH_ON_DISABLED, 10),
    (State.SWITCHED_ON, Command.QUICK_STOP): (State.SWITCH_ON_DISABLED, 10),
    (State.OPERATION_ENABLED, Command.QUICK_STOP): (State.QUICK_STOP_ACTIVE, 11),
    (State.QUICK_STOP_ACTIVE, Command.DISABLE_VOLTAGE): (State.SWITCH_ON_DISABLED, 12),
    (State.QUICK_STOP_ACTIVE, Command.ENABLE_OPERATION): (State.OPERATION_ENABLED, 16),
    (State.FAULT, Command.FAULT_RESET): (State.SWITCH_ON_DISABLED, 15),
}

#: The command that moves a drive one step toward a wanted state: WALK[(wanted, current)].
#: Wanted states are the three the bridge asks for: OPERATION_ENABLED (active), SWITCH_ON_DISABLED (configured:
#: power stage off, brake applied) and QUICK_STOP_ACTIVE (stop). A drive in FAULT is never reset by the walk:
#: a fault reset is an operator's decision (:meth:`cspr.drives.bridge.DriveBridge.reset_fault`).
WALK: dict[tuple[State, State], Command] = {
    (State.OPERATION_ENABLED, State.SWITCH_ON_DISABLED): Command.SHUTDOWN,
    (State.OPERATION_ENABLED, State.READY_TO_SWITCH_ON): Command.SWITCH_ON,
    (State.OPERATION_ENABLED, State.SWITCHED_ON): Command.ENABLE_OPERATION,
    (State.OPERATION_ENABLED, State.OPERATION_ENABLED): Command.ENABLE_OPERATION,
    (State.OPERATION_ENABLED, State.QUICK_STOP_ACTIVE): Command.DISABLE_VOLTAGE,
    (State.QUICK_STOP_ACTIVE, State.OPERATION_ENABLED): Command.QUICK_STOP,
    (State.QUICK_STOP_ACTIVE, State.QUICK_STOP_ACTIVE): Command.QUICK_STOP,
}


def decode_statusword(statusword: int) -> State:
    """The state a statusword reports (every 16-bit value matches one pattern or is NOT_READY_TO_SWITCH_ON)."""
    for mask, value, state in STATUSWORD_PATTERNS:
        if statusword & mask == value:
            return state
    return State.NOT_READY_TO_SWITCH_ON  # e.g. 0x0001: not a defined state; treat as not ready


def statusword_of(state: State, *, remote: bool = True, voltage: bool = True, warning: bool = False) -> int:
    """The statusword a drive in ``state`` reports (what the simulated drive sends)."""
    sw = _STATE_BITS[state]  # READY / SWITCHED_ON / OPERATION_ENABLED patterns include bit 5 already
    if state is State.SWITCH_ON_DISABLED:
        sw |= SW_QUICK_STOP
    if voltage and state is not State.NOT_READY_TO_SWITCH_ON:
        sw |= SW_VOLTAGE_ENABLED
    if remote:
        sw |= SW_REMOTE
    if warning:
        sw |= SW_WARNING
    return sw


def decode_command(controlword: int) -> Command | None:
    """The command bits 0-3 of a controlword carry (None: no defined command, e.g. 0x0001)."""
    for mask, value, command in COMMAND_PATTERNS:
        if controlword & mask & 0x000F == value:
            return command
    return None


def next_state(state: State, controlword: int, previous_controlword: int) -> tuple[State, int | None]:
    """The drive side: the state after receiving ``controlword`` in ``state``, and the CiA 402 transition number
    taken (None: no transition). A fault reset is the rising edge of bit 7; while bit 7 is high no other command
    is evaluated (CiA 402)."""
    if controlword & 0x0080:
        if not previous_controlword & 0x0080 and (state, Command.FAULT_RESET) in TRANSITIONS:
            return TRANSITIONS[(state, Command.FAULT_RESET)]
        return state, None
    command = decode_command(controlword)
    if command is None:
        return state, None
    return TRANSITIONS.get((state, command), (state, None))


def controlword_toward(wanted: State, current: State) -> int:
    """The master side: the controlword that moves a drive one step from ``current`` toward ``wanted``.

    Wanted SWITCH_ON_DISABLED (and anything not in :data:`WALK`) sends "disable voltage" (0x0000): the power stage
    stays off. A drive in FAULT gets 0x0000 too: it stays in FAULT until an explicit fault reset.
    """
    command = WALK.get((wanted, current), Command.DISABLE_VOLTAGE)
    return CONTROLWORD[command]
