"""``simulate()`` for many runs at once: one compiled call per scenario segment for a whole batch of drives.

Each run is set up exactly as :func:`host.simulate.simulate` sets it up (``drive_cfg_for``,
``build_drive``, ``scenario_inputs``, the same segments between the scenario's parameter shifts), then
the drives' records run together in :func:`firmware_sim.mcu.batch.run_drives` (the single drive's
compiled tick over an array of records, in parallel over numba's threads), and each run's metrics come
from the same :func:`host.analysis.evaluate.evaluate`. So a batch of one is ``simulate`` bit for bit.

Memory: the full-rate tick log of one batch only (batch size × ticks × 13 float64, e.g. 8 runs of
Case 2: 5 MB); it is dropped once the batch's metrics are computed.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from itertools import pairwise

import numpy as np

from firmware_sim.drive import Drive, PlantShift
from firmware_sim.errors import DriveError
from firmware_sim.mcu.batch import run_drives
from firmware_sim.mcu.layout import LOG_COLUMNS
from host.analysis.evaluate import evaluate
from host.errors import HostError
from host.scenario import Scenario
from host.simulate import SERIES_KEYS, build_drive, drive_cfg_for, scenario_inputs


@dataclass(frozen=True, slots=True)
class BatchRun:
    """One run's outcome: metrics (None if it diverged), the drive's fault code, and an error text."""

    metrics: Mapping[str, float | None] | None
    fault: int
    error: str = ""
    diverged: bool = False


def segments(sc: Scenario, n: int, tick_hz: int) -> list[tuple[int, int, PlantShift | None]]:
    """Tick ranges [a, b) of the run between parameter shifts, and the shift that starts each (None first)."""
    shifts = sorted(sc.param_shifts, key=lambda s: s.t_s)
    bounds = [0, *(min(n, int(round(s.t_s * tick_hz))) for s in shifts), n]
    out: list[tuple[int, int, PlantShift | None]] = []
    for i, (a, b) in enumerate(pairwise(bounds)):
        s = shifts[i - 1] if i > 0 else None
        out.append((a, b, None if s is None else PlantShift(R_s=s.R_s, L=s.L, psi_f=s.psi_f, J=s.J, B=s.B)))
    return out


def simulate_batch(items: Sequence[tuple[Scenario, str, Mapping[str, object]]]) -> list[BatchRun]:
    """Run every (scenario, controller, overrides) item; items with the same length, tick rate, precision
    and shift times run together in one compiled call per segment."""
    results: list[BatchRun | None] = [None] * len(items)
    groups: dict[tuple, list[tuple[int, Drive, np.ndarray]]] = {}
    for idx, (sc, controller, overrides) in enumerate(items):
        try:
            cfg = drive_cfg_for(sc, overrides)
            drive = build_drive(sc, controller, cfg)
        except (HostError, DriveError) as exc:
            results[idx] = BatchRun(None, 0, str(exc))
            continue
        n = int(round(sc.duration_s * cfg.tick_hz))
        t = np.arange(n) * cfg.T_s
        table = np.stack(scenario_inputs(sc, t), axis=1)
        key = (n, cfg.tick_hz, cfg.precision, tuple((a, b) for a, b, _ in segments(sc, n, cfg.tick_hz)))
        groups.setdefault(key, []).append((idx, drive, table))
    for (n, tick_hz, _, _), members in groups.items():
        _run_group(items, members, n, tick_hz, results)
    return [r if r is not None else BatchRun(None, 0, "not run") for r in results]


def _run_group(items, members, n: int, tick_hz: int, results: list[BatchRun | None]) -> None:
    drives = [d for _, d, _ in members]
    plans = [segments(items[idx][0], n, tick_hz) for idx, _, _ in members]  # same bounds, own factors
    records = np.concatenate([d._record for d in drives])  # the drives' own records, side by side
    tables = np.stack([tbl for _, _, tbl in members])
    alive = np.ones(len(members), dtype=bool)
    logs = []
    for s, (a, b, _) in enumerate(plans[0]):
        for i, d in enumerate(drives):  # Drive.set_plant_shift, on the record the batch runs
            shift = plans[i][s][2]
            if shift is not None:
                d._record[0] = records[i]
                d.set_plant_shift(shift)
                records[i] = d._record[0]
        if b > a:
            log, done = run_drives(records, tables[:, a:b])
            alive &= done == b - a
            logs.append(log)
    if len(logs) == 1:
        full = logs[0]
    else:
        full = np.concatenate(logs, axis=1) if logs else np.zeros((len(members), 0, len(LOG_COLUMNS)))
    for i, (idx, _, _) in enumerate(members):
        fault = int(records[i]["fs"]["fault"])
        if not alive[i]:
            results[idx] = BatchRun(None, fault, "plant state is not finite", diverged=True)
            continue
        series = {key: np.ascontiguousarray(full[i, :, LOG_COLUMNS.index(key)]) for key in SERIES_KEYS}
        results[idx] = BatchRun(evaluate(items[idx][0], series), fault)
