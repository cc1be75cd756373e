"""The drive core: everything a drive does, whatever protocol it speaks on the bus.

A *face* (the DBC face in :mod:`firmware_sim.can_node.node`, the CANopen face) is a thin adapter: it
decodes frames and calls the core, and turns the core's events and telemetry into frames. The core
knows nothing of CAN ids, DBCs or object dictionaries.

API (all speeds mechanical rad/s, accelerations rad/s², drive time from the tick counter)
------------------------------------------------------------------------------------------

``core = DriveCore(drive, CoreCfg(...), clock=time.perf_counter, node_id=0)``
    ``drive`` is a :class:`firmware_sim.drive.Drive`. ``CoreCfg.slice_ticks`` 0 = 1 ms of ticks.

Events, delivered synchronously, in order, to every ``core.subscribe(listener)``:
    - ``StateChanged(previous, state)``: report the state now (DBC: Heartbeat; CANopen: statusword).
    - ``Emergency(error_code, error_register, fault_code, time_us)``: CiA 301 EMCY fields; the reset
      emergency is ``Emergency(0, 0, 0, t)``. ``time_us`` is the drive time of the latch (or reset).
    - ``LimitChanged(active)``: statusword bit 11 changed.

Inputs (call them at slice boundaries, i.e. between two ``run_slice`` calls):
    - ``core.controlword(cw, feed=True) -> State``: CiA 402 controlword incl. halt (bit 8) and the
      fault-reset edge (bit 7). ``feed=False`` for a fail-safe command from a frame whose E2E counter
      was not in sequence (it must not keep the watchdog alive).
    - ``core.velocity_target(value, accel, feed=True) -> limited``: the velocity setpoint and its rate,
      valid from the next slice; beyond ``speed_limit`` it is limited (statusword bit 11).
    - ``core.select_torque_mode(on)``, ``core.torque_target(value_nm, feed=True) -> limited``,
      ``core.set_torque_limit(limit_nm)``: torque mode (CiA 402 CST): in operation enabled the speed
      controller is bypassed and i_q* = clip(T*, ±limit)/K̂_t, clipped to the current limit; beyond the
      limit statusword bit 11 is set. Read-outs ``core.torque_mode``, ``core.torque_target_nm``,
      ``core.torque_limit_nm``.
    - ``core.feed(stream) -> bool``: feed the watchdog from a named stream (``watchdog.FEEDS``:
      ``"controlword"``, ``"velocity_target"``, ``"torque_target"``; the calls above feed themselves).
    - ``core.select_controller(name, gains=None)``: ``config.CONTROLLER_NAMES`` / ``GAIN_SOURCES``.
    - ``core.read_param(index) -> float``, ``core.write_param(index, value) -> float``: raise
      :class:`~.params.ParamError` whose ``abort`` is the CiA 301 SDO abort code (:class:`~.params.SdoAbort`).
      ``core.params.specs`` lists every parameter (index, key, unit, access, range); a face adds its
      own with ``core.add_param(ParamSpec(...), read, write)``.
    - ``core.bench``: the emulated bench (:class:`~.bench.Bench`: load, cogging, plant shift, noise).
    - ``core.internal_fault(detail)``: a face's handler raised: counted (``"handler"``) and fault
      InternalError with its emergency.
    - ``core.trip(code)``: open the bridge at once and latch ``code`` (lockstep host stalled).
    - ``core.counters.error(kind)`` / ``core.counters.accept(message)``: 32-bit totals per error class
      (:data:`~.counters.ERROR_CLASSES`) and per accepted message.

Time:
    - ``core.run_slice(publish=None)``: run ``core.slice_ticks`` control ticks with the reference of
      the state (following the setpoint, halt ramp, quick-stop/fault-reaction ramp, or 0), supervise
      (firmware faults, watchdog, end of ramps), then call ``publish(slice_number)`` so the face sends
      its cyclic frames inside the measured slice budget.
    - ``core.shutdown()``: the process ends; bridge off.

Read-outs: ``core.state``, ``core.statusword``, ``core.fault_code``, ``core.error_register``,
``core.halt``, ``core.target_reached``, ``core.internal_limit``, ``core.powered``, ``core.time_s``,
``core.time_us``, ``core.slice_s``, ``core.snapshot() -> Telemetry``, ``core.mcu_load()``,
``core.overruns``, ``core.late_slices`` (the pacing loop increments it), ``core.bench.status()``.

Pacing is face-agnostic (:mod:`firmware_sim.can_node.pacing`): a face's ``receive(msg)`` returns a
``SyncRequest(ticks, sequence)`` when a frame is its lockstep clock (DBC: ``BenchSync``; CANopen:
SYNC 0x080) and the pacing loop runs the slices and calls the face's ``answer_sync``.
"""

from typing import TYPE_CHECKING

from firmware_sim._lazy import lazy_exports
from firmware_sim.core.cia402 import POWERED, STATUSWORD, Controlword, State, is_safer_command, next_state, statusword
from firmware_sim.core.counters import ERROR_CLASSES, INFO_CLASSES, Counters
from firmware_sim.core.faults import FAULT_INTERNAL_ERROR, FAULT_NAMES, FAULTS, emergency_fields
from firmware_sim.core.params import PARAMETERS, Access, ParamError, ParamSpec, ParamStatus, SdoAbort
from firmware_sim.core.reference import ReferenceGenerator
from firmware_sim.core.watchdog import FEEDS, Watchdog

if TYPE_CHECKING:
    from firmware_sim.core.bench import Bench
    from firmware_sim.core.drive_core import (
        RX_FIFO_DEPTH,
        CoreCfg,
        DriveCore,
        Emergency,
        Event,
        LimitChanged,
        StateChanged,
        Telemetry,
    )

_LAZY = {"Bench": "firmware_sim.core.bench",
         **dict.fromkeys(("RX_FIFO_DEPTH", "CoreCfg", "DriveCore", "Emergency", "Event", "LimitChanged",
                          "StateChanged", "Telemetry"), "firmware_sim.core.drive_core")}
"""Names whose modules import the compiled drive (numba, ~0.2 s): loaded on first use, so that a tool
that needs only the fault table or the parameter list (``pmsm-host --help``, the sweep's row writer)
starts without the compiler."""

__getattr__ = lazy_exports(__name__, _LAZY)

__all__ = [
    "ERROR_CLASSES", "FAULTS", "FAULT_INTERNAL_ERROR", "FAULT_NAMES", "FEEDS", "INFO_CLASSES", "PARAMETERS",
    "POWERED", "RX_FIFO_DEPTH", "STATUSWORD", "Access", "Bench", "Controlword", "CoreCfg", "Counters",
    "DriveCore", "Emergency", "Event", "LimitChanged", "ParamError", "ParamSpec", "ParamStatus",
    "ReferenceGenerator", "SdoAbort", "State", "StateChanged", "Telemetry", "Watchdog", "emergency_fields",
    "is_safer_command", "next_state", "statusword",
]
