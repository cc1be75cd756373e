"""The CiA 402 and manufacturer objects of the EDS, bound to the drive core.

Units (the EDS's ``Unit``/``Factor`` keys say the same): velocity 0.001 rad/s (mechanical; 0x60A9 =
0xFD100300, "milli radian per second"), acceleration 0.001 rad/s², position 0.001 rad, torque in per
mille of the rated torque 0x6076 (mN·m), current in per mille of the rated current 0x6075 (mA). The
rated current is the drive's configured current limit at power-on; the rated torque is K_t times it.

Objects that are parameters of the core are read from and written to the core
(:meth:`DriveCore.write_param`), so its access rules (read-only, bridge off, any time), ranges and
refusals hold here too; a refusal becomes the SDO abort code the core names.
"""

from __future__ import annotations

from dataclasses import dataclass

from firmware_sim.canopen_face import objects as ob
from firmware_sim.canopen_face.objects import SdoAbortError

VELOCITY_FACTOR = 1e-3
"""rad/s per velocity unit (0x606C, 0x60FF, ...)."""
ACCEL_FACTOR = 1e-3
"""rad/s² per acceleration unit (0x6083, 0x6084, 0x6085)."""
POSITION_FACTOR = 1e-3
"""rad per position unit (0x6064)."""

CORE_PARAM_OBJECTS: dict[int, tuple[int, float]] = {
    0x6083: (0x0006, ACCEL_FACTOR),    # profile acceleration
    0x6084: (0x0005, ACCEL_FACTOR),    # profile deceleration
    0x6085: (0x0003, ACCEL_FACTOR),    # quick stop deceleration
    0x607F: (0x0004, VELOCITY_FACTOR),  # max profile velocity = the core's speed limit
    0x606D: (0x0008, VELOCITY_FACTOR),  # velocity window (target reached)
}
"""CiA 402 object → (core parameter index, SI units per object unit)."""

TELEMETRY_OBJECTS: dict[int, tuple[str, float]] = {
    0x2020: ("omega_ref", 1e-3), 0x2021: ("i_q", 0.01), 0x2022: ("i_q_ref", 0.01), 0x2023: ("i_d", 0.01),
    0x2024: ("torque", 0.005), 0x2025: ("v_d", 0.02), 0x2026: ("v_q", 0.02),
}
"""Telemetry objects with the DBC face's resolution: object → (firmware field, SI units per unit)."""

CORE_PARAM_BASE = 0x2100
"""Manufacturer objects 0x2100 + i: core parameter i (REAL32, SI units as the core's table)."""

PARAM_CURRENT_LIMIT = 0x0001


def to_units(value_si: float, factor: float) -> int:
    """SI value → integer object units (rounded to nearest)."""
    return int(round(value_si / factor))


@dataclass(frozen=True, slots=True)
class Rated:
    """Rated current (A) and torque (N·m) the per-mille objects refer to."""

    current_a: float
    torque_nm: float

    def current_per_mille(self, amps: float) -> int:
        return int(round(amps / self.current_a * 1000.0))

    def torque_per_mille(self, torque_nm: float) -> int:
        return int(round(torque_nm / self.torque_nm * 1000.0))


def core_abort(exc: Exception) -> SdoAbortError:
    """The SDO abort for a core ``ParamError`` (its ``abort`` code), or a general error."""
    code = int(getattr(exc, "abort", ob.GENERAL_ERROR))
    return SdoAbortError(code, str(exc))
