"""Streaming statistics with bounded memory: count, mean, std, min, max and quantiles.

Quantiles come from a histogram of the values in whole ``resolution`` units (1 µs for times): exact for
logs with µs time stamps (candump, python-can), and bounded because values above 65536 units are kept to
17 significant bits (a relative resolution of 1.5e-5).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

__all__ = ["StreamStats"]

_EXACT_UNITS = 1 << 16


def _bucket(units: np.ndarray) -> np.ndarray:
    """Histogram keys: exact below 65536 units, 17 significant bits above."""
    units = np.maximum(units, 0)
    big = units >= _EXACT_UNITS
    if not big.any():
        return units
    shift = np.zeros_like(units)
    shift[big] = np.floor(np.log2(units[big].astype(np.float64))).astype(np.int64) - 16
    return (units >> shift) << shift


@dataclass
class StreamStats:
    """Running statistics of non-negative values (e.g. periods in s).

    :param resolution: histogram unit for the quantiles (s for times: 1e-6).
    """

    resolution: float = 1e-6
    count: int = 0
    mean: float = 0.0
    _m2: float = 0.0
    minimum: float = math.inf
    maximum: float = -math.inf
    _hist: dict[int, int] = field(default_factory=dict)

    def add(self, values: np.ndarray) -> None:
        """Add a batch (Chan et al.'s parallel update of mean and M2)."""
        values = np.asarray(values, dtype=np.float64)
        n = values.size
        if n == 0:
            return
        mean_b = float(values.mean())
        m2_b = float(((values - mean_b) ** 2).sum())
        total = self.count + n
        delta = mean_b - self.mean
        self.mean += delta * n / total
        self._m2 += m2_b + delta * delta * self.count * n / total
        self.count = total
        self.minimum = min(self.minimum, float(values.min()))
        self.maximum = max(self.maximum, float(values.max()))
        keys, counts = np.unique(_bucket(np.rint(values / self.resolution).astype(np.int64)), return_counts=True)
        hist = self._hist
        for k, c in zip(keys.tolist(), counts.tolist(), strict=True):
            hist[k] = hist.get(k, 0) + c

    @property
    def std(self) -> float:
        """Population standard deviation (0 for fewer than two values)."""
        return math.sqrt(self._m2 / self.count) if self.count > 1 else 0.0

    def quantile(self, q: float) -> float:
        """Nearest-rank quantile, ``0 < q <= 1``, to the histogram's resolution; NaN when empty."""
        if self.count == 0:
            return math.nan
        rank = max(1, math.ceil(q * self.count))
        seen = 0
        for key in sorted(self._hist):
            seen += self._hist[key]
            if seen >= rank:
                return key * self.resolution
        return self.maximum  # pragma: no cover - rank <= count

    def histogram(self) -> tuple[np.ndarray, np.ndarray]:
        """``(values, counts)`` of the histogram, sorted by value."""
        keys = np.array(sorted(self._hist), dtype=np.int64)
        return keys * self.resolution, np.array([self._hist[k] for k in keys.tolist()], dtype=np.int64)
