"""`pmsm-host analyze` on long logs (issue 9 item 12): frames per second and peak memory.

    .venv/bin/python benchmarks/analyze_throughput.py [--minutes 2 10] [--json]

A real lockstep run of a steady 100 rad/s scenario (embedded drive, 1 s) gives the bring-up and a
second of steady traffic; its last half second is repeated, time-shifted, to make a log of each
--minutes of drive time (a genuine candump log of a longer steady run, ~6,500 frames per second),
with a matching scenario and meta file. Each log is analysed by `pmsm-host analyze --json` in a
fresh process; the figures are frames per wall second and the process's peak RSS. Target: >= 200k
frames/s and a peak RSS that does not grow with the log (the metric windows, 10 s here, are
kept at full rate; the rest streams to analyzed_timeseries.npz and the plot envelope). Prints figures; checks nothing.
"""

from __future__ import annotations

import argparse
import json
import re
import resource
import subprocess
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
BIN = REPO / ".venv" / "bin"

SCENARIO = """\
name = "steady_long"
duration_s = {seconds}
controllers = ["ptasmsc-v2"]
[[speed]]
t_s = 0.0
target_rad_s = 100.0
[[windows]]
name = "start"
event = "speed_step"
t_start_s = 0.0
t_end_s = 0.4
event_t_s = 0.0
metrics = ["overshoot_pct"]
[[windows]]
name = "steady"
event = "steady"
t_start_s = 0.5
t_end_s = {steady_end}
metrics = ["tracking_std_rad_s"]
"""
_STAMP = re.compile(rb"^\((\d+\.\d+)\)")


def _make_log(work: Path, seconds: float) -> tuple[Path, Path, int]:
    """(log, scenario, frames): a recorded 1 s run stretched to ``seconds`` by repeating its last 0.5 s."""
    base_sc = work / "base.toml"
    base_sc.write_text(SCENARIO.format(seconds=1.0, steady_end=1.0))
    base = work / "base"
    subprocess.run([str(BIN / "pmsm-host"), "run", str(base_sc), "--controller", "ptasmsc-v2", "--out", str(base)],
                   check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    meta = json.loads((base / "run.log.meta.json").read_text())
    t0 = meta["t0"]
    lines = (base / "run.log").read_bytes().splitlines(keepends=True)
    stamps = [float(_STAMP.match(line).group(1)) for line in lines]
    head = [ln for ln, s in zip(lines, stamps, strict=True) if s < t0 + 1.0 - 1e-9]
    period = [(s, ln) for ln, s in zip(lines, stamps, strict=True) if t0 + 0.5 - 1e-9 <= s < t0 + 1.0 - 1e-9]
    out = work / f"steady_{seconds:g}s.log"
    frames = len(head)
    with open(out, "wb") as fh:
        fh.writelines(head)
        copies = int(round((seconds - 1.0) / 0.5))
        for c in range(1, copies + 1):
            shift = 0.5 * c
            fh.writelines(b"(%.6f)" % (s + shift) + ln[ln.index(b")") + 1:] for s, ln in period)
            frames += len(period)
    scenario = work / f"steady_{seconds:g}s.toml"
    scenario.write_text(SCENARIO.format(seconds=seconds, steady_end=min(seconds, 10.0)))
    meta.update(scenario=str(scenario), scenario_sha256=None, duration_s=seconds)
    (out.with_name(out.name + ".meta.json")).write_text(json.dumps(meta))
    return out, scenario, frames


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--minutes", type=float, nargs="+", default=[2.0, 10.0], help="log lengths (drive minutes)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        for minutes in args.minutes:
            log, _, frames = _make_log(work, minutes * 60.0)
            cmd = [str(BIN / "pmsm-host"), "analyze", str(log), "--json", "--out", str(work / f"an{minutes:g}")]
            started = time.perf_counter()
            proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)
            _, _, usage = _wait4(proc)
            wall = time.perf_counter() - started
            rows.append({"minutes": minutes, "frames": frames, "log_mb": round(log.stat().st_size / 1e6, 1),
                         "wall_s": round(wall, 2), "frames_per_s": int(frames / wall),
                         "peak_rss_mib": round(usage.ru_maxrss / 1024, 1), "exit": proc.returncode})
            log.unlink()
    if args.json:
        print(json.dumps(rows))
        return
    for r in rows:
        print(f"{r['minutes']:5g} min log: {r['frames']:9d} frames, {r['log_mb']:7.1f} MB -> analyze "
              f"{r['wall_s']:6.2f} s, {r['frames_per_s']:8d} frames/s (target >= 200000), "
              f"peak RSS {r['peak_rss_mib']:6.1f} MiB, exit {r['exit']}")


def _wait4(proc: subprocess.Popen) -> tuple[int, int, resource.struct_rusage]:
    import os

    proc.stdout.read()  # type: ignore[union-attr]
    pid, status, usage = os.wait4(proc.pid, 0)
    proc.returncode = os.waitstatus_to_exitcode(status)
    return pid, status, usage


if __name__ == "__main__":
    main()
