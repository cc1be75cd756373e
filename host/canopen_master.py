"""``pmsm-host run --protocol canopen``: play a scenario through the drive's CANopen face.

The master is the ``canopen`` package (``canopen.Network`` + ``BaseNode402`` with the shipped EDS):
NMT reset communication and start, SDO configuration (communication cycle, heartbeat, controller,
PDO mapping with the package's remap sequence), RPDOs for the controlword and the cyclic synchronous
velocity target, SYNC as the clock. The bench profile (load, cogging, plant shifts, noise) goes out on
``dbc/bench.dbc`` as with the DBC face.

Lockstep: each slice the master sends what is due (target velocity + rate on RPDO3 when it changed or
every 10 ms, the controlword on RPDO1 every 50 ms, bench frames), then a SYNC, and waits for the last
synchronous TPDO of that cycle. Telemetry comes in three synchronous TPDOs (``TELEMETRY_TPDOS``) with
the DBC face's resolution, so both faces and ``simulate`` give the same metrics. RPDO3's event timer
(100 ms) is the drive's deadline on the master: a host that stops sending loses the drive.

Every frame goes to a python-can log (candump ``.log`` by default), stamped as the DBC supervisor
stamps (lockstep: drive time; frames sent before SYNC k at the start of slice k, the drive's answers
at its end); the sidecar ``<log>.meta.json`` says ``"protocol": "canopen"`` so ``analyze`` reads it with
:mod:`host.analysis.canopen_log`.
"""

from __future__ import annotations

import itertools
import json
import os
import struct
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType

import can
import canopen
from canopen.profiles.p402 import BaseNode402

from firmware_sim.can_node.database import Codec, FrameError
from firmware_sim.can_node.pacing import PacingCfg, serve
from firmware_sim.canopen_face.face import CanopenFace
from firmware_sim.canopen_face.objects import eds_path
from firmware_sim.config import CONTROLLER_NAMES, GAIN_SOURCES, DriveCfg
from firmware_sim.core import CoreCfg, State
from firmware_sim.drive import Drive
from host.canlog_writer import FrameLog
from host.errors import HostError
from host.scenario import Scenario
from host.supervisor import open_frame_log, plan_profile

TELEMETRY_TPDOS: tuple[tuple[tuple[int, str], ...], ...] = (
    ((0x6041, "statusword"), (0x606C, "omega_meas"), (0x2021, "i_q")),
    ((0x2020, "omega_ref"), (0x2022, "i_q_ref"), (0x2024, "T_e")),
    ((0x2023, "i_d"), (0x2025, "v_d"), (0x2026, "v_q")),
)
"""TPDO1..3 as the master maps them (transmission type 1): (object, series key) in frame order."""

TELEMETRY_FORMATS = ("<HiH", "<ihh", "<hhh")
TELEMETRY_SCALES: dict[str, float] = {"omega_meas": 1e-3, "i_q": 0.01, "omega_ref": 1e-3, "i_q_ref": 0.01,
                                      "T_e": 0.005, "i_d": 0.01, "v_d": 0.02, "v_q": 0.02, "statusword": 1.0}
"""SI units per raw unit of each telemetry field (as the EDS factors)."""

_STATE_MASKS = ((0x4F, 0x00, State.NOT_READY_TO_SWITCH_ON), (0x4F, 0x40, State.SWITCH_ON_DISABLED),
                (0x6F, 0x21, State.READY_TO_SWITCH_ON), (0x6F, 0x23, State.SWITCHED_ON),
                (0x6F, 0x27, State.OPERATION_ENABLED), (0x6F, 0x07, State.QUICK_STOP_ACTIVE),
                (0x4F, 0x0F, State.FAULT_REACTION_ACTIVE), (0x4F, 0x08, State.FAULT))
_CHANNELS = itertools.count()


def state_of(statusword: int) -> State | None:
    """The CiA 402 state a statusword shows (the masks of CiA 402 / canopen's ``State402``)."""
    for mask, value, state in _STATE_MASKS:
        if statusword & mask == value:
            return state
    return None


@dataclass(frozen=True, slots=True)
class MasterCfg:
    """Host timing (drive-time seconds unless stated)."""

    pacing: str = "lockstep"
    node_id: int = 1
    slice_s: float = 1e-3
    setpoint_period_s: float = 0.010
    command_period_s: float = 0.050
    rpdo_deadline_ms: int = 100
    reply_timeout_s: float = 5.0
    """Wall seconds to wait for a SYNC's TPDOs or an SDO answer."""
    stop_timeout_s: float = 2.0


class _LoggingNetwork(canopen.Network):
    """``canopen.Network`` that logs every frame it sends (received frames: the listener)."""

    def __init__(self, bus: can.BusABC, on_send) -> None:
        super().__init__(bus)
        self._on_send = on_send

    def send_message(self, can_id: int, data: bytes, remote: bool = False) -> None:
        msg = can.Message(arbitration_id=can_id, data=bytes(data), is_extended_id=can_id > 0x7FF,
                          is_remote_frame=remote)
        self._on_send(msg)
        with self.send_lock:
            self.bus.send(msg)


class CanopenMaster:
    """The host end of one CANopen drive on one bus; logs every frame."""

    def __init__(self, bus: can.BusABC, log_path: Path, cfg: MasterCfg, log_channel: str = "can0") -> None:
        self.cfg = cfg
        self.bus = bus
        self.log_path = Path(log_path)
        self._writer = open_frame_log(self.log_path, log_channel)
        self._frames = FrameLog(self._writer, log_channel)
        self._channel = log_channel
        self._lock = threading.Lock()
        self.epoch = float(int(time.time()))
        self.drive_time_s = 0.0
        self.first_stamp: float | None = None
        self.statusword: int | None = None
        self.emergencies: list[tuple[int, int]] = []
        self._cycle_done = threading.Event()
        self.bench = Codec(cfg.node_id) if cfg.node_id <= 31 else None
        self.net = _LoggingNetwork(bus, lambda m: self._log(m, is_rx=False))
        self.net.listeners.insert(0, _Tap(self))
        self.node = BaseNode402(cfg.node_id, str(eds_path()))
        self.net.add_node(self.node)
        self.net.subscribe(0x80 + cfg.node_id, self._on_emcy)
        self.net.connect()
        self._closed = False
        self._rt_deadline: float | None = None

    # --- logging ------------------------------------------------------------------------------
    def _stamp(self) -> float:
        return self.epoch + self.drive_time_s if self.cfg.pacing == "lockstep" else time.time()

    def _log(self, msg: can.Message, is_rx: bool) -> None:
        with self._lock:
            stamp = self._stamp()
            self._frames.write(msg, stamp, is_rx)
            if self.first_stamp is None:
                self.first_stamp = stamp

    @property
    def frames_logged(self) -> int:
        """Frames written to the log so far (sent and received)."""
        return self._frames.written

    def is_own(self, msg: can.Message) -> bool:
        """A frame only the master sends (NMT, SYNC, SDO request, its RPDOs, bench inputs)."""
        n = self.cfg.node_id
        if msg.arbitration_id in (0x000, 0x080, 0x600 + n, 0x200 + n, 0x400 + n) and not msg.is_extended_id:
            return True
        if self.bench is None or not self.bench.addressed_to_node(msg):
            return False
        try:
            decoded = self.bench.decode(msg, e2e=False)
        except FrameError:
            return False
        return decoded is not None and decoded.name != "BenchStatus"

    def _on_emcy(self, _can_id: int, data: bytearray, _t: float) -> None:
        if len(data) >= 3:
            self.emergencies.append((int.from_bytes(data[:2], "little"), data[2]))

    # --- time -----------------------------------------------------------------------------------
    def advance(self, slices: int = 1) -> None:
        """Let ``slices`` slices pass: a SYNC and its TPDOs each (lockstep), or sleep with SYNC (real time)."""
        for _ in range(slices):
            self._cycle_done.clear()
            if self.cfg.pacing == "lockstep":
                msg = can.Message(arbitration_id=0x080, data=b"", is_extended_id=False)
                with self._lock:
                    stamp = self._stamp()
                    self.drive_time_s += self.cfg.slice_s
                self._log_at(msg, stamp)
                with self.net.send_lock:
                    self.bus.send(msg)
                if not self._cycle_done.wait(self.cfg.reply_timeout_s):
                    raise HostError(f"the drive (node {self.cfg.node_id}) sent no TPDOs for SYNC within "
                                    f"{self.cfg.reply_timeout_s} s: is it running with --protocol canopen "
                                    "--pacing lockstep?")
            else:  # absolute deadlines, so per-slice overhead does not accumulate as drift
                self.net.sync.transmit()
                now = time.monotonic()
                if self._rt_deadline is None or now - self._rt_deadline > 0.1:
                    self._rt_deadline = now
                self._rt_deadline += self.cfg.slice_s
                if (left := self._rt_deadline - time.monotonic()) > 0:
                    time.sleep(left)
                self.drive_time_s += self.cfg.slice_s

    def _log_at(self, msg: can.Message, stamp: float) -> None:
        with self._lock:
            self._frames.write(msg, stamp, is_rx=False)

    def _on_last_tpdo(self, pdo) -> None:
        self._cycle_done.set()

    def _on_status(self, pdo) -> None:
        self.statusword = int(struct.unpack_from("<H", pdo.data)[0])

    @property
    def state(self) -> State | None:
        return None if self.statusword is None else state_of(self.statusword)

    def wait_for_state(self, wanted: State, max_slices: int) -> bool:
        for _ in range(max_slices):
            if self.state == wanted:
                return True
            self.advance(1)
        return self.state == wanted

    # --- bring-up -------------------------------------------------------------------------------
    def bring_up(self, controller: str, gains: str, tick_hz: int) -> None:
        """Reset communication, configure by SDO, start, select CSV, walk to operation enabled."""
        node = self.node
        booted = threading.Event()
        node.nmt.add_heartbeat_callback(lambda state: booted.set() if state == 0 else None)
        node.nmt.send_command(0x82)  # reset communication: a known configuration and a boot-up
        if not booted.wait(self.cfg.reply_timeout_s):  # (nmt.wait_for_bootup misses one that comes at once)
            raise HostError(f"no boot-up from CANopen node {self.cfg.node_id}: is pmsm-drive running with "
                            "--protocol canopen?")
        try:
            if node.sdo[0x1000].raw != 0x00020192:
                raise HostError(f"node {self.cfg.node_id} is not this CiA 402 drive (0x1000 = "
                                f"0x{node.sdo[0x1000].raw:08X})")
            drive_tick = int(round(node.sdo[0x2110].raw))
            if drive_tick != tick_hz:
                raise HostError(f"the drive ticks at {drive_tick} Hz, the host was set up for {tick_hz} Hz")
            node.sdo[0x1017].raw = 0  # no heartbeat: the log is a function of the scenario only
            node.sdo[0x1006].raw = int(round(self.cfg.slice_s * 1e6))
            node.sdo[0x2001].raw = GAIN_SOURCES.index(gains)
            node.sdo[0x2000].raw = CONTROLLER_NAMES.index(controller)
            node.sdo[0x6060].raw = 9  # cyclic synchronous velocity
            self._map_pdos()
        except canopen.SdoAbortedError as exc:
            raise HostError(f"the drive refused the configuration: {exc}") from None
        except canopen.SdoCommunicationError as exc:
            raise HostError(f"SDO to node {self.cfg.node_id} failed: {exc}") from None
        node.tpdo[1].add_callback(self._on_status)
        node.tpdo[len(TELEMETRY_TPDOS)].add_callback(self._on_last_tpdo)
        node.nmt.send_command(0x01)
        self.set_target(0.0, 0)
        for cw, wanted in ((0x06, State.READY_TO_SWITCH_ON), (0x07, State.SWITCHED_ON),
                           (0x0F, State.OPERATION_ENABLED)):
            self.controlword(cw)
            if not self.wait_for_state(wanted, max_slices=int(round(self.cfg.reply_timeout_s / self.cfg.slice_s))):
                raise HostError(f"the drive did not reach {wanted.name} (statusword {self.statusword})")

    def _map_pdos(self) -> None:
        """RPDO1 controlword + mode, RPDO3 target + rate (SYNC), TPDO1..3 telemetry (SYNC); others off."""
        node = self.node
        node.pdo.read()
        for k in (2, 4):
            node.rpdo[k].enabled = False
            node.rpdo[k].save()
        rpdo3 = node.rpdo[3]
        rpdo3.clear()
        rpdo3.add_variable(0x60FF)
        rpdo3.add_variable(0x2002)
        rpdo3.trans_type = 1
        rpdo3.event_timer = self.cfg.rpdo_deadline_ms
        rpdo3.enabled = True
        rpdo3.save()
        for k, entries in enumerate(TELEMETRY_TPDOS, start=1):
            tpdo = node.tpdo[k]
            tpdo.clear()
            for index, _key in entries:
                tpdo.add_variable(index)
            tpdo.trans_type = 1
            tpdo.enabled = True
            tpdo.save()
        node.tpdo[4].enabled = False
        node.tpdo[4].save()

    # --- commands -------------------------------------------------------------------------------
    def controlword(self, cw: int) -> None:
        self.net.send_message(0x200 + self.cfg.node_id, struct.pack("<Hb", cw, 9))

    def set_target(self, speed_rad_s: float, rate_rad_s2: int) -> None:
        self.net.send_message(0x400 + self.cfg.node_id,
                              struct.pack("<ih", int(round(speed_rad_s * 1000)), int(rate_rad_s2)))

    def send_bench(self, name: str, **signals: float | int) -> None:
        if self.bench is None:
            return
        msg = self.bench.encode(name, **signals)
        self._log(msg, is_rx=False)
        with self.net.send_lock:
            self.bus.send(msg)

    # --- the run --------------------------------------------------------------------------------
    def play(self, sc: Scenario, progress: object | None = None) -> float:
        """Play the scenario slice by slice as the DBC supervisor does (the same :func:`plan_profile`);
        returns t0, the log time of t = 0."""
        slice_s = self.cfg.slice_s
        profile = plan_profile(sc, slice_s)
        t0 = self._stamp()
        per_setpoint = max(1, int(round(self.cfg.setpoint_period_s / slice_s)))
        per_command = max(1, int(round(self.cfg.command_period_s / slice_s)))
        last_setpoint: tuple[float, int] | None = None
        last_setpoint_k = last_command_k = -10**9
        last_load = None
        self.send_bench("BenchNoise", SpeedStd=sc.noise.speed_std_rad_s, CurrentStd=sc.noise.current_std_a,
                        Seed=sc.noise.seed)
        amps = dict(sc.cogging.amplitudes_nm) if sc.cogging is not None else {}
        self.send_bench("BenchCogging", Harmonic6Amp=amps.get(6, 0.0), Harmonic12Amp=amps.get(12, 0.0))
        ref, rate, load, sine_k = profile.ref.tolist(), profile.rate.tolist(), profile.load.tolist(), profile.sine_k
        for k in range(profile.slices):
            setpoint = (ref[k], int(rate[k]))
            if setpoint != last_setpoint or k - last_setpoint_k >= per_setpoint:
                self.set_target(*setpoint)
                last_setpoint, last_setpoint_k = setpoint, k
            if k - last_command_k >= per_command:
                self.controlword(0x0F)
                last_command_k = k
            if load[k] != last_load or k == sine_k:
                sine = sc.sine_load if sc.sine_load is not None and k >= sine_k else None
                self.send_bench("BenchLoad", LoadTorque=load[k], SineAmplitude=sine.amplitude_nm if sine else 0.0,
                                SineFrequency=sine.freq_hz if sine else 0.0, SineEnable=int(sine is not None),
                                SinePhaseReset=int(k == sine_k))
                last_load = load[k]
            shift = profile.shifts.get(k)
            if shift is not None:
                self.send_bench("BenchPlantShift", RsFactor=shift.R_s, LFactor=shift.L,  # type: ignore[attr-defined]
                                PsiFactor=shift.psi_f, JFactor=shift.J, BFactor=shift.B)  # type: ignore[attr-defined]
            self.advance(1)
            if progress is not None:
                progress.update(1)  # type: ignore[attr-defined]
            if self.state is not None and self.state != State.OPERATION_ENABLED:
                codes = ", ".join(f"0x{c:04X}" for c, _ in self.emergencies) or "none"
                raise HostError(f"the drive left operation enabled at t = {k * slice_s:.3f} s ({self.state.name}; "
                                f"emergencies {codes})")
        return t0

    def bring_down(self) -> None:
        """Quick stop to standstill, then disable voltage. Safe to call more than once."""
        if self.state in (State.OPERATION_ENABLED, State.QUICK_STOP_ACTIVE):
            self.controlword(0x02)
            self.wait_for_state(State.SWITCH_ON_DISABLED, int(round(self.cfg.stop_timeout_s / self.cfg.slice_s)))
        self.controlword(0x00)
        self.advance(1)

    def write_meta(self, sc: Scenario, controller: str, t0: float | None, **extra: object) -> Path:
        meta = {"scenario": str(sc.path), "scenario_name": sc.name, "controller": controller, "protocol": "canopen",
                "node_id": self.cfg.node_id, "pacing": self.cfg.pacing, "t0": t0,
                "t0_after_first_frame_s": (None if t0 is None or self.first_stamp is None
                                           else round(t0 - self.first_stamp, 6)),
                "duration_s": sc.duration_s, "slice_s": self.cfg.slice_s,
                "tpdos": [[f"0x{i:04X}" for i, _ in entries] for entries in TELEMETRY_TPDOS], **extra}
        path = self.log_path.with_name(self.log_path.name + ".meta.json")
        path.write_text(json.dumps(meta, indent=2) + "\n", encoding="utf-8")
        return path

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            if self.net.notifier is not None:
                self.net.disconnect()
            self._writer.stop()


class _Tap(can.Listener):
    """Logs every received frame before canopen dispatches it (so a cycle is logged when it is done)."""

    def __init__(self, master: CanopenMaster) -> None:
        self._master = master

    def on_message_received(self, msg: can.Message) -> None:
        if msg.is_error_frame or self._master.is_own(msg):
            return  # our own frame, echoed by the interface (udp_multicast does), was logged when sent
        self._master._log(msg, is_rx=True)


class EmbeddedCanopenDrive:
    """The CANopen face in this process on a fresh virtual channel, lockstep; ``.host_bus`` is the host's end."""

    def __init__(self, cfg: DriveCfg, node_id: int = 1, controller: str = "ptasmsc-v2") -> None:
        channel = f"pmsm-embedded-co-{os.getpid()}-{next(_CHANNELS)}"
        self._node_bus = can.Bus(interface="virtual", channel=channel, rx_queue_size=0)
        self.host_bus = can.Bus(interface="virtual", channel=channel, rx_queue_size=0)
        self.face = CanopenFace.for_drive(self._node_bus, Drive(cfg=cfg, controller=controller), node_id,
                                          lockstep=True, core_cfg=CoreCfg())
        self._stop = threading.Event()
        self._thread = threading.Thread(target=serve, args=(self.face, PacingCfg(mode="lockstep"), self._stop),
                                        name="pmsm-drive-canopen", daemon=True)

    def __enter__(self) -> EmbeddedCanopenDrive:
        self._thread.start()
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self._stop.set()
        self._thread.join(timeout=5.0)
        self.host_bus.shutdown()
        self._node_bus.shutdown()


@dataclass(frozen=True)
class RunResult:
    """What a CANopen run produced."""

    log_path: Path
    frames: int
    series: dict
    metrics: dict


def run_scenario(sc: Scenario, controller: str, gains: str, log_path: Path, *, bus: can.BusABC | None = None,
                 channel: str = "virtual0", node_id: int = 1, pacing: str = "lockstep", tick_hz: int = 10_000,
                 drive_cfg: DriveCfg | None = None, progress: object | None = None) -> RunResult:
    """Play ``sc`` through the CANopen face: embedded (``bus`` None; ``drive_cfg`` its settings) or on ``bus``.

    Brings the drive up, plays, brings it down (also after a failure), writes the meta file and returns
    the series and metrics rebuilt from the log.
    """
    from contextlib import ExitStack

    from host.analysis.canopen_log import analyze_canopen_log

    with ExitStack() as stack:
        if bus is None:
            if pacing != "lockstep":
                raise HostError("the embedded drive runs in lockstep; use --interface/--channel for real-time pacing")
            cfg = drive_cfg or DriveCfg()
            embedded = stack.enter_context(EmbeddedCanopenDrive(cfg, node_id=node_id, controller=controller))
            bus, tick_hz = embedded.host_bus, cfg.tick_hz
        master = CanopenMaster(bus, log_path, MasterCfg(pacing=pacing, node_id=node_id), log_channel=channel)
        t0 = None
        try:
            master.bring_up(controller, gains, tick_hz)
            t0 = master.play(sc, progress=progress)
        finally:
            try:
                master.bring_down()
            except HostError:
                if t0 is not None:
                    raise
            finally:
                master.close()
                master.write_meta(sc, controller, t0, gains=gains, frames=master.frames_logged,
                                  complete=t0 is not None)
    series, metrics = analyze_canopen_log(log_path, sc, node_id, t0)
    return RunResult(log_path, master.frames_logged, series, metrics)


def _scenario_path(scenario: str | Path) -> Path:
    """A scenario file, or the name of a shipped one where the host's library knows names."""
    path = Path(scenario)
    if path.is_file():
        return path
    try:
        from host.scenario_library import find_scenario  # type: ignore[import-not-found]
    except ImportError:
        return path
    return Path(find_scenario(str(scenario)))


def run_cli(args) -> int:
    """``pmsm-host run --protocol canopen``: the options of ``pmsm-host run`` (host/cli/run.py)."""
    import sys

    from tqdm import tqdm

    from firmware_sim.can_node.bus_options import open_bus
    from firmware_sim.canopen_face.face import check_node_id
    from firmware_sim.errors import ConfigError
    from host.plot import plot_runs
    from host.report_text import metrics_table
    from host.scenario import drive_overrides, load_scenario
    from host.series_io import write_series_csv
    from host.settings import command_line_settings, resolve_settings
    from host.supervisor import check_log_suffix

    sc = load_scenario(_scenario_path(args.scenario))
    try:
        check_node_id(args.node_id)
    except ConfigError as exc:
        raise HostError(f"--node-id: {exc}") from None
    controller = args.controller or (sc.controllers[0] if len(getattr(sc, "controllers", ())) == 1 else None)
    if controller is None:
        raise HostError("--protocol canopen runs one controller: give --controller")
    args.controller = controller
    out = args.out or Path("out") / sc.name / f"{args.controller}-canopen"
    log_path = args.log or out / "run.log"
    check_log_suffix(log_path)
    if (args.interface is None) != (args.channel is None):
        raise HostError("give both --interface and --channel, or neither for the embedded drive")
    bus, channel, cfg = None, "virtual0", None
    cli = command_line_settings(args.settings, {"gains": ("--gains", args.gains),
                                                "tick_hz": ("--tick-hz", args.tick_hz)})
    resolved = resolve_settings(sc, cli).cfg  # defaults < scenario [drive] < command line, as pmsm-host run
    gains = resolved.gains
    if args.interface is None:
        cfg = resolved
    else:
        if args.settings or drive_overrides(sc):
            ignored = sorted({*dict(args.settings), *drive_overrides(sc)} - {"gains", "tick_hz"})
            if ignored:
                print(f"warning: drive settings {', '.join(ignored)} are not sent to an external drive; "
                      "start pmsm-drive with --set for them", file=sys.stderr)
        bus, channel = open_bus(args.interface, args.channel, args.bitrate, args.bus_option), str(args.channel)
    slices = int(round(sc.duration_s / 1e-3))
    try:
        with tqdm(total=slices, desc=f"{sc.name} {args.controller} (CANopen)", unit="ms", disable=None,
                  file=sys.stderr, leave=False) as bar:
            result = run_scenario(sc, args.controller, gains, log_path, bus=bus, channel=channel,
                                  node_id=args.node_id, pacing=args.pacing, tick_hz=resolved.tick_hz,
                                  drive_cfg=cfg, progress=bar)
    finally:
        if bus is not None:
            bus.shutdown()
    write_series_csv(out / "timeseries.csv", result.series)
    plot_runs([(f"{args.controller} (CANopen)", result.series)], out / "speed_iq.png",
              f"{sc.name}: {args.controller} over CANopen")
    payload = {"scenario": sc.name, "controller": args.controller, "protocol": "canopen", "metrics": result.metrics}
    (out / "metrics.json").write_text(json.dumps(payload, indent=2) + "\n", encoding="utf-8")
    if args.json:
        print(json.dumps(payload))
    else:
        print(f"{sc.name} with {args.controller} over CANopen ({args.pacing}): {result.frames} frames logged to "
              f"{log_path}; plot and metrics in {out}")
        print(metrics_table(result.metrics))
    return 0


def analyze_cli(args, sc: Scenario, meta: dict, node_id: int) -> int:
    """``pmsm-host analyze`` of a CANopen run's log (its meta file says ``"protocol": "canopen"``)."""
    from host.analysis.canopen_log import analyze_canopen_log, read_canopen_log
    from host.plot import plot_runs
    from host.report_text import metrics_table
    from host.series_io import write_series_csv

    t0 = args.t0 if args.t0 is not None else meta.get("t0")
    if t0 is None:
        t0 = float(read_canopen_log(args.log, node_id)[0]["stamp"][0])
    series, metrics = analyze_canopen_log(args.log, sc, node_id, float(t0))
    controller = meta.get("controller", "unknown")
    out = args.out or args.log.parent
    write_series_csv(out / "analyzed_timeseries.csv", series)
    plot_runs([(f"{controller} (CANopen log)", series)], out / "analyzed.png", f"{sc.name}: {args.log.name}")
    payload = {"scenario": sc.name, "controller": controller, "protocol": "canopen", "metrics": metrics}
    if args.json:
        print(json.dumps(payload))
    else:
        print(f"{args.log}: CANopen run of node {node_id}, {series['t'].size} telemetry samples; "
              f"plot {out / 'analyzed.png'}")
        print(metrics_table(metrics))
    return 0
