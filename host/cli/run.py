"""``pmsm-host run SCENARIO``: play a scenario against a drive over CAN, log it, report metrics.

With no -i/--interface and -c/--channel the drive runs embedded: in this process, on python-can's
virtual bus, in lockstep. Otherwise any python-can interface: ``-i socketcan -c vcan0``.

Without --controller every controller the scenario lists runs, one after the other (each with its
own log in <out>/<controller>/), overlaid in one plot. Drive settings: defaults < the scenario's
[drive] < --set/--gains/--tick-hz. The embedded drive is built with them; an external drive is
checked: the settings it reports over CAN must match, and the others must be left at their
defaults (start pmsm-drive with --set for them). Before bring-up the scenario is checked against
the DBC's signal ranges and the drive's speed limit; a frame of the host's that the drive refuses
during the run fails it (the log is kept). SIGINT, SIGTERM and SIGHUP bring the drive down, keep the
log and the meta file, and exit 130, 143 and 129.
"""

from __future__ import annotations

import argparse
import json
import sys
from contextlib import ExitStack
from pathlib import Path
from typing import TYPE_CHECKING

from firmware_sim.cli_options import add_bus_options
from host.cli.options import (
    add_controller_option,
    add_gains_option,
    add_scenario_argument,
    add_set_option,
    controllers_to_run,
)
from host.errors import HostError, UsageError

if TYPE_CHECKING:  # imported where used: `pmsm-host --help` must not import python-can and numba
    from firmware_sim.can_node.database import Codec
    from host.analysis.canlog import LogAnalysis
    from host.scenario import Scenario
    from host.settings import Settings
    from host.supervisor import Profile, Supervisor

PACINGS = ("lockstep", "realtime")
MAX_SLICES = 43_200_000
"""Longest run over CAN, in 1 ms slices (12 h: its per-slice profile, planned before bring-up, is < 1.1 GB)."""
CHECKED_ON_EXTERNAL = ("tick_hz", "speed_loop_divider", "v_dc_v", "current_limit_a")
"""Settings an external drive reports over CAN (compared with the run's); ``gains`` is sent with the controller."""


def add_subparser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("run", help="run a scenario against a drive over CAN (embedded by default)",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_scenario_argument(p)
    add_controller_option(p)
    add_gains_option(p)
    p.add_argument("-i", "--interface", default=None, help="python-can interface (default: embedded virtual bus)")
    p.add_argument("-c", "--channel", default=None, help="channel, e.g. vcan0")
    add_bus_options(p)
    p.add_argument("--protocol", choices=("dbc", "canopen"), default="dbc",
                   help="the drive's face: dbc (default) or canopen (canopen package as master; docs/canopen.md)")
    p.add_argument("--node-id", type=int, default=1, help="drive node id 1..31 (dbc) or 1..127 (canopen) (default 1)")
    p.add_argument("--tick-hz", type=int, default=None,
                   help="drive tick rate, same as --set tick_hz=N (embedded: built so; external: checked over CAN)")
    p.add_argument("--pacing", choices=PACINGS, default="lockstep", help="default lockstep")
    p.add_argument("--log", type=Path, default=None,
                   help="log file; .log (candump, default), .asc or .blf (default <out>/run.log; one controller only)")
    p.add_argument("--out", type=Path, default=None,
                   help="output folder (default out/<scenario>/<controller>-can, or out/<scenario>/can for several)")
    add_set_option(p)
    p.add_argument("--sync-slices", type=int, default=50, metavar="N",
                   help="embedded lockstep: at most N 1 ms slices per BenchSync while the host sends nothing in "
                        "between (default 50; 1: one SYNC per slice, as before; the other frames are the same)")
    p.add_argument("--json", action="store_true", help="print one JSON object with the metrics")
    p.set_defaults(func=_do_run)


def _do_run(args: argparse.Namespace) -> int:
    if args.protocol == "canopen":
        from host.canopen_master import run_cli

        return run_cli(args)
    from host.limits import check_bus_ranges
    from host.plot import plot_runs
    from host.report_text import metrics_table
    from host.scenario import load_scenario
    from host.scenario_library import find_scenario
    from host.settings import command_line_settings, resolve_settings
    from host.supervisor import check_log_suffix, plan_profile

    if not 1 <= args.node_id <= 31:
        raise UsageError(f"argument --node-id: must be 1..31, got {args.node_id}")
    if (args.interface is None) != (args.channel is None):
        raise UsageError("give both -i/--interface and -c/--channel, or neither for the embedded drive")
    if args.interface is None and args.pacing != "lockstep":
        raise UsageError("argument --pacing: the embedded drive runs in lockstep; use -i/-c for real-time pacing")
    if not 1 <= args.sync_slices <= 6553:
        raise UsageError(f"argument --sync-slices: must be 1..6553, got {args.sync_slices}")
    sc = load_scenario(find_scenario(args.scenario))
    cli = command_line_settings(args.settings, {"gains": ("--gains", args.gains),
                                                "tick_hz": ("--tick-hz", args.tick_hz)})
    settings = resolve_settings(sc, cli)
    if settings.cfg.tick_hz % 1000:
        raise UsageError(f"argument --tick-hz: {settings.cfg.tick_hz} Hz is not a whole number of ticks per 1 ms slice")
    if args.interface is not None:
        unchecked = sorted(k for k, v in settings.source.items() if v != "default" and k not in
                           (*CHECKED_ON_EXTERNAL, "gains"))
        if unchecked:
            origin = " / ".join(sorted({settings.source[k] for k in unchecked}))
            raise HostError(f"drive settings {', '.join(unchecked)} (from the {origin}) "
                            "cannot be set or checked on an external drive over CAN: start pmsm-drive with --set "
                            "for them and leave them out of the run")
    controllers = controllers_to_run(args.controller, sc.controllers)
    single = args.controller is not None
    if args.log is not None and not single:
        raise UsageError("argument --log: names one file, but the scenario lists several controllers; give "
                         "--controller too, or --out for one log per controller")
    from firmware_sim.can_node.database import Codec

    check_bus_ranges(sc, Codec(args.node_id))  # before any bus is opened
    out = args.out or (Path("out") / sc.name / (f"{controllers[0]}-can" if single else "can"))
    logs = {c: args.log or (out if single else out / c) / "run.log" for c in controllers}
    for log in logs.values():
        check_log_suffix(log)
    slices = int(round(sc.duration_s / 1e-3))
    if slices > MAX_SLICES:
        raise HostError(f"{sc.path}: key 'duration_s': {sc.duration_s:g} s is longer than one run over CAN plays "
                        f"({MAX_SLICES / 3.6e6:g} h: its profile is computed before bring-up); split the scenario")
    profile = plan_profile(sc)  # before bring-up: the run must not wait for the host to compute it
    codec = Codec(args.node_id)  # one for all sessions: E2E counters continue from one controller to the next
    runs, plotted = [], []
    for controller in controllers:
        folder = out if single else out / controller
        result, frames = _run_one(args, sc, settings, controller, logs[controller], profile, codec)
        payload = {"scenario": sc.name, "controller": controller, "metrics": result.metrics}
        folder.mkdir(parents=True, exist_ok=True)
        from host.series_io import write_series_npz

        write_series_npz(folder / "timeseries.npz", result.series)
        (folder / "metrics.json").write_text(json.dumps(payload, indent=2) + "\n", encoding="utf-8")
        runs.append((payload, frames))
        plotted.append((f"{controller} (CAN)", result.series))
    plot_runs(plotted, out / "speed_iq.png", f"{sc.name}: {', '.join(controllers)} over CAN")
    if single:
        payload = runs[0][0]
    else:
        payload = {"scenario": sc.name, "runs": [{"controller": p["controller"], "metrics": p["metrics"]}
                                                 for p, _ in runs]}
        (out / "metrics.json").write_text(json.dumps(payload, indent=2) + "\n", encoding="utf-8")
    if args.json:
        print(json.dumps(payload))
        return 0
    for p, frames in runs:
        print(f"{sc.name} with {p['controller']} over CAN ({args.pacing}): {frames} frames logged to "
              f"{logs[p['controller']]}")
        print(metrics_table(p["metrics"]))
    print(f"plot: {out / 'speed_iq.png'}")
    return 0


def _run_one(args: argparse.Namespace, sc: Scenario, settings: Settings, controller: str, log_path: Path,
             profile: Profile, codec: Codec) -> tuple[LogAnalysis, int]:
    """Bring a drive up, play, bring it down (always), write the meta; returns (log analysis, frames)."""
    from tqdm import tqdm

    from firmware_sim.can_node.bus_options import open_bus
    from host.analysis.canlog import analyze_log
    from host.embedded import EmbeddedDrive
    from host.supervisor import Supervisor, SupervisorCfg

    try:
        cfg = SupervisorCfg(pacing=args.pacing, node_id=args.node_id, tick_hz=settings.cfg.tick_hz,
                            max_sync_slices=args.sync_slices)
    except HostError as exc:
        raise UsageError(f"argument --sync-slices: {exc}") from None
    with ExitStack() as stack:
        if args.interface is None:
            embedded = stack.enter_context(EmbeddedDrive(settings.cfg, node_id=args.node_id, controller=controller))
            bus, channel = embedded.host_bus, "virtual0"
            expect: dict[str, float] = {}
        else:
            bus = open_bus(args.interface, args.channel, args.bitrate, args.bus_option)
            stack.callback(bus.shutdown)
            channel = str(args.channel)
            expect = {k: getattr(settings.cfg, k) for k in CHECKED_ON_EXTERNAL[1:]
                      if settings.source[k] != "default"}
        sup = Supervisor(bus, log_path, cfg, log_channel=channel, codec=codec)
        failed: BaseException | None = None
        try:
            sup.bring_up(controller, settings.cfg.gains, sc=sc, expect=expect)
            with tqdm(total=profile.slices, desc=f"{sc.name} {controller}", unit="ms", disable=None,
                      file=sys.stderr, leave=False) as bar:
                sup.play(sc, progress=bar, profile=profile)
        except BaseException as exc:
            failed = exc
            raise
        finally:
            try:
                _bring_down(sup, failed)
            finally:
                sup.close()
                sup.write_meta(sc, controller, sup.t0, frames=sup.frames_logged,
                               complete=failed is None and sup.log_error is None,
                               ended_by=None if failed is None else type(failed).__name__,
                               settings=settings.as_meta())
    if sup.log_error is not None:
        raise HostError(f"{log_path}: cannot write the log: {sup.log_error}")
    sup.check_refusals()
    offset = None if sup.t0 is None or sup.first_stamp is None else round(sup.t0 - sup.first_stamp, 6)
    return analyze_log(log_path, sc, args.node_id, sup.t0, offset), sup.frames_logged


def _bring_down(sup: Supervisor, failed: BaseException | None) -> None:
    """Bring the drive down; if the run already failed, report a failure here as a warning, not instead.

    A log that fails during the bring-down does not stop it: the supervisor stops logging after the
    first write error, so the second attempt sends the remaining commands.
    """
    from host.supervisor import LogWriteError

    for attempt in range(2):
        try:
            sup.bring_down()
            return
        except LogWriteError as exc:
            failed = failed or exc
            if attempt == 1:
                raise
        except (HostError, OSError) as exc:
            if failed is None:
                raise
            print(f"warning: could not bring the drive down cleanly: {exc}", file=sys.stderr)
            return
