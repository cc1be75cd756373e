"""The CANopen face of the drive: CiA 301 services and CiA 402 objects over the drive core.

One :class:`CanopenFace` per drive. The pacing loop (:mod:`firmware_sim.can_node.pacing`) hands it
frames at slice boundaries (``receive``) and runs its slices (``run_slice``); the face never sends
from another thread. What happens where:

- NMT (id 0x000): start / stop / pre-operational / reset node / reset communication; boot-up on
  0x700 + node id after power-on and every reset. SDO in pre-operational and operational, PDOs in
  operational only, NMT and heartbeat in every state.
- SYNC (0x1005, default 0x080): buffered synchronous RPDOs are applied, synchronous TPDOs are sent.
  In ``lockstep`` pacing each SYNC advances drive time by the communication cycle 0x1006 (whole 1 ms
  slices; 0 = one slice) and the synchronous TPDOs are sent after those slices ran, so they are the
  answer a master waits for. In real time the TPDOs are sampled and sent when the SYNC arrives.
- Event-driven TPDOs are checked after every received frame and at every slice end.
- Master loss (each applies the abort-connection option code 0x6007 while the drive is powered):
  a heartbeat consumer timeout (0x1016), an RPDO deadline (event timer 0x140x:5), a SYNC timeout
  (0x200D), the NMT stopped state or a reset; in lockstep the pacing loop's stall trip.
- EMCY from every core emergency and from the face's communication errors.

The core's command watchdog is fed by the controlword, target-velocity and target-torque writes when 0x200E = 1;
with 0x200E = 0 (the default) the face feeds it every slice and CANopen's own supervision is the
master-loss detection.
"""

from __future__ import annotations

import contextlib

import can

from firmware_sim.can_node.database import Codec
from firmware_sim.can_node.pacing import SyncRequest
from firmware_sim.canopen_face import emcy as em
from firmware_sim.canopen_face import nmt
from firmware_sim.canopen_face import objects as ob
from firmware_sim.canopen_face.bench_port import BENCH_NODE_MAX, BenchPort
from firmware_sim.canopen_face.drive_objects import (
    CORE_PARAM_BASE,
    CORE_PARAM_OBJECTS,
    PARAM_CURRENT_LIMIT,
    POSITION_FACTOR,
    TELEMETRY_OBJECTS,
    VELOCITY_FACTOR,
    Rated,
    core_abort,
    to_units,
)
from firmware_sim.canopen_face.objects import ObjectStore, SdoAbortError, load_od
from firmware_sim.canopen_face.pdo import PdoEngine, PdoLengthError
from firmware_sim.canopen_face.profile import (
    MODE_CST,
    MODE_CSV,
    MODE_PV,
    SUPPORTED_MODES,
    profile_step,
    statusword_bits,
)
from firmware_sim.canopen_face.sdo import SdoServer
from firmware_sim.config import CONTROLLER_NAMES, GAIN_SOURCES
from firmware_sim.core import CoreCfg, DriveCore, Emergency, Event, State, StateChanged
from firmware_sim.drive import Drive
from firmware_sim.errors import ConfigError

NODE_ID_MIN, NODE_ID_MAX = 1, 127
ABORT_NONE, ABORT_FAULT, ABORT_DISABLE_VOLTAGE, ABORT_QUICK_STOP = 0, 1, 2, 3
COUNTER_NAMES = ("accepted", "pdo_length", "sdo_aborts", "ignored_nmt_state", "overrun", "tx_errors",
                 "slice_overruns", "late_slices", "heartbeat_timeouts", "rpdo_timeouts", "sync_timeouts",
                 "unknown")
"""0x2010 sub-indices 1.. in this order."""


def check_node_id(node_id: int) -> None:
    """ConfigError unless ``node_id`` is a CANopen node id (1..127)."""
    if not NODE_ID_MIN <= node_id <= NODE_ID_MAX:
        raise ConfigError(f"CANopen node id must be {NODE_ID_MIN}..{NODE_ID_MAX}, got {node_id}")


class CanopenFace:
    """The drive as a CiA 301 / CiA 402 slave on ``bus``.

    Parameters
    ----------
    bus : can.BusABC
        Any python-can bus.
    core : DriveCore
        The drive core (state machine, limits, faults, parameters, slices).
    node_id : int
        1..127.
    lockstep : bool
        SYNC advances drive time (pacing ``lockstep``) or only triggers PDOs (``realtime``).
    bench : BenchPort, optional
        The emulated bench (``dbc/bench.dbc``); None: no bench frames are taken.
    """

    def __init__(self, bus: can.BusABC, core: DriveCore, node_id: int = 1, *, lockstep: bool = False,
                 bench: BenchPort | None = None) -> None:
        check_node_id(node_id)
        self.bus = bus
        self.core = core
        self.node_id = node_id
        self.lockstep = lockstep
        self._bench = bench
        self._bench_status_id = bench.codec.frame_id("BenchStatus") if bench is not None else None
        self.store = ObjectStore(load_od(node_id))
        self.sdo = SdoServer(self.store)
        self.pdo = PdoEngine(self.store)
        self.emcy = em.EmcyProducer(node_id)
        self.heartbeats = nmt.HeartbeatConsumer()
        self.counters = dict.fromkeys(COUNTER_NAMES, 0)
        self.nmt_state = nmt.INITIALISING
        self.tx_frames = 0
        k_t = (core.drive.motor_est or core.drive.motor).K_t
        amps = float(core.read_param(PARAM_CURRENT_LIMIT))
        self.rated = Rated(current_a=amps, torque_nm=k_t * amps)
        self._k_t = k_t
        self._position_rad = 0.0
        self._last_sync_us: int | None = None
        self._sync_expired = False
        self._last_heartbeat_us = 0
        self._zero_since: int | None = None
        self._window_since: int | None = None
        self._speed_zero = False
        self._in_window = False
        self._pv_target_limited = False
        self._connection_lost = False
        self._bind_objects()
        core.subscribe(self._on_event)
        self._apply_defaults_to_core()
        self._boot()

    @classmethod
    def for_drive(cls, bus: can.BusABC, drive: Drive, node_id: int = 1, *, lockstep: bool = False,
                  core_cfg: CoreCfg | None = None, bench: bool = True) -> CanopenFace:
        """A face with its own core over ``drive``; the bench (node ids 1..31) unless ``bench`` is false."""
        core = DriveCore(drive, core_cfg or CoreCfg(), node_id=node_id)
        port = BenchPort(core, node_id) if bench and node_id <= BENCH_NODE_MAX else None
        return cls(bus, core, node_id, lockstep=lockstep, bench=port)

    # --- the object dictionary bound to the core ------------------------------------------------
    def _bind_objects(self) -> None:
        s, core = self.store, self.core
        s.add_getter(0x6041, self.statusword)
        s.add_getter(0x6061, lambda: int(s.get(0x6060)))
        s.add_getter(0x1001, lambda: self.emcy.error_register)
        s.add_getter(0x603F, lambda: self.emcy.last_code)
        s.add_getter(0x6064, lambda: to_units(self._position_rad, POSITION_FACTOR))
        s.add_getter(0x606B, lambda: to_units(core.reference.demand, VELOCITY_FACTOR))
        s.add_getter(0x606C, lambda: to_units(core.drive.firmware_value("omega"), VELOCITY_FACTOR))
        s.add_getter(0x6077, lambda: self.rated.torque_per_mille(core.drive.firmware_value("i_q") * self._k_t))
        s.add_getter(0x6078, lambda: self.rated.current_per_mille(core.drive.firmware_value("i_q")))
        s.add_getter(0x6075, lambda: int(round(self.rated.current_a * 1000)))
        s.add_getter(0x6076, lambda: int(round(self.rated.torque_nm * 1000)))
        s.add_getter(0x2000, lambda: CONTROLLER_NAMES.index(core.drive.controller))
        fw = ("i_q_ref", "s", "i_q", "i_d", "v_d", "v_q")
        for k, name in enumerate(fw):
            s.add_getter(0x2003 + k, lambda name=name: core.drive.firmware_value(name))
        s.add_getter(0x2009, lambda: float(core.drive.plant_params[0]["v_dc"]))
        s.add_getter(0x200A, lambda: core.drive.firmware_value("i_q") * self._k_t)
        s.add_getter(0x200B, lambda: int(core.fault_code))
        s.add_getter(0x200C, lambda: core.time_us & 0xFFFFFFFF)
        for index, (field, factor) in TELEMETRY_OBJECTS.items():
            s.add_getter(index, lambda field=field, factor=factor: self._telemetry(field, factor))
        for index, (param, factor) in CORE_PARAM_OBJECTS.items():
            s.add_getter(index, lambda p=param, f=factor: to_units(core.read_param(p), f))
        s.add_getter(0x1003, lambda: len(self.emcy.history))
        for sub in range(1, em.HISTORY_DEPTH + 1):
            s.add_getter(0x1003, lambda k=sub - 1: self.emcy.history[k] if k < len(self.emcy.history) else 0, sub)
        for sub, name in enumerate(COUNTER_NAMES, start=1):
            s.add_getter(0x2010, lambda name=name: self.counter_value(name), sub)
        for spec in self._core_param_specs():
            s.add_getter(CORE_PARAM_BASE + spec.index, lambda i=spec.index: float(core.read_param(i)))
        s.add_validator(0x6060, self._check_mode)
        s.add_validator(0x1003, self._check_history_write, 0)
        s.add_validator(0x1006, self._check_cycle)
        s.add_validator(0x1005, self._check_sync_id)
        for sub in (1, 2):
            s.add_validator(0x1016, lambda v, sub=sub: self._check_consumer(sub, int(v)), sub)
        for index in (0x6072, 0x6073):
            s.add_validator(index, lambda v, i=index: self._write_current_limit(i, int(v)))
        for index, (param, factor) in CORE_PARAM_OBJECTS.items():
            s.add_validator(index, lambda v, p=param, f=factor: self._write_core_param(p, float(v) * f))
        for spec in self._core_param_specs():
            s.add_validator(CORE_PARAM_BASE + spec.index, lambda v, i=spec.index: self._write_core_param(i, float(v)))
        s.add_validator(0x2000, lambda v: self._select(int(v), int(s.get(0x2001))))
        s.add_validator(0x2001, lambda v: self._select(int(s.get(0x2000)), int(v)))
        s.add_validator(0x200E, self._check_watchdog_enable)
        s.add_observer(self._on_write)

    def _core_param_specs(self) -> list:
        """Core parameters that the EDS lists as 0x2100 + index."""
        return [spec for spec in self.core.params.specs if CORE_PARAM_BASE + spec.index in self.store.od.indices]

    def _apply_defaults_to_core(self) -> None:
        """Power-on / reset node: the EDS defaults of the objects that are core parameters go to the core."""
        for index, (param, factor) in CORE_PARAM_OBJECTS.items():
            default = self.store.od[index].default
            if default is not None:
                with contextlib.suppress(Exception):  # a default the core refuses (bridge on) stays as it is
                    self.core.write_param(param, float(default) * factor)
        self.core.set_torque_limit(self._torque_nm(int(self.store.get(0x6072))))
        self.core.torque_target(self._torque_nm(int(self.store.get(0x6071))), feed=False)
        self.core.select_torque_mode(int(self.store.get(0x6060)) == MODE_CST)

    def _torque_nm(self, per_mille: int) -> float:
        """Per mille of the rated torque 0x6076 → N·m."""
        return per_mille * self.rated.torque_nm / 1000.0

    def _telemetry(self, field: str, factor: float) -> int:
        value = self.core.drive.firmware_value("i_q") * self._k_t if field == "torque" else \
            self.core.drive.firmware_value(field)
        return to_units(value, factor)

    # --- validators ----------------------------------------------------------------------------
    def _write_core_param(self, param: int, value: float) -> None:
        try:
            self.core.write_param(param, value)
        except Exception as exc:  # ParamError carries the abort code
            raise core_abort(exc) from None

    def _write_current_limit(self, index: int, per_mille: int) -> None:
        other = int(self.store.get(0x6073 if index == 0x6072 else 0x6072))
        torque_pm, current_pm = (per_mille, other) if index == 0x6072 else (other, per_mille)
        amps = min(torque_pm * self.rated.torque_nm / self._k_t, current_pm * self.rated.current_a) / 1000.0
        self._write_core_param(PARAM_CURRENT_LIMIT, amps)
        if index == 0x6072:  # the CST torque limit (statusword bit 11 when |0x6071| exceeds it)
            self.core.set_torque_limit(self._torque_nm(per_mille))

    @staticmethod
    def _check_mode(value: object) -> None:
        if int(value) not in SUPPORTED_MODES:  # type: ignore[call-overload]
            raise SdoAbortError(ob.VALUE_RANGE, f"mode {value} is not supported (0x6502)")

    @staticmethod
    def _check_history_write(value: object) -> None:
        if int(value) != 0:  # type: ignore[call-overload]
            raise SdoAbortError(ob.VALUE_RANGE, "only 0 may be written (clears the history)")

    def _check_cycle(self, value: object) -> None:
        us = int(value)  # type: ignore[call-overload]
        slice_us = int(round(self.core.slice_s * 1e6))
        if us % slice_us:
            raise SdoAbortError(ob.VALUE_RANGE, f"the cycle must be a whole number of {slice_us} µs slices")

    @staticmethod
    def _check_sync_id(value: object) -> None:
        v = int(value)  # type: ignore[call-overload]
        if v & (1 << 30) or v & (1 << 29) or v & 0x1FFFF800:
            raise SdoAbortError(ob.VALUE_RANGE, "the drive is a SYNC consumer with an 11-bit id only")

    def _check_consumer(self, sub: int, value: int) -> None:
        """0x1016 entry ``sub``: reserved bits clear, and no producer monitored by two entries."""
        if value >> 24:
            raise SdoAbortError(ob.VALUE_RANGE, "bits 24-31 are reserved")
        node = (value >> 16) & 0xFF
        if node and value & 0xFFFF:
            other = int(self.store.get(0x1016, 3 - sub))
            if (other >> 16) & 0xFF == node and other & 0xFFFF:
                raise SdoAbortError(ob.PARAMETER_INCOMPATIBLE, "this producer is already monitored")

    def _check_watchdog_enable(self, value: object) -> None:
        if int(value) not in (0, 1):  # type: ignore[call-overload]
            raise SdoAbortError(ob.VALUE_RANGE)

    def _select(self, controller: int, gains: int) -> None:
        if not (0 <= controller < len(CONTROLLER_NAMES) and 0 <= gains < len(GAIN_SOURCES)):
            raise SdoAbortError(ob.VALUE_RANGE)
        try:
            self.core.select_controller(CONTROLLER_NAMES[controller], GAIN_SOURCES[gains])
        except Exception as exc:
            raise SdoAbortError(ob.DEVICE_STATE, str(exc)) from None

    # --- writes that act ----------------------------------------------------------------------
    def _on_write(self, index: int, subindex: int, value: object) -> None:
        if index == 0x6040:
            self.core.controlword(int(value), feed=self._watchdog_on())  # type: ignore[call-overload]
        elif index == 0x60FF:
            if self._watchdog_on():
                self.core.feed("velocity_target")
            if int(self.store.get(0x6060)) == MODE_CSV:
                self._csv_setpoint()
        elif index == 0x2002 and int(self.store.get(0x6060)) == MODE_CSV:
            self._csv_setpoint()
        elif index == 0x6071:
            if self._watchdog_on():
                self.core.feed("torque_target")
            self.core.torque_target(self._torque_nm(int(value)), feed=False)  # type: ignore[call-overload]
        elif index == 0x1003 and subindex == 0:
            self.emcy.clear_history()
        elif index == 0x1017:
            self._last_heartbeat_us = self.core.time_us
        elif index == 0x1016:
            self.heartbeats.reset()
        elif index == 0x6060:
            mode = int(value)  # type: ignore[call-overload]
            self.core.select_torque_mode(mode == MODE_CST)
            if mode == MODE_CSV:
                self._csv_setpoint()

    def _watchdog_on(self) -> bool:
        return int(self.store.get(0x200E)) == 1

    def _csv_setpoint(self) -> None:
        target = int(self.store.get(0x60FF)) * VELOCITY_FACTOR
        self.core.velocity_target(target, float(int(self.store.get(0x2002))), feed=False)

    # --- statusword ----------------------------------------------------------------------------
    def statusword(self) -> int:
        core = self.core
        mode = int(self.store.get(0x6060))
        enabled = core.state == State.OPERATION_ENABLED
        if mode == MODE_PV:
            target_reached = core.target_reached if core.halt else (enabled and self._in_window)
            limited = enabled and (self._pv_target_limited or core.internal_limit)
            oms12 = enabled and self._speed_zero
        else:
            target_reached, limited = core.target_reached, core.internal_limit
            oms12 = enabled and not core.halt
        voltage = core.state not in (State.NOT_READY_TO_SWITCH_ON, State.SWITCH_ON_DISABLED, State.FAULT)
        return statusword_bits(core.statusword, voltage=voltage, warning=bool(self.emcy.comm_errors),
                               target_reached=target_reached, internal_limit=limited, oms12=oms12)

    def _update_velocity_timers(self, now_us: int) -> None:
        """Statusword timers of PV: speed = 0 (0x606F for 0x6070) and target reached (0x606D for 0x606E)."""
        speed = self.core.drive.firmware_value("omega")
        limit = self.core.reference.limit
        target = max(-limit, min(limit, int(self.store.get(0x60FF)) * VELOCITY_FACTOR))
        zero = abs(speed) <= int(self.store.get(0x606F)) * VELOCITY_FACTOR
        inside = (abs(speed - target) <= int(self.store.get(0x606D)) * VELOCITY_FACTOR
                  and self.core.reference.demand == target)
        self._zero_since = (self._zero_since if self._zero_since is not None else now_us) if zero else None
        self._window_since = (self._window_since if self._window_since is not None else now_us) if inside else None
        self._speed_zero = zero and now_us - self._zero_since >= int(self.store.get(0x6070)) * 1000
        self._in_window = inside and now_us - self._window_since >= int(self.store.get(0x606E)) * 1000

    # --- core events ---------------------------------------------------------------------------
    def _on_event(self, event: Event) -> None:
        if isinstance(event, Emergency):
            self.emcy.fault(event.error_code, event.error_register, event.fault_code, event.time_us)
            self._send_emcy()
        elif isinstance(event, StateChanged):
            self._send_event_tpdos()

    # --- receiving -----------------------------------------------------------------------------
    def accepts(self, msg: can.Message) -> bool:
        """Acceptance filter (by id): NMT, SYNC, our SDO, our RPDOs, monitored heartbeats, the bench."""
        if msg.is_error_frame:
            return False
        if Codec.is_bench_frame(msg):
            return self._bench is None or self._bench.codec.addressed_to_node(msg)
        if msg.is_extended_id:
            return False
        cid = msg.arbitration_id
        return (cid in (nmt.NMT_ID, self._sync_id(), 0x600 + self.node_id) or cid in self.pdo.rpdo_by_id
                or nmt.HEARTBEAT_BASE < cid <= nmt.HEARTBEAT_BASE + 127)

    def receive(self, msg: can.Message) -> SyncRequest | None:
        """Apply one frame at a slice boundary; a SYNC returns the pacing loop's request. Never raises."""
        try:
            return self._receive(msg)
        except Exception as exc:
            self.core.internal_fault(f"CANopen receive: {type(exc).__name__}: {exc}")
            return None
        finally:
            if self.nmt_state == nmt.OPERATIONAL:
                self._send_event_tpdos()

    def _receive(self, msg: can.Message) -> SyncRequest | None:
        if msg.is_error_frame:
            return None
        if Codec.is_bench_frame(msg):
            if self._bench is None:
                self.core.counters.error("bench_disabled")
            elif not self._bench.handle(msg):
                self.counters["unknown"] += 1
            return None
        if msg.is_extended_id:
            self.counters["unknown"] += 1
            return None
        cid, data = msg.arbitration_id, bytes(msg.data)
        if msg.is_remote_frame or msg.is_fd:
            self.core.counters.error("format")
            return None
        if cid == nmt.NMT_ID:
            command = nmt.parse_command(data, self.node_id)
            if command is not None:
                self._nmt(command)
                self.counters["accepted"] += 1
            return None
        if nmt.HEARTBEAT_BASE < cid <= nmt.HEARTBEAT_BASE + 127:
            if len(data) == 1:
                self.heartbeats.heard(cid - nmt.HEARTBEAT_BASE, self.core.time_us)
                if not self.heartbeats.expired:
                    self._recovered(em.EMCY_HEARTBEAT_LOST)
            return None
        if self.nmt_state == nmt.STOPPED:
            self.counters["ignored_nmt_state"] += 1
            return None
        if cid == self._sync_id():
            if len(data) > 1:
                self.counters["pdo_length"] += 1
                self._comm_error(em.EMCY_SYNC_LENGTH)
                return None
            self.counters["accepted"] += 1
            now = self.core.time_us
            if self._sync_expired:
                self._recovered(em.EMCY_SYNC_TIMEOUT)
            self._last_sync_us, self._sync_expired = now, False
            self.pdo.on_sync()
            if self.nmt_state == nmt.OPERATIONAL and not self.lockstep:
                self._send_tpdos(self.pdo.sync_tpdos(now))
            if self.lockstep:
                cycle_us = int(self.store.get(0x1006)) or int(round(self.core.slice_s * 1e6))
                ticks = cycle_us * self.core.drive.cfg.tick_hz // 1_000_000
                return SyncRequest(ticks=ticks, sequence=data[0] if data else 0)
            return None
        if cid == 0x600 + self.node_id:
            response = self.sdo.handle(data)
            if response is not None:
                self._send(0x580 + self.node_id, response)
            self.counters["sdo_aborts"] = self.sdo.aborts
            self.counters["accepted"] += 1
            return None
        k = self.pdo.rpdo_by_id.get(cid)
        if k is not None:
            if self.nmt_state != nmt.OPERATIONAL:
                self.counters["ignored_nmt_state"] += 1
                return None
            try:
                self.pdo.receive(k, data, self.core.time_us)
            except PdoLengthError:
                self.counters["pdo_length"] += 1
                self._comm_error(em.EMCY_PDO_LENGTH)
                return None
            self._recovered(em.EMCY_PDO_LENGTH)
            if not self.pdo.any_timed_out():
                self._recovered(em.EMCY_RPDO_TIMEOUT)
            self.counters["accepted"] += 1
            return None
        self.counters["unknown"] += 1
        return None

    def _sync_id(self) -> int:
        return int(self.store.get(0x1005)) & 0x7FF

    # --- NMT -----------------------------------------------------------------------------------
    def _nmt(self, command: int) -> None:
        previous = self.nmt_state
        if command in (nmt.RESET_NODE, nmt.RESET_COMMUNICATION):
            if self.core.powered:
                self._abort_connection()
            if command == nmt.RESET_NODE:  # the application restarts: bridge off, every object at its default
                self.core.shutdown()
                self.store.reset(0x0000, 0xFFFF)
                self._apply_defaults_to_core()
                self._position_rad = 0.0
            else:  # the communication objects only
                self.store.reset(0x1000, 0x1FFF)
            self.sdo.reset()
            self.pdo.reset()
            self.heartbeats.reset()
            self.emcy.drop_queue()
            self._boot()
            return
        self.nmt_state = nmt.next_state(previous, command)
        if self.nmt_state == nmt.OPERATIONAL and previous != nmt.OPERATIONAL:
            self.pdo.forget_reception()
            self.pdo.mark_all_changed()
            self._last_sync_us = None
        if self.nmt_state == nmt.STOPPED and previous != nmt.STOPPED and self.core.powered:
            self._abort_connection()

    def _boot(self) -> None:
        self.nmt_state = nmt.PRE_OPERATIONAL
        self._send(nmt.HEARTBEAT_BASE + self.node_id, b"\x00")
        self._last_heartbeat_us = self.core.time_us

    # --- master loss ---------------------------------------------------------------------------
    def _comm_error(self, code: int) -> None:
        self.emcy.communication(code, int(self.core.fault_code), self.core.time_us)
        self._send_emcy()

    def _recovered(self, code: int) -> None:
        self.emcy.recovered(code, int(self.core.fault_code), self.core.time_us)
        self._send_emcy()

    def _master_lost(self, code: int, counter: str) -> None:
        self.counters[counter] += 1
        self._comm_error(code)
        if self.core.powered:
            self._abort_connection()

    def _abort_connection(self) -> None:
        """The reaction of 0x6007 (the drive is powered)."""
        option = int(self.store.get(0x6007))
        core = self.core
        if option == ABORT_FAULT:
            # the core's watchdog expiry is its "master lost" fault (CommandTimeout, emergency 0x8130,
            # fault reaction ramp); it fires in operation enabled at the end of the next slice
            self._connection_lost = True
        elif option == ABORT_DISABLE_VOLTAGE:
            core.controlword(0x00, feed=False)
        elif option == ABORT_QUICK_STOP:
            core.controlword(0x02, feed=False)

    def _supervise(self, now_us: int) -> None:
        if self.nmt_state == nmt.INITIALISING:
            return
        entries = nmt.HeartbeatConsumer.entries([int(self.store.get(0x1016, s)) for s in (1, 2)])
        for _node in self.heartbeats.check(entries, now_us):
            self._master_lost(em.EMCY_HEARTBEAT_LOST, "heartbeat_timeouts")
        if self.nmt_state != nmt.OPERATIONAL:
            return
        for _k in self.pdo.rpdo_timeouts(now_us):
            if self.core.state == State.OPERATION_ENABLED or self.core.powered:
                self._master_lost(em.EMCY_RPDO_TIMEOUT, "rpdo_timeouts")
        timeout_ms = int(self.store.get(0x200D))
        if (timeout_ms and self._last_sync_us is not None and not self._sync_expired
                and now_us - self._last_sync_us > timeout_ms * 1000):
            self._sync_expired = True
            self._master_lost(em.EMCY_SYNC_TIMEOUT, "sync_timeouts")

    # --- the slice -----------------------------------------------------------------------------
    def run_slice(self) -> None:
        """One slice: PV ramp, the core's ticks and supervision, then the face's timers and frames."""
        core = self.core
        if self._connection_lost:
            if core.state == State.OPERATION_ENABLED:
                core.watchdog.arm(-1e12)
            else:
                self._connection_lost = False
        elif not self._watchdog_on():
            core.feed("controlword")
        if int(self.store.get(0x6060)) == MODE_PV and core.state == State.OPERATION_ENABLED and not core.halt:
            wanted = int(self.store.get(0x60FF)) * VELOCITY_FACTOR
            limit = core.reference.limit
            target = max(-limit, min(limit, wanted))
            self._pv_target_limited = target != wanted
            accel = int(self.store.get(0x6083)) * 1e-3
            decel = int(self.store.get(0x6084)) * 1e-3
            slope, _ = profile_step(core.reference.demand, target, accel, decel, core.slice_s)
            core.velocity_target(core.reference.demand, slope, feed=False)
            core.reference.catch_up(0.0)
        core.run_slice(publish=self._publish)

    def _publish(self, slice_number: int) -> None:
        now = self.core.time_us
        if self._bench is not None and (frame := self._bench.status(slice_number)) is not None:
            self._transmit(frame)
        self._position_rad += self.core.drive.firmware_value("omega") * self.core.slice_s
        self._update_velocity_timers(now)
        self._supervise(now)
        period_ms = int(self.store.get(0x1017))
        if period_ms and now - self._last_heartbeat_us >= period_ms * 1000:
            self._send_heartbeat()
            self._last_heartbeat_us = now
        if self.nmt_state == nmt.OPERATIONAL:
            self._send_event_tpdos()
        self._send_emcy()

    def answer_sync(self, request: SyncRequest) -> None:
        """Lockstep: the SYNC's cycle has run; send its synchronous TPDOs."""
        if self.nmt_state == nmt.OPERATIONAL:
            self._send_tpdos(self.pdo.sync_tpdos(self.core.time_us))

    def send_idle(self) -> None:
        """Lockstep, no SYNC for a while: the heartbeat shows the node is alive."""
        if int(self.store.get(0x1017)):
            self._send_heartbeat()

    def stall(self, code: int) -> None:
        self.core.trip(code)

    def shutdown(self) -> None:
        self.core.shutdown()
        self._send_heartbeat()

    # --- sending -------------------------------------------------------------------------------
    def _send(self, can_id: int, data: bytes) -> None:
        self._transmit(can.Message(arbitration_id=can_id, data=data, is_extended_id=False))

    def _transmit(self, frame: can.Message) -> None:
        try:
            self.bus.send(frame)
            self.tx_frames += 1
        except can.CanError:
            self.counters["tx_errors"] += 1  # a full queue or bus-off must not stop the MCU

    def _send_heartbeat(self) -> None:
        self._send(nmt.HEARTBEAT_BASE + self.node_id, bytes([self.nmt_state]))

    def _send_tpdos(self, frames: list[tuple[int, bytes]]) -> None:
        for cid, data in frames:
            self._send(cid, data)

    def _send_event_tpdos(self) -> None:
        if self.nmt_state == nmt.OPERATIONAL:
            self._send_tpdos(self.pdo.event_tpdos(self.core.time_us))

    def _send_emcy(self) -> None:
        if self.nmt_state in (nmt.PRE_OPERATIONAL, nmt.OPERATIONAL):
            inhibit_us = int(self.store.get(0x1015)) * 100
            for frame in self.emcy.due(self.core.time_us, inhibit_us):
                self._send(self.emcy.cob_id, frame)

    def counter_value(self, name: str) -> int:
        """One of :data:`COUNTER_NAMES` (32-bit total, as 0x2010 reports it)."""
        live = {"overrun": lambda: self.core.counters.errors.get("overrun", 0),
                "slice_overruns": lambda: self.core.overruns, "late_slices": lambda: self.core.late_slices,
                "sdo_aborts": lambda: self.sdo.aborts}
        value = live[name]() if name in live else self.counters[name]
        return int(value) & 0xFFFFFFFF
