"""Drive seconds per wall second of the embedded lockstep run (issue 12 target 2: >= 30 drive-s/s).

Plays ``benchmarks/lockstep_10s.toml`` (10 s, four speed steps, a load step; ptasmsc-v2) as
``pmsm-host run`` does (EmbeddedDrive + Supervisor: bring-up, play, bring-down, every frame logged in
candump format) and prints, best of ``--repeat`` runs, the play's drive-s per wall second and per CPU
second of this process (the CPU figure is the one to compare on a shared machine), the frames logged,
and the wall time of the whole ``pmsm-host run`` command (start-up, metrics and plot included) once.
Two figures: the default (a BenchSync covers up to ``SupervisorCfg.max_sync_slices`` slices while the
host sends nothing) and one SYNC per slice (``max_sync_slices=1``, ``pmsm-host run --sync-slices 1``:
the log of before, SYNC for SYNC); the frames other than the SYNCs are the same in both.

    .venv/bin/python benchmarks/lockstep_run.py [--repeat 3] [--no-cli] [label]

The same script runs on an older checkout (``PYTHONPATH=<checkout>``) for the "before" figure.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from host.embedded import EmbeddedDrive
from host.scenario import load_scenario
from host.simulate import drive_cfg_for
from host.supervisor import Supervisor, SupervisorCfg

SCENARIO = Path(__file__).with_name("lockstep_10s.toml")


def play_once(log: Path, sync_slices: int | None = None) -> tuple[float, float, int]:
    """(wall s, CPU s, frames logged) of one bring-up + play + bring-down (``sync_slices``: most slices per
    SYNC; None: the default, also on a checkout that predates the setting)."""
    sc = load_scenario(SCENARIO)
    cfg = SupervisorCfg() if sync_slices is None else SupervisorCfg(max_sync_slices=sync_slices)
    with EmbeddedDrive(drive_cfg_for(sc)) as emb:
        sup = Supervisor(emb.host_bus, log, cfg)
        sup.bring_up("ptasmsc-v2")
        t0, c0 = time.perf_counter(), time.process_time()
        sup.play(sc)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        sup.bring_down()
        sup.close()
    return wall, cpu, sup.frames_logged


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("label", nargs="?", default="this checkout")
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--no-cli", action="store_true", help="skip the timing of the whole pmsm-host run command")
    args = p.parse_args()
    duration = load_scenario(SCENARIO).duration_s
    variants = [("default", None)]
    if "max_sync_slices" in SupervisorCfg.__dataclass_fields__:
        variants.append(("one SYNC per slice", 1))
    with tempfile.TemporaryDirectory() as tmp:
        for what, sync_slices in variants:
            runs = [play_once(Path(tmp) / f"run{k}.log", sync_slices) for k in range(args.repeat)]
            wall = min(r[0] for r in runs)
            cpu = min(r[1] for r in runs)
            print(f"{args.label} ({what}): play of {duration:g} s: {duration / wall:.1f} drive-s/s wall, "
                  f"{duration / cpu:.1f} drive-s/s CPU (best of {args.repeat}; wall runs "
                  f"{', '.join(f'{r[0]:.2f}' for r in runs)} s; {cpu / (duration * 1e3) * 1e6:.0f} µs CPU per "
                  f"1 ms slice), {runs[0][2]} frames logged")
        if not args.no_cli:
            cmd = [sys.executable, "-m", "host.cli.main", "run", str(SCENARIO), "--controller", "ptasmsc-v2",
                   "--out", str(Path(tmp) / "cli")]
            t0 = time.perf_counter()
            proc = subprocess.run(cmd, capture_output=True, text=True)
            elapsed = time.perf_counter() - t0
            status = "" if proc.returncode == 0 else f" (exit {proc.returncode}: {proc.stderr.strip()[-200:]})"
            print(f"{args.label}: pmsm-host run {SCENARIO.name} (whole command, once): {elapsed:.2f} s wall{status}")


if __name__ == "__main__":
    main()
