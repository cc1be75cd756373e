"""AUTOSAR E2E Profile 1 protection (CRC-8 SAE J1850 + 4-bit counter) for 8-byte CAN payloads.

Layout (profile variant 1A, Data ID mode BOTH): the CRC is byte 0, the counter is the low nibble of
byte 1, the CRC covers the Data ID's low byte, its high byte, then payload bytes 1..7. The Data ID is
never sent; this project uses the CAN frame id including the node (``node_id << 5 | cmd``), so a frame
replayed at another node's id or under another command fails the CRC.

Sources: ``openAUTOSAR/classic-platform:safety_security/SafeLib/E2E/src/E2E_P01.c`` (AR 4.3,
SWS_E2E_00082/00083/00075/00076) and the AUTOSAR SWS CRC known answers. Everything here is pure:
:class:`E2EChecker` keeps its state in the instance, nothing is module-global.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from enum import IntEnum

from firmware_sim.errors import ConfigError

__all__ = [
    "COUNTER_MAX",
    "E2EChecker",
    "E2EGenericStatus",
    "E2EReceiver",
    "E2EStatus",
    "crc8_h2f",
    "crc8_j1850",
    "e2e_p01_crc",
    "generic_status",
    "next_counter",
    "protect",
    "read_counter",
]

COUNTER_MAX = 14
"""Largest Profile 1 counter; 0xF is never sent and marks an invalid counter (SWS_E2E_00075)."""


def _make_table(poly: int) -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ poly) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table.append(crc)
    return tuple(table)


_TABLE_1D = _make_table(0x1D)  # starts 0x00, 0x1D, 0x3A, 0x27 like Crc_8_Tab
_TABLE_2F = _make_table(0x2F)  # starts 0x00, 0x2F, 0x5E, 0x71 like Crc_8_8H2FTab


def _crc8(table: tuple[int, ...], data: bytes, start: int, xor_out: int) -> int:
    crc = start & 0xFF
    for byte in data:
        crc = table[crc ^ byte]
    return crc ^ (xor_out & 0xFF)


def crc8_j1850(data: bytes, start: int = 0x00, xor_out: int = 0x00) -> int:
    """CRC-8 SAE J1850 (polynomial 0x1D, not reflected).

    :param data: bytes to cover.
    :param start: initial register value; 0x00 for E2E Profile 1 (SWS_E2E_00083), 0xFF for the
        AUTOSAR CRC library's ``Crc_CalculateCRC8`` and the catalogue's CRC-8/SAE-J1850.
    :param xor_out: value XORed onto the result; pairs with ``start`` (0x00 or 0xFF).
    :returns: the CRC, 0..255. ``crc8_j1850(b"123456789", 0xFF, 0xFF) == 0x4B``.
    """
    return _crc8(_TABLE_1D, data, start, xor_out)


def crc8_h2f(data: bytes, start: int = 0xFF, xor_out: int = 0xFF) -> int:
    """CRC-8H2F (polynomial 0x2F, AUTOSAR ``Crc_CalculateCRC8H2F``, used by E2E Profile 2).

    ``crc8_h2f(b"123456789") == 0xDF``. Provided for cross-checks; the drive uses Profile 1.
    """
    return _crc8(_TABLE_2F, data, start, xor_out)


def e2e_p01_crc(data_id: int, payload: bytes) -> int:
    """Profile 1 CRC (Data ID mode BOTH, CRC in byte 0) of ``payload``.

    Covers the Data ID's low byte, then its high byte, then ``payload[1:]``, with start 0x00 and
    XOR 0x00. Byte 0 (where the CRC goes) is ignored, so the result does not depend on it.

    :param data_id: 16-bit Data ID (here: the CAN frame id).
    :param payload: the whole payload including byte 0.
    :raises ConfigError: if ``data_id`` is outside 0..0xFFFF or the payload is shorter than 2 bytes.
    """
    if not 0 <= data_id <= 0xFFFF:
        raise ConfigError(f"E2E Data ID must be 0..0xFFFF, got {data_id:#x}")
    if len(payload) < 2:
        raise ConfigError(f"E2E Profile 1 payload needs at least 2 bytes (CRC, counter), got {len(payload)}")
    crc = _data_id_crc(data_id)
    table = _TABLE_1D
    for byte in payload[1:]:
        crc = table[crc ^ byte]
    return crc


@functools.lru_cache(maxsize=4096)
def _data_id_crc(data_id: int) -> int:
    """CRC register after the Data ID's low and high byte (start 0x00): the same for every frame of an id."""
    return _crc8(_TABLE_1D, bytes((data_id & 0xFF, data_id >> 8)), 0x00, 0x00)


def read_counter(payload: bytes) -> int:
    """The Profile 1 counter: low nibble of byte 1 (0..15; 15 is invalid)."""
    return payload[1] & 0x0F


def next_counter(counter: int) -> int:
    """The counter after ``counter``: 0, 1, ..., 14, 0, ... (15 is skipped)."""
    return (counter + 1) % (COUNTER_MAX + 1)


def protect(data_id: int, payload: bytes | bytearray, counter: int) -> bytes:
    """Write ``counter`` into the low nibble of byte 1 and the Profile 1 CRC into byte 0.

    The high nibble of byte 1 and bytes 2.. are kept as given. The sender owns the counter: start at 0
    and advance with :func:`next_counter` after every frame (SWS_E2E_00075).

    :param data_id: 16-bit Data ID (the CAN frame id).
    :param payload: the payload to protect; not modified.
    :param counter: 0..14.
    :returns: the protected payload, same length.
    :raises ConfigError: for a counter outside 0..14 or a bad Data ID/payload.

    >>> protect(0x1234, bytes.fromhex("0000112233445566"), 1).hex(" ")
    'c0 01 11 22 33 44 55 66'
    """
    if isinstance(counter, bool) or not isinstance(counter, int) or not 0 <= counter <= COUNTER_MAX:
        raise ConfigError(f"E2E Profile 1 counter must be 0..{COUNTER_MAX}, got {counter!r}")
    out = bytearray(payload)
    if len(out) < 2:
        raise ConfigError(f"E2E Profile 1 payload needs at least 2 bytes (CRC, counter), got {len(out)}")
    out[1] = (out[1] & 0xF0) | counter
    out[0] = e2e_p01_crc(data_id, out)
    return bytes(out)


class E2EStatus(IntEnum):
    """``E2E_P01CheckStatusType`` with its AUTOSAR codes, plus the input error of ``E2E_P01Check``."""

    OK = 0x00
    NONEWDATA = 0x01
    WRONGCRC = 0x02
    SYNC = 0x03
    INITIAL = 0x04
    REPEATED = 0x08
    OKSOMELOST = 0x20
    WRONGSEQUENCE = 0x40
    INPUTERR_WRONG = 0x17
    """Counter 0xF received. Not a P01 status: AUTOSAR returns ``E2E_E_INPUTERR_WRONG`` (0x17) from
    ``E2E_P01Check`` and leaves ``Status`` unchanged; folded in here so callers switch on one value."""


class E2EGenericStatus(IntEnum):
    """``E2E_PCheckStatusType``: the profile-independent status fed to the E2E state machine."""

    P_OK = 0x00
    P_REPEATED = 0x01
    P_WRONGSEQUENCE = 0x02
    P_ERROR = 0x03
    P_NOTAVAILABLE = 0x04
    P_NONEWDATA = 0x05


_GENERIC = {
    E2EStatus.OK: E2EGenericStatus.P_OK,
    E2EStatus.OKSOMELOST: E2EGenericStatus.P_OK,
    E2EStatus.SYNC: E2EGenericStatus.P_OK,
    E2EStatus.REPEATED: E2EGenericStatus.P_REPEATED,
    E2EStatus.NONEWDATA: E2EGenericStatus.P_NONEWDATA,
    E2EStatus.WRONGSEQUENCE: E2EGenericStatus.P_WRONGSEQUENCE,
    E2EStatus.INITIAL: E2EGenericStatus.P_WRONGSEQUENCE,
}


def generic_status(status: E2EStatus) -> E2EGenericStatus:
    """``E2E_P01MapStatusToSM`` with ProfileBehavior TRUE (AR >= 4.2.2).

    INITIAL maps to P_WRONGSEQUENCE: a state machine does not trust the first frame on its own.
    WRONGCRC and INPUTERR_WRONG map to P_ERROR.
    """
    return _GENERIC.get(status, E2EGenericStatus.P_ERROR)


@dataclass(slots=True)
class E2EChecker:
    """Receiver side of Profile 1 for one Data ID: ``E2E_P01Check`` with its state.

    Parameters
    ----------
    data_id : int
        Data ID the sender used (the CAN frame id with node).
    max_delta_counter : int
        AUTOSAR ``MaxDeltaCounterInit``, 1..14. As in ``E2E_P01Check``, the allowed counter jump grows
        by one on every call and is reset to this value by each accepted frame, so on the call right
        after a good frame a jump of up to ``max_delta_counter + 1`` passes as OKSOMELOST (the SWS's
        example: last counter 1, MaxDeltaCounterInit 1, then 2 and 3 are accepted, 4 is not).
    max_no_new_or_repeated_data : int
        ``MaxNoNewOrRepeatedData``, 0..14: more NONEWDATA/REPEATED calls than this in a row make the
        next good frame SYNC. 14 (the default) never does, because the count saturates at 14.
    sync_counter_init : int
        ``SyncCounterInit``: frames reported SYNC after a resynchronisation; 0 disables SYNC.

    Attributes ``status``, ``last_valid_counter`` and ``lost_data`` mirror ``E2E_P01CheckStateType``.
    """

    data_id: int
    max_delta_counter: int = 1
    max_no_new_or_repeated_data: int = 14
    sync_counter_init: int = 0
    status: E2EStatus = field(default=E2EStatus.NONEWDATA, init=False)
    last_valid_counter: int = field(default=0, init=False)
    lost_data: int = field(default=0, init=False)
    _max_delta: int = field(default=0, init=False, repr=False)
    _wait_for_first: bool = field(default=True, init=False, repr=False)
    _sync_counter: int = field(default=0, init=False, repr=False)
    _no_new_or_repeated: int = field(default=0, init=False, repr=False)

    def __post_init__(self) -> None:
        if not 0 <= self.data_id <= 0xFFFF:
            raise ConfigError(f"E2E Data ID must be 0..0xFFFF, got {self.data_id:#x}")
        for name, low in (("max_delta_counter", 1), ("max_no_new_or_repeated_data", 0),
                          ("sync_counter_init", 0)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= COUNTER_MAX:
                raise ConfigError(f"E2E checker {name} must be {low}..{COUNTER_MAX}, got {value!r}")

    def reset(self) -> None:
        """``E2E_P01CheckInit``: forget the sequence; the next good frame is INITIAL again."""
        self.status = E2EStatus.NONEWDATA
        self.last_valid_counter = 0
        self.lost_data = 0
        self._max_delta = 0
        self._wait_for_first = True
        self._sync_counter = 0
        self._no_new_or_repeated = 0

    def check(self, payload: bytes | None) -> E2EStatus:
        """Check one reception; ``None`` means no new frame arrived this cycle (NONEWDATA).

        :returns: the new status (also kept in ``self.status``). Only OK, OKSOMELOST, INITIAL and
            SYNC carry data that may be used.
        """
        if self._max_delta < COUNTER_MAX:
            self._max_delta += 1
        if payload is None:
            if self._no_new_or_repeated < COUNTER_MAX:
                self._no_new_or_repeated += 1
            self.status = E2EStatus.NONEWDATA
            return self.status
        counter = read_counter(payload)
        if counter > COUNTER_MAX:
            return E2EStatus.INPUTERR_WRONG  # state.Status is left unchanged, as in E2E_P01Check
        if payload[0] != e2e_p01_crc(self.data_id, payload):
            self.status = E2EStatus.WRONGCRC
            return self.status
        if self._wait_for_first:
            self._wait_for_first = False
            self._max_delta = self.max_delta_counter
            self.last_valid_counter = counter
            self.status = E2EStatus.INITIAL
            return self.status
        delta = (counter - self.last_valid_counter) % (COUNTER_MAX + 1)
        if delta == 0:
            if self._no_new_or_repeated < COUNTER_MAX:
                self._no_new_or_repeated += 1
            self.status = E2EStatus.REPEATED
        elif delta <= self._max_delta:
            self._max_delta = self.max_delta_counter
            self.last_valid_counter = counter
            self.lost_data = delta - 1
            if self._no_new_or_repeated <= self.max_no_new_or_repeated_data:
                self._no_new_or_repeated = 0
                if self._sync_counter > 0:
                    self._sync_counter -= 1
                    self.status = E2EStatus.SYNC
                else:
                    self.status = E2EStatus.OK if delta == 1 else E2EStatus.OKSOMELOST
            else:
                self._no_new_or_repeated = 0
                self._sync_counter = self.sync_counter_init
                self.status = E2EStatus.SYNC
        else:
            self._no_new_or_repeated = 0
            self._sync_counter = self.sync_counter_init
            if self._sync_counter > 0:
                self._max_delta = self.max_delta_counter
                self.last_valid_counter = counter
            self.status = E2EStatus.WRONGSEQUENCE
        return self.status


@dataclass(slots=True)
class E2EReceiver:
    """The drive's Profile 1 receiver for one Data ID: counter rules that resynchronise at once.

    :class:`E2EChecker` is ``E2E_P01Check`` as AUTOSAR specifies it: it is meant to be called once per
    *expected* reception cycle and widens its counter window by one per call, so a receiver that calls
    it per *received* frame needs up to 12 frames to accept a sender again after a gap. The drive's
    senders are event-driven (a Command on change, at least every 50 ms), so the drive judges each frame
    against the last frame it took (``last``) and the last frame it rejected as out of sequence
    (``candidate``). Deltas are modulo 15 (counters 0..14); MaxDeltaCounter is ``max_delta_counter``.

    Checked in this order (the first row that matches):

    ==========================================  ==============  ========  ===============================
    counter                                     status          accepted  afterwards
    ==========================================  ==============  ========  ===============================
    15                                          INPUTERR_WRONG  no        unchanged (status too)
    (CRC wrong)                                 WRONGCRC        no        unchanged
    first frame after power-up                  INITIAL         yes       last = counter
    last + 1                                    OK              yes       last = counter, no candidate
    last + 2 .. last + MaxDeltaCounter          OKSOMELOST      yes       last = counter, lost = Δ − 1
    candidate + 1 .. candidate + MaxDelta       SYNC            yes       last = counter, no candidate
    last + 0                                    REPEATED        no        unchanged
    anything else                               WRONGSEQUENCE   no        candidate = counter
    ==========================================  ==============  ========  ===============================

    So after a gap of any length, or a sender that restarts its counter at 0, at most one frame is
    rejected (it becomes the candidate, the next one is in sequence with it); a single stray frame
    from another sender costs the real sender nothing (its next frame is still in sequence with
    ``last``).

    Parameters
    ----------
    data_id : int
        16-bit Data ID (the frame id, or its low 16 bits for 29-bit bench ids).
    max_delta_counter : int
        MaxDeltaCounter, 1..14: the largest accepted counter step (1 accepts no loss).
    """

    data_id: int
    max_delta_counter: int = 2
    status: E2EStatus = field(default=E2EStatus.NONEWDATA, init=False)
    last_valid_counter: int = field(default=0, init=False)
    lost_data: int = field(default=0, init=False)
    candidate: int | None = field(default=None, init=False)
    _first: bool = field(default=True, init=False, repr=False)

    def __post_init__(self) -> None:
        if not 0 <= self.data_id <= 0xFFFF:
            raise ConfigError(f"E2E Data ID must be 0..0xFFFF, got {self.data_id:#x}")
        value = self.max_delta_counter
        if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= COUNTER_MAX:
            raise ConfigError(f"E2E receiver max_delta_counter must be 1..{COUNTER_MAX}, got {value!r}")

    def reset(self) -> None:
        """Forget the sequence: the next good frame is INITIAL."""
        self.status = E2EStatus.NONEWDATA
        self.last_valid_counter = 0
        self.lost_data = 0
        self.candidate = None
        self._first = True

    def _delta(self, counter: int, reference: int) -> int:
        return (counter - reference) % (COUNTER_MAX + 1)

    def check(self, payload: bytes) -> E2EStatus:
        """Judge one received payload; returns (and keeps) its status."""
        counter = read_counter(payload)
        if counter > COUNTER_MAX:
            return E2EStatus.INPUTERR_WRONG
        if payload[0] != e2e_p01_crc(self.data_id, payload):
            self.status = E2EStatus.WRONGCRC
            return self.status
        if self._first:
            self._first = False
            self._take(counter, 0)
            self.status = E2EStatus.INITIAL
            return self.status
        delta = self._delta(counter, self.last_valid_counter)
        if 1 <= delta <= self.max_delta_counter:
            self._take(counter, delta - 1)
            self.status = E2EStatus.OK if delta == 1 else E2EStatus.OKSOMELOST
        elif self.candidate is not None and 1 <= self._delta(counter, self.candidate) <= self.max_delta_counter:
            self._take(counter, 0)
            self.status = E2EStatus.SYNC
        elif delta == 0:
            self.status = E2EStatus.REPEATED
        else:
            self.candidate = counter
            self.status = E2EStatus.WRONGSEQUENCE
        return self.status

    def _take(self, counter: int, lost: int) -> None:
        self.last_valid_counter = counter
        self.lost_data = lost
        self.candidate = None
