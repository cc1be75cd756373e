"""``pmsm-host simulate SCENARIO``: run a scenario offline (no bus) and write series, plot, metrics.

Writes ``timeseries.npz`` (every tick, float64 columns in SI units: ``np.load(path)["omega"]``),
``timeseries.csv`` with ``--csv``, ``speed_iq.png`` (a min/max envelope for long runs) and
``metrics.json``. Without ``--controller`` every controller the scenario lists runs: each in
``<out>/<controller>/``, all overlaid in ``<out>/speed_iq.png``, their metrics in ``<out>/metrics.json``.
Drive settings: defaults < the scenario's ``[drive]`` < ``--set``/``--gains``. A protection that trips
(over-current, over-speed, ...) fails the run, as it does over CAN.
"""

from __future__ import annotations

import argparse
import json
import shutil
from pathlib import Path

from host.cli.options import (
    add_controller_option,
    add_gains_option,
    add_scenario_argument,
    add_set_option,
    controllers_to_run,
    progress_bar,
)
from host.errors import HostError

SERIES_BYTES_PER_TICK = 11 * 8
CSV_BYTES_PER_TICK = 11 * 14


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
    settings = resolve_settings(sc, cli)
    controllers = controllers_to_run(args.controller, sc.controllers)
    single = len(controllers) == 1 and args.controller is not None
    out = args.out or (Path("out") / sc.name / controllers[0] if single else Path("out") / sc.name)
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
