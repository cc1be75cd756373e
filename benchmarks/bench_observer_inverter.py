"""Real-time factor of the offline drive: average vs switching inverter, DOB vs base law. Prints figures.

10 simulated seconds at 200 rad/s with a 2 N·m load, CPU time of this process, best of 3 (the machine is shared).
Run: ``.venv/bin/python benchmarks/bench_observer_inverter.py``.
"""

import time

from firmware_sim.config import DriveCfg
from firmware_sim.drive import Drive

CASES = (
    ("ptasmsc-v2", {}),
    ("ptasmsc-v2", {"inverter": "switching"}),
    ("ptasmsc-v2", {"inverter": "switching", "dead_time_s": 1e-6, "device_drop_v": 1.0}),
    ("ptasmsc-v2-dob", {}),
)


def best_seconds(controller: str, settings: dict, ticks: int = 100_000, repeats: int = 3) -> float:
    """Shortest wall time (s) of ``ticks`` ticks over ``repeats`` fresh drives (compiled beforehand)."""
    best = float("inf")
    for _ in range(repeats):
        drive = Drive(cfg=DriveCfg(**settings), controller=controller)
        drive.enable()
        drive.run(100, 200.0)
        t0 = time.process_time()
        drive.run(ticks, 200.0, load_nm=2.0)
        best = min(best, time.process_time() - t0)
    return best


if __name__ == "__main__":
    for ctrl, settings in CASES:
        s = best_seconds(ctrl, settings)
        print(f"{ctrl:15s} {settings!s:70s} RTF {10.0 / s:7.0f}  {s / 1e5 * 1e6:.3f} µs/tick")
