"""Every script in examples/ runs here, as a user runs it (a subprocess; no vcan: the scripts' --embedded drive).

The shell example needs a SocketCAN interface; it runs in tests/vcan/test_examples_vcan.py, and here its
hard-coded E2E payloads are checked against the drive's codec.
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import can

from firmware_sim.can_node import Codec, Decoded

REPO = Path(__file__).resolve().parents[1]
EXAMPLES = REPO / "examples"


def _run(argv: list[str], timeout: float = 240) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, *argv], cwd=REPO, capture_output=True, text=True, timeout=timeout)


def test_command_script_follows_the_profile_and_logs_it(tmp_path):
    log = tmp_path / "run.log"
    proc = _run([str(EXAMPLES / "command_script.py"), "--embedded", "--log", str(log)])
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "followed the profile" in proc.stdout
    codec = Codec(1)
    names = [d.name for m in can.LogReader(str(log)) if isinstance(d := codec.decode_or_error(m, e2e=False), Decoded)]
    assert names.count("TelemetrySpeed") > 1000 and names.count("SpeedSetpoint") > 100
    assert "Command" in names and "Heartbeat" in names


def test_command_script_usage_error():
    proc = _run([str(EXAMPLES / "command_script.py")])
    assert proc.returncode == 2 and "--embedded or --interface" in proc.stderr


def test_canopen_script_with_basenode402():
    proc = _run([str(EXAMPLES / "canopen_402.py"), "--embedded"])
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "after quick stop: SWITCH ON DISABLED" in proc.stdout


def test_customer_suite_runs_with_the_installed_plugin():
    """The user-style suite finds ``pmsm_drive`` through the package's pytest11 entry point (no conftest)."""
    proc = _run(["-m", "pytest", "-q", "-p", "no:cacheprovider", "examples/customer_app/tests"], timeout=600)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-2000:]
    assert re.search(r"\b4 passed\b", proc.stdout)


def test_shell_example_payloads_are_the_codecs():
    text = (EXAMPLES / "cansend_candump.sh").read_text()

    def listed(name: str) -> list[str]:
        return re.search(rf"^{name}=\(([0-9A-F ]+)\)", text, re.M).group(1).split()

    def codec_frames(message: str, **signals: float) -> list[str]:
        codec = Codec(1)
        return [codec.encode(message, **signals).data.hex().upper() for _ in range(15)]

    assert listed("ENABLE") == codec_frames("Command", Controlword=0x0F)
    assert listed("QUICK_STOP") == codec_frames("Command", Controlword=0x02)
    assert listed("SETPOINT") == codec_frames("SpeedSetpoint", SpeedRef=100.0, AccelFeedForward=0.0)
    shutdown = codec_frames("Command", Controlword=0x06)[0]
    switch_on = Codec(1).encode("Command", Controlword=0x07, Counter=1).data.hex().upper()
    assert re.search(r"^SHUTDOWN=([0-9A-F]+)", text, re.M).group(1) == shutdown
    assert re.search(r"^SWITCH_ON=([0-9A-F]+)", text, re.M).group(1) == switch_on
    assert subprocess.run(["bash", "-n", str(EXAMPLES / "cansend_candump.sh")]).returncode == 0
