"""Benchmark of the compiled tick: real-time factor and tick-time percentiles of one drive."""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from firmware_sim.config import DriveCfg
from firmware_sim.drive import Drive


@dataclass(frozen=True, slots=True)
class BenchResult:
    """Figures of one benchmark run (wall-clock time on this machine)."""

    rtf: float
    ticks_per_s: float
    tick_us_p50: float
    tick_us_p99: float
    simulated_s: float
    slice_ticks: int
    controller: str
    precision: str

    def as_dict(self) -> dict[str, float | int | str]:
        return {"rtf": self.rtf, "ticks_per_s": self.ticks_per_s, "tick_us_p50": self.tick_us_p50,
                "tick_us_p99": self.tick_us_p99, "simulated_s": self.simulated_s, "slice_ticks": self.slice_ticks,
                "controller": self.controller, "precision": self.precision}


def run_bench(simulated_s: float = 5.0, controller: str = "ptasmsc-v2", cfg: DriveCfg | None = None,
              slice_ticks: int = 10) -> BenchResult:
    """Run a 200 rad/s step for ``simulated_s`` seconds in slices of ``slice_ticks`` ticks.

    Each slice is timed; tick times are slice time / slice_ticks (1 ms slices at 10 kHz, as the
    real-time pacing runs them). The first slice after construction compiles (or loads the cache)
    and is excluded.
    """
    cfg = cfg or DriveCfg()
    drive = Drive(cfg=cfg, controller=controller)
    drive.enable()
    drive.run(slice_ticks, 200.0)  # warm-up: JIT compile or cache load
    n_slices = max(1, int(round(simulated_s * cfg.tick_hz / slice_ticks)))
    ref = np.full(slice_ticks, 200.0)
    zeros = np.zeros(slice_ticks)
    durations = np.empty(n_slices)
    clock = time.perf_counter_ns
    start = clock()
    for i in range(n_slices):
        t0 = clock()
        drive.run(slice_ticks, ref, zeros, zeros)
        durations[i] = clock() - t0
    wall = (clock() - start) * 1e-9
    ticks = n_slices * slice_ticks
    per_tick_us = durations / slice_ticks * 1e-3
    return BenchResult(
        rtf=ticks * cfg.T_s / wall, ticks_per_s=ticks / wall, tick_us_p50=float(np.percentile(per_tick_us, 50)),
        tick_us_p99=float(np.percentile(per_tick_us, 99)), simulated_s=ticks * cfg.T_s, slice_ticks=slice_ticks,
        controller=controller, precision=cfg.precision)
