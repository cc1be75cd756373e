"""The protocol-agnostic drive core (see the package docstring for the API)."""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from firmware_sim.config import CONTROLLER_NAMES
from firmware_sim.core.bench import Bench
from firmware_sim.core.cia402 import HALT_BIT, POWERED, State, next_state, statusword
from firmware_sim.core.counters import Counters
from firmware_sim.core.faults import FAULT_INTERNAL_ERROR, emergency_fields
from firmware_sim.core.params import PARAMETERS, ParamSpec, ParamTable
from firmware_sim.core.reference import ReferenceGenerator
from firmware_sim.core.watchdog import FEED_CONTROLWORD, FEED_TORQUE_TARGET, FEED_VELOCITY_TARGET, Watchdog
from firmware_sim.drive import Drive
from firmware_sim.errors import ConfigError, SimulationDivergedError
from firmware_sim.mcu import layout

RX_FIFO_DEPTH = 32
"""Default depth of the receive FIFO (frames), as a CAN controller's RX FIFO (e.g. an M_CAN FIFO 0 of 32)."""


@dataclass(frozen=True, slots=True)
class CoreCfg:
    """Settings of the drive core (drive-time units as named).

    ``slice_ticks`` 0 means 1 ms of ticks (tick_hz / 1000).
    """

    slice_ticks: int = 0
    watchdog_timeout_s: float = 0.1
    quick_stop_decel_rad_s2: float = 2000.0
    profile_decel_rad_s2: float = 2000.0
    profile_accel_rad_s2: float = 2000.0
    quick_stop_dwell_s: float = 0.05
    stop_speed_rad_s: float = 1.0
    """Standstill band: after the dwell the bridge opens only once |speed| is below this."""
    speed_limit_rad_s: float = 400.0
    velocity_window_rad_s: float = 1.0
    landing_s: float = 0.020
    """Halt, quick-stop and fault-reaction ramps end with the deceleration falling to 0 over this time
    (constant jerk), so the speed comes to rest without crossing zero."""
    rx_fifo_depth: int = RX_FIFO_DEPTH

    def __post_init__(self) -> None:
        if self.slice_ticks < 0:
            raise ConfigError(f"slice_ticks must be >= 0 (0 = 1 ms), got {self.slice_ticks}")
        if not self.watchdog_timeout_s > 0:
            raise ConfigError(f"watchdog timeout must be > 0 s, got {self.watchdog_timeout_s}")
        if self.rx_fifo_depth < 1:
            raise ConfigError(f"rx_fifo_depth must be >= 1, got {self.rx_fifo_depth}")
        if self.quick_stop_dwell_s < 0:
            raise ConfigError(f"quick_stop_dwell_s must be >= 0, got {self.quick_stop_dwell_s}")


@dataclass(frozen=True, slots=True)
class StateChanged:
    """The device state changed (faces report it at once: DBC Heartbeat, CANopen statusword TPDO)."""

    previous: State
    state: State


@dataclass(frozen=True, slots=True)
class Emergency:
    """An emergency to send: a fault latched, or (code 0, register 0) its reset.

    ``time_us`` is the drive time at which the fault was latched (or reset).
    """

    error_code: int
    error_register: int
    fault_code: int
    time_us: int


@dataclass(frozen=True, slots=True)
class LimitChanged:
    """Statusword bit 11 "internal limit active" changed."""

    active: bool


Event = StateChanged | Emergency | LimitChanged


@dataclass(frozen=True, slots=True)
class Telemetry:
    """One snapshot of what the drive reports (SI units, mechanical speeds)."""

    time_us: int
    ticks: int
    state: State
    statusword: int
    fault_code: int
    controller: int
    speed: float
    speed_ref: float
    i_q: float
    i_q_ref: float
    i_d: float
    torque: float
    v_d: float
    v_q: float
    v_dc: float


class DriveCore:
    """One drive: state machine, reference, watchdog, protections, parameters, counters, slice runner.

    Parameters
    ----------
    drive : Drive
        The emulated firmware and plant; the core enables it only in the CiA 402 powered states.
    cfg : CoreCfg
        Settings.
    clock : callable
        Wall clock (s) for the MCU load figures.
    node_id : int
        Read back by parameter 0x0013 (0 when the face has no node id).
    """

    def __init__(self, drive: Drive, cfg: CoreCfg | None = None, clock: Callable[[], float] = time.perf_counter,
                 node_id: int = 0) -> None:
        cfg = cfg or CoreCfg()
        if cfg.slice_ticks == 0:
            if drive.cfg.tick_hz % 1000:
                raise ConfigError(f"tick rate {drive.cfg.tick_hz} Hz is not a whole number of ticks per 1 ms slice; "
                                  "give slice_ticks")
            cfg = replace(cfg, slice_ticks=drive.cfg.tick_hz // 1000)
        self.cfg = cfg
        self.drive = drive
        self.node_id = node_id
        self._clock = clock
        self._listeners: list[Callable[[Event], None]] = []
        self.state = State.SWITCH_ON_DISABLED
        self.fault_code = layout.FAULT_NONE
        self.counters = Counters()
        self.watchdog = Watchdog(cfg.watchdog_timeout_s)
        self.reference = ReferenceGenerator(self.slice_s, cfg.speed_limit_rad_s)
        self.bench = Bench(drive)
        self.quick_stop_decel = cfg.quick_stop_decel_rad_s2
        self.profile_decel = cfg.profile_decel_rad_s2
        self.profile_accel = cfg.profile_accel_rad_s2
        self.quick_stop_dwell_s = cfg.quick_stop_dwell_s
        self.velocity_window = cfg.velocity_window_rad_s
        self.halt = False
        self.last_internal_error = ""
        self._last_setpoint = (0.0, 0.0)
        self.torque_mode = False
        """Torque mode selected (``select_torque_mode``): in operation enabled the speed controller is bypassed."""
        self.torque_target_nm = 0.0
        """The last torque target T* (N·m), as given (before the torque limit)."""
        self.torque_limit_nm = float("inf")
        """|T*| limit (N·m) of torque mode (``set_torque_limit``); the current limit applies after it."""
        self._controlword = 0
        self._standstill_since: float | None = None
        self.slices = 0
        self.overruns = 0
        self.late_slices = 0
        self._slice_wall_s: deque[float] = deque(maxlen=100)
        self.params = ParamTable(bridge_on=lambda: self.drive.enabled)
        self._bind_params()
        self.drive.disable()
        self.drive.run(0)  # load (or compile) the tick now, not inside the first slice a host waits for

    # --- events -----------------------------------------------------------------------------------
    def subscribe(self, listener: Callable[[Event], None]) -> None:
        """Call ``listener(event)`` synchronously for every event, in order."""
        self._listeners.append(listener)

    def _emit(self, event: Event) -> None:
        for listener in self._listeners:
            listener(event)

    # --- time ---------------------------------------------------------------------------------------
    @property
    def time_s(self) -> float:
        return self.drive.time_s

    @property
    def time_us(self) -> int:
        """Drive time in whole µs, exact from the tick counter."""
        return self.drive.ticks * 1_000_000 // self.drive.cfg.tick_hz

    @property
    def slice_s(self) -> float:
        return self.cfg.slice_ticks * self.drive.cfg.T_s

    @property
    def slice_ticks(self) -> int:
        return self.cfg.slice_ticks

    # --- status -------------------------------------------------------------------------------------
    @property
    def powered(self) -> bool:
        """The state is one in which the bridge switches."""
        return self.state in POWERED

    @property
    def internal_limit(self) -> bool:
        """Statusword bit 11: the velocity setpoint, or in torque mode the torque target, is limited."""
        if self.state != State.OPERATION_ENABLED:
            return False
        if self.torque_mode:
            return abs(self.torque_target_nm) > self.torque_limit_nm
        return self.reference.limited

    @property
    def target_reached(self) -> bool:
        """Statusword bit 10 (operation enabled only): with halt, at standstill; else at the setpoint."""
        if self.state != State.OPERATION_ENABLED:
            return False
        if self.torque_mode and not self.halt:  # the torque target is applied on the next speed-loop tick
            return not self.internal_limit
        target = 0.0 if self.halt else self.reference.target
        speed = self.drive.firmware_value("omega")
        return self.reference.demand == target and abs(speed - target) <= self.velocity_window

    @property
    def statusword(self) -> int:
        return statusword(self.state, target_reached=self.target_reached, internal_limit=self.internal_limit)

    @property
    def error_register(self) -> int:
        return emergency_fields(self.fault_code)[1] if self.fault_code else 0

    # --- inputs -------------------------------------------------------------------------------------
    def controlword(self, cw: int, *, feed: bool = True) -> State:
        """Apply a CiA 402 controlword; returns the new state. ``feed``: it feeds the watchdog."""
        previous = self.state
        limited_before = self.internal_limit
        self.state = next_state(self.state, cw, self._controlword)
        self._controlword = cw
        halt = bool(cw & HALT_BIT) and self.state == State.OPERATION_ENABLED
        if self.halt and not halt and self.state == State.OPERATION_ENABLED:
            self.reference.catch_up(self.profile_accel)
        self.halt = halt
        if previous == State.FAULT and self.state == State.SWITCH_ON_DISABLED:
            self.fault_code = layout.FAULT_NONE
            self.drive.clear_fault()
            self._emit(Emergency(0, 0, 0, self.time_us))  # "error reset or no error"
        if self.state == State.QUICK_STOP_ACTIVE and previous != self.state:
            self._standstill_since = None
        if self.state == State.OPERATION_ENABLED and previous != State.OPERATION_ENABLED:
            self.watchdog.arm(self.time_s)
            if previous == State.SWITCHED_ON:
                self.reference.reset()
                self.reference.setpoint(*self._last_setpoint)
            else:  # back from quick stop (transition 16): ramp up to the setpoint
                self.reference.catch_up(self.profile_accel)
        elif feed:
            self.watchdog.feed(FEED_CONTROLWORD, self.time_s)
        self._apply_power()
        if self.state != previous:
            self._emit(StateChanged(previous, self.state))
        if self.internal_limit != limited_before:
            self._emit(LimitChanged(self.internal_limit))
        return self.state

    def velocity_target(self, value: float, accel: float, *, feed: bool = True) -> bool:
        """A velocity setpoint (rad/s) with its rate (rad/s²) from the next slice on.

        A value beyond the maximum velocity is limited to it (statusword bit 11). Returns whether it was.
        """
        before = self.internal_limit
        self._last_setpoint = (float(value), float(accel))
        limited = self.reference.setpoint(float(value), float(accel))
        if feed:
            self.watchdog.feed(FEED_VELOCITY_TARGET, self.time_s)
        if self.internal_limit != before:
            self._emit(LimitChanged(self.internal_limit))
        return limited

    def select_torque_mode(self, on: bool) -> None:
        """Torque mode (CiA 402 cyclic synchronous torque) on or off, from the next slice on.

        In operation enabled without halt the speed controller is then bypassed: i_q* = T*/K̂_t with T*
        the torque target clipped to ±``torque_limit_nm``, then to the current limit. The velocity
        reference follows the measured speed meanwhile, so halt, quick stop and the fault reaction ramp
        down from the actual speed, and back in velocity mode the reference ramps (profile
        acceleration) from the actual speed to the velocity setpoint.
        """
        on = bool(on)
        if on == self.torque_mode:
            return
        before = self.internal_limit
        self.torque_mode = on
        if not on and self.state == State.OPERATION_ENABLED:
            self.reference.catch_up(self.profile_accel)
        if self.internal_limit != before:
            self._emit(LimitChanged(self.internal_limit))

    def torque_target(self, value_nm: float, *, feed: bool = True) -> bool:
        """The torque target T* (N·m) of torque mode from the next slice on; returns whether it is limited.

        Feeds the watchdog (stream ``"torque_target"``) unless ``feed`` is False.
        """
        before = self.internal_limit
        self.torque_target_nm = float(value_nm)
        if feed:
            self.watchdog.feed(FEED_TORQUE_TARGET, self.time_s)
        if self.internal_limit != before:
            self._emit(LimitChanged(self.internal_limit))
        return abs(self.torque_target_nm) > self.torque_limit_nm

    def set_torque_limit(self, limit_nm: float) -> None:
        """|T*| limit (N·m, > 0; inf = only the current limit) of torque mode.

        :raises ConfigError: if not > 0."""
        before = self.internal_limit
        self.drive.set_torque_limit(limit_nm)
        self.torque_limit_nm = float(limit_nm)
        if self.internal_limit != before:
            self._emit(LimitChanged(self.internal_limit))

    def feed(self, stream: str) -> bool:
        """Feed the watchdog from a named stream; False if that stream does not feed it."""
        return self.watchdog.feed(stream, self.time_s)

    def select_controller(self, name: str, gains: str | None = None) -> None:
        """Select the speed controller by name (``CONTROLLER_NAMES``) and gain source (``GAIN_SOURCES``)."""
        self.drive.set_controller(name, gains=gains)

    def read_param(self, index: int) -> float:
        """:raises ParamError: with the SDO abort code."""
        return self.params.read(index)

    def write_param(self, index: int, value: float) -> float:
        """Write and read back. :raises ParamError: with the SDO abort code."""
        return self.params.write(index, value)

    def internal_fault(self, detail: str = "") -> None:
        """A handler or slice raised: count it and fault with InternalError (bridge opens on the ramp)."""
        self.counters.error("handler")
        self.last_internal_error = detail
        if self.state not in (State.FAULT_REACTION_ACTIVE, State.FAULT):
            self._enter_fault(FAULT_INTERNAL_ERROR)

    def trip(self, code: int) -> None:
        """Open the bridge at once and latch fault ``code`` (no ramp: time is not advancing)."""
        self.drive.disable()
        previous = self.state
        self.fault_code = code
        self.state = State.FAULT
        self._emit(self._emergency(code))
        self._emit(StateChanged(previous, self.state))

    def shutdown(self) -> None:
        """Open the bridge (the process ends)."""
        self.drive.disable()
        if self.state in POWERED:
            previous = self.state
            self.state = State.SWITCH_ON_DISABLED
            self._emit(StateChanged(previous, self.state))

    # --- the slice ------------------------------------------------------------------------------------
    def run_slice(self, publish: Callable[[int], None] | None = None) -> None:
        """Run one slice of ticks, supervise, then ``publish(slice_number)`` (the face's cyclic frames).

        The whole (ticks, supervision, publishing) counts against the slice budget.
        """
        self._apply_power()
        start, slope = self._slice_reference()
        started = self._clock()
        start_tick = self.drive.ticks
        try:  # a scalar reference is interpolated per tick: start + slope·k·T_s
            self.drive.run(self.cfg.slice_ticks, float(start), float(slope), self.bench.load_base_nm)
        except SimulationDivergedError:
            self.drive.disable()
            self.drive.reset_plant()  # the emulated world restarts at rest; the fault tells the host
            left = start_tick + self.cfg.slice_ticks - self.drive.ticks
            if left > 0:
                self.drive.run(left, 0.0)  # finish the slice with the bridge off: time stays on the grid
            if self.state not in (State.FAULT_REACTION_ACTIVE, State.FAULT):
                self._enter_fault(layout.FAULT_PLANT_DIVERGED)
        self._supervise()
        self.slices += 1
        if publish is not None:
            publish(self.slices)
        used = self._clock() - started
        self._slice_wall_s.append(used)
        if used > self.slice_s:
            self.overruns += 1

    def _slice_reference(self) -> tuple[float, float]:
        """(start, slope) of the coming slice, by state."""
        gen = self.reference
        torque = self.torque_mode and self.state == State.OPERATION_ENABLED and not self.halt
        self.drive.set_torque_mode(torque)
        if torque:
            self.drive.set_torque_ref(self.torque_target_nm)
            return gen.hold(self.drive.firmware_value("omega"))
        if self.state == State.OPERATION_ENABLED:
            if self.halt:
                gen.hold_setpoint()
                return gen.ramp_to(0.0, self.profile_decel, self.cfg.landing_s)
            return gen.follow()
        if self.state in (State.QUICK_STOP_ACTIVE, State.FAULT_REACTION_ACTIVE):
            gen.hold_setpoint()
            return gen.ramp_to(0.0, self.quick_stop_decel, self.cfg.landing_s)
        gen.reset()
        return 0.0, 0.0

    def _supervise(self) -> None:
        """Faults, watchdog and the ends of quick stop and fault reaction (after each slice)."""
        if self.drive.fault != layout.FAULT_NONE and self.state not in (State.FAULT_REACTION_ACTIVE, State.FAULT):
            self._enter_fault(self.drive.fault)
        if self.state == State.OPERATION_ENABLED and self.watchdog.expired(self.time_s):
            self._enter_fault(layout.FAULT_COMMAND_TIMEOUT)
        if self.state in (State.QUICK_STOP_ACTIVE, State.FAULT_REACTION_ACTIVE):
            stopped = self._stop_complete()
            if self.state == State.QUICK_STOP_ACTIVE and stopped:
                self._set_state(State.SWITCH_ON_DISABLED)
            elif self.state == State.FAULT_REACTION_ACTIVE and (stopped or not self.drive.enabled):
                self._set_state(State.FAULT)
        self._apply_power()

    def _stop_complete(self) -> bool:
        """The ramp is at 0, the dwell has passed and |speed| is inside the standstill band."""
        if self.reference.demand != 0.0:
            self._standstill_since = None
            return False
        now = self.time_s
        if self._standstill_since is None:
            self._standstill_since = now
        dwelt = now - self._standstill_since >= self.quick_stop_dwell_s - 1e-9
        return dwelt and abs(self.drive.firmware_value("omega")) < self.cfg.stop_speed_rad_s

    def _set_state(self, state: State) -> None:
        previous = self.state
        self.state = state
        self._emit(StateChanged(previous, state))

    def _apply_power(self) -> None:
        if self.state in POWERED and self.drive.fault == layout.FAULT_NONE:
            if not self.drive.enabled:
                self.drive.enable()
        elif self.drive.enabled:
            self.drive.disable()

    def _emergency(self, code: int) -> Emergency:
        error_code, register = emergency_fields(code)
        return Emergency(error_code, register, code, self.time_us)

    def _enter_fault(self, code: int) -> None:
        previous = self.state
        self.fault_code = code
        self.state = State.FAULT_REACTION_ACTIVE
        self._standstill_since = None
        if previous != State.OPERATION_ENABLED and previous != State.QUICK_STOP_ACTIVE:
            self.reference.hold(0.0)
        self._emit(self._emergency(code))
        self._emit(StateChanged(previous, self.state))

    # --- telemetry ------------------------------------------------------------------------------------
    def snapshot(self) -> Telemetry:
        """What the drive reports now."""
        d = self.drive
        fw = d.fw_state[0]
        i_q = float(fw["i_q"])
        return Telemetry(
            time_us=self.time_us, ticks=d.ticks, state=self.state, statusword=self.statusword,
            fault_code=self.fault_code, controller=CONTROLLER_NAMES.index(d.controller),
            speed=float(fw["omega"]), speed_ref=float(fw["omega_ref"]), i_q=i_q, i_q_ref=float(fw["i_q_ref"]),
            i_d=float(fw["i_d"]), torque=i_q * (d.motor_est or d.motor).K_t, v_d=float(fw["v_d"]),
            v_q=float(fw["v_q"]), v_dc=float(d.plant_params[0]["v_dc"]))

    def mcu_load(self) -> tuple[float, float]:
        """(share of the slice budget used (%), p99 time per tick (µs)) over the last 100 slices."""
        if not self._slice_wall_s:
            return 0.0, 0.0
        used = np.asarray(self._slice_wall_s)
        return float(used.mean() / self.slice_s * 100.0), float(np.percentile(used, 99) / self.cfg.slice_ticks * 1e6)

    # --- parameters -----------------------------------------------------------------------------------
    def _bind_params(self) -> None:
        d = self.drive
        fp = d.fw_params[0]

        def setter(attr: str, scale: float = 1.0) -> Callable[[float], None]:
            def write(value: float) -> None:
                setattr(self, attr, value * scale)
            return write

        def fw_getter(key: str) -> Callable[[], float]:
            return lambda: float(fp[key])

        def fw_setter(key: str) -> Callable[[float], None]:
            def write(value: float) -> None:
                fp[key] = value
            return write

        def set_watchdog(value: float) -> None:
            self.watchdog.timeout_s = value / 1e3

        def set_limit(value: float) -> None:
            self.reference.limit = value

        readers: dict[str, tuple[Callable[[], float], Callable[[float], None] | None]] = {
            "current_limit_a": (lambda: float(fp["i_max"]), fw_setter("i_max")),
            "watchdog_timeout_ms": (lambda: self.watchdog.timeout_s * 1e3, set_watchdog),
            "quick_stop_decel_rad_s2": (lambda: self.quick_stop_decel, setter("quick_stop_decel")),
            "speed_limit_rad_s": (lambda: self.reference.limit, set_limit),
            "profile_decel_rad_s2": (lambda: self.profile_decel, setter("profile_decel")),
            "profile_accel_rad_s2": (lambda: self.profile_accel, setter("profile_accel")),
            "quick_stop_dwell_ms": (lambda: self.quick_stop_dwell_s * 1e3, setter("quick_stop_dwell_s", 1e-3)),
            "velocity_window_rad_s": (lambda: self.velocity_window, setter("velocity_window")),
            "tick_hz": (lambda: float(d.cfg.tick_hz), None),
            "speed_loop_divider": (lambda: float(d.cfg.speed_loop_divider), None),
            "v_dc_v": (lambda: float(d.plant_params[0]["v_dc"]), None),
            "node_id": (lambda: float(self.node_id), None),
            "overcurrent_trip_a": (lambda: float(fp["oc_trip"]), None),
            "overspeed_trip_rad_s": (lambda: float(fp["os_trip"]), None),
            "dc_link_max_v": (lambda: float(fp["vdc_max"]), None),
            "dc_link_min_v": (lambda: float(fp["vdc_min"]), None),
            "slice_ticks": (lambda: float(self.cfg.slice_ticks), None),
            "rx_fifo_depth": (lambda: float(self.cfg.rx_fifo_depth), None),
            "statusword": (lambda: float(self.statusword), None),
            "fault_code": (lambda: float(self.fault_code), None),
            "error_register": (lambda: float(self.error_register), None),
        }
        for spec in PARAMETERS:
            if spec.key in readers:
                read, write = readers[spec.key]
            else:  # a firmware gain
                read = fw_getter(spec.key)
                write = fw_setter(spec.key) if spec.writable else None
            self.params.add(spec, read, write)

    def add_param(self, spec: ParamSpec, read: Callable[[], float], write: Callable[[float], None] | None = None
                  ) -> None:
        """A face's own parameter (e.g. a telemetry period), served with the same access rules."""
        self.params.add(spec, read, write)


__all__ = ["RX_FIFO_DEPTH", "CoreCfg", "DriveCore", "Emergency", "Event", "LimitChanged",
           "StateChanged", "Telemetry"]
