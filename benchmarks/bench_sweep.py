"""Sweep throughput (issue 13): aggregate drive-seconds per wall second of a Case 2 sweep, and its ratio
to 2 × the single-drive ``pmsm-drive bench`` real-time factor measured in the same run.

    .venv/bin/python benchmarks/bench_sweep.py [--runs 1000] [--jobs 2] [--batch-size 16] [--json]
    nice .venv/bin/python benchmarks/bench_sweep.py --runs 100000 --no-single   # memory for 100k runs

1. ``pmsm-drive bench --json`` in a fresh process: the single drive's RTF (1 ms slices, as the CAN node
   runs) and its one-compiled-call RTF.
2. A warm-up sweep of a few runs (loads the numba cache of the batch kernel), then the timed Case 2
   sweep: ``--runs`` plants (J 0.5-1.5×, R_s 0.5-2×, psi_f 0.8-1.2×) with ptasmsc-v2, in this process,
   no figures (rows.csv, summary.json and report.md are written); aggregate = runs × 0.6 s / wall time.
   Also the CPU time of this process over the sweep (both threads) and its peak RSS.

The ratio's denominator is 2 × the single-drive RTF because the machine has 2 cores: 1.0 means the
sweep uses both cores as well as two single drives would. The machine is shared: the load average
is printed beside the figures, and so is the CPU time (wall clock on a loaded machine measures the
neighbours; drive-s per CPU-s does not). ``--no-single`` skips step 1 (e.g. for a memory run of 100,000
runs). Prints figures; checks nothing.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
CASE2 = REPO / "scenarios" / "case2_step.toml"
VARY = ["J=uniform:0.5:1.5", "R_s=uniform:0.5:2", "psi_f=uniform:0.8:1.2"]


def _single_drive_rtf() -> dict[str, float]:
    out = subprocess.run([str(REPO / ".venv" / "bin" / "pmsm-drive"), "bench", "--json", "--seconds", "5"],
                         check=True, capture_output=True, text=True).stdout
    r = json.loads(out)
    return {"rtf": r["rtf"], "rtf_one_call": r["rtf_one_call"]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=1000)
    ap.add_argument("--jobs", type=int, default=2, help="lanes of the sweep (threads that each run whole batches)")
    ap.add_argument("--batch-size", type=int, default=16)
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--no-single", action="store_true", help="skip the single-drive bench (step 1)")
    args = ap.parse_args()

    from host.sweep import run_sweep
    from host.sweep.space import Space

    load_before = os.getloadavg()[0]
    single = None if args.no_single else _single_drive_rtf()
    with tempfile.TemporaryDirectory() as tmp:
        warm = Space.from_options(VARY, [], 2 * args.jobs, 0)
        run_sweep(CASE2, ["ptasmsc-v2"], warm, Path(tmp) / "warm", jobs=args.jobs, batch_size=args.batch_size,
                  progress=False, figures=False)
        space = Space.from_options(VARY, [], args.runs, 1)
        t0, c0 = time.perf_counter(), time.process_time()
        res = run_sweep(CASE2, ["ptasmsc-v2"], space, Path(tmp) / "sweep", jobs=args.jobs,
                        batch_size=args.batch_size, progress=args.runs > 20000, figures=False)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    drive_s = len(res.rows) * 0.6
    aggregate = drive_s / wall
    figures = {
        "runs": len(res.rows), "wall_s": wall, "cpu_s": cpu, "aggregate_drive_s_per_s": aggregate,
        "drive_s_per_cpu_s": drive_s / cpu, "cpu_ms_per_run": 1e3 * cpu / len(res.rows),
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        "jobs": args.jobs, "batch_size": args.batch_size,
        "loadavg_1min_before": load_before, "loadavg_1min_after": os.getloadavg()[0],
    }
    if single is not None:
        figures.update({
            "single_drive_rtf": single["rtf"], "single_drive_rtf_one_call": single["rtf_one_call"],
            "ratio_to_2x_single_rtf": aggregate / (2 * single["rtf"]),
            "ratio_to_2x_single_rtf_one_call": aggregate / (2 * single["rtf_one_call"]),
        })
    if args.json:
        print(json.dumps(figures))
        return
    print(f"Case 2 sweep: {figures['runs']} runs x 0.6 s in {wall:.2f} s wall, {cpu:.2f} s CPU "
          f"({args.jobs} lanes, batches of {args.batch_size})")
    print(f"  aggregate: {aggregate:.0f} drive-s/s (wall); {figures['drive_s_per_cpu_s']:.0f} drive-s per CPU-s "
          f"({figures['cpu_ms_per_run']:.2f} ms CPU per run)")
    if single is not None:
        print(f"  single drive (pmsm-drive bench): RTF {single['rtf']:.0f} (1 ms slices), "
              f"{single['rtf_one_call']:.0f} (one call)")
        print(f"  ratio to 2 x single-drive RTF: {figures['ratio_to_2x_single_rtf']:.2f} "
              f"(to 2 x one-call RTF: {figures['ratio_to_2x_single_rtf_one_call']:.2f})")
    print(f"  peak RSS {figures['peak_rss_mb']:.0f} MB; load average {load_before:.1f} -> "
          f"{figures['loadavg_1min_after']:.1f}")


if __name__ == "__main__":
    main()
