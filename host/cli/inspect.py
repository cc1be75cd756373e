"""``pmsm-host inspect LOG``: timing, E2E, bus load, the drive's timeline and latencies of any CAN log.

Works on candump ``.log``, ``.asc``, ``.blf`` (anything python-can reads), with the project's drive and bench
DBCs by default or the ones given. See docs/inspect.md for every figure and the ``--json`` schema.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {value}")
    return value


def _number(low: float, inclusive: bool = True):
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
        if not (value >= low if inclusive else value > low) or value != value or value == float("inf"):
            raise argparse.ArgumentTypeError(f"must be {'>=' if inclusive else '>'} {low:g}, got {text}")
        return value
    return parse


def add_subparser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("inspect", help="timing, E2E, bus load, drive timeline and latency of a CAN log",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("log", type=Path, help="candump .log, .asc or .blf")
    p.add_argument("--dbc", type=Path, action="append", default=None, metavar="FILE",
                   help="CAN database (repeatable; default: the project's drive.dbc and bench.dbc)")
    p.add_argument("--no-dbc", action="store_true", help="no database: timing and load per identifier only")
    p.add_argument("--exact-ids", action="store_true",
                   help="match frame ids to the DBC exactly (default: also the drive's node addressing)")
    p.add_argument("-c", "--channel", default=None, metavar="NAME",
                   help="inspect only this interface's frames (needed for a log of several, e.g. candump any)")
    p.add_argument("-b", "--bitrate", type=_positive_int, default=None,
                   help="bus bit rate in bit/s (default: the DBC's Baudrate attribute)")
    p.add_argument("--period-tol", type=_number(0.0), default=10.0, metavar="PCT",
                   help="period tolerance in %% of the cycle time (default 10)")
    p.add_argument("--period-tol-ms", type=_number(0.0), default=0.2, metavar="MS",
                   help="smallest period tolerance in ms (default 0.2); the band is the larger of the two")
    p.add_argument("--window-ms", type=_number(0.0, inclusive=False), default=100.0,
                   help="bus-load sliding window in ms (default 100)")
    p.add_argument("--step-ms", type=_number(0.0, inclusive=False), default=10.0,
                   help="bus-load bin width in ms (default 10; the window is a whole number of bins)")
    p.add_argument("--json", action="store_true", help="print the report as one JSON object (docs/inspect.md)")
    p.add_argument("--out", type=Path, default=None,
                   help="folder for inspect.json and the figures (bus_load.png, periods.png, timeline.png)")
    p.set_defaults(func=_do_inspect, parser=p)


def _do_inspect(args: argparse.Namespace) -> int:
    # numpy, cantools and matplotlib are imported here, not when the parser is built: --help stays quick
    from tqdm import tqdm

    from host.inspect.figures import write_figures
    from host.inspect.inspector import InspectOptions, inspect_log
    from host.inspect.report import to_json, to_text
    from host.inspect.timing import Tolerance

    if args.no_dbc and args.dbc:
        args.parser.error("--dbc and --no-dbc exclude each other")
    if args.step_ms > args.window_ms:
        args.parser.error(f"--step-ms {args.step_ms:g} is longer than --window-ms {args.window_ms:g}")
    options = InspectOptions(dbc=tuple(args.dbc) if args.dbc else None, use_dbc=not args.no_dbc,
                             bitrate=args.bitrate, tolerance=Tolerance(args.period_tol / 100, args.period_tol_ms / 1e3),
                             window_s=args.window_ms / 1e3, step_s=args.step_ms / 1e3, exact_ids=args.exact_ids,
                             channel=args.channel)
    with tqdm(desc=f"inspect {args.log.name}", unit=" frames", unit_scale=True, disable=None, file=sys.stderr,
              leave=False) as bar:
        inspection = inspect_log(args.log, options, progress=bar.update)
    report = to_json(inspection)
    if args.out is not None:
        skipped = write_figures(inspection, report, args.out)
        report["figures"] = {name: {"written": why is None, "reason": why} for name, why in skipped.items()}
        (args.out / "inspect.json").write_text(json.dumps(report, indent=1) + "\n", encoding="utf-8")
    if args.json:
        print(json.dumps(report))
    else:
        print(to_text(report))
        if args.out is not None:
            for name, state in report["figures"].items():
                print(f"{args.out / name}: " + ("written" if state["written"] else f"not drawn: {state['reason']}"))
    return 0
