"""The drive's parameter dictionary: index, unit, range, default, access rule, refusals as SDO aborts.

Each parameter has one of three access rules (:class:`Access`): read-only, writable while the bridge is
off (any state without PWM: switch on disabled, ready to switch on, switched on, fault), or writable at
any time. A refused access raises :class:`ParamError` with the CiA 301 SDO abort code a CANopen server
would send; the DBC face maps it onto ``ParamResponse.Status`` (:data:`STATUS_OF_ABORT`).

Ranges are closed intervals, except where a limit must stay strictly below its trip: the current limit
below the over-current trip and the speed limit below the over-speed trip (checked against the trips in
force, which are read-only parameters).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from enum import Enum, IntEnum

from firmware_sim.errors import DriveError


class Access(Enum):
    """Access rule of a parameter."""

    READ_ONLY = "ro"
    BRIDGE_OFF = "rw, bridge off"
    ANY_TIME = "rw"


class SdoAbort(IntEnum):
    """CiA 301 SDO abort codes the parameter server gives."""

    COMMAND_SPECIFIER = 0x05040001
    """Client/server command specifier not valid or unknown (DBC face: Op not Read/Write)."""
    READ_ONLY = 0x06010002
    """Attempt to write a read-only object."""
    NO_OBJECT = 0x06020000
    """Object does not exist in the object dictionary."""
    VALUE_RANGE = 0x06090030
    """Invalid value for parameter (not finite, or not a whole number of slices)."""
    VALUE_TOO_HIGH = 0x06090031
    VALUE_TOO_LOW = 0x06090032
    DEVICE_STATE = 0x08000022
    """Data cannot be transferred or stored because of the present device state (bridge on)."""


class ParamStatus(IntEnum):
    """``ParamResponse.Status`` (value table in dbc/drive.dbc); :data:`STATUS_OF_ABORT` maps the SDO aborts."""

    OK = 0
    UNKNOWN_INDEX = 1
    READ_ONLY = 2
    OUT_OF_RANGE = 3
    WRONG_STATE = 4
    BAD_REQUEST = 5


STATUS_OF_ABORT: dict[SdoAbort, ParamStatus] = {
    SdoAbort.NO_OBJECT: ParamStatus.UNKNOWN_INDEX,
    SdoAbort.READ_ONLY: ParamStatus.READ_ONLY,
    SdoAbort.VALUE_RANGE: ParamStatus.OUT_OF_RANGE,
    SdoAbort.DEVICE_STATE: ParamStatus.WRONG_STATE,
    SdoAbort.COMMAND_SPECIFIER: ParamStatus.BAD_REQUEST,
    SdoAbort.VALUE_TOO_HIGH: ParamStatus.OUT_OF_RANGE,
    SdoAbort.VALUE_TOO_LOW: ParamStatus.OUT_OF_RANGE,
}


class ParamError(DriveError):
    """A refused parameter access; ``abort`` is the CiA 301 SDO abort code.

    Example scenarios:
    - writing the current limit while the bridge is on (``DEVICE_STATE``);
    - a current limit at or above the over-current trip (``VALUE_TOO_HIGH``).
    """

    def __init__(self, index: int, abort: SdoAbort, detail: str) -> None:
        super().__init__(f"parameter {index:#06x}: {detail} (SDO abort {int(abort):#010x})")
        self.index = index
        self.abort = abort


@dataclass(frozen=True, slots=True)
class ParamSpec:
    """One parameter. ``below`` names another parameter this one must stay strictly below."""

    index: int
    key: str
    unit: str
    access: Access = Access.READ_ONLY
    minimum: float = -math.inf
    maximum: float = math.inf
    below: str | None = None
    description: str = ""

    @property
    def writable(self) -> bool:
        return self.access is not Access.READ_ONLY


PARAMETERS: tuple[ParamSpec, ...] = (
    ParamSpec(0x0001, "current_limit_a", "A", Access.BRIDGE_OFF, 0.1, 1000.0, below="overcurrent_trip_a",
              description="q-axis current limit of the speed controller; strictly below the over-current trip"),
    ParamSpec(0x0002, "watchdog_timeout_ms", "ms", Access.BRIDGE_OFF, 10.0, 10_000.0,
              description="command watchdog: no Command/SpeedSetpoint for longer than this in operation "
                          "enabled → fault CommandTimeout"),
    ParamSpec(0x0003, "quick_stop_decel_rad_s2", "rad/s²", Access.ANY_TIME, 10.0, 100_000.0,
              description="deceleration of quick stop and fault reaction ramps"),
    ParamSpec(0x0004, "speed_limit_rad_s", "rad/s", Access.BRIDGE_OFF, 1.0, 1000.0, below="overspeed_trip_rad_s",
              description="maximum velocity: larger setpoints are limited to it (statusword bit 11)"),
    ParamSpec(0x0005, "profile_decel_rad_s2", "rad/s²", Access.ANY_TIME, 10.0, 100_000.0,
              description="deceleration of the halt ramp (controlword bit 8)"),
    ParamSpec(0x0006, "profile_accel_rad_s2", "rad/s²", Access.ANY_TIME, 10.0, 100_000.0,
              description="acceleration back to the setpoint when halt is released"),
    ParamSpec(0x0007, "quick_stop_dwell_ms", "ms", Access.BRIDGE_OFF, 0.0, 10_000.0,
              description="standstill held at the end of a quick stop or fault reaction before the "
                          "bridge opens"),
    ParamSpec(0x0008, "velocity_window_rad_s", "rad/s", Access.ANY_TIME, 0.0, 1000.0,
              description="target reached: |speed − target| within this window (standstill band for halt)"),
    ParamSpec(0x0010, "tick_hz", "Hz"),
    ParamSpec(0x0011, "speed_loop_divider", "ticks"),
    ParamSpec(0x0012, "v_dc_v", "V"),
    ParamSpec(0x0013, "node_id", ""),
    ParamSpec(0x0014, "overcurrent_trip_a", "A", description="phase-current magnitude that trips OverCurrent"),
    ParamSpec(0x0015, "overspeed_trip_rad_s", "rad/s", description="|speed| that trips OverSpeed"),
    ParamSpec(0x0016, "dc_link_max_v", "V", description="DC-link over-voltage trip"),
    ParamSpec(0x0017, "dc_link_min_v", "V", description="DC-link under-voltage trip"),
    ParamSpec(0x0018, "slice_ticks", "ticks", description="control ticks per slice (the supervision period)"),
    ParamSpec(0x0019, "rx_fifo_depth", "frames", description="depth of the receive FIFO"),
    ParamSpec(0x0020, "c1", "1/s"),
    ParamSpec(0x0021, "c2", ""),
    ParamSpec(0x0022, "c4", "1/s"),
    ParamSpec(0x0023, "c5", ""),
    ParamSpec(0x0024, "eps", "rad/s²", Access.BRIDGE_OFF, 0.0, 1e6),
    ParamSpec(0x0025, "mu", "s/rad", Access.BRIDGE_OFF, 1e-3, 1e4),
    ParamSpec(0x0030, "pi_kp", "A·s/rad"),
    ParamSpec(0x0031, "pi_ki", "A/rad"),
    ParamSpec(0x0040, "statusword", "", description="CiA 402 statusword (bits 0-6 state, 10, 11)"),
    ParamSpec(0x0041, "fault_code", "", description="latched fault (Heartbeat.FaultCode table)"),
    ParamSpec(0x0042, "error_register", "", description="CiA 301 error register of the latched fault"),
)
"""The core's parameters, by index. Faces add their own (e.g. telemetry periods) with
:meth:`ParamTable.add`."""


@dataclass(frozen=True, slots=True)
class _Bound:
    spec: ParamSpec
    read: Callable[[], float]
    write: Callable[[float], None] | None


class ParamTable:
    """Parameters bound to the values they read and write.

    ``bridge_on`` tells whether the bridge is switching now (for :attr:`Access.BRIDGE_OFF`).
    """

    def __init__(self, bridge_on: Callable[[], bool]) -> None:
        self._bridge_on = bridge_on
        self._entries: dict[int, _Bound] = {}
        self._by_key: dict[str, _Bound] = {}

    def add(self, spec: ParamSpec, read: Callable[[], float], write: Callable[[float], None] | None = None) -> None:
        """Bind ``spec``; ``write`` is required unless the parameter is read-only."""
        if spec.index in self._entries or spec.key in self._by_key:
            raise ValueError(f"parameter {spec.index:#06x} {spec.key} is defined twice")
        if spec.writable and write is None:
            raise ValueError(f"parameter {spec.key} is writable but has no writer")
        bound = _Bound(spec, read, write)
        self._entries[spec.index] = bound
        self._by_key[spec.key] = bound

    @property
    def specs(self) -> tuple[ParamSpec, ...]:
        """Every parameter, by index."""
        return tuple(self._entries[i].spec for i in sorted(self._entries))

    def spec(self, index: int) -> ParamSpec:
        """:raises ParamError: NO_OBJECT for an unknown index."""
        bound = self._entries.get(index)
        if bound is None:
            raise ParamError(index, SdoAbort.NO_OBJECT, "no such parameter")
        return bound.spec

    def read(self, index: int) -> float:
        """Value of parameter ``index`` in its unit. :raises ParamError: NO_OBJECT."""
        self.spec(index)
        return float(self._entries[index].read())

    def value(self, key: str) -> float:
        """Value of a parameter by key."""
        return float(self._by_key[key].read())

    def check_write(self, index: int, value: float) -> ParamSpec:
        """The spec of ``index`` if ``value`` may be written now; else :class:`ParamError`."""
        spec = self.spec(index)
        if not spec.writable:
            raise ParamError(index, SdoAbort.READ_ONLY, f"{spec.key} is read-only")
        if spec.access is Access.BRIDGE_OFF and self._bridge_on():
            raise ParamError(index, SdoAbort.DEVICE_STATE, f"{spec.key} can be written only with the bridge off")
        if not math.isfinite(value):
            raise ParamError(index, SdoAbort.VALUE_RANGE, f"{spec.key} = {value} is not a finite number")
        if value < spec.minimum:
            raise ParamError(index, SdoAbort.VALUE_TOO_LOW, f"{spec.key} = {value:g} is below {spec.minimum:g}")
        if value > spec.maximum:
            raise ParamError(index, SdoAbort.VALUE_TOO_HIGH, f"{spec.key} = {value:g} is above {spec.maximum:g}")
        if spec.below is not None and not value < self.value(spec.below):
            raise ParamError(index, SdoAbort.VALUE_TOO_HIGH,
                             f"{spec.key} = {value:g} must stay below {spec.below} = {self.value(spec.below):g}")
        return spec

    def write(self, index: int, value: float) -> float:
        """Write ``value`` (after :meth:`check_write`); returns the value read back."""
        self.check_write(index, value)
        writer = self._entries[index].write
        assert writer is not None
        writer(float(value))
        return self.read(index)
