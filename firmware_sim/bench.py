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
    rtf_cpu: float
    ticks_per_s: float
    rtf_one_call: float
    tick_us_one_call: float
    tick_us_p50: float
    tick_us_p99: float
    simulated_s: float
    slice_ticks: int
    controller: str
    precision: str

    def as_dict(self) -> dict[str, float | int | str]:
        return {"rtf": self.rtf, "rtf_cpu": self.rtf_cpu, "ticks_per_s": self.ticks_per_s,
                "rtf_one_call": self.rtf_one_call, "tick_us_one_call": self.tick_us_one_call,
                "tick_us_p50": self.tick_us_p50,
                "tick_us_p99": self.tick_us_p99, "simulated_s": self.simulated_s, "slice_ticks": self.slice_ticks,
                "controller": self.controller, "precision": self.precision}


def run_bench(simulated_s: float = 5.0, controller: str = "ptasmsc-v2", cfg: DriveCfg | None = None,
              slice_ticks: int = 10) -> BenchResult:
    """Run a 200 rad/s step for ``simulated_s`` seconds in slices of ``slice_ticks`` ticks, then in one call.

    Sliced: each ``Drive.run(slice_ticks, 200.0)`` call is timed (1 ms slices at 10 kHz, scalar
    inputs, as the CAN node runs them); tick times are slice time / slice_ticks; the real-time
    factor is simulated time over the wall time of the whole loop (``rtf_cpu``: over the process's
    CPU time, which time slices lost to other processes on a shared machine do not inflate). One
    call: a second drive runs the same step as a single ``Drive.run`` (no slices, no per-call
    overhead), the compiled limit. The
    first call after construction compiles (or loads the cache) and is excluded.
    """
    cfg = cfg or DriveCfg()
    n_slices = max(1, int(round(simulated_s * cfg.tick_hz / slice_ticks)))
    ticks = n_slices * slice_ticks
    clock = time.perf_counter_ns
    drive = _started_drive(cfg, controller)
    start = clock()
    drive.run(ticks, 200.0)
    one_call = (clock() - start) * 1e-9
    drive = _started_drive(cfg, controller)
    durations = np.empty(n_slices)
    run = drive.run
    cpu_start = time.process_time_ns()
    start = clock()
    for i in range(n_slices):
        t0 = clock()
        run(slice_ticks, 200.0)
        durations[i] = clock() - t0
    wall = (clock() - start) * 1e-9
    cpu = (time.process_time_ns() - cpu_start) * 1e-9
    per_tick_us = durations / slice_ticks * 1e-3
    return BenchResult(
        rtf=ticks * cfg.T_s / wall, rtf_cpu=ticks * cfg.T_s / cpu, ticks_per_s=ticks / wall,
        rtf_one_call=ticks * cfg.T_s / one_call,
        tick_us_one_call=one_call / ticks * 1e6, tick_us_p50=float(np.percentile(per_tick_us, 50)),
        tick_us_p99=float(np.percentile(per_tick_us, 99)), simulated_s=ticks * cfg.T_s, slice_ticks=slice_ticks,
        controller=controller, precision=cfg.precision)


def _started_drive(cfg: DriveCfg, controller: str) -> Drive:
    drive = Drive(cfg=cfg, controller=controller)
    drive.run(1, 0.0)  # JIT compile or cache load, with the bridge still off
    drive.enable()
    return drive
