"""Serial throughput: what the line carries, what the drive's telemetry needs, what happens when it does not fit."""

from __future__ import annotations

import re
import signal
import subprocess
import time
import uuid
from pathlib import Path

import can
import pytest
import serial

from firmware_sim.can_node.busload import cyclic_frames_per_second
from firmware_sim.can_node.database import Codec
from firmware_sim.can_node.node import DriveNode, NodeCfg
from firmware_sim.drive import Drive
from firmware_sim.slcan import SlcanEngine, SlcanPtyAdapter
from firmware_sim.slcan.protocol import StatusFlag
from firmware_sim.slcan.throughput import line_capacity_frames_per_s, serial_demand

REPO = Path(__file__).resolve().parents[1]
PMSM_DRIVE = REPO / ".venv" / "bin" / "pmsm-drive"
PYTHON = REPO / ".venv" / "bin" / "python"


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


def recipe_script() -> str:
    """The python block of docs/slcan.md's recipe, as written there."""
    text = (REPO / "docs" / "slcan.md").read_text(encoding="utf-8")
    section = text[text.index("### Lowering the telemetry rates"):]
    return section[section.index("```python\n") + 10: section.index("\n```", section.index("```python"))]


def read_for(ser: serial.Serial, seconds: float) -> bytes:
    out = bytearray()
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        out += ser.read(max(1, ser.in_waiting))
    return bytes(out)


def read_flags(ser: serial.Serial) -> tuple[int, float]:
    """Send F, read up to its reply (received frames queued before it are skipped): (flags, seconds it took)."""
    t0 = time.monotonic()
    ser.write(b"F\r")
    buf = b""
    while time.monotonic() < t0 + 10:
        buf += ser.read(max(1, ser.in_waiting))
        m = re.search(rb"(?:^|\r)F([0-9A-F]{2})\r", buf)
        if m:
            return int(m.group(1), 16), time.monotonic() - t0
    raise AssertionError(f"no F reply: {buf[-200:]!r}")


def test_the_documented_recipe_makes_the_telemetry_fit_a_115200_baud_adapter(tmp_path):
    script = tmp_path / "lower_telemetry.py"
    script.write_text(recipe_script(), encoding="utf-8")
    link = tmp_path / "ttyDRIVE"
    drive = subprocess.Popen([str(PMSM_DRIVE), "--interface", "slcan-pty", "--pty-link", str(link),
                              "--pty-line-rate", "115200", "--pacing", "realtime"],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert drive.stdout.readline().startswith("slcan-pty: ")
        with serial.Serial(str(link), timeout=0.05) as ser:
            ser.write(b"O\r")
            read_for(ser, 1.0)  # the default telemetry floods the 115200 baud line
            assert read_flags(ser)[0] & (StatusFlag.RX_FIFO_FULL | StatusFlag.DATA_OVERRUN)
            proc = subprocess.run([str(PYTHON), str(script), str(link)], capture_output=True, text=True,
                                  timeout=120, check=False)
            assert proc.returncode == 0, proc.stderr
            assert "wrote 5 telemetry periods" in proc.stdout
            ser.write(b"O\r")  # python-can's shutdown closed the channel
            # the backlog (the adapter's FIFO, the pty's buffer) drains at the line rate minus the new
            # rate; each F reply queues behind it, and reading F clears the flags: wait until an F
            # comes back at once (no backlog) with no overrun since the one before
            deadline = time.monotonic() + 60
            while (answer := read_flags(ser)) and (answer[0] or answer[1] > 0.3):
                assert time.monotonic() < deadline, f"overruns or lag 60 s after the recipe: {answer}"
            seconds = 2.0
            lines = read_for(ser, seconds).split(b"\r")
            flags, _ = read_flags(ser)
    finally:
        drive.send_signal(signal.SIGTERM)
        _, err = drive.communicate(timeout=30)
    assert flags == 0, f"F{flags:02X}: the adapter overran after the recipe"
    codec = Codec(1)
    speed = codec.frame_id("TelemetrySpeed")
    frames = [m for x in lines if (m := re.fullmatch(rb"t([0-9A-F]{3})8[0-9A-F]{16}|T([0-9A-F]{8})8[0-9A-F]{16}", x))]
    n_speed = sum(1 for m in frames if m.group(1) and int(m.group(1), 16) == speed)
    n_frames = len(frames)
    # 100 Hz instead of 1 kHz, 340 frames/s instead of 3220 (give or take a real-time drive's late
    # slices and catch-up bursts on a shared machine)
    assert 60 * seconds <= n_speed <= 130 * seconds, n_speed
    assert 200 * seconds <= n_frames <= 420 * seconds, n_frames
    assert "Traceback" not in err
