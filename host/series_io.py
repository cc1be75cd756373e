"""Time series on disk and for plots, written chunk by chunk so that long runs stay in bounded memory.

- ``.npz`` (numpy's zip of ``.npy`` arrays, one float64 array per column, SI units): the default,
  fast and lossless; ``np.load(path)["omega"]``.
- ``.csv`` with a header row of column names: optional (slow for long runs, but any tool reads it).
- :class:`PlotEnvelope`: a decimated copy for plotting that keeps each bucket's minimum and maximum
  of every signal, so peaks and ripple stay visible in a plot of a long run.

Every writer takes ``add(chunk)`` calls with a mapping of equally long column arrays and is closed
with ``close()`` (also on errors: what was written so far stays readable).
"""

from __future__ import annotations

import os
import tempfile
import zipfile
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

_COPY_BLOCK = 1 << 20


def write_series_csv(path: Path, series: Mapping[str, np.ndarray]) -> Path:
    """Write equally long columns to ``path`` as CSV (header: the keys)."""
    writer = CsvSeriesWriter(path, list(series))
    writer.add(series)
    writer.close()
    return path


def read_series_csv(path: Path) -> dict[str, np.ndarray]:
    """Read a CSV written by :func:`write_series_csv` or :class:`CsvSeriesWriter`."""
    with open(path, encoding="utf-8") as fh:
        keys = fh.readline().strip().split(",")
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return {k: data[:, i].copy() for i, k in enumerate(keys)}


def write_series_npz(path: Path, series: Mapping[str, np.ndarray]) -> Path:
    """Write equally long columns to ``path`` as ``.npz`` (one float64 array per key)."""
    writer = NpzSeriesWriter(path, list(series))
    writer.add(series)
    writer.close()
    return path


def read_series_npz(path: Path) -> dict[str, np.ndarray]:
    """Read a ``.npz`` written by :class:`NpzSeriesWriter`."""
    with np.load(path) as data:
        return {k: data[k] for k in data.files}


class CsvSeriesWriter:
    """CSV, one row per sample, written as chunks arrive."""

    def __init__(self, path: Path, keys: Sequence[str]) -> None:
        self.path = Path(path)
        self.keys = list(keys)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._fh = open(self.path, "w", encoding="utf-8")  # noqa: SIM115 - closed in close()
        self._fh.write(",".join(self.keys) + "\n")

    def add(self, chunk: Mapping[str, np.ndarray]) -> None:
        data = np.column_stack([np.asarray(chunk[k], dtype=np.float64) for k in self.keys])
        np.savetxt(self._fh, data, delimiter=",", fmt="%.9g")

    def close(self) -> None:
        if not self._fh.closed:
            self._fh.close()


class NpzSeriesWriter:
    """``.npz`` written in bounded memory: each column streams to a temporary file, and ``close()``
    packs them (uncompressed) into the zip with the final length in each ``.npy`` header."""

    def __init__(self, path: Path, keys: Sequence[str]) -> None:
        self.path = Path(path)
        self.keys = list(keys)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._tmp = tempfile.TemporaryDirectory(prefix=".series-", dir=self.path.parent)
        self._files = {k: open(Path(self._tmp.name) / f"{i}.raw", "wb")  # noqa: SIM115 - closed in close()
                       for i, k in enumerate(self.keys)}
        self.rows = 0
        self._closed = False

    def add(self, chunk: Mapping[str, np.ndarray]) -> None:
        n = None
        for k in self.keys:
            column = np.ascontiguousarray(chunk[k], dtype="<f8")
            n = column.size if n is None else n
            if column.size != n:
                raise ValueError(f"column {k!r} has {column.size} samples, the others {n}")
            self._files[k].write(column.tobytes())
        self.rows += n or 0

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        for fh in self._files.values():
            fh.close()
        partial = self.path.with_name(self.path.name + ".partial")
        try:
            with zipfile.ZipFile(partial, "w", compression=zipfile.ZIP_STORED, allowZip64=True) as zf:
                for i, k in enumerate(self.keys):
                    with zf.open(f"{k}.npy", "w", force_zip64=True) as out, \
                            open(Path(self._tmp.name) / f"{i}.raw", "rb") as raw:
                        np.lib.format.write_array_header_2_0(
                            out, {"descr": "<f8", "fortran_order": False, "shape": (self.rows,)})
                        while block := raw.read(_COPY_BLOCK):
                            out.write(block)
            os.replace(partial, self.path)
        finally:
            partial.unlink(missing_ok=True)
            self._tmp.cleanup()


class MemorySeries:
    """Keeps every chunk in memory (short runs, tests); ``.series()`` concatenates them."""

    def __init__(self, keys: Sequence[str]) -> None:
        self.keys = list(keys)
        self._chunks: list[Mapping[str, np.ndarray]] = []

    def add(self, chunk: Mapping[str, np.ndarray]) -> None:
        self._chunks.append({k: np.asarray(chunk[k], dtype=np.float64) for k in self.keys})

    def close(self) -> None:
        pass

    def series(self) -> dict[str, np.ndarray]:
        if not self._chunks:
            return {k: np.zeros(0) for k in self.keys}
        return {k: np.concatenate([c[k] for c in self._chunks]) for k in self.keys}


class PlotEnvelope:
    """A decimated series for plots: per bucket of ``bucket`` samples, each signal's minimum and maximum
    in the order they occur, at the bucket's first and last time. ``bucket = 1`` keeps every sample."""

    def __init__(self, keys: Sequence[str], total_samples: int, max_points: int = 8000) -> None:
        self.keys = [k for k in keys if k != "t"]
        self.bucket = max(1, -(-int(total_samples) * 2 // max_points))
        self._carry: dict[str, np.ndarray] | None = None
        self._out: list[dict[str, np.ndarray]] = []

    def add(self, chunk: Mapping[str, np.ndarray]) -> None:
        cols = {k: np.asarray(chunk[k], dtype=np.float64) for k in ("t", *self.keys)}
        if self.bucket == 1:
            self._out.append(cols)
            return
        if self._carry is not None:
            cols = {k: np.concatenate([self._carry[k], v]) for k, v in cols.items()}
        full = cols["t"].size // self.bucket * self.bucket
        self._carry = {k: v[full:] for k, v in cols.items()}
        if full:
            self._out.append(self._reduce({k: v[:full] for k, v in cols.items()}))

    def _reduce(self, cols: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        b = self.bucket
        t = cols["t"].reshape(-1, b)
        out = {"t": np.column_stack([t[:, 0], t[:, -1]]).ravel()}
        for k in self.keys:
            x = cols[k].reshape(-1, b)
            lo, hi = x.argmin(axis=1), x.argmax(axis=1)
            rows = np.arange(x.shape[0])
            first = np.where(lo <= hi, x[rows, lo], x[rows, hi])
            second = np.where(lo <= hi, x[rows, hi], x[rows, lo])
            out[k] = np.column_stack([first, second]).ravel()
        return out

    def close(self) -> None:
        if self._carry is not None and self._carry["t"].size:
            rest, self._carry = self._carry, None
            self._out.append(dict(rest))

    def series(self) -> dict[str, np.ndarray]:
        """The decimated series (call after ``close()``)."""
        keys = ("t", *self.keys)
        if not self._out:
            return {k: np.zeros(0) for k in keys}
        return {k: np.concatenate([c[k] for c in self._out]) for k in keys}
