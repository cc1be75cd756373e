"""The host supervisor: brings a drive up over CAN, plays a scenario, logs every frame, brings it down.

Every frame the host sends or receives goes to a python-can writer (candump ``.log`` by default;
``.asc``/``.blf`` by the file's suffix). Time stamps:

- ``lockstep``: drive time. A frame sent before SYNC k is stamped with the drive time at the start
  of slice k, frames the drive sends during the slice with the drive time at its end, all offset by
  the wall-clock epoch of the run. A lockstep log therefore replays at the real rate.
- ``realtime``: the interface's receive time stamps and the wall clock at send.

A sidecar ``<log>.meta.json`` records the scenario, the controller, the node id and ``t0``, the
log time stamp of scenario time zero, so ``pmsm-host analyze`` can rebuild the run from the log.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path

import can
import numpy as np

from firmware_sim.can_node.cia402 import Controlword, State
from firmware_sim.can_node.database import Codec, Decoded, FrameError
from firmware_sim.config import CONTROLLER_NAMES, GAIN_SOURCES
from firmware_sim.core.faults import FAULT_NAMES as CORE_FAULT_NAMES
from host.errors import HostError
from host.scenario import Scenario
from host.simulate import scenario_inputs

FAULT_NAMES = CORE_FAULT_NAMES
"""Fault names by ``Heartbeat.FaultCode`` (the drive core's table)."""


@dataclass(frozen=True, slots=True)
class SupervisorCfg:
    """Timing of the host side (drive-time seconds unless stated)."""

    pacing: str = "lockstep"
    node_id: int = 1
    tick_hz: int = 10_000
    setpoint_period_s: float = 0.010
    command_period_s: float = 0.050
    reply_timeout_s: float = 5.0
    """Wall seconds to wait for a SYNC answer or a state change before giving up."""
    stop_timeout_s: float = 2.0
    """Drive seconds allowed for the quick stop at the end."""

    @property
    def slice_ticks(self) -> int:
        """Ticks per SYNC: one 1 ms slice."""
        return self.tick_hz // 1000

    @property
    def slice_s(self) -> float:
        return 1e-3


_PROFILE_CHUNK = 10_000
"""Slices of the profile evaluated at once (10 s at 1 ms)."""

LOG_SUFFIXES = (".log", ".asc", ".blf")
"""Log formats that python-can both writes and reads back, so ``analyze`` can use them."""


def check_log_suffix(path: Path) -> None:
    """HostError unless the log's suffix is one python-can writes and reads back."""
    if path.suffix.lower() not in LOG_SUFFIXES:
        raise HostError(f"{path}: log format {path.suffix or '(none)'!r} is not supported; use one of "
                        f"{', '.join(LOG_SUFFIXES)}")


def meta_path(log_path: Path) -> Path:
    """Sidecar file with the run's metadata, next to the log."""
    return log_path.with_name(log_path.name + ".meta.json")


_MAX_SLOPE = 30_000.0
"""|SpeedSetpoint.AccelFeedForward| the DBC allows (rad/s²)."""


def _slice_slope(ref: np.ndarray, rate: np.ndarray, j: int, slice_s: float) -> float:
    """Slope (rad/s²) to send with the reference of slice j: the drive interpolates ref[j] + slope·τ.

    On a ramp (rate at the slice start or end not 0) it is the secant to the next slice start, so a ramp
    that starts or ends inside the slice is reproduced at the slice ends; otherwise (a constant, or a
    step, whose secant would be an impulse) it is the profile's rate.
    """
    if (rate[j] or rate[j + 1]) and j + 1 < len(ref):
        secant = (float(ref[j + 1]) - float(ref[j])) / slice_s
        if abs(secant) <= _MAX_SLOPE:
            return secant
    return float(rate[j])


class Supervisor:
    """Host end of one drive on one bus.

    Parameters
    ----------
    bus : can.BusABC
        Any python-can bus. The host ignores frames it sent itself if the interface echoes them.
    log_path : Path
        Where every frame is logged (suffix picks the format).
    cfg : SupervisorCfg
        Pacing and timing.
    log_channel : str
        Interface name written into candump logs.
    """

    def __init__(self, bus: can.BusABC, log_path: Path, cfg: SupervisorCfg | None = None,
                 log_channel: str = "vcan0") -> None:
        self.bus = bus
        self.cfg = cfg or SupervisorCfg()
        self.codec = Codec(self.cfg.node_id)
        self.log_path = Path(log_path)
        check_log_suffix(self.log_path)
        self.log_path.parent.mkdir(parents=True, exist_ok=True)
        kwargs = {"channel": log_channel} if self.log_path.suffix.lower() == ".log" else {}
        try:
            self._writer = can.Logger(str(self.log_path), **kwargs)
        except ValueError as exc:
            raise HostError(f"cannot log to {self.log_path}: {exc}") from None
        self._log_channel = log_channel
        self._own = {m.name for db in (self.codec.drive_db, self.codec.bench_db) for m in db.messages
                     if "Host" in m.senders}
        self.epoch = float(int(time.time()))  # whole seconds: lockstep stamps are then exact µs in the log
        self.drive_time_s = 0.0
        self.state: State | None = None
        self.fault_code = 0
        self.heartbeat: dict[str, float | int] = {}
        self.frames_logged = 0
        self.first_stamp: float | None = None
        self.rx_undecodable = 0
        self._seq = 0
        self._closed = False
        self._rt_deadline: float | None = None
        self.param_replies: dict[int, tuple[int, float]] = {}

    # --- logging and sending --------------------------------------------------------------------
    def _stamp(self) -> float:
        return self.epoch + self.drive_time_s if self.cfg.pacing == "lockstep" else time.time()

    def _log(self, msg: can.Message, timestamp: float, is_rx: bool) -> None:
        entry = can.Message(timestamp=timestamp, arbitration_id=msg.arbitration_id, is_extended_id=msg.is_extended_id,
                            is_remote_frame=msg.is_remote_frame, is_error_frame=msg.is_error_frame, dlc=msg.dlc,
                            data=msg.data, is_rx=is_rx, channel=self._log_channel)
        self._writer.on_message_received(entry)
        if self.first_stamp is None:
            self.first_stamp = timestamp
        self.frames_logged += 1

    def send(self, name: str, **signals: float | int | str) -> None:
        """Encode (with E2E where the DBC has it), send and log one message."""
        msg = self.codec.encode(name, **signals)
        try:
            self.bus.send(msg, timeout=0.5)
        except can.CanError as exc:
            raise HostError(f'cannot send "{name}" on the bus: {exc}') from None
        self._log(msg, self._stamp(), is_rx=False)

    def _decode(self, msg: can.Message) -> Decoded | FrameError | None:
        """Decode a received frame once (no E2E check: the host only reads the drive's frames)."""
        return self.codec.decode_or_error(msg, e2e=False)

    def _take(self, msg: can.Message, timestamp: float, decoded: Decoded | FrameError | None) -> str | None:
        """Log a received frame (decoded by :meth:`_decode`) and track the drive's state; returns its name."""
        if isinstance(decoded, FrameError):
            if decoded.name in self._own:
                return None
            self.rx_undecodable += 1
            self._log(msg, timestamp, is_rx=True)
            return None
        if decoded is not None and decoded.name in self._own:
            return None  # our own frame echoed back (udp_multicast does this)
        self._log(msg, timestamp, is_rx=True)
        if decoded is None:
            return None
        if decoded.name == "Heartbeat":
            self.heartbeat = decoded.signals
            self.state = State(int(decoded.signals["State"]))
            self.fault_code = int(decoded.signals["FaultCode"])
        elif decoded.name == "ParamResponse":
            self.param_replies[int(decoded.signals["Index"])] = (int(decoded.signals["Status"]),
                                                                 float(decoded.signals["Value"]))
        return decoded.name

    # --- advancing time ---------------------------------------------------------------------------
    def advance(self, slices: int = 1) -> None:
        """Let ``slices`` slices of drive time pass: SYNC in lockstep, sleep (receiving) in real time."""
        if self.cfg.pacing == "lockstep":
            for _ in range(slices):
                self._sync()
        else:  # absolute deadlines, so per-slice overhead does not accumulate as drift
            now = time.monotonic()
            if self._rt_deadline is None or now - self._rt_deadline > 0.1:
                self._rt_deadline = now
            self._rt_deadline += slices * self.cfg.slice_s
            while (left := self._rt_deadline - time.monotonic()) > 0:
                self.poll(left)
            self.poll(0.0)
            self.drive_time_s += slices * self.cfg.slice_s

    def poll(self, timeout: float = 0.0) -> None:
        """Receive and log what has arrived (real time)."""
        msg = self.bus.recv(timeout=timeout)
        while msg is not None:
            self._take(msg, msg.timestamp or time.time(), self._decode(msg))
            msg = self.bus.recv(timeout=0.0)

    def _sync(self) -> None:
        self._seq = (self._seq + 1) & 0xFFFF
        self.send("BenchSync", Ticks=self.cfg.slice_ticks, Sequence=self._seq)
        pending: list[tuple[can.Message, Decoded | FrameError | None]] = []
        deadline = time.monotonic() + self.cfg.reply_timeout_s
        while True:
            msg = self.bus.recv(timeout=max(0.0, deadline - time.monotonic()))
            if msg is None:
                raise HostError(f"the drive (node {self.cfg.node_id}) did not answer SYNC {self._seq} within "
                                f"{self.cfg.reply_timeout_s} s: is it running with --pacing lockstep?")
            decoded = self._decode(msg)
            pending.append((msg, decoded))
            if (isinstance(decoded, Decoded) and decoded.name == "BenchSyncDone"
                    and int(decoded.signals["Sequence"]) == self._seq):
                break
        self.drive_time_s += self.cfg.slice_s
        stamp = self._stamp()
        for m, d in pending:
            self._take(m, stamp, d)
        self.drive_time_s = float(decoded.signals["DriveTimeUs"]) * 1e-6  # the drive's own clock

    def wait_for_state(self, wanted: State, max_slices: int) -> bool:
        """Advance until the drive reports ``wanted`` (True) or ``max_slices`` pass (False)."""
        for _ in range(max_slices):
            if self.state == wanted:
                return True
            self.advance(1)
        return self.state == wanted

    def read_param(self, index: int) -> float:
        """Read a drive parameter by index (ParamRequest/ParamResponse); raises HostError on refusal."""
        self.param_replies.pop(index, None)
        self.send("ParamRequest", Op=1, Index=index, Value=0.0)
        for _ in range(self._reply_slices(1)):
            self.advance(1)
            if index in self.param_replies:
                status, value = self.param_replies[index]
                if status != 0:
                    raise HostError(f"the drive refused to read parameter {index:#06x} (status {status})")
                return value
        raise HostError(f"the drive did not answer a read of parameter {index:#06x}")

    # --- the run ----------------------------------------------------------------------------------
    def bring_up(self, controller: str, gains: str = "equations") -> None:
        """Check the drive's tick, select the controller and walk the CiA 402 states to operation enabled."""
        tick_hz = int(round(self.read_param(0x0010)))
        if tick_hz != self.cfg.tick_hz:
            raise HostError(f"the drive ticks at {tick_hz} Hz, the host was set up for {self.cfg.tick_hz} Hz")
        self.send("ControllerSelect", Controller=CONTROLLER_NAMES.index(controller),
                  GainSource=GAIN_SOURCES.index(gains))
        self.send("SpeedSetpoint", SpeedRef=0.0, AccelFeedForward=0)
        if self.state == State.FAULT:
            self.send("Command", Controlword=int(Controlword.DISABLE_VOLTAGE))
            self.advance(1)
            self.send("Command", Controlword=int(Controlword.FAULT_RESET))
        for cw, wanted in ((Controlword.SHUTDOWN, State.READY_TO_SWITCH_ON),
                           (Controlword.SWITCH_ON, State.SWITCHED_ON),
                           (Controlword.ENABLE_OPERATION, State.OPERATION_ENABLED)):
            self.send("Command", Controlword=int(cw))
            if not self.wait_for_state(wanted, max_slices=self._reply_slices()):
                raise HostError(f"the drive did not reach {wanted.name} (state {self._state_text()})")

    def _reply_slices(self, wall_factor: float = 1.0) -> int:
        return max(1, int(round(self.cfg.reply_timeout_s * wall_factor / self.cfg.slice_s)))

    def _state_text(self) -> str:
        if self.state is None:
            return "unknown: no heartbeat received"
        fault = FAULT_NAMES[self.fault_code] if self.fault_code < len(FAULT_NAMES) else str(self.fault_code)
        return f"{self.state.name}, fault {fault}"

    def play(self, sc: Scenario, progress: object | None = None) -> float:
        """Play the scenario's speed and bench profiles slice by slice; returns t0 (log time of t = 0)."""
        n = int(round(sc.duration_s / self.cfg.slice_s))
        shifts = {int(round(s.t_s / self.cfg.slice_s)): s for s in sc.param_shifts}
        sine_k = int(round(sc.sine_load.t_s / self.cfg.slice_s)) if sc.sine_load is not None else -1
        t0 = self._stamp()
        last_setpoint: tuple[float, int] | None = None
        last_setpoint_k = last_command_k = -10**9
        last_load = None
        per_setpoint = max(1, int(round(self.cfg.setpoint_period_s / self.cfg.slice_s)))
        per_command = max(1, int(round(self.cfg.command_period_s / self.cfg.slice_s)))
        self.send("BenchNoise", SpeedStd=sc.noise.speed_std_rad_s, CurrentStd=sc.noise.current_std_a,
                  Seed=sc.noise.seed)
        amps = dict(sc.cogging.amplitudes_nm) if sc.cogging is not None else {}
        self.send("BenchCogging", Harmonic6Amp=amps.get(6, 0.0), Harmonic12Amp=amps.get(12, 0.0))
        for k in range(n):
            j = k % _PROFILE_CHUNK
            if j == 0:  # the profile is evaluated a chunk at a time: memory stays flat on long runs
                t = np.arange(k, min(n, k + _PROFILE_CHUNK) + 1) * self.cfg.slice_s  # + the next slice start
                ref, rate, load = scenario_inputs(sc, t)
            setpoint = (round(float(ref[j]), 3), int(round(_slice_slope(ref, rate, j, self.cfg.slice_s))))
            if setpoint != last_setpoint or k - last_setpoint_k >= per_setpoint:
                self.send("SpeedSetpoint", SpeedRef=setpoint[0], AccelFeedForward=setpoint[1])
                last_setpoint, last_setpoint_k = setpoint, k
            if k - last_command_k >= per_command:
                self.send("Command", Controlword=int(Controlword.ENABLE_OPERATION))
                last_command_k = k
            if load[j] != last_load or k == sine_k:
                sine = sc.sine_load if sc.sine_load is not None and k >= sine_k else None
                self.send("BenchLoad", LoadTorque=float(load[j]),
                          SineAmplitude=sine.amplitude_nm if sine else 0.0,
                          SineFrequency=sine.freq_hz if sine else 0.0, SineEnable=int(sine is not None),
                          SinePhaseReset=int(k == sine_k))
                last_load = load[j]
            if k in shifts:
                s = shifts[k]
                self.send("BenchPlantShift", RsFactor=s.R_s, LFactor=s.L, PsiFactor=s.psi_f, JFactor=s.J, BFactor=s.B)
            self.advance(1)
            if progress is not None:
                progress.update(1)  # type: ignore[attr-defined]
            if self.state is not None and self.state != State.OPERATION_ENABLED:
                raise HostError(f"the drive left operation enabled at t = {t[j]:.3f} s: {self._state_text()}")
        return t0

    def bring_down(self) -> None:
        """Quick stop (ramp to standstill), then disable voltage. Safe to call more than once."""
        if self.state in (State.OPERATION_ENABLED, State.QUICK_STOP_ACTIVE):
            self.send("Command", Controlword=int(Controlword.QUICK_STOP))
            self.wait_for_state(State.SWITCH_ON_DISABLED,
                                max_slices=int(round(self.cfg.stop_timeout_s / self.cfg.slice_s)))
        self.send("Command", Controlword=int(Controlword.DISABLE_VOLTAGE))
        self.advance(1)

    def write_meta(self, sc: Scenario, controller: str, t0: float | None, **extra: object) -> Path:
        """Write the sidecar metadata that ``analyze`` reads."""
        meta = {"scenario": str(sc.path), "scenario_name": sc.name, "controller": controller,
                "node_id": self.cfg.node_id, "pacing": self.cfg.pacing, "t0": t0,
                "t0_after_first_frame_s": (None if t0 is None or self.first_stamp is None
                                           else round(t0 - self.first_stamp, 6)),
                "duration_s": sc.duration_s,
                "slice_s": self.cfg.slice_s, **extra}
        path = meta_path(self.log_path)
        path.write_text(json.dumps(meta, indent=2) + "\n", encoding="utf-8")
        return path

    def close(self) -> None:
        """Flush and close the log (idempotent)."""
        if not self._closed:
            self._closed = True
            self._writer.stop()
