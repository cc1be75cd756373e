"""``pmsm-host``: the host-side command line (one module per subcommand in host/cli/)."""

from __future__ import annotations

import argparse
import importlib
import sys

from firmware_sim.errors import DriveError
from host.errors import HostError

SUBCOMMANDS = ("simulate", "run", "analyze", "repro", "sweep")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every subcommand whose module is present."""
    parser = argparse.ArgumentParser(
        prog="pmsm-host", description="Host supervisor of the emulated PMSM drive: simulate, run over CAN, "
        "analyze logs, reproduce the paper.")
    parser.add_argument("--debug", action="store_true", help="show tracebacks of errors")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in SUBCOMMANDS:
        try:
            module = importlib.import_module(f"host.cli.{name}")
        except ModuleNotFoundError as exc:
            if exc.name != f"host.cli.{name}":
                raise
            continue
        module.add_subparser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the process exit status (0 ok, 1 error, 130 interrupted)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (HostError, DriveError, OSError) as exc:
        if args.debug:
            raise
        print(f"error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
