"""The SLCAN engine against the Lawicel command set: every command, its exact reply, in every state.

The engine is pure (bytes in → replies and frames out), so these tests drive it directly. Replies: CR
(0x0D) for OK, BEL (0x07) for an error, ``z``/``Z`` CR after a transmitted standard/extended frame,
``Fxx`` / ``Vhhss`` / ``vhhss`` / ``Nxxxx`` with a CR for the queries.
"""

from __future__ import annotations

import random

import can
import pytest

from firmware_sim.slcan.protocol import (
    BEL,
    BITRATES,
    CR,
    MAX_LINE,
    SlcanEngine,
    StatusFlag,
    encode_frame,
    line_length,
)


class Clock:
    def __init__(self, t: float = 0.0) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t


def engine(**kw) -> SlcanEngine:
    return SlcanEngine(**kw)


def opened(**kw) -> SlcanEngine:
    e = SlcanEngine(**kw)
    assert e.feed(b"O\r") == (CR, [])
    return e


def reply(e: SlcanEngine, line: bytes) -> bytes:
    replies, frames = e.feed(line + b"\r")
    assert not frames
    return replies


def frame(e: SlcanEngine, line: bytes) -> tuple[bytes, can.Message | None]:
    replies, frames = e.feed(line + b"\r")
    assert len(frames) <= 1
    return replies, (frames[0] if frames else None)


def same_frame(a: can.Message, b: can.Message) -> bool:
    return (a.arbitration_id, a.is_extended_id, a.is_remote_frame, a.dlc, bytes(a.data)) == (
        b.arbitration_id, b.is_extended_id, b.is_remote_frame, b.dlc, bytes(b.data))


def msg(can_id: int, data: bytes = b"", extended: bool = False, remote: bool = False, dlc: int | None = None):
    return can.Message(arbitration_id=can_id, data=data, is_extended_id=extended, is_remote_frame=remote,
                       dlc=len(data) if dlc is None else dlc)


# --- S, s: bit rates -----------------------------------------------------------------------------
@pytest.mark.parametrize(("digit", "bitrate"), [(0, 10_000), (1, 20_000), (2, 50_000), (3, 100_000), (4, 125_000),
                                                (5, 250_000), (6, 500_000), (7, 800_000), (8, 1_000_000)])
def test_Sn_sets_the_lawicel_bit_rate_while_closed(digit, bitrate):
    e = engine(bus_bitrate=None)
    assert reply(e, b"S%d" % digit) == CR
    assert e.bitrate == bitrate == BITRATES[digit]


@pytest.mark.parametrize("line", [b"S9", b"S", b"S10", b"Sx", b"S-"])
def test_Sn_outside_0_to_8_or_malformed_is_a_bell(line):
    e = engine()
    assert reply(e, line) == BEL
    assert e.bitrate == 1_000_000 and e.counters.malformed == 1


def test_Sn_while_open_is_refused_and_keeps_the_bit_rate():
    e = opened()
    assert reply(e, b"S4") == BEL
    assert e.bitrate == 1_000_000 and e.counters.refused == 1


def test_custom_timing_s_is_refused_with_the_bell():
    e = engine()
    assert reply(e, b"s031C") == BEL  # well formed: 125 kbit/s at 8 MHz, not supported
    assert e.counters.unsupported == 1
    assert reply(e, b"s03") == BEL  # malformed
    assert e.counters.malformed == 1
    assert e.bitrate == 1_000_000


# --- O, L, C --------------------------------------------------------------------------------------
def test_open_and_close_answer_cr_only_in_the_right_state():
    e = engine()
    assert reply(e, b"C") == BEL  # not open
    assert reply(e, b"O") == CR and e.is_open and not e.listen_only
    assert reply(e, b"O") == BEL  # already open
    assert reply(e, b"L") == BEL
    assert reply(e, b"C") == CR and not e.is_open
    assert reply(e, b"L") == CR and e.is_open and e.listen_only
    assert reply(e, b"C") == CR and not e.is_open and not e.listen_only
    assert e.counters.refused == 3


@pytest.mark.parametrize("line", [b"O1", b"Lx", b"C0"])
def test_open_close_with_arguments_are_malformed(line):
    e = engine()
    assert reply(e, line) == BEL and e.counters.malformed == 1 and not e.is_open


# --- t, T, r, R -----------------------------------------------------------------------------------
@pytest.mark.parametrize(("line", "ack", "expected"), [
    (b"t1232ABCD", b"z\r", msg(0x123, b"\xab\xcd")),
    (b"t7FF0", b"z\r", msg(0x7FF)),
    (b"t00080102030405060708", b"z\r", msg(0x000, bytes(range(1, 9)))),
    (b"t123201ab", b"z\r", msg(0x123, b"\x01\xab")),  # lower-case hex digits are accepted
    (b"T1FFFFFFF3010203", b"Z\r", msg(0x1FFFFFFF, b"\x01\x02\x03", extended=True)),
    (b"T000004010", b"Z\r", msg(0x401, extended=True)),
    (b"r1238", b"z\r", msg(0x123, remote=True, dlc=8)),
    (b"R000004260", b"Z\r", msg(0x426, extended=True, remote=True, dlc=0)),
])
def test_frames_are_sent_on_the_bus_and_acknowledged(line, ack, expected):
    e = opened()
    got_reply, got = frame(e, line)
    assert got_reply == ack
    assert got is not None and same_frame(got, expected)
    assert e.counters.frames_to_bus == 1
    assert e.counters.remote_to_bus == int(expected.is_remote_frame)


@pytest.mark.parametrize("line", [
    b"t800", b"t8000", b"t12", b"t123", b"t1239", b"t1232AB", b"t1232ABCDEF", b"t1231GG", b"t12X0",
    b"T200000000", b"T1234567", b"T123456781", b"T123456781A", b"r1231AA", b"r123", b"R12345678",
    b"R123456789", b"t 232ABCD",
])
def test_malformed_frames_get_the_bell_and_go_nowhere(line):
    e = opened()
    got_reply, got = frame(e, line)
    assert got_reply == BEL and got is None
    assert e.counters.malformed == 1 and e.counters.frames_to_bus == 0


@pytest.mark.parametrize("line", [b"t1230", b"T000000010", b"r1230", b"R000000010"])
def test_frames_are_refused_while_closed_and_in_listen_only(line):
    e = engine()
    assert frame(e, line) == (BEL, None)
    assert reply(e, b"L") == CR
    assert frame(e, line) == (BEL, None)
    assert e.counters.refused == 2 and e.counters.frames_to_bus == 0


# --- F ---------------------------------------------------------------------------------------------
def test_status_flags_are_read_and_cleared_only_while_open():
    e = engine(bus_bitrate=1_000_000)
    assert reply(e, b"F") == BEL
    assert reply(e, b"S6") == CR  # not the bus's bit rate
    assert reply(e, b"O") == CR
    assert reply(e, b"F") == b"F00\r"
    assert frame(e, b"t1230") == (b"z\r", None)  # queued, never acknowledged on a 1 Mbit/s bus
    assert reply(e, b"F") == b"F%02X\r" % (StatusFlag.BUS_ERROR | StatusFlag.ERROR_PASSIVE)
    assert reply(e, b"F") == b"F00\r"  # reading cleared them
    e.deliver(msg(0x10, b"\x00"))
    e.overrun()
    assert reply(e, b"F") == b"F%02X\r" % (StatusFlag.BUS_ERROR | StatusFlag.RX_FIFO_FULL | StatusFlag.DATA_OVERRUN)
    assert reply(e, b"F1") == BEL and e.counters.malformed == 1


# --- V, v, N ----------------------------------------------------------------------------------------
def test_version_and_serial_number_replies():
    e = engine(serial_number="AB12", hardware_version=10, software_version=13)
    assert reply(e, b"V") == b"V1013\r"
    assert reply(e, b"v") == b"v1013\r"
    assert reply(e, b"N") == b"NAB12\r"
    assert reply(e, b"O") == CR  # in any state
    assert reply(e, b"V") == b"V1013\r" and reply(e, b"N") == b"NAB12\r"
    assert reply(e, b"N1") == BEL and reply(e, b"VV") == BEL


@pytest.mark.parametrize("kw", [{"serial_number": "ABC"}, {"serial_number": "AB-1"}, {"hardware_version": 100},
                                {"bus_bitrate": 83_300}])
def test_engine_settings_are_checked(kw):
    with pytest.raises(ValueError):
        SlcanEngine(**kw)


# --- Z and received frames ----------------------------------------------------------------------
def test_received_frames_pass_only_while_open_and_carry_ms_time_stamps_with_Z1():
    clock = Clock(61.2345)
    e = engine(clock=clock)
    frame_in = msg(0x030, bytes.fromhex("0102030405060708"))
    assert e.deliver(frame_in) is None and e.counters.dropped_closed == 1
    assert reply(e, b"O") == CR
    assert e.deliver(frame_in) == b"t03080102030405060708\r"
    assert reply(e, b"Z1") == BEL  # only while closed
    assert reply(e, b"C") == CR and reply(e, b"Z1") == CR and reply(e, b"O") == CR
    # 61.2345 s → 61234 ms → wraps at 60000 → 1234 = 0x04D2
    assert e.deliver(frame_in) == b"t03080102030405060708" + b"04D2\r"
    clock.t = 59.9999
    assert e.deliver(msg(0x1234567, b"\xff", extended=True)) == b"T012345671FF" + b"EA5F\r"
    assert e.deliver(msg(0x123, remote=True, dlc=4)) == b"r1234" + b"EA5F\r"
    assert reply(e, b"C") == CR and reply(e, b"Z0") == CR and reply(e, b"O") == CR
    assert e.deliver(msg(0x12345678, remote=True, dlc=2, extended=True)) == b"R123456782\r"
    assert reply(e, b"C") == CR and reply(e, b"Z2") == BEL and reply(e, b"Z") == BEL
    assert e.counters.frames_to_host == 5


def test_listen_only_still_receives():
    e = engine()
    assert reply(e, b"L") == CR
    assert e.deliver(msg(0x001, b"\x05")) == b"t001105\r"


def test_frames_do_not_pass_at_another_bit_rate():
    e = engine(bus_bitrate=500_000)
    assert e.bitrate == 500_000  # powers up at the bus's rate: O alone works
    assert reply(e, b"S8") == CR and reply(e, b"O") == CR
    assert e.deliver(msg(0x001, b"\x05")) is None
    assert frame(e, b"t0011AA") == (b"z\r", None)
    assert e.counters.dropped_bitrate == 2
    assert reply(e, b"C") == CR and reply(e, b"S6") == CR and reply(e, b"O") == CR
    assert e.deliver(msg(0x001, b"\x05")) == b"t001105\r"
    assert frame(e, b"t0011AA")[1] is not None


def test_error_and_fd_frames_are_not_sent_to_the_serial_line():
    e = opened()
    assert e.deliver(can.Message(arbitration_id=0x20000080, is_error_frame=True, is_extended_id=True)) is None
    assert e.deliver(can.Message(arbitration_id=0x10, is_fd=True, data=bytes(12))) is None
    assert e.counters.frames_to_host == 0


# --- unsupported and unknown commands, empty lines ----------------------------------------------------
@pytest.mark.parametrize("line", [b"P", b"A", b"X1", b"W2", b"M00000000", b"mFFFFFFFF", b"U1", b"Q1"])
def test_known_but_unsupported_commands_get_the_bell(line):
    e = engine()
    assert reply(e, line) == BEL and e.counters.unsupported == 1


@pytest.mark.parametrize("line", [b"?", b"x", b"hello", b"d1230", b"Y2", b"0"])
def test_unknown_commands_get_the_bell(line):
    e = engine()
    assert reply(e, line) == BEL and e.counters.malformed == 1


def test_empty_lines_are_a_no_op_answered_with_cr():
    e = engine()
    assert e.feed(b"\r\r\r") == (CR * 3, [])
    assert e.counters.bad_input == 0


def test_a_terminal_cr_lf_is_taken_as_cr():
    e = engine()
    assert e.feed(b"V\r\nN\r\n") == (b"V0101\rNPMSM\r", [])


# --- bad input on the line --------------------------------------------------------------------------
def test_non_ascii_and_control_bytes_are_one_bell_per_line():
    e = opened()
    assert e.feed(b"t12\x801AA\r") == (BEL, [])
    assert e.feed(b"\x00\x01\x02\xff\r") == (BEL, [])
    assert e.feed(b"t1\n231AA\r") == (BEL, [])  # an LF inside a line
    assert e.counters.non_ascii == 3
    replies, frames = e.feed(b"t0011AA\r")
    assert replies == b"z\r" and len(frames) == 1


def test_overlong_lines_get_one_bell_at_their_cr_and_the_next_line_is_taken():
    e = opened()
    replies, frames = e.feed(b"t" + b"1" * (MAX_LINE * 10) + b"\r" + b"t0011AA\r")
    assert replies == BEL + b"z\r" and len(frames) == 1 and bytes(frames[0].data) == b"\xaa"
    assert e.counters.overlong == 1
    assert e.feed(b"N" * MAX_LINE + b"\r") == (BEL, [])  # exactly MAX_LINE: accepted length, not a command
    assert e.counters.overlong == 1 and e.counters.malformed == 1


def test_a_line_split_across_reads_is_one_line():
    e = opened()
    out = [e.feed(bytes([b])) for b in b"T123456782AABB\r"]
    assert [r for r, _ in out if r] == [b"Z\r"]
    assert sum(len(f) for _, f in out) == 1


def test_hang_up_drops_a_cut_line_so_the_next_client_line_is_taken():
    e = opened()
    assert e.feed(b"t0018AABB") == (b"", [])  # the client goes away in the middle of the line
    e.hang_up()
    assert e.counters.cut_lines == 1
    replies, frames = e.feed(b"t0011CC\r")
    assert replies == b"z\r" and bytes(frames[0].data) == b"\xcc"
    e.hang_up()  # nothing pending: nothing counted
    assert e.counters.cut_lines == 1


def test_random_bytes_never_raise_and_a_valid_frame_after_them_is_taken():
    rng = random.Random(11)
    e = opened()
    for _ in range(200):
        junk = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 80)))
        replies, _ = e.feed(junk)
        assert set(replies) <= set(b"\r\a zZF0123456789ABCDEFVvNPMS")
    e.feed(b"\r")  # end whatever line the junk left open
    assert e.feed(b"C\r")[0] in (CR, BEL)  # the junk may have closed the channel (it contains C\r at times)
    assert e.feed(b"O\r") == (CR, [])
    replies, frames = e.feed(b"t7FF2BEEF\r")
    assert replies == b"z\r" and frames[0].arbitration_id == 0x7FF and bytes(frames[0].data) == b"\xbe\xef"
    assert e.counters.bad_input > 30


# --- encoding helpers --------------------------------------------------------------------------------
@pytest.mark.parametrize(("m", "line"), [
    (msg(0x123, b"\x01\x02"), b"t123201 02".replace(b" ", b"") + b"\r"),
    (msg(0x1ABCDEF0 & 0x1FFFFFFF, bytes(8), extended=True), b"T1ABCDEF08" + b"00" * 8 + b"\r"),
    (msg(0x7FF, remote=True, dlc=3), b"r7FF3\r"),
])
def test_encode_frame_and_line_length(m, line):
    assert encode_frame(m) == line
    assert line_length(m) == len(line)
    assert line_length(m, timestamps=True) == len(line) + 4


def test_what_the_engine_sends_parses_back_to_the_same_frame():
    rng = random.Random(3)
    tx, rx = opened(), opened()
    for _ in range(300):
        ext = rng.random() < 0.5
        remote = rng.random() < 0.2
        dlc = rng.randrange(9)
        data = b"" if remote else bytes(rng.randrange(256) for _ in range(dlc))
        m = msg(rng.randrange(1 << (29 if ext else 11)), data, extended=ext, remote=remote, dlc=dlc)
        replies, frames = rx.feed(tx.deliver(m))
        assert replies == (b"Z\r" if ext else b"z\r")
        assert same_frame(frames[0], m)
