"""Bus load per drive and for N drives on one bus: arithmetic from the DBCs and a count of real frames.

``python benchmarks/multi_axis_busload.py [--drives 8] [--seconds 1]``

1. Arithmetic (firmware_sim/can_node/busload.py, worst-case bit stuffing, 3-bit intermission): every
   cyclic message of dbc/drive.dbc (the drive's telemetry and the host's Command/SpeedSetpoint) and
   dbc/bench.dbc (BenchStatus, 29-bit), at the DBC's cycle times and at the reduced set below.
2. Measured: N axes in lockstep on one virtual bus (firmware_sim/testing/axes.py, as
   ``pmsm-drive --node-id 1,...,N`` runs them), each with the telemetry periods set on its node, each run
   for ``--seconds`` of drive time; every frame the drives sent is counted from a tap and costed at its
   worst-case stuffed length. The lockstep clock frames (BenchSync/BenchSyncDone) are not counted: they
   exist only in lockstep, not on a real-time bus. The host's frames are added by arithmetic.
"""

from __future__ import annotations

import argparse
import os

import can

from firmware_sim.can_node import Codec, Decoded, bus_load, frame_bits_worst_case, load_bench_db, load_drive_db
from firmware_sim.testing import AxisCfg, start_axes

REDUCED_MS = {"Heartbeat": 100, "TelemetrySpeed": 10, "TelemetryCurrent": 10, "TelemetryVoltage": 10,
              "TelemetryTime": 100, "McuStatus": 100, "BenchStatus": 10}
"""Telemetry periods (ms) that fit 8 drives on 1 Mbit/s with room to spare (parameters 0x0050..0x0056)."""
LOCKSTEP_ONLY = {"BenchSync", "BenchSyncDone"}
HOST_MESSAGES = ("Command", "SpeedSetpoint")


def arithmetic(periods: dict[str, float] | None) -> tuple[float, float]:
    """(drive's own frames, host's cyclic frames) of one drive as fractions of 1 Mbit/s."""
    drive_db, bench_db = load_drive_db(), load_bench_db()
    overrides = {name: None for name in HOST_MESSAGES}
    drive_only = {**overrides, **{k: v for k, v in (periods or {}).items() if k != "BenchStatus"}}
    bench = {k: v for k, v in (periods or {}).items() if k == "BenchStatus"}
    own = bus_load(drive_db, drive_only) + bus_load(bench_db, bench)
    host = bus_load(drive_db, {m.name: None for m in drive_db.messages if m.name not in HOST_MESSAGES})
    return own, host


def measure(drives: int, seconds: float, periods: dict[str, float] | None) -> float:
    """Measured load (fraction of 1 Mbit/s) of the frames ``drives`` axes send in ``seconds`` of drive time."""
    channel = f"busload-{os.getpid()}-{drives}-{bool(periods)}"
    tap = can.Bus(interface="virtual", channel=channel)
    cfgs = [AxisCfg(node_id=n, telemetry_ms=dict(periods or {})) for n in range(1, drives + 1)]
    axes = start_axes(cfgs, lambda: can.Bus(interface="virtual", channel=channel))
    clock = can.Bus(interface="virtual", channel=channel)
    try:
        codecs = [Codec(n) for n in range(1, drives + 1)]
        for codec in codecs:  # one SYNC per drive for the whole interval, answered when it has run
            clock.send(codec.encode("BenchSync", Ticks=int(seconds * 10_000), Sequence=1))
        answered = 0
        bits = 0
        while answered < drives:
            msg = tap.recv(timeout=30.0)
            if msg is None:
                raise SystemExit("a drive did not answer its SYNC")
            name = next((d.name for c in codecs if isinstance(d := c.decode_or_error(msg, e2e=False), Decoded)),
                        None)
            if name == "BenchSyncDone":
                answered += 1
            if name in LOCKSTEP_ONLY:
                continue
            bits += frame_bits_worst_case(msg.dlc, msg.is_extended_id, interframe_space=True)
        return bits / seconds / 1e6
    finally:
        for axis in axes:
            axis.stop()
        clock.shutdown()
        tap.shutdown()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--drives", type=int, default=8)
    parser.add_argument("--seconds", type=float, default=1.0, help="drive seconds per measurement (max 6.5)")
    args = parser.parse_args()
    if not 1 <= args.drives <= 31 or not 0 < args.seconds <= 6.5:
        parser.error("--drives must be 1..31 and --seconds in (0, 6.5]")
    print(f"{'telemetry':<10} {'per drive (arith.)':>19} {'host per drive':>15} {'per drive (meas.)':>18} "
          f"{f'{args.drives} drives + hosts':>18}")
    for label, periods in (("default", None), ("reduced", REDUCED_MS)):
        own, host = arithmetic(periods)
        one = measure(1, args.seconds, periods)
        many = measure(args.drives, args.seconds, periods)
        print(f"{label:<10} {own:>18.1%} {host:>15.1%} {one:>18.1%} {many + args.drives * host:>18.1%}")
    print("reduced periods (ms): " + ", ".join(f"{k}={v:g}" for k, v in REDUCED_MS.items()))


if __name__ == "__main__":
    main()
