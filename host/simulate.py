"""Offline simulation: a scenario run on the firmware + plant with no bus, as fast as possible.

The run advances in chunks (1 s of drive time), so memory does not grow with the scenario's length:
each chunk's inputs are computed from the scenario, run, handed to the ``sinks`` (a file writer, a
plot envelope) and dropped, except the samples inside the scenario's metric windows, which the
metrics need at full rate. The protections of the drive act as over CAN: a latched fault ends the
run with :class:`DriveFaultError` naming it.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from itertools import pairwise
from typing import Protocol

import numpy as np

from firmware_sim.config import DriveCfg
from firmware_sim.core.faults import FAULT_NAMES
from firmware_sim.drive import Drive, NoiseCfg, PlantShift
from firmware_sim.mcu import layout
from firmware_sim.mcu.layout import LOG_COLUMNS
from host.analysis.evaluate import evaluate
from host.errors import HostError
from host.scenario import MetricWindow, Profiles, Scenario, base_load_torque, speed_reference
from host.settings import resolve_settings

SERIES_KEYS = ("t", "omega_ref", "omega", "omega_meas", "i_d", "i_q", "i_q_ref", "v_d", "v_q", "T_e", "T_L",
               "T_L_hat")
"""Time series of a run (SI units). ``omega`` is the true rotor speed, ``omega_meas`` the drive's."""

CHUNK_S = 1.0
"""Drive time run per call of the compiled loop (s)."""


_COLUMN = {key: LOG_COLUMNS.index(key) for key in SERIES_KEYS}


def fault_name(code: int) -> str:
    """The DBC's name of a fault code."""
    return FAULT_NAMES[code] if 0 <= code < len(FAULT_NAMES) else f"fault code {code}"


class DriveFaultError(HostError):
    """The drive's protections latched a fault during the run (the same faults as over CAN).

    Example scenarios:
    - ``--set overcurrent_trip_a=1`` trips OverCurrent at the first step;
    - a scenario that asks for more speed than ``overspeed_trip_rad_s``.
    """

    def __init__(self, code: int, t_s: float) -> None:
        self.code = code
        self.t_s = t_s
        super().__init__(f"the drive tripped with fault {fault_name(code)} at t = {t_s:.4f} s; the run is not valid")


class SeriesSink(Protocol):
    """Receives the run's series chunk by chunk."""

    def add(self, chunk: Mapping[str, np.ndarray]) -> None: ...


@dataclass(frozen=True)
class SimResult:
    """One run: what was run, the series and the metrics.

    ``series`` is every tick of the run when ``simulate(keep="all")`` (the default), or only the
    ticks inside the metric windows with ``keep="windows"`` (long runs: the rest went to the sinks).
    """

    scenario: Scenario
    controller: str
    cfg: DriveCfg
    series: Mapping[str, np.ndarray]
    metrics: Mapping[str, float | None]


def drive_cfg_for(sc: Scenario, overrides: Mapping[str, object] | None = None) -> DriveCfg:
    """DriveCfg from the defaults, then the scenario's ``[drive]`` table, then ``overrides``."""
    return resolve_settings(sc, overrides).cfg


def build_drive(sc: Scenario, controller: str, cfg: DriveCfg, template: Drive | None = None,
                into: np.ndarray | None = None) -> Drive:
    """A drive set up with the scenario's load model, noise and the chosen controller, enabled.

    ``template`` is a fresh ``Drive(cfg=cfg, controller=controller)`` to copy instead of building one
    (the same record, without recomputing the firmware's tuning: a sweep builds one per batch);
    ``into`` is the record slot of a batch the drive lives in (:meth:`Drive.copy`).
    """
    drive = Drive(cfg=cfg, controller=controller) if template is None else template.copy(into)
    if sc.sine_load is not None:
        drive.set_sine_load(sc.sine_load.amplitude_nm, sc.sine_load.freq_hz, sc.sine_load.t_s)
    if sc.cogging is not None:
        drive.set_cogging(sc.cogging.amplitudes_nm)
    drive.set_noise(NoiseCfg(sc.noise.speed_std_rad_s, sc.noise.current_std_a, sc.noise.seed))
    drive.enable()
    return drive


def scenario_inputs(sc: Scenario | Profiles, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-tick speed reference (rad/s), its rate (rad/s²) and base load torque (N·m) at times t."""
    ref, rate = speed_reference(sc, t)
    load = base_load_torque(sc, t)
    if sc.sine_load is not None:
        load = load + np.where(t >= sc.sine_load.t_s, sc.sine_load.offset_nm, 0.0)
    return ref, rate, load


def window_mask(windows: Sequence[MetricWindow], t: np.ndarray) -> np.ndarray:
    """True for the samples at times t (s) inside any of a scenario's metric windows (what evaluate reads)."""
    keep = np.zeros(t.shape, dtype=bool)
    for w in windows:
        keep |= (t >= w.t_start_s - 1e-9) & (t <= w.t_end_s + 1e-9)
    return keep


def segments(sc: Scenario, tick_hz: int, n: int, chunk_ticks: int | None = None
             ) -> list[tuple[int, int, PlantShift | None]]:
    """Tick ranges [a, b) of an n-tick run of ``sc``, cut at the scenario's parameter shifts (and every
    ``chunk_ticks`` if given), with the plant shift to apply before tick a (None: keep the plant as it is).

    A shift at t_s starts at tick round(t_s·tick_hz) (at most n); of shifts on the same tick the later one
    in time order wins. :func:`simulate` and the sweep's batch (host.sweep.batch) both run these.
    """
    shifts = sorted(sc.param_shifts, key=lambda s: s.t_s)
    starts = {min(n, int(round(s.t_s * tick_hz))): s for s in shifts}
    cuts = sorted({0, n, *starts, *(range(0, n, chunk_ticks) if chunk_ticks else ())})
    out: list[tuple[int, int, PlantShift | None]] = []
    for a, b in pairwise(cuts):
        s = starts.get(a)
        out.append((a, b, None if s is None else PlantShift(R_s=s.R_s, L=s.L, psi_f=s.psi_f, J=s.J, B=s.B)))
    return out


def _fault_time(log: np.ndarray, drive: Drive) -> float:
    """Time of the first tick from which the bridge stayed off (v_d = v_q = i_q* = 0 to the chunk's end)."""
    off = (log[:, _COLUMN["v_d"]] == 0) & (log[:, _COLUMN["v_q"]] == 0) & (log[:, _COLUMN["i_q_ref"]] == 0)
    on = np.flatnonzero(~off)
    first_off = on[-1] + 1 if on.size else 0
    return float(log[first_off, 0]) if first_off < len(log) else drive.time_s


def simulate(sc: Scenario, controller: str, overrides: Mapping[str, object] | None = None, *,
             sinks: Sequence[SeriesSink] = (), keep: str = "all",
             progress: Callable[[float], None] | None = None) -> SimResult:
    """Run ``sc`` with ``controller`` offline; returns the series and the scenario's metrics.

    ``overrides`` are command-line drive settings (defaults < scenario ``[drive]`` < these).
    ``sinks`` receive every tick, chunk by chunk. ``keep`` is ``"all"`` (the result holds every tick)
    or ``"windows"`` (only the ticks the metrics need: bounded memory for any length).
    ``progress`` is called with the drive seconds of each chunk done.
    Raises DriveFaultError if a protection trips (the sinks have the run up to then).
    """
    if keep not in ("all", "windows"):
        raise ValueError(f"keep must be 'all' or 'windows', got {keep!r}")
    cfg = drive_cfg_for(sc, overrides)
    drive = build_drive(sc, controller, cfg)
    n = int(round(sc.duration_s * cfg.tick_hz))
    kept: list[dict[str, np.ndarray]] = []
    for a, b, shift in segments(sc, cfg.tick_hz, n, max(1, int(round(CHUNK_S * cfg.tick_hz)))):
        if shift is not None:
            drive.set_plant_shift(shift)
        if b == a:
            continue
        t = np.arange(a, b) * cfg.T_s
        ref, rate, load = scenario_inputs(sc, t)
        log = drive.run(b - a, ref, rate, load, log=True)
        chunk = {key: log[:, col] for key, col in _COLUMN.items()}
        for sink in sinks:
            sink.add(chunk)
        sel = slice(None) if keep == "all" else window_mask(sc.windows, chunk["t"])
        part = {key: np.ascontiguousarray(v[sel]) for key, v in chunk.items()}
        if part["t"].size:
            kept.append(part)
        if drive.fault != layout.FAULT_NONE:
            raise DriveFaultError(drive.fault, _fault_time(log, drive))
        if progress is not None:
            progress((b - a) * cfg.T_s)
    series = ({key: np.concatenate([p[key] for p in kept]) for key in SERIES_KEYS} if kept
              else {key: np.zeros(0) for key in SERIES_KEYS})
    return SimResult(sc, controller, cfg, series, evaluate(sc, series))
