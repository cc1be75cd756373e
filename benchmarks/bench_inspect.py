"""Throughput and memory of ``pmsm-host inspect`` (host.inspect.inspect_log). Prints figures; checks nothing.

The log: one embedded lockstep run of scenarios/case2_step.toml (``pmsm-host run``, ~3.9k frames), tiled
end to end with shifted stamps until it holds ``--frames`` frames: the drive's real traffic mix (1 ms
telemetry, bench SYNC, E2E-protected commands, heartbeats, state changes at every repetition).

Figures:
- frames/s by wall clock and by CPU time of this process (on a shared machine the CPU figure is the one
  that does not depend on the other jobs);
- peak Python memory (tracemalloc, numpy included) of inspecting the log and a log 4x as long: bounded
  memory means the two peaks are about equal;
- the process's maximum resident set size.

    .venv/bin/python benchmarks/bench_inspect.py [--frames 1000000] [--log FILE] [--keep DIR]
"""

from __future__ import annotations

import argparse
import re
import resource
import shutil
import subprocess
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from host.inspect.inspector import inspect_log  # noqa: E402
from host.inspect.report import to_json  # noqa: E402

_STAMP = re.compile(r"^\((\d+\.\d+)\)(.*)$")


def _record_run(folder: Path) -> Path:
    log = folder / "run.log"
    cmd = [str(REPO / ".venv" / "bin" / "pmsm-host"), "run", str(REPO / "scenarios" / "case2_step.toml"),
           "--out", str(folder), "--log", str(log)]
    subprocess.run(cmd, check=True, capture_output=True, text=True)
    return log


def _tile(source: Path, frames: int, out: Path) -> Path:
    lines = source.read_text(encoding="utf-8").splitlines()
    parsed = [(_STAMP.match(line).group(1), _STAMP.match(line).group(2)) for line in lines]  # type: ignore[union-attr]
    first_us = round(float(parsed[0][0]) * 1e6)
    rel = [round(float(t) * 1e6) - first_us for t, _ in parsed]
    span = rel[-1] + 1000
    written = 0
    with out.open("w", encoding="utf-8") as f:
        rep = 0
        while written < frames:
            for dt, (_, rest) in zip(rel, parsed, strict=True):
                us = first_us + rep * span + dt
                f.write(f"({us // 1_000_000}.{us % 1_000_000:06d}){rest}\n")
                written += 1
                if written == frames:
                    break
            rep += 1
    return out


def _throughput(log: Path) -> tuple[int, float, float]:
    wall, cpu = time.perf_counter(), time.process_time()
    result = inspect_log(log)
    to_json(result)
    return result.frames, time.perf_counter() - wall, time.process_time() - cpu


def _peak_memory(log: Path) -> int:
    tracemalloc.start()
    to_json(inspect_log(log))
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return peak


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--frames", type=int, default=1_000_000, help="frames in the benchmark log")
    parser.add_argument("--log", type=Path, default=None, help="tile this candump log instead of a fresh run")
    parser.add_argument("--keep", type=Path, default=None, help="copy the benchmark logs to this folder")
    args = parser.parse_args()
    if args.frames < 10_000:
        parser.error("--frames must be >= 10000")
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        source = args.log or _record_run(folder)
        big = _tile(source, args.frames, folder / "bench.log")
        quarter = _tile(source, args.frames // 4, folder / "quarter.log")
        size_mb = big.stat().st_size / 1e6
        frames, wall, cpu = _throughput(big)
        print(f"log: {frames} frames, {size_mb:.1f} MB (tiled from {source.name})")
        print(f"inspect: {wall:.2f} s wall, {cpu:.2f} s CPU -> {frames / wall:,.0f} frames/s wall, "
              f"{frames / cpu:,.0f} frames/s CPU")
        peak_quarter = _peak_memory(quarter)
        peak_full = _peak_memory(big)
        print(f"peak Python memory (tracemalloc): {peak_quarter / 1e6:.1f} MB for {args.frames // 4} frames, "
              f"{peak_full / 1e6:.1f} MB for {args.frames} frames")
        print(f"max RSS of this process: {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e3:.0f} MB")
        if args.keep is not None:
            args.keep.mkdir(parents=True, exist_ok=True)
            shutil.copy(big, args.keep / big.name)
    return 0


if __name__ == "__main__":
    sys.exit(main())
