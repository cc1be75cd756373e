"""``pmsm-drive``: run the emulated drive as a CAN node, or ``pmsm-drive bench`` to measure it.

Building the parsers imports only the standard library and the drive's configuration: numba and
python-can are imported by the command that runs, so ``--help`` and ``--version`` are quick.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys

from firmware_sim.cli_options import version_text
from firmware_sim.config import CONTROLLER_NAMES, PRECISIONS
from firmware_sim.errors import DriveError


def build_bench_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="pmsm-drive bench",
                                     description="Real-time factor and tick time of one drive (200 rad/s step).")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--seconds", type=float, default=5.0, help="simulated seconds (default 5)")
    parser.add_argument("--controller", choices=CONTROLLER_NAMES, default="ptasmsc-v2",
                        help="speed controller (default ptasmsc-v2)")
    parser.add_argument("--precision", choices=PRECISIONS, default="float32",
                        help="firmware arithmetic (default float32, as on the MCU)")
    return parser


def _bench_main(argv: list[str]) -> int:
    parser = build_bench_parser()
    args = parser.parse_args(argv)
    if not args.seconds > 0:
        parser.error(f"argument --seconds: must be > 0, got {args.seconds}")
    from firmware_sim.bench import run_bench
    from firmware_sim.config import DriveCfg

    result = run_bench(args.seconds, args.controller, DriveCfg(precision=args.precision))
    if args.json:
        print(json.dumps(result.as_dict()))
    else:
        print(f"controller {result.controller} ({result.precision}), {result.simulated_s:g} s simulated at 10 kHz")
        print(f"  real-time factor  {result.rtf:10.1f} x  (1 ms slices; {result.rtf_cpu:.1f} x of CPU time)")
        print(f"  one call          {result.rtf_one_call:10.1f} x  (no slices: the compiled limit)")
        print(f"  ticks per second  {result.ticks_per_s:10.0f}")
        print(f"  tick time p50     {result.tick_us_p50:10.3f} µs")
        print(f"  tick time p99     {result.tick_us_p99:10.3f} µs  (of a 100 µs budget)")
    return 0


def main(argv: list[str] | None = None) -> int:
    """Entry point: ``bench`` measures; anything else runs the drive as a CAN node."""
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        if argv and argv[0] == "bench":
            return _bench_main(argv[1:])
        if argv and argv[0] == "--version":
            print(version_text("pmsm-drive"))
            return 0
        from firmware_sim.can_node.node_cli import node_main

        return node_main(argv)
    except BrokenPipeError:
        raise  # stdout closed by its reader: console_main exits quietly
    except (DriveError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130
    except Exception as exc:  # a bug, not a user error: one line instead of a traceback
        print(f"error: internal error {type(exc).__name__}: {exc} (a bug: please report it)", file=sys.stderr)
        return 1


def _quiet_broken_pipe() -> int:
    """stdout was closed by its reader (``| head``): exit quietly, as coreutils do."""
    with contextlib.suppress(OSError):
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    return 141


def console_main() -> None:
    """The console script."""
    try:
        status = main()
        sys.stdout.flush()
    except BrokenPipeError:
        status = _quiet_broken_pipe()
    sys.exit(status)


if __name__ == "__main__":
    console_main()
