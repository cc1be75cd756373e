"""examples/cansend_candump.sh against a pmsm-drive process on vcan0 (skipped without vcan0)."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]


def test_cansend_candump_script_brings_the_drive_up(vcan_channel, tmp_path):
    for tool in ("cansend", "candump"):
        if shutil.which(tool) is None:
            pytest.skip(f"can-utils' {tool} is not installed")
    drive = subprocess.Popen([sys.executable, "-m", "firmware_sim.cli", "--interface", "socketcan", "--channel",
                              vcan_channel, "--node-id", "1"], stderr=subprocess.PIPE, text=True)
    try:
        lines = iter(drive.stderr.readline, "")
        assert any("pmsm-drive: node 1" in line for line in lines), "pmsm-drive did not start"
        proc = subprocess.run(["bash", str(REPO / "examples" / "cansend_candump.sh"), vcan_channel, str(tmp_path)],
                              capture_output=True, text=True, timeout=120)
        assert proc.returncode == 0, proc.stdout + proc.stderr
        assert "heartbeats in OPERATION_ENABLED" in proc.stdout
    finally:
        drive.terminate()
        drive.wait(timeout=10)
        drive.stderr.close()
