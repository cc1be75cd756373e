"""Long-run output figures (issue 12, target 5): `simulate` of 100 s of drive time end to end.

    .venv/bin/python benchmarks/simulate_output.py [--seconds 100] [--json]

1. the simulation alone: ``host.simulate.simulate(..., keep="windows")`` in this process, no output
   (the compiled drive's time for the scenario, warm numba cache, imports done);
2. the same run with the outputs `pmsm-host simulate` writes: timeseries.npz streamed chunk by chunk,
   the plot envelope, and the PNG (in this process: what the output adds to the simulation);
3. `pmsm-host simulate` in a fresh process, end to end (also its imports and numba's cache load, the
   start-up of benchmarks/startup.py), and the same with `--csv`; their peak RSS.

Target: simulation + output (2) <= 2x the simulation alone (1). Prints figures; checks nothing.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
BIN = REPO / ".venv" / "bin"

SCENARIO = """\
name = "long_output"
description = "steps and a load step over {seconds:g} s, for the output benchmark"
duration_s = {seconds}
controllers = ["ptasmsc-v2"]
[[speed]]
t_s = 0.0
target_rad_s = 200.0
[[speed]]
t_s = {half}
target_rad_s = 100.0
[load]
steps = [{{ t_s = {third}, torque_nm = 5.0 }}]
[[windows]]
name = "step"
event = "speed_step"
t_start_s = 0.0
t_end_s = 0.5
event_t_s = 0.0
metrics = ["overshoot_pct", "settling_time_s"]
"""


def _child(argv: list[str]) -> tuple[float, float]:
    """(wall s, peak RSS MiB) of a child process (peak over this script's children so far)."""
    started = time.perf_counter()
    subprocess.run(argv, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    wall = time.perf_counter() - started
    return wall, resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seconds", type=float, default=100.0, help="drive seconds (default 100)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        path = work / "long_output.toml"
        path.write_text(SCENARIO.format(seconds=args.seconds, half=args.seconds / 2, third=args.seconds / 3))
        from host.scenario import load_scenario
        from host.simulate import simulate

        sc = load_scenario(path)
        simulate(sc, "ptasmsc-v2", keep="windows")  # compile / load the cache
        import matplotlib.figure  # noqa: F401 - imports are start-up (benchmarks/startup.py), not output
        started = time.perf_counter()
        simulate(sc, "ptasmsc-v2", keep="windows")
        sim_s = time.perf_counter() - started
        from host.plot import plot_runs
        from host.series_io import NpzSeriesWriter, PlotEnvelope
        from host.simulate import SERIES_KEYS

        started = time.perf_counter()
        envelope = PlotEnvelope(SERIES_KEYS, int(round(sc.duration_s * 1e4)))
        writer = NpzSeriesWriter(work / "inproc" / "timeseries.npz", SERIES_KEYS)
        simulate(sc, "ptasmsc-v2", sinks=[writer, envelope], keep="windows")
        writer.close()
        envelope.close()
        plot_runs([("ptasmsc-v2", envelope.series())], work / "inproc" / "speed_iq.png", "benchmark")
        out_s = time.perf_counter() - started
        cmd = [str(BIN / "pmsm-host"), "simulate", str(path), "--controller", "ptasmsc-v2"]
        npz_s, npz_rss = _child([*cmd, "--out", str(work / "npz")])
        csv_s, csv_rss = _child([*cmd, "--csv", "--out", str(work / "csv")])
        sizes = {f.name: f.stat().st_size for f in (work / "csv").iterdir()}
    figures = {"drive_seconds": args.seconds, "simulation_only_s": round(sim_s, 3),
               "simulation_and_output_s": round(out_s, 3), "ratio_in_process": round(out_s / sim_s, 2),
               "end_to_end_npz_s": round(npz_s, 3), "ratio_npz": round(npz_s / sim_s, 2),
               "end_to_end_with_csv_s": round(csv_s, 3), "peak_rss_mib": round(max(npz_rss, csv_rss), 1),
               "files_bytes": sizes, "target_ratio": 2.0}
    if args.json:
        print(json.dumps(figures))
        return
    print(f"{args.seconds:g} s of drive time, ptasmsc-v2, 10 kHz ({int(args.seconds * 1e4)} ticks)")
    print(f"  simulation alone (in process)      {sim_s:7.2f} s")
    print(f"  with npz + envelope + PNG          {out_s:7.2f} s  = {out_s / sim_s:.2f}x the simulation (target <= 2x)")
    print(f"  pmsm-host simulate, fresh process  {npz_s:7.2f} s  (with imports and numba's cache load)")
    print(f"  the same with --csv                {csv_s:7.2f} s")
    print(f"  peak RSS of those processes        {max(npz_rss, csv_rss):7.1f} MiB")
    print("  files: " + ", ".join(f"{k} {v / 1e6:.1f} MB" for k, v in sorted(sizes.items())))


if __name__ == "__main__":
    main()
