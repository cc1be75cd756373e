"""Tie the report together: choose the runs, run them, write results.json, the figures and report.md."""

from __future__ import annotations

import json
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from firmware_sim.config import CONTROLLER_NAMES
from host.errors import HostError
from host.report import figures as fg
from host.report import observer as obs
from host.report import verdicts as vd
from host.report.bounds import case_bounds
from host.report.claims import ROWS
from host.report.markdown import ReportData, SensitivityVariant, write_report
from host.report.runner import RunOutput, RunSpec, run_report
from host.scenario import Scenario, load_scenario, scenario_paths
from host.simulate import drive_cfg_for

DEFAULT_CONTROLLERS: tuple[str, ...] = CONTROLLER_NAMES
"""Every controller, on every case (the scenario's own list says which the paper compared); the ``*-dob``
ones are ours (host/report/observer.py)."""

SENSITIVITY: tuple[SensitivityVariant, ...] = (
    SensitivityVariant("speed1k", "speed loop 1 kHz", (("speed_loop_divider", 10),), None),
    SensitivityVariant("table", "Table 3 gains", (("gains", "paper-table"),), ("ptasmsc-v1", "ptasmsc-v2")),
    SensitivityVariant("speed1k_table", "1 kHz + Table 3 gains", (("speed_loop_divider", 10), ("gains", "paper-table")),
                       ("ptasmsc-v1", "ptasmsc-v2")),
    SensitivityVariant("switching", "switching inverter (SVPWM, t_d = 1 µs, V_f = 1 V)",
                       (("inverter", "switching"), ("dead_time_s", 1e-6), ("device_drop_v", 1.0)),
                       ("pi-paper", "ptsmc", "ptasmsc-v2", "ptasmsc-v2-dob")),
)
"""Drive-setting variants run on every case the paper gives numbers for."""


@dataclass
class ReproResult:
    """What :func:`build_report` wrote."""

    out_dir: Path
    report: Path
    results_json: Path
    figures: list[Path]
    n_runs: int
    elapsed_s: float
    verdict_counts: dict[str, int] = field(default_factory=dict)


def default_scenario_dir() -> Path:
    """``scenarios/`` in the working directory, else the one beside the ``host`` package."""
    here = Path("scenarios")
    if here.is_dir():
        return here
    return Path(__file__).resolve().parents[2] / "scenarios"


def select_scenarios(directory: Path, cases: Sequence[str] | None) -> dict[str, Scenario]:
    """{name: Scenario} of the requested cases (all when None); HostError names the valid ones."""
    paths = scenario_paths(directory)
    if not paths:
        raise HostError(f"no scenario files (*.toml) in {directory}")
    by_name = {p.stem: p for p in paths}
    if cases:
        unknown = [c for c in cases if c not in by_name]
        if unknown:
            raise HostError(f"unknown case{'s' if len(unknown) > 1 else ''} {', '.join(map(repr, unknown))}; "
                            f"valid: {', '.join(by_name)}")
        names = list(dict.fromkeys(cases))
    else:
        names = list(by_name)
    return {n: load_scenario(by_name[n]) for n in names}


def check_controllers(controllers: Sequence[str] | None) -> list[str]:
    """The requested controllers (default: all of them); HostError names the valid ones."""
    if not controllers:
        return list(DEFAULT_CONTROLLERS)
    unknown = [c for c in controllers if c not in CONTROLLER_NAMES]
    if unknown:
        raise HostError(f"unknown controller{'s' if len(unknown) > 1 else ''} {', '.join(map(repr, unknown))}; "
                        f"valid: {', '.join(CONTROLLER_NAMES)}")
    return list(dict.fromkeys(controllers))


def make_specs(scenarios: dict[str, Scenario], controllers: Sequence[str]) -> list[RunSpec]:
    """Base runs (with series for the figure cases) and the sensitivity variants."""
    specs = []
    for name, sc in scenarios.items():
        for ctrl in controllers:
            keep = (name in fg.figure_cases() and ctrl in fg.FIGURE_CONTROLLERS) or obs.keeps_series(name, ctrl)
            specs.append(RunSpec(name, str(sc.path), ctrl, "base", (), keep, fg.zooms_for(name) + obs.zooms_for(name)))
    for name, sc in scenarios.items():
        if not any(sc.paper.values()):
            continue
        for var in SENSITIVITY:
            for ctrl in controllers:
                if var.controllers is None or ctrl in var.controllers:
                    specs.append(RunSpec(name, str(sc.path), ctrl, var.name, var.overrides))
    return specs + [s for s in obs.specs(scenarios) if s.controller in controllers]


def _jsonable(x: object) -> object:
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_jsonable(v) for v in x]
    return x


def write_results(path: Path, outputs: Sequence[RunOutput], data: ReportData) -> Path:
    """results.json: every run (case, controller, variant, settings, metrics), the bounds and the verdicts."""
    payload = {
        "generated_by": data.command,
        "runs": [{"case": o.spec.case, "controller": o.spec.controller, "variant": o.spec.variant,
                  "settings": o.settings, "metrics": o.metrics} for o in outputs],
        "bounds": {case: [{"key": b.key, "label": b.label, "value": b.value, "unit": b.unit, "kind": b.kind,
                           "metric": b.metric, "controller": b.controller, "formula": b.formula} for b in bs]
                   for case, bs in data.bounds.items()},
        "verdicts": [{"section": v.section, "case": v.case, "claim": v.claim, "status": v.status,
                      "reason": v.reason} for v in data.verdicts],
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(_jsonable(payload), indent=1, ensure_ascii=False) + "\n", encoding="utf-8")
    return path


def build_report(out_dir: Path, cases: Sequence[str] | None = None, controllers: Sequence[str] | None = None,
                 jobs: int | None = None, scenario_dir: Path | None = None, progress: bool = True,
                 command: str = "pmsm-host repro") -> ReproResult:
    """Run the reproduction and write ``out_dir``/report.md, results.json and the figures."""
    t0 = time.perf_counter()
    ctrls = check_controllers(controllers)
    scenarios = select_scenarios(scenario_dir or default_scenario_dir(), cases)
    specs = make_specs(scenarios, ctrls)
    outputs, figures = run_report(specs, out_dir, jobs=jobs, progress=progress)
    results = {(o.spec.case, o.spec.controller, o.spec.variant): o.metrics for o in outputs}
    cfgs = {name: drive_cfg_for(sc) for name, sc in scenarios.items()}
    one_sided = {(ctrl, r.metric) for r in ROWS if r.metric for ctrl, _ in r.one_sided}
    bounds = {name: case_bounds(sc, cfgs[name], one_sided=one_sided) for name, sc in scenarios.items()}
    base = {(c, k): m for (c, k, v), m in results.items() if v == "base"}
    load_rate = next((b.value for bs in bounds.values() for b in bs if b.key == "decel_rate"), None)
    verdicts = [*vd.table4_verdicts(), vd.reaching_verdict(load_rate), *vd.table_verdicts(scenarios, base, bounds)]
    out_dir.mkdir(parents=True, exist_ok=True)
    dob_series = {(o.spec.case, o.spec.controller): o.series for o in outputs
                  if o.series is not None and obs.keeps_series(o.spec.case, o.spec.controller)}
    observer_figure = obs.draw_figure(dob_series, out_dir)
    data = ReportData(scenarios=scenarios, cfgs=cfgs, controllers=ctrls, results=results, bounds=bounds,
                      verdicts=verdicts, variants=SENSITIVITY, figures=figures, command=command, n_runs=len(outputs),
                      observer_figure=observer_figure)
    report = write_report(data, out_dir / "report.md")
    results_json = write_results(out_dir / "results.json", outputs, data)
    figures = figures + ([observer_figure] if observer_figure else [])
    counts: dict[str, int] = {}
    for v in verdicts:
        counts[v.status] = counts.get(v.status, 0) + 1
    return ReproResult(out_dir, report, results_json, figures, len(outputs), time.perf_counter() - t0, counts)
