"""The drive's CAN node: mailbox, CiA 402 state machine, watchdog, protections and telemetry.

The node owns a :class:`~firmware_sim.drive.Drive` and a python-can bus. Time advances in slices of
``slice_ticks`` firmware ticks (1 ms at 10 kHz). Received frames are taken from the bus only at slice
boundaries (the MCU's mailbox at tick boundaries), validated (length, E2E CRC and counter, range,
unknown id), counted by error class and applied. After each slice the node sends the cyclic
messages that are due, at the cycle times the DBCs give (``GenMsgCycleTime``).

Pacing lives in :mod:`firmware_sim.can_node.pacing`; this module only knows slices, so the same
node runs in lockstep with a host, in real time, or stepped directly by a test.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, replace

import can
import numpy as np

from firmware_sim.can_node.cia402 import POWERED, State, next_state
from firmware_sim.can_node.database import Codec, Decoded, FrameError
from firmware_sim.can_node.params import BY_INDEX, ParamStatus, check_write
from firmware_sim.config import CONTROLLER_NAMES, GAIN_SOURCES
from firmware_sim.drive import Drive, NoiseCfg, PlantShift
from firmware_sim.errors import ConfigError, SimulationDivergedError
from firmware_sim.mcu import layout

ERROR_KINDS = ("crc", "counter", "length", "range", "unknown")
"""Receive-error classes, each counted and reported in the heartbeat."""

_HEARTBEAT_COUNTER_SIGNALS = {"crc": "RxCrcErrors", "counter": "RxCounterErrors", "length": "RxLengthErrors",
                              "range": "RxRangeErrors", "unknown": "RxUnknownFrames"}

EMERGENCY_CODES = {
    layout.FAULT_OVER_CURRENT: 0x2310, layout.FAULT_OVER_SPEED: 0x8400,
    layout.FAULT_DC_LINK_OVER_VOLTAGE: 0x3210, layout.FAULT_DC_LINK_UNDER_VOLTAGE: 0x3220,
    layout.FAULT_COMMAND_TIMEOUT: 0x8130, layout.FAULT_INTERNAL_OVERRUN: 0x6100,
    layout.FAULT_PLANT_DIVERGED: 0xFF01,
}
"""CANopen-style emergency error codes per fault (value table of ``Emergency.ErrorCode``)."""

_WATCHDOG_FEEDERS = frozenset({"Command", "SpeedSetpoint"})


@dataclass(frozen=True, slots=True)
class NodeCfg:
    """Settings of the CAN node.

    Parameters
    ----------
    node_id : int
        1..31.
    slice_ticks : int
        Ticks per slice; 0 means 1 ms of ticks (tick_hz / 1000). Telemetry cycle times must be whole
        multiples of a slice.
    watchdog_timeout_s : float
        No valid Command or SpeedSetpoint for this long (drive time) while the bridge is on →
        quick stop, then fault CommandTimeout.
    quick_stop_decel_rad_s2 : float
        Deceleration of the quick-stop ramp (rad/s²).
    stop_speed_rad_s : float
        Below this speed a quick stop is complete and the bridge opens.
    speed_limit_rad_s : float
        Largest accepted |SpeedRef|; a larger setpoint is a range error.
    """

    node_id: int = 1
    slice_ticks: int = 0
    watchdog_timeout_s: float = 0.1
    quick_stop_decel_rad_s2: float = 2000.0
    stop_speed_rad_s: float = 1.0
    speed_limit_rad_s: float = 400.0

    def __post_init__(self) -> None:
        if not 1 <= self.node_id <= 31:
            raise ConfigError(f"node id must be 1..31, got {self.node_id}")
        if self.slice_ticks < 0:
            raise ConfigError(f"slice_ticks must be >= 0 (0 = 1 ms), got {self.slice_ticks}")
        if not self.watchdog_timeout_s > 0:
            raise ConfigError(f"watchdog timeout must be > 0 s, got {self.watchdog_timeout_s}")


class DriveNode:
    """One drive on a CAN bus.

    Parameters
    ----------
    bus : can.BusABC
        Any python-can bus (socketcan, virtual, udp_multicast, slcan ...).
    drive : Drive
        The emulated drive; the node enables it only in the CiA 402 powered states.
    cfg : NodeCfg
        Node settings.
    clock : callable
        Wall clock (s) for the MCU load figures; injectable for tests.
    """

    def __init__(self, bus: can.BusABC, drive: Drive, cfg: NodeCfg | None = None,
                 clock: Callable[[], float] = time.perf_counter) -> None:
        self.bus = bus
        self.drive = drive
        cfg = cfg or NodeCfg()
        if cfg.slice_ticks == 0:
            if drive.cfg.tick_hz % 1000:
                raise ConfigError(f"tick rate {drive.cfg.tick_hz} Hz is not a whole number of ticks per 1 ms slice; "
                                  "give NodeCfg.slice_ticks")
            cfg = replace(cfg, slice_ticks=drive.cfg.tick_hz // 1000)
        self.cfg = cfg
        self.codec = Codec(self.cfg.node_id)
        self._clock = clock
        self.state = State.SWITCH_ON_DISABLED
        self.fault_code = layout.FAULT_NONE
        self.rx_errors = dict.fromkeys(ERROR_KINDS, 0)
        self.rx_frames = 0
        self.watchdog_timeout_s = self.cfg.watchdog_timeout_s
        self.quick_stop_decel = self.cfg.quick_stop_decel_rad_s2
        self.speed_limit = self.cfg.speed_limit_rad_s
        self.speed_ref = 0.0
        self.accel_ff = 0.0
        self._ramp_ref = 0.0
        self._controlword = 0
        self._last_feed_s = 0.0
        self._alive = 0
        self._slices = 0
        self.overruns = 0
        self.tx_errors = 0
        self.late_slices = 0
        self._slice_wall_s: deque[float] = deque(maxlen=100)
        self._load_base = 0.0
        self._tx_names = {m.name for db in (self.codec.drive_db, self.codec.bench_db) for m in db.messages
                          if not {"Drive", "Bench"}.isdisjoint(m.senders)}
        self._cyclic = self._cyclic_schedule()
        self.drive.disable()
        self.drive.run(0)  # load (or compile) the tick now, not inside the first slice a host waits for

    # --- schedule ------------------------------------------------------------------------------
    def _cyclic_schedule(self) -> list[tuple[str, int]]:
        """(message, period in slices) for every cyclic message this node sends, from the DBCs."""
        slice_ms = self.cfg.slice_ticks * self.drive.cfg.T_s * 1e3
        schedule = []
        for name in sorted(self._tx_names):
            cycle_ms = self.codec.message(name).cycle_time
            if not cycle_ms:
                continue
            period = cycle_ms / slice_ms
            if abs(period - round(period)) > 1e-9 or round(period) < 1:
                raise ConfigError(f'cycle time {cycle_ms} ms of "{name}" is not a multiple of the '
                                  f"{slice_ms:g} ms slice")
            schedule.append((name, int(round(period))))
        return schedule

    @property
    def time_s(self) -> float:
        """Drive time (s)."""
        return self.drive.time_s

    @property
    def drive_time_us(self) -> int:
        """Drive time in whole µs, exact from the tick counter."""
        return self.drive.ticks * 1_000_000 // self.drive.cfg.tick_hz

    @property
    def slice_s(self) -> float:
        """Length of one slice of drive time (s)."""
        return self.cfg.slice_ticks * self.drive.cfg.T_s

    # --- receiving ------------------------------------------------------------------------------
    def receive(self, msg: can.Message) -> Decoded | None:
        """Validate and apply one received frame. Never raises on bad input: counts it instead.

        Returns the decoded frame if it was valid and addressed to this node (bench SYNC frames
        included, which the pacing loop acts on), else None.
        """
        try:
            decoded = self.codec.decode(msg)
        except FrameError as exc:
            if exc.name in self._tx_names:
                return None  # our own frame, echoed by the interface (udp_multicast does)
            self.rx_errors[exc.kind] += 1
            return None
        if decoded is None or decoded.name in self._tx_names:
            return None
        handler = getattr(self, f"_on_{decoded.name}", None)
        if handler is not None and handler(decoded.signals) is False:
            return None  # refused by the application (counted there); it does not feed the watchdog
        self.rx_frames += 1
        if decoded.name in _WATCHDOG_FEEDERS:
            self._last_feed_s = self.time_s
        return decoded

    def _on_Command(self, s: dict) -> None:
        cw = int(s["Controlword"])
        previous_state = self.state
        self.state = next_state(self.state, cw, self._controlword)
        self._controlword = cw
        if previous_state == State.FAULT and self.state == State.SWITCH_ON_DISABLED:
            self.fault_code = layout.FAULT_NONE
            self.drive.clear_fault()
            self._send_emergency(layout.FAULT_NONE)  # "error reset", as CANopen EMCY 0x0000
        if self.state == State.QUICK_STOP_ACTIVE and previous_state != State.QUICK_STOP_ACTIVE:
            self._ramp_ref = self.drive.firmware_value("omega")
        if self.state == State.OPERATION_ENABLED and previous_state != State.OPERATION_ENABLED:
            self._last_feed_s = self.time_s
        self._apply_power()
        if self.state != previous_state:
            self.send_heartbeat()

    def _on_SpeedSetpoint(self, s: dict) -> bool:
        ref = float(s["SpeedRef"])
        if abs(ref) > self.speed_limit:
            self.rx_errors["range"] += 1
            return False
        self.speed_ref = ref
        self.accel_ff = float(s["AccelFeedForward"])
        return True

    def _on_ControllerSelect(self, s: dict) -> None:
        self.drive.set_controller(CONTROLLER_NAMES[int(s["Controller"])], gains=GAIN_SOURCES[int(s["GainSource"])])
        self.send_heartbeat()

    def _on_ParamRequest(self, s: dict) -> None:
        op, index, value = int(s["Op"]), int(s["Index"]), float(s["Value"])
        spec = BY_INDEX.get(index)
        status = ParamStatus.OK
        if spec is None:
            status = ParamStatus.UNKNOWN_INDEX  # answered with a coded refusal, not counted as a frame error
        elif op == 2:
            status = check_write(spec, value, disabled=not self.drive.enabled)
            if status == ParamStatus.OK:
                self._write_param(spec.key, value)
        elif op != 1:
            status = ParamStatus.BAD_REQUEST
        current = self._read_param(spec.key) if spec is not None else 0.0
        self._send("ParamResponse", Status=int(status), Op=op if op in (1, 2) else 1, Index=index,
                   Value=float(np.float32(current)))

    def _on_BenchLoad(self, s: dict) -> None:
        self._load_base = float(s["LoadTorque"])
        if int(s["SineEnable"]):
            pp = self.drive.plant_params[0]
            t0 = self.time_s if int(s["SinePhaseReset"]) or not pp["sine_amp"] else float(pp["sine_t0"])
            self.drive.set_sine_load(float(s["SineAmplitude"]), float(s["SineFrequency"]), t0)
        else:
            self.drive.set_sine_load(0.0, 0.0, 0.0)

    def _on_BenchCogging(self, s: dict) -> None:
        self.drive.set_cogging(((6, float(s["Harmonic6Amp"])), (12, float(s["Harmonic12Amp"]))))

    def _on_BenchPlantShift(self, s: dict) -> None:
        self.drive.set_plant_shift(PlantShift(R_s=s["RsFactor"], L=s["LFactor"], psi_f=s["PsiFactor"],
                                              J=s["JFactor"], B=max(float(s["BFactor"]), 1e-9)))

    def _on_BenchNoise(self, s: dict) -> None:
        self.drive.set_noise(NoiseCfg(float(s["SpeedStd"]), float(s["CurrentStd"]), int(s["Seed"])))

    # --- parameters -----------------------------------------------------------------------------
    def _read_param(self, key: str) -> float:
        fp = self.drive.fw_params[0]
        readers: dict[str, Callable[[], float]] = {
            "current_limit_a": lambda: float(fp["i_max"]),
            "watchdog_timeout_ms": lambda: self.watchdog_timeout_s * 1e3,
            "quick_stop_decel_rad_s2": lambda: self.quick_stop_decel,
            "speed_limit_rad_s": lambda: self.speed_limit,
            "tick_hz": lambda: float(self.drive.cfg.tick_hz),
            "speed_loop_divider": lambda: float(self.drive.cfg.speed_loop_divider),
            "v_dc_v": lambda: float(self.drive.plant_params[0]["v_dc"]),
            "node_id": lambda: float(self.cfg.node_id),
        }
        return readers[key]() if key in readers else float(fp[key])

    def _write_param(self, key: str, value: float) -> None:
        if key == "current_limit_a":
            self.drive.fw_params[0]["i_max"] = value
        elif key == "watchdog_timeout_ms":
            self.watchdog_timeout_s = value / 1e3
        elif key == "quick_stop_decel_rad_s2":
            self.quick_stop_decel = value
        elif key == "speed_limit_rad_s":
            self.speed_limit = value
        else:
            self.drive.fw_params[0][key] = value

    # --- running --------------------------------------------------------------------------------
    def _apply_power(self) -> None:
        if self.state in POWERED and self.drive.fault == layout.FAULT_NONE:
            if not self.drive.enabled:
                self.drive.enable()
        elif self.drive.enabled:
            self.drive.disable()

    def _enter_fault(self, code: int) -> None:
        self.fault_code = code
        self.state = State.FAULT_REACTION_ACTIVE
        self._ramp_ref = self.drive.firmware_value("omega")
        self._send_emergency(code)
        self.send_heartbeat()

    def trip(self, code: int) -> None:
        """Open the bridge at once and latch fault ``code`` (no reaction ramp: time is not advancing)."""
        self.drive.disable()
        self.fault_code = code
        self.state = State.FAULT
        self._send_emergency(code)
        self.send_heartbeat()

    def _send_emergency(self, code: int) -> None:
        self._send("Emergency", ErrorCode=EMERGENCY_CODES.get(code, 0), ErrorRegister=0x01 if code else 0x00,
                   FaultCode=code, DriveTimeMs=(self.drive_time_us // 1000) & 0xFFFFFFFF)

    def _slice_reference(self) -> tuple[float, float]:
        """Speed reference (rad/s) and its rate for the coming slice, by state."""
        if self.state == State.OPERATION_ENABLED:
            return self.speed_ref, self.accel_ff
        if self.state in (State.QUICK_STOP_ACTIVE, State.FAULT_REACTION_ACTIVE):
            step = self.quick_stop_decel * self.slice_s
            r = self._ramp_ref
            self._ramp_ref = r - min(step, r) if r > 0 else r + min(step, -r)
            return self._ramp_ref, 0.0
        return 0.0, 0.0

    def _supervise(self) -> None:
        """Faults, watchdog and the ends of quick stop and fault reaction (after each slice)."""
        if self.drive.fault != layout.FAULT_NONE and self.state not in (State.FAULT_REACTION_ACTIVE, State.FAULT):
            self._enter_fault(self.drive.fault)
        # the watchdog guards operation enabled only: a quick stop is already bringing the motor down
        if (self.state == State.OPERATION_ENABLED
                and self.time_s - self._last_feed_s > self.watchdog_timeout_s + 1e-9):
            self._enter_fault(layout.FAULT_COMMAND_TIMEOUT)
        stopped = abs(self.drive.firmware_value("omega")) < self.cfg.stop_speed_rad_s and self._ramp_ref == 0.0
        if self.state == State.QUICK_STOP_ACTIVE and stopped:
            self.state = State.SWITCH_ON_DISABLED
            self.send_heartbeat()
        elif self.state == State.FAULT_REACTION_ACTIVE and (stopped or not self.drive.enabled):
            self.state = State.FAULT
            self.send_heartbeat()
        self._apply_power()

    def run_slice(self) -> None:
        """Run one slice of ticks, then supervise and send the telemetry that is due."""
        self._apply_power()
        ref, rate = self._slice_reference()
        started = self._clock()
        start_tick = self.drive.ticks
        try:
            self.drive.run(self.cfg.slice_ticks, ref, rate, self._load_base)
        except SimulationDivergedError:
            self.drive.disable()
            self.drive.reset_plant()  # the emulated world restarts at rest; the fault tells the host
            left = start_tick + self.cfg.slice_ticks - self.drive.ticks
            if left > 0:
                self.drive.run(left, 0.0)  # finish the slice with the bridge off: time stays on the grid
            if self.state not in (State.FAULT_REACTION_ACTIVE, State.FAULT):
                self._enter_fault(layout.FAULT_PLANT_DIVERGED)
        self._supervise()
        self._slices += 1
        for name, period in self._cyclic:
            if self._slices % period == 0:
                self._send_cyclic(name)
        # the whole slice's work (ticks, supervision, telemetry) counts against its budget; McuStatus
        # reports it from the next slice on
        used = self._clock() - started
        self._slice_wall_s.append(used)
        if used > self.slice_s:
            self.overruns += 1

    def shutdown(self) -> None:
        """Open the bridge and announce it (on exit of the process)."""
        self.drive.disable()
        if self.state in POWERED:
            self.state = State.SWITCH_ON_DISABLED
        self.send_heartbeat()

    # --- sending --------------------------------------------------------------------------------
    def _transmit(self, frame: can.Message) -> None:
        try:
            self.bus.send(frame)
        except can.CanError:
            self.tx_errors += 1  # a full queue or bus-off must not stop the MCU

    def _send(self, name: str, **signals: float | int) -> None:
        # an MCU sends no NaN: a non-finite value goes out as 0 (the fault code says why)
        clean = {k: (v if np.isfinite(v) else 0) for k, v in signals.items()}
        self._transmit(self.codec.encode_saturated(name, **clean))

    def send_heartbeat(self) -> None:
        self._send_cyclic("Heartbeat")

    def mcu_load(self) -> tuple[float, float]:
        """(share of the slice budget used (%), p99 time per tick (µs)) over the last 100 slices.

        A slice's time includes its supervision and telemetry, so this is the MCU's whole load.
        """
        if not self._slice_wall_s:
            return 0.0, 0.0
        used = np.asarray(self._slice_wall_s)
        return float(used.mean() / self.slice_s * 100.0), float(np.percentile(used, 99) / self.cfg.slice_ticks * 1e6)

    def telemetry(self, name: str) -> dict[str, float | int]:
        """Signal values of a cyclic message from the current drive state."""
        d = self.drive
        fw = d.fw_state[0]
        if name == "Heartbeat":
            self._alive = (self._alive + 1) % 16
            values: dict[str, float | int] = {"State": int(self.state), "FaultCode": self.fault_code,
                                              "Controller": CONTROLLER_NAMES.index(d.controller),
                                              "AliveCounter": self._alive}
            for kind, signal in _HEARTBEAT_COUNTER_SIGNALS.items():
                values[signal] = min(self.rx_errors[kind], 255)
            return values
        if name == "TelemetrySpeed":
            return {"Speed": float(fw["omega"]), "SpeedRef": float(fw["omega_ref"])}
        if name == "TelemetryCurrent":
            return {"Iq": float(fw["i_q"]), "IqRef": float(fw["i_q_ref"]), "Id": float(fw["i_d"]),
                    "Torque": float(fw["i_q"]) * (d.motor_est or d.motor).K_t}
        if name == "TelemetryVoltage":
            return {"Vd": float(fw["v_d"]), "Vq": float(fw["v_q"]), "Vdc": float(d.plant_params[0]["v_dc"])}
        if name == "TelemetryTime":
            return {"DriveTimeUs": self.drive_time_us, "TickCounter": d.ticks & 0xFFFF}
        if name == "McuStatus":
            load_pct, p99 = self.mcu_load()
            return {"TickLoadPct": load_pct, "Overruns": min(self.overruns, 0xFFFF),
                    "LateSlices": min(self.late_slices, 0xFFFF), "TickUsP99": p99}
        if name == "BenchStatus":
            ps = d.plant_state[0]
            return {"LoadTorque": float(ps["T_L"]), "TrueSpeed": float(ps["omega"])}
        raise ConfigError(f'no telemetry source for cyclic message "{name}"')

    def _send_cyclic(self, name: str) -> None:
        self._send(name, **self.telemetry(name))

    def send_sync_done(self, sequence: int) -> None:
        """Answer a lockstep SYNC once its ticks have run."""
        self._send("BenchSyncDone", Sequence=sequence, DriveTimeUs=self.drive_time_us)
