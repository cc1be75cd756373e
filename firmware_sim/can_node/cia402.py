"""The CiA 402 state machine lives in the drive core (:mod:`firmware_sim.core.cia402`); re-exported here
for code written against the DBC face."""

from firmware_sim.core.cia402 import (
    POWERED,
    STATUSWORD,
    Controlword,
    State,
    is_safer_command,
    next_state,
    statusword,
)

__all__ = ["POWERED", "STATUSWORD", "Controlword", "State", "is_safer_command", "next_state", "statusword"]
