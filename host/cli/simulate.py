"""``pmsm-host simulate SCENARIO.toml``: run a scenario offline (no bus) and write series, plot, metrics."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from host.cli.options import add_controller_option, add_set_option
from host.plot import plot_runs
from host.report_text import metrics_table
from host.scenario import load_scenario
from host.series_io import write_series_csv
from host.simulate import simulate


def add_subparser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("simulate", help="run a scenario offline, as fast as possible",
                       description="Run firmware + plant for a scenario with no bus; writes timeseries.csv, "
                       "a PNG plot and metrics.json to --out.")
    p.add_argument("scenario", type=Path, help="scenario TOML file (see scenarios/README.md)")
    add_controller_option(p)
    add_set_option(p)
    p.add_argument("--out", type=Path, default=None, help="output folder (default out/<scenario>/<controller>)")
    p.add_argument("--json", action="store_true", help="print one JSON object with the metrics to stdout")
    p.set_defaults(func=_do_simulate)


def _do_simulate(args: argparse.Namespace) -> int:
    sc = load_scenario(args.scenario)
    result = simulate(sc, args.controller, dict(args.settings))
    out = args.out or Path("out") / sc.name / args.controller
    write_series_csv(out / "timeseries.csv", result.series)
    plot_runs([(args.controller, result.series)], out / "speed_iq.png",
              f"{sc.name}: {args.controller}")
    payload = {"scenario": sc.name, "controller": args.controller, "metrics": dict(result.metrics)}
    (out / "metrics.json").write_text(json.dumps(payload, indent=2) + "\n", encoding="utf-8")
    if args.json:
        print(json.dumps(payload))
    else:
        print(f"{sc.name} with {args.controller}: wrote {out}/timeseries.csv, speed_iq.png, metrics.json")
        print(metrics_table(result.metrics))
    return 0
