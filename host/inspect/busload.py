"""Bus load of a log at a bit rate: worst-case and actual bit stuffing, mean and sliding-window peak.

Frame lengths (classic CAN data and remote frames, with the 3-bit intermission):

- **worst case**: :func:`firmware_sim.can_node.busload.frame_bits_worst_case` (Davis et al. 2007), the
  same arithmetic as the database's cyclic load;
- **actual**: the frame's real bits from SOF to the end of the CRC (:func:`stuffable_bits`), plus the stuff
  bits the transmitter inserts for that id and payload (:func:`stuff_bits`: after five equal bits one
  complementary bit, counted in the next run), plus CRC delimiter, ACK, EOF and intermission (13 bits).

CAN FD frames are left out (their data phase runs at a bit rate the log does not record) and error frames
too; the report counts both.

Load over time: the frames' bits are summed in bins of ``step_s``; the load of a window is the sum of
``window_s / step_s`` consecutive bins over ``window_s · bitrate``. The **peak** is the largest window;
the **mean** is all bits over (last stamp − first stamp) · bitrate.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np

from firmware_sim.can_node.busload import INTERFRAME_SPACE_BITS, frame_bits_worst_case

__all__ = ["TAIL_BITS", "LoadMeter", "frame_bits_actual", "stuff_bits", "worst_case_bits"]

TAIL_BITS = 1 + 2 + 7 + INTERFRAME_SPACE_BITS
"""Never stuffed: CRC delimiter, ACK slot and delimiter, end of frame, intermission."""
_CRC15_POLY = 0x4599
_SERIES_POINTS = 2048
_WORST = np.array([[frame_bits_worst_case(d, ext, interframe_space=True) for d in range(9)] for ext in (False, True)])


def worst_case_bits(dlc: np.ndarray, extended: np.ndarray, remote: np.ndarray) -> np.ndarray:
    """Worst-case bits per frame (a remote frame carries no data bytes)."""
    data_bytes = np.where(remote, 0, np.minimum(dlc, 8))
    return _WORST[extended.astype(np.int64), data_bytes.astype(np.int64)]


def _header_bits(arb_id: np.ndarray, extended: bool, remote: bool, dlc: np.ndarray) -> np.ndarray:
    """(k, n) bits from SOF to the DLC field, MSB first (row k: bit k of every frame)."""
    n = arb_id.size

    def bits(value: np.ndarray, width: int) -> np.ndarray:
        shifts = np.arange(width - 1, -1, -1, dtype=np.uint32)[:, None]
        return ((value[None, :].astype(np.uint32) >> shifts) & 1).astype(np.uint8)

    zero = np.zeros((1, n), np.uint8)
    one = np.ones((1, n), np.uint8)
    rtr = one if remote else zero
    if extended:
        rows = [zero, bits(arb_id >> 18, 11), one, one, bits(arb_id & 0x3FFFF, 18), rtr, zero, zero]
    else:
        rows = [zero, bits(arb_id & 0x7FF, 11), rtr, zero, zero]
    rows.append(bits(dlc.astype(np.uint32) & 0xF, 4))
    return np.concatenate(rows, axis=0)


def _crc15(columns: np.ndarray) -> np.ndarray:
    """CAN CRC-15 of each frame, as (15, n) bits MSB first; ``columns`` is (k, n): bit k of every frame."""
    crc = np.zeros(columns.shape[1], np.uint16)
    poly = np.uint16(_CRC15_POLY)
    for bit in columns:
        nxt = bit ^ (crc >> 14).astype(np.uint8)
        crc = ((crc << 1) & 0x7FFF) ^ (nxt.astype(np.uint16) * poly)
    shifts = np.arange(14, -1, -1, dtype=np.uint16)[:, None]
    return ((crc[None, :] >> shifts) & 1).astype(np.uint8)


def stuffable_bits(arb_id: np.ndarray, extended: bool, remote: bool, dlc: np.ndarray,
                   data: np.ndarray) -> np.ndarray:
    """(k, n) unstuffed bits from SOF to the last CRC bit of n frames that share id format, kind and DLC.

    Bit-major (row k holds bit k of every frame) so that the bit-serial loops run over contiguous rows.
    """
    columns = _header_bits(arb_id, extended, remote, dlc)
    if not remote and data.shape[1]:
        body = np.unpackbits(np.ascontiguousarray(data.T, dtype=np.uint8), axis=0)  # (8 · bytes, n)
        columns = np.concatenate([columns, body], axis=0)
    return np.concatenate([columns, _crc15(columns)], axis=0)


def stuff_bits(columns: np.ndarray) -> np.ndarray:
    """Stuff bits a transmitter inserts into each frame; ``columns`` is (k, n), SOF to the end of the CRC.

    After five equal bits the transmitter inserts one of the opposite level, which starts the next run;
    a run of five that ends at the CRC's last bit is followed by a stuff bit too.
    """
    width, n = columns.shape
    count = np.zeros(n, np.int64)
    if width == 0:
        return count
    level = columns[0].copy()
    run = np.ones(n, np.uint8)
    for bit in columns[1:]:
        run = run * (bit == level) + 1  # one more equal bit, or a new run of one
        stuffed = run == 5
        count += stuffed
        level = bit ^ stuffed  # after a stuff bit the level is the complement
        run -= stuffed * np.uint8(4)  # the stuff bit is a run of one
    return count


def frame_bits_actual(arb_id: np.ndarray, extended: np.ndarray, remote: np.ndarray, dlc: np.ndarray,
                      data: np.ndarray) -> np.ndarray:
    """Actual bits per classic frame: stuffable bits + stuff bits + :data:`TAIL_BITS`."""
    out = np.zeros(arb_id.size, np.int64)
    data_bytes = np.where(remote, 0, np.minimum(dlc, 8)).astype(np.int64)
    groups = extended.astype(np.int64) * 32 + remote.astype(np.int64) * 16 + np.minimum(dlc, 15).astype(np.int64)
    for g in np.unique(groups).tolist():
        idx = np.flatnonzero(groups == g)
        ext, rem = bool(g & 32), bool(g & 16)
        nbytes = int(data_bytes[idx[0]])
        bits = stuffable_bits(arb_id[idx], ext, rem, dlc[idx], data[idx, :nbytes])
        out[idx] = bits.shape[0] + stuff_bits(bits) + TAIL_BITS
    return out


@dataclass
class _Series:
    """Bin loads downsampled to at most :data:`_SERIES_POINTS` buckets (pairs merge when full)."""

    bins_per_bucket: int = 1
    sums: list[list[float]] = field(default_factory=list)
    """Per bucket: [worst-case bits, actual bits, bins so far]."""

    def push(self, worst: float, actual: float, bins: int = 1) -> None:
        """Append ``bins`` bins carrying ``worst`` and ``actual`` bits in all (a silent stretch: bins > 1, 0 bits)."""
        first = True
        while bins > 0:
            if not self.sums or self.sums[-1][2] >= self.bins_per_bucket:
                if len(self.sums) >= _SERIES_POINTS:
                    self._halve()
                    continue
                self.sums.append([0.0, 0.0, 0])
            last = self.sums[-1]
            take = min(bins, self.bins_per_bucket - int(last[2]))
            if first:
                last[0] += worst
                last[1] += actual
                first = False
            last[2] += take
            bins -= take

    def _halve(self) -> None:
        """Merge neighbouring buckets: half as many, each twice as long."""
        self.sums = [[sum(p[k] for p in self.sums[i:i + 2]) for k in range(3)] for i in range(0, len(self.sums), 2)]
        self.bins_per_bucket *= 2


@dataclass
class LoadMeter:
    """Streams frames' bits into time bins and tracks mean and sliding-window peak load.

    :param bitrate: bit/s.
    :param window_s: sliding window length (s).
    :param step_s: bin width (s); the window is a whole number of bins.
    """

    bitrate: int
    window_s: float = 0.1
    step_s: float = 0.01
    origin: float | None = None
    total_worst: float = 0.0
    total_actual: float = 0.0
    frames: int = 0
    first_t: float | None = None
    last_t: float | None = None
    late_frames: int = 0
    """Frames stamped into a bin already closed (out-of-order stamps): in the mean, not the windows."""
    peak_worst: float = 0.0
    peak_worst_t: float | None = None
    peak_actual: float = 0.0
    peak_actual_t: float | None = None
    windows: int = 0
    _pending: dict[int, list[float]] = field(default_factory=dict)
    _next_bin: int = 0
    _window: deque = field(default_factory=deque)
    _sum: list[float] = field(default_factory=lambda: [0.0, 0.0])
    series: _Series = field(default_factory=_Series)

    def __post_init__(self) -> None:
        self.bins = max(1, int(round(self.window_s / self.step_s)))
        self.window_s = self.bins * self.step_s

    def add(self, t: np.ndarray, worst: np.ndarray, actual: np.ndarray) -> None:
        if t.size == 0:
            return
        if self.origin is None:
            self.origin = float(t[0])
            self.first_t = float(t.min())
        self.first_t = min(self.first_t, float(t.min()))  # type: ignore[type-var]
        self.last_t = float(t.max()) if self.last_t is None else max(self.last_t, float(t.max()))
        self.frames += int(t.size)
        self.total_worst += float(worst.sum())
        self.total_actual += float(actual.sum())
        b = np.floor((t - self.origin) / self.step_s + 1e-9).astype(np.int64)
        late = b < self._next_bin
        if late.any():
            self.late_frames += int(late.sum())
            b, worst, actual = b[~late], worst[~late], actual[~late]
            if b.size == 0:
                return
        lo = int(b.min())
        w = np.bincount(b - lo, weights=worst)
        a = np.bincount(b - lo, weights=actual)
        for k in np.flatnonzero(w).tolist():
            slot = self._pending.setdefault(lo + k, [0.0, 0.0])
            slot[0] += float(w[k])
            slot[1] += float(a[k])
        self._commit(int(b.max()))  # the last bin may still fill: keep it open

    def _close_bin(self, index: int, worst: float, actual: float) -> None:
        self._window.append((worst, actual))
        self._sum[0] += worst
        self._sum[1] += actual
        if len(self._window) > self.bins:
            w0, a0 = self._window.popleft()
            self._sum[0] -= w0
            self._sum[1] -= a0
        if len(self._window) == self.bins:
            self.windows += 1
            cap = self.window_s * self.bitrate
            end_t = (index + 1) * self.step_s
            if self._sum[0] / cap > self.peak_worst + 1e-12:
                self.peak_worst, self.peak_worst_t = self._sum[0] / cap, end_t - self.window_s
            if self._sum[1] / cap > self.peak_actual + 1e-12:
                self.peak_actual, self.peak_actual_t = self._sum[1] / cap, end_t - self.window_s
        self.series.push(worst, actual)

    def _commit(self, upto: int) -> None:
        """Close every bin before ``upto``."""
        while self._next_bin < upto:
            if not self._pending:  # a silent stretch: skip it in O(1) once the window is empty
                silent = upto - self._next_bin
                if silent > self.bins:
                    skip = silent - self.bins
                    self._window.clear()
                    self._sum = [0.0, 0.0]
                    self.series.push(0.0, 0.0, skip)
                    self._next_bin += skip
                    continue
            slot = self._pending.pop(self._next_bin, None)
            self._close_bin(self._next_bin, *(slot or (0.0, 0.0)))
            self._next_bin += 1

    def finish(self) -> None:
        """Close the remaining bins (call once, after the last frame)."""
        if self._pending:
            self._commit(max(self._pending) + 1)

    @property
    def span_s(self) -> float:
        return 0.0 if self.first_t is None else float(self.last_t - self.first_t)  # type: ignore[operator]

    def mean(self, actual: bool) -> float | None:
        """Mean load over the log (fraction of the bit rate); None for a log without a time span."""
        if self.span_s <= 0:
            return None
        return (self.total_actual if actual else self.total_worst) / (self.span_s * self.bitrate)

    def series_arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(start of bucket relative to the first stamp (s), worst-case load, actual load) for the figure."""
        per = self.series.bins_per_bucket
        rows = np.array(self.series.sums, dtype=np.float64).reshape(-1, 3)
        t = np.arange(rows.shape[0]) * per * self.step_s
        cap = np.maximum(rows[:, 2], 1) * self.step_s * self.bitrate
        return t, rows[:, 0] / cap, rows[:, 1] / cap
