"""Wall time per 1 ms lockstep slice of ``pmsm-host run`` on the embedded drive (case2_step, ptasmsc-v2).

Prints the minimum and each of three runs of ``Supervisor.play`` (µs per slice: SYNC, the drive's
slice, its telemetry, the host's decoding and logging). Run from the repository root:

    .venv/bin/python benchmarks/protocol_lockstep.py [label]
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

from host.embedded import EmbeddedDrive
from host.scenario import load_scenario
from host.simulate import drive_cfg_for
from host.supervisor import Supervisor, SupervisorCfg


def main() -> None:
    label = sys.argv[1] if len(sys.argv) > 1 else "this checkout"
    sc = load_scenario(Path("scenarios/case2_step.toml"))
    runs = []
    with tempfile.TemporaryDirectory() as tmp:
        for rep in range(3):
            with EmbeddedDrive(drive_cfg_for(sc)) as emb:
                sup = Supervisor(emb.host_bus, Path(tmp) / f"run{rep}.log", SupervisorCfg())
                sup.bring_up("ptasmsc-v2")
                t0 = time.perf_counter()
                sup.play(sc)
                elapsed = time.perf_counter() - t0
                sup.bring_down()
                sup.close()
            runs.append(elapsed / (sc.duration_s / 1e-3) * 1e6)
    print(f"{label}: {min(runs):.1f} µs per lockstep slice (min of 3; runs {', '.join(f'{r:.1f}' for r in runs)})")


if __name__ == "__main__":
    main()
