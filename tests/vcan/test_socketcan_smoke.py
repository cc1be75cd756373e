"""Smoke test of SocketCAN on a vcan interface: python-can and can-utils.

Skipped (with the reason) unless the interface exists; see conftest.py.
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import subprocess
import time
from pathlib import Path

import can
import pytest

_CHANNEL = os.environ.get("PMSM_VCAN_CHANNEL", "vcan0")

pytestmark = [
    pytest.mark.vcan,
    pytest.mark.skipif(
        not Path("/sys/class/net", _CHANNEL).exists(),
        reason=f"no {_CHANNEL} interface (/sys/class/net/{_CHANNEL} missing): "
        "run through docker/with-vcan.sh or docker/vcan-vm.sh to get one",
    ),
]

needs_can_utils = pytest.mark.skipif(
    shutil.which("candump") is None or shutil.which("cansend") is None,
    reason="can-utils (candump, cansend) not installed",
)


def test_python_can_two_buses_exchange_frames(vcan_channel: str, vcan_timeout: float) -> None:
    with (
        can.Bus(interface="socketcan", channel=vcan_channel) as tx,
        can.Bus(interface="socketcan", channel=vcan_channel) as rx,
    ):
        sent = [
            can.Message(arbitration_id=0x123, data=bytes([1, 2, 3, 4]), is_extended_id=False),
            can.Message(arbitration_id=0x1ABCDE01, data=b"\xde\xad\xbe\xef\x00\x11\x22\x33", is_extended_id=True),
        ]
        for msg in sent:
            tx.send(msg, timeout=vcan_timeout)
        for msg in sent:
            got = rx.recv(timeout=vcan_timeout)
            assert got is not None, f"no frame received on {vcan_channel} within {vcan_timeout} s"
            assert got.arbitration_id == msg.arbitration_id
            assert got.is_extended_id == msg.is_extended_id
            assert bytes(got.data) == bytes(msg.data)
            assert got.channel == vcan_channel
        # And the other way round.
        rx.send(can.Message(arbitration_id=0x7FF, data=b"\x55", is_extended_id=False))
        back = tx.recv(timeout=vcan_timeout)
        assert back is not None
        assert (back.arbitration_id, bytes(back.data)) == (0x7FF, b"\x55")


@needs_can_utils
def test_candump_captures_cansend_frame(vcan_channel: str, vcan_timeout: float) -> None:
    # candump -n 1 exits after the first frame.  It may not have bound its
    # socket yet when the first cansend goes out, so send until it has one.
    dump = subprocess.Popen(
        ["candump", "-L", "-n", "1", vcan_channel],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.monotonic() + vcan_timeout
        while dump.poll() is None and time.monotonic() < deadline:
            subprocess.run(["cansend", vcan_channel, "123#DEADBEEF"], check=True, timeout=vcan_timeout)
            with contextlib.suppress(subprocess.TimeoutExpired):
                dump.wait(timeout=0.5)
        out, err = dump.communicate(timeout=vcan_timeout) if dump.poll() is not None else ("", "")
    finally:
        if dump.poll() is None:
            dump.kill()
            dump.communicate()
    assert dump.returncode == 0, f"candump did not capture a frame in {vcan_timeout} s: {err}"
    # candump -L format: "(1700000000.123456) vcan0 123#DEADBEEF"
    assert re.fullmatch(rf"\(\d+\.\d+\) {re.escape(vcan_channel)} 123#DEADBEEF", out.strip()), out
