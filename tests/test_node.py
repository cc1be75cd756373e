"""The drive's CAN node, commanded only through frames on python-can's virtual bus.

The node is stepped directly (``receive`` at slice boundaries, then ``run_slice``), so every time below
is drive time, exact to the 1 ms slice. Covered: every CiA 402 transition and the Heartbeat that reports
it, controller select, parameter access with each coded refusal, and the telemetry cycle times.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from firmware_sim.can_node.cia402 import Controlword, State
from firmware_sim.can_node.database import load_bench_db, load_drive_db
from firmware_sim.can_node.node import NodeCfg
from firmware_sim.can_node.params import ParamStatus
from firmware_sim.config import CONTROLLER_NAMES, GAIN_SOURCES, DriveCfg

DISABLE_OPERATION = 0x07  # same bits as switch on; from operation enabled it means "disable operation"

S = State
# (controlword, state reported by the heartbeat afterwards); together the rows pass every transition
# of the device state machine that a controlword causes (CiA 402 transitions 2-12 except the quick
# stop and fault ones, which have their own tests below).
WALK = [
    (Controlword.SHUTDOWN, S.READY_TO_SWITCH_ON),           # 2
    (Controlword.SWITCH_ON, S.SWITCHED_ON),                 # 3
    (Controlword.ENABLE_OPERATION, S.OPERATION_ENABLED),    # 4
    (DISABLE_OPERATION, S.SWITCHED_ON),            # 5
    (Controlword.SHUTDOWN, S.READY_TO_SWITCH_ON),           # 6
    (Controlword.SWITCH_ON, S.SWITCHED_ON),
    (Controlword.ENABLE_OPERATION, S.OPERATION_ENABLED),
    (Controlword.SHUTDOWN, S.READY_TO_SWITCH_ON),           # 8
    (Controlword.DISABLE_VOLTAGE, S.SWITCH_ON_DISABLED),    # 7
    (Controlword.SHUTDOWN, S.READY_TO_SWITCH_ON),
    (Controlword.SWITCH_ON, S.SWITCHED_ON),
    (Controlword.DISABLE_VOLTAGE, S.SWITCH_ON_DISABLED),    # 10
    (Controlword.SHUTDOWN, S.READY_TO_SWITCH_ON),
    (Controlword.SWITCH_ON, S.SWITCHED_ON),
    (Controlword.ENABLE_OPERATION, S.OPERATION_ENABLED),
    (Controlword.DISABLE_VOLTAGE, S.SWITCH_ON_DISABLED),    # 9
    (Controlword.SHUTDOWN, S.READY_TO_SWITCH_ON),
    (Controlword.QUICK_STOP, S.SWITCH_ON_DISABLED),         # 7 via quick stop
    (Controlword.SHUTDOWN, S.READY_TO_SWITCH_ON),
    (Controlword.SWITCH_ON, S.SWITCHED_ON),
    (Controlword.QUICK_STOP, S.SWITCH_ON_DISABLED),         # 10 via quick stop
]


def test_power_up_state_is_reported_by_the_first_cyclic_heartbeat(node_rig):
    rig = node_rig()
    rig.step(100)
    beats = rig.named("Heartbeat")
    assert len(beats) == 1 and beats[0].t == pytest.approx(0.1)
    assert beats[0].signals["State"] == S.SWITCH_ON_DISABLED
    assert beats[0].signals["FaultCode"] == 0
    assert not rig.drive.enabled


def test_every_controlword_transition_is_reported_by_one_heartbeat(node_rig):
    rig = node_rig()
    for i, (cw, wanted) in enumerate(WALK):
        since = rig.mark()
        rig.command(cw)
        # the heartbeat is sent at once, on reception, not at the next 100 ms cycle
        assert rig.heartbeat_states(since) == [wanted], f"step {i}: controlword {int(cw):#04x}"
        assert rig.node.state == wanted
        assert rig.drive.enabled == (wanted == S.OPERATION_ENABLED), f"step {i}: bridge"
        rig.step(2)  # let a few slices run in the new state; nothing else may change
        assert rig.state_changes(since) == [wanted]


@pytest.mark.parametrize(("state_path", "cw"), [
    ((), Controlword.SWITCH_ON),  # switch on disabled: needs shutdown first
    ((), Controlword.ENABLE_OPERATION),
    ((Controlword.SHUTDOWN,), Controlword.ENABLE_OPERATION),  # ready: needs switch on first
    ((Controlword.SHUTDOWN, Controlword.SWITCH_ON, Controlword.ENABLE_OPERATION),
     Controlword.FAULT_RESET),  # fault reset outside fault
])
def test_a_controlword_that_does_not_apply_changes_nothing(node_rig, state_path, cw):
    rig = node_rig()
    for c in state_path:
        rig.command(c)
    before = rig.node.state
    since = rig.mark()
    rig.command(cw)
    assert rig.node.state == before
    assert rig.heartbeat_states(since) == []


def test_quick_stop_ramps_down_then_switch_on_disabled(node_rig):
    rig = node_rig()
    rig.enable()
    rig.run(0.15, speed=120.0)
    assert rig.speed() == pytest.approx(120.0, abs=0.5)
    since = rig.mark()
    rig.command(Controlword.QUICK_STOP)
    t_qs = rig.node.time_s
    assert rig.heartbeat_states(since) == [S.QUICK_STOP_ACTIVE]
    speeds, refs = [], []
    while rig.node.state == S.QUICK_STOP_ACTIVE and rig.node.time_s - t_qs < 0.195:
        rig.step()
        assert rig.drive.enabled or rig.node.state == S.SWITCH_ON_DISABLED, "bridge opened during the ramp"
        refs.append(rig.named("TelemetrySpeed")[-1].signals["SpeedRef"])
        speeds.append(rig.speed())
    assert rig.state_changes(since) == [S.QUICK_STOP_ACTIVE, S.SWITCH_ON_DISABLED]
    assert not rig.drive.enabled
    # the reference ramps at the quick-stop deceleration (2000 rad/s² = 2 rad/s per 1 ms slice) ...
    decel = rig.node.cfg.quick_stop_decel_rad_s2
    steps = -np.diff(refs[:40])
    assert steps == pytest.approx(decel * rig.node.slice_s, abs=2e-3)  # SpeedRef LSB 0.001 rad/s
    # ... and the motor follows it down; the bridge opens after the ramp (120/2000 s), the standstill
    # dwell (quick_stop_dwell_s) and at most the speed loop's lag behind the ramp
    assert np.all(np.diff(speeds) < 0.5)
    t_stop = rig.named("Heartbeat", since)[-1].t - t_qs
    dwell = rig.node.cfg.quick_stop_dwell_s
    assert 120.0 / decel + dwell <= t_stop <= 120.0 / decel + dwell + 0.030
    assert abs(rig.speed()) < rig.node.cfg.stop_speed_rad_s


def test_enable_operation_during_quick_stop_resumes(node_rig):
    rig = node_rig()
    rig.enable()
    rig.run(0.1, speed=100.0)
    rig.command(Controlword.QUICK_STOP)
    rig.step(10)
    assert rig.node.state == S.QUICK_STOP_ACTIVE
    since = rig.mark()
    rig.command(Controlword.ENABLE_OPERATION)
    assert rig.heartbeat_states(since) == [S.OPERATION_ENABLED]
    rig.run(0.15, speed=100.0)
    assert rig.speed() == pytest.approx(100.0, abs=0.5)


def test_fault_then_fault_reset(node_rig):
    """A fault (here the command timeout) goes through fault reaction to Fault; the reset edge clears it."""
    rig = node_rig()
    rig.enable()
    rig.run(0.05, speed=50.0)
    since = rig.mark()
    rig.step(200)  # silent host: the watchdog trips, the reaction ramps down, the bridge opens
    changes = rig.state_changes(since)  # may start with a cyclic operation-enabled heartbeat
    assert changes[-2:] == [S.FAULT_REACTION_ACTIVE, S.FAULT] and changes[0] in (S.OPERATION_ENABLED, changes[-2])
    assert rig.last_heartbeat()["FaultCode"] == 5
    assert not rig.drive.enabled
    # in Fault only the reset applies
    for cw in (Controlword.SHUTDOWN, Controlword.SWITCH_ON, Controlword.ENABLE_OPERATION):
        mark = rig.mark()
        rig.command(cw)
        assert rig.node.state == S.FAULT and rig.heartbeat_states(mark) == []
    mark = rig.mark()
    rig.command(Controlword.FAULT_RESET)
    assert rig.heartbeat_states(mark) == [S.SWITCH_ON_DISABLED]
    assert rig.last_heartbeat()["FaultCode"] == 0
    (emcy,) = rig.named("Emergency", mark)
    assert emcy.signals["ErrorCode"] == 0 and emcy.signals["FaultCode"] == 0
    rig.enable()
    rig.run(0.1, speed=50.0)
    assert rig.speed() == pytest.approx(50.0, abs=0.5)


def test_fault_reset_needs_a_rising_edge(node_rig):
    rig = node_rig()
    rig.enable()
    rig.command(Controlword.ENABLE_OPERATION | Controlword.FAULT_RESET)  # bit 7 set while enabled: no change
    assert rig.node.state == S.OPERATION_ENABLED
    rig.step(250)  # no more frames: command timeout, fault reaction with its standstill dwell
    assert rig.node.state == S.FAULT
    rig.command(Controlword.FAULT_RESET)  # bit 7 was already set: no edge
    assert rig.node.state == S.FAULT
    rig.command(Controlword.DISABLE_VOLTAGE)
    rig.command(Controlword.FAULT_RESET)
    assert rig.node.state == S.SWITCH_ON_DISABLED


@pytest.mark.parametrize("index", range(len(CONTROLLER_NAMES)))
def test_controller_select_is_reported_by_the_heartbeat(node_rig, index):
    start = CONTROLLER_NAMES[(index + 1) % len(CONTROLLER_NAMES)]
    rig = node_rig(controller=start)
    since = rig.mark()
    rig.send("ControllerSelect", Controller=index, GainSource=GAIN_SOURCES.index("equations"))
    beats = rig.named("Heartbeat", since)
    assert [b.signals["Controller"] for b in beats] == [index]
    assert rig.drive.controller == CONTROLLER_NAMES[index]
    rig.step(100)
    assert rig.last_heartbeat()["Controller"] == index


def test_controller_select_by_name_and_gain_source(node_rig):
    rig = node_rig(controller="pi-paper")
    rig.send("ControllerSelect", Controller="PTASMSC_V2", GainSource="PAPER_TABLE")
    assert rig.last_heartbeat()["Controller"] == CONTROLLER_NAMES.index("ptasmsc-v2")
    by_table = float(rig.drive.fw_params[0]["c1"])
    rig.send("ControllerSelect", Controller="PTASMSC_V2", GainSource="EQUATIONS")
    assert float(rig.drive.fw_params[0]["c1"]) != by_table  # the two gain sources give different c1
    rig.enable()
    rig.run(0.1, speed=80.0)
    assert rig.speed() == pytest.approx(80.0, abs=0.5)


# --- parameters ------------------------------------------------------------------------------------
def _param(rig, op: int, index: int, value: float = 0.0) -> dict:
    since = rig.mark()
    rig.send("ParamRequest", Op=op, Index=index, Value=value)
    (resp,) = rig.named("ParamResponse", since)
    assert resp.signals["Op"] == op and resp.signals["Index"] == index
    return resp.signals


READ, WRITE = 1, 2


def test_parameter_read_and_write_are_acknowledged(node_rig):
    rig = node_rig(drive_cfg=DriveCfg(current_limit_a=35.0))
    assert _param(rig, READ, 0x0002) == {"Status": 0, "Op": READ, "Index": 2, "Value": pytest.approx(100.0)}
    resp = _param(rig, WRITE, 0x0002, 250.0)
    assert resp["Status"] == ParamStatus.OK and resp["Value"] == pytest.approx(250.0)
    assert rig.node.watchdog_timeout_s == pytest.approx(0.25)
    assert _param(rig, READ, 0x0002)["Value"] == pytest.approx(250.0)
    assert _param(rig, READ, 0x0001)["Value"] == pytest.approx(35.0)
    assert _param(rig, WRITE, 0x0001, 12.5)["Status"] == ParamStatus.OK
    assert float(rig.drive.fw_params[0]["i_max"]) == pytest.approx(12.5)
    assert _param(rig, READ, 0x0010)["Value"] == pytest.approx(10_000.0)   # tick_hz
    assert _param(rig, READ, 0x0013)["Value"] == pytest.approx(1.0)        # node id


def test_parameter_write_takes_effect_on_the_drive(node_rig):
    """Speed limit written over CAN: a setpoint above the new limit is limited to it (CiA 402)."""
    rig = node_rig()
    assert _param(rig, WRITE, 0x0004, 90.0)["Status"] == ParamStatus.OK
    rig.enable()
    rig.run(0.1, speed=80.0)
    before = rig.node.rx_errors["range"]
    rig.send("SpeedSetpoint", SpeedRef=95.0, AccelFeedForward=0)
    assert rig.node.rx_errors["range"] == before and rig.node.speed_ref == pytest.approx(90.0)


@pytest.mark.parametrize(("op", "index", "value", "status"), [
    (READ, 0x7777, 0.0, ParamStatus.UNKNOWN_INDEX),
    (WRITE, 0x7777, 1.0, ParamStatus.UNKNOWN_INDEX),
    (WRITE, 0x0010, 20_000.0, ParamStatus.READ_ONLY),      # tick_hz
    (WRITE, 0x0013, 2.0, ParamStatus.READ_ONLY),           # node_id
    (WRITE, 0x0002, 5.0, ParamStatus.OUT_OF_RANGE),        # watchdog 10..10000 ms
    (WRITE, 0x0002, 20_000.0, ParamStatus.OUT_OF_RANGE),
    (WRITE, 0x0001, 0.0, ParamStatus.OUT_OF_RANGE),        # current limit 0.1..60 A
    (WRITE, 0x0004, 1500.0, ParamStatus.OUT_OF_RANGE),     # speed limit 1..1000 rad/s
])
def test_parameter_refusals_are_coded_and_change_nothing(node_rig, op, index, value, status):
    rig = node_rig()
    before = (rig.node.watchdog_timeout_s, rig.node.speed_limit, rig.drive.fw_params.copy())
    resp = _param(rig, op, index, value)
    assert resp["Status"] == status
    assert (rig.node.watchdog_timeout_s, rig.node.speed_limit) == before[:2]
    assert rig.drive.fw_params.tobytes() == before[2].tobytes()
    if status != ParamStatus.UNKNOWN_INDEX:  # the response carries the unchanged current value
        assert resp["Value"] == pytest.approx(_param(rig, READ, index)["Value"])
    assert sum(rig.node.rx_errors.values()) == 0  # a refused request is answered, not a frame error


def test_parameter_wrong_state(node_rig):
    """eps and mu of the sliding-mode law may be written only while the bridge is off."""
    rig = node_rig()
    rig.enable()
    eps = _param(rig, READ, 0x0024)["Value"]
    resp = _param(rig, WRITE, 0x0024, eps * 2 + 1.0)
    assert resp["Status"] == ParamStatus.WRONG_STATE and resp["Value"] == pytest.approx(eps)
    assert _param(rig, WRITE, 0x0025, 1.0)["Status"] == ParamStatus.WRONG_STATE
    rig.command(Controlword.DISABLE_VOLTAGE)
    resp = _param(rig, WRITE, 0x0024, eps * 2 + 1.0)
    assert resp["Status"] == ParamStatus.OK and resp["Value"] == pytest.approx(eps * 2 + 1.0, rel=1e-6)


def test_watchdog_timeout_written_by_parameter_is_read_back_in_float32(node_rig):
    rig = node_rig()
    assert _param(rig, WRITE, 0x0002, 123.4)["Value"] == pytest.approx(123.4, rel=1e-7)


# --- telemetry -------------------------------------------------------------------------------------
def _cyclic_drive_messages() -> dict[str, int]:
    """Messages the Drive (or its bench) sends cyclically, with GenMsgCycleTime (ms) from the DBCs."""
    out = {}
    for db, sender in ((load_drive_db(), "Drive"), (load_bench_db(), "Bench")):
        for m in db.messages:
            if sender in m.senders and m.cycle_time:
                out[m.name] = m.cycle_time
    return out


def test_dbc_cycle_times_are_the_documented_ones():
    assert _cyclic_drive_messages() == {
        "Heartbeat": 100, "TelemetrySpeed": 1, "TelemetryCurrent": 1, "TelemetryVoltage": 10,
        "TelemetryTime": 10, "McuStatus": 100, "BenchStatus": 1}


def test_telemetry_cycle_times_equal_the_dbc(node_rig):
    rig = node_rig(node_cfg=NodeCfg())
    rig.enable()
    rig.run(0.05, speed=60.0)
    since = rig.mark()
    rig.run(1.0, speed=60.0)
    for name, cycle_ms in _cyclic_drive_messages().items():
        times = np.array([f.t for f in rig.named(name, since)])
        assert len(times) == 1000 // cycle_ms, name
        assert np.diff(times) * 1e3 == pytest.approx(cycle_ms, abs=1e-6), name
    # the drive's own clock in TelemetryTime agrees: 10 ms and 100 ticks apart
    tt = rig.named("TelemetryTime", since)
    us = np.array([f.signals["DriveTimeUs"] for f in tt])
    ticks = np.array([f.signals["TickCounter"] for f in tt])
    assert set(np.diff(us)) == {10_000} and set(np.diff(ticks)) == {100}
    assert us[-1] == round(rig.node.time_s * 1e6)
    # one telemetry snapshot per slice: the 1 ms speed frame carries the measured speed after the slice
    assert rig.named("TelemetrySpeed")[-1].signals["Speed"] == pytest.approx(rig.speed(), abs=1e-3)


def test_heartbeat_alive_counter_counts_and_wraps(node_rig):
    rig = node_rig()
    rig.step(2000)
    alive = [f.signals["AliveCounter"] for f in rig.named("Heartbeat")]
    assert len(alive) == 20
    assert all((b - a) % 16 == 1 for a, b in itertools.pairwise(alive))
    assert max(alive) == 15 and min(alive) == 0
