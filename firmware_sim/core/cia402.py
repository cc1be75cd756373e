"""CiA 402-style device state machine of the drive (pure: state + controlword → next state).

States and transitions follow CiA 402 (profile velocity mode); the state numbers are those of the
``State`` value table in dbc/drive.dbc. Controlword commands (bit pattern, mask):

==================  ======  ======  ===============================================
command             value   mask    effect
==================  ======  ======  ===============================================
shutdown            0x06    0x87    switch on disabled / switched on / op. enabled → ready
switch on           0x07    0x8F    ready to switch on → switched on
disable operation   0x07    0x8F    operation enabled → switched on
enable operation    0x0F    0x8F    switched on → operation enabled
disable voltage     0x00    0x82    any powered state → switch on disabled
quick stop          0x02    0x86    operation enabled → quick stop active; ready/on → disabled
fault reset         bit 7 rising edge: fault → switch on disabled
halt                bit 8   0x100   operation enabled: decelerate to 0 and hold (state unchanged)
==================  ======  ======  ===============================================

The statusword (:func:`statusword`) has the CiA 402 state bits 0-6 of :data:`STATUSWORD`, bit 10
"target reached" and bit 11 "internal limit active".
"""

from __future__ import annotations

from enum import IntEnum


class State(IntEnum):
    """Drive states (values as in the DBC's ``State`` table)."""

    NOT_READY_TO_SWITCH_ON = 0
    SWITCH_ON_DISABLED = 1
    READY_TO_SWITCH_ON = 2
    SWITCHED_ON = 3
    OPERATION_ENABLED = 4
    QUICK_STOP_ACTIVE = 5
    FAULT_REACTION_ACTIVE = 6
    FAULT = 7


class Controlword(IntEnum):
    """The usual controlword values a host sends."""

    DISABLE_VOLTAGE = 0x00
    QUICK_STOP = 0x02
    SHUTDOWN = 0x06
    SWITCH_ON = 0x07
    ENABLE_OPERATION = 0x0F
    FAULT_RESET = 0x80
    HALT = 0x100
    """Bit 8, combined with ENABLE_OPERATION (0x10F): halt in operation enabled."""


STATUSWORD = {
    State.NOT_READY_TO_SWITCH_ON: 0x00, State.SWITCH_ON_DISABLED: 0x40, State.READY_TO_SWITCH_ON: 0x21,
    State.SWITCHED_ON: 0x23, State.OPERATION_ENABLED: 0x27, State.QUICK_STOP_ACTIVE: 0x07,
    State.FAULT_REACTION_ACTIVE: 0x0F, State.FAULT: 0x08,
}
"""CiA 402 statusword bits 0-6 for each state."""

SW_TARGET_REACHED = 1 << 10
"""Statusword bit 10: the velocity is within the window of the target (with halt: at standstill)."""
SW_INTERNAL_LIMIT = 1 << 11
"""Statusword bit 11: a setpoint was limited to the maximum velocity."""
HALT_BIT = 0x100
"""Controlword bit 8."""


def statusword(state: State, *, target_reached: bool = False, internal_limit: bool = False) -> int:
    """The CiA 402 statusword: state bits 0-6, bit 10 target reached, bit 11 internal limit active."""
    return STATUSWORD[state] | (SW_TARGET_REACHED if target_reached else 0) | (
        SW_INTERNAL_LIMIT if internal_limit else 0)


def is_safer_command(controlword: int) -> bool:
    """Whether ``controlword`` asks for a state with less power: disable voltage, quick stop or shutdown.

    Such commands are applied fail-safe even from a frame whose E2E counter is not in sequence.
    """
    if controlword & 0x80:
        return False
    return (_is(controlword, 0x00, 0x02) or _is(controlword, 0x02, 0x06)
            or _is(controlword, 0x06, 0x07))


POWERED = frozenset({State.OPERATION_ENABLED, State.QUICK_STOP_ACTIVE, State.FAULT_REACTION_ACTIVE})
"""States in which the bridge switches (the motor is under control)."""


def _is(cw: int, value: int, mask: int) -> bool:
    return (cw & mask) == value


def next_state(state: State, controlword: int, previous_controlword: int) -> State:
    """State after receiving ``controlword`` (the previous one is needed for the fault-reset edge).

    Faults are not handled here: the node moves to FAULT_REACTION_ACTIVE on a fault itself.
    Unknown or inapplicable commands leave the state unchanged.
    """
    if state == State.FAULT:
        rising_reset = bool(controlword & 0x80) and not previous_controlword & 0x80
        return State.SWITCH_ON_DISABLED if rising_reset else state
    if state in (State.FAULT_REACTION_ACTIVE, State.NOT_READY_TO_SWITCH_ON):
        return state
    if controlword & 0x80:  # fault reset bit outside FAULT: no state change
        return state
    if _is(controlword, 0x00, 0x02):  # disable voltage (bit 1 clear)
        return State.SWITCH_ON_DISABLED
    if _is(controlword, 0x02, 0x06):  # quick stop (bit 1 set, bit 2 clear)
        if state == State.OPERATION_ENABLED:
            return State.QUICK_STOP_ACTIVE
        return State.SWITCH_ON_DISABLED if state != State.QUICK_STOP_ACTIVE else state
    if state == State.QUICK_STOP_ACTIVE:
        return State.OPERATION_ENABLED if _is(controlword, 0x0F, 0x0F) else state
    if _is(controlword, 0x06, 0x07):  # shutdown
        return State.READY_TO_SWITCH_ON
    if _is(controlword, 0x07, 0x0F):  # switch on / disable operation
        if state in (State.READY_TO_SWITCH_ON, State.OPERATION_ENABLED):
            return State.SWITCHED_ON
        return state
    if _is(controlword, 0x0F, 0x0F):  # enable operation
        if state == State.SWITCHED_ON:
            return State.OPERATION_ENABLED
        return state
    return state
