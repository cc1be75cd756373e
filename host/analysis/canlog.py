"""Rebuild a run's time series from a CAN log (any format python-can reads) with the DBCs.

The grid is the drive's 1 ms ``TelemetrySpeed`` frames; the other signals are taken from the most
recent frame at or before each grid time (10 ms voltages are held). ``omega`` is the bench's true
speed when ``BenchStatus`` frames are present (the emulated bench), otherwise the drive's measured
speed (a real drive); ``T_L`` is the bench's load torque, or zero without a bench.
"""

from __future__ import annotations

import struct
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import can
import numpy as np
from can.io.blf import BLFParseError

from firmware_sim.can_node.database import Codec, FrameError
from host.errors import HostError

_HALF_US = 0.5e-6
_LOG_ERRORS: tuple[type[Exception], ...] = (ValueError, struct.error, BLFParseError, EOFError, UnicodeDecodeError)
"""What python-can's readers raise on a corrupt or foreign file."""

_FIELDS = {
    "TelemetrySpeed": ("Speed", "SpeedRef"),
    "TelemetryCurrent": ("Iq", "IqRef", "Id", "Torque"),
    "TelemetryVoltage": ("Vd", "Vq"),
    "BenchStatus": ("LoadTorque", "TrueSpeed"),
}


@dataclass
class DecodedLog:
    """Signals of one node's frames: per message, time stamps (s) and value arrays."""

    times: dict[str, np.ndarray] = field(default_factory=dict)
    values: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)
    frames: int = 0
    first_timestamp: float | None = None
    """Stamp of the log's first frame (formats such as .asc store times relative to their start)."""
    undecodable: int = 0
    other_nodes: int = 0
    counts: dict[str, int] = field(default_factory=dict)


def read_log(path: Path, node_id: int) -> DecodedLog:
    """Decode every frame of ``path`` addressed to or sent by node ``node_id``."""
    if not Path(path).is_file():
        raise HostError(f"{path}: no such log file")
    codec = Codec(node_id)
    stamps: dict[str, list[float]] = defaultdict(list)
    rows: dict[str, list[tuple[float, ...]]] = defaultdict(list)
    out = DecodedLog()
    counts: dict[str, int] = defaultdict(int)
    try:
        reader = can.LogReader(str(path))
    except (*_LOG_ERRORS, OSError) as exc:
        raise HostError(f"{path}: cannot read the log: {exc}") from None
    try:
        for msg in reader:
            out.frames += 1
            if out.first_timestamp is None:
                out.first_timestamp = msg.timestamp
            try:
                decoded = codec.decode(msg, e2e=False)
            except FrameError:
                out.undecodable += 1
                continue
            if decoded is None:
                out.other_nodes += 1
                continue
            counts[decoded.name] += 1
            names = _FIELDS.get(decoded.name)
            if names:
                stamps[decoded.name].append(msg.timestamp)
                rows[decoded.name].append(tuple(float(decoded.signals[n]) for n in names))
    except (*_LOG_ERRORS, OSError) as exc:
        raise HostError(f"{path}: cannot read the log: {exc}") from None
    finally:
        stop = getattr(reader, "stop", None)
        if stop is not None:
            stop()
    out.counts = dict(counts)
    for name, ts in stamps.items():
        out.times[name] = np.asarray(ts)
        data = np.asarray(rows[name])
        out.values[name] = {n: data[:, i] for i, n in enumerate(_FIELDS[name])}
    return out


def _hold(grid: np.ndarray, times: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Most recent value at or before each grid time (the first value before the first frame)."""
    idx = np.searchsorted(times, grid + 1e-9, side="right") - 1
    return values[np.clip(idx, 0, len(values) - 1)]


def series_from_log(log: DecodedLog, t0: float, duration_s: float | None = None) -> dict[str, np.ndarray]:
    """Time series (the keys of the offline simulator) from a decoded log; t = stamp − t0 (s)."""
    if "TelemetrySpeed" not in log.times:
        raise HostError("the log holds no TelemetrySpeed frames of this node: wrong --node-id, or not a drive log")
    grid_abs = log.times["TelemetrySpeed"]
    # Log stamps have µs resolution (a float64 epoch of ~1.8e9 s even has a 0.24 µs step), so t0 is
    # taken to the µs too, and samples count as after t0 (the first ends the first slice) or before
    # the end with a margin of a quarter sample period.
    t0 = round(t0, 6)
    margin = 0.25 * float(np.median(np.diff(grid_abs))) if grid_abs.size > 1 else _HALF_US
    keep = grid_abs > t0 + margin
    if duration_s is not None:
        keep &= grid_abs <= t0 + duration_s + margin
    grid_abs = grid_abs[keep]
    if grid_abs.size < 2:
        raise HostError("fewer than two telemetry samples inside the run")
    speed = log.values["TelemetrySpeed"]

    def pick(message: str, signal: str, default: float = 0.0) -> np.ndarray:
        if message == "TelemetrySpeed":
            return speed[signal][keep]
        if message not in log.times:
            return np.full(grid_abs.size, default)
        return _hold(grid_abs, log.times[message], log.values[message][signal])

    has_bench = "BenchStatus" in log.times
    series = {
        "t": np.round(grid_abs - t0, 6),
        "omega_ref": pick("TelemetrySpeed", "SpeedRef"),
        "omega": pick("BenchStatus", "TrueSpeed") if has_bench else pick("TelemetrySpeed", "Speed"),
        "omega_meas": pick("TelemetrySpeed", "Speed"),
        "i_d": pick("TelemetryCurrent", "Id"),
        "i_q": pick("TelemetryCurrent", "Iq"),
        "i_q_ref": pick("TelemetryCurrent", "IqRef"),
        "v_d": pick("TelemetryVoltage", "Vd"),
        "v_q": pick("TelemetryVoltage", "Vq"),
        "T_e": pick("TelemetryCurrent", "Torque"),
        "T_L": pick("BenchStatus", "LoadTorque"),
    }
    return series


@dataclass(frozen=True)
class LogAnalysis:
    """Series and metrics rebuilt from a log."""

    series: dict[str, np.ndarray]
    metrics: dict[str, float | None]
    log: DecodedLog


def analyze_log(path: Path, scenario: object, node_id: int, t0: float | None,
                t0_after_first_frame_s: float | None = None) -> LogAnalysis:
    """Decode ``path``, rebuild the series from scenario time zero on and compute the scenario's metrics.

    ``scenario`` is a :class:`host.scenario.Scenario`. Scenario time zero is, in this order of
    preference: ``t0_after_first_frame_s`` after the log's first frame (works for every format,
    also those with relative times), the log stamp ``t0``, or the first telemetry frame.
    """
    from host.analysis.evaluate import evaluate

    log = read_log(path, node_id)
    if "TelemetrySpeed" not in log.times:
        raise HostError(f"{path}: no TelemetrySpeed frames of node {node_id} "
                        f"({log.frames} frames read, {log.other_nodes} of other nodes)")
    if t0_after_first_frame_s is not None and log.first_timestamp is not None:
        start = log.first_timestamp + t0_after_first_frame_s
    elif t0 is not None:
        start = t0
    else:
        start = float(log.times["TelemetrySpeed"][0])
    series = series_from_log(log, start, getattr(scenario, "duration_s", None))
    return LogAnalysis(series, evaluate(scenario, series), log)  # type: ignore[arg-type]
