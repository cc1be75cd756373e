"""32-bit totals of received frames per message and of refused frames per error class.

Every total wraps at 2**32 like a CAN controller's counter register; the DBC face reads them over CAN
(``DiagRequest``/``DiagResponse``), the CANopen face maps them onto manufacturer objects.
"""

from __future__ import annotations

from collections.abc import Iterable

COUNTER_MOD = 1 << 32

ERROR_CLASSES: tuple[str, ...] = (
    "crc",             # E2E CRC wrong
    "counter",         # E2E counter repeated, out of sequence or 15
    "length",          # DLC other than 8
    "range",           # a signal outside its [min, max] or not finite
    "unknown",         # a command number no database defines, at this node
    "format",          # CAN FD or remote (RTR) frame
    "overrun",         # the RX FIFO was full: the frame was dropped
    "sync",            # a lockstep SYNC that is not a whole number of slices
    "bench_disabled",  # a bench frame while the bench is switched off (--no-bench)
    "handler",         # a handler raised: the frame was dropped and the drive faulted
    "refused",         # a valid frame the core refused (e.g. a setpoint for a controller it cannot run)
)
"""Error classes, in the order of their diagnostic indices (0x0100 + position)."""

INFO_CLASSES: tuple[str, ...] = ("failsafe",)
"""Counted events that are not errors: ``failsafe`` = a safer-state Command applied despite its E2E counter."""


class Counters:
    """Totals (mod 2**32) per accepted message name and per error class."""

    def __init__(self, messages: Iterable[str] = ()) -> None:
        self.accepted: dict[str, int] = dict.fromkeys(messages, 0)
        self.errors: dict[str, int] = dict.fromkeys((*ERROR_CLASSES, *INFO_CLASSES), 0)

    def accept(self, message: str) -> None:
        """One frame of ``message`` was accepted and applied."""
        self.accepted[message] = (self.accepted.get(message, 0) + 1) % COUNTER_MOD

    def error(self, kind: str, n: int = 1) -> None:
        """``n`` frames refused for ``kind`` (one of :data:`ERROR_CLASSES` or :data:`INFO_CLASSES`)."""
        self.errors[kind] = (self.errors[kind] + n) % COUNTER_MOD

    @property
    def accepted_total(self) -> int:
        return sum(self.accepted.values()) % COUNTER_MOD
