"""The drive's parameter dictionary, read and written over CAN by index (like a CANopen SDO).

Each entry names a value, its unit, whether it can be written, in which range, and in which states.
The node answers every request with ``ParamResponse``: the value, or a coded refusal.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum


class ParamStatus(IntEnum):
    """``ParamResponse.Status`` (value table in dbc/drive.dbc)."""

    OK = 0
    UNKNOWN_INDEX = 1
    READ_ONLY = 2
    OUT_OF_RANGE = 3
    WRONG_STATE = 4
    BAD_REQUEST = 5


@dataclass(frozen=True, slots=True)
class ParamSpec:
    """One parameter: ``key`` names what the node reads/writes; range and writability checked here."""

    index: int
    key: str
    unit: str
    writable: bool = False
    minimum: float = float("-inf")
    maximum: float = float("inf")
    only_when_disabled: bool = False


PARAMETERS: tuple[ParamSpec, ...] = (
    ParamSpec(0x0001, "current_limit_a", "A", writable=True, minimum=0.1, maximum=60.0),
    ParamSpec(0x0002, "watchdog_timeout_ms", "ms", writable=True, minimum=10.0, maximum=10_000.0),
    ParamSpec(0x0003, "quick_stop_decel_rad_s2", "rad/s²", writable=True, minimum=10.0, maximum=100_000.0),
    ParamSpec(0x0004, "speed_limit_rad_s", "rad/s", writable=True, minimum=1.0, maximum=1000.0),
    ParamSpec(0x0010, "tick_hz", "Hz"),
    ParamSpec(0x0011, "speed_loop_divider", "ticks"),
    ParamSpec(0x0012, "v_dc_v", "V"),
    ParamSpec(0x0013, "node_id", ""),
    ParamSpec(0x0020, "c1", "1/s"),
    ParamSpec(0x0021, "c2", ""),
    ParamSpec(0x0022, "c4", "1/s"),
    ParamSpec(0x0023, "c5", ""),
    ParamSpec(0x0024, "eps", "rad/s²", writable=True, minimum=0.0, maximum=1e6, only_when_disabled=True),
    ParamSpec(0x0025, "mu", "s/rad", writable=True, minimum=1e-3, maximum=1e4, only_when_disabled=True),
    ParamSpec(0x0030, "pi_kp", "A·s/rad"),
    ParamSpec(0x0031, "pi_ki", "A/rad"),
)
"""The dictionary, by index."""

BY_INDEX = {p.index: p for p in PARAMETERS}


def check_write(spec: ParamSpec, value: float, disabled: bool) -> ParamStatus:
    """Whether ``value`` may be written to ``spec`` now (``disabled``: the bridge is off)."""
    if not spec.writable:
        return ParamStatus.READ_ONLY
    if spec.only_when_disabled and not disabled:
        return ParamStatus.WRONG_STATE
    if not (spec.minimum <= value <= spec.maximum):
        return ParamStatus.OUT_OF_RANGE
    return ParamStatus.OK
