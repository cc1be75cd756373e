"""Issue 8's numbered defects, one section each; every test here fails on the main before the issue.

Same rig as test_node.py (host bus + DriveNode on python-can's virtual bus, stepped slice by slice), plus
a real-time flood (item 10) with the pacing loop in a thread.
"""

from __future__ import annotations

import contextlib
import threading
import time
import uuid

import can
import numpy as np
import pytest

from firmware_sim.can_node.cia402 import Controlword, State
from firmware_sim.can_node.database import BENCH_BASE, Codec, load_drive_db
from firmware_sim.can_node.e2e import e2e_p01_crc
from firmware_sim.can_node.node import DIAG_CLASS_BASE, DIAG_CLASSES, DIAG_DRIVE_BASE, DriveNode, NodeCfg
from firmware_sim.can_node.pacing import PacingCfg, serve
from firmware_sim.config import DriveCfg
from firmware_sim.drive import Drive

S = State
SPEED = 100.0


def running(node_rig, speed: float = SPEED, **kwargs):
    rig = node_rig(**kwargs)
    rig.enable()
    rig.run(0.15, speed=speed)
    assert rig.speed() == pytest.approx(speed, abs=0.5)
    return rig


def _skip(rig, name: str, n: int) -> None:
    """Lose ``n`` frames of ``name``: encode them (the host's counter advances) but never send them."""
    message = rig.codec.message(name)
    for _ in range(n):
        rig.codec.encode(name, **{s.name: 0 for s in message.signals if s.name not in ("Crc", "Counter")}
                         | ({"Controlword": 0x0F} if name == "Command" else {}))


# --- 1. E2E counter recovery ---------------------------------------------------------------------------
@pytest.mark.parametrize("lost", [3, 5, 13, 14])
def test_after_lost_commands_at_most_one_frame_is_rejected(node_rig, lost):
    """Old main: after 3 lost Commands (counter +4) the next 12 Commands were rejected."""
    rig = running(node_rig)
    rig.command(Controlword.ENABLE_OPERATION)
    _skip(rig, "Command", lost)
    before = rig.node.rx_errors["counter"]
    for _ in range(12):
        rig.command(Controlword.ENABLE_OPERATION)
        rig.step()
    assert rig.node.rx_errors["counter"] - before <= 1


def test_a_sender_that_restarts_its_counters_loses_at_most_one_frame(node_rig):
    rig = running(node_rig)
    for _ in range(7):
        rig.setpoint(SPEED)
        rig.step()
    rig.codec.reset_e2e()  # the host restarts: counters from 0 again
    before = rig.node.rx_errors["counter"]
    for _ in range(10):
        rig.setpoint(SPEED + 20.0)
        rig.step()
    assert rig.node.rx_errors["counter"] - before <= 1
    assert rig.node.speed_ref == SPEED + 20.0


def test_a_stray_frame_costs_the_sender_nothing(node_rig):
    rig = running(node_rig)
    rig.setpoint(SPEED)
    good = rig.codec.encode("SpeedSetpoint", SpeedRef=SPEED, AccelFeedForward=0)
    stray = rig.codec.encode("SpeedSetpoint", SpeedRef=SPEED, AccelFeedForward=0,
                             Counter=((good.data[1] & 0x0F) + 7) % 15)
    rig.send_raw(stray)
    before = rig.node.rx_errors["counter"]
    rig.send_raw(good)
    assert rig.node.rx_errors["counter"] == before


@pytest.mark.parametrize("cw", [Controlword.QUICK_STOP, Controlword.DISABLE_VOLTAGE, Controlword.SHUTDOWN])
def test_a_crc_valid_safer_command_is_applied_whatever_its_counter(node_rig, cw):
    rig = running(node_rig)
    last = rig.codec.encode("Command", Controlword=int(Controlword.ENABLE_OPERATION))
    rig.send_raw(last)
    repeated = rig.codec.encode("Command", Controlword=int(cw), Counter=last.data[1] & 0x0F)
    rig.send_raw(repeated)
    assert rig.node.state != S.OPERATION_ENABLED
    assert rig.node.rx_errors["counter"] == 1 and rig.node.rx_errors["failsafe"] == 1


def test_an_unsafe_command_with_a_bad_counter_is_not_applied(node_rig):
    rig = node_rig()
    first = rig.codec.encode("Command", Controlword=int(Controlword.SHUTDOWN))
    rig.send_raw(first)
    assert rig.node.state == S.READY_TO_SWITCH_ON
    rig.send_raw(rig.codec.encode("Command", Controlword=int(Controlword.SWITCH_ON), Counter=first.data[1] & 0x0F))
    assert rig.node.state == S.READY_TO_SWITCH_ON and rig.node.rx_errors["failsafe"] == 0


# --- 2. halt ------------------------------------------------------------------------------------------
def test_halt_decelerates_to_standstill_reports_target_reached_and_resumes(node_rig):
    """Old main: 0x10F at 100 rad/s kept 100 rad/s."""
    rig = running(node_rig)
    decel = rig.node.core.profile_decel
    since = rig.mark()
    t_halt = rig.node.time_s
    speeds = []
    for _ in range(120):
        rig.command(Controlword.ENABLE_OPERATION | Controlword.HALT)
        rig.setpoint(SPEED)  # the host keeps its setpoint: halt overrides it
        rig.step()
        speeds.append(rig.speed())
    assert rig.node.state == S.OPERATION_ENABLED and rig.drive.enabled
    assert abs(rig.speed()) < 1.0 and min(speeds) > -1.0
    refs = [f.signals["SpeedRef"] for f in rig.named("TelemetrySpeed", since)]
    assert -np.diff(refs[:40]) == pytest.approx(decel * rig.node.slice_s, abs=2e-3)  # the profile deceleration
    t_zero = next(f.t for f in rig.named("TelemetrySpeed", since) if f.signals["SpeedRef"] == 0) - t_halt
    assert SPEED / decel <= t_zero <= SPEED / decel + rig.node.core.cfg.landing_s + 0.002
    for _ in range(6):  # halted, the host still feeding the watchdog
        rig.command(Controlword.ENABLE_OPERATION | Controlword.HALT)
        rig.step(20)
    assert rig.last_heartbeat()["TargetReached"] == 1 and rig.last_heartbeat()["State"] == S.OPERATION_ENABLED
    assert rig.node.core.statusword & 0x0400
    rig.command(Controlword.ENABLE_OPERATION)  # halt cleared: back to the setpoint on the profile acceleration
    rig.run(0.2, speed=SPEED)
    assert rig.speed() == pytest.approx(SPEED, abs=0.5) and not rig.node.core.halt


# --- 3. quick stop ------------------------------------------------------------------------------------
@pytest.mark.parametrize(("speed", "controller"), [(100.0, "ptasmsc-v2"), (-100.0, "ptasmsc-v2"),
                                                   (300.0, "ptasmsc-v2"), (100.0, "ptsmc")])
def test_quick_stop_stops_without_crossing_zero_then_dwells_then_opens_the_bridge(node_rig, speed, controller):
    """Old main: QuickStopActive lasted ~48 ms and the speed crossed to -1.2 rad/s at bridge-off."""
    rig = running(node_rig, speed=speed, controller=controller)
    core = rig.node.core
    rig.command(Controlword.QUICK_STOP)
    t_qs = rig.node.time_s
    speeds, true_speeds = [], []
    while rig.node.state == S.QUICK_STOP_ACTIVE and rig.node.time_s - t_qs < 1.0:
        rig.step()
        speeds.append(rig.speed())
        true_speeds.append(rig.drive.plant_value("omega"))
    assert rig.node.state == S.SWITCH_ON_DISABLED and not rig.drive.enabled
    t_off = rig.node.time_s - t_qs
    assert t_off >= abs(speed) / core.quick_stop_decel + core.quick_stop_dwell_s - 1e-9
    assert t_off <= abs(speed) / core.quick_stop_decel + core.cfg.landing_s + core.quick_stop_dwell_s + 0.030
    assert abs(speeds[-1]) < rig.node.cfg.stop_speed_rad_s  # |ω| at bridge-off inside the stop band
    sign = np.sign(speed)
    # no swing past zero: what is left below zero is the standstill chatter of the quantised sensors
    # (±0.005 rad/s), 100x less than old main's -1.2 rad/s
    assert min(sign * np.array(true_speeds)) > -0.02, "the speed changed sign during the stop"
    rig.step(300)
    assert abs(rig.drive.plant_value("omega")) < rig.node.cfg.stop_speed_rad_s  # no coasting away


# --- 4. setpoints above the speed limit -------------------------------------------------------------------
def test_setpoint_above_max_velocity_is_limited_and_reported(node_rig):
    """Old main dropped 500 rad/s silently (limit 400)."""
    rig = running(node_rig)
    since = rig.mark()
    rig.setpoint(500.0)
    assert rig.node.speed_ref == 400.0 and rig.node.rx_errors["range"] == 0
    beats = rig.named("Heartbeat", since)
    assert beats and beats[-1].signals["InternalLimitActive"] == 1  # sent at once on the change
    assert rig.node.core.statusword & 0x0800
    rig.run(0.05, speed=500.0)
    assert rig.named("TelemetrySpeed")[-1].signals["SpeedRef"] == 400.0
    since = rig.mark()
    rig.setpoint(-200.0)
    assert rig.named("Heartbeat", since)[-1].signals["InternalLimitActive"] == 0
    # a value outside the DBC's physical range stays a range error
    rig.send_raw(rig.raw_protected("SpeedSetpoint", SpeedRef=2000.0, AccelFeedForward=0))
    assert rig.node.rx_errors["range"] == 1 and rig.node.speed_ref == -200.0


# --- 5. emergency error register -----------------------------------------------------------------------
def _emergency_after(rig, max_slices: int = 2000):
    since = rig.mark()
    for _ in range(max_slices):
        rig.step()
        if rig.named("Emergency", since):
            return rig.named("Emergency", since)[0].signals
    raise AssertionError("no emergency")


@pytest.mark.parametrize(("cause", "register", "settings"), [
    ("timeout", 0x11, {}),
    ("overcurrent", 0x03, {"overcurrent_trip_a": 10.0, "current_limit_a": 5.0}),
    ("dc_over", 0x05, {}),
    ("dc_under", 0x05, {}),
    ("overspeed", 0x21, {"overspeed_trip_rad_s": 50.0}),
])
def test_error_register_has_the_cia301_class_bit(node_rig, cause, register, settings):
    """Old main: ErrorRegister was always 0x01."""
    rig = running(node_rig, speed=30.0, drive_cfg=DriveCfg(**settings))
    if cause == "overcurrent":
        rig.drive.fw_params[0]["i_max"] = 35.0
        rig.setpoint(200.0)
    elif cause == "dc_over":
        rig.drive.set_dc_link(500.0)
    elif cause == "dc_under":
        rig.drive.set_dc_link(100.0)
    elif cause == "overspeed":
        rig.setpoint(100.0)
    emcy = _emergency_after(rig)
    assert emcy["ErrorRegister"] == register
    assert rig.node.core.error_register == register
    # the reset emergency: code 0, register 0, with the drive time of the reset
    rig.drive.set_dc_link(400.0)
    rig.step(300)
    rig.command(Controlword.DISABLE_VOLTAGE)
    since = rig.mark()
    rig.command(Controlword.FAULT_RESET)
    (reset,) = rig.named("Emergency", since)
    assert (reset.signals["ErrorCode"], reset.signals["ErrorRegister"], reset.signals["FaultCode"]) == (0, 0, 0)
    assert reset.signals["DriveTimeMs"] == round(rig.node.time_s * 1e3)


# --- 6. watchdog feeders --------------------------------------------------------------------------------
def test_the_dbc_and_the_code_name_the_same_watchdog_feeders():
    from firmware_sim.can_node.node import WATCHDOG_FEEDERS

    comment = load_drive_db().get_message_by_name("Command").comment
    assert {"Command", "SpeedSetpoint"} == WATCHDOG_FEEDERS
    assert "every valid Command and every valid SpeedSetpoint" in comment


@pytest.mark.parametrize("stream", ["Command", "SpeedSetpoint"])
def test_each_feeder_alone_keeps_the_watchdog_alive_and_its_loss_trips_it(node_rig, stream):
    rig = running(node_rig)
    for _ in range(40):  # 1.2 s, one frame every 30 ms of the one stream
        if stream == "Command":
            rig.command(Controlword.ENABLE_OPERATION)
        else:
            rig.setpoint(SPEED)
        rig.step(30)
    assert rig.node.state == S.OPERATION_ENABLED
    last = rig.node.time_s - 0.030
    emcy = _emergency_after(rig)
    assert emcy["FaultCode"] == 5 and 0.1 < emcy["DriveTimeMs"] / 1e3 - last <= 0.102


# --- 7. CAN FD and remote frames --------------------------------------------------------------------------
def test_fd_and_remote_frames_are_rejected_and_counted(node_rig):
    """Old main: an FD Command moved the drive to ReadyToSwitchOn."""
    rig = node_rig()
    good = rig.codec.encode("Command", Controlword=int(Controlword.SHUTDOWN))
    rig.send_raw(can.Message(arbitration_id=good.arbitration_id, data=good.data, is_fd=True, is_extended_id=False))
    rig.send_raw(can.Message(arbitration_id=good.arbitration_id, is_remote_frame=True, dlc=8, is_extended_id=False))
    assert rig.node.state == S.SWITCH_ON_DISABLED
    assert rig.node.rx_errors["format"] == 2
    assert rig.node.diagnostic(DIAG_CLASS_BASE + DIAG_CLASSES.index("format")) == 2


# --- 8. bench protection and --no-bench --------------------------------------------------------------------
def test_bench_frames_are_e2e_protected(node_rig):
    """Old main: any frame at 0x421 advanced time by up to 65 535 ticks; a bench frame without a valid CRC is
    now refused."""
    rig = node_rig()
    good = rig.codec.encode("BenchLoad", LoadTorque=30.0, SineAmplitude=0.0, SineFrequency=0.0, SineEnable=0,
                            SinePhaseReset=0)
    forged = bytearray(good.data)
    forged[0] ^= 0x55
    rig.send_raw(can.Message(arbitration_id=good.arbitration_id, data=bytes(forged), is_extended_id=True))
    assert rig.node.core.bench.load_base_nm == 0.0 and rig.node.rx_errors["crc"] == 1
    rig.send_raw(good)
    assert rig.node.core.bench.load_base_nm == pytest.approx(30.0)
    assert good.is_extended_id and good.arbitration_id == BENCH_BASE | 1 << 5 | 0x03


def test_no_bench_ignores_and_counts_every_bench_frame(node_rig):
    rig = node_rig(node_cfg=NodeCfg(bench=False))
    before = rig.drive.ticks
    rig.send("BenchSync", Ticks=10, Sequence=1)
    rig.send("BenchLoad", LoadTorque=30.0, SineAmplitude=0.0, SineFrequency=0.0, SineEnable=0, SinePhaseReset=0)
    rig.send_raw(can.Message(arbitration_id=BENCH_BASE | 1 << 5 | 0x1E, data=bytes(8), is_extended_id=True))
    assert rig.node.rx_errors["bench_disabled"] == 3 and rig.node.core.bench.load_base_nm == 0.0
    assert rig.drive.ticks == before
    rig.step(10)
    assert rig.named("BenchStatus") == [] and len(rig.named("TelemetrySpeed")) == 10


def test_no_bench_with_lockstep_is_a_usage_error(capsys):
    from firmware_sim.can_node.node_cli import node_main

    with pytest.raises(SystemExit) as info:
        node_main(["-i", "virtual", "-c", "nb", "--no-bench", "--pacing", "lockstep"])
    assert info.value.code == 2 and "--no-bench needs --pacing realtime" in capsys.readouterr().err


# --- 9. SYNC of a partial slice --------------------------------------------------------------------------------
def test_a_sync_that_is_not_whole_slices_is_refused_and_counted(node_rig):
    """Old main ran the 9 leftover ticks with reference 0, no load, no watchdog and no telemetry."""
    rig = node_rig()
    assert rig.node.receive(rig.codec.encode("BenchSync", Ticks=9, Sequence=1)) is None
    assert rig.node.rx_errors["sync"] == 1
    request = rig.node.receive(rig.codec.encode("BenchSync", Ticks=20, Sequence=2))
    assert (request.ticks, request.sequence) == (20, 2)


def test_lockstep_drive_never_runs_a_partial_slice(tmp_path):
    bus_id = f"sync-{uuid.uuid4().hex}"
    node_bus = can.Bus(interface="virtual", channel=bus_id)
    host = can.Bus(interface="virtual", channel=bus_id)
    node = DriveNode(node_bus, Drive())
    stop = threading.Event()
    thread = threading.Thread(target=serve, args=(node, PacingCfg(), stop), daemon=True)
    thread.start()
    codec = Codec(1)
    try:
        host.send(codec.encode("BenchSync", Ticks=9, Sequence=1))
        host.send(codec.encode("BenchSync", Ticks=10, Sequence=2))
        deadline = time.monotonic() + 5
        done = []
        while time.monotonic() < deadline and not done:
            msg = host.recv(timeout=0.5)
            if msg is not None and (d := codec.decode(msg, e2e=False)) is not None and d.name == "BenchSyncDone":
                done.append(d.signals)
        assert done == [{"Sequence": 2, "DriveTimeUs": 1000}]  # the 9-tick SYNC was not answered nor run
        assert node.rx_errors["sync"] == 1
    finally:
        stop.set()
        thread.join(5)
        host.shutdown()
        node_bus.shutdown()


# --- 10. bounded RX FIFO under a flood ---------------------------------------------------------------------------
@pytest.mark.flaky(reruns=2)  # wall-clock real time or UDP on a shared machine: see pyproject.toml
def test_realtime_drive_keeps_its_slices_under_a_flood_and_its_watchdog_still_trips():
    """Old main: no control slice for 4.49 s under a flood, the mailbox unbounded."""
    bus_id = f"flood-{uuid.uuid4().hex}"
    node_bus = can.Bus(interface="virtual", channel=bus_id)
    host = can.Bus(interface="virtual", channel=bus_id)
    flooder = can.Bus(interface="virtual", channel=bus_id)
    node = DriveNode(node_bus, Drive())
    stop, stop_flood = threading.Event(), threading.Event()
    codec = Codec(1)
    sent = [0]

    def flood() -> None:
        junk = [can.Message(arbitration_id=1 << 5 | 0x02, data=bytes(8), is_extended_id=False),  # bad CRC, ours
                can.Message(arbitration_id=2 << 5 | 0x03, data=bytes(8), is_extended_id=False)]  # another node's
        while not stop_flood.is_set():  # bursts of 10 frames, then 0.5 ms off
            for i in range(10):
                flooder.send(junk[i & 1])
                sent[0] += 1
            time.sleep(0.0005)  # lets the drive's thread have the GIL (a real flood comes from another node)

    thread = threading.Thread(target=serve, args=(node, PacingCfg(mode="realtime"), stop), daemon=True)
    flood_thread = threading.Thread(target=flood, daemon=True)
    try:
        thread.start()
        for cw in (Controlword.SHUTDOWN, Controlword.SWITCH_ON, Controlword.ENABLE_OPERATION):
            host.send(codec.encode("Command", Controlword=int(cw)))
            time.sleep(0.02)
        def slice_rate(seconds: float) -> float:
            """Slices run per slice of wall time, while the host keeps sending valid setpoints."""
            t0, slices0 = time.monotonic(), node.core.slices
            while time.monotonic() - t0 < seconds:
                host.send(codec.encode("SpeedSetpoint", SpeedRef=50.0, AccelFeedForward=0))
                time.sleep(0.01)
            return (node.core.slices - slices0) * node.slice_s / (time.monotonic() - t0)

        quiet = slice_rate(0.5)
        flood_thread.start()
        t_flood = time.monotonic()
        flooded = slice_rate(1.0)
        rate = sent[0] / (time.monotonic() - t_flood)
        print(f"flood: {rate:.0f} frames/s; slices {flooded:.1%} of real time (quiet: {quiet:.1%}), "
              f"late {node.late_slices}, overruns {node.rx_errors['overrun']}, crc {node.rx_errors['crc']}")
        assert node.state == S.OPERATION_ENABLED, node.state  # the valid setpoints got through the flood
        # the flood costs frames, not slices: the slice rate stays near that of a quiet bus (the harness's
        # flooder shares this process's GIL, so some loss is the test's own)
        assert flooded >= 0.5 * quiet, (flooded, quiet)
        assert node.rx_errors["crc"] > 100
        t_stop = node.time_s
        deadline = time.monotonic() + 2.0  # the host stops: the watchdog still trips in drive time
        while node.state == S.OPERATION_ENABLED and time.monotonic() < deadline:
            time.sleep(0.01)
        assert node.state in (S.FAULT_REACTION_ACTIVE, S.FAULT) and node.fault_code == 5
        assert node.time_s - t_stop < 0.5
    finally:
        stop_flood.set()
        stop.set()
        thread.join(5)
        flood_thread.join(5)
        for b in (host, flooder, node_bus):
            b.shutdown()


def test_the_rx_fifo_drops_and_counts_frames_beyond_its_depth(node_rig):
    from firmware_sim.can_node.pacing import RxFifo

    rig = node_rig()
    fifo = RxFifo(rig.node)
    frame = rig.codec.encode("Command", Controlword=6)
    other = Codec(2).encode("Command", Controlword=6)
    for _ in range(100):
        fifo.push(frame)
        fifo.push(other)  # another node's frame: the acceptance filter drops it, not counted
    depth = rig.node.core.cfg.rx_fifo_depth
    assert depth == 32 and len(fifo) == depth and rig.node.rx_errors["overrun"] == 100 - depth
    fifo.service()
    assert len(fifo) == 0 and rig.node.state == S.READY_TO_SWITCH_ON
    assert rig.node.rx_errors["counter"] == depth - 1  # the same frame again and again: REPEATED


# --- 12. handler errors ---------------------------------------------------------------------------------------------
def test_a_handler_exception_faults_the_drive_with_an_emergency_at_once(node_rig):
    rig = running(node_rig)

    def broken(signals):
        raise ZeroDivisionError("bug")

    rig.node._handlers["ControllerSelect"] = broken
    since = rig.mark()
    rig.send("ControllerSelect", Controller=1, GainSource=0)
    (emcy,) = rig.named("Emergency", since)
    assert emcy.signals["FaultCode"] == 8 and emcy.signals["ErrorCode"] == 0x6000
    assert emcy.signals["ErrorRegister"] == 0x81
    assert rig.node.state == S.FAULT_REACTION_ACTIVE and rig.node.rx_errors["handler"] == 1
    assert "ZeroDivisionError" in rig.node.core.last_internal_error
    rig.step(300)
    assert rig.node.state == S.FAULT and not rig.drive.enabled  # the fault reaction stopped the motor


def test_the_embedded_host_learns_of_a_handler_error_within_one_slice(tmp_path):
    from host.embedded import EmbeddedDrive
    from host.errors import HostError
    from host.supervisor import Supervisor, SupervisorCfg

    with EmbeddedDrive(DriveCfg()) as emb:
        sup = Supervisor(emb.host_bus, tmp_path / "run.log", SupervisorCfg())
        try:
            sup.bring_up("ptasmsc-v2")
            emb.node._handlers["SpeedSetpoint"] = lambda s: 1 / 0
            sup.send("SpeedSetpoint", SpeedRef=10.0, AccelFeedForward=0)
            sup.advance(1)
            assert sup.state == S.FAULT_REACTION_ACTIVE and sup.fault_code == 8
        finally:
            with contextlib.suppress(HostError):
                sup.bring_down()
            sup.close()


# --- 13. 32-bit counters over CAN ---------------------------------------------------------------------------------
def _diag(rig, index: int) -> dict:
    since = rig.mark()
    rig.send("DiagRequest", Index=index)
    (resp,) = rig.named("DiagResponse", since)
    assert resp.signals["Index"] == index
    return resp.signals


def test_32_bit_totals_per_error_class_and_per_message_are_readable_over_can(node_rig):
    """Old main: 8-bit heartbeat counters saturated at 255; accepted frames were not counted."""
    rig = node_rig()
    good = rig.codec.encode("Command", Controlword=6)
    bad = bytearray(good.data)
    bad[0] ^= 0xFF
    for _ in range(300):
        rig.send_raw(can.Message(arbitration_id=good.arbitration_id, data=bytes(bad), is_extended_id=False))
    for _ in range(5):
        rig.command(Controlword.SHUTDOWN)
    crc = _diag(rig, DIAG_CLASS_BASE + DIAG_CLASSES.index("crc"))
    assert crc == {"Index": 0x0100, "Status": 0, "Value": 300}
    assert _diag(rig, DIAG_DRIVE_BASE + 0x02)["Value"] == 5  # accepted Commands
    assert _diag(rig, DIAG_DRIVE_BASE + 0x07)["Value"] == 2  # accepted DiagRequests before this one
    assert _diag(rig, 0x7777) == {"Index": 0x7777, "Status": 1, "Value": 0}
    rig.step(100)
    assert rig.last_heartbeat()["RxCrcErrors"] == 255  # the 8-bit heartbeat field still saturates


def test_counters_wrap_at_2_to_the_32():
    from firmware_sim.core import Counters

    c = Counters(["Command"])
    c.errors["crc"] = 2**32 - 1
    c.error("crc")
    c.accepted["Command"] = 2**32 - 1
    c.accept("Command")
    assert c.errors["crc"] == 0 and c.accepted["Command"] == 0


def test_e2e_crc_of_the_forged_frame_is_what_the_test_thinks():
    frame = Codec(1).encode("Command", Controlword=2)
    assert frame.data[0] == e2e_p01_crc(frame.arbitration_id, bytes(frame.data))
