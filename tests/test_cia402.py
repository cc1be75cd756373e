"""CiA 402 state machine: every transition of the table, and what must not change state."""

import pytest

from firmware_sim.can_node.cia402 import STATUSWORD, Controlword, State, next_state

S, C = State, Controlword


@pytest.mark.parametrize("state, cw, expected", [
    (S.SWITCH_ON_DISABLED, C.SHUTDOWN, S.READY_TO_SWITCH_ON),
    (S.READY_TO_SWITCH_ON, C.SWITCH_ON, S.SWITCHED_ON),
    (S.SWITCHED_ON, C.ENABLE_OPERATION, S.OPERATION_ENABLED),
    (S.OPERATION_ENABLED, C.SWITCH_ON, S.SWITCHED_ON),          # disable operation
    (S.OPERATION_ENABLED, C.SHUTDOWN, S.READY_TO_SWITCH_ON),
    (S.SWITCHED_ON, C.SHUTDOWN, S.READY_TO_SWITCH_ON),
    (S.OPERATION_ENABLED, C.DISABLE_VOLTAGE, S.SWITCH_ON_DISABLED),
    (S.SWITCHED_ON, C.DISABLE_VOLTAGE, S.SWITCH_ON_DISABLED),
    (S.READY_TO_SWITCH_ON, C.DISABLE_VOLTAGE, S.SWITCH_ON_DISABLED),
    (S.OPERATION_ENABLED, C.QUICK_STOP, S.QUICK_STOP_ACTIVE),
    (S.SWITCHED_ON, C.QUICK_STOP, S.SWITCH_ON_DISABLED),
    (S.READY_TO_SWITCH_ON, C.QUICK_STOP, S.SWITCH_ON_DISABLED),
    (S.QUICK_STOP_ACTIVE, C.ENABLE_OPERATION, S.OPERATION_ENABLED),
    (S.QUICK_STOP_ACTIVE, C.DISABLE_VOLTAGE, S.SWITCH_ON_DISABLED),
    (S.QUICK_STOP_ACTIVE, C.QUICK_STOP, S.QUICK_STOP_ACTIVE),
])
def test_transition(state, cw, expected):
    assert next_state(state, cw, 0) == expected


@pytest.mark.parametrize("state, cw", [
    (S.SWITCH_ON_DISABLED, C.SWITCH_ON),           # must pass through ready to switch on
    (S.SWITCH_ON_DISABLED, C.ENABLE_OPERATION),
    (S.READY_TO_SWITCH_ON, C.ENABLE_OPERATION),
    (S.FAULT, C.ENABLE_OPERATION),
    (S.FAULT, C.SHUTDOWN),
    (S.FAULT_REACTION_ACTIVE, C.FAULT_RESET),
    (S.OPERATION_ENABLED, C.FAULT_RESET),
])
def test_commands_that_do_not_apply_leave_the_state(state, cw):
    assert next_state(state, cw, 0) == state


def test_fault_reset_needs_a_rising_edge():
    assert next_state(S.FAULT, C.FAULT_RESET, 0x00) == S.SWITCH_ON_DISABLED
    assert next_state(S.FAULT, C.FAULT_RESET, 0x80) == S.FAULT


def test_statusword_matches_cia402_masks():
    masks = {S.SWITCH_ON_DISABLED: (0x4F, 0x40), S.READY_TO_SWITCH_ON: (0x6F, 0x21), S.SWITCHED_ON: (0x6F, 0x23),
             S.OPERATION_ENABLED: (0x6F, 0x27), S.QUICK_STOP_ACTIVE: (0x6F, 0x07),
             S.FAULT_REACTION_ACTIVE: (0x4F, 0x0F), S.FAULT: (0x4F, 0x08)}
    for state, (mask, value) in masks.items():
        assert STATUSWORD[state] & mask == value, state
