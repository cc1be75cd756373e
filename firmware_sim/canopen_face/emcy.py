"""EMCY producer (CiA 301): the error register 0x1001, the pre-defined error field 0x1003, 0x603F.

Frame (COB-ID 0x080 + node id, 8 bytes): error code (u16 LE), error register (u8), then the
manufacturer part: the drive's fault code (u8) and the drive time of the event in ms (u32 LE),
as in the DBC face's ``Emergency``. Emergencies are sent in pre-operational and operational, no
closer together than the EMCY inhibit time 0x1015 (100 µs units; later ones wait in a queue).
"""

from __future__ import annotations

import struct
from collections import deque
from dataclasses import dataclass, field

HISTORY_DEPTH = 8
ERR_GENERIC, ERR_COMMUNICATION = 0x01, 0x10

# emergency codes of the CANopen face's own events (CiA 301 table)
EMCY_HEARTBEAT_LOST = 0x8130
EMCY_PDO_LENGTH = 0x8210
EMCY_RPDO_TIMEOUT = 0x8250
EMCY_SYNC_LENGTH = 0x8240
EMCY_SYNC_TIMEOUT = 0x8100  # "communication, generic": SYNC no longer received
EMCY_RX_OVERRUN = 0x8110


@dataclass
class EmcyProducer:
    """Error register and history; :meth:`raise_error` returns nothing, frames come from :meth:`due`."""

    node_id: int
    fault_register: int = 0
    comm_errors: set[int] = field(default_factory=set)
    history: list[int] = field(default_factory=list)
    last_code: int = 0
    _queue: deque[bytes] = field(default_factory=deque)
    _last_sent_us: int | None = None
    sent: int = 0

    @property
    def cob_id(self) -> int:
        return 0x80 + self.node_id

    @property
    def error_register(self) -> int:
        """0x1001: the core's fault bits, plus communication (and generic) while a communication error lasts."""
        reg = self.fault_register
        if self.comm_errors:
            reg |= ERR_GENERIC | ERR_COMMUNICATION
        return reg

    def fault(self, code: int, register: int, fault_code: int, time_us: int) -> None:
        """An emergency of the core (a fault latched, or code 0 = its reset)."""
        if code == 0:
            self.fault_register = 0
            self.comm_errors.clear()
        else:
            self.fault_register = register
        self._emit(code, fault_code, time_us)

    def communication(self, code: int, fault_code: int, time_us: int) -> None:
        """A communication error of the face (heartbeat lost, RPDO/SYNC timeout, PDO length ...)."""
        self.comm_errors.add(code)
        self._emit(code, fault_code, time_us)

    def recovered(self, code: int, fault_code: int, time_us: int) -> None:
        """A communication error is gone; with no error left, the "error reset" emergency (code 0)."""
        if code not in self.comm_errors:
            return
        self.comm_errors.discard(code)
        if not self.comm_errors and not self.fault_register:
            self._emit(0, fault_code, time_us)

    def _emit(self, code: int, fault_code: int, time_us: int) -> None:
        self.last_code = code
        if code:
            self.history.insert(0, code | (fault_code & 0xFFFF) << 16)
            del self.history[HISTORY_DEPTH:]
        self._queue.append(struct.pack("<HBBL", code, self.error_register, fault_code & 0xFF,
                                       (time_us // 1000) & 0xFFFFFFFF))

    def due(self, now_us: int, inhibit_us: int) -> list[bytes]:
        """Queued frames that may go out now."""
        out = []
        while self._queue:
            if self._last_sent_us is not None and inhibit_us and now_us - self._last_sent_us < inhibit_us:
                break
            out.append(self._queue.popleft())
            self._last_sent_us = now_us
            self.sent += 1
            if inhibit_us:
                break
        return out

    def clear_history(self) -> None:
        self.history.clear()

    def drop_queue(self) -> None:
        self._queue.clear()
