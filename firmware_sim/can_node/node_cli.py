"""``pmsm-drive -i I -c C [--node-id N[,N...]] [--pacing realtime|lockstep]``: the drive process.

``--node-id 1,2,3`` (or the option repeated) runs several axes in one process, each with its own plant,
node, watchdog and telemetry and its own connection to the bus (firmware_sim/testing/axes.py).

``--interface slcan-pty [--pty-link PATH]`` puts the drive behind an emulated USB-CAN adapter instead: a
pseudo-terminal speaking SLCAN (docs/slcan.md); its path is the one line on stdout, ``slcan-pty: PATH``.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
import time
from dataclasses import replace
from pathlib import Path

from firmware_sim.can_node.bus_options import add_bus_options
from firmware_sim.cli_options import VersionAction, add_set_option
from firmware_sim.config import CONTROLLER_NAMES

PACINGS = ("lockstep", "realtime")
SLCAN_PTY = "slcan-pty"


def _node_ids(text: str) -> list[int]:
    from firmware_sim.errors import ConfigError
    from firmware_sim.testing.axes import parse_node_ids

    try:
        return parse_node_ids(text)
    except ConfigError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _telemetry_period(text: str) -> tuple[str, float]:
    name, sep, value = text.partition("=")
    try:
        period = float(value)
    except ValueError:
        period = -1.0
    if not sep or not name or not period >= 0:
        raise argparse.ArgumentTypeError(f"expected MESSAGE=MS with MS >= 0 (e.g. TelemetrySpeed=10), got {text!r}")
    return name, period


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="pmsm-drive",
        usage="pmsm-drive [-h] [--version] -i INTERFACE -c CHANNEL [options]\n       pmsm-drive bench [-h] [options]",
        description="The emulated PMSM drive as a CAN node (any python-can interface). "
        "`pmsm-drive bench --help`: measure the compiled tick instead.")
    p.add_argument("--version", action=VersionAction, prog="pmsm-drive")
    p.add_argument("-i", "--interface", required=True, help="python-can interface: socketcan, virtual, "
                   "udp_multicast, slcan, ...; or slcan-pty: serve an emulated SLCAN adapter on a new pty")
    p.add_argument("-c", "--channel", default=None, help="channel, e.g. vcan0 (none with slcan-pty)")
    add_bus_options(p)
    p.add_argument("--pty-link", type=Path, default=None,
                   help="slcan-pty: also make a symlink to the pty at this path (removed on exit)")
    p.add_argument("--pty-line-rate", type=int, default=None, metavar="BAUD",
                   help="slcan-pty: pace the adapter's output to this UART rate, as a real serial adapter")
    p.add_argument("--protocol", choices=("dbc", "canopen"), default="dbc",
                   help="the drive's face: dbc (dbc/drive.dbc, default) or canopen (CiA 301/402, dbc/pmsm_drive.eds)")
    p.add_argument("--node-id", type=_node_ids, action="extend", default=None, metavar="N[,N...]",
                   help="node id 1..31 (dbc) or 1..127 (canopen) (default 1); a list or the option repeated runs "
                   "one axis per id in this process")
    p.add_argument("--pacing", choices=PACINGS, default="realtime", help="default realtime")
    p.add_argument("--time-scale", type=float, default=1.0,
                   help="realtime only: drive seconds per wall second (e.g. 0.1 on a slow machine)")
    p.add_argument("--watchdog-ms", type=float, default=100.0, help="command watchdog timeout (default 100 ms)")
    p.add_argument("--controller", choices=CONTROLLER_NAMES, default="ptasmsc-v2", help="controller at power-up")
    p.add_argument("--no-bench", action="store_true",
                   help="serve only the drive's protocol (dbc/drive.dbc): ignore and count every bench frame "
                   "(dbc/bench.dbc) and send no BenchStatus; needs --pacing realtime (lockstep runs on the "
                   "bench's SYNC)")
    p.add_argument("--telemetry-ms", type=_telemetry_period, action="append", default=[], metavar="MESSAGE=MS",
                   help="dbc: period of a cyclic message on every axis (0 = off), e.g. TelemetrySpeed=10; the "
                   "parameters 0x0050..0x0056 stay writable per axis over CAN")
    add_set_option(p)
    p.add_argument("--duration", type=float, default=None, help="exit after this many wall seconds")
    return p


def node_main(argv: list[str]) -> int:
    """Run the drive node(s) until SIGINT/SIGTERM/SIGHUP (or --duration); returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    node_ids = args.node_id or [1]
    if len(set(node_ids)) != len(node_ids):
        parser.error(f"argument --node-id: node ids must differ, got {node_ids}")
    if not args.time_scale > 0:
        parser.error(f"argument --time-scale: must be > 0, got {args.time_scale}")
    if args.no_bench and args.pacing == "lockstep" and args.protocol == "dbc":
        parser.error("--no-bench needs --pacing realtime: lockstep time advances only on the bench's BenchSync")
    from firmware_sim.can_node.bus_options import open_bus
    from firmware_sim.config import DriveCfg
    from firmware_sim.errors import ConfigError
    from firmware_sim.slcan import BITRATES, PTY_LINE_PREFIX, open_adapter_bus
    from firmware_sim.testing.axes import AxisCfg, start_axes

    try:
        cfg = replace(DriveCfg(), **dict(args.settings))
        axis_cfgs = [AxisCfg(node_id=n, protocol=args.protocol, pacing=args.pacing, controller=args.controller,
                             watchdog_timeout_s=args.watchdog_ms / 1e3, time_scale=args.time_scale,
                             bench=not args.no_bench, telemetry_ms=dict(args.telemetry_ms), drive_cfg=cfg)
                     for n in node_ids]
    except (ConfigError, TypeError) as exc:
        parser.error(str(exc))
    adapter = None
    if args.interface == SLCAN_PTY:
        if args.channel is not None or args.bus_option:
            parser.error("--interface slcan-pty takes no --channel or --bus-option: the pty is the channel")
        if len(node_ids) > 1:
            parser.error("--interface slcan-pty serves one axis (one adapter, one bus connection)")
        if args.bitrate is not None and args.bitrate not in BITRATES.values():
            parser.error(f"--bitrate for slcan-pty must be one of {sorted(BITRATES.values())}")
        if args.pty_line_rate is not None and args.pty_line_rate <= 0:
            parser.error(f"--pty-line-rate must be > 0 baud, got {args.pty_line_rate}")
        bus, adapter = open_adapter_bus(args.pty_link, args.bitrate or 1_000_000, args.pty_line_rate)

        def axis_bus() -> object:
            return bus
    else:
        if args.channel is None or args.pty_link is not None or args.pty_line_rate is not None:
            parser.error("--channel is required (and --pty-link, --pty-line-rate are only for --interface slcan-pty)")

        def axis_bus() -> object:
            return open_bus(args.interface, args.channel, args.bitrate, args.bus_option)

    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):  # each a normal stop: bridge off, exit 0
        signal.signal(sig, lambda *_: stop.set())
    if args.duration is not None:
        timer = threading.Timer(args.duration, stop.set)
        timer.daemon = True  # a signal must still end the process before the duration is up
        timer.start()
    axes = []
    try:
        try:
            axes = start_axes(axis_cfgs, axis_bus)
        except ConfigError as exc:
            parser.error(str(exc))
        channel = adapter.path if adapter is not None else args.channel
        for axis in axes:
            print(f"pmsm-drive: node {axis.cfg.node_id} on {args.interface}:{channel}, {args.pacing} pacing, "
                  f"{args.protocol} protocol", file=sys.stderr, flush=True)
        if adapter is not None:  # once the node is ready: a client may start the moment it reads this
            print(f"{PTY_LINE_PREFIX}{adapter.path}", flush=True)
        while not stop.wait(0.2):
            if not all(axis.alive for axis in axes):
                break
    finally:
        for axis in axes:
            axis.stop(shutdown_bus=adapter is None)
        if adapter is not None:
            time.sleep(0.05)  # let the adapter pass on the drive's last heartbeat
            adapter.close()
            print(f"pmsm-drive: slcan-pty adapter counters {adapter.counters()}", file=sys.stderr)
            bus.shutdown()
    return 0
