#!/usr/bin/env python3
"""A CANopen script with the ``canopen`` package's ``BaseNode402`` and the shipped EDS: velocity mode.

    pmsm-drive --interface socketcan --channel vcan0 --protocol canopen --node-id 7 &
    python examples/canopen_402.py --interface socketcan --channel vcan0 --node-id 7

    python examples/canopen_402.py --embedded          # no vcan: a real-time CANopen drive in this process

NMT start, ``setup_402_state_machine()``, OPERATION ENABLED, profile velocity 100 rad/s (0x60FF in
0.001 rad/s), watch ``Velocity actual value`` in TPDO2 under SYNC, quick stop. Exit 0 when the drive
reached the target within 2 rad/s and stopped, 1 otherwise.
"""

from __future__ import annotations

import argparse
import sys
import time

import canopen
from canopen.profiles.p402 import BaseNode402

from firmware_sim.canopen_face.objects import eds_path

TARGET = 100_000
"""0.001 rad/s: 100 rad/s."""


def until(predicate, timeout_s: float) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(0.01)
    return bool(predicate())


def run(network: canopen.Network, node_id: int) -> int:
    node = BaseNode402(node_id, str(eds_path()))
    network.add_node(node)
    node.nmt.state = "OPERATIONAL"
    node.setup_402_state_machine()
    node.state = "OPERATION ENABLED"
    node.op_mode = "PROFILED VELOCITY"
    network.sync.start(0.005)
    speeds: list[int] = []
    node.tpdo[2].add_callback(lambda m: speeds.append(m["Velocity actual value"].raw))
    node.sdo["Target velocity"].raw = TARGET
    reached = until(lambda: bool(speeds) and abs(speeds[-1] - TARGET) < 2_000, 5.0)
    print(f"velocity actual {speeds[-1] * 1e-3 if speeds else float('nan'):.2f} rad/s, state {node.state}")
    node.state = "QUICK STOP ACTIVE"
    stopped = until(lambda: node.state == "SWITCH ON DISABLED", 3.0)
    print(f"after quick stop: {node.state}, velocity {node.sdo['Velocity actual value'].raw * 1e-3:.2f} rad/s")
    network.sync.stop()
    return 0 if reached and stopped else 1


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("-i", "--interface", default=None)
    p.add_argument("-c", "--channel", default=None)
    p.add_argument("--node-id", type=int, default=7)
    p.add_argument("--embedded", action="store_true", help="start a real-time CANopen drive in this process")
    args = p.parse_args(argv)
    if args.embedded == (args.interface is not None) or (args.interface is not None and args.channel is None):
        p.error("give either --embedded or --interface and --channel")
    rig = None
    if args.embedded:
        from host.testing import DriveRig

        rig = DriveRig()
        rig.start(args.node_id, protocol="canopen", pacing="realtime")
        kwargs = rig.bus_kwargs
    else:
        kwargs = {"interface": args.interface, "channel": args.channel}
    network = canopen.Network()
    network.connect(**kwargs)
    try:
        return run(network, args.node_id)
    finally:
        network.sync.stop()
        network.disconnect()
        if rig is not None:
            rig.close()


if __name__ == "__main__":
    sys.exit(main())
