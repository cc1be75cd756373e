"""Drive figures (issue 12, target 1): real-time factor of one drive, sliced and in one compiled call.

    .venv/bin/python benchmarks/bench_drive.py [--repeat 9] [--seconds 5] [--json]

1. ``pmsm-drive bench --json`` in --repeat fresh processes: the median real-time factor in 1 ms slices
   (``Drive.run(10, 200.0)``, as the CAN node runs them), the median of the "one compiled call, no
   slices" figure, and the median slice tick time. Target: sliced RTF >= 300.
2. In this process, where the time of a slice goes: a ``Drive.run`` call of 0 ticks (the per-call
   overhead: Python wrapper and the call into compiled code), the same through numba's dispatcher
   (what ``Drive`` avoids after its first call), and the compiled tick of a long run, per tick.

The machine is shared: the load average (1 min) before and after is printed beside the figures.
Prints figures; checks nothing.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
BIN = REPO / ".venv" / "bin"


def _bench_processes(repeat: int, seconds: float) -> dict[str, float]:
    runs = []
    for _ in range(repeat):
        out = subprocess.run([str(BIN / "pmsm-drive"), "bench", "--json", "--seconds", str(seconds)], check=True,
                             capture_output=True, text=True).stdout
        runs.append(json.loads(out))
    return {"rtf_sliced_median": statistics.median(r["rtf"] for r in runs),
            "rtf_sliced_max": max(r["rtf"] for r in runs),
            "rtf_one_call_median": statistics.median(r["rtf_one_call"] for r in runs),
            "tick_us_p50_median": statistics.median(r["tick_us_p50"] for r in runs),
            "tick_us_one_call_median": statistics.median(r["tick_us_one_call"] for r in runs)}


def _best_us(fn, calls: int, rounds: int = 7) -> float:
    best = float("inf")
    for _ in range(rounds):
        t0 = time.perf_counter_ns()
        for _ in range(calls):
            fn()
        best = min(best, (time.perf_counter_ns() - t0) / calls / 1e3)
    return best


def _breakdown() -> dict[str, float]:
    from firmware_sim.drive import _NO_INPUTS, _NO_LOG, Drive
    from firmware_sim.mcu.tick import run_ticks

    drive = Drive()
    drive.run(1, 0.0)
    drive.enable()
    drive.run(1000, 200.0)
    record = drive._record
    per_call = _best_us(lambda: drive.run(0, 200.0), 20_000)
    dispatcher = _best_us(lambda: run_ticks(0, record, 200.0, 0.0, 0.0, _NO_INPUTS, _NO_LOG), 20_000)
    slice_us = _best_us(lambda: drive.run(10, 200.0), 20_000)
    n = 500_000
    tick = _best_us(lambda: drive.run(n, 200.0), 1, rounds=3) / n
    return {"drive_run_0_ticks_us": per_call, "dispatcher_call_0_ticks_us": dispatcher,
            "slice_10_ticks_us_best": slice_us, "compiled_tick_us_best": tick}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeat", type=int, default=9, help="bench processes (median; default 9)")
    parser.add_argument("--seconds", type=float, default=5.0, help="simulated seconds per bench (default 5)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args()
    load_before = os.getloadavg()[0]
    figures = {**_bench_processes(args.repeat, args.seconds), **_breakdown()}
    figures.update(load_1min_before=load_before, load_1min_after=os.getloadavg()[0], cores=os.cpu_count())
    if args.json:
        print(json.dumps(figures))
        return
    print(f"pmsm-drive bench, median of {args.repeat} processes (load {load_before:.1f} -> "
          f"{figures['load_1min_after']:.1f} on {figures['cores']} cores):")
    print(f"  RTF, 1 ms slices      {figures['rtf_sliced_median']:8.1f}   (best {figures['rtf_sliced_max']:.1f}; "
          "target >= 300)")
    print(f"  RTF, one call         {figures['rtf_one_call_median']:8.1f}")
    print(f"  tick, slice p50       {figures['tick_us_p50_median']:8.3f} µs")
    print(f"  tick, one call        {figures['tick_us_one_call_median']:8.3f} µs")
    print("where a slice goes (best of 7 rounds, this process):")
    print(f"  Drive.run, 0 ticks    {figures['drive_run_0_ticks_us']:8.3f} µs  (per-call overhead)")
    print(f"  via numba dispatcher  {figures['dispatcher_call_0_ticks_us']:8.3f} µs  (0 ticks, avoided after "
          "the first call)")
    print(f"  Drive.run, 10 ticks   {figures['slice_10_ticks_us_best']:8.3f} µs  (one 1 ms slice)")
    print(f"  compiled tick         {figures['compiled_tick_us_best']:8.3f} µs")


if __name__ == "__main__":
    main()
