"""Start-up figures (issue 12, target 4): `pmsm-host --help`, `pmsm-drive --help`, a first `simulate`.

    .venv/bin/python benchmarks/startup.py [--repeat 7] [--json]

Each figure is the median wall time (and CPU time, user + system, which a loaded machine disturbs
less) of --repeat fresh processes of the venv's console scripts. The
simulate figure (`pmsm-host simulate case2_step --controller ptasmsc-v2`, 0.6 s of drive time) is
taken with a warm numba cache: one run first fills it. Targets: 0.3 s, 0.3 s and 1.5 s. Prints
figures; checks nothing.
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


def _wall(argv: list[str], cwd: Path) -> float:
    return _run(argv, cwd)[0]


def _run(argv: list[str], cwd: Path) -> tuple[float, float]:
    """(wall s, CPU s = user + system) of one process; CPU is the figure to trust on a loaded machine."""
    started = time.perf_counter()
    proc = subprocess.Popen(argv, cwd=cwd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - started
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode:
        raise SystemExit(f"{' '.join(argv)}: exit {proc.returncode}")
    return wall, usage.ru_utime + usage.ru_stime


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeat", type=int, default=7, help="processes per figure (median; default 7)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        case2 = str(REPO / "scenarios" / "case2_step.toml")
        simulate = [str(BIN / "pmsm-host"), "simulate", case2, "--controller", "ptasmsc-v2", "--out", str(work / "sim")]
        _wall(simulate, work)  # fills the numba cache
        figures = {}
        for name, argv, target in (("pmsm-host --help", [str(BIN / "pmsm-host"), "--help"], 0.3),
                                   ("pmsm-drive --help", [str(BIN / "pmsm-drive"), "--help"], 0.3),
                                   ("first simulate, warm numba cache", simulate, 1.5)):
            runs = [_run(argv, work) for _ in range(args.repeat)]
            times = [w for w, _ in runs]
            cpu = statistics.median(c for _, c in runs)
            figures[name] = {"median_s": round(statistics.median(times), 3), "min_s": round(min(times), 3),
                             "max_s": round(max(times), 3), "cpu_median_s": round(cpu, 3), "target_s": target}
    if args.json:
        print(json.dumps(figures))
        return
    for name, f in figures.items():
        print(f"{name:34s} median {f['median_s']:.3f} s wall (min {f['min_s']:.3f}, max {f['max_s']:.3f}), "
              f"{f['cpu_median_s']:.3f} s CPU; target <= {f['target_s']} s; {args.repeat} processes")
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")


if __name__ == "__main__":
    main()
