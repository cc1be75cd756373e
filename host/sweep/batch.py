"""``simulate()`` for many runs at once: one compiled call per scenario segment for a whole batch of drives.

Each run is set up as :func:`host.simulate.simulate` sets it up: the same settings (``drive_cfg_for``), the
same drive (``build_drive``, here from one template ``Drive`` per controller and settings, copied into the
batch's record array with :meth:`Drive.copy`), the same inputs (``scenario_inputs``; runs with the same
speed profile and loads share one table) and the same segments between the scenario's parameter shifts
(:func:`host.simulate.segments`). The drives' records then run together in
:func:`firmware_sim.mcu.batch.run_drives` (the single drive's compiled tick over an array of records, in
parallel over numba's threads), and the group's metrics come from the compiled kernels that
:func:`host.analysis.evaluate.evaluate` runs, in one call for the whole group
(:func:`host.analysis.evaluate.evaluate_batch`). So a batch of one is ``simulate`` bit for bit.

Memory: the batch keeps only what ``evaluate`` reads, the signals its metrics need
(:func:`host.analysis.evaluate.signals_needed`) at the ticks inside the scenario's metric windows, e.g.
16 runs of Case 2 (t, ω*, ω, i_q): 16 × 4 × 6000 ticks × 8 B = 3.1 MB; it is dropped once the metrics are computed.

A batch is prepared (:class:`Batch`, Python), run (:meth:`Batch.run`, compiled: the ticks, then the
metrics; the GIL is released meanwhile) and turned into results (:meth:`Batch.results`, a dict per run,
Python) in three steps, so that a caller can overlap one batch's compiled work with the Python work of
others (host.sweep.engine.run_local).
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from firmware_sim.config import DriveCfg
from firmware_sim.drive import Drive, PlantShift
from firmware_sim.errors import DriveError
from firmware_sim.mcu.batch import BatchLog, run_drives
from host.analysis.evaluate import batch_metric_values, batch_metrics_from, signals_needed
from host.errors import HostError
from host.scenario import MetricWindow, Profiles, Scenario
from host.simulate import build_drive, drive_cfg_for, scenario_inputs, segments, window_mask

Item = tuple[Scenario, str, Mapping[str, object]]
"""(scenario, controller, DriveCfg overrides) of one run, as ``simulate(sc, controller, overrides)``."""


@dataclass(frozen=True, slots=True)
class BatchRun:
    """One run's outcome: metrics (None if it diverged), the drive's fault code, and an error text."""

    metrics: Mapping[str, float | None] | None
    fault: int
    error: str = ""
    diverged: bool = False


@dataclass
class _Member:
    idx: int
    sc: Scenario
    drive: Drive | None
    plan: list[tuple[int, int, PlantShift | None]]


@dataclass
class _Group:
    """Runs of the same length, tick rate, precision, segment bounds and metric windows: one kernel call
    per segment."""

    n: int
    T_s: float
    signals: tuple[str, ...]
    template_dtype: np.dtype
    members: list[_Member] = field(default_factory=list)
    tables: list[np.ndarray] = field(default_factory=list)
    which: list[int] = field(default_factory=list)
    table_of: dict[Profiles, int] = field(default_factory=dict)
    live: np.ndarray | None = None
    """After Batch.run: which members ran to the end (set up, not diverged)."""
    computed: np.ndarray | None = None
    """After Batch.run: their metric values (host.analysis.evaluate.batch_metric_values)."""


@lru_cache(maxsize=32)
def _kept_ticks(windows: tuple[MetricWindow, ...], n: int, T_s: float) -> np.ndarray:
    """Ticks whose samples evaluate may read: inside a metric window, widened by one tick each side (a
    superset of every window's own selection, whatever the rounding of t at a window's edge). Read-only,
    cached: a sweep's batches share it."""
    inside = window_mask(windows, np.arange(n) * T_s)
    keep = inside.copy()
    keep[1:] |= inside[:-1]
    keep[:-1] |= inside[1:]
    keep.setflags(write=False)
    return keep


@lru_cache(maxsize=32)
def _input_table(profiles: Profiles, n: int, T_s: float) -> np.ndarray:
    """(n, 3) per-tick inputs of the profiles (layout.INPUT_COLUMNS, ``scenario_inputs`` at ticks 0..n-1).
    Read-only, cached: a sweep's batches share one table per profile."""
    table = np.stack(scenario_inputs(profiles, np.arange(n) * T_s), axis=1)
    table.setflags(write=False)
    return table


@dataclass
class SetupCache:
    """Drive settings and template drives made for batches, for the batches that follow to reuse (a caller
    running many batches of one sweep keeps one: host.sweep.engine.run_local). Each (scenario settings,
    overrides) gets its DriveCfg once, each (controller, DriveCfg) its template ``Drive`` once (~0.5 ms
    together); templates are only copied, never run. Holds at most ``limit`` of each (least recently used
    go first), so a sweep that varies a drive setting per run does not grow it without bound."""

    limit: int = 64
    cfgs: OrderedDict[tuple, DriveCfg | HostError | DriveError] = field(default_factory=OrderedDict)
    templates: OrderedDict[tuple[str, DriveCfg], Drive | DriveError] = field(default_factory=OrderedDict)

    def get(self, cache: OrderedDict, key: tuple, make):
        """cache[key], made once by make(); an error of make() is kept and raised again for the same key."""
        if key in cache:
            cache.move_to_end(key)
        else:
            try:
                cache[key] = make()
            except (HostError, DriveError) as exc:
                cache[key] = exc
            if len(cache) > self.limit:
                cache.popitem(last=False)
        value = cache[key]
        if isinstance(value, HostError | DriveError):
            raise value
        return value


class Batch:
    """Runs of ``items`` set up for the batch kernel. ``Batch(items).run().results()`` is
    ``[simulate(*item).metrics ...]`` as :class:`BatchRun` (never raising for one run's error).
    ``cache``: settings and template drives shared with earlier batches (a new one if None)."""

    def __init__(self, items: Sequence[Item], cache: SetupCache | None = None) -> None:
        self.items = list(items)
        self._results: list[BatchRun | None] = [None] * len(self.items)
        cache = SetupCache() if cache is None else cache
        groups: dict[tuple, _Group] = {}
        pending: list[tuple[_Group, int, str, DriveCfg, Drive, list]] = []
        for idx, (sc, controller, overrides) in enumerate(self.items):
            try:
                cfg = cache.get(cache.cfgs, (sc.drive, tuple(sorted(overrides.items()))),
                                lambda sc=sc, o=overrides: drive_cfg_for(sc, o))
                template = cache.get(cache.templates, (controller, cfg),
                                     lambda cfg=cfg, c=controller: Drive(cfg=cfg, controller=c))
            except (HostError, DriveError) as exc:
                self._results[idx] = BatchRun(None, 0, str(exc))
                continue
            n = int(round(sc.duration_s * cfg.tick_hz))
            plan = segments(sc, cfg.tick_hz, n)
            signals = signals_needed(sc)
            key = (n, cfg.tick_hz, cfg.T_s, cfg.precision, tuple((a, b) for a, b, _ in plan), sc.windows, signals)
            group = groups.get(key)
            if group is None:
                group = groups[key] = _Group(n, cfg.T_s, signals, template.record.dtype)
            pending.append((group, idx, controller, cfg, template, plan))
        self._groups = list(groups.values())
        self._setup(pending)

    def _setup(self, pending: list) -> None:
        """Every group's record array, drives in it, shared input tables and log."""
        slots: dict[int, int] = {}
        for group, *_ in pending:
            slots[id(group)] = slots.get(id(group), 0) + 1
        self._records = {id(g): np.zeros(slots.get(id(g), 0), g.template_dtype) for g in self._groups}
        for group, idx, controller, cfg, template, plan in pending:
            sc = self.items[idx][0]
            records = self._records[id(group)]
            slot = len(group.members)
            try:
                drive = build_drive(sc, controller, cfg, template, records[slot:slot + 1])
            except (HostError, DriveError) as exc:
                self._results[idx] = BatchRun(None, 0, str(exc))
                drive = None
            group.members.append(_Member(idx, sc, drive, plan))
            profiles = sc.profiles
            if profiles not in group.table_of:
                group.table_of[profiles] = len(group.tables)
                group.tables.append(_input_table(profiles, group.n, group.T_s))
            group.which.append(group.table_of[profiles])
        self._logs = {}
        for g in self._groups:
            keep = _kept_ticks(g.members[0].sc.windows, g.n, g.T_s)
            log = BatchLog(len(g.members), g.n, ("t", *g.signals), keep)
            for i, mem in enumerate(g.members):
                if mem.drive is None:
                    log.done[i] = -1  # not set up: the kernel skips it
            self._logs[id(g)] = log

    def run(self, in_parallel: bool = True) -> Batch:
        """Run every group's drives through their segments, then compute their metrics (compiled, no GIL
        held): in parallel over drives on numba's threads, or with ``in_parallel=False`` on the calling
        thread alone (host.sweep.engine runs one batch per thread of its own). The results are the same."""
        for g in self._groups:
            records, log = self._records[id(g)], self._logs[id(g)]
            tables = np.stack(g.tables)
            which = np.asarray(g.which, dtype=np.int64)
            for s, (a, b, _) in enumerate(g.members[0].plan):
                for mem in g.members:  # this run's own shift factors, on its drive (a view into records)
                    shift = mem.plan[s][2]
                    if shift is not None and mem.drive is not None:
                        mem.drive.set_plant_shift(shift)
                run_drives(records, tables, which, a, b, log, in_parallel)
            g.live = np.array([mem.drive is not None and log.done[i] >= g.n for i, mem in enumerate(g.members)],
                              dtype=bool)
            g.computed = batch_metric_values([mem.sc for mem in g.members], log.values, log.columns, g.live,
                                             in_parallel)
        return self

    def results(self) -> list[BatchRun]:
        """Each item's outcome, in order (after :meth:`run`): the metrics as dicts
        (:func:`host.analysis.evaluate.batch_metrics_from`), a diverged run as such."""
        for g in self._groups:
            log = self._logs[id(g)]
            metrics = batch_metrics_from([mem.sc for mem in g.members], g.computed, log.values, log.columns, g.live)
            for i, mem in enumerate(g.members):
                if mem.drive is None:
                    continue
                if not g.live[i]:
                    self._results[mem.idx] = BatchRun(None, mem.drive.fault, "plant state is not finite",
                                                      diverged=True)
                    continue
                self._results[mem.idx] = BatchRun(metrics[i], mem.drive.fault)
        self._records.clear()
        self._logs.clear()
        return [r if r is not None else BatchRun(None, 0, "not run") for r in self._results]


def simulate_batch(items: Sequence[Item]) -> list[BatchRun]:
    """Run every (scenario, controller, overrides) item; items with the same length, tick rate, precision,
    shift times and windows run together in one compiled call per segment."""
    return Batch(items).run().results()
