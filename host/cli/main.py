"""``pmsm-host``: the host-side command line (one module per subcommand in host/cli/).

Building the parser imports only the standard library and light modules: each subcommand imports
numpy, numba, python-can and matplotlib inside the function that runs it, so ``--help`` is quick.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from firmware_sim.cli_options import VersionAction
from firmware_sim.errors import DriveError
from host.cli.signals import Terminated, exit_status, handle_termination
from host.errors import HostError, UsageError

SUBCOMMANDS = ("simulate", "run", "analyze", "repro", "scenarios", "inspect", "compare")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every subcommand whose module is present."""
    parser = argparse.ArgumentParser(
        prog="pmsm-host", description="Host supervisor of the emulated PMSM drive: simulate, run over CAN, "
        "analyze logs, reproduce the paper.")
    parser.add_argument("--version", action=VersionAction, prog="pmsm-host")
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
    for name, sub_parser in sub.choices.items():
        sub_parser.set_defaults(_parser=sub_parser, _command=name)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the process exit status.

    0 ok, 1 error, 2 usage error, 130 / 143 / 129 interrupted by SIGINT / SIGTERM / SIGHUP.
    """
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        with handle_termination():
            return int(args.func(args) or 0)
    except UsageError as exc:
        getattr(args, "_parser", parser).error(str(exc))  # exits 2 with the usage line, as argparse does
    except (HostError, DriveError, OSError) as exc:
        if args.debug:
            raise
        if isinstance(exc, BrokenPipeError):
            return _broken_pipe()
        print(f"error: {exc}", file=sys.stderr)
        return 1
    except (KeyboardInterrupt, Terminated) as exc:
        print("interrupted" if not isinstance(exc, Terminated) else f"terminated by {exc.name}", file=sys.stderr)
        return exit_status(exc)
    except Exception as exc:  # a bug, not a user error: one line, the traceback with --debug
        if args.debug:
            raise
        print(f"error: internal error {type(exc).__name__}: {exc} (a bug: please report it with the output of "
              f"--debug)", file=sys.stderr)
        return 1
    return 1  # not reached: parser.error exits


def _broken_pipe() -> int:
    """stdout was closed by the reader (``| head``): quiet exit, as coreutils do."""
    import contextlib
    import os

    with contextlib.suppress(OSError):
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    return 141  # 128 + SIGPIPE


def console_main() -> None:
    """The console script: main() with a quiet exit when stdout is closed early."""
    try:
        status = main()
        sys.stdout.flush()
    except BrokenPipeError:
        status = _broken_pipe()
    sys.exit(status)


if __name__ == "__main__":
    console_main()
