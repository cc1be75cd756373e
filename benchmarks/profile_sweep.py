"""Where a sweep's time goes (issue 13): CPU time per run of each step, and a cProfile of ``run_local``.

    .venv/bin/python benchmarks/profile_sweep.py [--runs 1000] [--batch-size 16] [--jobs 2] [--top 25]

1. Steps, one after the other, for ``--runs`` Case 2 runs (ptasmsc-v2, J 0.5-1.5×, R_s 0.5-2×,
   psi_f 0.8-1.2×): set-up (drawing the inputs, settings, drives, input tables: ``RowsBatch(...)``), the
   compiled work (``.run(False)``: the ticks, then the metrics of the kept samples, on this thread alone as a
   lane of ``run_local`` runs them), and the rows (``.rows()``:
   a dict per run). The compiled metrics alone are timed again on the same samples after each ``.run()``
   (``host.analysis.evaluate.batch_metric_values``) and shown apart from the ticks. Each as CPU ms per run
   of this process (all threads), which a loaded machine disturbs less than wall time.
2. cProfile of ``run_local`` (the pipeline) for the same runs, sorted by own time. cProfile sees only the
   calling thread: the compiled ticks run on the lanes' threads and show up as waiting on
   ``Future.result``. The top functions are printed.

Prints figures; checks nothing. Also prints the load average.
"""

from __future__ import annotations

import argparse
import cProfile
import os
import pstats
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
CASE2 = REPO / "scenarios" / "case2_step.toml"
VARY = ["J=uniform:0.5:1.5", "R_s=uniform:0.5:2", "psi_f=uniform:0.8:1.2"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=1000)
    ap.add_argument("--batch-size", type=int, default=16)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--top", type=int, default=25)
    args = ap.parse_args()

    from host.analysis.evaluate import batch_metric_values
    from host.sweep.engine import batches, run_local
    from host.sweep.run import RowsBatch, SweepSpec
    from host.sweep.space import Space

    spec = SweepSpec(str(CASE2), ("ptasmsc-v2",), Space.from_options(VARY, [], args.runs, 1))
    RowsBatch(spec, range(min(args.runs, 2 * args.jobs))).run(False).rows()  # warm-up: kernel cache, imports
    load = os.getloadavg()[0]
    setup = compiled = metrics = rows = 0.0
    for b in batches(spec.n_rows, args.batch_size):
        c0 = time.process_time()
        rb = RowsBatch(spec, b)
        c1 = time.process_time()
        rb.run(False)  # on this thread alone, as a lane of run_local runs it
        c2 = time.process_time()
        for g in rb._batch._groups:  # the same compiled metrics again, timed alone
            log = rb._batch._logs[id(g)]
            batch_metric_values([m.sc for m in g.members], log.values, log.columns, g.live, in_parallel=False)
        c3 = time.process_time()
        rb.rows()
        c4 = time.process_time()
        setup, compiled, metrics, rows = setup + c1 - c0, compiled + c2 - c1, metrics + c3 - c2, rows + c4 - c3
    per = 1e3 / spec.n_rows
    ticks = compiled - metrics
    print(f"{spec.n_rows} Case 2 runs, {args.jobs} lanes, batches of {args.batch_size}; "
          f"load average {load:.1f} -> {os.getloadavg()[0]:.1f}")
    print(f"  CPU ms per run: set-up {setup * per:.3f}, compiled ticks {ticks * per:.3f} "
          f"({ticks / spec.n_rows / 6000 * 1e6:.3f} µs per tick), compiled metrics {metrics * per:.3f}, "
          f"rows {rows * per:.3f}; total {(setup + compiled + rows) * per:.3f}")

    prof = cProfile.Profile()
    t0, c0 = time.perf_counter(), time.process_time()
    prof.enable()
    run_local(spec, lambda rows: None, args.jobs, args.batch_size)
    prof.disable()
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    print(f"  run_local under cProfile: {wall:.2f} s wall, {cpu:.2f} s CPU "
          f"({spec.n_rows * 0.6 / wall:.0f} drive-s/s)")
    pstats.Stats(prof).sort_stats("tottime").print_stats(args.top)


if __name__ == "__main__":
    main()
