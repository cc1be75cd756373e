"""Bring the drive up with only its EDS and the ``canopen`` package, in both velocity modes.

    pmsm-drive --protocol canopen --interface socketcan --channel vcan0 --node-id 7 &
    python docs/examples/canopen_bring_up.py --interface socketcan --channel vcan0 --node-id 7 --eds dbc/pmsm_drive.eds

Prints one JSON object with what it saw (the test suite runs it over udp_multicast in a private netns).
"""

import argparse
import json
import time

import canopen
from canopen.profiles.p402 import BaseNode402


def wait(predicate, timeout=3.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end and not predicate():
        time.sleep(0.01)
    return predicate()


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--interface", required=True)
    p.add_argument("--channel", required=True)
    p.add_argument("--node-id", type=int, default=1)
    p.add_argument("--eds", required=True)
    args = p.parse_args()
    seen = {}
    network = canopen.Network()
    node = BaseNode402(args.node_id, args.eds)
    network.add_node(node)
    network.connect(interface=args.interface, channel=args.channel)
    try:
        seen["heartbeat"] = node.nmt.wait_for_heartbeat(timeout=2.0)  # 0x1017 = 100 ms by default
        seen["device_name"] = node.sdo["Manufacturer device name"].raw  # a segmented SDO upload
        node.nmt.state = "OPERATIONAL"
        node.setup_402_state_machine()  # reads the PDO mapping by SDO, subscribes to the TPDOs
        if args.interface == "udp_multicast":
            # udp_multicast hands a bus its own frames back; canopen would then take its own RPDOs for
            # periodic ones and stop transmitting them on change: stop listening to them
            for rpdo in node.rpdo.values():
                if rpdo.enabled:
                    network.unsubscribe(rpdo.cob_id)
        node.state = "OPERATION ENABLED"
        seen["state"] = node.state

        # profile velocity: target by SDO (0.001 rad/s units), the drive ramps on 0x6083/0x6084
        node.op_mode = "PROFILED VELOCITY"
        network.sync.start(0.01)  # TPDO2 (statusword + velocity actual) goes out on every SYNC
        node.sdo["Target velocity"].raw = 100_000  # 100 rad/s
        wait(lambda: abs(node.tpdo[2]["Velocity actual value"].raw - 100_000) < 1_000)
        seen["pv_velocity"] = node.tpdo[2]["Velocity actual value"].raw

        # cyclic synchronous velocity: target by RPDO2
        node.op_mode = "CYCLIC SYNCHRONOUS VELOCITY"
        node.rpdo[2]["Target velocity"].raw = -50_000
        node.rpdo[2].transmit()
        wait(lambda: abs(node.tpdo[2]["Velocity actual value"].raw + 50_000) < 1_000)
        seen["csv_velocity"] = node.tpdo[2]["Velocity actual value"].raw

        # quick stop: ramp to standstill, then switch on disabled
        node.state = "QUICK STOP ACTIVE"
        wait(lambda: node.state == "SWITCH ON DISABLED")
        seen["after_quick_stop"] = node.state

        # a fault: watch a heartbeat that stops (node 127, 50 ms), see the EMCY, reset the fault
        node.state = "OPERATION ENABLED"
        node.sdo["Consumer heartbeat time"][1].raw = 127 << 16 | 50
        network.send_message(0x77F, b"\x05")
        emcy = node.emcy.wait(0x8130, timeout=3.0)
        seen["emcy"] = None if emcy is None else f"0x{emcy.code:04X}"
        wait(lambda: node.state == "FAULT")
        seen["fault_state"] = node.state
        node.sdo["Consumer heartbeat time"][1].raw = 0
        node.reset_from_fault()
        seen["after_reset"] = node.state
        node.state = "SWITCH ON DISABLED"
    finally:
        network.sync.stop()
        network.disconnect()
    print(json.dumps(seen))


if __name__ == "__main__":
    main()
