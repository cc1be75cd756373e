"""``pmsm-host run SCENARIO.toml``: play a scenario against a drive over CAN, log it, report metrics.

With no --interface/--channel the drive runs embedded: in this process, on python-can's virtual bus,
in lockstep. Otherwise any python-can interface: ``--interface socketcan --channel vcan0``.
"""

from __future__ import annotations

import argparse
import json
import sys
from contextlib import ExitStack
from pathlib import Path

import can
from tqdm import tqdm

from firmware_sim.can_node.bus_options import add_bus_options, open_bus
from firmware_sim.can_node.pacing import PACINGS
from firmware_sim.config import GAIN_SOURCES
from host.analysis.canlog import analyze_log
from host.cli.options import add_controller_option, add_set_option
from host.embedded import EmbeddedDrive
from host.errors import HostError
from host.plot import plot_runs
from host.report_text import metrics_table
from host.scenario import Scenario, drive_overrides, load_scenario
from host.series_io import write_series_csv
from host.simulate import drive_cfg_for
from host.supervisor import Supervisor, SupervisorCfg, check_log_suffix


def add_subparser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("run", help="run a scenario against a drive over CAN (embedded by default)",
                       description=__doc__)
    p.add_argument("scenario", type=Path, help="scenario TOML file")
    add_controller_option(p)
    p.add_argument("--gains", choices=GAIN_SOURCES, default="equations", help="PTASMSC gain source")
    p.add_argument("--interface", "-i", default=None, help="python-can interface (default: embedded virtual bus)")
    p.add_argument("--channel", default=None, help="channel, e.g. vcan0")
    add_bus_options(p)
    p.add_argument("--protocol", choices=("dbc", "canopen"), default="dbc",
                   help="the drive's face: dbc (default) or canopen (canopen package as master; docs/canopen.md)")
    p.add_argument("--node-id", type=int, default=1, help="drive node id 1..31 (dbc) or 1..127 (canopen) (default 1)")
    p.add_argument("--tick-hz", type=int, default=10_000, help="external drive's tick rate (checked over CAN)")
    p.add_argument("--pacing", choices=PACINGS, default="lockstep", help="default lockstep")
    p.add_argument("--log", type=Path, default=None,
                   help="log file; .log (candump, default), .asc or .blf (default <out>/run.log)")
    p.add_argument("--out", type=Path, default=None, help="output folder (default out/<scenario>/<controller>-can)")
    add_set_option(p)
    p.add_argument("--json", action="store_true", help="print one JSON object with the metrics")
    p.set_defaults(func=_do_run)


def _open_bus(args: argparse.Namespace, sc: Scenario, stack: ExitStack) -> tuple[can.BusABC, str]:
    if (args.interface is None) != (args.channel is None):
        raise HostError("give both --interface and --channel, or neither for the embedded drive")
    if args.interface is None:
        if args.pacing != "lockstep":  # checked before a drive thread is started for nothing
            raise HostError("the embedded drive runs in lockstep; use --interface/--channel for real-time pacing")
        cfg = drive_cfg_for(sc, dict(args.settings))
        embedded = stack.enter_context(EmbeddedDrive(cfg, node_id=args.node_id, controller=args.controller))
        return embedded.host_bus, "virtual0"
    if args.settings or drive_overrides(sc):
        ignored = sorted({*dict(args.settings), *drive_overrides(sc)})
        print(f"warning: drive settings {', '.join(ignored)} are not sent to an external drive; "
              "start pmsm-drive with --set for them", file=sys.stderr)
    bus = open_bus(args.interface, args.channel, args.bitrate, args.bus_option)
    stack.callback(bus.shutdown)
    return bus, str(args.channel)


def _do_run(args: argparse.Namespace) -> int:
    if args.protocol == "canopen":
        from host.canopen_master import run_cli

        return run_cli(args)
    sc = load_scenario(args.scenario)
    if not 1 <= args.node_id <= 31:
        raise HostError(f"--node-id must be 1..31, got {args.node_id}")
    out = args.out or Path("out") / sc.name / f"{args.controller}-can"
    log_path = args.log or out / "run.log"
    check_log_suffix(log_path)  # before the bus is opened and the run is played
    tick_hz = drive_cfg_for(sc, dict(args.settings)).tick_hz if args.interface is None else args.tick_hz
    cfg = SupervisorCfg(pacing=args.pacing, node_id=args.node_id, tick_hz=tick_hz)
    with ExitStack() as stack:
        bus, channel = _open_bus(args, sc, stack)
        sup = Supervisor(bus, log_path, cfg, log_channel=channel)
        t0 = None
        failed = True
        try:
            sup.bring_up(args.controller, args.gains)
            slices = int(round(sc.duration_s / cfg.slice_s))
            with tqdm(total=slices, desc=f"{sc.name} {args.controller}", unit="ms", disable=None,
                      file=sys.stderr, leave=False) as bar:
                t0 = sup.play(sc, progress=bar)
            failed = False
        finally:
            try:
                sup.bring_down()
            except HostError as exc:
                if not failed:
                    raise
                # the run already failed: report that error, not the one of bringing the drive down
                print(f"warning: could not bring the drive down: {exc}", file=sys.stderr)
            finally:
                sup.close()
                sup.write_meta(sc, args.controller, t0, gains=args.gains, frames=sup.frames_logged,
                               complete=t0 is not None)
    offset = None if t0 is None or sup.first_stamp is None else round(t0 - sup.first_stamp, 6)
    result = analyze_log(log_path, sc, args.node_id, t0, offset)
    write_series_csv(out / "timeseries.csv", result.series)
    plot_runs([(f"{args.controller} (CAN)", result.series)], out / "speed_iq.png",
              f"{sc.name}: {args.controller} over CAN")
    payload = {"scenario": sc.name, "controller": args.controller, "metrics": result.metrics}
    (out / "metrics.json").write_text(json.dumps(payload, indent=2) + "\n", encoding="utf-8")
    if args.json:
        print(json.dumps(payload))
    else:
        print(f"{sc.name} with {args.controller} over CAN ({args.pacing}): {sup.frames_logged} frames logged to "
              f"{log_path}; plot and metrics in {out}")
        print(metrics_table(result.metrics))
    return 0
