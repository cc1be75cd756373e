"""The host supervisor: brings a drive up over CAN, plays a scenario, logs every frame, brings it down.

Every frame the host sends or receives goes to a python-can writer (candump ``.log`` by default;
``.asc``/``.blf`` by the file's suffix). Time stamps:

- ``lockstep``: drive time. A frame the host sends before slice k is stamped with the drive time at
  the start of slice k, frames the drive sends during the slice with the drive time at its end, all
  offset by the wall-clock epoch of the run. A lockstep log therefore replays at the real rate. On the
  embedded link one SYNC covers several slices while the host sends nothing in between
  (:attr:`SupervisorCfg.max_sync_slices`); the link says which slice each drive frame belongs to, so
  the log is that of one SYNC per slice without the extra SYNCs.
- ``realtime``: the interface's receive time stamps and the wall clock at send.

A sidecar ``<log>.meta.json`` records the scenario, the controller, the node id and ``t0``, the
log time stamp of scenario time zero, so ``pmsm-host analyze`` can rebuild the run from the log.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import can
import numpy as np

from firmware_sim.can_node.cia402 import Controlword, State
from firmware_sim.can_node.database import Codec, FrameError
from firmware_sim.config import CONTROLLER_NAMES, GAIN_SOURCES
from host.canlog_writer import FrameLog
from host.errors import HostError
from host.limits import check_drive_limits
from host.scenario import Scenario
from host.simulate import FAULT_NAMES, scenario_inputs

RX_ERROR_SIGNALS = ("RxCrcErrors", "RxCounterErrors", "RxLengthErrors", "RxRangeErrors", "RxUnknownFrames")
"""The drive's receive-error counters in its heartbeat: a rise while the host plays means it refused our frames."""

READBACK = {"current_limit_a": 0x0001, "speed_limit_rad_s": 0x0004, "tick_hz": 0x0010,
            "speed_loop_divider": 0x0011, "v_dc_v": 0x0012}
"""Parameters read from the drive at bring-up (the drive owns them; the meta records what it said)."""


FIRST_SYNC_RESEND_S = 0.5
"""Wall seconds after which the first SYNC of a session, unanswered, is sent once more."""


Received = tuple[str, dict[str, float | int]]
"""A frame of the drive as the host reads it: (message name, signals), from :meth:`Codec.decode_signals`."""


class LogWriteError(HostError):
    """Writing the log failed (disk full, I/O error); the message names the file."""


@dataclass(frozen=True)
class Profile:
    """A scenario's commands per 1 ms slice, computed before bring-up (the run must not wait for the host).

    ``ref`` (rad/s, rounded to the DBC's 0.001), ``rate`` (the slope sent with it, rad/s², whole),
    ``load`` (N·m) per slice;
    ``sine_k`` the slice where the sinusoidal load starts (-1: none); ``shifts`` parameter shifts by slice.
    """

    ref: np.ndarray
    rate: np.ndarray
    load: np.ndarray
    sine_k: int
    shifts: Mapping[int, object]
    slice_s: float

    @property
    def slices(self) -> int:
        return int(self.ref.size)


MAX_SLOPE_RAD_S2 = 30_000.0
"""|SpeedSetpoint.AccelFeedForward| the DBC allows (rad/s²)."""


def plan_profile(sc: Scenario, slice_s: float = 1e-3) -> Profile:
    """Evaluate the scenario's profiles for every slice of the run (vectorised, fast for many events).

    The slope sent with each slice's reference is what the drive interpolates over the slice
    (ref + slope·τ): on a ramp (rate not 0 at the slice's start or end) the secant to the next slice
    start, so a ramp that starts or ends inside a slice is reproduced at the slice ends; otherwise (a
    constant, or a step, whose secant would be an impulse) the profile's rate.
    """
    n = int(round(sc.duration_s / slice_s))
    t = np.arange(n + 1) * slice_s  # + the start of the slice after the last
    ref, rate, load = scenario_inputs(sc, t)
    secant = np.diff(ref) / slice_s
    ramping = (rate[:-1] != 0) | (rate[1:] != 0)
    slope = np.where(ramping & (np.abs(secant) <= MAX_SLOPE_RAD_S2), secant, rate[:-1])
    return Profile(ref=np.round(ref[:-1], 3), rate=np.round(slope), load=load[:-1],
                   sine_k=int(round(sc.sine_load.t_s / slice_s)) if sc.sine_load is not None else -1,
                   shifts={int(round(s.t_s / slice_s)): s for s in sc.param_shifts}, slice_s=slice_s)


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
    max_sync_slices: int = 50
    """Most slices one lockstep ``BenchSync`` covers while the host has nothing to send in between
    (1: one SYNC per slice, the log of before). Used only on a bus whose frames name their slice
    (``slice_stamps``: the embedded lockstep link), so every frame keeps the time stamp of a
    one-slice-per-SYNC run; on any other bus a SYNC covers one slice."""

    def __post_init__(self) -> None:
        if not 1 <= self.max_sync_slices <= 0xFFFF // max(1, self.slice_ticks):
            raise HostError(f"max_sync_slices must be 1..{0xFFFF // max(1, self.slice_ticks)} (BenchSync.Ticks is "
                            f"16 bits), got {self.max_sync_slices}")

    @property
    def slice_ticks(self) -> int:
        """Ticks per SYNC: one 1 ms slice."""
        return self.tick_hz // 1000

    @property
    def slice_s(self) -> float:
        return 1e-3


LOG_SUFFIXES = (".log", ".asc", ".blf")
"""Log formats that python-can both writes and reads back, so ``analyze`` can use them."""


def check_log_suffix(path: Path) -> None:
    """HostError unless the log's suffix is one python-can writes and reads back."""
    if path.suffix.lower() not in LOG_SUFFIXES:
        raise HostError(f"{path}: log format {path.suffix or '(none)'!r} is not supported; use one of "
                        f"{', '.join(LOG_SUFFIXES)}")


def open_frame_log(log_path: Path, channel: str) -> can.Logger:
    """python-can's writer for ``log_path`` (format by suffix; candump lines name ``channel``), its folder made.

    Raises HostError when python-can cannot write there.
    """
    log_path.parent.mkdir(parents=True, exist_ok=True)
    kwargs = {"channel": channel} if log_path.suffix.lower() == ".log" else {}
    try:
        return can.Logger(str(log_path), **kwargs)
    except ValueError as exc:
        raise HostError(f"cannot log to {log_path}: {exc}") from None


def meta_path(log_path: Path) -> Path:
    """Sidecar file with the run's metadata, next to the log."""
    return log_path.with_name(log_path.name + ".meta.json")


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
    codec : Codec, optional
        The codec of an earlier session with the same drive: its E2E counters continue, so the drive
        does not reject the first frames of this session as a counter jump (several controllers in
        one ``run``).
    """

    def __init__(self, bus: can.BusABC, log_path: Path, cfg: SupervisorCfg | None = None,
                 log_channel: str = "vcan0", codec: Codec | None = None) -> None:
        self.bus = bus
        self.cfg = cfg or SupervisorCfg()
        if codec is not None and codec.node_id != self.cfg.node_id:
            raise HostError(f"codec of node {codec.node_id} handed to the supervisor of node {self.cfg.node_id}")
        self.codec = codec or Codec(self.cfg.node_id)
        self.log_path = Path(log_path)
        check_log_suffix(self.log_path)
        self._writer = open_frame_log(self.log_path, log_channel)
        self._frames = FrameLog(self._writer, log_channel)
        self._log_channel = log_channel
        self._own = {m.name for db in (self.codec.drive_db, self.codec.bench_db) for m in db.messages
                     if "Host" in m.senders}
        self.epoch = float(int(time.time()))  # whole seconds: lockstep stamps are then exact µs in the log
        self.drive_time_s = 0.0
        self.state: State | None = None
        self.fault_code = 0
        self.heartbeat: dict[str, float | int] = {}
        self.first_stamp: float | None = None
        self.rx_undecodable = 0
        self.frames_received = 0
        self._seq = 0
        self._closed = False
        self._rt_deadline: float | None = None
        self.param_replies: dict[int, tuple[int, float]] = {}
        self.t0: float | None = None
        """Log time stamp of scenario time zero, set when playback starts (also for an interrupted run)."""
        self.log_error: OSError | None = None
        self.readback: dict[str, float] = {}
        self._silent = False
        self._synced = False
        self._rx_errors_base: dict[str, int] | None = None
        self._slice_stamps = self.cfg.pacing == "lockstep" and getattr(bus, "slice_stamps", False) is True
        self.sync_slices = self.cfg.max_sync_slices if self._slice_stamps else 1
        """Most slices per SYNC on this bus (see :attr:`SupervisorCfg.max_sync_slices`)."""
        self._state_stamp: float | None = None

    @property
    def frames_logged(self) -> int:
        """Frames written to the log so far (sent and received); exact also when a signal ended the run."""
        return self._frames.written

    # --- logging and sending --------------------------------------------------------------------
    def _stamp(self) -> float:
        return self.epoch + self.drive_time_s if self.cfg.pacing == "lockstep" else time.time()

    def _log(self, msg: can.Message, timestamp: float, is_rx: bool) -> None:
        if self.log_error is not None:
            return  # logging failed earlier: keep driving (bring-down must complete), stop writing
        try:
            self._frames.write(msg, timestamp, is_rx)
        except OSError as exc:
            self.log_error = exc
            raise LogWriteError(f"{self.log_path}: cannot write the log: {exc}") from None
        if self.first_stamp is None:
            self.first_stamp = timestamp

    def send(self, name: str, **signals: float | int | str) -> None:
        """Encode (with E2E where the DBC has it), send and log one message."""
        msg = self.codec.encode(name, **signals)
        try:
            self.bus.send(msg, timeout=0.5)
        except can.CanError as exc:
            raise HostError(f'cannot send "{name}" on the bus: {exc}') from None
        self._log(msg, self._stamp(), is_rx=False)

    def _decode(self, msg: can.Message) -> Received | FrameError | None:
        """Decode a received frame once (no E2E check: the host only reads the drive's frames)."""
        try:
            return self.codec.decode_signals(msg)
        except FrameError as exc:
            return exc

    def _take(self, msg: can.Message, timestamp: float, decoded: Received | FrameError | None) -> str | None:
        """Log a received frame (decoded by :meth:`_decode`) and track the drive's state; returns its name."""
        if type(decoded) is tuple:  # the common case first: a frame of the drive, decoded
            name, signals = decoded
            if name in self._own:
                return None  # our own frame echoed back (udp_multicast does this)
            self._log(msg, timestamp, is_rx=True)
            self.frames_received += 1
            if name == "Heartbeat" or name == "ParamResponse":
                self._track(name, signals, timestamp)
            return name
        if isinstance(decoded, FrameError):
            if decoded.name in self._own:
                return None
            self.rx_undecodable += 1
            self._log(msg, timestamp, is_rx=True)
            return None
        if decoded is None:
            self._log(msg, timestamp, is_rx=True)
            self.frames_received += 1
            return None
        raise TypeError(f"not a decoded frame: {decoded!r}")  # pragma: no cover - _decode returns no other

    def _track(self, name: str, signals: dict[str, float | int], timestamp: float) -> None:
        """The drive's state from its Heartbeat, parameter answers from ParamResponse."""
        if name == "Heartbeat":
            self.heartbeat = signals
            state = State(int(signals["State"]))
            if state != self.state:
                self._state_stamp = timestamp
            self.state = state
            self.fault_code = int(signals["FaultCode"])
            if self._rx_errors_base is None:
                self._rx_errors_base = self.rx_error_counts()
        elif name == "ParamResponse":
            self.param_replies[int(signals["Index"])] = (int(signals["Status"]), float(signals["Value"]))

    # --- advancing time ---------------------------------------------------------------------------
    def advance(self, slices: int = 1) -> None:
        """Let ``slices`` slices of drive time pass: SYNC in lockstep, sleep (receiving) in real time."""
        if self.cfg.pacing == "lockstep":
            while slices > 0:
                covered = min(slices, self.sync_slices)
                self._sync(covered)
                slices -= covered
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

    def _sync(self, slices: int = 1) -> None:
        """``slices`` lockstep slices: one SYNC, then every frame up to its BenchSyncDone.

        Received frames are stamped with the drive time at the end of the slice they belong to: on a
        bus whose frames name their slice (``slice_stamps``) that slice's end, otherwise that of the next
        BenchSyncDone (from the drive's own clock: a SYNC then covers one slice), so a late answer to an
        earlier, interrupted SYNC keeps its own time. Whatever ends the wait (an answer, a time-out, a
        signal), every frame received is logged.
        """
        self._seq = (self._seq + 1) & 0xFFFF
        ticks = slices * self.cfg.slice_ticks
        self.send("BenchSync", Ticks=ticks, Sequence=self._seq)
        bus = self.bus
        tagged = self._slice_stamps
        epoch = self.epoch
        pending: list[tuple[can.Message, Received | FrameError | None]] = []
        deadline = time.monotonic() + self.cfg.reply_timeout_s
        # the session's first SYNC may be an E2E counter jump for a drive that served another session:
        # rejected, after which the drive resynchronises; it is sent once more if no answer comes soon
        resend_at = time.monotonic() + FIRST_SYNC_RESEND_S if not self._synced else None
        sync_done_id = self.codec.frame_id("BenchSyncDone")
        decode = self.codec.decode_signals  # :meth:`_decode`, inline: once per frame
        try:
            while True:
                msg = bus.recv(timeout=0.0)  # in lockstep on the link the answers are already waiting
                if msg is None:
                    wait = deadline if resend_at is None else min(deadline, resend_at)
                    msg = bus.recv(timeout=max(0.0, wait - time.monotonic()))
                if msg is None and resend_at is not None and time.monotonic() < deadline:
                    resend_at = None
                    self.send("BenchSync", Ticks=ticks, Sequence=self._seq)
                    continue
                if msg is None:
                    self._silent = True
                    raise HostError(f"the drive (node {self.cfg.node_id}) did not answer SYNC {self._seq} within "
                                    f"{self.cfg.reply_timeout_s:g} s: is it running with --pacing lockstep?")
                try:
                    decoded: Received | FrameError | None = decode(msg)
                except FrameError as exc:
                    decoded = exc
                slice_end_us = bus.last_slice_end_us if tagged else None  # type: ignore[attr-defined]
                if slice_end_us is not None:  # its slice has ended: log it now, with that slice's end
                    self._take(msg, epoch + float(slice_end_us) * 1e-6, decoded)
                    continue
                if msg.arbitration_id == sync_done_id and isinstance(decoded, tuple) \
                        and decoded[0] == "BenchSyncDone":
                    done = decoded[1]
                    self.drive_time_s = float(done["DriveTimeUs"]) * 1e-6  # the drive's own clock
                    stamp = self._stamp()
                    for m, d in pending:
                        self._take(m, stamp, d)
                    pending.clear()
                    self._take(msg, stamp, decoded)
                    if int(done["Sequence"]) == self._seq:
                        self._synced = True
                        return
                else:
                    pending.append((msg, decoded))
        finally:
            stamp = self._stamp()
            for m, d in pending:
                self._take(m, stamp, d)

    def wait_for_state(self, wanted: State, max_slices: int, controlword: Controlword | None = None) -> bool:
        """Advance until the drive reports ``wanted`` (True) or ``max_slices`` pass (False).

        With ``controlword``, the Command stream stays on its cycle while waiting (``command_period_s``, the
        DBC's "at least every 50 ms"): that controlword is sent again each period.
        """
        per_command = max(1, int(round(self.cfg.command_period_s / self.cfg.slice_s)))
        for k in range(1, max_slices + 1):
            if self.state == wanted:
                return True
            self.advance(1)
            if controlword is not None and k % per_command == 0 and self.state != wanted:
                self.send("Command", Controlword=int(controlword))
        return self.state == wanted

    def read_param(self, index: int, name: str = "") -> float:
        """Read a drive parameter by index (ParamRequest/ParamResponse); raises HostError on refusal or silence."""
        self.param_replies.pop(index, None)
        what = f"parameter {index:#06x}" + (f" ({name})" if name else "")
        self.send("ParamRequest", Op=1, Index=index, Value=0.0)
        started = time.monotonic()
        while time.monotonic() - started < self.cfg.reply_timeout_s:
            self.advance(1)
            if index in self.param_replies:
                status, value = self.param_replies[index]
                if status != 0:
                    raise HostError(f"the drive refused to read {what} (status {status})")
                return value
        self._silent = not self.frames_received
        heard = (f"heard {self.frames_received} frames of node {self.cfg.node_id} but no answer" if self.frames_received
                 else f"no frame of node {self.cfg.node_id} at all")
        raise HostError(f"the drive did not answer a read of {what} within {time.monotonic() - started:.1f} s "
                        f"({heard}): is pmsm-drive running on this interface and channel with --node-id "
                        f"{self.cfg.node_id}?")

    # --- the run ----------------------------------------------------------------------------------
    def bring_up(self, controller: str, gains: str = "equations", sc: Scenario | None = None,
                 expect: Mapping[str, float] | None = None) -> None:
        """Read the drive's settings, check them (and ``sc``'s speeds against its limit), select the
        controller and walk the CiA 402 states to operation enabled.

        ``expect`` maps settings of :data:`READBACK` to the values the run was set up for; a drive that
        reports another value fails the bring-up (the meta records what the drive said, in ``readback``).
        """
        if self.cfg.pacing == "lockstep":
            self._prime_e2e(controller, gains)
        for key, index in READBACK.items():
            self.readback[key] = self.read_param(index, key)
        tick_hz = int(round(self.readback["tick_hz"]))
        if tick_hz != self.cfg.tick_hz:
            raise HostError(f"the drive ticks at {tick_hz} Hz, the host was set up for {self.cfg.tick_hz} Hz")
        for key, wanted in (expect or {}).items():
            have = self.readback[key]
            if abs(have - float(wanted)) > 1e-4 * max(1.0, abs(float(wanted))):
                raise HostError(f"the drive reports {key} = {have:g}, the run asks for {wanted:g}: start pmsm-drive "
                                f"with --set {key}={wanted:g}, or drop the setting")
        if sc is not None:
            check_drive_limits(sc, self.readback["speed_limit_rad_s"])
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
        if self.heartbeat.get("Controller") is not None:
            self.readback["controller"] = CONTROLLER_NAMES[int(self.heartbeat["Controller"])]
        self._rx_errors_base = self.rx_error_counts()  # refusals count from here (the heartbeat of the enable)

    def _prime_e2e(self, controller: str, gains: str) -> None:
        """Send each E2E-protected message once with a harmless payload before the real ones.

        A lockstep drive that served an earlier host session has not run since, so its E2E receivers
        still expect that session's counters: the first frame of each message from this session is a
        counter jump, rejected (and counted), after which the receiver resynchronises and takes the
        next. These frames take that rejection; accepted instead (a fresh drive), they change nothing:
        bridge off, zero setpoint and bench inputs, the controller about to be selected, a read.
        ``BenchSync`` is not primed (a SYNC always advances time): the session's first SYNC is sent
        again if its answer does not come at once (see :meth:`_sync`). The refusals happen before the
        enable, from which :meth:`refused_frames` counts.
        """
        harmless: dict[str, dict[str, float | int]] = {
            "Command": {"Controlword": int(Controlword.DISABLE_VOLTAGE)},
            "SpeedSetpoint": {"SpeedRef": 0.0, "AccelFeedForward": 0},
            "ControllerSelect": {"Controller": CONTROLLER_NAMES.index(controller),
                                 "GainSource": GAIN_SOURCES.index(gains)},
            "ParamRequest": {"Op": 1, "Index": READBACK["tick_hz"], "Value": 0.0},
            "BenchLoad": {"LoadTorque": 0.0, "SineAmplitude": 0.0, "SineFrequency": 0.0, "SineEnable": 0,
                          "SinePhaseReset": 0},
            "BenchCogging": {"Harmonic6Amp": 0.0, "Harmonic12Amp": 0.0},
            "BenchNoise": {"SpeedStd": 0.0, "CurrentStd": 0.0, "Seed": 0},
            "BenchPlantShift": {"RsFactor": 1.0, "LFactor": 1.0, "PsiFactor": 1.0, "JFactor": 1.0, "BFactor": 1.0},
        }
        for name, signals in harmless.items():
            if name in self.codec.message_names and self.codec.is_protected(name):
                self.send(name, **signals)

    def rx_error_counts(self) -> dict[str, int]:
        """The drive's receive-error counters from its last heartbeat."""
        return {k: int(self.heartbeat.get(k, 0)) for k in RX_ERROR_SIGNALS}

    def refused_frames(self) -> dict[str, int]:
        """Rise of each receive-error counter since the drive was enabled (frames of the run it refused)."""
        if self._rx_errors_base is None:
            return {}
        now = self.rx_error_counts()
        return {k: now[k] - self._rx_errors_base[k] for k in now if now[k] > self._rx_errors_base[k]}

    def check_refusals(self) -> None:
        """HostError if the drive refused any of the host's frames during this run."""
        refused = self.refused_frames()
        if refused:
            what = ", ".join(f"{k} +{v}" for k, v in refused.items())
            raise HostError(f"the drive refused frames of the host by t = {self.drive_time_s:.3f} s ({what}); "
                            "the run did not do what the scenario asks")

    def _reply_slices(self, wall_factor: float = 1.0) -> int:
        return max(1, int(round(self.cfg.reply_timeout_s * wall_factor / self.cfg.slice_s)))

    def _state_text(self) -> str:
        if self.state is None:
            return "unknown: no heartbeat received"
        fault = FAULT_NAMES[self.fault_code] if self.fault_code < len(FAULT_NAMES) else str(self.fault_code)
        return f"{self.state.name}, fault {fault}"

    def play(self, sc: Scenario, progress: object | None = None, profile: Profile | None = None) -> float:
        """Play the scenario's speed and bench profiles slice by slice; returns t0 (log time of t = 0).

        ``profile`` (from :func:`plan_profile`, computed before bring-up) gives the commands per slice.
        ``self.t0`` is set as playback starts, so an interrupted run's meta still has it.
        """
        profile = profile or plan_profile(sc, self.cfg.slice_s)
        n = profile.slices
        self.t0 = t0 = self._stamp()
        last_setpoint: tuple[float, int] | None = None
        last_setpoint_k = last_command_k = -10**9
        last_load = None
        per_setpoint = max(1, int(round(self.cfg.setpoint_period_s / self.cfg.slice_s)))
        per_command = max(1, int(round(self.cfg.command_period_s / self.cfg.slice_s)))
        self.send("BenchNoise", SpeedStd=sc.noise.speed_std_rad_s, CurrentStd=sc.noise.current_std_a,
                  Seed=sc.noise.seed)
        amps = dict(sc.cogging.amplitudes_nm) if sc.cogging is not None else {}
        self.send("BenchCogging", Harmonic6Amp=amps.get(6, 0.0), Harmonic12Amp=amps.get(12, 0.0))
        ref, rate, load, sine_k = profile.ref.tolist(), profile.rate.tolist(), profile.load.tolist(), profile.sine_k
        shifts = profile.shifts
        # Slices run in runs of up to sync_slices per SYNC: a run ends before a slice at whose start the
        # host sends something, so every host frame goes out at the same drive time as with one SYNC per
        # slice, and the drive's frames are the same (stamped with their own slice's end). Between the
        # slices where the profile changes (events) only the periodic streams can be due.
        most = self.sync_slices
        events = self._profile_events(profile)
        e = 0
        k = 0
        while k < n:
            setpoint = (ref[k], int(rate[k]))
            if setpoint != last_setpoint or k - last_setpoint_k >= per_setpoint:
                self.send("SpeedSetpoint", SpeedRef=setpoint[0], AccelFeedForward=setpoint[1])
                last_setpoint, last_setpoint_k = setpoint, k
            if k - last_command_k >= per_command:
                self.send("Command", Controlword=int(Controlword.ENABLE_OPERATION))
                last_command_k = k
            if load[k] != last_load or k == sine_k:
                sine = sc.sine_load if sc.sine_load is not None and k >= sine_k else None
                self.send("BenchLoad", LoadTorque=load[k],
                          SineAmplitude=sine.amplitude_nm if sine else 0.0,
                          SineFrequency=sine.freq_hz if sine else 0.0, SineEnable=int(sine is not None),
                          SinePhaseReset=int(k == sine_k))
                last_load = load[k]
            shift = shifts.get(k)
            if shift is not None:
                s = shift
                self.send("BenchPlantShift", RsFactor=s.R_s, LFactor=s.L, PsiFactor=s.psi_f,  # type: ignore[attr-defined]
                          JFactor=s.J, BFactor=s.B)  # type: ignore[attr-defined]
            while events[e] <= k:
                e += 1
            quiet_until = min(events[e], last_setpoint_k + per_setpoint, last_command_k + per_command)
            while True:  # slices k .. quiet_until - 1: the host sends nothing before any of them but the first
                covered = min(most, quiet_until - k)
                self._play_slices(k, covered, progress)
                k += covered
                if k >= quiet_until:
                    break
        return t0

    @staticmethod
    def _profile_events(profile: Profile) -> list[int]:
        """Slices at whose start the profile may make the host send something besides its periodic streams
        (slice 0, a change of the setpoint or the load, the sine's start, a plant shift), then ``slices``."""
        n = profile.slices
        change = np.zeros(n + 1, dtype=bool)
        change[0] = change[n] = True
        if n > 1:  # NaN != NaN: a NaN in a profile is an event every slice, as the host sends it every slice
            change[1:n] = ((profile.ref[1:] != profile.ref[:-1]) | (profile.rate[1:] != profile.rate[:-1])
                           | (profile.load[1:] != profile.load[:-1]))
        for k in (profile.sine_k, *profile.shifts):
            if 0 <= k < n:
                change[k] = True
        return np.flatnonzero(change).tolist()

    def _play_slices(self, first: int, count: int, progress: object | None) -> None:
        """Run slices ``first`` .. ``first + count - 1`` of the play (one SYNC on a slice-stamped bus), then
        check that the drive stayed in operation enabled and took every frame of the host."""
        self._state_stamp = None
        self.advance(count)
        if progress is not None:
            progress.update(count)  # type: ignore[attr-defined]
        if self.state is not None and self.state != State.OPERATION_ENABLED:
            k = first + count - 1
            if self._state_stamp is not None and self.t0 is not None:  # the slice that reported the change
                k = min(k, max(first, int(round((self._state_stamp - self.t0) / self.cfg.slice_s)) - 1))
            raise HostError(f"the drive left operation enabled at t = {k * self.cfg.slice_s:.3f} s: "
                            f"{self._state_text()}")
        self.check_refusals()

    def bring_down(self) -> None:
        """Quick stop (ramp to standstill), then disable voltage. Safe to call more than once.

        Completes even when logging has failed. A drive that never answered gets the disable-voltage
        command without another wait for it.
        """
        if self._silent:
            self.send("Command", Controlword=int(Controlword.DISABLE_VOLTAGE))
            return
        if self.state in (State.OPERATION_ENABLED, State.QUICK_STOP_ACTIVE):
            self.send("Command", Controlword=int(Controlword.QUICK_STOP))
            self.wait_for_state(State.SWITCH_ON_DISABLED, controlword=Controlword.QUICK_STOP,
                                max_slices=int(round(self.cfg.stop_timeout_s / self.cfg.slice_s)))
        self.send("Command", Controlword=int(Controlword.DISABLE_VOLTAGE))
        self.advance(1)

    def write_meta(self, sc: Scenario, controller: str, t0: float | None, **extra: object) -> Path:
        """Write the sidecar metadata that ``analyze`` reads, atomically (a temporary file, then rename)."""
        meta = {"scenario": str(sc.path), "scenario_name": sc.name, "scenario_sha256": scenario_digest(sc),
                "controller": controller, "node_id": self.cfg.node_id, "pacing": self.cfg.pacing, "t0": t0,
                "t0_after_first_frame_s": (None if t0 is None or self.first_stamp is None
                                           else round(t0 - self.first_stamp, 6)),
                "duration_s": sc.duration_s, "slice_s": self.cfg.slice_s, "readback": self.readback,
                "log_error": None if self.log_error is None else str(self.log_error), **extra}
        path = meta_path(self.log_path)
        tmp = path.with_name(path.name + ".tmp")
        try:
            tmp.write_text(json.dumps(meta, indent=2) + "\n", encoding="utf-8")
            os.replace(tmp, path)
        except OSError as exc:
            tmp.unlink(missing_ok=True)
            raise HostError(f"{path}: cannot write the run's meta file: {exc}") from None
        return path

    def close(self) -> None:
        """Flush and close the log (idempotent); a text log never ends in a partial line."""
        if self._closed:
            return
        self._closed = True
        try:
            self._writer.stop()
        except OSError as exc:
            self.log_error = self.log_error or exc
        if self.log_error is not None:
            drop_partial_line(self.log_path)


def drop_partial_line(path: Path) -> None:
    """Cut a text log (.log, .asc) after its last newline, so no reader sees a half-written frame."""
    if path.suffix.lower() not in (".log", ".asc") or not path.is_file():
        return
    try:
        with open(path, "r+b") as fh:
            size = fh.seek(0, os.SEEK_END)
            pos = size
            while pos > 0:
                step = min(4096, pos)
                fh.seek(pos - step)
                block = fh.read(step)
                nl = block.rfind(b"\n")
                if nl >= 0:
                    pos = pos - step + nl + 1
                    break
                pos -= step
            if pos < size:
                fh.truncate(pos)
    except OSError:
        pass  # the file cannot even be truncated: nothing more can be done for it


def scenario_digest(sc: Scenario) -> str | None:
    """SHA-256 of the scenario file's bytes (``analyze`` uses it to detect a log of another scenario)."""
    import hashlib

    try:
        return hashlib.sha256(Path(sc.path).read_bytes()).hexdigest()
    except OSError:
        return None
