"""``pmsm-host repro``: run every case with every controller and write the paper-reproduction report."""

from __future__ import annotations

import argparse
import os
import shlex
import sys
from pathlib import Path

from firmware_sim.config import CONTROLLER_NAMES
from host.errors import HostError


def add_subparser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "repro", help="reproduce the paper: all cases x controllers, bounds, verdicts, figures",
        description="Run every scenario (scenarios/*.toml) with every controller, plus the sensitivity variants "
        "(1 kHz speed loop, Table 3 gains), in parallel; write report.md (paper vs ours, deviations, physical "
        "bounds, verdicts, sensitivity), results.json and the figures of Figs. 5-9 to --out.")
    p.add_argument("--out", type=Path, default=Path("docs/repro"), help="output folder (default docs/repro)")
    p.add_argument("--cases", nargs="+", metavar="NAME", default=None,
                   help="scenario names (file stems in scenarios/; default: all)")
    p.add_argument("--controllers", nargs="+", metavar="NAME", default=None,
                   help=f"controllers (default: all, {' '.join(CONTROLLER_NAMES)})")
    p.add_argument("--jobs", type=int, default=None, metavar="N",
                   help=f"worker processes (default: all cores, {os.cpu_count()} here)")
    p.add_argument("--scenarios", type=Path, default=None, metavar="DIR",
                   help="scenario folder (default: ./scenarios)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_do_repro)


def _command(args: argparse.Namespace) -> str:
    parts = ["pmsm-host", "repro"]
    if args.out != Path("docs/repro"):
        parts += ["--out", str(args.out)]
    if args.cases:
        parts += ["--cases", *args.cases]
    if args.controllers:
        parts += ["--controllers", *args.controllers]
    return shlex.join(parts)


def _do_repro(args: argparse.Namespace) -> int:
    if args.jobs is not None and args.jobs < 1:
        raise HostError(f"--jobs must be >= 1, got {args.jobs}")
    from host.report import build_report

    res = build_report(args.out, cases=args.cases, controllers=args.controllers, jobs=args.jobs,
                       scenario_dir=args.scenarios, progress=not args.no_progress, command=_command(args))
    counts = ", ".join(f"{n} {s}" for s, n in sorted(res.verdict_counts.items()))
    print(f"repro: {res.n_runs} runs in {res.elapsed_s:.1f} s; verdicts: {counts}")
    print(f"wrote {res.report}, {res.results_json} and {len(res.figures)} figures in {res.out_dir}")
    sys.stdout.flush()
    return 0
