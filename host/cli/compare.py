"""``pmsm-host compare A.log B.log``: are two CAN logs the same run? Exit 0 if so, 1 if not (2: usage error).

Lockstep runs of one scenario are compared frame by frame (the first differing frame, decoded, in
words); other pairs signal by signal on a common time base with tolerances. See docs/inspect.md.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path


def _tolerance(text: str) -> tuple[str, float]:
    name, sep, value = text.rpartition("=")
    if not sep:
        name, value = "*", text
    try:
        number = float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected VALUE or SIGNAL=VALUE, got {text!r}") from None
    if not math.isfinite(number) or number < 0:
        raise argparse.ArgumentTypeError(f"tolerance must be a finite number >= 0, got {value}")
    return name or "*", number


def add_subparser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("compare", help="compare two CAN logs (frame by frame or signal by signal); exit 0 if equal",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("log_a", type=Path, metavar="A.log", help="reference log (e.g. the golden one)")
    p.add_argument("log_b", type=Path, metavar="B.log", help="log to check against it")
    p.add_argument("--signals", nargs="+", default=(), metavar="SIGNAL",
                   help="compare only these signals: Message.Signal or a bare signal name (default: all)")
    p.add_argument("--tol", type=_tolerance, action="append", default=[], metavar="[SIGNAL=]VALUE",
                   help="absolute tolerance, for all signals or one (repeatable; default 0: exact)")
    p.add_argument("--mode", choices=("auto", "frames", "signals"), default="auto",
                   help="frames (lockstep runs), signals, or auto: frames when the logs' first frames align")
    p.add_argument("--ignore", nargs="*", default=None, metavar="MESSAGE[.SIGNAL]",
                   help="content not to compare (default: McuStatus, which measures the host machine's "
                   "wall clock; give --ignore with no names to compare everything)")
    p.add_argument("--dbc", type=Path, action="append", default=None, metavar="FILE",
                   help="CAN database (repeatable; default: the project's drive.dbc and bench.dbc)")
    p.add_argument("--no-dbc", action="store_true", help="frames only, no decoding")
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")
    p.set_defaults(func=_do_compare, parser=p)


def _do_compare(args: argparse.Namespace) -> int:
    from host.inspect.compare import CompareOptions, compare_logs  # numpy and cantools: not for --help

    if args.no_dbc and (args.dbc or args.signals or args.tol):
        args.parser.error("--no-dbc excludes --dbc, --signals and --tol")
    if args.no_dbc and args.mode == "signals":
        args.parser.error("--mode signals needs a DBC")
    options = CompareOptions(signals=tuple(args.signals), tolerances=dict(args.tol), mode=args.mode,
                             dbc=tuple(args.dbc) if args.dbc else None, use_dbc=not args.no_dbc,
                             **({} if args.ignore is None else {"ignore": tuple(args.ignore)}))
    result = compare_logs(args.log_a, args.log_b, options)
    if args.json:
        print(json.dumps(result.to_json()))
    else:
        print(f"{args.log_a} vs {args.log_b} ({result.mode}): {result.summary}")
    return 0 if result.equal else 1
