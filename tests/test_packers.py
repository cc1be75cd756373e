"""The codec's packers (built once from the DBC) give exactly cantools' bytes and values, on every message.

Edge values (each signal's minimum, maximum, 0 and one raw step inside the ends), random in-range values,
and random payloads for decoding; and :class:`Codec` frames (E2E included) against cantools + E2E.
"""

from __future__ import annotations

import math
import random

import pytest

from firmware_sim.can_node.database import (
    E2E_SIGNALS,
    Codec,
    EncodeError,
    _Packer,
    frame_id_for,
    load_bench_db,
    load_drive_db,
)
from firmware_sim.can_node.e2e import protect

MESSAGES = [m for db in (load_drive_db(), load_bench_db()) for m in db.messages]


def _bounds(signal) -> tuple[float, float]:
    if signal.minimum is not None and signal.maximum is not None:
        return float(signal.minimum), float(signal.maximum)
    raw = (-(1 << (signal.length - 1)), (1 << (signal.length - 1)) - 1) if signal.is_signed else (
        0, (1 << signal.length) - 1)
    a, b = (signal.conversion.raw_to_scaled(r, decode_choices=False) for r in raw)
    return float(min(a, b)), float(max(a, b))


def _value_sets(message, rng: random.Random, n_random: int = 30) -> list[dict[str, float | int]]:
    def pick(signal, how: str) -> float | int:
        low, high = _bounds(signal)
        step = abs(signal.conversion.scale) if not signal.is_float else 0.0
        integer = not signal.is_float and float(signal.conversion.scale).is_integer() and \
            float(signal.conversion.offset).is_integer()
        value = {"min": low, "max": high, "zero": min(max(0.0, low), high), "in_low": min(low + step, high),
                 "in_high": max(high - step, low), "random": rng.uniform(low, high)}[how]
        return int(round(value)) if integer else value

    hows = ["min", "max", "zero", "in_low", "in_high"] + ["random"] * n_random
    return [{s.name: pick(s, how) for s in message.signals} for how in hows]


@pytest.mark.parametrize("message", MESSAGES, ids=lambda m: m.name)
def test_packer_encodes_and_decodes_as_cantools(message) -> None:
    packer = _Packer(message)
    rng = random.Random(message.frame_id)
    for values in _value_sets(message, rng):
        ref = message.encode(values, strict=True)
        assert packer.pack(values) == ref, values
        assert packer.unpack(ref) == message.decode(ref, decode_choices=False)
    for _ in range(200):
        data = rng.randbytes(message.length)
        want = message.decode(data, decode_choices=False)
        got = packer.unpack(data)
        assert got.keys() == want.keys()
        for key in want:
            assert got[key] == want[key] or (math.isnan(got[key]) and math.isnan(want[key])), key


@pytest.mark.parametrize("message", MESSAGES, ids=lambda m: m.name)
def test_codec_frames_match_cantools_plus_e2e(message) -> None:
    codec = Codec(3)
    rng = random.Random(~message.frame_id)
    protected = codec.is_protected(message.name)
    fid = frame_id_for(message.frame_id, 3)
    for counter, values in enumerate(_value_sets(message, rng, n_random=10)):
        given = {k: v for k, v in values.items() if not (protected and k in E2E_SIGNALS)}
        frame = codec.encode(message.name, **given)
        if protected:
            raw = message.encode({**given, "Crc": 0, "Counter": counter % 15}, strict=True)
            assert bytes(frame.data) == protect(fid & 0xFFFF, raw, counter % 15)
        else:
            assert bytes(frame.data) == message.encode(given, strict=True)
        assert frame.arbitration_id == fid and frame.is_extended_id == message.is_extended_frame
        assert codec.decode(frame, e2e=False).signals == message.decode(bytes(frame.data), decode_choices=False)


def test_saturated_encoding_clamps_to_the_dbc_range_and_still_refuses_bad_values() -> None:
    codec = Codec(1)
    speed = codec.message("TelemetrySpeed").get_signal_by_name("Speed")
    frame = codec.encode_saturated("TelemetrySpeed", Speed=1e9, SpeedRef=-1e9)
    decoded = codec.decode(frame, e2e=False).signals
    assert decoded["Speed"] == pytest.approx(speed.maximum, abs=abs(speed.conversion.scale))
    assert codec.decode(codec.encode_saturated("TelemetrySpeed", Speed=math.inf, SpeedRef=0.0),
                        e2e=False).signals["Speed"] == decoded["Speed"]  # infinity saturates too
    with pytest.raises(EncodeError):
        codec.encode_saturated("TelemetrySpeed", Speed=math.nan, SpeedRef=0.0)
    with pytest.raises(EncodeError):
        codec.encode("TelemetrySpeed", Speed=math.inf, SpeedRef=0.0)
    with pytest.raises(EncodeError):
        codec.encode("TelemetrySpeed", Speed=0.0)  # a missing signal
    with pytest.raises(EncodeError):
        codec.encode("SpeedSetpoint", SpeedRef=1500.0, AccelFeedForward=0)  # out of range
