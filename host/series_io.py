"""Time series on disk: CSV with a header row of column names (SI units)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np


def write_series_csv(path: Path, series: Mapping[str, np.ndarray]) -> Path:
    """Write equally long columns to ``path`` as CSV (header: the keys)."""
    keys = list(series)
    data = np.column_stack([np.asarray(series[k], dtype=np.float64) for k in keys])
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savetxt(path, data, delimiter=",", header=",".join(keys), comments="", fmt="%.9g")
    return path


def read_series_csv(path: Path) -> dict[str, np.ndarray]:
    """Read a CSV written by :func:`write_series_csv`."""
    with open(path, encoding="utf-8") as fh:
        keys = fh.readline().strip().split(",")
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return {k: data[:, i].copy() for i, k in enumerate(keys)}
