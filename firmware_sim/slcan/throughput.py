"""What a serial SLCAN line can carry, and what a stream of frames needs of it.

Every frame costs its SLCAN line (``t`` + 3 id + DLC + 2 per data byte + CR = 22 characters for an 8-byte
standard frame, 27 extended, 4 more with time stamps), each character 10 bits on an 8N1 UART.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import can

from firmware_sim.slcan.protocol import line_length

UART_BITS_PER_CHAR = 10
"""8N1: start bit, 8 data bits, stop bit."""


def line_capacity_frames_per_s(baud: int, chars_per_line: float) -> float:
    """Frames per second a UART at ``baud`` carries when each frame's line has ``chars_per_line`` characters."""
    if baud <= 0 or chars_per_line <= 0:
        raise ValueError("baud and characters per line must be > 0")
    return baud / UART_BITS_PER_CHAR / chars_per_line


@dataclass(frozen=True, slots=True)
class SerialDemand:
    """A frame stream as the adapter → host serial line sees it."""

    frames_per_s: float
    chars_per_s: float

    @property
    def baud(self) -> float:
        """The UART rate the stream needs at 100 % line use (8N1)."""
        return self.chars_per_s * UART_BITS_PER_CHAR

    @property
    def chars_per_frame(self) -> float:
        return self.chars_per_s / self.frames_per_s if self.frames_per_s else 0.0

    def fits(self, baud: int, headroom: float = 0.8) -> bool:
        """Whether a line at ``baud`` carries the stream using at most ``headroom`` of it."""
        return self.baud <= headroom * baud


def serial_demand(frames: Iterable[can.Message], seconds: float, timestamps: bool = False) -> SerialDemand:
    """Frames per second and characters per second of ``frames`` sent over ``seconds``."""
    if seconds <= 0:
        raise ValueError("seconds must be > 0")
    n = chars = 0
    for m in frames:
        n += 1
        chars += line_length(m, timestamps)
    return SerialDemand(n / seconds, chars / seconds)
