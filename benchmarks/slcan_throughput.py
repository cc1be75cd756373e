"""Serial throughput of the emulated SLCAN adapter, against what the drive's telemetry needs.

    python benchmarks/slcan_throughput.py [--frames 20000] [--seconds 1] [--set-period MESSAGE=MS ...] [--json]

Prints figures; it is not a test and checks nothing.

1. **Demand**: a drive node is stepped for ``--seconds`` of drive time (bridge on, 200 rad/s) on a
   private virtual bus; every frame it sends is counted, with the characters of its SLCAN line.
   ``--set-period MESSAGE=MS`` (e.g. ``TelemetrySpeed=10``) first writes that message's period
   parameter over CAN (ParamRequest, Op 2), as a host would, to show the lowered demand.
2. **Capacity at UART rates** (computed): frames/s of the demand's mean line length at common rates.
3. **Capacity of the emulated adapter** (measured): ``--frames`` 8-byte standard frames are put on the
   adapter's bus at once; the time until a client has read all of them:
   (a) a raw pyserial reader (large reads, lines counted), (b) python-can's ``slcan`` interface
   (``recv()`` per frame), (c) a raw reader with the adapter paced to 115200 baud (1/10 of the frames).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import uuid

import can
import serial

from firmware_sim.can_node.database import Codec
from firmware_sim.can_node.node import TELEMETRY_PERIOD_PARAMS, DriveNode, NodeCfg
from firmware_sim.drive import Drive
from firmware_sim.slcan import SlcanPtyAdapter
from firmware_sim.slcan.throughput import line_capacity_frames_per_s, serial_demand

UART_RATES = (115_200, 230_400, 460_800, 921_600, 2_000_000, 3_000_000)


def _enable(node: DriveNode, host: can.BusABC, codec: Codec) -> None:
    from firmware_sim.can_node.cia402 import Controlword

    for cw in (Controlword.SHUTDOWN, Controlword.SWITCH_ON, Controlword.ENABLE_OPERATION):
        host.send(codec.encode("Command", Controlword=int(cw)))
        host.send(codec.encode("SpeedSetpoint", SpeedRef=200.0, AccelFeedForward=0.0))
        while (m := node.bus.recv(0.0)) is not None:
            node.receive(m)
        node.run_slice()


def measure_demand(seconds: float, periods: dict[str, float]) -> dict:
    channel = f"slcan-bench-{uuid.uuid4().hex}"
    host = can.Bus(interface="virtual", channel=channel)
    node = DriveNode(can.Bus(interface="virtual", channel=channel), Drive(), NodeCfg())
    codec = Codec(1)
    try:
        for name, value in periods.items():
            if name not in TELEMETRY_PERIOD_PARAMS:
                raise SystemExit(f"no period parameter for {name!r}; messages: {', '.join(TELEMETRY_PERIOD_PARAMS)}")
            host.send(codec.encode("ParamRequest", Op=2, Index=TELEMETRY_PERIOD_PARAMS[name], Value=value))
        _enable(node, host, codec)
        while host.recv(0.0) is not None:
            pass
        frames: list[can.Message] = []
        slices = int(round(seconds / node.slice_s))
        for _ in range(slices):
            host.send(codec.encode("SpeedSetpoint", SpeedRef=200.0, AccelFeedForward=0.0))
            while (m := node.bus.recv(0.0)) is not None:
                node.receive(m)
            node.run_slice()
            while (m := host.recv(0.0)) is not None:
                frames.append(m)
    finally:
        host.shutdown()
        node.bus.shutdown()
    by_name: dict[str, int] = {}
    for m in frames:
        name = codec.decode_or_error(m, e2e=False)
        key = getattr(name, "name", None) or f"0x{m.arbitration_id:X}"
        by_name[key] = by_name.get(key, 0) + 1
    d, dz = serial_demand(frames, seconds), serial_demand(frames, seconds, timestamps=True)
    return {"frames_per_s": d.frames_per_s, "chars_per_s": d.chars_per_s, "baud_needed": d.baud,
            "baud_needed_with_timestamps": dz.baud, "chars_per_frame": d.chars_per_frame,
            "per_message_per_s": {k: v / seconds for k, v in sorted(by_name.items())}}


def _flood(adapter: SlcanPtyAdapter, probe: can.BusABC, n: int, read) -> float:
    msg = can.Message(arbitration_id=0x010, is_extended_id=False, data=bytes(range(8)))
    t0 = time.perf_counter()
    for _ in range(n):
        probe.send(msg)
    got = read(n)
    elapsed = time.perf_counter() - t0
    if got != n:
        print(f"warning: read {got} of {n} frames (overruns {adapter.engine.counters.overruns})", file=sys.stderr)
    return got / elapsed


def _raw_reader(path: str):
    ser = serial.Serial(path, timeout=2.0)
    ser.write(b"C\rS8\rO\r")
    ser.read_until(b"\r\r\r")

    def read(n: int) -> int:
        got = 0
        while got < n:
            chunk = ser.read(max(1, ser.in_waiting))
            if not chunk:
                break
            got += chunk.count(b"\r")
        return got

    return ser, read


def measure_capacity(n: int, line_rate_baud: int | None, client: str) -> float:
    channel = f"slcan-bench-{uuid.uuid4().hex}"
    probe = can.Bus(interface="virtual", channel=channel)
    adapter = SlcanPtyAdapter(can.Bus(interface="virtual", channel=channel), owns_bus=True,
                              line_rate_baud=line_rate_baud, rx_fifo_lines=n + 16)
    try:
        with adapter:
            if client == "raw":
                ser, read = _raw_reader(adapter.path)
                try:
                    return _flood(adapter, probe, n, read)
                finally:
                    ser.close()
            bus = can.Bus(interface="slcan", channel=adapter.path, bitrate=1_000_000, sleep_after_open=0)
            try:
                deadline = time.monotonic() + 5
                while not adapter.engine.is_open and time.monotonic() < deadline:
                    time.sleep(0.01)

                def read(k: int) -> int:
                    got = 0
                    while got < k and bus.recv(2.0) is not None:
                        got += 1
                    return got

                return _flood(adapter, probe, n, read)
            finally:
                bus.shutdown()
    finally:
        probe.shutdown()


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--frames", type=int, default=20_000)
    p.add_argument("--seconds", type=float, default=1.0, help="drive seconds of telemetry for the demand")
    p.add_argument("--set-period", action="append", default=[], metavar="MESSAGE=MS",
                   help="write this message's telemetry period first, e.g. TelemetrySpeed=10 (repeatable)")
    p.add_argument("--json", action="store_true")
    args = p.parse_args(argv)
    periods = {}
    for item in args.set_period:
        key, sep, value = item.partition("=")
        if not sep:
            p.error(f"--set-period wants MESSAGE=MS, got {item!r}")
        periods[key] = float(value)
    demand = measure_demand(args.seconds, periods)
    uart = {b: line_capacity_frames_per_s(b, demand["chars_per_frame"]) for b in UART_RATES}
    measured = {
        "pty_raw_reader": measure_capacity(args.frames, None, "raw"),
        "pty_python_can_slcan": measure_capacity(args.frames, None, "python-can"),
        "pty_paced_115200_raw_reader": measure_capacity(max(args.frames // 10, 100), 115_200, "raw"),
    }
    result = {"demand": demand, "uart_capacity_frames_per_s": uart, "measured_frames_per_s": measured}
    if args.json:
        print(json.dumps(result))
        return 0
    print(f"demand of the telemetry ({args.seconds:g} s of drive time, bridge on"
          f"{', ' + ', '.join(args.set_period) if args.set_period else ', default periods'}):")
    print(f"  {demand['frames_per_s']:8.0f} frames/s, {demand['chars_per_s']:8.0f} characters/s "
          f"({demand['chars_per_frame']:.1f} per frame)")
    print(f"  needs a UART at {demand['baud_needed']:.0f} baud (8N1), "
          f"{demand['baud_needed_with_timestamps']:.0f} with time stamps (Z1)")
    for name, rate in demand["per_message_per_s"].items():
        print(f"    {name:18s} {rate:8.0f} /s")
    print("capacity of a UART line at that line length (computed):")
    for baud, fps in uart.items():
        verdict = "fits" if fps >= demand["frames_per_s"] / 0.8 else "does NOT fit (80 % use)"
        print(f"  {baud:9d} baud  {fps:8.0f} frames/s  {verdict}")
    print(f"capacity of the emulated adapter on its pty (measured, {args.frames} 8-byte frames at once):")
    for name, fps in measured.items():
        print(f"  {name:30s} {fps:8.0f} frames/s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
