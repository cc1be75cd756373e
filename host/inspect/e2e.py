"""E2E supervision of a log: per protected message, CRC errors, repeated counters and counter gaps.

A message is protected when its DBC message has ``Crc`` and ``Counter`` signals. The counter runs
0..max (the ``Counter`` signal's maximum in the DBC: 14 for AUTOSAR Profile 1, where 15 is invalid) and
wraps to 0. For consecutive frames of one identifier, ``delta = (counter − previous) mod (max + 1)``:

- ``delta == 0``: a **repeated** counter (the same frame sent twice, or a stuck sender);
- ``delta > 1``: a **gap**, ``delta − 1`` frames lost on the bus (or never sent);
- a counter above max: an **invalid** counter, left out of the sequence.

Frames with a wrong CRC count as **CRC errors** and still take part in the counter sequence: the frame
was on the bus, only its content is wrong. The expected CRC comes from :func:`protocol.e2e_crc`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from host.inspect.protocol import KnownFrame, e2e_crc
from host.inspect.signals import extract_raw
from host.inspect.timing import EVENT_LIMIT

__all__ = ["IdE2E"]

_CRC_CACHE_LIMIT = 65_536


@dataclass
class IdE2E:
    """E2E state and findings of one protected identifier."""

    known: KnownFrame
    frame_id: int
    frames: int = 0
    crc_errors: int = 0
    repeated: int = 0
    gaps: int = 0
    lost_frames: int = 0
    invalid_counters: int = 0
    short_frames: int = 0
    """Remote frames or payloads too short to hold the CRC and counter (not checked)."""
    events: list[dict] = field(default_factory=list)
    _previous: int | None = None
    _crc_cache: dict[bytes, int] = field(default_factory=dict)

    def __post_init__(self) -> None:
        message = self.known.message
        self._crc_signal = message.get_signal_by_name("Crc")
        self._counter_signal = message.get_signal_by_name("Counter")
        maximum = self._counter_signal.maximum
        self.counter_max = int(maximum) if maximum is not None else (1 << self._counter_signal.length) - 1
        self._min_bytes = max((s.start // 8) + 1 for s in (self._crc_signal, self._counter_signal))

    def _event(self, t: float, kind: str, **info: int) -> None:
        if len(self.events) < EVENT_LIMIT:
            self.events.append({"t": t, "kind": kind, **info})

    def _expected_crc(self, payload_hex: bytes) -> int:
        crc = self._crc_cache.get(payload_hex)
        if crc is None:
            if len(self._crc_cache) >= _CRC_CACHE_LIMIT:
                self._crc_cache.clear()
            crc = self._crc_cache[payload_hex] = e2e_crc(self.known.message, self.frame_id,
                                                         bytes.fromhex(payload_hex.decode()))
        return crc

    def add(self, t: np.ndarray, data: np.ndarray, dlc: np.ndarray, remote: np.ndarray,
            payload: list[bytes]) -> None:
        """One chunk's frames of this identifier (stamps, 8-byte matrix, lengths, remote flags, hex payloads)."""
        usable = ~remote & (dlc >= self._min_bytes)
        self.short_frames += int((~usable).sum())
        if not usable.all():
            keep = np.flatnonzero(usable)
            t, data = t[keep], data[keep]
            payload = [payload[i] for i in keep.tolist()]
        n = t.size
        if n == 0:
            return
        self.frames += n
        crc = extract_raw(data, self._crc_signal)
        expected = np.fromiter((self._expected_crc(p) for p in payload), np.int64, n)
        bad = np.flatnonzero(crc != expected)
        self.crc_errors += bad.size
        for i in bad.tolist():
            self._event(float(t[i]), "crc", crc=int(crc[i]), expected=int(expected[i]))
        counter = extract_raw(data, self._counter_signal)
        invalid = counter > self.counter_max
        for i in np.flatnonzero(invalid).tolist():
            self.invalid_counters += 1
            self._event(float(t[i]), "invalid_counter", counter=int(counter[i]))
        valid = np.flatnonzero(~invalid)
        if valid.size == 0:
            return
        seq = counter[valid]
        stamps = t[valid]
        if self._previous is not None:
            prev = np.concatenate(([self._previous], seq[:-1]))
        else:
            prev, seq, stamps = seq[:-1], seq[1:], stamps[1:]
        self._previous = int(counter[valid[-1]])
        delta = (seq - prev) % (self.counter_max + 1)
        for i in np.flatnonzero(delta == 0).tolist():
            self.repeated += 1
            self._event(float(stamps[i]), "repeated", counter=int(seq[i]))
        jumps = np.flatnonzero(delta > 1)
        self.gaps += jumps.size
        self.lost_frames += int((delta[jumps] - 1).sum())
        for i in jumps.tolist():
            self._event(float(stamps[i]), "gap", counter=int(seq[i]), previous=int(prev[i]), lost=int(delta[i] - 1))

    def summary(self, t0: float) -> dict:
        return {
            "frames": self.frames, "crc_errors": self.crc_errors, "repeated": self.repeated, "gaps": self.gaps,
            "lost_frames": self.lost_frames, "invalid_counters": self.invalid_counters,
            "short_frames": self.short_frames, "counter_max": self.counter_max,
            "events": [{**e, "t": e["t"] - t0} for e in self.events],
            "verdict": "ok" if not (self.crc_errors or self.repeated or self.gaps or self.invalid_counters)
            else "errors",
        }
