"""Faults of the drive: codes, CiA 301 emergency error codes and error-register bits, reactions.

The fault codes are those of the firmware (:mod:`firmware_sim.mcu.layout`) plus the ones only the core
raises (``FAULT_INTERNAL_ERROR``). Each fault has one emergency error code (CiA 301 / CiA 402 table) and
an error register (CiA 301 object 0x1001): bit 0 generic is set with every fault, plus the bit of its
class. The reset emergency ("error reset or no error") carries code 0x0000 and register 0x00.
"""

from __future__ import annotations

from dataclasses import dataclass

from firmware_sim.mcu import layout

ERR_GENERIC = 0x01
ERR_CURRENT = 0x02
ERR_VOLTAGE = 0x04
ERR_TEMPERATURE = 0x08
ERR_COMMUNICATION = 0x10
ERR_DEVICE_PROFILE = 0x20
ERR_MANUFACTURER = 0x80
"""CiA 301 error register (0x1001) bits; bit 6 is reserved."""

FAULT_INTERNAL_ERROR = 8
"""An exception in a frame handler or in the slice code: the core faults instead of dying."""


class Reaction:
    """What the drive does on entering FAULT_REACTION_ACTIVE (CiA 402 fault reaction option code 0x605E)."""

    QUICK_STOP_RAMP = 2
    """Slow down on the quick-stop ramp, hold standstill for the dwell, then open the bridge."""
    BRIDGE_OFF = 0
    """Open the bridge at once (the motor coasts): used when the firmware has already disabled PWM."""


@dataclass(frozen=True, slots=True)
class FaultInfo:
    """One fault: its name (DBC value table), emergency code and error register."""

    code: int
    name: str
    emergency_code: int
    error_register: int


FAULTS: dict[int, FaultInfo] = {f.code: f for f in (
    FaultInfo(layout.FAULT_OVER_CURRENT, "OverCurrent", 0x2310, ERR_GENERIC | ERR_CURRENT),
    FaultInfo(layout.FAULT_OVER_SPEED, "OverSpeed", 0x8400, ERR_GENERIC | ERR_DEVICE_PROFILE),
    FaultInfo(layout.FAULT_DC_LINK_OVER_VOLTAGE, "DcLinkOverVoltage", 0x3210, ERR_GENERIC | ERR_VOLTAGE),
    FaultInfo(layout.FAULT_DC_LINK_UNDER_VOLTAGE, "DcLinkUnderVoltage", 0x3220, ERR_GENERIC | ERR_VOLTAGE),
    FaultInfo(layout.FAULT_COMMAND_TIMEOUT, "CommandTimeout", 0x8130, ERR_GENERIC | ERR_COMMUNICATION),
    FaultInfo(layout.FAULT_INTERNAL_OVERRUN, "InternalOverrun", 0x6100, ERR_GENERIC | ERR_MANUFACTURER),
    FaultInfo(layout.FAULT_PLANT_DIVERGED, "PlantDiverged", 0xFF01, ERR_GENERIC | ERR_MANUFACTURER),
    FaultInfo(FAULT_INTERNAL_ERROR, "InternalError", 0x6000, ERR_GENERIC | ERR_MANUFACTURER),
)}
"""Every fault by code."""

FAULT_NAMES: tuple[str, ...] = ("None", *(FAULTS[c].name for c in sorted(FAULTS)))
"""Names by fault code (index 0 is no fault)."""


def emergency_fields(code: int) -> tuple[int, int]:
    """(emergency error code, error register) for fault ``code``; (0, 0) for the reset (code 0)."""
    info = FAULTS.get(code)
    if info is None:
        return (0, 0) if code == layout.FAULT_NONE else (0x1000, ERR_GENERIC)  # 0x1000: generic error
    return info.emergency_code, info.error_register
