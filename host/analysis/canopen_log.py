"""Rebuild a CANopen run's time series from its log (``pmsm-host run --protocol canopen``).

The grid is the drive's synchronous TPDO1 (one per 1 ms SYNC); the fields of TPDO2 and TPDO3 (same
cycle) and the bench's ``BenchStatus`` (most recent at or before each grid time) complete the
series. Layout and scaling of the TPDOs are those the master maps (:data:`host.canopen_master.TELEMETRY_TPDOS`,
recorded in the log's meta file). ``omega`` is the bench's true speed where ``BenchStatus`` frames
are present, else the drive's measured velocity (0x606C).
"""

from __future__ import annotations

import struct
from pathlib import Path

import can
import numpy as np

from firmware_sim.can_node.database import Codec, FrameError
from host.errors import HostError

_LOG_ERRORS: tuple[type[Exception], ...] = (ValueError, struct.error, EOFError, UnicodeDecodeError, OSError)


def read_canopen_log(path: Path, node_id: int) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray], int]:
    """(telemetry {key: values} on the TPDO1 grid incl. ``stamp``, bench {stamp, T_L, omega}, frames read)."""
    from host.canopen_master import TELEMETRY_FORMATS, TELEMETRY_SCALES, TELEMETRY_TPDOS

    if not Path(path).is_file():
        raise HostError(f"{path}: no such log file")
    ids = {0x180 + 0x100 * k + node_id: k for k in range(len(TELEMETRY_TPDOS))}
    rows: list[list[float]] = [[] for _ in TELEMETRY_TPDOS]
    stamps: list[list[float]] = [[] for _ in TELEMETRY_TPDOS]
    bench_t, bench_load, bench_speed = [], [], []
    codec = Codec(node_id) if node_id <= 31 else None
    frames = 0
    try:
        reader = can.LogReader(str(path))
        for msg in reader:
            frames += 1
            k = ids.get(msg.arbitration_id) if not msg.is_extended_id else None
            if k is not None and len(msg.data) == struct.calcsize(TELEMETRY_FORMATS[k]):
                rows[k].append(struct.unpack(TELEMETRY_FORMATS[k], bytes(msg.data)))
                stamps[k].append(msg.timestamp)
                continue
            if codec is not None:
                try:
                    decoded = codec.decode(msg, e2e=False)
                except FrameError:
                    continue
                if decoded is not None and decoded.name == "BenchStatus":
                    bench_t.append(msg.timestamp)
                    bench_load.append(float(decoded.signals["LoadTorque"]))
                    bench_speed.append(float(decoded.signals["TrueSpeed"]))
    except _LOG_ERRORS as exc:
        raise HostError(f"{path}: cannot read the log: {exc}") from None
    if not rows[0]:
        raise HostError(f"{path}: no telemetry TPDOs of CANopen node {node_id} ({frames} frames read)")
    n = min(len(r) for r in rows)
    telemetry: dict[str, np.ndarray] = {"stamp": np.asarray(stamps[0][:n])}
    for k, entries in enumerate(TELEMETRY_TPDOS):
        data = np.asarray(rows[k][:n], dtype=float)
        for col, (_index, key) in enumerate(entries):
            telemetry[key] = data[:, col] * TELEMETRY_SCALES[key]
    bench = {"stamp": np.asarray(bench_t), "T_L": np.asarray(bench_load), "omega": np.asarray(bench_speed)}
    return telemetry, bench, frames


def _hold(grid: np.ndarray, times: np.ndarray, values: np.ndarray) -> np.ndarray:
    idx = np.searchsorted(times, grid + 1e-9, side="right") - 1
    return values[np.clip(idx, 0, len(values) - 1)]


def canopen_series(path: Path, node_id: int, t0: float, duration_s: float | None) -> dict[str, np.ndarray]:
    """The series keys of the offline simulator from a CANopen run's log; t = stamp − t0 (s)."""
    tele, bench, _frames = read_canopen_log(path, node_id)
    grid = tele["stamp"]
    t0 = round(t0, 6)
    margin = 0.25 * float(np.median(np.diff(grid))) if grid.size > 1 else 0.5e-6
    keep = grid > t0 + margin
    if duration_s is not None:
        keep &= grid <= t0 + duration_s + margin
    if keep.sum() < 2:
        raise HostError("fewer than two telemetry samples inside the run")
    g = grid[keep]
    series = {"t": np.round(g - t0, 6)}
    for key in ("omega_ref", "omega_meas", "i_d", "i_q", "i_q_ref", "v_d", "v_q", "T_e"):
        series[key] = tele[key][keep]
    if bench["stamp"].size:
        series["omega"] = _hold(g, bench["stamp"], bench["omega"])
        series["T_L"] = _hold(g, bench["stamp"], bench["T_L"])
    else:
        series["omega"] = series["omega_meas"]
        series["T_L"] = np.zeros(g.size)
    return series


def analyze_canopen_log(path: Path, scenario: object, node_id: int, t0: float) -> tuple[dict, dict]:
    """(series, metrics) of a CANopen run's log for ``scenario`` (a :class:`host.scenario.Scenario`)."""
    from host.analysis.evaluate import evaluate

    series = canopen_series(path, node_id, t0, getattr(scenario, "duration_s", None))
    return series, evaluate(scenario, series)  # type: ignore[arg-type]
