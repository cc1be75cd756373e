"""Several axes on one bus: ``pmsm-drive --node-id 1,2,3`` and the fixture's several drives.

Each axis has its own plant, node, watchdog and telemetry; the tests check that three axes follow three
different profiles at once and that a host falling silent for one node trips that node only.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import threading

import can
import pytest
from conftest import PMSM_HOST, VENV_BIN

from examples.customer_app.spindle import Spindle
from firmware_sim.can_node import Codec, Decoded
from firmware_sim.can_node.cia402 import State
from firmware_sim.can_node.node_cli import node_main
from firmware_sim.errors import ConfigError
from firmware_sim.testing import AxisCfg, parse_node_ids
from host.testing import DriveRig

PROFILES = {1: (50.0, 100.0), 2: (-80.0, -40.0), 3: (120.0, 20.0)}
"""Speed (rad/s) of each node in the first and the second half of the run."""


def _run(rig: DriveRig, apps: dict[int, Spindle], seconds: float, silent: frozenset[int] = frozenset()) -> None:
    handles = {h.node_id: h for h in rig.handles}
    for _ in range(round(seconds / 0.01)):
        for n, app in apps.items():
            if n not in silent:
                app.step()
        for h in handles.values():
            h.advance(0.01)


@pytest.fixture
def three_axes():
    rig = DriveRig()
    handles = {n: rig.start(n) for n in PROFILES}
    buses = {n: can.Bus(**rig.bus_kwargs) for n in PROFILES}
    apps = {n: Spindle(buses[n], node_id=n) for n in PROFILES}
    try:
        yield rig, handles, apps
    finally:
        for bus in buses.values():
            bus.shutdown()
        rig.close()


def test_three_axes_follow_three_profiles(three_axes):
    rig, handles, apps = three_axes
    for n, app in apps.items():
        app.start()
        app.speed_rad_s = PROFILES[n][0]
    _run(rig, apps, 0.8)
    for n in PROFILES:
        assert handles[n].truth().speed == pytest.approx(PROFILES[n][0], abs=2.0), n
        app_speed = apps[n].speed_rad_s
        apps[n].speed_rad_s = PROFILES[n][1]
        assert app_speed != apps[n].speed_rad_s
    _run(rig, apps, 0.8)
    for n in PROFILES:
        assert handles[n].state == State.OPERATION_ENABLED
        assert handles[n].truth().speed == pytest.approx(PROFILES[n][1], abs=2.0), n
        assert apps[n].measured_speed == pytest.approx(PROFILES[n][1], abs=2.0), n
        # each node accepted only its own host's frames
        assert handles[n].counters()["accepted:SpeedSetpoint"] == 160


def test_a_silent_host_trips_only_its_node(three_axes):
    rig, handles, apps = three_axes
    for n, app in apps.items():
        app.start()
        app.speed_rad_s = PROFILES[n][0]
    _run(rig, apps, 0.5)
    _run(rig, apps, 0.3, silent=frozenset({2}))  # the host of node 2 falls silent for 300 ms
    assert handles[2].state == State.FAULT and handles[2].fault_code == 5  # CommandTimeout
    for n in (1, 3):
        assert handles[n].state == State.OPERATION_ENABLED and handles[n].fault_code == 0
        assert handles[n].truth().speed == pytest.approx(PROFILES[n][0], abs=2.0)
    assert abs(handles[2].truth().speed) < abs(PROFILES[2][0])  # node 2 is coasting down


def test_telemetry_periods_per_axis():
    rig = DriveRig()
    try:
        fast = rig.start(1)
        slow = rig.start(2, telemetry_ms={"TelemetrySpeed": 10, "TelemetryCurrent": 0, "BenchStatus": 100})
        tap = can.Bus(**rig.bus_kwargs)
        fast.advance(0.1)
        slow.advance(0.1)
        counts: dict[tuple[int, str], int] = {}
        codecs = (Codec(1), Codec(2))
        while (msg := tap.recv(timeout=0.0)) is not None:
            for codec in codecs:
                d = codec.decode_or_error(msg, e2e=False)
                if isinstance(d, Decoded):
                    counts[codec.node_id, d.name] = counts.get((codec.node_id, d.name), 0) + 1
        tap.shutdown()
        assert counts[1, "TelemetrySpeed"] == 100 and counts[2, "TelemetrySpeed"] == 10
        assert counts[1, "TelemetryCurrent"] == 100 and (2, "TelemetryCurrent") not in counts
        assert counts[1, "BenchStatus"] == 100 and counts[2, "BenchStatus"] == 1
        assert slow.node.core.read_param(0x0051) == 10.0 and fast.node.core.read_param(0x0051) == 1.0
    finally:
        rig.close()


def test_node_id_lists():
    assert parse_node_ids("1,2, 3") == [1, 2, 3]
    for bad in ("1,1", "1,x", ""):
        with pytest.raises(ConfigError):
            parse_node_ids(bad)
    with pytest.raises(ConfigError, match="unknown messages"):
        AxisCfg(telemetry_ms={"Telemetry": 10})


def test_pmsm_drive_runs_every_listed_axis():
    """``pmsm-drive -i virtual --node-id 1,2 --node-id 3``: three axes in one process, each heard on the bus."""
    channel = f"multi-axis-cli-{threading.get_ident()}"
    tap = can.Bus(interface="virtual", channel=channel)
    try:
        rc = node_main(["--interface", "virtual", "--channel", channel, "--node-id", "1,2", "--node-id", "3",
                        "--pacing", "lockstep", "--duration", "0.6"])
        assert rc == 0
        seen = set()
        while (msg := tap.recv(timeout=0.0)) is not None:
            for n in (1, 2, 3, 4):
                d = Codec(n).decode_or_error(msg, e2e=False)
                if isinstance(d, Decoded) and d.name == "Heartbeat":
                    seen.add(n)
        assert seen == {1, 2, 3}
    finally:
        tap.shutdown()


@pytest.mark.parametrize("argv, message", [
    (["--node-id", "1,1"], "must differ"),
    (["--node-id", "1", "--node-id", "1"], "must differ"),
    (["--node-id", "1,a"], "whole numbers"),
    (["--node-id", "40"], "node id must be 1..31"),
    (["--telemetry-ms", "TelemetrySpeed"], "MESSAGE=MS"),
    (["--telemetry-ms", "Nope=10"], "unknown messages"),
])
def test_pmsm_drive_usage_errors(argv, message, capsys):
    with pytest.raises(SystemExit) as exc:
        node_main(["--interface", "virtual", "--channel", "usage", "--pacing", "lockstep", *argv])
    assert exc.value.code == 2
    assert message in capsys.readouterr().err


MULTI_AXIS_SCRIPT = r"""
set -u
ip link set lo up && ip link set lo multicast on && ip route add 224.0.0.0/4 dev lo || exit 96
if ip -o link show | grep -qv ': lo:'; then echo "not a private network namespace" >&2; exit 97; fi
timeout -s TERM 240 "$BIN/pmsm-drive" --interface udp_multicast --channel "$GROUP" --node-id 1,2,3 \
    --pacing lockstep 2> "$WORK/drive.err" &
D=$!
trap 'kill -TERM $D 2>/dev/null' EXIT
for _ in $(seq 1 1200); do [ "$(grep -c 'pmsm-drive: node' "$WORK/drive.err")" = 3 ] && break; sleep 0.05; done
[ "$(grep -c 'pmsm-drive: node' "$WORK/drive.err")" = 3 ] || { cat "$WORK/drive.err" >&2; exit 98; }
run() {  # $1 node, $2 scenario
    timeout -s INT 240 "$BIN/pmsm-host" run "$2" --controller ptasmsc-v2 --interface udp_multicast \
        --channel "$GROUP" --node-id "$1" --json --out "$WORK/n$1" > "$WORK/n$1.out" 2> "$WORK/n$1.err"
    echo $? > "$WORK/n$1.rc"
}
run 2 case2_step &
H=$!
run 3 case4_load_step
wait $H
kill -TERM $D; wait $D; echo $? > "$WORK/drive.rc"
trap - EXIT
"""


@pytest.mark.flaky(reruns=2)  # wall-clock real time or UDP on a shared machine: see pyproject.toml
@pytest.mark.netns
def test_two_hosts_play_two_scenarios_against_two_axes_of_one_process(tmp_path):
    """``pmsm-drive --node-id 1,2,3`` as a process (udp_multicast in a private netns); ``pmsm-host run
    --node-id 2`` and ``--node-id 3`` at the same time give the metrics of the embedded single-drive runs."""
    if shutil.which("unshare") is None or shutil.which("ip") is None:
        pytest.skip("unshare or ip is not installed")
    unshare = ["unshare", "-n"] if os.geteuid() == 0 else ["unshare", "-rn"]
    if subprocess.run([*unshare, "true"], capture_output=True).returncode != 0:
        pytest.skip(f"{' '.join(unshare)} is not permitted here")
    env = {**os.environ, "BIN": str(VENV_BIN), "GROUP": "239.74.163.11", "WORK": str(tmp_path)}
    subprocess.run([*unshare, "bash", "-c", MULTI_AXIS_SCRIPT], env=env, timeout=400, check=True)
    for node, scenario in ((2, "case2_step"), (3, "case4_load_step")):
        assert (tmp_path / f"n{node}.rc").read_text().strip() == "0", (tmp_path / f"n{node}.err").read_text()
        got = json.loads((tmp_path / f"n{node}.out").read_text().strip().splitlines()[-1])
        embedded = subprocess.run([str(PMSM_HOST), "run", scenario, "--controller", "ptasmsc-v2", "--json", "--out",
                                   str(tmp_path / f"emb{node}")], capture_output=True, text=True, timeout=300)
        assert embedded.returncode == 0, embedded.stderr
        assert got["metrics"] == json.loads(embedded.stdout.strip().splitlines()[-1])["metrics"], node
    assert (tmp_path / "drive.rc").read_text().strip() == "0"


def test_slcan_pty_serves_one_axis(capsys):
    with pytest.raises(SystemExit) as exc:
        node_main(["--interface", "slcan-pty", "--node-id", "1,2"])
    assert exc.value.code == 2 and "serves one axis" in capsys.readouterr().err
