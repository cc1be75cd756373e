"""The logs and databases work with the standard tools: cantools decode/dump and python-can's player.

Replay: ``python -m can.player -i virtual`` in a subprocess sends into a virtual bus no other process can
see, so it would prove nothing. Here can.player's own ``main()`` runs in this process with
``-i virtual -c <channel>`` while a fresh DriveNode listens on the same channel: the player replays the
host frames of a logged run (setpoints, commands, lockstep SYNCs) and the node must send the very
telemetry the original drive logged. (test_udp_multicast.py also replays with ``python -m can.player``
across processes, inside a private network namespace.)

``cantools monitor`` needs a terminal and a live bus, so it is not run here; the command is
``python -m cantools monitor -m 0x1FFFFC1F -i socketcan -c vcan0 dbc/drive.dbc``.
"""

from __future__ import annotations

import contextlib
import functools
import io
import json
import re
import subprocess
import sys
import uuid
from pathlib import Path

import can
import can.player
import numpy as np
import pytest

from firmware_sim.can_node.database import Codec
from firmware_sim.can_node.node import DriveNode, NodeCfg
from firmware_sim.can_node.pacing import run_request
from firmware_sim.drive import Drive
from host.cli.main import main as host_main
from host.scenario import load_scenario
from host.simulate import drive_cfg_for

REPO = Path(__file__).resolve().parents[1]
PYTHON = REPO / ".venv" / "bin" / "python"
CASE2 = REPO / "scenarios" / "case2_step.toml"
DRIVE_DBC = REPO / "dbc" / "drive.dbc"
BENCH_DBC = REPO / "dbc" / "bench.dbc"


@pytest.fixture(scope="module")
def logged_run(tmp_path_factory) -> dict:
    """``pmsm-host run case2_step`` (embedded) and ``pmsm-host analyze`` of its log."""
    out = tmp_path_factory.mktemp("interop")
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        assert host_main(["run", str(CASE2), "--controller", "ptasmsc-v2", "--out", str(out), "--json"]) == 0
        assert host_main(["analyze", str(out / "run.log"), "--out", str(out / "analyzed")]) == 0
    with np.load(out / "analyzed" / "analyzed_timeseries.npz") as data:
        columns = {k: data[k] for k in data.files}
    rows = [{k: repr(float(v[i])) for k, v in columns.items()} for i in range(columns["t"].size)]
    meta = json.loads((out / "run.log.meta.json").read_text(encoding="utf-8"))
    return {"dir": out, "log": out / "run.log", "rows": rows, "t0": meta["t0"]}


@functools.lru_cache(maxsize=4)
def _decode(dbc: Path, log: Path) -> list[str]:
    """``python -m cantools decode --single-line -m 0x1FFFFC1F <dbc> < <log>``, one output line per frame."""
    with log.open("rb") as stdin:
        proc = subprocess.run([str(PYTHON), "-m", "cantools", "decode", "--single-line", "-m", "0x1FFFFC1F", str(dbc)],
                              stdin=stdin, capture_output=True, timeout=120, check=False)
    assert proc.returncode == 0, proc.stderr.decode()
    return proc.stdout.decode().splitlines()


def test_cantools_decodes_the_log_with_the_frame_id_mask(logged_run):
    lines = _decode(DRIVE_DBC, logged_run["log"])
    assert len(lines) == len(logged_run["log"].read_text().splitlines())
    names = {m.group(1) for line in lines if (m := re.search(r" :: (\w+)\(", line))}
    for name in ("Heartbeat", "Command", "SpeedSetpoint", "ControllerSelect", "ParamRequest", "ParamResponse",
                 "TelemetrySpeed", "TelemetryCurrent", "TelemetryVoltage", "TelemetryTime", "McuStatus"):
        assert name in names, name
    # with -m 0x1FFFFC1F the drive database leaves the (29-bit) bench frames alone
    unknown = [line for line in lines if "Unknown frame id" in line]
    assert unknown and all(re.search(r" 1BE08[0-9A-F]{3}#", line) for line in unknown)
    bench = {m.group(1) for line in _decode(BENCH_DBC, logged_run["log"])
             if (m := re.search(r" :: (\w+)\(", line))}
    assert {"BenchSync", "BenchSyncDone", "BenchStatus", "BenchNoise", "BenchCogging"} <= bench


def test_a_telemetry_speed_decoded_by_cantools_equals_what_analyze_reports(logged_run):
    speeds = {}
    for line in _decode(DRIVE_DBC, logged_run["log"]):
        m = re.match(r"\((\d+\.\d+)\) \S+ 030#\S+ R :: TelemetrySpeed\(Speed: (-?[\d.]+) rad/s", line)
        if m:
            speeds[round(float(m.group(1)) - logged_run["t0"], 3)] = float(m.group(2))
    rows = logged_run["rows"]
    assert len(rows) >= 599
    checked = 0
    for row in rows[:: 50]:
        t = round(float(row["t"]), 3)
        assert float(row["omega_meas"]) == pytest.approx(speeds[t], abs=1e-9), f"t = {t}"
        checked += 1
    assert checked >= 12
    # and the value at 0.3 s is the step's target within the 0.001 rad/s resolution
    assert speeds[0.3] == pytest.approx(200.0, abs=0.05)


def test_cantools_dump_of_the_drive_database():
    proc = subprocess.run([str(PYTHON), "-m", "cantools", "dump", str(DRIVE_DBC)], capture_output=True, text=True,
                          timeout=60, check=False)
    assert proc.returncode == 0, proc.stderr
    for name in ("Heartbeat", "SpeedSetpoint", "TelemetrySpeed", "Emergency"):
        assert f"Name:           {name}" in proc.stdout
    assert "Cycle time:     1 ms" in proc.stdout and "Cycle time:     100 ms" in proc.stdout


def test_can_player_replays_the_host_frames_and_the_drive_follows_them(logged_run, tmp_path):
    """The host side of a logged run, replayed by can.player into a fresh drive, gives the same telemetry."""
    codec = Codec(1)
    logged = list(can.LogReader(str(logged_run["log"])))
    host_log = tmp_path / "host_only.log"
    writer = can.Logger(str(host_log), channel="virtual0")
    for m in logged:
        if not m.is_rx:
            writer.on_message_received(m)
    writer.stop()

    channel = f"replay-{uuid.uuid4().hex}"
    node_bus = can.Bus(interface="virtual", channel=channel)
    probe = can.Bus(interface="virtual", channel=channel)  # hears what the replayed drive answers
    try:
        sc = load_scenario(CASE2)
        node = DriveNode(node_bus, Drive(cfg=drive_cfg_for(sc), controller="ptasmsc-v2"), NodeCfg())
        argv = ["can.player", "-i", "virtual", "-c", channel, "--ignore-timestamps", "-g", "0", str(host_log)]
        old_argv = sys.argv
        sys.argv = argv
        try:
            with contextlib.redirect_stdout(io.StringIO()):
                can.player.main()
        finally:
            sys.argv = old_argv
        replayed = 0
        while (msg := node_bus.recv(timeout=0.0)) is not None:  # the node's mailbox, in order
            replayed += 1
            request = node.receive(msg)
            if request is not None:  # a BenchSync: lockstep, as pacing.serve does it
                run_request(node, request)
        assert replayed == sum(not m.is_rx for m in logged)
        answered = []
        while (msg := probe.recv(timeout=0.0)) is not None:
            if msg.arbitration_id in (codec.frame_id("TelemetrySpeed"), codec.frame_id("BenchStatus")):
                answered.append((msg.arbitration_id, bytes(msg.data)))
    finally:
        node_bus.shutdown()
        probe.shutdown()
    original = [(m.arbitration_id, bytes(m.data)) for m in logged
                if m.is_rx and m.arbitration_id in (codec.frame_id("TelemetrySpeed"), codec.frame_id("BenchStatus"))]
    assert len(original) > 1000
    assert answered[: len(original)] == original
    speeds = np.array([codec.decode(can.Message(arbitration_id=i, data=d, is_extended_id=False),
                                    e2e=False).signals["Speed"]
                       for i, d in answered if i == codec.frame_id("TelemetrySpeed")])
    assert speeds.max() > 199.0  # it did follow the replayed 200 rad/s setpoint
    assert node.rx_errors == dict.fromkeys(node.rx_errors, 0)
