"""Watchdog, protections and robustness of the drive's CAN node against bad input.

Same set-up as test_node.py: a host bus and a DriveNode on python-can's virtual bus, stepped slice by
slice (1 ms of drive time), so every time measured here is drive time and exact to the slice.
"""

from __future__ import annotations

import random

import can
import numpy as np
import pytest

from firmware_sim.can_node.cia402 import Controlword, State
from firmware_sim.can_node.database import BENCH_BASE, Codec, frame_id_for, load_bench_db, load_drive_db
from firmware_sim.can_node.e2e import e2e_p01_crc
from firmware_sim.can_node.node import NodeCfg
from firmware_sim.config import CONTROLLER_NAMES, DriveCfg
from firmware_sim.mcu import layout

S = State
SPEED = 100.0
SLICE = 0.001

_DRIVE_DB = load_drive_db()
FAULT_CODES = {name: code for code, name in
               ((int(k), str(v)) for k, v in _DRIVE_DB.get_message_by_name("Heartbeat")
                .get_signal_by_name("FaultCode").choices.items())}
EMCY_CODES = {str(v): int(k) for k, v in
              _DRIVE_DB.get_message_by_name("Emergency").get_signal_by_name("ErrorCode").choices.items()}
COUNTER_SIGNAL = {"crc": "RxCrcErrors", "counter": "RxCounterErrors", "length": "RxLengthErrors",
                  "range": "RxRangeErrors", "unknown": "RxUnknownFrames"}
HEARTBEAT_CLASS = {"format": "length"}
"""Error classes the heartbeat reports in another class's counter (RxLengthErrors = length + format)."""


def heartbeat_counts(counts: dict) -> dict:
    """The heartbeat's five 8-bit counters expected for 32-bit ``counts`` by error class."""
    out = dict.fromkeys(COUNTER_SIGNAL, 0)
    for kind, n in counts.items():
        kind = HEARTBEAT_CLASS.get(kind, kind)
        if kind in out:
            out[kind] += n
    return out


def running(node_rig, speed: float = SPEED, **kwargs):
    """A rig whose drive is enabled and settled at ``speed`` (the host feeding it every 10 ms)."""
    rig = node_rig(**kwargs)
    rig.enable()
    rig.run(0.15, speed=speed)
    assert rig.speed() == pytest.approx(speed, abs=0.5)
    return rig


def run_until_emergency(rig, max_s: float = 2.0):
    since = rig.mark()
    for _ in range(int(round(max_s / SLICE))):
        rig.step()
        if rig.named("Emergency", since):
            return rig.named("Emergency", since)[0], since
    raise AssertionError(f"no Emergency within {max_s} s (state {rig.node.state.name})")


# --- watchdog --------------------------------------------------------------------------------------
def _expiry(rig) -> tuple[float, dict, list]:
    last = rig.last_feed_s
    emcy, since = run_until_emergency(rig)
    beat = next(b for b in rig.named("Heartbeat", since) if b.signals["State"] != S.OPERATION_ENABLED)
    assert beat.t == emcy.t, "the heartbeat reporting the fault goes out with the Emergency"
    assert beat.signals["FaultCode"] == FAULT_CODES["CommandTimeout"]
    assert beat.signals["State"] == S.FAULT_REACTION_ACTIVE
    assert emcy.signals["ErrorCode"] == EMCY_CODES["CommandTimeout"] == 0x8130
    assert emcy.signals["FaultCode"] == FAULT_CODES["CommandTimeout"]
    return emcy.t - last, emcy.signals, rig.named("Heartbeat", since)


@pytest.mark.parametrize(("how", "timeout_s"), [
    ("default", 0.100),
    ("param", 0.250),
    ("nodecfg", 0.250),
])
def test_watchdog_expires_one_timeout_after_the_last_valid_frame(node_rig, how, timeout_s):
    cfg = NodeCfg(watchdog_timeout_s=timeout_s) if how == "nodecfg" else NodeCfg()
    if how == "param":  # writable with the bridge off only: written before enabling
        rig = node_rig(node_cfg=cfg)
        rig.send("ParamRequest", Op=2, Index=0x0002, Value=timeout_s * 1e3)
        assert rig.named("ParamResponse")[-1].signals["Status"] == 0
        rig.enable()
        rig.run(0.15, speed=SPEED)
    else:
        rig = running(node_rig, node_cfg=cfg)
    rig.setpoint(SPEED)  # the last valid frame
    expiry, emcy, _ = _expiry(rig)
    print(f"watchdog {how} {timeout_s * 1e3:g} ms: expired {expiry * 1e3:.3f} ms after the last valid frame")
    # never early; at the latest at the end of the slice in which the timeout ran out
    assert timeout_s < expiry <= timeout_s + SLICE + 1e-9
    assert emcy["DriveTimeMs"] == round(rig.named("Emergency")[0].t * 1e3)


def test_watchdog_fed_every_50_ms_for_one_second_never_trips(node_rig):
    rig = running(node_rig)
    since = rig.mark()
    rig.run(1.0, speed=SPEED, period_s=0.050)
    assert rig.named("Emergency", since) == []
    assert set(rig.heartbeat_states(since)) == {S.OPERATION_ENABLED}
    assert rig.speed() == pytest.approx(SPEED, abs=0.5)


def test_watchdog_fed_by_commands_alone(node_rig):
    rig = running(node_rig)
    since = rig.mark()
    for _ in range(20):
        rig.command(Controlword.ENABLE_OPERATION)
        rig.step(50)
    assert rig.named("Emergency", since) == [] and rig.node.state == S.OPERATION_ENABLED


def test_after_the_watchdog_trips_the_drive_ramps_down_and_opens_the_bridge(node_rig):
    rig = running(node_rig)
    rig.setpoint(SPEED)
    emcy, since = run_until_emergency(rig)
    t_trip = emcy.t
    refs, speeds, enabled = [], [], []
    while rig.node.state == S.FAULT_REACTION_ACTIVE and rig.node.time_s - t_trip < 0.5:
        rig.step()
        refs.append(rig.named("TelemetrySpeed")[-1].signals["SpeedRef"])
        speeds.append(rig.speed())
        enabled.append(rig.drive.enabled)
    assert rig.node.state == S.FAULT
    assert rig.state_changes(since)[-2:] == [S.FAULT_REACTION_ACTIVE, S.FAULT]
    assert all(enabled[:-1]), "the bridge stays on (braking) during the fault reaction"
    assert not rig.drive.enabled, "the bridge opens at the end of the reaction"
    decel = rig.node.cfg.quick_stop_decel_rad_s2
    ramp = np.array(refs[:40])
    assert -np.diff(ramp) == pytest.approx(decel * SLICE, abs=2e-3)  # the quick-stop ramp, not a coast
    assert abs(speeds[-1]) < rig.node.cfg.stop_speed_rad_s
    t_stop = rig.named("Heartbeat", since)[-1].t - t_trip
    dwell = rig.node.cfg.quick_stop_dwell_s
    # frame times: the lower bound may come out a rounding below (0.05 as 0.0499…)
    assert SPEED / decel + dwell - 1e-9 <= t_stop <= SPEED / decel + dwell + 0.030
    # a coasting motor would still turn at SPEED * exp(-t B/J) = 84 rad/s after 60 ms
    rig.step(100)
    assert abs(rig.speed()) < 2.0 and rig.node.state == S.FAULT


# --- protections -----------------------------------------------------------------------------------
def _over_current(rig):
    # the current limit cannot be raised to the trip over CAN (nor while enabled): a firmware record
    # corrupted to 35 A stands in for a current-loop fault; the step to 200 rad/s then asks for 35 A and
    # the trip is at 10 A
    rig.drive.fw_params[0]["i_max"] = 35.0
    rig.setpoint(200.0)


def _current_limit_back(rig):
    rig.drive.fw_params[0]["i_max"] = 5.0


def _over_speed(rig):
    rig.setpoint(100.0)  # trip at 50 rad/s


def _dc_over(rig):
    rig.drive.set_dc_link(500.0)


def _dc_under(rig):
    rig.drive.set_dc_link(100.0)


RK4_PLANT = dict(plant_integrator="rk4", plant_substeps=4)
"""A plant that can blow up: the exact integrator sub-steps a stiff plant and stays finite, RK4 × 4 does not."""


def _diverge(rig):
    # the bench's inductance and inertia factors at their DBC minimum: the plant's RK4 × 4 blows up
    rig.send("BenchPlantShift", RsFactor=0.01, LFactor=0.01, PsiFactor=2.55, JFactor=0.01, BFactor=0.0)


def _nominal_plant(rig):
    rig.send("BenchPlantShift", RsFactor=1.0, LFactor=1.0, PsiFactor=1.0, JFactor=1.0, BFactor=1.0)


FAULT_CASES = {
    # name: (drive settings, cause, undo before the reset, speed that is safe afterwards)
    "OverCurrent": (dict(overcurrent_trip_a=10.0, current_limit_a=5.0), _over_current, _current_limit_back, SPEED),
    "OverSpeed": (dict(overspeed_trip_rad_s=50.0), _over_speed, None, 30.0),
    "DcLinkOverVoltage": ({}, _dc_over, lambda rig: rig.drive.set_dc_link(400.0), SPEED),
    "DcLinkUnderVoltage": ({}, _dc_under, lambda rig: rig.drive.set_dc_link(400.0), SPEED),
    "PlantDiverged": (RK4_PLANT, _diverge, _nominal_plant, SPEED),
}


@pytest.mark.parametrize("fault", list(FAULT_CASES))
def test_each_fault_is_reported_and_fault_reset_recovers(node_rig, fault):
    settings, cause, undo, safe_speed = FAULT_CASES[fault]
    rig = running(node_rig, speed=min(SPEED, safe_speed), drive_cfg=DriveCfg(**settings))
    code = FAULT_CODES[fault]
    assert code == getattr(layout, "FAULT_" + {"OverCurrent": "OVER_CURRENT", "OverSpeed": "OVER_SPEED",
                                                "DcLinkOverVoltage": "DC_LINK_OVER_VOLTAGE",
                                                "DcLinkUnderVoltage": "DC_LINK_UNDER_VOLTAGE",
                                                "PlantDiverged": "PLANT_DIVERGED"}[fault])
    cause(rig)
    emcy, since = run_until_emergency(rig, max_s=0.5)
    assert emcy.signals["FaultCode"] == code
    assert emcy.signals["ErrorCode"] == EMCY_CODES[fault]
    assert emcy.signals["ErrorRegister"] & 0x01
    rig.run(0.05, speed=None)  # the node keeps running (and reporting) in Fault
    assert rig.node.state == S.FAULT and rig.node.fault_code == code
    assert not rig.drive.enabled
    beats = rig.named("Heartbeat", since)
    assert [b.signals["FaultCode"] for b in beats] == [code] * len(beats)
    assert rig.state_changes(since) == [S.FAULT_REACTION_ACTIVE, S.FAULT]
    assert rig.named("Emergency", since) == [emcy]  # once per fault
    # undo the cause, reset, bring up again: the drive follows a setpoint
    if undo is not None:
        undo(rig)
    rig.run(0.05, speed=None)
    mark = rig.mark()
    rig.command(Controlword.FAULT_RESET)
    assert rig.heartbeat_states(mark) == [S.SWITCH_ON_DISABLED]
    assert rig.last_heartbeat()["FaultCode"] == 0
    assert [e.signals["ErrorCode"] for e in rig.named("Emergency", mark)] == [0]
    rig.enable()
    rig.run(0.3, speed=safe_speed)
    assert rig.node.state == S.OPERATION_ENABLED
    assert rig.speed() == pytest.approx(safe_speed, abs=0.5)


def test_drive_time_stays_on_the_slice_grid_when_the_plant_diverges(node_rig):
    """Every slice advances exactly slice_ticks ticks, also the one in which the plant blows up: the
    lockstep host counts drive time in slices and the drive reports it in BenchSyncDone/TelemetryTime."""
    rig = running(node_rig, drive_cfg=DriveCfg(**RK4_PLANT))
    ticks_before = rig.drive.ticks
    _diverge(rig)
    rig.step(20)
    assert rig.node.fault_code == FAULT_CODES["PlantDiverged"]
    assert rig.drive.ticks - ticks_before == 20 * rig.node.cfg.slice_ticks
    assert rig.named("TelemetryTime")[-1].signals["DriveTimeUs"] == round(rig.named("TelemetryTime")[-1].t * 1e6)


def test_a_fault_whose_cause_persists_latches_again_after_reset(node_rig):
    rig = running(node_rig)
    rig.drive.set_dc_link(500.0)
    run_until_emergency(rig)
    rig.run(0.02, speed=None)
    rig.command(Controlword.FAULT_RESET)
    emcy, _ = run_until_emergency(rig, max_s=0.01)
    assert emcy.signals["FaultCode"] == FAULT_CODES["DcLinkOverVoltage"]
    rig.step(2)
    assert rig.node.state == S.FAULT


def test_emergency_drive_time_is_the_drive_time_in_whole_ms(node_rig):
    """DriveTimeMs must agree with the drive clock (TelemetryTime) at any time, e.g. at 8.065 s."""
    rig = node_rig()
    rig.drive.fw_state[0]["ticks"] = 80_550  # as if the drive had been powered for 8.055 s
    rig.step(9)
    rig.drive.set_dc_link(500.0)
    emcy, _ = run_until_emergency(rig, max_s=0.001)  # latched at the end of the slice, at 8.065 s
    assert rig.drive.ticks == 80_650
    (tt,) = [f for f in rig.named("TelemetryTime") if f.t == emcy.t]  # the 10 ms frame of the same slice
    assert tt.signals["DriveTimeUs"] == 8_065_000
    assert emcy.signals["DriveTimeMs"] == tt.signals["DriveTimeUs"] // 1000


# --- bad input -------------------------------------------------------------------------------------
def _counter_of(msg: can.Message) -> int:
    return msg.data[1] & 0x0F


def _bad_dlc7(rig):
    good = rig.codec.encode("SpeedSetpoint", SpeedRef=150.0, AccelFeedForward=0)
    return can.Message(arbitration_id=good.arbitration_id, data=good.data[:7], dlc=7, is_extended_id=False)


def _bad_dlc0(rig):
    return can.Message(arbitration_id=rig.codec.frame_id("Command"), data=b"", dlc=0, is_extended_id=False)


def _remote(rig):
    return can.Message(arbitration_id=rig.codec.frame_id("SpeedSetpoint"), is_remote_frame=True, dlc=8,
                       is_extended_id=False)


def _bad_crc(rig):
    good = rig.codec.encode("SpeedSetpoint", SpeedRef=150.0, AccelFeedForward=0)
    data = bytearray(good.data)
    data[0] ^= 0x5A
    return can.Message(arbitration_id=good.arbitration_id, data=bytes(data), dlc=8, is_extended_id=False)


def _bad_crc_command(rig):
    good = rig.codec.encode("Command", Controlword=int(Controlword.DISABLE_VOLTAGE))
    data = bytearray(good.data)
    data[0] ^= 0x01
    return can.Message(arbitration_id=good.arbitration_id, data=bytes(data), dlc=8, is_extended_id=False)


def _other_node_id(rig):
    """A valid node-2 frame moved to node 1's id: the Data ID in the CRC catches it."""
    good = Codec(2).encode("Command", Controlword=int(Controlword.DISABLE_VOLTAGE))
    return can.Message(arbitration_id=rig.codec.frame_id("Command"), data=good.data, dlc=8, is_extended_id=False)


def _repeated(rig):
    previous = rig.last_setpoint_msg
    return rig.codec.encode("SpeedSetpoint", SpeedRef=150.0, AccelFeedForward=0,
                            Counter=_counter_of(previous))


def _counter_15(rig):
    return _with_counter(rig, 15)


def _with_counter(rig, counter: int) -> can.Message:
    """A SpeedSetpoint with any counter nibble (the codec refuses 15) and a correct CRC."""
    good = rig.codec.encode("SpeedSetpoint", SpeedRef=150.0, AccelFeedForward=0, Counter=0)
    data = bytearray(good.data)
    data[1] = (data[1] & 0xF0) | counter
    data[0] = e2e_p01_crc(good.arbitration_id, bytes(data))
    return can.Message(arbitration_id=good.arbitration_id, data=bytes(data), dlc=8, is_extended_id=False)


def _counter_jump(rig):
    last = _counter_of(rig.last_setpoint_msg)
    return rig.codec.encode("SpeedSetpoint", SpeedRef=150.0, AccelFeedForward=0, Counter=(last + 6) % 15)


def _fd(rig):
    good = rig.codec.encode("SpeedSetpoint", SpeedRef=150.0, AccelFeedForward=0)
    return can.Message(arbitration_id=good.arbitration_id, data=good.data, dlc=8, is_fd=True, is_extended_id=False)


def _outside_dbc(rig):
    return rig.raw_protected("SpeedSetpoint", SpeedRef=2000.0, AccelFeedForward=0)


def _controller_outside_dbc(rig):
    return rig.raw_protected("ControllerSelect", Controller=len(CONTROLLER_NAMES), GainSource=0)  # one past the table


def _param_op_outside_dbc(rig):
    return rig.raw_protected("ParamRequest", Op=3, Index=0x0002, Value=20.0)


def _unknown_cmd(rig):
    return can.Message(arbitration_id=1 << 5 | 0x1E, data=bytes(8), dlc=8, is_extended_id=False)


def _unknown_bench_cmd(rig):
    return can.Message(arbitration_id=BENCH_BASE | 1 << 5 | 0x1E, data=bytes(8), dlc=8, is_extended_id=True)


BAD_INPUTS = {
    "dlc7": ("length", _bad_dlc7),
    "dlc0": ("length", _bad_dlc0),
    "remote": ("format", _remote),
    "fd": ("format", lambda rig: _fd(rig)),
    "crc": ("crc", _bad_crc),
    "crc-command": ("crc", _bad_crc_command),
    "other-node-data-id": ("crc", _other_node_id),
    "repeated-counter": ("counter", _repeated),
    "counter-15": ("counter", _counter_15),
    "counter-jump": ("counter", _counter_jump),
    "outside-dbc-range": ("range", _outside_dbc),
    "controller-outside-dbc": ("range", _controller_outside_dbc),
    "param-op-outside-dbc": ("range", _param_op_outside_dbc),
    "unknown-cmd-0x1e": ("unknown", _unknown_cmd),
    "unknown-bench-cmd": ("unknown", _unknown_bench_cmd),
}


def _prime(rig):
    """A valid setpoint at the current speed; remembered so a test can repeat its counter."""
    rig.last_setpoint_msg = rig.codec.encode("SpeedSetpoint", SpeedRef=SPEED, AccelFeedForward=0)
    rig.send_raw(rig.last_setpoint_msg)
    rig.last_feed_s = rig.node.time_s


def _next_heartbeat(rig) -> dict:
    since = rig.mark()
    for _ in range(110):
        rig.step()
        if rig.named("Heartbeat", since):
            return rig.named("Heartbeat", since)[0].signals
    raise AssertionError("no heartbeat within 110 ms")


@pytest.mark.parametrize("case", list(BAD_INPUTS))
def test_bad_input_is_rejected_counted_and_the_drive_still_answers(node_rig, case):
    kind, make = BAD_INPUTS[case]
    rig = running(node_rig)
    _prime(rig)
    before_state, before_ref = rig.node.state, rig.node.speed_ref
    before_ctrl, before_wd = rig.drive.controller, rig.node.watchdog_timeout_s
    since = rig.mark()
    rig.send_raw(make(rig))
    assert rig.node.state == before_state and rig.node.speed_ref == before_ref
    assert rig.drive.controller == before_ctrl and rig.node.watchdog_timeout_s == before_wd
    assert rig.named("ParamResponse", since) == [] and rig.heartbeat_states(since) == []
    assert rig.node.rx_errors == {k: int(k == kind) for k in rig.node.rx_errors}
    rig.setpoint(SPEED)
    beat = _next_heartbeat(rig)
    assert {k: beat[s] for k, s in COUNTER_SIGNAL.items()} == heartbeat_counts({kind: 1})
    # the drive still answers: a valid setpoint is accepted and the speed follows
    rig.run(0.15, speed=150.0)
    assert rig.node.speed_ref == 150.0 and rig.speed() == pytest.approx(150.0, abs=0.5)
    assert rig.node.state == S.OPERATION_ENABLED


# A repeated jumped counter is not in the list: E2E Profile 1 widens the accepted jump by one on every
# reception (MaxDeltaCounter), so the same jumped frame sent again and again is accepted after a few tries.
@pytest.mark.parametrize("case", [c for c in BAD_INPUTS if c != "counter-jump"])
def test_rejected_frames_do_not_feed_the_watchdog(node_rig, case):
    """Only valid frames feed it: a host that sends nothing but rejected frames has lost control."""
    _, make = BAD_INPUTS[case]
    rig = running(node_rig)
    _prime(rig)
    last_valid = rig.node.time_s
    since = rig.mark()
    for _ in range(30):
        rig.step(10)
        rig.send_raw(make(rig))
        if rig.named("Emergency", since):
            break
    (emcy,) = rig.named("Emergency", since)[:1] or [None]
    assert emcy is not None, f"{case}: rejected frames kept the watchdog fed"
    assert emcy.signals["FaultCode"] == FAULT_CODES["CommandTimeout"]
    assert rig.node.watchdog_timeout_s < emcy.t - last_valid <= rig.node.watchdog_timeout_s + SLICE + 1e-9


@pytest.mark.parametrize("case", ["dlc7", "remote", "crc", "counter-15", "outside-dbc-range", "unknown-cmd-0x1e"])
def test_error_counters_saturate_at_255(node_rig, case):
    kind, make = BAD_INPUTS[case]
    rig = running(node_rig)
    _prime(rig)
    for _ in range(300):
        rig.send_raw(make(rig))
    assert rig.node.rx_errors[kind] == 300
    rig.setpoint(SPEED)
    beat = _next_heartbeat(rig)
    kind = HEARTBEAT_CLASS.get(kind, kind)
    assert beat[COUNTER_SIGNAL[kind]] == 255
    assert all(beat[s] == 0 for k, s in COUNTER_SIGNAL.items() if k != kind)
    rig.run(0.15, speed=150.0)
    assert rig.speed() == pytest.approx(150.0, abs=0.5)


def test_frames_for_other_nodes_are_ignored_and_not_counted(node_rig):
    rig = running(node_rig)
    other = Codec(2)
    frames = [
        other.encode("Command", Controlword=int(Controlword.DISABLE_VOLTAGE)),
        other.encode("Command", Controlword=int(Controlword.QUICK_STOP)),
        other.encode("SpeedSetpoint", SpeedRef=-300.0, AccelFeedForward=0),
        other.encode("ControllerSelect", Controller=0, GainSource=0),
        other.encode("ParamRequest", Op=2, Index=0x0002, Value=20.0),
        other.encode("BenchPlantShift", RsFactor=0.01, LFactor=0.01, PsiFactor=2.55, JFactor=0.01, BFactor=0.0),
        other.encode("BenchLoad", LoadTorque=30.0, SineAmplitude=0.0, SineFrequency=0.0, SineEnable=0,
                     SinePhaseReset=0),
        can.Message(arbitration_id=2 << 5 | 0x1E, data=bytes(8), dlc=8, is_extended_id=False),  # unknown of node 2
        can.Message(arbitration_id=2 << 5 | 0x03, data=bytes(3), dlc=3, is_extended_id=False),  # bad DLC of node 2
        can.Message(arbitration_id=2 << 5 | 0x03, is_remote_frame=True, dlc=8, is_extended_id=False),
        can.Message(arbitration_id=2 << 5 | 0x02, data=bytes(8), dlc=8, is_extended_id=False),  # bad CRC of node 2
        can.Message(arbitration_id=1 << 5 | 0x02, data=bytes(8), dlc=8, is_extended_id=True),   # 29-bit id
    ]
    since = rig.mark()
    for msg in frames:
        rig.send_raw(msg)
    rig.run(0.2, speed=SPEED)
    assert rig.named("ParamResponse", since) == [] and rig.named("Emergency", since) == []
    assert rig.node.rx_errors == dict.fromkeys(rig.node.rx_errors, 0)
    assert rig.node.state == S.OPERATION_ENABLED and rig.node.speed_ref == SPEED
    assert rig.node.watchdog_timeout_s == pytest.approx(0.1) and rig.drive.controller == "ptasmsc-v2"
    assert rig.speed() == pytest.approx(SPEED, abs=0.5)
    assert all(rig.last_heartbeat()[s] == 0 for s in COUNTER_SIGNAL.values())


# --- flood -----------------------------------------------------------------------------------------
def _known_ids(node_id: int):
    """(protected host→drive ids, drive/bench→host ids, host→bench ids) of one node, from the DBCs."""
    protected, tx, bench_rx = set(), set(), set()
    for db in (load_drive_db(), load_bench_db()):
        for m in db.messages:
            fid = frame_id_for(m.frame_id, node_id)
            names = {s.name for s in m.signals}
            if "Host" in m.senders:
                (protected if {"Crc", "Counter"} <= names else bench_rx).add(fid)
            else:
                tx.add(fid)
    return protected, tx, bench_rx


def _flood_frame(r: random.Random, node_id: int, protected: set, bench_rx: set) -> can.Message:
    if r.random() < 0.5:
        fid = node_id << 5 | r.randrange(32)          # one of this node's drive ids
    else:
        fid = r.randrange(0x800)                      # anywhere, including other nodes and bench ids

    if r.random() < 0.1:
        return can.Message(arbitration_id=fid, is_remote_frame=True, dlc=r.randrange(9), is_extended_id=False)
    dlc = 8 if r.random() < 0.6 else r.randrange(8)
    data = bytearray(r.randbytes(dlc))
    if fid in protected and dlc == 8 and data[0] == e2e_p01_crc(fid, bytes(data)):
        # E2E Profile 1 accepts 1 in 256 random frames (8-bit CRC): such a frame is valid by definition,
        # not bad input, so it is altered to stay a bad one
        data[0] ^= 0xFF
    return can.Message(arbitration_id=fid, data=bytes(data), dlc=dlc, is_extended_id=False)


def _expected_class(msg: can.Message, node_id: int, protected: set, tx: set, bench_rx: set) -> str | None:
    """Independent model of the receive checks (DBC ids, E2E layout): the error class, or None if ignored."""
    fid = msg.arbitration_id
    if fid > 0x3FF or (fid >> 5) & 0x1F != node_id:
        return None  # 11-bit ids above 0x3FF belong to nobody here (the bench is on 29-bit ids)
    if fid in tx:
        return None  # a frame with one of the node's own ids (what udp_multicast echoes)
    if fid not in protected and fid not in bench_rx:
        return "unknown"
    if msg.is_remote_frame:
        return "format"
    if msg.dlc != 8:
        return "length"
    if msg.data[1] & 0x0F == 0x0F:
        return "counter"
    return "crc"


def test_flood_of_random_frames_is_rejected_and_counted(node_rig):
    rig = running(node_rig)
    protected, tx, bench_rx = _known_ids(1)
    r = random.Random(20240611)
    expected = dict.fromkeys(rig.node.rx_errors, 0)
    ignored = 0
    since = rig.mark()
    for _burst in range(100):  # 100 bursts of 100 frames, one slice and one valid setpoint after each
        for _ in range(100):
            msg = _flood_frame(r, 1, protected, bench_rx)
            kind = _expected_class(msg, 1, protected, tx, bench_rx)
            if kind is None:
                ignored += 1
            else:
                expected[kind] += 1
            rig.host_bus.send(msg)
        rig.deliver()
        assert rig.node.state == S.OPERATION_ENABLED and rig.node.speed_ref == SPEED
        rig.setpoint(SPEED)
        rig.step()
    print(f"flood: {expected} counted, {ignored} ignored")
    # random frames reach every class but range (a random frame to a protected id fails the CRC first),
    # and most of them run past the saturation of their counter
    assert expected["counter"] > 0 and expected["format"] > 0, expected
    assert all(expected[k] > 255 for k in ("crc", "unknown")) and expected["length"] + expected["format"] > 255
    assert ignored > 3000
    assert rig.node.rx_errors == expected
    assert rig.named("ParamResponse", since) == [] and rig.named("Emergency", since) == []
    assert set(rig.heartbeat_states(since)) == {S.OPERATION_ENABLED}
    assert rig.drive.controller == "ptasmsc-v2" and rig.node.watchdog_timeout_s == pytest.approx(0.1)
    assert rig.speed() == pytest.approx(SPEED, abs=0.5)
    beat = _next_heartbeat(rig)
    assert {k: beat[s] for k, s in COUNTER_SIGNAL.items()} == {
        k: min(v, 255) for k, v in heartbeat_counts(expected).items()}
    rig.run(0.15, speed=150.0)
    assert rig.speed() == pytest.approx(150.0, abs=0.5) and rig.node.state == S.OPERATION_ENABLED
