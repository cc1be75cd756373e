"""CANopen face stepped slice by slice: NMT, PDO timing, master loss, lockstep SYNC, statusword, fuzz."""

from __future__ import annotations

import random
import struct
import threading
import time
from itertools import pairwise

import can
import pytest
from canopen_rig import CanopenRig

from firmware_sim.can_node.pacing import PacingCfg, serve
from firmware_sim.canopen_face import emcy as em
from firmware_sim.core import State
from firmware_sim.mcu import layout

N = 5


@pytest.fixture
def rig():
    r = CanopenRig(N)
    yield r
    r.close()


# --- NMT -------------------------------------------------------------------------------------------
def test_boot_up_then_heartbeat_on_its_period(rig):
    assert rig.frames[0].can_id == 0x700 + N and rig.frames[0].data == b"\x00"
    rig.step(350)
    beats = [f for f in rig.sent(0x700 + N) if f.data != b"\x00"]
    assert [f.data for f in beats] == [b"\x7f"] * 3  # 0x1017 = 100 ms, pre-operational
    assert [b.t_us - a.t_us for a, b in pairwise(beats)] == [100_000, 100_000]


def test_pdos_only_in_operational_sdo_not_in_stopped(rig):
    mark = len(rig.frames)
    rig.step(30)
    assert not rig.sent(0x180 + N, mark)  # pre-operational: no TPDO
    rig.nmt(0x01)
    rig.step(30)
    assert rig.sent(0x180 + N, mark)  # TPDO1 (event timer 20 ms) in operational
    rig.nmt(0x02)  # stopped
    assert rig.sdo_raw(struct.pack("<BHB", 0x40, 0x1000, 0) + b"\0" * 4) is None
    rig.step(150)
    assert rig.sent(0x700 + N)[-1].data == b"\x04"
    rig.nmt(0x80, node=0)  # broadcast enter pre-operational
    assert rig.read_int(0x1000) == 0x00020192


def test_reset_communication_restores_the_communication_objects(rig):
    assert rig.download(0x1017, 0, 250, 2) is None
    assert rig.download(0x6083, 0, 123_000, 4) is None
    mark = len(rig.frames)
    rig.nmt(0x82)
    assert rig.sent(0x700 + N, mark)[0].data == b"\x00"  # boot-up again
    assert rig.read_int(0x1017) == 100
    assert rig.read_int(0x6083) == 123_000  # application objects survive a reset communication
    rig.nmt(0x81)
    assert rig.read_int(0x6083) == 1_000_000


def test_nmt_frames_of_other_nodes_or_bad_length_are_ignored(rig):
    rig.nmt(0x01, node=N + 1)
    rig.send(0x000, b"\x01")
    rig.send(0x000, b"\x01\x05\x00")
    assert rig.face.nmt_state == 0x7F


# --- CiA 402 over PDOs ------------------------------------------------------------------------------
def test_rpdo_enables_and_event_tpdo_reports_each_state_at_once(rig):
    rig.nmt(0x01)
    for cw, sw in ((0x06, 0x21), (0x07, 0x23), (0x0F, 0x27)):
        mark = len(rig.frames)
        rig.send(0x200 + N, struct.pack("<Hb", cw, 9))
        tpdo1 = rig.sent(0x180 + N, mark)
        assert tpdo1, "no TPDO1 on the state change"
        word, mode = struct.unpack("<Hb", tpdo1[-1].data)
        assert word & 0x6F == sw and mode == 9
    assert rig.core.state == State.OPERATION_ENABLED


def test_synchronous_rpdo_applies_at_the_next_sync(rig):
    rig.operational_enabled()
    assert rig.download(0x6060, 0, 9, 1, signed=True) is None
    assert rig.download(0x1402, 1, 0x400 + N, 4) is None  # enable RPDO3 (target velocity + rate, type 1)
    rig.send(0x400 + N, struct.pack("<ih", 30_000, 0))
    rig.step()
    assert rig.read_int(0x606B, signed=True) == 0  # buffered until SYNC
    rig.send(0x080)
    rig.step()
    assert rig.read_int(0x606B, signed=True) == 30_000


def test_tpdo_transmission_types_and_inhibit_time(rig):
    rig.nmt(0x01)
    # TPDO2: every 2nd SYNC
    assert rig.download(0x1801, 1, 0x80000000 | 0x280 + N, 4) is None
    assert rig.download(0x1801, 2, 2, 1) is None
    assert rig.download(0x1801, 1, 0x280 + N, 4) is None
    mark = len(rig.frames)
    for _ in range(6):
        rig.send(0x080)
        rig.step()
    assert len(rig.sent(0x280 + N, mark)) == 3
    # TPDO3 event-driven with inhibit 5 ms and event timer 20 ms: velocity changes every slice
    assert rig.download(0x1802, 1, 0x80000000 | 0x380 + N, 4) is None
    assert rig.download(0x1802, 2, 255, 1) is None
    assert rig.download(0x1802, 3, 50, 2) is None
    assert rig.download(0x1802, 5, 20, 2) is None
    assert rig.download(0x1802, 1, 0x380 + N, 4) is None
    mark = len(rig.frames)
    rig.step(100)
    times = [f.t_us for f in rig.sent(0x380 + N, mark)]
    assert times and all(b - a >= 5_000 for a, b in pairwise(times))


def test_statusword_bits(rig):
    rig.operational_enabled()
    sw = rig.read_int(0x6041)
    assert sw & 0x6F == 0x27 and sw & 0x10 and sw & 0x200  # voltage enabled, remote
    assert rig.download(0x60FF, 0, 600_000, 4, signed=True) is None  # above the 400 rad/s limit
    rig.step(5)
    assert rig.read_int(0x6041) & 0x800  # internal limit active
    assert rig.read_int(0x606B, signed=True) <= 400_000
    assert rig.download(0x60FF, 0, 0, 4, signed=True) is None
    rig.step(600)
    sw = rig.read_int(0x6041)
    assert sw & 0x1000 and sw & 0x400 and not sw & 0x800  # PV: speed = 0, target reached


def test_halt_decelerates_and_stays_enabled(rig):
    rig.operational_enabled()
    assert rig.download(0x6060, 0, 9, 1, signed=True) is None
    assert rig.download(0x60FF, 0, 100_000, 4, signed=True) is None
    rig.step(300)
    assert rig.download(0x6040, 0, 0x10F, 2) is None
    rig.step(300)
    assert rig.core.state == State.OPERATION_ENABLED
    assert abs(rig.read_int(0x606C, signed=True)) < 1_000 and rig.read_int(0x6041) & 0x400


# --- master loss ------------------------------------------------------------------------------------
def _enabled_at_speed(rig: CanopenRig) -> None:
    rig.operational_enabled()
    assert rig.download(0x60FF, 0, 50_000, 4, signed=True) is None
    rig.step(100)


def test_heartbeat_consumer_timeout_faults_the_drive(rig):
    assert rig.download(0x1016, 1, 0x7F << 16 | 50, 4) is None
    _enabled_at_speed(rig)
    rig.send(0x77F, b"\x05")
    rig.step(50)
    assert rig.core.state == State.OPERATION_ENABLED
    mark = len(rig.frames)
    rig.step(5)
    assert em.EMCY_HEARTBEAT_LOST in rig.emcy_codes(mark)
    rig.step(400)
    assert rig.core.state == State.FAULT and rig.core.fault_code == layout.FAULT_COMMAND_TIMEOUT
    assert rig.read_int(0x1001) & 0x11 == 0x11
    assert rig.read_int(0x2010, 9) == 1


@pytest.mark.parametrize("option, end_state", [(2, State.SWITCH_ON_DISABLED), (3, State.SWITCH_ON_DISABLED),
                                               (0, State.OPERATION_ENABLED)])
def test_rpdo_deadline_applies_the_abort_connection_option(rig, option, end_state):
    assert rig.download(0x6007, 0, option, 2, signed=True) is None
    assert rig.download(0x1401, 5, 20, 2) is None  # RPDO2 deadline 20 ms
    _enabled_at_speed(rig)
    rig.send(0x300 + N, struct.pack("<i", 50_000))
    mark = len(rig.frames)
    rig.step(500)
    assert em.EMCY_RPDO_TIMEOUT in rig.emcy_codes(mark)
    assert rig.core.state == end_state


def test_sync_timeout_applies_the_abort_connection_option(rig):
    assert rig.download(0x200D, 0, 20, 2) is None
    assert rig.download(0x6007, 0, 3, 2, signed=True) is None  # quick stop
    _enabled_at_speed(rig)
    for _ in range(10):
        rig.send(0x080)
        rig.step(5)
    assert rig.core.state == State.OPERATION_ENABLED
    mark = len(rig.frames)
    rig.step(25)
    assert em.EMCY_SYNC_TIMEOUT in rig.emcy_codes(mark)
    assert rig.core.state in (State.QUICK_STOP_ACTIVE, State.SWITCH_ON_DISABLED)


def test_nmt_stop_while_enabled_is_a_master_loss(rig):
    _enabled_at_speed(rig)
    rig.nmt(0x02)
    rig.step(400)
    assert rig.core.state == State.FAULT


# --- lockstep -----------------------------------------------------------------------------------------
def test_lockstep_sync_runs_the_communication_cycle_and_answers_with_tpdos():
    r = CanopenRig(N, lockstep=True)
    try:
        assert r.download(0x1006, 0, 2000, 4) is None
        assert r.download(0x1006, 0, 1500, 4) is not None  # not a whole number of slices
        r.nmt(0x01)
        t0 = r.core.time_us
        mark = len(r.frames)
        r.sync()
        assert r.core.time_us - t0 == 2000
        assert r.sent(0x280 + N, mark)  # TPDO2 (type 1) answers the SYNC after its cycle
        r.send(0x200 + N, struct.pack("<Hb", 0x06, 3))
        assert r.core.time_us - t0 == 2000  # no time passes without SYNC
    finally:
        r.close()


# --- fuzz ---------------------------------------------------------------------------------------------
LEGAL_INTO = {
    State.OPERATION_ENABLED: {State.SWITCHED_ON, State.QUICK_STOP_ACTIVE},
    State.SWITCHED_ON: {State.READY_TO_SWITCH_ON, State.OPERATION_ENABLED},
    State.READY_TO_SWITCH_ON: {State.SWITCH_ON_DISABLED, State.SWITCHED_ON, State.OPERATION_ENABLED},
}


def test_fuzz_no_exception_and_never_enabled_without_the_sequence():
    r = CanopenRig(N)
    transitions: list[tuple[State, State]] = []
    from firmware_sim.core import StateChanged

    r.core.subscribe(lambda e: transitions.append((e.previous, e.state)) if isinstance(e, StateChanged) else None)
    rnd = random.Random(402)
    ids = [0x000, 0x080, 0x200 + N, 0x300 + N, 0x400 + N, 0x500 + N, 0x600 + N, 0x77F, 0x700 + N, 0x181, 0x123]
    try:
        for k in range(20_000):
            cid = rnd.choice(ids)
            n = rnd.randrange(0, 9)
            data = bytes(rnd.randrange(256) for _ in range(n))
            if cid == 0x000 and rnd.random() < 0.5:
                data = bytes([rnd.choice((1, 2, 0x80, 0x81, 0x82)), rnd.choice((0, N))])
            kw = {}
            if rnd.random() < 0.02:
                kw["is_remote_frame"] = True
                data = b""
            r.send(cid, data, **kw)
            if k % 20 == 0:
                r.step()
        assert r.core.counters.errors["handler"] == 0
        for previous, state in transitions:
            if state in LEGAL_INTO:
                assert previous in LEGAL_INTO[state], (previous, state)
        assert r.read_int(0x1000) == 0x00020192
    finally:
        r.close()


# --- the bench next to CANopen -------------------------------------------------------------------------
def _bench_frames() -> list:
    from firmware_sim.can_node.database import Codec

    frames = []
    for node in range(1, 32):
        codec = Codec(node)
        for m in codec.bench_db.messages:  # every bench message of every bench node, values saturated into range
            frames.append(codec.encode_saturated(m.name, **{s.name: 0 for s in m.signals
                                                             if s.name not in ("Crc", "Counter")}))
    return frames


def test_a_canopen_master_never_takes_a_bench_frame_for_one_of_its_own():
    import canopen

    net = canopen.Network()
    hits: list[int] = []
    services = [0x000, 0x080, 0x100]
    for n in range(1, 128):
        services += [0x80 + n, 0x700 + n, 0x580 + n, 0x600 + n]
        services += [base + n for base in (0x180, 0x200, 0x280, 0x300, 0x380, 0x400, 0x480, 0x500)]
    for cob in services:
        net.subscribe(cob, lambda can_id, _d, _t: hits.append(can_id))
    listener = canopen.network.MessageListener(net)
    frames = _bench_frames()
    assert frames and all(f.is_extended_id for f in frames)
    for f in frames:
        listener.on_message_received(f)
    assert hits == []


def test_bench_frames_drive_the_plant_and_no_bench_counts_them():
    from firmware_sim.can_node.database import Codec

    r = CanopenRig(N)
    try:
        frame = Codec(N).encode("BenchLoad", LoadTorque=2.5, SineAmplitude=0.0, SineFrequency=0.0, SineEnable=0,
                                SinePhaseReset=0)
        r.send(frame.arbitration_id, bytes(frame.data), is_extended_id=True)
        assert r.core.bench.load_base_nm == pytest.approx(2.5)
    finally:
        r.close()
    r = CanopenRig(N, bench=False)
    try:
        r.send(frame.arbitration_id, bytes(frame.data), is_extended_id=True)
        assert r.core.bench.load_base_nm == 0.0 and r.core.counters.errors["bench_disabled"] == 1
    finally:
        r.close()


def test_lockstep_master_that_stops_sending_sync_trips_the_drive():

    r = CanopenRig(N, lockstep=True)
    stop = threading.Event()
    # the rig's own delivery is bypassed: the pacing loop reads the node bus itself
    thread = threading.Thread(target=serve, args=(r.face, PacingCfg(mode="lockstep", stall_timeout_s=0.3), stop),
                              daemon=True)
    try:
        thread.start()

        def send(cid: int, data: bytes) -> None:
            r.host_bus.send(can.Message(arbitration_id=cid, data=data, is_extended_id=False))

        send(0x000, bytes([0x01, N]))
        for cw in (0x06, 0x07, 0x0F):
            send(0x200 + N, struct.pack("<Hb", cw, 9))
        for _ in range(20):
            send(0x080, b"")
        end = time.monotonic() + 3.0
        while time.monotonic() < end and r.core.state != State.FAULT:
            time.sleep(0.05)
        assert r.core.state == State.FAULT and r.core.fault_code == layout.FAULT_COMMAND_TIMEOUT
    finally:
        stop.set()
        thread.join(timeout=5)
        r.close()


def test_heartbeat_consumer_entry_can_be_rewritten(rig):
    assert rig.download(0x1016, 1, 0x7F << 16 | 50, 4) is None
    assert rig.download(0x1016, 1, 0x7F << 16 | 80, 4) is None  # the same entry, a new time
    assert rig.download(0x1016, 2, 0x7F << 16 | 80, 4) == 0x06040043  # the same producer twice
    assert rig.download(0x1016, 2, 0x01 << 24, 4) == 0x06090030  # reserved bits


def test_warning_bit_while_a_communication_error_lasts(rig):
    assert rig.download(0x6007, 0, 0, 2, signed=True) is None  # no reaction: only the warning
    assert rig.download(0x1401, 5, 20, 2) is None
    _enabled_at_speed(rig)
    assert not rig.read_int(0x6041) & 0x80
    rig.send(0x300 + N, struct.pack("<i", 50_000))
    rig.step(30)
    assert rig.read_int(0x6041) & 0x80 and rig.read_int(0x1001) == 0x11
    assert rig.read_int(0x1003, 0) == 1 and rig.read_int(0x1003, 1) & 0xFFFF == em.EMCY_RPDO_TIMEOUT
    mark = len(rig.frames)
    rig.send(0x300 + N, struct.pack("<i", 50_000))  # the RPDO is back: error reset emergency, no warning
    assert rig.emcy_codes(mark) == [0x0000]
    assert not rig.read_int(0x6041) & 0x80 and rig.read_int(0x1001) == 0
    assert rig.download(0x1003, 0, 0, 1) is None  # clear the history
    assert rig.read_int(0x1003, 0) == 0


def test_option_codes_accept_only_what_the_core_does(rig):
    assert rig.download(0x605A, 0, 2, 2, signed=True) is None
    assert rig.download(0x605A, 0, 1, 2, signed=True) == 0x06090032  # slow-down ramp: not implemented
    assert rig.download(0x605D, 0, 2, 2, signed=True) == 0x06090031
    assert rig.download(0x6007, 0, 4, 2, signed=True) == 0x06090031


def test_max_current_and_torque_set_the_core_current_limit(rig):
    assert rig.download(0x6073, 0, 500, 2) is None  # 50 % of the rated current
    assert rig.core.read_param(0x0001) == pytest.approx(0.5 * rig.face.rated.current_a)
    assert rig.download(0x6072, 0, 250, 2) is None  # the torque limit is lower now
    assert rig.core.read_param(0x0001) == pytest.approx(0.25 * rig.face.rated.current_a)
    assert rig.download(0x6072, 0, 5000, 2) is None  # the current limit (500 per mille) is the lower one
    assert rig.download(0x6073, 0, 5000, 2) == 0x06090031  # 175 A: not below the over-current trip
    rig.operational_enabled()
    assert rig.download(0x6072, 0, 300, 2) == 0x08000022  # the bridge is on
    assert rig.read_int(0x6075) == round(rig.face.rated.current_a * 1000)
