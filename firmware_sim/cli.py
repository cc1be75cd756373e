"""``pmsm-drive``: run the emulated drive as a CAN node, or ``pmsm-drive bench`` to measure it."""

from __future__ import annotations

import argparse
import json
import sys

from firmware_sim.config import CONTROLLER_NAMES, PRECISIONS, DriveCfg
from firmware_sim.errors import DriveError


def _bench_main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="pmsm-drive bench",
                                     description="Real-time factor and tick time of one drive (200 rad/s step).")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--seconds", type=float, default=5.0, help="simulated seconds (default 5)")
    parser.add_argument("--controller", choices=CONTROLLER_NAMES, default="ptasmsc-v2")
    parser.add_argument("--precision", choices=PRECISIONS, default="float32")
    args = parser.parse_args(argv)
    if not args.seconds > 0:
        parser.error(f"--seconds must be > 0, got {args.seconds}")
    from firmware_sim.bench import run_bench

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
        from firmware_sim.can_node.node_cli import node_main

        return node_main(argv)
    except DriveError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
