"""Serial throughput: what the line carries, what the drive's telemetry needs, what happens when it does not fit."""

from __future__ import annotations

import time
import uuid

import can
import pytest
import serial

from firmware_sim.can_node.busload import cyclic_frames_per_second
from firmware_sim.can_node.node import DriveNode, NodeCfg
from firmware_sim.drive import Drive
from firmware_sim.slcan import SlcanEngine, SlcanPtyAdapter
from firmware_sim.slcan.protocol import StatusFlag
from firmware_sim.slcan.throughput import line_capacity_frames_per_s, serial_demand


def test_line_capacity_is_baud_over_ten_bits_per_character_over_the_line_length():
    assert line_capacity_frames_per_s(115_200, 22) == pytest.approx(115_200 / 10 / 22)  # 523.6 frames/s
    assert line_capacity_frames_per_s(1_000_000, 27) == pytest.approx(3703.7, abs=0.1)
    with pytest.raises(ValueError):
        line_capacity_frames_per_s(0, 22)


def telemetry(seconds: float) -> tuple[list[can.Message], DriveNode]:
    """The frames a drive node sends in ``seconds`` of drive time (bridge off: the telemetry runs anyway)."""
    channel = f"slcan-tp-{uuid.uuid4().hex}"
    host = can.Bus(interface="virtual", channel=channel)
    node = DriveNode(can.Bus(interface="virtual", channel=channel), Drive(), NodeCfg())
    frames = []
    try:
        for _ in range(int(round(seconds / node.slice_s))):
            node.run_slice()
            while (m := host.recv(0.0)) is not None:
                frames.append(m)
    finally:
        host.shutdown()
        node.bus.shutdown()
    return frames, node


def test_the_default_telemetry_demand_is_the_dbc_cycle_times_and_needs_more_than_115200_baud():
    frames, node = telemetry(0.2)
    demand = serial_demand(frames, 0.2)
    codec = node.codec
    expected_fps = expected_chars = 0.0
    for db in (codec.drive_db, codec.bench_db):
        for name, rate in cyclic_frames_per_second(db).items():
            if name in node._tx_names:
                m = db.get_message_by_name(name)
                expected_fps += rate
                expected_chars += rate * ((10 if m.is_extended_frame else 5) + 2 * m.length + 1)
    assert demand.frames_per_s == pytest.approx(expected_fps, rel=0.01)
    assert demand.chars_per_s == pytest.approx(expected_chars, rel=0.01)
    assert demand.frames_per_s > 3000  # 1 kHz speed, current and bench status: the default is heavy
    assert not demand.fits(115_200) and not demand.fits(460_800)
    assert demand.fits(2_000_000)


def replay(frames: list[can.Message], bus: can.BusABC, period_s: float, per_slice: int) -> None:
    """Send ``frames`` in real time, ``per_slice`` of them every ``period_s``."""
    t0 = time.monotonic()
    for k in range(0, len(frames), per_slice):
        target = t0 + (k // per_slice) * period_s
        delay = target - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        for m in frames[k: k + per_slice]:
            bus.send(m)


def test_default_telemetry_overruns_an_adapter_behind_a_115200_baud_line():
    """A real adapter with a 64-frame FIFO behind a 115200 baud UART loses frames and says so in F."""
    frames, _ = telemetry(0.3)
    per_slice = round(len(frames) / 300)
    channel = f"slcan-tp-{uuid.uuid4().hex}"
    probe = can.Bus(interface="virtual", channel=channel)
    adapter = SlcanPtyAdapter(can.Bus(interface="virtual", channel=channel), SlcanEngine(), owns_bus=True,
                              line_rate_baud=115_200, rx_fifo_lines=64)
    try:
        with adapter, serial.Serial(adapter.path, timeout=2.0) as ser:
            ser.write(b"O\r")
            assert ser.read(1) == b"\r"
            t0 = time.monotonic()
            replay(frames, probe, 1e-3, per_slice)
            elapsed = time.monotonic() - t0
            received = b""
            while chunk := ser.read(max(1, ser.in_waiting)):
                received += chunk
                if received.count(b"\r") >= adapter.engine.counters.frames_to_host:
                    break
            ser.write(b"F\r")
            flags = ser.read_until(b"\r")
            while not flags.startswith(b"F"):
                flags = ser.read_until(b"\r")
    finally:
        probe.shutdown()
    c = adapter.engine.counters
    assert c.overruns > len(frames) // 2, c
    assert c.frames_to_host + c.overruns == len(frames)
    assert received.count(b"\r") == c.frames_to_host
    assert int(flags[1:3], 16) & (StatusFlag.RX_FIFO_FULL | StatusFlag.DATA_OVERRUN)
    # what did arrive came at the line rate: what the line carried while the frames came, plus the FIFO
    assert c.frames_to_host <= elapsed * line_capacity_frames_per_s(115_200, 22) + 64 + 10
