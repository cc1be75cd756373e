"""The plugin with ``--pmsm-interface udp_multicast``: each drive is a ``pmsm-drive`` process on that bus.

udp_multicast only inside a private network namespace (``unshare -n``, ``-rn`` when not root) that has only
``lo``: the inner pytest session runs there. Skipped where unshare is missing or not permitted.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from firmware_sim.testing import netns

pytestmark = pytest.mark.netns

GROUP = "239.74.163.9"
USER_TEST = '''
import os
import can
from firmware_sim.can_node import Codec
from firmware_sim.can_node.cia402 import Controlword, State


def test_process_drive(pmsm_drive):
    drive = pmsm_drive(node_id=2)
    assert not drive.in_process
    with open("pid.txt", "w") as f:
        f.write(str(drive._process.pid))
    bus = can.Bus(**drive.bus_kwargs)
    codec = Codec(2)
    for cw in (Controlword.SHUTDOWN, Controlword.SWITCH_ON, Controlword.ENABLE_OPERATION):
        bus.send(codec.encode("Command", Controlword=int(cw)))
        drive.advance(0.002)
    drive.load(0.5)
    for _ in range(30):
        bus.send(codec.encode("SpeedSetpoint", SpeedRef=50.0, AccelFeedForward=0.0))
        bus.send(codec.encode("Command", Controlword=int(Controlword.ENABLE_OPERATION)))
        drive.advance(0.010)
    bus.shutdown()
    assert drive.state == State.OPERATION_ENABLED
    truth = drive.truth()
    assert abs(truth.speed - 50.0) < 3.0 and abs(truth.load - 0.5) < 1e-3
    assert truth.speed == os.environ.get("WANT_FAIL", truth.speed)
'''
def _inner(tmp_path: Path, fail: bool) -> subprocess.CompletedProcess:
    (tmp_path / "test_user.py").write_text(USER_TEST)
    env = {k: v for k, v in os.environ.items() if k != "WANT_FAIL"} | ({"WANT_FAIL": "fail"} if fail else {})
    cmd = (f"{netns.PROLOGUE}exec {sys.executable} -m pytest -q -p no:cacheprovider test_user.py "
           f"--pmsm-interface udp_multicast --pmsm-channel {GROUP}")
    return netns.run_script(cmd, env, tmp_path, 300)


def _process_gone(tmp_path: Path) -> bool:
    pid = int((tmp_path / "pid.txt").read_text())
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    return False


def test_drive_processes_pass(private_netns, tmp_path):
    proc = _inner(tmp_path, fail=False)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-2000:]
    assert "1 passed" in proc.stdout
    assert _process_gone(tmp_path)


def test_drive_processes_fail_with_the_frame_tail_and_are_stopped(private_netns, tmp_path):
    proc = _inner(tmp_path, fail=True)
    assert proc.returncode == 1, proc.stdout[-3000:] + proc.stderr[-2000:]
    out = proc.stdout
    assert "pmsm-drive frames" in out and f" {GROUP} " in out and "node 2 TelemetrySpeed" in out
    assert _process_gone(tmp_path)
