"""Run many (scenario, controller, overrides) simulations in parallel worker processes.

Workers receive only a :class:`RunSpec` (a scenario *path*, names and a few overrides) and send back
a :class:`RunOutput`: the metrics, the drive settings and, when asked for, a decimated float32
series (full rate inside the figure's zoom windows, every ``decimate``-th sample elsewhere). That
keeps the inter-process traffic to a few hundred kB per figure run. The numba kernels are cached on
disk, so a fresh worker loads them in about a second instead of compiling.
"""

from __future__ import annotations

import multiprocessing
import os
import sys
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass
from functools import lru_cache

import numpy as np
from tqdm import tqdm

FIGURE_KEYS: tuple[str, ...] = ("t", "omega_ref", "omega", "i_q", "i_q_ref", "T_e", "T_L", "T_L_hat")
"""Signals kept for the figures."""


@dataclass(frozen=True, slots=True)
class RunSpec:
    """One simulation to run.

    Parameters
    ----------
    case : str
        Scenario name (for the report).
    path : str
        Scenario TOML file the worker loads.
    controller : str
        Speed controller name.
    variant : str
        Label of the drive-setting variant ("base" for the scenario as written).
    overrides : tuple of (str, object)
        DriveCfg overrides on top of the scenario's ``[drive]`` table.
    keep_series : bool
        Return a decimated series for the figures.
    zooms : tuple of (float, float)
        Time windows (s) kept at the full sample rate.
    decimate : int
        Keep every this many samples outside the zoom windows.
    """

    case: str
    path: str
    controller: str
    variant: str = "base"
    overrides: tuple[tuple[str, object], ...] = ()
    keep_series: bool = False
    zooms: tuple[tuple[float, float], ...] = ()
    decimate: int = 5


@dataclass(slots=True)
class RunOutput:
    """What a worker sends back for one :class:`RunSpec`."""

    spec: RunSpec
    settings: dict[str, object]
    metrics: dict[str, float | None]
    series: dict[str, np.ndarray] | None = None
    elapsed_s: float = 0.0


@lru_cache(maxsize=64)
def _scenario(path: str):
    from host.scenario import load_scenario

    return load_scenario(path)


def _decimated(series: dict[str, np.ndarray], zooms: Sequence[tuple[float, float]], step: int
               ) -> dict[str, np.ndarray]:
    t = np.asarray(series["t"])
    keep = np.zeros(t.size, dtype=bool)
    keep[:: max(1, step)] = True
    for t0, t1 in zooms:
        keep |= (t >= t0) & (t <= t1)
    if t.size:
        keep[-1] = True
    return {k: np.asarray(series[k])[keep].astype(np.float32) for k in FIGURE_KEYS if k in series}


def run_one(spec: RunSpec) -> RunOutput:
    """Run one spec in this process (what each worker does)."""
    from host.simulate import simulate

    t0 = time.perf_counter()
    sc = _scenario(spec.path)
    result = simulate(sc, spec.controller, dict(spec.overrides))
    series = _decimated(dict(result.series), spec.zooms, spec.decimate) if spec.keep_series else None
    settings = {"drive": asdict(result.cfg), "overrides": dict(spec.overrides)}
    return RunOutput(spec=spec, settings=settings, metrics=dict(result.metrics), series=series,
                     elapsed_s=time.perf_counter() - t0)


def run_all(specs: Sequence[RunSpec], jobs: int | None = None, progress: bool = True) -> list[RunOutput]:
    """Run every spec, in parallel over ``jobs`` processes (default: all cores); results in spec order.

    ``jobs`` = 1 runs in this process (no pool). The progress bar goes to stderr.
    """
    jobs = max(1, jobs or os.cpu_count() or 1)
    bar = tqdm(total=len(specs), desc="repro runs", unit="run", file=sys.stderr, disable=not progress,
               dynamic_ncols=True)
    out: list[RunOutput | None] = [None] * len(specs)
    try:
        if jobs == 1 or len(specs) <= 1:
            for i, spec in enumerate(specs):
                out[i] = run_one(spec)
                bar.update()
        else:
            # spawn: no fork of a process that already holds threads (tqdm's monitor, numba)
            ctx = multiprocessing.get_context("spawn")
            with ProcessPoolExecutor(max_workers=min(jobs, len(specs)), mp_context=ctx) as pool:
                futures = {pool.submit(run_one, spec): i for i, spec in enumerate(specs)}
                for fut in as_completed(futures):
                    out[futures[fut]] = fut.result()
                    bar.update()
    finally:
        bar.close()
    return [o for o in out if o is not None]
