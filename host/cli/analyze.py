"""``pmsm-host analyze LOG``: decode a CAN log with the DBCs; series, plot and the scenario's metrics.

Writes ``analyzed_timeseries.npz``, ``analyzed.png`` and ``metrics.json`` (like ``run``) beside the
log or in --out. The log is streamed: memory stays bounded for any log size.

Scenario time zero: --t0, else the meta file's (``<log>.meta.json``), else the stamp of the host's
first BenchNoise frame after the drive is enabled (sent when playback starts), else the first
telemetry frame; the rule used is printed and recorded. A log of another scenario fails (the meta's
scenario hash, or the setpoints in the log against the scenario's reference). A log that does not
cover a metric window (truncated, frames lost) fails with its coverage, after writing what it covers.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from host.errors import HostError, UsageError


def add_subparser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("analyze", help="metrics and plot from a CAN log (candump .log, .asc, .blf)",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("log", type=Path, help="log written by `pmsm-host run` or any logger on the bus")
    p.add_argument("--scenario", default=None,
                   help="scenario file or shipped name for the metric windows (default: from <log>.meta.json)")
    p.add_argument("--node-id", type=int, default=None, help="drive node id (default: from the meta file, or 1)")
    p.add_argument("--t0", type=float, default=None,
                   help="log time stamp of scenario time 0 (default: from the meta file, or from the log)")
    p.add_argument("--out", type=Path, default=None, help="output folder (default: next to the log)")
    p.add_argument("--json", action="store_true", help="print one JSON object with the metrics")
    p.set_defaults(func=_do_analyze)


def _read_meta(log: Path) -> dict:
    from host.supervisor import meta_path

    mp = meta_path(log)
    if not mp.is_file():
        return {}
    try:
        meta = json.loads(mp.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise HostError(f"{mp}: not valid JSON: {exc}") from None
    except RecursionError:
        raise HostError(f"{mp}: not a meta file of pmsm-host run (JSON nested too deeply)") from None
    if not isinstance(meta, dict):
        raise HostError(f"{mp}: not a meta file of pmsm-host run (a JSON object)")
    return meta


def _do_analyze(args: argparse.Namespace) -> int:
    from host.analysis.canlog import LOG_SERIES_KEYS as SERIES_KEYS
    from host.analysis.canlog import ScenarioMismatchError, analyze_log
    from host.plot import plot_runs
    from host.report_text import metrics_table
    from host.scenario import load_scenario
    from host.scenario_library import find_scenario
    from host.series_io import NpzSeriesWriter, PlotEnvelope
    from host.supervisor import scenario_digest

    if args.node_id is not None and not 1 <= args.node_id <= 31:
        raise UsageError(f"argument --node-id: must be 1..31, got {args.node_id}")
    if args.log.is_dir():
        raise HostError(f"{args.log}: is a folder, not a log file")
    if not args.log.is_file():
        raise HostError(f"{args.log}: no such log file")
    meta = _read_meta(args.log)
    scenario_arg = args.scenario or meta.get("scenario")
    if scenario_arg is None:
        raise HostError(f"no scenario for the metric windows: give --scenario (no {args.log.name}.meta.json "
                        "next to the log)")
    sc = load_scenario(find_scenario(scenario_arg))
    recorded = meta.get("scenario_sha256")
    if args.scenario is not None and recorded and scenario_digest(sc) != recorded:
        raise ScenarioMismatchError(f"{args.log}: recorded with scenario {meta.get('scenario_name', '?')!r} "
                                    f"({meta.get('scenario')}), whose file differs from {sc.path}: give that "
                                    "scenario, or drop --scenario to use it")
    node_id = args.node_id if args.node_id is not None else int(meta.get("node_id", 1))
    out = args.out or args.log.parent
    duration_ticks = int(round(sc.duration_s * 1000))
    envelope = PlotEnvelope(SERIES_KEYS, duration_ticks)
    writer = NpzSeriesWriter(out / "analyzed_timeseries.npz", SERIES_KEYS)
    try:
        if args.t0 is not None:
            result = analyze_log(args.log, sc, node_id, args.t0, t0_rule="given", sinks=(writer, envelope),
                                 keep="windows")
        else:
            result = analyze_log(args.log, sc, node_id, meta.get("t0"), meta.get("t0_after_first_frame_s"),
                                 sinks=(writer, envelope), keep="windows")
    finally:
        writer.close()
        envelope.close()
    controller = meta.get("controller", "unknown")
    plot_runs([(f"{controller} (log)", envelope.series())], out / "analyzed.png", f"{sc.name}: {args.log.name}")
    payload = {"scenario": sc.name, "controller": controller, "metrics": result.metrics}
    details = {"log": str(args.log), "t0": result.t0, "t0_rule": result.t0_rule, "coverage": result.coverage,
               "frames": result.log.frames, "undecodable": result.log.undecodable,
               "other_nodes": result.log.other_nodes}
    (out / "metrics.json").write_text(json.dumps({**payload, **details}, indent=2) + "\n", encoding="utf-8")
    uncovered = result.coverage["windows_not_covered"]
    if args.json:
        print(json.dumps({**payload, "t0_rule": result.t0_rule, "coverage": result.coverage}))
    else:
        log = result.log
        cov = result.coverage
        print(f"{args.log}: {log.frames} frames, {log.undecodable} undecodable, {log.other_nodes} of other nodes; "
              f"t0 = {result.t0:.6f} ({result.t0_rule}); telemetry {cov['samples']} of {cov['expected_samples']} "
              f"samples, {cov['missing_samples']} missing; plot {out / 'analyzed.png'}")
        print(metrics_table(result.metrics))
    if uncovered:
        cov = result.coverage
        raise HostError(f"{args.log}: the log does not cover the metric window(s) {', '.join(uncovered)} "
                        f"(telemetry from t = {cov['t_first_s']} to {cov['t_last_s']} s, "
                        f"{cov['missing_samples']} samples missing); their metrics are null in {out / 'metrics.json'}")
    return 0
