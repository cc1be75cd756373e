"""Rebuild a run's time series from a CAN log (any format python-can reads) with the DBCs.

The grid is the drive's 1 ms ``TelemetrySpeed`` frames; the other signals are taken from the most
recent frame at or before each grid time (10 ms voltages are held). ``omega`` is the bench's true
speed when ``BenchStatus`` frames are present (the emulated bench), otherwise the drive's measured
speed (a real drive); ``T_L`` is the bench's load torque, or zero without a bench.

:func:`analyze_log` streams: the log is read in blocks (:mod:`host.analysis.frames`), so memory is
bounded for any log size; only the samples inside the scenario's metric windows are kept at full
rate (``keep="windows"``), the rest goes to the sinks (a series file, a plot envelope).

Scenario time zero (``t0``), by the first rule that applies, reported as ``t0_rule``:

1. ``"given"``: a log stamp given by the caller (``--t0``);
2. ``"meta"``: the meta file's offset after the log's first frame (or its absolute ``t0``);
3. ``"log: first BenchNoise after enable"``: the stamp of the host's first ``BenchNoise`` frame
   after the drive reported operation enabled, which the supervisor sends at the instant playback
   starts;
4. ``"log: first telemetry"``: the first ``TelemetrySpeed`` frame (a log without host frames).

The analysis also checks that the log is of this scenario (the speed setpoints the host sent must
follow the scenario's reference) and reports its coverage: the time span, the telemetry samples
missing from the 1 ms grid, and the metric windows the log does not cover.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from firmware_sim.can_node.database import Codec
from host.analysis.frames import FrameBlock, read_blocks
from host.errors import HostError

_HALF_US = 0.5e-6
SETPOINT_TOLERANCE_RAD_S = 0.01
"""A sent SpeedRef this far from the scenario's reference (± 2 slices) means another scenario's log."""

_FIELDS = {
    "TelemetrySpeed": ("Speed", "SpeedRef"),
    "TelemetryCurrent": ("Iq", "IqRef", "Id", "Torque"),
    "TelemetryVoltage": ("Vd", "Vq"),
    "BenchStatus": ("LoadTorque", "TrueSpeed"),
    "SpeedSetpoint": ("SpeedRef",),
}
_SERIES_KEYS = ("t", "omega_ref", "omega", "omega_meas", "i_d", "i_q", "i_q_ref", "v_d", "v_q", "T_e", "T_L")
LOG_SERIES_KEYS = _SERIES_KEYS
"""Columns rebuilt from a log: the simulator's series less the load observer's estimate ``T_L_hat``,
which the drive does not send."""


class ScenarioMismatchError(HostError):
    """The log was recorded with another scenario than the one given for its analysis."""


@dataclass
class DecodedLog:
    """Signals of one node's frames: per message, time stamps (s) and value arrays (whole log in memory)."""

    times: dict[str, np.ndarray] = field(default_factory=dict)
    values: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)
    frames: int = 0
    first_timestamp: float | None = None
    """Stamp of the log's first frame (formats such as .asc store times relative to their start)."""
    undecodable: int = 0
    other_nodes: int = 0
    counts: dict[str, int] = field(default_factory=dict)


class _Classifier:
    """Which of the node's messages each frame of a block is (by id and id type), from the codec."""

    def __init__(self, node_id: int) -> None:
        self.codec = Codec(node_id)
        self.by_key: dict[int, str] = {}
        for name in self.codec.message_names:
            msg = self.codec.message(name)
            self.by_key[self.codec.frame_id(name) * 2 + int(bool(msg.is_extended_frame))] = name
        self.length = {name: self.codec.message(name).length for name in self.by_key.values()}
        self.signals = {name: {s.name: s for s in self.codec.message(name).signals} for name in self.length}

    def split(self, block: FrameBlock) -> tuple[dict[str, FrameBlock], int, int]:
        """(frames per message name, frames of other nodes / ids, frames of ours with a wrong length)."""
        keys = block.ids * 2 + block.ext.astype(np.int64)
        out: dict[str, FrameBlock] = {}
        other = bad = 0
        uniq, inverse = np.unique(keys, return_inverse=True)
        for j, key in enumerate(uniq.tolist()):
            sel = inverse == j
            name = self.by_key.get(key)
            if name is None:
                other += int(sel.sum())
                continue
            ok = sel & (block.dlc == self.length[name])
            bad += int(sel.sum() - ok.sum())
            if ok.any():
                out[name] = block.select(ok)
        return out, other, bad

    def decode(self, name: str, frames: FrameBlock, signal: str) -> np.ndarray:
        from host.analysis.frames import decode_signal

        return decode_signal(self.signals[name][signal], frames.data)


def read_log(path: Path, node_id: int) -> DecodedLog:
    """Decode every frame of ``path`` addressed to or sent by node ``node_id`` (whole log in memory)."""
    if not Path(path).is_file():
        raise HostError(f"{path}: no such log file")
    cls = _Classifier(node_id)
    out = DecodedLog()
    parts: dict[str, list[tuple[np.ndarray, dict[str, np.ndarray]]]] = {}
    counts: dict[str, int] = {}
    for block in read_blocks(Path(path)):
        if out.first_timestamp is None and len(block):
            out.first_timestamp = float(block.t[0])
        out.frames += len(block)
        by_name, other, bad = cls.split(block)
        out.other_nodes += other
        out.undecodable += bad
        for name, frames in by_name.items():
            counts[name] = counts.get(name, 0) + len(frames)
            if name in _FIELDS:
                parts.setdefault(name, []).append(
                    (frames.t, {s: cls.decode(name, frames, s) for s in _FIELDS[name]}))
    out.counts = counts
    for name, chunks in parts.items():
        out.times[name] = np.concatenate([c[0] for c in chunks])
        out.values[name] = {s: np.concatenate([c[1][s] for c in chunks]) for s in _FIELDS[name]}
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
    t0 = round(t0, 6)
    margin = 0.25 * float(np.median(np.diff(grid_abs))) if grid_abs.size > 1 else _HALF_US
    keep = grid_abs > t0 + margin
    if duration_s is not None:
        keep &= grid_abs <= t0 + duration_s + margin
    grid_abs = grid_abs[keep]
    if grid_abs.size < 2:
        raise HostError("fewer than two telemetry samples inside the run")
    held = {name: (log.times[name], log.values[name]) for name in _FIELDS if name in log.times}
    speed = {k: v[keep] for k, v in log.values["TelemetrySpeed"].items()}
    return _series_chunk(grid_abs, t0, speed, held)


def _series_chunk(grid_abs: np.ndarray, t0: float, speed: Mapping[str, np.ndarray],
                  held: Mapping[str, tuple[np.ndarray, Mapping[str, np.ndarray]]]) -> dict[str, np.ndarray]:
    def pick(message: str, signal: str) -> np.ndarray:
        if message not in held or held[message][0].size == 0:
            return np.zeros(grid_abs.size)
        times, values = held[message]
        return _hold(grid_abs, times, values[signal])

    has_bench = "BenchStatus" in held and held["BenchStatus"][0].size > 0
    return {
        "t": np.round(grid_abs - t0, 6),
        "omega_ref": speed["SpeedRef"],
        "omega": pick("BenchStatus", "TrueSpeed") if has_bench else speed["Speed"],
        "omega_meas": speed["Speed"],
        "i_d": pick("TelemetryCurrent", "Id"),
        "i_q": pick("TelemetryCurrent", "Iq"),
        "i_q_ref": pick("TelemetryCurrent", "IqRef"),
        "v_d": pick("TelemetryVoltage", "Vd"),
        "v_q": pick("TelemetryVoltage", "Vq"),
        "T_e": pick("TelemetryCurrent", "Torque"),
        "T_L": pick("BenchStatus", "LoadTorque"),
    }


@dataclass(frozen=True)
class LogAnalysis:
    """Series and metrics rebuilt from a log, with how t0 was found and what the log covers."""

    series: dict[str, np.ndarray]
    metrics: dict[str, float | None]
    log: DecodedLog
    t0: float = 0.0
    t0_rule: str = ""
    coverage: dict[str, Any] = field(default_factory=dict)


def _playback_start(path: Path, cls: _Classifier) -> float | None:
    """Stamp of the first ``BenchNoise`` frame after the drive reported operation enabled: the frame
    the supervisor sends as playback starts (reads only as far as it must; None if there is none)."""
    from firmware_sim.can_node.cia402 import State

    enabled_at: float | None = None
    for block in read_blocks(path):
        by_name, _, _ = cls.split(block)
        if enabled_at is None and "Heartbeat" in by_name:
            beats = by_name["Heartbeat"]
            on = cls.decode("Heartbeat", beats, "State") == int(State.OPERATION_ENABLED)
            if on.any():
                enabled_at = float(beats.t[on][0])
        if enabled_at is not None and "BenchNoise" in by_name:
            after = by_name["BenchNoise"].t[by_name["BenchNoise"].t >= enabled_at]
            if after.size:
                return float(after[0])
    return None


class _Coverage:
    """Telemetry samples on the grid, gaps and the windows they hit."""

    def __init__(self, sc: Any, period_s: float) -> None:
        self.period = period_s
        self.windows = list(getattr(sc, "windows", ()))
        self.samples = 0
        self.first: float | None = None
        self.last: float | None = None
        self.missing = 0
        self.duplicates = 0
        self.gaps: list[tuple[float, float]] = []
        self.uncovered: set[str] = set()

    def add(self, t: np.ndarray) -> None:
        if t.size == 0:
            return
        ext = t if self.last is None else np.concatenate([[self.last], t])
        d = np.diff(ext)
        for i in np.flatnonzero(d > 1.5 * self.period):
            a, b = float(ext[i]), float(ext[i + 1])
            self.missing += int(round((b - a) / self.period)) - 1
            if len(self.gaps) < 20:
                self.gaps.append((round(a, 6), round(b, 6)))
            for w in self.windows:
                if a < w.t_end_s and b > w.t_start_s:
                    self.uncovered.add(w.name)
        self.first = float(t[0]) if self.first is None else self.first
        self.last = float(t[-1])
        self.samples += int(t.size)

    def finish(self, duration_s: float) -> dict[str, Any]:
        first = self.first if self.first is not None else float("nan")
        last = self.last if self.last is not None else float("nan")
        for w in self.windows:
            if not (first <= w.t_start_s + self.period and last >= w.t_end_s - self.period):
                self.uncovered.add(w.name)
        expected = int(round(duration_s / self.period))
        return {"t_first_s": self.first, "t_last_s": self.last, "samples": self.samples,
                "expected_samples": expected, "missing_samples": self.missing + max(0, expected - self.samples
                                                                                    - self.missing),
                "gaps_s": self.gaps, "duplicate_stamps": self.duplicates,
                "windows_not_covered": sorted(self.uncovered)}


def analyze_log(path: Path, scenario: object, node_id: int, t0: float | None,
                t0_after_first_frame_s: float | None = None, *, t0_rule: str | None = None,
                sinks: Sequence[object] = (), keep: str = "all", check_scenario: bool = True) -> LogAnalysis:
    """Stream ``path``, rebuild the series from scenario time zero on and compute the scenario's metrics.

    ``scenario`` is a :class:`host.scenario.Scenario`. ``t0`` / ``t0_after_first_frame_s`` come from
    the caller (rule ``t0_rule``, default "given" / "meta"); with neither, t0 is derived from the log.
    ``sinks`` get the series chunk by chunk; ``keep`` is "all" or "windows" (only the metric windows'
    samples in the result). Raises ScenarioMismatchError when the host's setpoints in the log do not
    follow the scenario (``check_scenario``).
    """
    from host.analysis.evaluate import evaluate
    from host.scenario import speed_reference

    path = Path(path)
    if not path.is_file():
        raise HostError(f"{path}: no such log file")
    cls = _Classifier(node_id)
    duration = float(getattr(scenario, "duration_s", float("inf")))
    period = (cls.codec.message("TelemetrySpeed").cycle_time or 1) * 1e-3
    margin = 0.25 * period
    if t0_after_first_frame_s is not None:
        rule = t0_rule or "meta"
    elif t0 is not None:
        rule = t0_rule or "given"
    else:
        t0 = _playback_start(path, cls)
        rule = "log: first BenchNoise after enable" if t0 is not None else "log: first telemetry"
    stats = DecodedLog()
    cover = _Coverage(scenario, period)
    carry: dict[str, tuple[np.ndarray, dict[str, np.ndarray]]] = {}
    kept: list[dict[str, np.ndarray]] = []
    worst: tuple[float, float, float, float] | None = None  # (deviation, t, sent, reference)
    counts: dict[str, int] = {}
    last_grid = -np.inf
    for block in read_blocks(path):
        if stats.first_timestamp is None and len(block):
            stats.first_timestamp = float(block.t[0])
            if t0_after_first_frame_s is not None:
                t0 = stats.first_timestamp + t0_after_first_frame_s
        stats.frames += len(block)
        by_name, other, bad = cls.split(block)
        stats.other_nodes += other
        stats.undecodable += bad
        for name, frames in by_name.items():
            counts[name] = counts.get(name, 0) + len(frames)
        decoded = {name: (by_name[name].t, {s: cls.decode(name, by_name[name], s) for s in _FIELDS[name]})
                   for name in _FIELDS if name in by_name}
        if t0 is None and "TelemetrySpeed" in decoded:
            t0 = float(decoded["TelemetrySpeed"][0][0]) - period  # the first sample ends the first slice
        if t0 is None:
            continue
        t0 = round(t0, 6)
        if check_scenario and "SpeedSetpoint" in decoded:
            worst = _setpoint_deviation(scenario, speed_reference, decoded["SpeedSetpoint"], t0, duration, worst)
        held = {}
        for name in ("TelemetryCurrent", "TelemetryVoltage", "BenchStatus"):
            parts = [p for p in (carry.get(name), decoded.get(name)) if p is not None]
            if parts:
                held[name] = (np.concatenate([p[0] for p in parts]),
                              {s: np.concatenate([p[1][s] for p in parts]) for s in _FIELDS[name]})
                carry[name] = (held[name][0][-1:], {s: v[-1:] for s, v in held[name][1].items()})
        if "TelemetrySpeed" not in decoded:
            continue
        grid, speed = decoded["TelemetrySpeed"]
        inside = (grid > t0 + margin) & (grid <= t0 + duration + margin)
        increasing = inside & (grid > np.maximum.accumulate(np.concatenate([[last_grid], grid]))[:-1])
        cover.duplicates += int((inside & ~increasing).sum())
        if not increasing.any():
            continue
        grid_in = grid[increasing]
        last_grid = float(grid_in[-1])
        chunk = _series_chunk(grid_in, t0, {k: v[increasing] for k, v in speed.items()}, held)
        cover.add(chunk["t"])
        for sink in sinks:
            sink.add(chunk)  # type: ignore[attr-defined]
        if keep == "all":
            kept.append(chunk)
        else:
            sel = np.zeros(chunk["t"].size, dtype=bool)
            for w in getattr(scenario, "windows", ()):
                sel |= (chunk["t"] >= w.t_start_s - 1e-9) & (chunk["t"] <= w.t_end_s + 1e-9)
            if sel.any():
                kept.append({k: v[sel] for k, v in chunk.items()})
    stats.counts = counts
    if counts.get("TelemetrySpeed", 0) == 0:
        raise HostError(f"{path}: no TelemetrySpeed frames of node {node_id} "
                        f"({stats.frames} frames read, {stats.other_nodes} of other nodes or ids)")
    if worst is not None and worst[0] > SETPOINT_TOLERANCE_RAD_S:
        name = getattr(scenario, "name", "?")
        raise ScenarioMismatchError(
            f"{path}: the log is not of scenario {name!r}: at t = {worst[1]:.3f} s the host sent "
            f"SpeedRef {worst[2]:g} rad/s, the scenario's reference is {worst[3]:g} rad/s; give the scenario "
            "the log was recorded with")
    if cover.samples < 2:
        raise HostError(f"{path}: fewer than two telemetry samples inside the run (t0 {t0} by rule {rule!r})")
    series = ({k: np.concatenate([c[k] for c in kept]) for k in _SERIES_KEYS} if kept
              else {k: np.zeros(0) for k in _SERIES_KEYS})
    coverage = cover.finish(duration)
    metrics = evaluate(scenario, series) if series["t"].size >= 2 else dict.fromkeys(_metric_keys())  # type: ignore[arg-type]
    for w in getattr(scenario, "windows", ()):
        if w.name in coverage["windows_not_covered"]:
            for key in w.metrics:
                metrics[key] = None
    return LogAnalysis(series, metrics, stats, float(t0), rule, coverage)  # type: ignore[arg-type]


def _metric_keys() -> tuple[str, ...]:
    from host.analysis.metrics import METRIC_KEYS

    return METRIC_KEYS


def _setpoint_deviation(scenario: Any, speed_reference: Any, setpoints: tuple[np.ndarray, dict[str, np.ndarray]],
                        t0: float, duration: float, worst: tuple[float, float, float, float] | None
                        ) -> tuple[float, float, float, float] | None:
    """Largest distance of a sent SpeedRef from the scenario's reference within ± 2 slices of its time."""
    times, values = setpoints
    t = times - t0
    inside = (t >= -1e-9) & (t < duration - 1e-9)
    if not inside.any():
        return worst
    t, sent = t[inside], values["SpeedRef"][inside]
    refs = np.stack([speed_reference(scenario, np.clip(t + d, 0.0, None))[0] for d in (-2e-3, 0.0, 2e-3)])
    lo, hi = refs.min(axis=0) - 0.0005, refs.max(axis=0) + 0.0005
    dev = np.maximum(lo - sent, sent - hi).clip(min=0.0)
    i = int(np.argmax(dev))
    if worst is None or dev[i] > worst[0]:
        return float(dev[i]), float(t[i]), float(sent[i]), float(refs[1][i])
    return worst
