"""The Lawicel SLCAN (CANUSB / CAN232 ASCII) protocol of a USB-CAN adapter, as a pure state machine.

:class:`SlcanEngine` is the adapter's firmware: bytes from the serial line go in (:meth:`SlcanEngine.feed`),
replies for the serial line and frames for the CAN bus come out; a frame from the CAN bus goes in
(:meth:`SlcanEngine.deliver`) and the line the adapter sends for it comes out. Nothing here touches a
file descriptor, a thread or a clock other than the injected one, so every reply is unit-testable.

Command set (each line ends in CR, 0x0D; OK is CR, an error is BEL, 0x07):

===============  ===========================================  ============================
line             meaning                                      reply
===============  ===========================================  ============================
``Sn``           bit rate n = 0..8 (10k 20k 50k 100k 125k     CR; BEL if open or n > 8
                 250k 500k 800k 1M)
``sxxyy``        custom BTR0/BTR1 timing                      BEL (not supported)
``O``            open the channel (normal)                    CR; BEL if already open
``L``            open the channel listen-only                 CR; BEL if already open
``C``            close the channel                            CR; BEL if not open
``tiiildd..``    send a standard data frame                   ``z`` CR; BEL if not open in
                                                              normal mode or malformed
``Tiiiiiiiildd`` send an extended data frame                  ``Z`` CR (as ``t``)
``riiil``        send a standard remote request               ``z`` CR (as ``t``)
``Riiiiiiiil``   send an extended remote request              ``Z`` CR (as ``t``)
``F``            status flags, cleared by reading             ``Fxx`` CR; BEL if not open
``V``            hardware and software version                ``Vhhss`` CR
``v``            firmware version (detailed)                  ``vmami`` CR
``N``            serial number                                ``Nxxxx`` CR
``Zn``           time stamps off (0) / on (1)                 CR; BEL if open or n > 1
(empty)          no-op (clients send CRs to flush the line)   CR
anything else    unknown command                              BEL
===============  ===========================================  ============================

Frames from the bus are sent to the serial line, only while the channel is open, as the same
``t``/``T``/``r``/``R`` lines, with 4 hex digits of milliseconds (0..59999, wrapping) appended when time
stamps are on. The bus has a bit rate of its own: with the adapter set to another one the channel opens
(as real hardware does) but no frame passes either way and ``F`` reports bus errors.

Bad input never stops the engine: a byte that is not printable ASCII, a line longer than
:data:`MAX_LINE` characters, or a malformed command gets one BEL at its CR and a counter; the next line
is parsed afresh. :meth:`SlcanEngine.hang_up` drops a partial line when the client closes the port.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, fields

import can

__all__ = [
    "BEL",
    "BITRATES",
    "CR",
    "MAX_LINE",
    "SlcanCounters",
    "SlcanEngine",
    "StatusFlag",
    "encode_frame",
    "line_length",
]

CR = b"\r"
BEL = b"\a"

BITRATES: dict[int, int] = {0: 10_000, 1: 20_000, 2: 50_000, 3: 100_000, 4: 125_000, 5: 250_000,
                            6: 500_000, 7: 800_000, 8: 1_000_000}
"""``Sn`` command digit → bit rate (bit/s), as the Lawicel command set defines them."""

MAX_LINE = 32
"""Longest accepted line without its CR (the longest valid one, ``T`` + 8 + 1 + 16, has 26 characters)."""

_HEX = frozenset(b"0123456789ABCDEFabcdef")
_TIMESTAMP_WRAP_MS = 60_000


class StatusFlag:
    """Bits of the ``F`` reply (the SJA1000 status the Lawicel adapters report)."""

    RX_FIFO_FULL = 0x01
    TX_FIFO_FULL = 0x02
    ERROR_WARNING = 0x04
    DATA_OVERRUN = 0x08
    ERROR_PASSIVE = 0x20
    ARBITRATION_LOST = 0x40
    BUS_ERROR = 0x80


@dataclass
class SlcanCounters:
    """What the adapter has seen since power-up (all counts)."""

    lines: int = 0
    """Complete lines received (CR-terminated), good or bad."""
    frames_to_bus: int = 0
    """t/T/r/R frames put on the CAN bus."""
    frames_to_host: int = 0
    """Frames from the CAN bus sent to the serial line."""
    remote_to_bus: int = 0
    """Of ``frames_to_bus``, remote requests (r/R)."""
    refused: int = 0
    """Well-formed commands refused in the present state (BEL): ``O`` when open, ``t`` when closed ..."""
    unsupported: int = 0
    """Well-formed commands the adapter does not implement (BEL): ``s``, ``P``, ``A``, ``X`` ..."""
    malformed: int = 0
    """Lines that are no valid command (BEL): wrong length, bad hex, id or DLC out of range."""
    non_ascii: int = 0
    """Lines that held a byte other than printable ASCII (BEL)."""
    overlong: int = 0
    """Lines longer than MAX_LINE characters (BEL once, at their CR)."""
    cut_lines: int = 0
    """Partial lines dropped because the client closed the port in the middle of them."""
    dropped_closed: int = 0
    """Bus frames not sent to the serial line because the channel was closed."""
    dropped_bitrate: int = 0
    """Frames that could not pass because the adapter's bit rate differs from the bus's."""
    overruns: int = 0
    """Bus frames lost because the serial line could not take them (the adapter's RX FIFO overflowed)."""

    @property
    def bad_input(self) -> int:
        """Lines answered with BEL because they were not valid input (malformed, non-ASCII, overlong)."""
        return self.malformed + self.non_ascii + self.overlong

    def as_dict(self) -> dict[str, int]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


def line_length(msg: can.Message, timestamps: bool = False) -> int:
    """Characters (with CR) of the serial line that carries ``msg``: what the line rate is spent on."""
    n = (10 if msg.is_extended_id else 5) + (0 if msg.is_remote_frame else 2 * msg.dlc) + 1
    return n + (4 if timestamps else 0)


def encode_frame(msg: can.Message, timestamp_ms: int | None = None) -> bytes:
    """The SLCAN line (with CR) for a classic CAN frame, e.g. ``t12320102\\r``.

    :param timestamp_ms: appended as 4 hex digits (0..59999) when given.
    """
    if msg.is_extended_id:
        head = f"{'R' if msg.is_remote_frame else 'T'}{msg.arbitration_id:08X}{msg.dlc:d}"
    else:
        head = f"{'r' if msg.is_remote_frame else 't'}{msg.arbitration_id:03X}{msg.dlc:d}"
    body = "" if msg.is_remote_frame else bytes(msg.data[: msg.dlc]).hex().upper()
    stamp = "" if timestamp_ms is None else f"{timestamp_ms % _TIMESTAMP_WRAP_MS:04X}"
    return (head + body + stamp).encode("ascii") + CR


class _MalformedLineError(Exception):
    """A line that is not a valid command (answered with BEL, counted as malformed)."""


def _hex(text: bytes) -> int:
    if not text or not _HEX.issuperset(text):
        raise _MalformedLineError
    return int(text, 16)


def _parse_frame(line: bytes) -> can.Message:
    """A t/T/r/R line (without CR) → the frame it sends; _MalformedLineError if it is not exactly valid."""
    kind = chr(line[0])
    extended = kind in "TR"
    remote = kind in "rR"
    id_len = 8 if extended else 3
    if len(line) < 1 + id_len + 1:
        raise _MalformedLineError
    can_id = _hex(line[1: 1 + id_len])
    if can_id > (0x1FFFFFFF if extended else 0x7FF):
        raise _MalformedLineError
    dlc_char = line[1 + id_len: 2 + id_len]
    if len(dlc_char) != 1 or dlc_char not in b"012345678":
        raise _MalformedLineError
    dlc = int(dlc_char)
    payload = line[2 + id_len:]
    if remote:
        if payload:
            raise _MalformedLineError
        data = b""
    else:
        if len(payload) != 2 * dlc or (dlc and not _HEX.issuperset(payload)):
            raise _MalformedLineError
        data = bytes.fromhex(payload.decode("ascii"))
    return can.Message(arbitration_id=can_id, is_extended_id=extended, is_remote_frame=remote, dlc=dlc,
                       data=data)


class SlcanEngine:
    """A Lawicel SLCAN adapter's firmware: serial bytes ↔ replies, CAN frames.

    Parameters
    ----------
    bus_bitrate : int or None
        Bit rate of the CAN bus behind the adapter (bit/s); frames pass only while the adapter is set to
        it. None: any bit rate passes. The adapter powers up set to it (as an adapter that kept its last
        setting), so ``O`` alone works.
    serial_number : str
        Four alphanumeric characters, the ``N`` reply.
    hardware_version, software_version : int
        0..99, the ``V`` reply ``Vhhss`` (decimal digits: python-can's ``get_version`` reads them so).
    clock : callable
        Seconds, monotonic; the time stamps (``Z1``) count its milliseconds.
    """

    def __init__(self, bus_bitrate: int | None = 1_000_000, serial_number: str = "PMSM",
                 hardware_version: int = 1, software_version: int = 1,
                 clock: Callable[[], float] = time.monotonic) -> None:
        if bus_bitrate is not None and bus_bitrate not in BITRATES.values():
            raise ValueError(f"bus bit rate must be one of {sorted(BITRATES.values())} bit/s, got {bus_bitrate}")
        if len(serial_number) != 4 or not serial_number.isalnum() or not serial_number.isascii():
            raise ValueError(f"serial number must be 4 alphanumeric ASCII characters, got {serial_number!r}")
        if not (0 <= hardware_version <= 99 and 0 <= software_version <= 99):
            raise ValueError("versions must be 0..99")
        self.bus_bitrate = bus_bitrate
        self.serial_number = serial_number
        self.version = f"{hardware_version:02d}{software_version:02d}"
        self._clock = clock
        self.bitrate: int = bus_bitrate or BITRATES[8]
        """The adapter's bit rate setting (bit/s)."""
        self.is_open = False
        self.listen_only = False
        self.timestamps = False
        self.flags = 0
        """Latched ``F`` status bits (:class:`StatusFlag`); reading them with ``F`` clears them."""
        self.counters = SlcanCounters()
        self._line = bytearray()
        self._bad: str | None = None  # why the line being received is already bad ("non_ascii", "overlong")
        self._at_line_start = True

    # --- serial side ------------------------------------------------------------------------------
    def feed(self, data: bytes) -> tuple[bytes, list[can.Message]]:
        """Bytes from the serial line → (bytes to answer on it, frames to send on the bus), in order."""
        replies = bytearray()
        frames: list[can.Message] = []
        for byte in data:
            if byte == 0x0D:
                reply, frame = self._end_line()
                replies += reply
                if frame is not None:
                    frames.append(frame)
            elif byte == 0x0A and self._at_line_start:
                continue  # the LF of a CR LF pair a terminal sends
            else:
                self._at_line_start = False
                if self._bad is not None:
                    continue
                if not 0x20 <= byte <= 0x7E:
                    self._bad = "non_ascii"
                elif len(self._line) >= MAX_LINE:
                    self._bad = "overlong"
                else:
                    self._line.append(byte)
        return bytes(replies), frames

    @property
    def line_pending(self) -> bool:
        """Whether part of a line (no CR yet) has been received."""
        return bool(self._line) or self._bad is not None

    def hang_up(self) -> None:
        """The client closed (or a new client opened) the port: an unfinished line is dropped, not joined."""
        if self._line or self._bad is not None:
            self.counters.cut_lines += 1
        self._line.clear()
        self._bad = None
        self._at_line_start = True

    def _end_line(self) -> tuple[bytes, can.Message | None]:
        line, bad = bytes(self._line), self._bad
        self._line.clear()
        self._bad = None
        self._at_line_start = True
        self.counters.lines += 1
        if bad is not None:
            setattr(self.counters, bad, getattr(self.counters, bad) + 1)
            return BEL, None
        try:
            return self._command(line)
        except _MalformedLineError:
            self.counters.malformed += 1
            return BEL, None

    def _refuse(self) -> tuple[bytes, None]:
        self.counters.refused += 1
        return BEL, None

    def _command(self, line: bytes) -> tuple[bytes, can.Message | None]:
        if not line:
            return CR, None
        cmd, arg = chr(line[0]), line[1:]
        if cmd in "tTrR":
            frame = _parse_frame(line)
            if not self.is_open or self.listen_only:
                return self._refuse()
            ack = b"Z\r" if cmd in "TR" else b"z\r"
            if not self._bitrate_matches():
                self.counters.dropped_bitrate += 1
                self.flags |= StatusFlag.BUS_ERROR | StatusFlag.ERROR_PASSIVE
                return ack, None  # queued by the adapter, never acknowledged on the bus
            self.counters.frames_to_bus += 1
            self.counters.remote_to_bus += frame.is_remote_frame
            return ack, frame
        if cmd == "S":
            if len(arg) != 1 or arg not in b"012345678":
                raise _MalformedLineError
            if self.is_open:
                return self._refuse()
            self.bitrate = BITRATES[int(arg)]
            return CR, None
        if cmd == "s":
            if len(arg) != 4 or not _HEX.issuperset(arg):
                raise _MalformedLineError
            self.counters.unsupported += 1
            return BEL, None
        if cmd in "OL":
            if arg:
                raise _MalformedLineError
            if self.is_open:
                return self._refuse()
            self.is_open, self.listen_only = True, cmd == "L"
            return CR, None
        if cmd == "C":
            if arg:
                raise _MalformedLineError
            if not self.is_open:
                return self._refuse()
            self.is_open = self.listen_only = False
            return CR, None
        if cmd == "F":
            if arg:
                raise _MalformedLineError
            if not self.is_open:
                return self._refuse()
            flags, self.flags = self.flags, 0
            return f"F{flags:02X}\r".encode("ascii"), None
        if cmd in "Vv":
            if arg:
                raise _MalformedLineError
            return f"{cmd}{self.version}\r".encode("ascii"), None
        if cmd == "N":
            if arg:
                raise _MalformedLineError
            return f"N{self.serial_number}\r".encode("ascii"), None
        if cmd == "Z":
            if len(arg) != 1 or arg not in b"01":
                raise _MalformedLineError
            if self.is_open:
                return self._refuse()
            self.timestamps = arg == b"1"
            return CR, None
        if cmd in "PAXWMmUQ":
            # poll (P, A), auto-poll (X), filters (W, M, m), UART rate (U), auto start-up (Q): this adapter
            # always auto-polls and passes every frame; it has no settings for the others
            self.counters.unsupported += 1
            return BEL, None
        raise _MalformedLineError

    # --- bus side ---------------------------------------------------------------------------------
    def _bitrate_matches(self) -> bool:
        return self.bus_bitrate is None or self.bitrate == self.bus_bitrate

    def deliver(self, msg: can.Message) -> bytes | None:
        """A frame seen on the bus → the line to send on the serial line, or None if it does not go out.

        Error frames and CAN FD frames are not sent (a classic Lawicel adapter has no line for them).
        """
        if msg.is_error_frame or msg.is_fd:
            return None
        if not self.is_open:
            self.counters.dropped_closed += 1
            return None
        if not self._bitrate_matches():
            self.counters.dropped_bitrate += 1
            self.flags |= StatusFlag.BUS_ERROR
            return None
        self.counters.frames_to_host += 1
        stamp = int(self._clock() * 1000) % _TIMESTAMP_WRAP_MS if self.timestamps else None
        return encode_frame(msg, stamp)

    def overrun(self) -> None:
        """The serial line could not take a delivered frame: it is lost (``F`` reports it)."""
        self.counters.frames_to_host -= 1
        self.counters.overruns += 1
        self.flags |= StatusFlag.RX_FIFO_FULL | StatusFlag.DATA_OVERRUN
