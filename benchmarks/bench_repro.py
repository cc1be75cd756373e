"""Reproduction-report figures (issue 12, target 6): wall time of `pmsm-host repro` by process count.

    .venv/bin/python benchmarks/bench_repro.py [--repeat 3] [--jobs 1 2 auto] [--json]

Runs `pmsm-host repro --out <tmp>` in fresh processes with each --jobs value ("auto" = no --jobs:
the runner's own choice, see host/report/runner.py::choose_jobs) and prints the median wall time
of --repeat runs each, the process count "auto" chose, and the machine's load average (1 min)
beside them: on a shared machine a second process only helps on an idle core. Prints figures;
checks nothing.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
BIN = REPO / ".venv" / "bin"


def _repro(jobs: str, out: Path) -> float:
    argv = [str(BIN / "pmsm-host"), "repro", "--out", str(out), "--no-progress"]
    if jobs != "auto":
        argv += ["--jobs", jobs]
    started = time.perf_counter()
    subprocess.run(argv, cwd=REPO, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - started


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeat", type=int, default=3, help="runs per setting (median; default 3)")
    parser.add_argument("--jobs", nargs="+", default=["1", "2", "auto"], help="settings (default: 1 2 auto)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args()
    from host.report.build import check_controllers, make_specs, select_scenarios
    from host.report.figures import FIGURES
    from host.report.runner import choose_jobs, estimate_work_s

    specs = make_specs(select_scenarios(REPO / "scenarios", None), check_controllers(None))
    work = estimate_work_s(specs, len(FIGURES))
    figures: dict[str, object] = {"estimated_work_s": round(work, 2), "cores": os.cpu_count(),
                                  "load_1min_before": os.getloadavg()[0]}
    with tempfile.TemporaryDirectory() as tmp:
        for jobs in args.jobs:
            if jobs == "auto":
                figures["auto_jobs_now"] = choose_jobs(work)
            times = [_repro(jobs, Path(tmp) / f"out-{jobs}-{i}") for i in range(args.repeat)]
            figures[f"jobs_{jobs}_median_s"] = round(statistics.median(times), 2)
            figures[f"jobs_{jobs}_min_s"] = round(min(times), 2)
    figures["load_1min_after"] = os.getloadavg()[0]
    if args.json:
        print(json.dumps(figures))
        return
    print(f"pmsm-host repro, {len(specs)} runs + {len(FIGURES)} figures (estimated {work:.1f} s of work), "
          f"load {figures['load_1min_before']:.1f} -> {figures['load_1min_after']:.1f} on {figures['cores']} cores:")
    for jobs in args.jobs:
        extra = f"  (chose {figures['auto_jobs_now']} now)" if jobs == "auto" else ""
        print(f"  --jobs {jobs:4s}  median {figures[f'jobs_{jobs}_median_s']:6.2f} s  "
              f"(min {figures[f'jobs_{jobs}_min_s']:.2f}, {args.repeat} runs){extra}")


if __name__ == "__main__":
    main()
