"""``pmsm-drive --protocol canopen`` on real SocketCAN, driven with can-utils only.

``candump`` sees the boot-up; ``cansend`` sends NMT start, an SDO upload of 0x1000 and the CiA 402
controlwords on RPDO1; the heartbeat, the SDO answer and TPDO1's statusword show each step. Runs on its
own vcan lane when it can create one (root, e.g. in the VM), else on vcan0 with node id 126, whose
CANopen ids no DBC test node uses. Skipped without vcan (see conftest.py).
"""

from __future__ import annotations

import shutil
import subprocess
import uuid

import pytest
from vcan_support import PMSM_DRIVE, SLOW, START_TIMEOUT_S, WATCHDOG_TIME_SCALE, Capture, Proc, ProcRegistry, cansend

NODE = 126


@pytest.fixture
def lane(vcan_channel):
    name = f"pmsmco{uuid.uuid4().hex[:6]}"
    made = subprocess.run(["ip", "link", "add", "dev", name, "type", "vcan"], capture_output=True).returncode == 0
    if made and subprocess.run(["ip", "link", "set", name, "up"], capture_output=True).returncode == 0:
        yield name
        subprocess.run(["ip", "link", "del", name], capture_output=True)
    else:
        yield vcan_channel


def test_candump_sees_boot_up_and_cansend_brings_the_drive_up(lane, tmp_path):
    for tool in ("candump", "cansend"):
        if shutil.which(tool) is None:
            pytest.skip(f"can-utils' {tool} is not installed")
    registry = ProcRegistry()
    hb, sdo_rx, sdo_tx, rpdo1, tpdo1 = 0x700 + NODE, 0x600 + NODE, 0x580 + NODE, 0x200 + NODE, 0x180 + NODE
    try:
        with Capture(registry, lane, tmp_path / "candump.log") as cap:
            registry.add(Proc("canopen-drive", [PMSM_DRIVE, "--protocol", "canopen", "--interface", "socketcan",
                                                "--channel", lane, "--node-id", str(NODE), "--pacing", "realtime",
                                                "--time-scale", str(WATCHDOG_TIME_SCALE)], tmp_path))
            cap.wait_for(lambda f: f.can_id == hb and f.data == b"\x00", START_TIMEOUT_S)  # boot-up
            cap.wait_for(lambda f: f.can_id == hb and f.data == b"\x7f", 30 * SLOW)  # pre-operational
            cansend(lane, sdo_rx, bytes.fromhex("4000100000000000"))
            cap.wait_for(lambda f: f.can_id == sdo_tx and f.data == bytes.fromhex("4300100092010200"), 30 * SLOW)
            cansend(lane, 0x000, bytes([0x01, NODE]))  # NMT start
            cap.wait_for(lambda f: f.can_id == hb and f.data == b"\x05", 60 * SLOW)
            for cw, state in ((0x06, 0x21), (0x07, 0x23), (0x0F, 0x27)):
                cansend(lane, rpdo1, bytes([cw, 0x00, 0x03]))
                cap.wait_for(lambda f, s=state: f.can_id == tpdo1 and f.data[0] & 0x6F == s, 60 * SLOW)
            cansend(lane, rpdo1, bytes([0x00, 0x00, 0x03]))  # disable voltage
            cap.wait_for(lambda f: f.can_id == tpdo1 and f.data[0] & 0x4F == 0x40, 60 * SLOW)
    finally:
        registry.stop_all()
