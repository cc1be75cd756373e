"""``pmsm-host sweep SCENARIO``: Monte Carlo and grid sweeps over plants, loads, noise and sensors."""

from __future__ import annotations

import argparse
import os
import shlex
import sys
from pathlib import Path

from firmware_sim.config import CONTROLLER_NAMES
from host.errors import HostError
from host.sweep import run_sweep
from host.sweep.engine import DEFAULT_BATCH_SIZE, check_jobs
from host.sweep.results import parse_spec
from host.sweep.space import DISTRIBUTIONS, KEYS, Space

BASE_CONTROLLERS = ("pi-paper", "pi", "ptsmc", "ptasmsc-v1", "ptasmsc-v2")


def add_subparser(sub: argparse._SubParsersAction) -> None:
    keys = "; ".join(f"{k}: {info.description}" for k, info in KEYS.items())
    p = sub.add_parser(
        "sweep", help="robustness sweep: Monte Carlo (--vary) or grid (--grid) over plants, loads, sensors",
        description="Run SCENARIO for many plants with each controller and write rows.csv (one row per run: "
        "inputs, the 14 metrics, status, fault), summary.json (p5/p50/p95, failure rate, worst case), "
        "report.md (which controller meets the spec for what fraction of plants) and figures to --out. "
        f"Keys: {keys}. Distributions: {'; '.join(DISTRIBUTIONS.values())}.",
        epilog="Example: pmsm-host sweep scenarios/case2_step.toml --controller ptsmc --controller ptasmsc-v2 "
        "--runs 200 --seed 1 --vary J=uniform:0.5:1.5 --vary R_s=uniform:0.5:2 --out out/sweep_case2")
    p.add_argument("scenario", help="scenario TOML file, or the name of a shipped one (e.g. case2_step)")
    p.add_argument("--controller", action="append", choices=CONTROLLER_NAMES, metavar="NAME", default=None,
                   help=f"controller, repeatable (default: the five base controllers {' '.join(BASE_CONTROLLERS)})")
    p.add_argument("--runs", type=int, default=1, metavar="N",
                   help="Monte Carlo runs (per grid point, if there is a grid) (default 1)")
    p.add_argument("--seed", type=int, default=0, metavar="S", help="seed of the sweep (default 0)")
    p.add_argument("--vary", action="append", default=[], metavar="KEY=DIST", help="draw KEY from DIST per run")
    p.add_argument("--grid", action="append", default=[], metavar="KEY=v1,v2,...",
                   help="full factorial over these values of KEY")
    p.add_argument("--spec", action="append", default=[], metavar="METRIC<=VALUE",
                   help="a run passes if no fault and every such metric is at most VALUE (default: the loosest "
                   "value the paper claims for the scenario's metrics)")
    p.add_argument("--out", type=Path, default=None, help="output folder (default out/sweep/<scenario>)")
    p.add_argument("--jobs", type=int, default=1, metavar="N",
                   help=f"lanes: threads that each run whole batches side by side (default 1; {os.cpu_count()} cores "
                   "here)")
    p.add_argument("--batch-size", type=int, default=DEFAULT_BATCH_SIZE, metavar="N",
                   help=f"runs per task (default {DEFAULT_BATCH_SIZE})")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="Dask scheduler (e.g. tcp://127.0.0.1:8786); needs the [sweep] extra")
    p.add_argument("--no-figures", action="store_true", help="skip the figures")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_do_sweep, _parser=p)


def _do_sweep(args: argparse.Namespace) -> int:
    parser: argparse.ArgumentParser = args._parser
    try:
        space = Space.from_options(args.vary, args.grid, args.runs, args.seed)
        limits = parse_spec(args.spec)
        if args.jobs < 1:
            raise HostError(f"--jobs must be >= 1, got {args.jobs}")
        if args.scheduler is None:  # lanes of this process: one per core at most
            check_jobs(args.jobs)
        if args.batch_size < 1:
            raise HostError(f"--batch-size must be >= 1, got {args.batch_size}")
    except HostError as exc:
        parser.error(str(exc))
    from host.scenario_library import find_scenario

    scenario = find_scenario(args.scenario)
    controllers = tuple(dict.fromkeys(args.controller or BASE_CONTROLLERS))
    out = args.out or Path("out") / "sweep" / scenario.stem
    command = shlex.join(["pmsm-host", *sys.argv[2:]] if sys.argv[1:2] == ["sweep"] else ["pmsm-host", "sweep"])
    res = run_sweep(scenario, controllers, space, out, spec_limits=limits, jobs=args.jobs,
                    batch_size=args.batch_size, scheduler=args.scheduler, progress=not args.no_progress,
                    figures=not args.no_figures, command=command)
    rate = len(res.rows) / res.elapsed_s if res.elapsed_s > 0 else float("inf")
    print(f"sweep: {len(res.rows)} runs in {res.elapsed_s:.1f} s ({rate:.1f} runs/s); spec: {res.spec.describe()}")
    for c, e in res.summary.items():
        st = e["status"]
        print(f"  {c}: {100 * e['pass_rate']:.1f} % of plants meet the spec "
              f"({st['fault']} faults, {st['diverged']} diverged, {st['invalid']} invalid)")
    print(f"wrote {out}/rows.csv, summary.json, report.md and {len(res.figures)} figures")
    return 0
