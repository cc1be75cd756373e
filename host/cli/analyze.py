"""``pmsm-host analyze run.log``: decode a CAN log with the DBCs; series, plot and the scenario's metrics."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from host.analysis.canlog import analyze_log
from host.errors import HostError
from host.plot import plot_runs
from host.report_text import metrics_table
from host.scenario import load_scenario
from host.series_io import write_series_csv
from host.supervisor import meta_path


def add_subparser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("analyze", help="metrics and plot from a CAN log (candump .log, .asc, .blf)",
                       description=__doc__)
    p.add_argument("log", type=Path, help="log written by `pmsm-host run` or any logger on the bus")
    p.add_argument("--scenario", type=Path, default=None,
                   help="scenario for the metric windows (default: from <log>.meta.json)")
    p.add_argument("--node-id", type=int, default=None, help="drive node id (default: from the meta file, or 1)")
    p.add_argument("--t0", type=float, default=None,
                   help="log time stamp of scenario time 0 (default: from the meta file, or the first telemetry)")
    p.add_argument("--out", type=Path, default=None, help="output folder (default: next to the log)")
    p.add_argument("--json", action="store_true", help="print one JSON object with the metrics")
    p.set_defaults(func=_do_analyze)


def _do_analyze(args: argparse.Namespace) -> int:
    if not args.log.is_file():
        raise HostError(f"{args.log}: no such log file")
    meta: dict = {}
    mp = meta_path(args.log)
    if mp.is_file():
        try:
            meta = json.loads(mp.read_text(encoding="utf-8"))
        except json.JSONDecodeError as exc:
            raise HostError(f"{mp}: not valid JSON: {exc}") from None
    scenario_path = args.scenario or (Path(meta["scenario"]) if "scenario" in meta else None)
    if scenario_path is None:
        raise HostError(f"no scenario for the metric windows: give --scenario (no {mp.name} next to the log)")
    sc = load_scenario(scenario_path)
    node_id = args.node_id or int(meta.get("node_id", 1))
    if meta.get("protocol") == "canopen":
        from host.canopen_master import analyze_cli

        return analyze_cli(args, sc, meta, node_id)
    if args.t0 is not None:
        result = analyze_log(args.log, sc, node_id, args.t0)
    else:
        result = analyze_log(args.log, sc, node_id, meta.get("t0"), meta.get("t0_after_first_frame_s"))
    controller = meta.get("controller", "unknown")
    out = args.out or args.log.parent
    write_series_csv(out / "analyzed_timeseries.csv", result.series)
    plot_runs([(f"{controller} (log)", result.series)], out / "analyzed.png", f"{sc.name}: {args.log.name}")
    payload = {"scenario": sc.name, "controller": controller, "metrics": result.metrics}
    if args.json:
        print(json.dumps(payload))
    else:
        log = result.log
        print(f"{args.log}: {log.frames} frames, {log.undecodable} undecodable, {log.other_nodes} of other nodes; "
              f"plot {out / 'analyzed.png'}")
        print(metrics_table(result.metrics))
    return 0
