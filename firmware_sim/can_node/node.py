"""The DBC face of the drive: frames of ``dbc/drive.dbc`` and ``dbc/bench.dbc`` mapped onto the core.

The face owns a python-can bus and a :class:`~firmware_sim.core.DriveCore`. Every received frame is
decoded through the DBC with cantools (:class:`~firmware_sim.can_node.database.Codec`: length, frame
format, E2E CRC and counter, range, unknown command), counted by error class and handed to the core.
The core's events become frames at once (``StateChanged`` → Heartbeat, ``Emergency`` → Emergency);
after each slice the face sends the cyclic messages that are due.

Pacing lives in :mod:`firmware_sim.can_node.pacing`; this module only knows slices, so the same face
runs in lockstep with a host, in real time, or stepped directly by a test.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, replace

import can
import numpy as np

from firmware_sim.can_node.database import Codec, Decoded, FrameError
from firmware_sim.can_node.e2e import e2e_p01_crc
from firmware_sim.can_node.pacing import SyncRequest
from firmware_sim.config import CONTROLLER_NAMES, GAIN_SOURCES
from firmware_sim.core import (
    ERROR_CLASSES,
    INFO_CLASSES,
    Access,
    CoreCfg,
    DriveCore,
    Emergency,
    Event,
    LimitChanged,
    ParamError,
    ParamSpec,
    ParamStatus,
    SdoAbort,
    State,
    StateChanged,
    is_safer_command,
)
from firmware_sim.core.params import STATUS_OF_ABORT
from firmware_sim.drive import Drive
from firmware_sim.errors import ConfigError

ERROR_KINDS = ("crc", "counter", "length", "range", "unknown")
"""Receive-error classes reported (saturated to 8 bits) in the heartbeat."""

_HEARTBEAT_COUNTER_SIGNALS = {"crc": "RxCrcErrors", "counter": "RxCounterErrors", "length": "RxLengthErrors",
                              "range": "RxRangeErrors", "unknown": "RxUnknownFrames"}

WATCHDOG_FEEDERS = frozenset({"Command", "SpeedSetpoint"})
"""DBC messages whose valid frames feed the core's watchdog (its ``controlword`` and ``velocity_target``
streams)."""

TELEMETRY_PERIOD_PARAMS = {"Heartbeat": 0x0050, "TelemetrySpeed": 0x0051, "TelemetryCurrent": 0x0052,
                           "TelemetryVoltage": 0x0053, "TelemetryTime": 0x0054, "McuStatus": 0x0055,
                           "BenchStatus": 0x0056}
"""Parameter index of each cyclic message's period (ms, 0 = off, a whole number of 1 ms slices; any time)."""
TELEMETRY_PERIOD_MAX_MS = 60_000.0

DIAG_CLASSES: tuple[str, ...] = (*ERROR_CLASSES, *INFO_CLASSES)
"""Counters 0x0100 + i of ``DiagRequest``: the core's error classes, then its info classes."""
DIAG_TOTALS = {0x0001: "accepted frames", 0x0002: "transmit errors", 0x0003: "slice overruns",
               0x0004: "late slices", 0x0005: "slices run"}
DIAG_DRIVE_BASE, DIAG_BENCH_BASE, DIAG_CLASS_BASE = 0x0200, 0x0300, 0x0100
"""0x0200 + cmd: accepted frames of drive message cmd; 0x0300 + cmd: of bench message cmd."""


@dataclass(frozen=True, slots=True)
class NodeCfg(CoreCfg):
    """Settings of the DBC face: the core's (:class:`~firmware_sim.core.CoreCfg`) plus the node id.

    Parameters
    ----------
    node_id : int
        1..31.
    bench : bool
        Serve the emulated bench (``dbc/bench.dbc``). False (``pmsm-drive --no-bench``): every bench frame
        is ignored and counted (``bench_disabled``) and ``BenchStatus`` is not sent, so only the drive's
        protocol is on the bus (lockstep needs the bench's SYNC, so such a drive runs in real time).
    """

    node_id: int = 1
    bench: bool = True

    def __post_init__(self) -> None:
        CoreCfg.__post_init__(self)
        if not 1 <= self.node_id <= 31:
            raise ConfigError(f"node id must be 1..31, got {self.node_id}")

    def core_cfg(self) -> CoreCfg:
        return CoreCfg(**{f: getattr(self, f) for f in CoreCfg.__dataclass_fields__})


class DriveNode:
    """One drive on a CAN bus, speaking the DBC protocol.

    Parameters
    ----------
    bus : can.BusABC
        Any python-can bus (socketcan, virtual, udp_multicast, slcan ...).
    drive : Drive
        The emulated drive.
    cfg : NodeCfg
        Node settings.
    clock : callable
        Wall clock (s) for the MCU load figures; injectable for tests.
    """

    def __init__(self, bus: can.BusABC, drive: Drive, cfg: NodeCfg | None = None,
                 clock: Callable[[], float] = time.perf_counter) -> None:
        cfg = cfg or NodeCfg()
        self.bus = bus
        self.drive = drive
        self.core = DriveCore(drive, cfg.core_cfg(), clock, node_id=cfg.node_id)
        self.cfg = replace(cfg, slice_ticks=self.core.cfg.slice_ticks)
        self.codec = Codec(self.cfg.node_id)
        self._alive = 0
        self.tx_errors = 0
        self._tx_names = {m.name for db in (self.codec.drive_db, self.codec.bench_db) for m in db.messages
                          if not {"Drive", "Bench"}.isdisjoint(m.senders)}
        self._bench_names = {m.name for m in self.codec.bench_db.messages}
        self._tx_ids = frozenset(self.codec.frame_id(name) for name in self._tx_names)
        self.core.counters.accepted.update(dict.fromkeys(
            (m.name for db in (self.codec.drive_db, self.codec.bench_db) for m in db.messages
             if m.name not in self._tx_names), 0))
        self._handlers: dict[str, Callable[[dict], bool | None]] = {
            name: getattr(self, f"_on_{name}") for name in self.codec.message_names
            if hasattr(self, f"_on_{name}")}
        # views into the drive's one record (allocated once with the drive): a field of the firmware state
        # read as column[0] costs half of fw_state[0][field]
        self._fw_columns = {f: drive.fw_state[f] for f in ("omega", "omega_ref", "i_q", "i_q_ref", "i_d", "v_d", "v_q")}
        self._v_dc = drive.plant_params["v_dc"]
        self._cyclic = dict(self._cyclic_schedule())
        self._add_period_params()
        self.core.subscribe(self._on_event)

    # --- schedule ------------------------------------------------------------------------------
    def _cyclic_schedule(self) -> list[tuple[str, int]]:
        """(message, period in slices) for every cyclic message this node sends, from the DBCs."""
        slice_ms = self.core.slice_s * 1e3
        schedule = []
        for name in sorted(self._tx_names):
            if name in self._bench_names and not self.cfg.bench:
                continue
            cycle_ms = self.codec.message(name).cycle_time
            if not cycle_ms:
                continue
            period = cycle_ms / slice_ms
            if abs(period - round(period)) > 1e-9 or round(period) < 1:
                raise ConfigError(f'cycle time {cycle_ms} ms of "{name}" is not a multiple of the '
                                  f"{slice_ms:g} ms slice")
            schedule.append((name, int(round(period))))
        return schedule

    def _add_period_params(self) -> None:
        slice_ms = self.core.slice_s * 1e3
        for name, index in TELEMETRY_PERIOD_PARAMS.items():
            if name not in self._cyclic:
                continue  # BenchStatus with the bench off
            spec = ParamSpec(index, f"period_{name}_ms", "ms", Access.ANY_TIME, 0.0, TELEMETRY_PERIOD_MAX_MS,
                             description=f"period of {name} (0 = off; a whole number of {slice_ms:g} ms slices)")

            def read(name: str = name) -> float:
                return self._cyclic[name] * slice_ms

            def write(value: float, name: str = name, index: int = index) -> None:
                slices = value / slice_ms
                if abs(slices - round(slices)) > 1e-6:
                    raise ParamError(index, SdoAbort.VALUE_RANGE,
                                     f"period {value:g} ms is not a whole number of {slice_ms:g} ms slices")
                self._cyclic[name] = int(round(slices))

            self.core.add_param(spec, read, write)

    # --- the core's state, for callers of the face ----------------------------------------------
    @property
    def state(self) -> State:
        return self.core.state

    @property
    def fault_code(self) -> int:
        return self.core.fault_code

    @property
    def rx_errors(self) -> dict[str, int]:
        """Refused frames per error class (32-bit totals)."""
        return self.core.counters.errors

    @property
    def watchdog_timeout_s(self) -> float:
        return self.core.watchdog.timeout_s

    @property
    def speed_ref(self) -> float:
        """The velocity setpoint in force (after limiting), rad/s."""
        return self.core.reference.target

    @property
    def speed_limit(self) -> float:
        return self.core.reference.limit

    @property
    def overruns(self) -> int:
        return self.core.overruns

    @property
    def late_slices(self) -> int:
        return self.core.late_slices

    @late_slices.setter
    def late_slices(self, value: int) -> None:
        self.core.late_slices = value

    @property
    def time_s(self) -> float:
        """Drive time (s)."""
        return self.core.time_s

    @property
    def drive_time_us(self) -> int:
        """Drive time in whole µs, exact from the tick counter."""
        return self.core.time_us

    @property
    def slice_s(self) -> float:
        """Length of one slice of drive time (s)."""
        return self.core.slice_s

    # --- receiving ------------------------------------------------------------------------------
    def accepts(self, msg: can.Message) -> bool:
        """Acceptance filter (cheap, by id), before the RX FIFO: a drive or bench id of this node that it
        does not send itself (an interface that echoes the node's own frames, as udp_multicast does,
        must not fill its FIFO)."""
        return msg.arbitration_id not in self._tx_ids and self.codec.addressed_to_node(msg)

    def receive(self, msg: can.Message) -> SyncRequest | None:
        """Validate and apply one received frame. Never raises on bad input: counts it instead.

        Returns a :class:`SyncRequest` for a valid lockstep ``BenchSync`` (the pacing loop runs it).
        """
        if not self.cfg.bench and self.codec.is_bench_frame(msg):
            if self.codec.addressed_to_node(msg):
                self.core.counters.error("bench_disabled")
            return None
        try:
            decoded = self.codec.decode(msg)
        except FrameError as exc:
            if exc.name in self._tx_names:
                return None  # our own frame, echoed by the interface (udp_multicast does)
            self.core.counters.error(exc.kind)
            if exc.kind == "counter" and exc.name == "Command" and exc.signals is not None \
                    and msg.data[0] == e2e_p01_crc(msg.arbitration_id, bytes(msg.data)):
                self._fail_safe_command(int(exc.signals["Controlword"]))
            return None
        if decoded is None or decoded.name in self._tx_names:
            return None
        return self._apply(decoded)

    def _apply(self, decoded: Decoded) -> SyncRequest | None:
        handler = self._handlers.get(decoded.name)
        try:
            if handler is not None and handler(decoded.signals) is False:
                return None  # refused by the application (counted there)
        except Exception as exc:
            self.core.internal_fault(f"{decoded.name}: {type(exc).__name__}: {exc}")
            return None
        self.core.counters.accept(decoded.name)
        if decoded.name == "BenchSync":
            return SyncRequest(int(decoded.signals["Ticks"]), int(decoded.signals["Sequence"]))
        return None

    def _fail_safe_command(self, cw: int) -> None:
        """A CRC-valid Command with a bad counter that asks for a safer state is applied anyway."""
        if is_safer_command(cw):
            self.core.counters.error("failsafe")
            self.core.controlword(cw, feed=False)

    def _on_Command(self, s: dict) -> None:
        self.core.controlword(int(s["Controlword"]))

    def _on_SpeedSetpoint(self, s: dict) -> None:
        self.core.velocity_target(float(s["SpeedRef"]), float(s["AccelFeedForward"]))

    def _on_ControllerSelect(self, s: dict) -> None:
        self.core.select_controller(CONTROLLER_NAMES[int(s["Controller"])], gains=GAIN_SOURCES[int(s["GainSource"])])
        self.send_heartbeat()

    def _on_ParamRequest(self, s: dict) -> None:
        op, index, value = int(s["Op"]), int(s["Index"]), float(s["Value"])
        status = ParamStatus.OK
        try:
            if op == 2:
                self.core.write_param(index, value)
            elif op != 1:
                status = ParamStatus.BAD_REQUEST
        except ParamError as exc:
            status = STATUS_OF_ABORT[exc.abort]
        try:
            current = self.core.read_param(index)
        except ParamError as exc:
            status, current = STATUS_OF_ABORT[exc.abort], 0.0
        self._send("ParamResponse", Status=int(status), Op=op if op in (1, 2) else 1, Index=index,
                   Value=float(np.float32(current)))

    def _on_DiagRequest(self, s: dict) -> None:
        index = int(s["Index"])
        value = self.diagnostic(index)
        self._send("DiagResponse", Index=index, Status=int(value is None), Value=value or 0)

    def diagnostic(self, index: int) -> int | None:
        """32-bit diagnostic counter ``index`` (table in dbc/README.md), None if there is none."""
        c = self.core.counters
        totals = {0x0001: c.accepted_total, 0x0002: self.tx_errors, 0x0003: self.core.overruns,
                  0x0004: self.core.late_slices, 0x0005: self.core.slices}
        if index in totals:
            return totals[index] % (1 << 32)
        if DIAG_CLASS_BASE <= index < DIAG_CLASS_BASE + len(DIAG_CLASSES):
            return c.errors[DIAG_CLASSES[index - DIAG_CLASS_BASE]]
        for base, db in ((DIAG_DRIVE_BASE, self.codec.drive_db), (DIAG_BENCH_BASE, self.codec.bench_db)):
            if base <= index < base + 0x20:
                for m in db.messages:
                    if m.frame_id & 0x1F == index - base and m.name in c.accepted:
                        return c.accepted[m.name]
        return None

    def _on_BenchSync(self, s: dict) -> bool:
        if int(s["Ticks"]) % self.core.slice_ticks:
            self.core.counters.error("sync")  # a partial slice would run without supervision: refused
            return False
        return True

    def _on_BenchLoad(self, s: dict) -> None:
        self.core.bench.set_load(float(s["LoadTorque"]), float(s["SineAmplitude"]), float(s["SineFrequency"]),
                                 bool(int(s["SineEnable"])), bool(int(s["SinePhaseReset"])))

    def _on_BenchCogging(self, s: dict) -> None:
        self.core.bench.set_cogging(float(s["Harmonic6Amp"]), float(s["Harmonic12Amp"]))

    def _on_BenchPlantShift(self, s: dict) -> None:
        self.core.bench.set_plant_shift(s["RsFactor"], s["LFactor"], s["PsiFactor"], s["JFactor"], s["BFactor"])

    def _on_BenchNoise(self, s: dict) -> None:
        self.core.bench.set_noise(float(s["SpeedStd"]), float(s["CurrentStd"]), int(s["Seed"]))

    # --- events and time --------------------------------------------------------------------------
    def _on_event(self, event: Event) -> None:
        if isinstance(event, Emergency):
            self._send("Emergency", ErrorCode=event.error_code, ErrorRegister=event.error_register,
                       FaultCode=event.fault_code, DriveTimeMs=(event.time_us // 1000) & 0xFFFFFFFF)
        elif isinstance(event, StateChanged):
            self._send_heartbeat(event.state)
        elif isinstance(event, LimitChanged):
            self.send_heartbeat()

    def run_slice(self) -> None:
        """Run one slice of ticks, then supervise and send the telemetry that is due."""
        self.core.run_slice(self._publish)

    def _publish(self, slice_number: int) -> None:
        for name, period in self._cyclic.items():
            if period and slice_number % period == 0:
                self._send_values(name, self.telemetry(name))  # _send_cyclic, inline: every slice

    def trip(self, code: int) -> None:
        """Open the bridge at once and latch fault ``code`` (lockstep host stalled)."""
        self.core.trip(code)

    def stall(self, code: int) -> None:
        """The lockstep host fell silent with the bridge on (pacing): trip."""
        self.core.trip(code)

    def shutdown(self) -> None:
        """Open the bridge and announce it (on exit of the process)."""
        powered = self.core.powered
        self.core.shutdown()
        if not powered:
            self.send_heartbeat()

    def answer_sync(self, request: SyncRequest) -> None:
        """Answer a lockstep SYNC once its ticks have run."""
        self.send_sync_done(request.sequence)

    def send_sync_done(self, sequence: int) -> None:
        self._send("BenchSyncDone", Sequence=sequence, DriveTimeUs=self.drive_time_us)

    def send_idle(self) -> None:
        """Lockstep with no SYNC: the heartbeat still goes out at its cycle of wall time."""
        self.send_heartbeat()

    # --- sending --------------------------------------------------------------------------------
    def _send(self, name: str, **signals: float | int) -> None:
        self._send_values(name, signals)

    def _send_values(self, name: str, values: dict[str, float | int]) -> None:
        # an MCU sends no NaN: a non-finite value goes out as 0 (the fault code says why)
        isfinite = math.isfinite
        for v in values.values():
            if not isfinite(v):
                values = {k: (v if isfinite(v) else 0) for k, v in values.items()}
                break
        frame = self.codec.encode_saturated_from(name, values)
        try:  # _transmit, inline: every frame of the drive passes here
            self.bus.send(frame)
        except can.CanError:
            self.tx_errors += 1

    def send_heartbeat(self) -> None:
        self._send_heartbeat(self.core.state)

    def _send_heartbeat(self, state: State) -> None:
        self._send("Heartbeat", **self._heartbeat(state))

    def _heartbeat(self, state: State) -> dict[str, float | int]:
        self._alive = (self._alive + 1) % 16
        errors = self.core.counters.errors
        values: dict[str, float | int] = {"State": int(state), "TargetReached": int(self.core.target_reached),
                                          "InternalLimitActive": int(self.core.internal_limit),
                                          "FaultCode": self.core.fault_code,
                                          "Controller": CONTROLLER_NAMES.index(self.drive.controller),
                                          "AliveCounter": self._alive}
        for kind, signal in _HEARTBEAT_COUNTER_SIGNALS.items():
            count = errors[kind] + (errors["format"] if kind == "length" else 0)
            values[signal] = min(count, 255)
        return values

    def mcu_load(self) -> tuple[float, float]:
        """(share of the slice budget used (%), p99 time per tick (µs)) over the last 100 slices."""
        return self.core.mcu_load()

    def telemetry(self, name: str) -> dict[str, float | int]:
        """Signal values of a cyclic message from the current drive state."""
        if name == "Heartbeat":
            return self._heartbeat(self.core.state)
        d = self.drive
        fw = self._fw_columns
        if name == "TelemetrySpeed":
            return {"Speed": float(fw["omega"][0]), "SpeedRef": float(fw["omega_ref"][0])}
        if name == "TelemetryCurrent":
            i_q = float(fw["i_q"][0])
            return {"Iq": i_q, "IqRef": float(fw["i_q_ref"][0]), "Id": float(fw["i_d"][0]),
                    "Torque": i_q * (d.motor_est or d.motor).K_t}
        if name == "BenchStatus":  # before the 10 ms and 100 ms ones: it goes out every slice
            load, speed = self.core.bench.status()
            return {"LoadTorque": load, "TrueSpeed": speed}
        if name == "TelemetryVoltage":
            return {"Vd": float(fw["v_d"][0]), "Vq": float(fw["v_q"][0]), "Vdc": float(self._v_dc[0])}
        if name == "TelemetryTime":
            return {"DriveTimeUs": self.drive_time_us, "TickCounter": d.ticks & 0xFFFF}
        if name == "McuStatus":
            load_pct, p99 = self.core.mcu_load()
            return {"TickLoadPct": load_pct, "Overruns": min(self.core.overruns, 0xFFFF),
                    "LateSlices": min(self.core.late_slices, 0xFFFF), "TickUsP99": p99}
        raise ConfigError(f'no telemetry source for cyclic message "{name}"')
