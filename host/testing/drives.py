"""Emulated drives for a test: started on one bus, reachable through a :class:`DriveHandle`, torn down after.

:class:`DriveRig` owns everything one test starts: the bus the drives share (a private channel of
python-can's ``virtual`` interface by default, or a real interface such as ``socketcan``/``vcan0``), the
drives (threads in this process on ``virtual``, ``pmsm-drive`` processes otherwise), a recording tap (the
frame tail printed when the test fails) and one bench connection per drive. ``close()`` stops all of it.

The code under test opens its own connection with ``can.Bus(**handle.bus_kwargs)``.
"""

from __future__ import annotations

import itertools
import os
import subprocess
import sys
import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import can

from firmware_sim.can_node.database import Codec, Decoded
from firmware_sim.can_node.node import DriveNode
from firmware_sim.config import DriveCfg
from firmware_sim.core import State
from firmware_sim.testing.axes import Axis, AxisCfg
from host.testing.frames import FrameTail

__all__ = ["DriveHandle", "DriveRig", "PlantTruth", "RigError"]

_CHANNELS = itertools.count()
_MAX_SYNC_TICKS = 65_530
"""Largest whole number of 10-tick slices a BenchSync's 16-bit ``Ticks`` carries."""


class RigError(RuntimeError):
    """The rig cannot do what the test asked (a usage error of the fixture, or a drive that does not answer)."""


@dataclass(frozen=True, slots=True)
class PlantTruth:
    """The plant's true state (not what the drive measures), SI units."""

    time_s: float
    speed: float
    """Mechanical speed (rad/s)."""
    i_d: float
    i_q: float
    """Currents in the rotor frame (A)."""
    torque: float
    """Electromagnetic torque (N·m)."""
    load: float
    """Load torque (N·m)."""
    v_dc: float
    """DC-link voltage (V)."""


class DriveHandle:
    """One emulated drive in a test: bus settings, bench, the plant's truth, counters and lockstep time.

    Attributes
    ----------
    node_id : int
    bus_kwargs : dict
        ``can.Bus(**handle.bus_kwargs)`` opens a connection for the code under test.
    """

    def __init__(self, rig: DriveRig, cfg: AxisCfg, axis: Axis | None, process: subprocess.Popen | None) -> None:
        self._rig = rig
        self.cfg = cfg
        self.node_id = cfg.node_id
        self._axis = axis
        self._process = process
        self._codec = Codec(cfg.node_id) if cfg.node_id <= 31 else None
        self._watched = {self._codec.frame_id(n) for n in ("Heartbeat", "BenchStatus", "BenchSyncDone")} \
            if self._codec is not None else set()
        self._seq = 0
        self._changed = threading.Condition()
        self._sync_done: dict[int, float] = {}
        self.heartbeat: dict[str, float | int] = {}
        """Signals of the last Heartbeat of this node."""
        self.bench_status: dict[str, float | int] = {}
        """Signals of the last BenchStatus of this node."""

    @property
    def bus_kwargs(self) -> dict[str, Any]:
        """Keyword arguments of ``can.Bus`` for a connection to the drive's bus."""
        return self._rig.bus_kwargs

    @property
    def in_process(self) -> bool:
        """The drive runs in this process (virtual bus), not as a ``pmsm-drive`` process."""
        return self._axis is not None

    # --- the drive, in this process -------------------------------------------------------------------
    @property
    def node(self) -> DriveNode:
        """The drive's DBC face (in-process dbc drives only): its core, counters and parameters."""
        if self._axis is None or not isinstance(self._axis.face, DriveNode):
            raise RigError("handle.node is for in-process dbc drives (the default virtual bus)")
        return self._axis.face

    @property
    def state(self) -> State:
        """CiA 402 state: the core's (in process) or the last Heartbeat's (a separate process)."""
        if self._axis is not None:
            return self._axis.face.core.state
        if not self.heartbeat:
            raise RigError(f"no Heartbeat from node {self.node_id} yet")
        return State(int(self.heartbeat["State"]))

    @property
    def fault_code(self) -> int:
        """Latched fault code (``firmware_sim.core.FAULT_NAMES``), 0 for none."""
        if self._axis is not None:
            return self._axis.face.core.fault_code
        return int(self.heartbeat.get("FaultCode", 0))

    def counters(self) -> dict[str, int]:
        """Receive-error totals by class (``crc``, ``counter``, ``length``, ``range``, ``unknown``, ...).

        In process: the core's 32-bit totals plus ``accepted:<Message>`` entries; a separate process: the
        last Heartbeat's 8-bit saturated counters.
        """
        if self._axis is not None:
            c = self._axis.face.core.counters
            return {**c.errors, **{f"accepted:{k}": v for k, v in c.accepted.items()}}
        names = {"RxCrcErrors": "crc", "RxCounterErrors": "counter", "RxLengthErrors": "length",
                 "RxRangeErrors": "range", "RxUnknownFrames": "unknown"}
        return {kind: int(self.heartbeat.get(sig, 0)) for sig, kind in names.items()}

    def truth(self) -> PlantTruth:
        """The plant's true state. A separate process: speed and load from BenchStatus, the rest NaN."""
        if self._axis is not None:
            d = self._axis.drive
            ps, pp = d.plant_state[0], d.plant_params[0]
            return PlantTruth(d.time_s, float(ps["omega"]), float(ps["i_d"]), float(ps["i_q"]), float(ps["T_e"]),
                              float(ps["T_L"]), float(pp["v_dc"]))
        nan = float("nan")
        return PlantTruth(nan, float(self.bench_status.get("TrueSpeed", nan)), nan, nan, nan,
                          float(self.bench_status.get("LoadTorque", nan)), nan)

    # --- the bench (dbc/bench.dbc frames, so it works for a drive in another process too) ---------------
    def _send_bench(self, name: str, **signals: float | int) -> None:
        if self._codec is None or not self.cfg.bench:
            raise RigError(f"node {self.node_id} has no bench (bench frames address nodes 1..31 with the bench on)")
        self._rig.send(self._codec.encode(name, **signals))

    def load(self, torque_nm: float, sine_amplitude_nm: float = 0.0, sine_freq_hz: float = 0.0) -> None:
        """Load torque step (N·m), optionally plus a sine; applied at the drive's next slice boundary."""
        self._send_bench("BenchLoad", LoadTorque=torque_nm, SineAmplitude=sine_amplitude_nm,
                         SineFrequency=sine_freq_hz, SineEnable=int(sine_amplitude_nm != 0), SinePhaseReset=0)

    def plant_shift(self, R_s: float = 1.0, L: float = 1.0, psi_f: float = 1.0, J: float = 1.0,
                    B: float = 1.0) -> None:
        """Factors on the true plant parameters (the controller keeps its nominal model)."""
        self._send_bench("BenchPlantShift", RsFactor=R_s, LFactor=L, PsiFactor=psi_f, JFactor=J, BFactor=B)

    def noise(self, speed_std: float, current_std: float = 0.0, seed: int = 1) -> None:
        """Gaussian measurement noise (rad/s, A)."""
        self._send_bench("BenchNoise", SpeedStd=speed_std, CurrentStd=current_std, Seed=seed)

    def cogging(self, harmonic6_nm: float, harmonic12_nm: float = 0.0) -> None:
        """Cogging torque: amplitudes (N·m) of the 6th and 12th electrical harmonics."""
        self._send_bench("BenchCogging", Harmonic6Amp=harmonic6_nm, Harmonic12Amp=harmonic12_nm)

    def dc_link(self, volts: float) -> None:
        """Set the DC-link voltage (V) of the plant, e.g. a dip; in-process drives only (no bench frame for it).

        In lockstep it takes effect from the next slice; restore it with ``dc_link(handle.cfg.drive_cfg.v_dc_v)``.
        """
        if self._axis is None:
            raise RigError("dc_link() needs an in-process drive: the bench has no DC-link frame")
        self._axis.drive.set_dc_link(float(volts))

    # --- time ---------------------------------------------------------------------------------------
    def advance(self, seconds: float) -> float:
        """Lockstep: run ``seconds`` of drive time (whole 1 ms slices) and wait until they ran.

        Frames the code under test sent before the call are applied first. Returns the drive time (s).
        """
        if self.cfg.pacing != "lockstep" or self.cfg.protocol != "dbc":
            raise RigError("advance() is for dbc drives in lockstep pacing; a realtime drive runs on the wall "
                           "clock (time.sleep), a CANopen drive in lockstep on the master's SYNC")
        slices = round(seconds * 1000)
        if slices < 0 or abs(slices - seconds * 1000) > 1e-6:
            raise RigError(f"advance() takes a whole number of 1 ms slices >= 0, got {seconds!r} s")
        ticks = slices * 10
        drive_time = float("nan")
        while ticks > 0:
            chunk = min(ticks, _MAX_SYNC_TICKS)
            drive_time = self._sync(chunk)
            ticks -= chunk
        return drive_time

    def _sync(self, ticks: int) -> float:
        self._seq = (self._seq + 1) & 0xFFFF
        seq = self._seq
        self._send_bench("BenchSync", Ticks=ticks, Sequence=seq)
        deadline = time.monotonic() + self._rig.reply_timeout_s + ticks * 1e-3
        with self._changed:
            while seq not in self._sync_done and (left := deadline - time.monotonic()) > 0:
                self._changed.wait(left)
            done = self._sync_done.pop(seq, None)
            self._sync_done.clear()
        if done is None:
            raise RigError(f"node {self.node_id} did not answer BenchSync {seq} ({ticks} ticks)")
        return done

    def on_frame(self, msg: can.Message) -> None:
        """Track this node's Heartbeat, BenchStatus and BenchSyncDone (called for every frame on the bus)."""
        if msg.arbitration_id not in self._watched or self._codec is None:
            return
        decoded = self._codec.decode_or_error(msg, e2e=False)
        if not isinstance(decoded, Decoded):
            return
        with self._changed:
            if decoded.name == "Heartbeat":
                self.heartbeat = decoded.signals
            elif decoded.name == "BenchStatus":
                self.bench_status = decoded.signals
            else:
                self._sync_done[int(decoded.signals["Sequence"])] = float(decoded.signals["DriveTimeUs"]) * 1e-6
            self._changed.notify_all()

    def wait_for_heartbeat(self, timeout_s: float) -> None:
        """Wait (wall seconds) for the drive's first Heartbeat; RigError if it does not come or the process ends."""
        deadline = time.monotonic() + timeout_s
        with self._changed:
            while not self.heartbeat and (left := deadline - time.monotonic()) > 0:
                self._changed.wait(min(left, 0.2))
                if self._process is not None and self._process.poll() is not None:
                    raise RigError(f"pmsm-drive for node {self.node_id} exited with status "
                                   f"{self._process.returncode}")
        if not self.heartbeat:
            raise RigError(f"no Heartbeat from node {self.node_id} within {timeout_s} s")

    def close(self) -> None:
        """Stop the drive (thread or process)."""
        if self._axis is not None:
            self._axis.stop()
        if self._process is not None and self._process.poll() is None:
            self._process.terminate()
            try:
                self._process.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                self._process.kill()
                self._process.wait(timeout=5.0)


class DriveRig:
    """Everything one test starts: the shared bus settings, the drives and the rig's own bus connection.

    The rig's connection sends the bench frames of every handle and receives every frame on the bus in a
    python-can ``Notifier`` thread: into the frame tail and to each handle's :meth:`DriveHandle.on_frame`.

    Parameters
    ----------
    interface, channel : str or None
        None (default): a fresh private channel of python-can's ``virtual`` interface, drives in this
        process. Otherwise (e.g. ``socketcan``, ``vcan0``) each drive is a ``pmsm-drive`` process on it.
    bus_options : mapping
        Extra ``can.Bus`` keyword arguments for a real interface.
    tail_size : int
        Frames kept for the failure report.
    """

    def __init__(self, interface: str | None = None, channel: str | None = None,
                 bus_options: Mapping[str, Any] | None = None, tail_size: int = 40,
                 reply_timeout_s: float = 10.0, startup_timeout_s: float = 60.0) -> None:
        if interface in (None, "virtual"):
            self.in_process = True
            channel = channel or f"pmsm-test-{os.getpid()}-{next(_CHANNELS)}"
            self.bus_kwargs: dict[str, Any] = {"interface": "virtual", "channel": channel}
        else:
            if channel is None:
                raise RigError(f"--pmsm-interface {interface} needs --pmsm-channel")
            self.in_process = False
            self.bus_kwargs = {"interface": interface, "channel": channel, **dict(bus_options or {})}
        self._echoes = self.bus_kwargs["interface"] == "udp_multicast"
        """The interface hands a connection its own frames back (the tail hears the rig's frames then)."""
        self.reply_timeout_s = reply_timeout_s
        self.startup_timeout_s = startup_timeout_s
        self.handles: list[DriveHandle] = []
        self._tap = self.open_bus()
        self.tail = FrameTail(tail_size, channel=str(channel))
        self._notifier: can.Notifier | None = can.Notifier(self._tap, [self.tail, self._dispatch], timeout=0.1)

    def _dispatch(self, msg: can.Message) -> None:
        for handle in tuple(self.handles):
            handle.on_frame(msg)

    def send(self, msg: can.Message) -> None:
        """Send a frame on the rig's connection (and into the tail: a connection does not hear itself)."""
        self._tap.send(msg, timeout=0.5)
        if not self._echoes:
            self.tail.add(msg)

    def open_bus(self) -> can.BusABC:
        """A new connection to the rig's bus."""
        return can.Bus(**self.bus_kwargs)

    def start(self, node_id: int = 1, protocol: str = "dbc", pacing: str = "lockstep", *,
              controller: str = "ptasmsc-v2", watchdog_ms: float = 100.0, bench: bool = True,
              telemetry_ms: Mapping[str, float] | None = None, drive_cfg: DriveCfg | None = None,
              time_scale: float = 1.0) -> DriveHandle:
        """Start one drive on the rig's bus; returns its handle (stopped by :meth:`close`)."""
        if any(h.node_id == node_id for h in self.handles):
            raise RigError(f"node {node_id} is already running in this test")
        cfg = AxisCfg(node_id=node_id, protocol=protocol, pacing=pacing, controller=controller,
                      watchdog_timeout_s=watchdog_ms / 1e3, time_scale=time_scale, bench=bench,
                      telemetry_ms=dict(telemetry_ms or {}), drive_cfg=drive_cfg or DriveCfg())
        if self.in_process:
            axis = Axis(cfg, self.open_bus)
            handle = DriveHandle(self, cfg, axis, None)
            self.handles.append(handle)
            axis.start()
            return handle
        if drive_cfg is not None:
            raise RigError("drive_cfg is for in-process drives; pass settings to a pmsm-drive process with -s")
        argv = [sys.executable, "-m", "firmware_sim.cli", "--interface", self.bus_kwargs["interface"],
                "--channel", str(self.bus_kwargs["channel"]), "--node-id", str(node_id), "--pacing", pacing,
                "--protocol", protocol, "--controller", controller, "--watchdog-ms", str(watchdog_ms),
                "--time-scale", str(time_scale)]
        argv += [] if bench else ["--no-bench"]
        for name, period in cfg.telemetry_ms.items():
            argv += ["--telemetry-ms", f"{name}={period:g}"]
        process = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL)
        handle = DriveHandle(self, cfg, None, process)
        self.handles.append(handle)
        if protocol == "dbc":
            handle.wait_for_heartbeat(self.startup_timeout_s)
        return handle

    def report(self) -> str:
        """The frame tail (candump lines annotated with message names)."""
        return self.tail.render(tuple(h.node_id for h in self.handles))

    def close(self) -> None:
        """Stop every drive (bridge open), the tap and every bus connection; safe to call twice."""
        errors: list[BaseException] = []
        for handle in self.handles:
            try:
                handle.close()
            except Exception as exc:  # stop the others anyway
                errors.append(exc)
        self.handles.clear()
        if self._notifier is not None:
            self._notifier.stop(timeout=2.0)
            self._notifier = None
            self._tap.shutdown()
        if errors:
            raise errors[0]
