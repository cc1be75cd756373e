"""Run many (scenario, controller, overrides) simulations, and draw the figures, over several processes.

Workers receive only a :class:`RunSpec` (a scenario *path*, names and a few overrides) and send back
a :class:`RunOutput`: the metrics, the drive settings and, when asked for, a decimated float32
series (full rate inside the figure's zoom windows, every ``decimate``-th sample elsewhere). That
keeps the inter-process traffic to a few hundred kB per figure run. The numba kernels are cached on
disk, so a fresh worker loads them in about a second instead of compiling.

This process works too: it takes tasks from the back of the list while the workers take them from
the front; if the list is empty before any worker has answered (still starting), it runs the
tasks they hold as well (they are deterministic; the first result is kept) and the late workers are
stopped. So a worker that is slow to start never holds the run up. How many processes pay for
themselves is decided by :func:`choose_jobs`: a process costs about ``WORKER_START_S`` to start,
and only idle cores make a second one faster.
"""

from __future__ import annotations

import multiprocessing
import os
import sys
import time
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import asdict, dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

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


WORKER_START_S = 1.5
"""Wall time for a spawned worker to import numpy, numba, the host and load the numba cache (s),
measured on a 2-core machine."""
TICK_COST_S = 0.5e-6
"""Time of one simulated tick in a report run, with the tick log and the metrics (s)."""
FIGURE_COST_S = 0.6
"""Time to draw one report figure with matplotlib (s)."""


def estimate_work_s(specs: Sequence[RunSpec], n_figures: int = 0) -> float:
    """Serial time (s) of the runs and the figures, from the scenarios' durations."""
    from host.simulate import drive_cfg_for

    ticks = 0.0
    for spec in specs:
        sc = _scenario(spec.path)
        ticks += sc.duration_s * drive_cfg_for(sc, dict(spec.overrides)).tick_hz
    return ticks * TICK_COST_S + n_figures * FIGURE_COST_S


def usable_cores() -> int:
    """Cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def choose_jobs(work_s: float, cores: int | None = None, load: float | None = None) -> int:
    """Processes (this one included) that finish ``work_s`` seconds of work soonest.

    An extra process helps only on a core no one else is using (``cores`` minus the 1-minute load
    average ``load``, this process taking one of them) and only if its share of the work is worth more
    than its start-up: each extra one needs 2 × WORKER_START_S of work. On a 2-core machine that the
    report's ~4 s of work has to itself: 2; on one busy with other work: 1.
    """
    cores = usable_cores() if cores is None else cores
    load = os.getloadavg()[0] if load is None else load
    spare_cores = int(cores - load - 0.5)  # idle cores besides the one this process takes, half a core counts
    extra = min(cores - 1, spare_cores, int(work_s / (2.0 * WORKER_START_S)))
    return 1 + max(0, extra)


def _draw_figure(name: str, series: dict[tuple[str, str], dict[str, np.ndarray]], path: str) -> str | None:
    """Draw figure ``name`` to ``path`` (through a temporary file: two processes may draw the same one)."""
    from host.report import figures as fg

    spec = next(f for f in fg.FIGURES if f.name == name)
    final = Path(path)
    tmp = final.with_name(f".{final.stem}.{os.getpid()}.tmp{final.suffix}")
    if fg.draw_figure(spec, series, tmp) is None:
        return None
    os.replace(tmp, final)
    return str(final)


def run_all(specs: Sequence[RunSpec], jobs: int | None = None, progress: bool = True) -> list[RunOutput]:
    """Run every spec over ``jobs`` processes (default: :func:`choose_jobs`); results in spec order.

    ``jobs`` = 1 runs in this process (no pool). The progress bar goes to stderr.
    """
    outputs, _ = run_report(specs, None, jobs=jobs, progress=progress)
    return outputs


def run_report(specs: Sequence[RunSpec], figure_dir: Path | None, jobs: int | None = None, progress: bool = True
               ) -> tuple[list[RunOutput], list[Path]]:
    """Run every spec, then draw every figure whose cases ran into ``figure_dir`` (None: no figures).

    Both phases share one pool of ``jobs`` − 1 workers besides this process; ``jobs`` None lets
    :func:`choose_jobs` decide from the estimated work, the cores and the load. Returns the outputs in
    spec order and the figure paths in ``figures.FIGURES`` order.
    """
    names: list[str] = []
    if figure_dir is not None:
        from host.report.figures import FIGURES

        names = [f.name for f in FIGURES]
    if jobs is None:
        jobs = choose_jobs(estimate_work_s(specs, len(names)))
    jobs = max(1, min(jobs, len(specs) + len(names)))
    bar = tqdm(total=len(specs) + len(names), desc=f"repro runs ({jobs} process{'es' if jobs > 1 else ''})",
               unit="task", file=sys.stderr, disable=not progress, dynamic_ncols=True)
    pool = None
    state = {"answered": False}
    try:
        if jobs > 1:
            # spawn: no fork of a process that already holds threads (tqdm's monitor, numba)
            pool = ProcessPoolExecutor(max_workers=jobs - 1, mp_context=multiprocessing.get_context("spawn"))
        outputs: list[RunOutput] = _execute([(run_one, (spec,)) for spec in specs], pool, jobs - 1, state,
                                            bar.update)
        figures: list[Path] = []
        if figure_dir is not None:
            series = {(o.spec.case, o.spec.controller): o.series for o in outputs if o.series is not None}
            from host.report.figures import FIGURES

            tasks = []
            for spec in FIGURES:
                cases = {p.case for p in spec.panels}
                mine = {k: v for k, v in series.items() if k[0] in cases}
                tasks.append((_draw_figure, (spec.name, mine, str(figure_dir / f"{spec.name}.png"))))
            figures = [Path(p) for p in _execute(tasks, pool, jobs - 1, state, bar.update) if p is not None]
    finally:
        if pool is not None:
            if not state["answered"]:  # workers still starting: everything is done here, do not wait for them
                for proc in list(getattr(pool, "_processes", {}).values()):
                    proc.terminate()
            pool.shutdown(wait=True, cancel_futures=True)
        bar.close()
    return outputs, figures


def _execute(tasks: Sequence[tuple[Callable[..., Any], tuple[Any, ...]]], pool: ProcessPoolExecutor | None,
             workers: int, state: dict[str, bool], done_one: Callable[[], object]) -> list[Any]:
    """Results of ``fn(*args)`` for every task, in order. The pool takes tasks from the front, this
    process from the back; with none left and no worker answered yet, this process runs theirs too."""
    n = len(tasks)
    results: list[Any] = [None] * n
    done = [False] * n
    front, back = 0, n - 1
    out: dict[Future[Any], int] = {}

    def finish(i: int, value: Any) -> None:
        if not done[i]:
            results[i], done[i] = value, True
            done_one()

    while not all(done):
        while pool is not None and len(out) < workers and front <= back:
            out[pool.submit(tasks[front][0], *tasks[front][1])] = front
            front += 1
        for fut in [f for f in out if f.done()]:
            i = out.pop(fut)
            if not done[i]:
                state["answered"] = True
                finish(i, fut.result())
        if front <= back:
            fn, args = tasks[back]
            back -= 1
            finish(back + 1, fn(*args))
            continue
        waiting = sorted((i for i in out.values() if not done[i]), reverse=True)
        if not waiting:
            continue
        if not state["answered"]:
            fn, args = tasks[waiting[0]]
            finish(waiting[0], fn(*args))
            continue
        wait(list(out), return_when=FIRST_COMPLETED)
    return results
