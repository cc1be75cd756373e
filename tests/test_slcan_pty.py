"""The emulated SLCAN adapter on a real pseudo-terminal, with pyserial and python-can's ``slcan`` as clients.

- the bytes on the line (``serial.Serial`` on the pty): exact replies, frames both ways, listen-only,
  frames only while open, a client that closes the port mid-line and comes back;
- python-can's ``slcan`` interface, in this process: bring-up, version and serial number, frames of
  every kind both ways;
- bad input (random bytes, overlong lines) while a drive runs behind the adapter: the adapter stays
  up, counts, and the next valid frame is taken (the drive answers it).
"""

from __future__ import annotations

import contextlib
import os
import random
import time
import uuid
from collections.abc import Iterator

import can
import pytest
import serial

from firmware_sim.can_node.database import Codec
from firmware_sim.can_node.node import DriveNode, NodeCfg
from firmware_sim.drive import Drive
from firmware_sim.slcan import SlcanEngine, SlcanPtyAdapter, open_adapter_bus
from firmware_sim.slcan.protocol import StatusFlag, encode_frame

TIMEOUT_S = 5.0


@contextlib.contextmanager
def adapter_on_virtual(**kw) -> Iterator[tuple[SlcanPtyAdapter, can.BusABC]]:
    """An adapter in front of a fresh virtual channel, and a probe bus on that channel (the 'other node')."""
    channel = f"slcan-test-{uuid.uuid4().hex}"
    probe = can.Bus(interface="virtual", channel=channel)
    adapter = SlcanPtyAdapter(can.Bus(interface="virtual", channel=channel), owns_bus=True, **kw)
    try:
        with adapter:
            yield adapter, probe
    finally:
        probe.shutdown()


def port(path: str) -> serial.Serial:
    return serial.Serial(path, baudrate=115200, timeout=TIMEOUT_S)


def ask(ser: serial.Serial, line: bytes) -> bytes:
    """Send one command and read its reply up to the CR or BEL that ends it."""
    ser.write(line + b"\r")
    out = bytearray()
    while not out or out[-1] not in (0x0D, 0x07):
        b = ser.read(1)
        assert b, f"no reply to {line!r} (got {bytes(out)!r})"
        out += b
    return bytes(out)


def read_line(ser: serial.Serial) -> bytes:
    line = ser.read_until(b"\r")
    assert line.endswith(b"\r"), f"no line (got {line!r})"
    return line


def parse_line(text: bytes) -> can.Message | None:
    """A received t/T line (without CR) → its frame; None for acks and other replies."""
    if text[:1] not in (b"t", b"T"):
        return None
    n = 8 if text[:1] == b"T" else 3
    dlc = int(text[1 + n: 2 + n])
    return can.Message(arbitration_id=int(text[1: 1 + n], 16), is_extended_id=n == 8,
                       data=bytes.fromhex(text[2 + n: 2 + n + 2 * dlc].decode()))


def wait_for(predicate, timeout: float = TIMEOUT_S) -> None:
    deadline = time.monotonic() + timeout
    while not predicate():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.01)


# --- the serial line, byte for byte ------------------------------------------------------------------
def test_replies_and_frames_on_the_serial_line():
    with adapter_on_virtual() as (adapter, probe), port(adapter.path) as ser:
        assert ask(ser, b"V") == b"V0101\r"
        assert ask(ser, b"N") == b"NPMSM\r"
        assert ask(ser, b"t1230") == b"\a"  # closed
        assert ask(ser, b"S8") == b"\r"
        assert ask(ser, b"O") == b"\r"
        assert ask(ser, b"t1232ABCD") == b"z\r"
        got = probe.recv(TIMEOUT_S)
        assert (got.arbitration_id, got.is_extended_id, bytes(got.data)) == (0x123, False, b"\xab\xcd")
        assert ask(ser, b"R000004011") == b"Z\r"
        got = probe.recv(TIMEOUT_S)
        assert (got.arbitration_id, got.is_extended_id, got.is_remote_frame, got.dlc) == (0x401, True, True, 1)
        probe.send(can.Message(arbitration_id=0x1ABCDE0F, is_extended_id=True, data=b"\x01\x02\x03"))
        assert read_line(ser) == b"T1ABCDE0F3010203\r"
        assert ask(ser, b"F") == b"F00\r"
        assert ask(ser, b"C") == b"\r"
        probe.send(can.Message(arbitration_id=0x001, is_extended_id=False, data=b"\x01"))  # closed: not passed
        assert ask(ser, b"Z1") == b"\r"
        assert ask(ser, b"L") == b"\r"
        assert ask(ser, b"t0010") == b"\a"  # listen-only sends nothing
        probe.send(can.Message(arbitration_id=0x7FF, is_extended_id=False, data=b""))
        line = read_line(ser)
        assert line[:5] == b"t7FF0" and len(line) == 10 and int(line[5:9], 16) < 60_000
        assert probe.recv(0.2) is None
    c = adapter.engine.counters
    assert (c.frames_to_bus, c.frames_to_host, c.dropped_closed, c.refused) == (2, 2, 1, 2)


def test_a_client_that_closes_mid_line_and_reopens_loses_nothing_after():
    with adapter_on_virtual() as (adapter, probe):
        with port(adapter.path) as ser:
            assert ask(ser, b"O") == b"\r"
            ser.write(b"t0018AABBCC")  # cut: the client goes away in the middle of the line
            ser.flush()
        wait_for(lambda: adapter.engine.counters.cut_lines == 1)
        probe.send(can.Message(arbitration_id=0x010, is_extended_id=False, data=b"\x00"))  # nobody reading
        wait_for(lambda: adapter.engine.counters.overruns == 1)
        with port(adapter.path) as ser:
            assert ser.read(ser.in_waiting or 0) == b""  # nothing stale from before
            assert ask(ser, b"t0012CAFE") == b"z\r"  # the channel stayed open, the next line is taken
            got = probe.recv(TIMEOUT_S)
            assert (got.arbitration_id, bytes(got.data)) == (0x001, b"\xca\xfe")
            # the frame lost while the port was closed shows as an overrun
            assert ask(ser, b"F") == b"F%02X\r" % (StatusFlag.RX_FIFO_FULL | StatusFlag.DATA_OVERRUN)
            probe.send(can.Message(arbitration_id=0x011, is_extended_id=False, data=b"\x01"))
            assert read_line(ser) == b"t011101\r"
    assert adapter.engine.counters.bad_input == 0


def test_line_rate_pacing_limits_what_the_adapter_sends():
    baud = 19_200  # 1920 characters/s: a 22-character line takes 11.5 ms
    with adapter_on_virtual(line_rate_baud=baud) as (adapter, probe), port(adapter.path) as ser:
        assert ask(ser, b"O") == b"\r"
        n = 40
        for i in range(n):
            probe.send(can.Message(arbitration_id=0x100 + i, is_extended_id=False, data=bytes(8)))
        t0 = time.monotonic()
        lines = [read_line(ser) for _ in range(n)]
        elapsed = time.monotonic() - t0
    assert [int(x[1:4], 16) for x in lines] == [0x100 + i for i in range(n)]
    expected = (n - 1) * 22 * 10 / baud
    assert elapsed >= 0.9 * expected, f"{n} lines in {elapsed:.3f} s, the line rate allows no less than {expected:.3f}"


def test_pty_link_is_made_and_removed_and_a_real_file_is_not_replaced(tmp_path):
    from firmware_sim.slcan import PtyLinkError

    link = tmp_path / "canable"
    node_bus, adapter = open_adapter_bus(link)
    try:
        assert os.readlink(link) == adapter.path
        with port(str(link)) as ser:
            assert ask(ser, b"N") == b"NPMSM\r"
    finally:
        adapter.close()
        node_bus.shutdown()
    assert not link.exists() and not link.is_symlink()
    keep = tmp_path / "notes.txt"
    keep.write_text("mine")
    with pytest.raises(PtyLinkError, match="not a symlink"):
        open_adapter_bus(keep)
    assert keep.read_text() == "mine"
    with pytest.raises(PtyLinkError, match="cannot make"):
        open_adapter_bus(tmp_path / "missing" / "link")


# --- python-can's slcan interface as the client ------------------------------------------------------
def slcan_client(adapter: SlcanPtyAdapter, **kw) -> can.BusABC:
    """python-can's slcan bus on the adapter's pty, once the adapter has taken its bring-up commands.

    (python-can writes C, Sn, O and returns without waiting for the replies.)
    """
    bus = can.Bus(interface="slcan", channel=adapter.path, sleep_after_open=0, **kw)
    wait_for(lambda: adapter.engine.is_open)
    return bus


def test_python_can_slcan_bring_up_and_frames_both_ways():
    with adapter_on_virtual(engine=SlcanEngine(serial_number="E123")) as (adapter, probe):
        client = slcan_client(adapter, bitrate=1_000_000)
        try:
            assert client.get_version(TIMEOUT_S) == (1, 1)
            assert client.get_serial_number(TIMEOUT_S) == "E123"
            sent = [can.Message(arbitration_id=0x123, is_extended_id=False, data=b"\x01\x02"),
                    can.Message(arbitration_id=0x18FF0001, is_extended_id=True, data=bytes(range(8))),
                    can.Message(arbitration_id=0x7FF, is_extended_id=False, is_remote_frame=True, dlc=8),
                    can.Message(arbitration_id=0x401, is_extended_id=True, is_remote_frame=True, dlc=0),
                    can.Message(arbitration_id=0x000, is_extended_id=False, data=b"")]
            for m in sent:
                client.send(m)
            for m in sent:
                got = probe.recv(TIMEOUT_S)
                assert got is not None
                assert (got.arbitration_id, got.is_extended_id, got.is_remote_frame, got.dlc, bytes(got.data)) == (
                    m.arbitration_id, m.is_extended_id, m.is_remote_frame, m.dlc, bytes(m.data))
            for m in sent:
                probe.send(m)
            for m in sent:
                got = client.recv(TIMEOUT_S)
                assert got is not None
                assert (got.arbitration_id, got.is_extended_id, got.is_remote_frame, got.dlc, bytes(got.data)) == (
                    m.arbitration_id, m.is_extended_id, m.is_remote_frame, m.dlc, bytes(m.data))
        finally:
            client.shutdown()
        wait_for(lambda: not adapter.engine.is_open)  # python-can's shutdown closed the channel
        assert adapter.engine.bitrate == 1_000_000
        assert adapter.engine.counters.bad_input == 0


def test_python_can_listen_only_receives_and_sends_nothing():
    with adapter_on_virtual() as (adapter, probe):
        client = slcan_client(adapter, bitrate=1_000_000, listen_only=True)
        try:
            client.send(can.Message(arbitration_id=0x55, is_extended_id=False, data=b"\x55"))
            probe.send(can.Message(arbitration_id=0x66, is_extended_id=False, data=b"\x66"))
            got = client.recv(TIMEOUT_S)
            assert got is not None and got.arbitration_id == 0x66
            assert probe.recv(0.2) is None
        finally:
            client.shutdown()
        wait_for(lambda: not adapter.engine.is_open)  # python-can's shutdown closed the channel
        assert adapter.engine.listen_only is False and adapter.engine.counters.refused >= 1


def test_python_can_at_another_bit_rate_sees_nothing():
    with adapter_on_virtual(engine=SlcanEngine(bus_bitrate=1_000_000)) as (adapter, probe):
        client = slcan_client(adapter, bitrate=500_000)
        try:
            probe.send(can.Message(arbitration_id=0x66, is_extended_id=False, data=b"\x66"))
            client.send(can.Message(arbitration_id=0x55, is_extended_id=False, data=b"\x55"))
            assert client.recv(0.3) is None
            assert probe.recv(0.2) is None
        finally:
            client.shutdown()
        assert adapter.engine.bitrate == 500_000 and adapter.engine.counters.dropped_bitrate == 2


# --- bad input while a drive runs behind the adapter ------------------------------------------------
def test_junk_on_the_line_does_not_stop_the_drive_and_the_next_request_is_answered():
    """A stepped drive node behind the adapter; junk, an overlong line and a cut line, then a new client.

    The new client's first frame (after re-setting the state the junk may have changed) is answered.
    """
    node_bus, adapter = open_adapter_bus()
    codec = Codec(1)
    node = DriveNode(node_bus, Drive(), NodeCfg())
    rng = random.Random(1)
    try:
        with port(adapter.path) as ser:
            assert ask(ser, b"O") == b"\r"
            ser.write(bytes(rng.randrange(256) for _ in range(5000)))
            ser.write(b"\rT" + b"0" * 500 + b"\r")
            ser.write(b"\rt0018AABB")  # and the client goes away in the middle of a line
            ser.flush()
            wait_for(lambda: adapter.engine.line_pending and adapter.engine.counters.overlong == 1)
        with port(adapter.path) as ser:  # a fresh client at once: the adapter is still up
            wait_for(lambda: adapter.engine.counters.cut_lines == 1)  # and knows the cut line was not its
            ser.write(b"C\rZ0\rS8\rO\r")  # whatever state the junk left (it holds C, L, Z1 ... at times)
            req = codec.encode("ParamRequest", Op=1, Index=0x0013, Value=0.0)  # read the node id
            ser.write(encode_frame(req))
            deadline = time.monotonic() + TIMEOUT_S
            answered = None
            buf = b""
            while answered is None and time.monotonic() < deadline:
                while (m := node_bus.recv(timeout=0.01)) is not None:
                    node.receive(m)
                node.run_slice()
                buf += ser.read(ser.in_waiting or 1)
                *lines, buf = buf.split(b"\r")
                for m in filter(None, map(parse_line, lines)):
                    if m.arbitration_id == codec.frame_id("ParamResponse"):
                        answered = codec.decode(m)
        assert answered is not None, "the drive did not answer through the adapter after the junk"
        assert answered.signals["Index"] == 0x0013 and answered.signals["Value"] == 1.0
    finally:
        adapter.close()
        node_bus.shutdown()
    c = adapter.engine.counters
    assert c.overlong >= 1 and c.non_ascii >= 1 and c.bad_input > 10 and c.cut_lines == 1


def test_remote_requests_reach_the_drive_which_counts_them_as_it_counts_any_remote_frame():
    """``r``/``R`` lines become remote frames on the bus; the drive refuses them in its error counters."""
    node_bus, adapter = open_adapter_bus()
    codec = Codec(1)
    node = DriveNode(node_bus, Drive(), NodeCfg())
    try:
        before = sum(node.rx_errors.values())
        with port(adapter.path) as ser:
            assert ask(ser, b"O") == b"\r"
            command = codec.frame_id("Command")
            assert ask(ser, b"r%03X8" % command) == b"z\r"
            got = node_bus.recv(TIMEOUT_S)
            assert got is not None and got.is_remote_frame and got.arbitration_id == command and got.dlc == 8
            assert node.receive(got) is None
        assert sum(node.rx_errors.values()) == before + 1
        assert adapter.engine.counters.remote_to_bus == 1
    finally:
        adapter.close()
        node_bus.shutdown()
