"""``pmsm-host simulate SCENARIO.toml``: run a scenario offline (no bus) and write series, plot, metrics."""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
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
    p.add_argument("--from-sweep", type=Path, default=None, metavar="DIR",
                   help="re-run run --run K of the sweep in DIR (pmsm-host sweep) bit for bit, with its inputs")
    p.add_argument("--run", type=int, default=None, metavar="K", help="with --from-sweep: the run (row) index")
    p.set_defaults(func=_do_simulate, _parser=p)


def _do_simulate(args: argparse.Namespace) -> int:
    if args.from_sweep is not None or args.run is not None:
        return _do_from_sweep(args)
    sc = load_scenario(args.scenario)
    result = simulate(sc, args.controller, dict(args.settings))
    out = args.out or Path("out") / sc.name / args.controller
    return _write(args, sc, result, out)


def _do_from_sweep(args: argparse.Namespace) -> int:
    """Run K of a sweep folder: that run's controller, scenario and drive settings (host.sweep.run)."""
    from host.sweep import sweep_spec_from_dir
    from host.sweep.run import run_inputs

    if args.from_sweep is None or args.run is None:
        args._parser.error("--from-sweep DIR and --run K go together")
    spec = sweep_spec_from_dir(args.from_sweep)
    swept = json.loads((args.from_sweep / "sweep.json").read_text(encoding="utf-8")).get("scenario")
    if load_scenario(args.scenario).name != swept:
        args._parser.error(f"{args.scenario} is not the scenario of the sweep in {args.from_sweep} "
                           f"({spec.scenario_path})")
    if args.settings:
        args._parser.error("--set cannot be combined with --from-sweep (the run's settings come from the sweep)")
    spec = replace(spec, scenario_path=str(args.scenario.resolve()))  # the given file, same scenario
    controller, _, values, sc, overrides = run_inputs(spec, args.run)
    result = simulate(sc, controller, overrides)
    args.controller = controller
    out = args.out or args.from_sweep / f"run_{args.run}"
    print(f"run {args.run}: {controller}, " + ", ".join(f"{k} = {v!r}" for k, v in values.items()), file=sys.stderr)
    return _write(args, sc, result, out)


def _write(args: argparse.Namespace, sc, result, out: Path) -> int:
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
