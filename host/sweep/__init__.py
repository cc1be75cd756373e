"""Robustness sweeps: Monte Carlo and full-factorial grids over plants, loads, noise and sensors.

:func:`run_sweep` runs a scenario for many plants and controllers and writes rows.csv, summary.json,
report.md and figures to a folder (``pmsm-host sweep``; docs in README.md, "Robustness sweeps").
"""

from __future__ import annotations

import json
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from host.errors import HostError
from host.scenario import load_scenario
from host.sweep.engine import DEFAULT_BATCH_SIZE, run_dask, run_local
from host.sweep.results import (
    RowWriter,
    Spec,
    columns,
    default_spec,
    report_markdown,
    scenario_metrics,
    summarise,
    write_summary,
)
from host.sweep.run import SweepSpec, check_applicable, run_inputs
from host.sweep.space import Space

__all__ = ["SweepOutcome", "SweepSpec", "run_sweep", "sweep_spec_from_dir"]

SPEC_FILE = "sweep.json"
"""The sweep's definition in its output folder (what ``--from-sweep`` reads)."""


@dataclass
class SweepOutcome:
    """What :func:`run_sweep` wrote and measured."""

    out: Path
    rows: list[dict[str, Any]]
    summary: dict[str, Any]
    spec: Spec
    elapsed_s: float
    figures: list[Path] = field(default_factory=list)


def _space_json(space: Space) -> dict[str, Any]:
    return {"grid": [[k, list(v)] for k, v in space.grid],
            "vary": [[k, d.kind, list(d.params)] for k, d in space.vary],
            "runs": space.runs, "seed": space.seed}


def _portable(path: Path) -> str:
    """The path relative to the working directory when it is below it (a committed sweep stays valid in
    another checkout), else absolute."""
    try:
        return path.relative_to(Path.cwd().resolve()).as_posix()
    except ValueError:
        return str(path)


def sweep_spec_from_dir(directory: Path) -> SweepSpec:
    """The SweepSpec of a sweep folder written by :func:`run_sweep`."""
    from host.sweep.space import Dist

    path = directory / SPEC_FILE
    try:
        d = json.loads(path.read_text(encoding="utf-8"))
        space = Space(tuple((k, tuple(v)) for k, v in d["space"]["grid"]),
                      tuple((k, Dist(kind, tuple(p))) for k, kind, p in d["space"]["vary"]),
                      int(d["space"]["runs"]), int(d["space"]["seed"]))
        return SweepSpec(d["scenario_path"], tuple(d["controllers"]), space)
    except FileNotFoundError:
        raise HostError(f"--from-sweep {directory}: no {SPEC_FILE} (not a sweep output folder)") from None
    except (ValueError, KeyError, TypeError) as exc:
        raise HostError(f"{path}: not a valid sweep definition: {exc}") from None


def run_sweep(scenario_path: Path, controllers: Sequence[str], space: Space, out: Path, *,
              spec_limits: dict[str, float] | None = None, jobs: int = 1, batch_size: int = DEFAULT_BATCH_SIZE,
              scheduler: str | None = None, progress: bool = True, figures: bool = True,
              command: str = "") -> SweepOutcome:
    """Run the sweep, write its folder, return the outcome. Runs that fault or diverge are rows too."""
    sc = load_scenario(scenario_path)
    check_applicable(sc, space.keys)
    spec = SweepSpec(str(Path(scenario_path).resolve()), tuple(controllers), space)
    run_inputs(spec, 0)  # the scenario accepts the inputs' form before any worker starts
    out.mkdir(parents=True, exist_ok=True)
    header = {"scenario": sc.name, "scenario_path": _portable(Path(spec.scenario_path)),
              "controllers": list(controllers), "space": _space_json(space), "command": command}
    (out / SPEC_FILE).write_text(json.dumps(header, indent=2) + "\n", encoding="utf-8")
    writer = RowWriter(out, columns(space.keys))
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=spec.n_rows, unit="run", desc=f"sweep {sc.name}", smoothing=0.1)

    def on_batch(rows: list[dict[str, Any]]) -> None:
        writer.add(rows)
        if bar is not None:
            bar.update(len(rows))

    t0 = time.perf_counter()
    try:
        if scheduler:
            run_dask(spec, on_batch, scheduler, batch_size)
            engine = f"Dask scheduler {scheduler}, batches of {batch_size}"
        else:
            run_local(spec, on_batch, jobs, batch_size)
            engine = f"this process, {jobs} lane{'s' if jobs > 1 else ''}, batches of {batch_size}"
    finally:
        if bar is not None:
            bar.close()
    elapsed = time.perf_counter() - t0
    rows = writer.finish()
    limits = default_spec(sc, spec_limits or {})
    metrics = scenario_metrics(sc)
    summary = summarise(rows, controllers, space.keys, metrics, limits)
    inputs = ", ".join([*(f"{k} in {{{', '.join(f'{x:g}' for x in v)}}}" for k, v in space.grid),
                        *(f"{k} ~ {d.kind}({', '.join(f'{x:g}' for x in d.params)})" for k, d in space.vary)])
    info = {**header, "rows": len(rows), "plants": space.n_runs, "inputs": inputs or "scenario as written",
            "seed": space.seed, "elapsed_s": elapsed, "engine": engine, "spec": dict(limits.limits),
            "spec_source": limits.source}
    write_summary(out / "summary.json", info, summary)
    figs: list[Path] = []
    if figures:
        from host.sweep.figures import draw_figures

        figs = draw_figures(out, rows, controllers, space.keys, [k for k, _ in space.grid], metrics, limits)
    (out / "report.md").write_text(report_markdown(sc, info, summary, limits, metrics, figs), encoding="utf-8")
    return SweepOutcome(out, rows, summary, limits, elapsed, figs)
