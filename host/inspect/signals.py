"""Vectorised decoding of one DBC signal from many 8-byte payloads (numpy), checked against cantools.

cantools decodes one frame at a time (~10 µs); the inspector needs a few signals of every telemetry
frame, so this extracts them from the ``(n, 8)`` byte matrix of a chunk at once. Integer and IEEE float
signals of either byte order within the first 8 bytes are supported; :func:`can_extract` says whether a
signal is one of them (multiplexed signals are not).
"""

from __future__ import annotations

import numpy as np
from cantools.database.can import Message as DbcMessage
from cantools.database.can import Signal

__all__ = ["can_extract", "extract_raw", "extract_signal"]


def _bit_offset(signal: Signal) -> int:
    """Shift of the signal's least significant bit in the 64-bit word of its byte order."""
    if signal.byte_order == "little_endian":
        return signal.start
    # cantools numbers Motorola start bits in "sawtooth" order: byte start // 8, bit start % 8 (MSB)
    msb = (7 - signal.start // 8) * 8 + signal.start % 8
    return msb - signal.length + 1


def can_extract(message: DbcMessage, signal: Signal) -> bool:
    """Whether :func:`extract_raw` handles ``signal`` (fits in 8 bytes, not multiplexed)."""
    if signal.multiplexer_ids or message.is_multiplexed():
        return False
    if signal.is_float and signal.length not in (32, 64):
        return False
    shift = _bit_offset(signal)
    return shift >= 0 and shift + signal.length <= 64


def extract_raw(data: np.ndarray, signal: Signal) -> np.ndarray:
    """Raw values (int64, or float64 for float signals) of ``signal`` in each row of ``data`` ((n, 8) uint8)."""
    data = np.ascontiguousarray(data, dtype=np.uint8)
    word = data.view("<u8" if signal.byte_order == "little_endian" else ">u8").reshape(-1)
    shift = _bit_offset(signal)
    length = signal.length
    mask = np.uint64((1 << length) - 1) if length < 64 else np.uint64(0xFFFFFFFFFFFFFFFF)
    bits = (word >> np.uint64(shift)) & mask
    if signal.is_float:
        if length == 32:
            with np.errstate(invalid="ignore"):  # signalling NaNs widen quietly
                return bits.astype(np.uint32).view(np.float32).astype(np.float64)
        return bits.view(np.float64).copy()
    if signal.is_signed:
        values = bits.astype(np.int64) if length < 64 else bits.view(np.int64).copy()
        if length < 64:
            sign = np.int64(1) << np.int64(length - 1)
            values = (values ^ sign) - sign
        return values
    return bits.astype(np.int64) if length < 64 else bits.astype(np.float64)


def extract_signal(data: np.ndarray, signal: Signal) -> np.ndarray:
    """Physical values (float64): raw · scale + offset, as cantools ``decode(..., scaling=True)``."""
    raw = extract_raw(data, signal).astype(np.float64)
    return raw * float(signal.conversion.scale) + float(signal.conversion.offset)
