"""Wall time per 1 ms lockstep slice of ``pmsm-host run`` on the embedded drive (case2_step, ptasmsc-v2).

Prints the minimum over three runs of ``Supervisor.play`` of the wall time and of this process's CPU
time (both threads: host and drive), in µs per slice (SYNC, the drive's slice, its telemetry, the
host's decoding and logging). The CPU figure is the one to compare on a shared machine. Run from the repository root:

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


def components(label: str, n: int = 5000) -> None:
    """CPU µs of the lockstep path's parts, one thread, no waiting: the node's slice, the host's
    BenchSync encoding, the node's receive of it, and its BenchSyncDone."""
    import uuid

    import can

    from firmware_sim.can_node.database import Codec
    from firmware_sim.can_node.node import DriveNode
    from firmware_sim.drive import Drive

    bus = can.Bus(interface="virtual", channel=uuid.uuid4().hex)
    try:
        node, codec = DriveNode(bus, Drive()), Codec(1)
        t0 = time.process_time()
        msgs = [codec.encode("BenchSync", Ticks=10, Sequence=k & 0xFFFF) for k in range(n)]
        t1 = time.process_time()
        for m in msgs:
            node.receive(m)
        t2 = time.process_time()
        for k in range(n):
            node.send_sync_done(k & 0xFFFF)
        t3 = time.process_time()
        for _ in range(n // 5):
            node.run_slice()
        t4 = time.process_time()
    finally:
        bus.shutdown()
    us = 1e6 / n
    print(f"{label}: CPU per call: slice {(t4 - t3) * 5 * us:.1f} µs, BenchSync encode {(t1 - t0) * us:.1f} µs, "
          f"receive {(t2 - t1) * us:.1f} µs, BenchSyncDone {(t3 - t2) * us:.1f} µs")


def main() -> None:
    label = sys.argv[1] if len(sys.argv) > 1 else "this checkout"
    sc = load_scenario(Path("scenarios/case2_step.toml"))
    runs, cpu = [], []
    with tempfile.TemporaryDirectory() as tmp:
        for rep in range(3):
            with EmbeddedDrive(drive_cfg_for(sc)) as emb:
                sup = Supervisor(emb.host_bus, Path(tmp) / f"run{rep}.log", SupervisorCfg())
                sup.bring_up("ptasmsc-v2")
                t0, c0 = time.perf_counter(), time.process_time()
                sup.play(sc)
                elapsed, used = time.perf_counter() - t0, time.process_time() - c0
                sup.bring_down()
                sup.close()
            slices = sc.duration_s / 1e-3
            runs.append(elapsed / slices * 1e6)
            cpu.append(used / slices * 1e6)
    components(label)
    print(f"{label}: per lockstep slice (min of 3) wall {min(runs):.1f} µs, CPU {min(cpu):.1f} µs "
          f"(CPU runs {', '.join(f'{c:.1f}' for c in cpu)})")


if __name__ == "__main__":
    main()
