"""The lockstep hot paths give exactly what the general paths give.

- ``Codec.decode_signals`` (the generated range-checked unpacker) against ``Codec.decode`` and cantools, on
  every message: random payloads (in and out of range, NaN), every wrong frame kind;
- ``Codec.encode_saturated_from`` (the generated saturating packer) against cantools' encode of the clamped
  values, on every unprotected message, with values inside, at and beyond each end;
- :class:`host.canlog_writer.FrameLog` against python-can's ``CanutilsLogWriter``, byte for byte.
"""

from __future__ import annotations

import contextlib
import io
import math
import random

import can
import pytest

from firmware_sim.can_node.database import Codec, EncodeError, FrameError, load_bench_db, load_drive_db
from host.canlog_writer import FrameLog

MESSAGES = [m for db in (load_drive_db(), load_bench_db()) for m in db.messages]
CODEC = Codec(2)


def _frame(message, data: bytes, **flags) -> can.Message:
    return can.Message(arbitration_id=CODEC.frame_id(message.name), is_extended_id=message.is_extended_frame,
                       data=data, dlc=flags.pop("dlc", len(data)), **flags)


def _general(msg: can.Message):
    try:
        d = CODEC.decode(msg, e2e=False)
    except FrameError as exc:
        return ("error", exc.kind, str(exc))
    return None if d is None else (d.name, d.signals)


def _fast(msg: can.Message):
    try:
        return CODEC.decode_signals(msg)
    except FrameError as exc:
        return ("error", exc.kind, str(exc))


def _same(a, b) -> bool:
    if isinstance(a, tuple) and len(a) == 2 and isinstance(a[1], dict):
        return a[0] == b[0] and a[1].keys() == b[1].keys() and all(
            x == y or (math.isnan(x) and math.isnan(y)) for x, y in zip(a[1].values(), b[1].values(), strict=True))
    return a == b


@pytest.mark.parametrize("message", MESSAGES, ids=lambda m: m.name)
def test_decode_signals_is_decode_without_e2e(message):
    packer = CODEC._by_name[message.name].packer
    assert packer is not None and packer.unpack_in_range is not None  # the generated path is the one tested
    rng = random.Random(message.frame_id)
    payloads = [rng.randbytes(8) for _ in range(300)] + [bytes(8), b"\xff" * 8]
    in_range = 0
    for data in payloads:
        msg = _frame(message, data)
        fast, general = _fast(msg), _general(msg)
        assert _same(fast, general), (data.hex(), fast, general)
        if fast[0] != "error":
            in_range += 1
            assert fast[1] == message.decode(data, decode_choices=False) or _same(
                (0, fast[1]), (0, message.decode(data, decode_choices=False)))
    assert in_range > 0 or any(s.minimum is not None for s in message.signals)
    for msg in (_frame(message, bytes(7)), _frame(message, bytes(8), dlc=7), _frame(message, bytes(8), is_fd=True),
                _frame(message, bytes(8), is_remote_frame=True), _frame(message, bytes(8), is_error_frame=True)):
        assert _same(_fast(msg), _general(msg))


UNPROTECTED = [m for m in MESSAGES if not {"Crc", "Counter"} <= {s.name for s in m.signals}]


@pytest.mark.parametrize("message", UNPROTECTED, ids=lambda m: m.name)
def test_saturated_encoding_is_cantools_on_the_clamped_values(message):
    packer = CODEC._by_name[message.name].packer
    assert packer is not None and packer.pack_saturated is not None  # the generated path is the one tested
    rng = random.Random(~message.frame_id)
    for _ in range(200):
        values, clamped = {}, {}
        for s in message.signals:
            low, high = float(s.minimum), float(s.maximum)
            span = (high - low) or 1.0
            pick = rng.choice(["in", "low", "high", "below", "above", "int"])
            v = {"in": rng.uniform(low, high), "low": low, "high": high, "below": low - rng.uniform(0, span),
                 "above": high + rng.uniform(0, span), "int": int(rng.uniform(low, high))}[pick]
            if s.conversion.is_float is False and float(s.conversion.scale).is_integer() and pick != "int":
                v = round(v)
            values[s.name] = v
            clamped[s.name] = s.minimum if v < low else s.maximum if v > high else v
        frame = CODEC.encode_saturated_from(message.name, values)
        assert bytes(frame.data) == message.encode(clamped, strict=True), values
        assert frame.arbitration_id == CODEC.frame_id(message.name) and frame.dlc == 8
        assert frame.is_extended_id == message.is_extended_frame
        assert CODEC.encode_saturated(message.name, **values).data == frame.data
    name = message.signals[0].name
    with pytest.raises(EncodeError):  # NaN, a missing and an extra signal still go the general way and fail
        CODEC.encode_saturated_from(message.name, {**values, name: math.nan})
    with pytest.raises(EncodeError):
        CODEC.encode_saturated_from(message.name, {k: v for k, v in values.items() if k != name})
    with pytest.raises(EncodeError):
        CODEC.encode_saturated_from(message.name, {**values, "NoSuchSignal": 0})


def _frames_of_every_kind(rng: random.Random) -> list[tuple[can.Message, float, bool]]:
    out = []
    for k in range(400):
        ext = rng.random() < 0.5
        fid = rng.randrange(1 << 29) if ext else rng.randrange(1 << 11)
        kind = rng.choice(["data"] * 6 + ["remote", "error", "fd", "short"])
        n = rng.randrange(9) if kind == "short" else 8
        msg = can.Message(arbitration_id=fid, is_extended_id=ext, data=rng.randbytes(n),
                          is_remote_frame=kind == "remote", is_error_frame=kind == "error", is_fd=kind == "fd",
                          dlc=n, channel=rng.choice([None, "x", 3]))
        stamp = 1_700_000_000.0 + rng.choice([k * 1e-3, 0.0, k * 1e-3 - 5.0, rng.uniform(0, 1e3)])
        out.append((msg, stamp, rng.random() < 0.5))
    return out


@pytest.mark.parametrize("channel", ["vcan0", "virtual0", "0", "can1"])
def test_frame_log_writes_the_bytes_of_python_cans_candump_writer(channel):
    frames = _frames_of_every_kind(random.Random(channel))
    ours, theirs = io.StringIO(), io.StringIO()
    log = FrameLog(can.CanutilsLogWriter(ours, channel=channel), channel)
    reference = can.CanutilsLogWriter(theirs, channel=channel)
    for msg, stamp, is_rx in frames:  # the reference: the Message the supervisor used to build per frame
        log.write(msg, stamp, is_rx)
        reference.on_message_received(can.Message(
            timestamp=stamp, arbitration_id=msg.arbitration_id, is_extended_id=msg.is_extended_id,
            is_remote_frame=msg.is_remote_frame, is_error_frame=msg.is_error_frame, dlc=msg.dlc, data=msg.data,
            is_rx=is_rx, channel=channel))
    assert ours.getvalue() == theirs.getvalue()
    assert ours.getvalue().count("\n") == len(frames)


def test_frames_built_directly_equal_those_of_message_init():
    from firmware_sim.can_node.database import _new_frame

    assert _new_frame.__name__ == "direct"  # this python-can: the cheap path is the one in use
    for fid, ext in ((0x021, False), (0x1BE08021, True)):
        data = bytes(range(3, 11))
        a = _new_frame(fid, data, ext)
        b = can.Message(arbitration_id=fid, data=data, is_extended_id=ext, dlc=8, is_remote_frame=False,
                        is_fd=False, is_rx=False)
        assert a.equals(b, timestamp_delta=None, check_channel=True, check_direction=True)
        assert {s: getattr(a, s) for s in can.Message.__slots__ if s != "__weakref__"} == {
            s: getattr(b, s) for s in can.Message.__slots__ if s != "__weakref__"}
        assert type(a.data) is bytearray and a.timestamp == 0.0


class _InterruptedFile(io.StringIO):
    """A log file whose n-th write lands and then a signal's exception is raised (as CPython raises a
    SIGTERM that arrived during the write right after the call returns), or fails with OSError before
    writing anything."""

    def __init__(self, at: int, error: type[BaseException]) -> None:
        super().__init__()
        self.calls, self.at, self.error = 0, at, error

    def write(self, text: str) -> int:
        self.calls += 1
        if self.calls == self.at and self.error is OSError:
            raise OSError(28, "No space left on device")
        n = super().write(text)
        if self.calls == self.at:
            raise self.error()
        return n


@pytest.mark.parametrize("error", [KeyboardInterrupt, OSError])
def test_frame_count_matches_the_file_when_a_write_is_interrupted(tmp_path, error):
    writer = can.CanutilsLogWriter(tmp_path / "x.log", channel="vcan0")
    writer.file.close()
    writer.file = _InterruptedFile(at=3, error=error)
    log = FrameLog(writer, "vcan0")
    msg = can.Message(arbitration_id=0x123, data=bytes(8), is_extended_id=False)
    for k in range(5):
        with contextlib.suppress(KeyboardInterrupt, OSError):
            log.write(msg, 1.0 + k, is_rx=True)
    assert log.written == len(writer.file.getvalue().splitlines()) == (5 if error is KeyboardInterrupt else 4)
