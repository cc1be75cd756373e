"""``pmsm-host simulate SCENARIO``: run a scenario offline (no bus) and write series, plot, metrics.

Writes ``timeseries.npz`` (every tick, float64 columns in SI units: ``np.load(path)["omega"]``),
``timeseries.csv`` with ``--csv``, ``speed_iq.png`` (a min/max envelope for long runs) and
``metrics.json``. ``--from-sweep DIR --run K`` re-runs row K of a ``pmsm-host sweep`` folder bit for bit
(its controller, plant, loads, noise and settings). Without ``--controller`` every controller the
scenario lists runs: each in
``<out>/<controller>/``, all overlaid in ``<out>/speed_iq.png``, their metrics in ``<out>/metrics.json``.
Drive settings: defaults < the scenario's ``[drive]`` < ``--set``/``--gains``. A protection that trips
(over-current, over-speed, ...) fails the run, as it does over CAN.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path

from host.cli.options import (
    add_controller_option,
    add_gains_option,
    add_scenario_argument,
    add_set_option,
    controllers_to_run,
    progress_bar,
)
from host.errors import HostError, UsageError

SERIES_BYTES_PER_TICK = 12 * 8  # the 12 SERIES_KEYS
CSV_BYTES_PER_TICK = 12 * 14


def add_subparser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("simulate", help="run a scenario offline, as fast as possible",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_scenario_argument(p)
    add_controller_option(p)
    add_gains_option(p)
    add_set_option(p)
    p.add_argument("--out", type=Path, default=None,
                   help="output folder (default out/<scenario>/<controller>, or out/<scenario> for several)")
    p.add_argument("--csv", action="store_true", help="also write timeseries.csv (slow for long runs)")
    p.add_argument("--json", action="store_true", help="print one JSON object with the metrics to stdout")
    p.add_argument("--from-sweep", type=Path, default=None, metavar="DIR",
                   help="re-run row --run K of the sweep in DIR (pmsm-host sweep) bit for bit, with its inputs")
    p.add_argument("--run", type=int, default=None, metavar="K", help="with --from-sweep: the row index")
    p.set_defaults(func=_do_simulate)


def _check_space(out: Path, ticks: int, runs: int, csv: bool) -> None:
    need = ticks * runs * (SERIES_BYTES_PER_TICK + (CSV_BYTES_PER_TICK if csv else 0))
    probe = out
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    free = shutil.disk_usage(probe).free
    if need > free:
        raise HostError(f"{out}: the series of this run need {need / 1e9:.1f} GB, {free / 1e9:.1f} GB are free "
                        "there; shorten duration_s or give another --out")


def _do_simulate(args: argparse.Namespace) -> int:
    from host.plot import plot_runs
    from host.report_text import metrics_table
    from host.scenario import load_scenario
    from host.scenario_library import find_scenario
    from host.series_io import CsvSeriesWriter, NpzSeriesWriter, PlotEnvelope
    from host.settings import command_line_settings, resolve_settings
    from host.simulate import SERIES_KEYS, simulate

    sc = load_scenario(find_scenario(args.scenario))
    cli = command_line_settings(args.settings, {"gains": ("--gains", args.gains)})
    if args.from_sweep is not None or args.run is not None:
        sc, controller, cli = _from_sweep(args, sc, cli)
        args.controller = controller
    settings = resolve_settings(sc, cli)
    controllers = controllers_to_run(args.controller, sc.controllers)
    single = len(controllers) == 1 and args.controller is not None
    out = args.out or (Path("out") / sc.name / controllers[0] if single else Path("out") / sc.name)
    if args.from_sweep is not None and args.out is None:
        out = args.from_sweep / f"run_{args.run}"
    ticks = int(round(sc.duration_s * settings.cfg.tick_hz))
    _check_space(out, ticks, len(controllers), args.csv)
    runs, plotted = [], []
    for controller in controllers:
        folder = out if single else out / controller
        envelope = PlotEnvelope(SERIES_KEYS, ticks)
        sinks: list = [NpzSeriesWriter(folder / "timeseries.npz", SERIES_KEYS), envelope]
        if args.csv:
            sinks.append(CsvSeriesWriter(folder / "timeseries.csv", SERIES_KEYS))
        try:
            with progress_bar(sc.duration_s, f"{sc.name} {controller}", "s") as update:
                result = simulate(sc, controller, cli, sinks=sinks, keep="windows", progress=update)
        finally:
            for sink in sinks:
                sink.close()  # a failed run keeps its series up to the failure
        payload = {"scenario": sc.name, "controller": controller, "metrics": dict(result.metrics)}
        (folder / "metrics.json").write_text(json.dumps({**payload, "settings": settings.as_meta()}, indent=2)
                                             + "\n", encoding="utf-8")
        runs.append(payload)
        plotted.append((controller, envelope.series()))
    title = f"{sc.name}: {', '.join(controllers)}"
    plot_runs(plotted, out / "speed_iq.png", title)
    if single:
        payload = runs[0]
    else:
        payload = {"scenario": sc.name, "runs": [{"controller": r["controller"], "metrics": r["metrics"]}
                                                 for r in runs]}
        (out / "metrics.json").write_text(json.dumps({**payload, "settings": settings.as_meta()}, indent=2) + "\n",
                                          encoding="utf-8")
    if args.json:
        print(json.dumps(payload))
        return 0
    for r in runs:
        files = "timeseries.npz" + (", timeseries.csv" if args.csv else "") + ", metrics.json"
        where = out if single else out / r["controller"]
        print(f"{sc.name} with {r['controller']}: wrote {files} in {where}")
        print(metrics_table(r["metrics"]))
    print(f"plot: {out / 'speed_iq.png'}")
    return 0


def _from_sweep(args: argparse.Namespace, sc, cli: dict) -> tuple:
    """(scenario, controller, drive settings) of row args.run of the sweep in args.from_sweep (host.sweep.run)."""
    from dataclasses import replace

    from host.sweep import sweep_spec_from_dir
    from host.sweep.run import run_inputs

    if args.from_sweep is None or args.run is None:
        raise UsageError("--from-sweep DIR and --run K go together")
    if cli or args.controller is not None:
        raise UsageError("--from-sweep takes the run's controller and settings from the sweep: no --controller, "
                         "--set or --gains")
    spec = sweep_spec_from_dir(args.from_sweep)
    swept = json.loads((args.from_sweep / "sweep.json").read_text(encoding="utf-8")).get("scenario")
    if sc.name != swept:
        raise UsageError(f"{args.scenario} is not the scenario of the sweep in {args.from_sweep} ({swept})")
    spec = replace(spec, scenario_path=str(sc.path))  # the given file, the same scenario
    controller, _, values, run_sc, overrides = run_inputs(spec, args.run)
    print(f"run {args.run}: {controller}, " + ", ".join(f"{k} = {v!r}" for k, v in values.items()),
          file=sys.stderr)
    return run_sc, controller, overrides
