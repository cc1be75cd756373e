"""``pmsm-drive -i I -c C [--node-id N] [--pacing realtime|lockstep]``: the drive process.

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


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="pmsm-drive",
        usage="pmsm-drive [-h] [--version] -i INTERFACE [-c CHANNEL] [options]\n       pmsm-drive bench [-h] [options]",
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
    p.add_argument("--node-id", type=int, default=1, help="node id 1..31 (default 1)")
    p.add_argument("--pacing", choices=PACINGS, default="realtime", help="default realtime")
    p.add_argument("--time-scale", type=float, default=1.0,
                   help="realtime only: drive seconds per wall second (e.g. 0.1 on a slow machine)")
    p.add_argument("--watchdog-ms", type=float, default=100.0, help="command watchdog timeout (default 100 ms)")
    p.add_argument("--controller", choices=CONTROLLER_NAMES, default="ptasmsc-v2", help="controller at power-up")
    p.add_argument("--no-bench", action="store_true",
                   help="serve only the drive's protocol (dbc/drive.dbc): ignore and count every bench frame "
                   "(dbc/bench.dbc) and send no BenchStatus; needs --pacing realtime (lockstep runs on the "
                   "bench's SYNC)")
    add_set_option(p)
    p.add_argument("--duration", type=float, default=None, help="exit after this many wall seconds")
    return p


def node_main(argv: list[str]) -> int:
    """Run the drive node until SIGINT/SIGTERM/SIGHUP (or --duration); returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if not args.time_scale > 0:
        parser.error(f"argument --time-scale: must be > 0, got {args.time_scale}")
    if args.no_bench and args.pacing == "lockstep":
        parser.error("--no-bench needs --pacing realtime: lockstep time advances only on the bench's BenchSync")
    from firmware_sim.can_node.bus_options import open_bus
    from firmware_sim.can_node.node import DriveNode, NodeCfg
    from firmware_sim.can_node.pacing import PacingCfg, serve
    from firmware_sim.config import DriveCfg
    from firmware_sim.drive import Drive
    from firmware_sim.errors import ConfigError
    from firmware_sim.slcan import BITRATES, PTY_LINE_PREFIX, open_adapter_bus

    try:
        cfg = replace(DriveCfg(), **dict(args.settings))
        node_cfg = NodeCfg(node_id=args.node_id, watchdog_timeout_s=args.watchdog_ms / 1e3, bench=not args.no_bench)
    except (ConfigError, TypeError) as exc:
        parser.error(str(exc))
    adapter = None
    if args.interface == SLCAN_PTY:
        if args.channel is not None or args.bus_option:
            parser.error("--interface slcan-pty takes no --channel or --bus-option: the pty is the channel")
        if args.bitrate is not None and args.bitrate not in BITRATES.values():
            parser.error(f"--bitrate for slcan-pty must be one of {sorted(BITRATES.values())}")
        if args.pty_line_rate is not None and args.pty_line_rate <= 0:
            parser.error(f"--pty-line-rate must be > 0 baud, got {args.pty_line_rate}")
        bus, adapter = open_adapter_bus(args.pty_link, args.bitrate or 1_000_000, args.pty_line_rate)
    else:
        if args.channel is None or args.pty_link is not None or args.pty_line_rate is not None:
            parser.error("--channel is required (and --pty-link, --pty-line-rate are only for --interface slcan-pty)")
        bus = open_bus(args.interface, args.channel, args.bitrate, args.bus_option)
    stop = threading.Event()
    received: list[int] = []

    def on_signal(signum: int, _frame: object) -> None:
        received.append(signum)
        stop.set()

    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, on_signal)
    if args.duration is not None:
        timer = threading.Timer(args.duration, stop.set)
        timer.daemon = True  # a signal must still end the process before the duration is up
        timer.start()
    try:
        node = DriveNode(bus, Drive(cfg=cfg, controller=args.controller), node_cfg)
        channel = adapter.path if adapter is not None else args.channel
        print(f"pmsm-drive: node {args.node_id} on {args.interface}:{channel}, {args.pacing} pacing",
              file=sys.stderr, flush=True)
        if adapter is not None:  # once the node is ready: a client may start the moment it reads this
            print(f"{PTY_LINE_PREFIX}{adapter.path}", flush=True)
        serve(node, PacingCfg(mode=args.pacing, time_scale=args.time_scale), stop)
    finally:
        if adapter is not None:
            time.sleep(0.05)  # let the adapter pass on the drive's last heartbeat
            adapter.close()
            print(f"pmsm-drive: slcan-pty adapter counters {adapter.counters()}", file=sys.stderr)
        bus.shutdown()
    return 0
