"""Offline simulation: a scenario run on the firmware + plant with no bus, as fast as possible."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace
from itertools import pairwise

import numpy as np

from firmware_sim.config import DriveCfg
from firmware_sim.drive import Drive, NoiseCfg, PlantShift
from firmware_sim.errors import ConfigError
from firmware_sim.mcu.layout import LOG_COLUMNS
from host.analysis.evaluate import evaluate
from host.errors import HostError
from host.scenario import Scenario, base_load_torque, drive_overrides, speed_reference

SERIES_KEYS = ("t", "omega_ref", "omega", "omega_meas", "i_d", "i_q", "i_q_ref", "v_d", "v_q", "T_e", "T_L",
               "T_L_hat")
"""Time series of a run (SI units). ``omega`` is the true rotor speed, ``omega_meas`` the drive's."""


@dataclass(frozen=True)
class SimResult:
    """One run: what was run, the per-tick time series and the metrics."""

    scenario: Scenario
    controller: str
    cfg: DriveCfg
    series: Mapping[str, np.ndarray]
    metrics: Mapping[str, float | None]
    fault: int = 0
    """The drive's latched fault code at the end (firmware_sim.mcu.layout.FAULT_*), 0 if none."""


def drive_cfg_for(sc: Scenario, overrides: Mapping[str, object] | None = None) -> DriveCfg:
    """DriveCfg from the defaults, then the scenario's ``[drive]`` table, then ``overrides``."""
    settings = {**drive_overrides(sc), **(overrides or {})}
    try:
        return replace(DriveCfg(), **settings)  # type: ignore[arg-type]
    except (ConfigError, TypeError) as exc:
        raise HostError(f"{sc.path}: drive settings: {exc}") from None


def build_drive(sc: Scenario, controller: str, cfg: DriveCfg) -> Drive:
    """A drive set up with the scenario's load model, noise and the chosen controller, enabled."""
    drive = Drive(cfg=cfg, controller=controller)
    if sc.sine_load is not None:
        drive.set_sine_load(sc.sine_load.amplitude_nm, sc.sine_load.freq_hz, sc.sine_load.t_s)
    if sc.cogging is not None:
        drive.set_cogging(sc.cogging.amplitudes_nm)
    drive.set_noise(NoiseCfg(sc.noise.speed_std_rad_s, sc.noise.current_std_a, sc.noise.seed))
    drive.enable()
    return drive


def scenario_inputs(sc: Scenario, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-tick speed reference (rad/s), its rate (rad/s²) and base load torque (N·m) at times t."""
    ref, rate = speed_reference(sc, t)
    load = base_load_torque(sc, t)
    if sc.sine_load is not None:
        load = load + np.where(t >= sc.sine_load.t_s, sc.sine_load.offset_nm, 0.0)
    return ref, rate, load


def simulate(sc: Scenario, controller: str, overrides: Mapping[str, object] | None = None) -> SimResult:
    """Run ``sc`` with ``controller`` offline; returns the series and the scenario's metrics."""
    cfg = drive_cfg_for(sc, overrides)
    drive = build_drive(sc, controller, cfg)
    n = int(round(sc.duration_s * cfg.tick_hz))
    t = np.arange(n) * cfg.T_s
    ref, rate, load = scenario_inputs(sc, t)
    shifts = sorted(sc.param_shifts, key=lambda s: s.t_s)
    bounds = [0, *(min(n, int(round(s.t_s * cfg.tick_hz))) for s in shifts), n]
    logs = []
    for i, (a, b) in enumerate(pairwise(bounds)):
        if i > 0:
            s = shifts[i - 1]
            drive.set_plant_shift(PlantShift(R_s=s.R_s, L=s.L, psi_f=s.psi_f, J=s.J, B=s.B))
        if b > a:
            logs.append(drive.run(b - a, ref[a:b], rate[a:b], load[a:b], log=True))
    log = np.concatenate(logs) if logs else np.zeros((0, len(LOG_COLUMNS)))
    series = {key: np.ascontiguousarray(log[:, LOG_COLUMNS.index(key)]) for key in SERIES_KEYS}
    return SimResult(sc, controller, cfg, series, evaluate(sc, series), drive.fault)
