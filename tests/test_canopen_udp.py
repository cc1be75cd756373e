"""The CANopen face as its own process, the canopen package as a second one, over udp_multicast in a netns.

``pmsm-drive --protocol canopen --pacing realtime`` and the user script of the README
(docs/examples/canopen_bring_up.py: only ``canopen`` and the EDS) run inside ``unshare -n``, whose only
interface is ``lo`` (the pattern of test_udp_multicast.py). The script brings the drive up, commands
both velocity modes, quick-stops, provokes and resets a fault.
"""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

import pytest

from firmware_sim.testing import netns

pytestmark = pytest.mark.netns

REPO = Path(__file__).resolve().parents[1]
BIN = REPO / ".venv" / "bin"
GROUP = "239.74.163.3"

SCRIPT = netns.PROLOGUE + r"""
timeout -s TERM 120 "$BIN/pmsm-drive" --protocol canopen --interface udp_multicast --channel "$GROUP" \
    --node-id 7 --pacing realtime 2> "$WORK/drive.err" &
DRIVE=$!
trap 'kill -TERM $DRIVE 2>/dev/null' EXIT
for _ in $(seq 1 600); do grep -q "pmsm-drive: node" "$WORK/drive.err" && break; sleep 0.05; done
timeout -s TERM 120 "$BIN/python" "$REPO/docs/examples/canopen_bring_up.py" --interface udp_multicast \
    --channel "$GROUP" --node-id 7 --eds "$REPO/dbc/pmsm_drive.eds" > "$WORK/client.out" 2> "$WORK/client.err"
echo $? > "$WORK/client.rc"
kill -TERM $DRIVE; wait $DRIVE; echo $? > "$WORK/drive.rc"
"""


LOCKSTEP_SCRIPT = netns.PROLOGUE + r"""
timeout -s TERM 240 "$BIN/pmsm-drive" --protocol canopen --interface udp_multicast --channel "$GROUP" \
    --pacing lockstep 2> "$WORK/drive.err" &
DRIVE=$!
trap 'kill -TERM $DRIVE 2>/dev/null' EXIT
for _ in $(seq 1 600); do grep -q "pmsm-drive: node" "$WORK/drive.err" && break; sleep 0.05; done
timeout -s INT 240 "$BIN/pmsm-host" run "$SCENARIO" --protocol canopen --controller ptasmsc-v2 \
    --interface udp_multicast --channel "$GROUP" --json --out "$WORK/udp" > "$WORK/host.out" 2> "$WORK/host.err"
echo $? > "$WORK/host.rc"
kill -TERM $DRIVE; wait $DRIVE; echo $? > "$WORK/drive.rc"
"""


def test_canopen_client_process_brings_up_the_drive_process(private_netns, tmp_path):
    env = {**os.environ, "BIN": str(BIN), "REPO": str(REPO), "GROUP": GROUP, "WORK": str(tmp_path)}
    netns.run_script(SCRIPT, env, tmp_path, 300)
    client_err = (tmp_path / "client.err").read_text() if (tmp_path / "client.err").exists() else ""
    assert (tmp_path / "client.rc").read_text().strip() == "0", client_err
    seen = json.loads((tmp_path / "client.out").read_text())
    assert seen["heartbeat"] == "PRE-OPERATIONAL"
    assert seen["device_name"] == "pmsm-drive-emu emulated PMSM drive (CiA 402)"
    assert seen["state"] == "OPERATION ENABLED"
    assert abs(seen["pv_velocity"] - 100_000) < 1_000
    assert abs(seen["csv_velocity"] + 50_000) < 1_000
    assert seen["after_quick_stop"] == "SWITCH ON DISABLED"
    assert seen["emcy"] == "0x8130" and seen["fault_state"] == "FAULT"
    assert seen["after_reset"] == "OPERATION ENABLED"
    assert (tmp_path / "drive.rc").read_text().strip() == "0"
    assert "Traceback" not in (tmp_path / "drive.err").read_text()


def test_lockstep_run_over_udp_multicast_gives_the_embedded_metrics(private_netns, tmp_path):
    scenario = REPO / "scenarios" / "case2_step.toml"
    env = {**os.environ, "BIN": str(BIN), "GROUP": GROUP, "WORK": str(tmp_path), "SCENARIO": str(scenario)}
    netns.run_script(LOCKSTEP_SCRIPT, env, tmp_path, 600)
    assert (tmp_path / "host.rc").read_text().strip() == "0", (tmp_path / "host.err").read_text()
    udp = json.loads((tmp_path / "host.out").read_text().strip().splitlines()[-1])["metrics"]
    embedded = subprocess.run([str(BIN / "pmsm-host"), "run", str(scenario), "--protocol", "canopen", "--controller",
                               "ptasmsc-v2", "--json", "--out", str(tmp_path / "embedded")],
                              capture_output=True, text=True, timeout=600)
    assert embedded.returncode == 0, embedded.stderr
    assert udp == json.loads(embedded.stdout.strip().splitlines()[-1])["metrics"]
    assert (tmp_path / "drive.rc").read_text().strip() == "0"
