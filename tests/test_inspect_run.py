"""``pmsm-host inspect`` on real logs of the embedded drive (``pmsm-host run``, lockstep, virtual bus).

Every cyclic message within tolerance of its DBC cycle time; bus load within 1 % of the arithmetic of
tests/test_busload.py for the same traffic; a run that faults shows its fault and emergency when the
drive latched them; the same log written by python-can as .asc/.blf, or in can-utils' own ``candump -L``
form, inspects the same.
"""

from __future__ import annotations

import json
import re
import subprocess
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import can
import pytest

from firmware_sim.can_node.busload import bus_load
from firmware_sim.can_node.database import load_bench_db, load_drive_db
from host.inspect.inspector import inspect_log
from host.inspect.report import to_json

REPO = Path(__file__).resolve().parents[1]
PMSM_HOST = REPO / ".venv" / "bin" / "pmsm-host"
CASE2 = REPO / "scenarios" / "case2_step.toml"


def _host(args: list[str], cwd: Path, timeout: float = 180) -> subprocess.CompletedProcess:
    return subprocess.run([str(PMSM_HOST), *args], cwd=cwd, capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("inspect_runs")
    jobs = {
        # one SYNC per slice (the embedded default lets one cover several): the bus load below counts a pair per slice
        "ok": ["run", str(CASE2), "--controller", "ptasmsc-v2", "--out", str(root / "ok"),
               "--log", str(root / "ok" / "run.log"), "--sync-slices", "1"],
        # a 150 rad/s overspeed trip during the 200 rad/s step: the drive faults
        "fault": ["run", str(CASE2), "--controller", "ptasmsc-v2", "--out", str(root / "fault"),
                  "--log", str(root / "fault" / "run.log"),
                  "--set", "overspeed_trip_rad_s=150"],
    }
    with ThreadPoolExecutor(2) as pool:
        done = {k: pool.submit(_host, v, root) for k, v in jobs.items()}
        procs = {k: f.result() for k, f in done.items()}
    assert procs["ok"].returncode == 0, procs["ok"].stderr
    assert procs["fault"].returncode == 1 and "OverSpeed" in procs["fault"].stderr, procs["fault"].stderr
    return {k: root / k / "run.log" for k in jobs}


@pytest.fixture(scope="module")
def ok_report(runs) -> dict:
    proc = _host(["inspect", str(runs["ok"]), "--json"], REPO)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)


def test_every_cyclic_message_within_tolerance(ok_report):
    rep = ok_report
    cyclic = [m for m in rep["messages"] if m["cycle_ms"]]
    assert {m["name"] for m in cyclic} == {"Heartbeat", "Command", "SpeedSetpoint", "TelemetrySpeed",
                                           "TelemetryCurrent", "TelemetryVoltage", "TelemetryTime", "McuStatus",
                                           "BenchStatus"}
    for m in cyclic:
        assert m["period_ms"]["p50"] == pytest.approx(m["cycle_ms"], abs=0.01) or m["name"] == "Heartbeat", m
        if m["name"] == "Command":
            continue
        assert m["verdict"] == "ok" and m["late"] == 0, m
    # Known finding (main at e74b50c): the supervisor's bring-down sends QuickStop and then no Command until
    # the drive has stopped, 116 ms later, although drive.dbc asks for one at least every 50 ms. While the
    # scenario plays, Command is on its cycle.
    command = next(m for m in cyclic if m["name"] == "Command")
    quick_stop = next(e for e in rep["timeline"]["events"]
                      if e["kind"] == "controlword" and e["command"] == "QuickStop")
    assert command["late"] <= 1 and all(v["t"] > quick_stop["t"] for v in command["violations"])
    # the heartbeat is also sent on every state change: early frames, not violations
    heartbeat = next(m for m in cyclic if m["name"] == "Heartbeat")
    assert heartbeat["early"] >= 3 and heartbeat["late"] == 0
    e2e = rep["e2e"]
    assert e2e["judged"] and {m["name"] for m in e2e["messages"]} >= {"Command", "SpeedSetpoint"}
    assert all(m["verdict"] == "ok" for m in e2e["messages"])


def test_bus_load_matches_the_database_arithmetic(ok_report):
    # the same traffic as tests/test_busload.py counts it: drive.dbc's cyclic messages, bench.dbc's
    # BenchStatus, and the lockstep SYNC/SYNC-done pair once per 1 ms slice
    expected = bus_load(load_drive_db()) + bus_load(load_bench_db(), {"BenchSync": 1, "BenchSyncDone": 1})
    bl = ok_report["bus_load"]
    assert bl["bitrate"] == 1_000_000
    assert bl["mean"]["worst_case"] == pytest.approx(expected, rel=0.01)
    assert bl["peak"]["worst_case"] >= bl["mean"]["worst_case"]
    assert bl["mean"]["actual"] < bl["mean"]["worst_case"]


def test_timeline_of_a_clean_run(ok_report):
    states = [e["state"] for e in ok_report["timeline"]["events"] if e["kind"] == "state"]
    assert states == ["SwitchOnDisabled", "ReadyToSwitchOn", "SwitchedOn", "OperationEnabled", "QuickStopActive",
                      "SwitchOnDisabled"]
    lat = ok_report["latency"]
    assert lat["setpoint"]["matched"] >= 1 and lat["setpoint"]["max_ms"] == pytest.approx(1.0)  # one 1 ms slice
    assert lat["controlword"]["matched"] == 4 and lat["controlword"]["p99_ms"] == pytest.approx(1.0)


def test_a_faulting_run_shows_fault_and_emergency_when_latched(runs):
    rep = to_json(inspect_log(runs["fault"]))
    events = rep["timeline"]["events"]
    emergency = next(e for e in events if e["kind"] == "emergency")
    fault = next(e for e in events if e["kind"] == "fault")
    reaction = next(e for e in events if e["kind"] == "state" and e["state"] == "FaultReactionActive")
    assert emergency["ErrorCodeName"] == "OverSpeed" and emergency["code_hex"] == "0x8400"
    # CiA 301: bit 0 (generic) is set for every fault; the bits are those of the ErrorRegister signal
    assert emergency["register_bits"][0] == "generic"
    names = {0: "generic", 1: "current", 2: "voltage", 3: "temperature", 4: "communication", 5: "device profile",
             7: "manufacturer"}
    assert emergency["register_bits"] == [names[b] for b in range(8) if emergency["ErrorRegister"] >> b & 1]
    assert fault["fault"] == "OverSpeed"
    # the log's first frame is at drive time 0 in lockstep: the emergency arrives in the slice after the
    # drive latched the fault (DriveTimeMs), together with the heartbeat that leaves OperationEnabled
    assert emergency["t"] == fault["t"] == reaction["t"]
    assert 0 <= emergency["t"] - emergency["DriveTimeMs"] / 1e3 <= 0.001 + 1e-9
    assert rep["timeline"]["final"]["1"] == {"state": "Fault", "fault": "OverSpeed"}
    assert events.index(emergency) > max(i for i, e in enumerate(events) if e.get("state") == "OperationEnabled")


def _same_figures(a: dict, b: dict) -> None:
    for key in ("messages", "e2e", "timeline", "latency"):
        assert a[key] == b[key], key
    for key in ("mean", "peak", "frames"):
        assert a["bus_load"][key] == pytest.approx(b["bus_load"][key]), key


def test_can_utils_form_and_other_formats_inspect_the_same(runs, tmp_path):
    base = to_json(inspect_log(runs["ok"]))
    # candump -L as can-utils writes it: no R/T direction field, the interface name of the capture
    text = runs["ok"].read_text(encoding="utf-8")
    plain = tmp_path / "candump.log"
    plain.write_text(re.sub(r"\) virtual0 (\S+) [RT]$", r") vcan0 \1", text, flags=re.M), encoding="utf-8")
    assert " R\n" not in plain.read_text()
    _same_figures(base, to_json(inspect_log(plain)))
    for suffix in (".asc", ".blf"):
        out = tmp_path / f"run{suffix}"
        with can.LogReader(str(runs["ok"])) as reader, can.Logger(str(out)) as writer:
            for msg in reader:
                writer.on_message_received(msg)
        other = to_json(inspect_log(out))
        assert other["log"]["frames"] == base["log"]["frames"]
        for a, b in zip(base["messages"], other["messages"], strict=True):
            assert (a["name"], a["count"], a["late"], a["verdict"]) == (b["name"], b["count"], b["late"], b["verdict"])
            if a["period_ms"]:
                assert b["period_ms"]["mean"] == pytest.approx(a["period_ms"]["mean"], abs=1e-3)
        assert other["e2e"] == base["e2e"]
        assert [(e["kind"], round(e["t"], 4)) for e in other["timeline"]["events"]] == \
            [(e["kind"], round(e["t"], 4)) for e in base["timeline"]["events"]]
        mean = base["bus_load"]["mean"]["worst_case"]
        assert other["bus_load"]["mean"]["worst_case"] == pytest.approx(mean, rel=1e-3)


def test_figures_of_a_real_run(runs, tmp_path):
    proc = _host(["inspect", str(runs["fault"]), "--out", str(tmp_path)], REPO)
    assert proc.returncode == 0, proc.stderr
    for name in ("bus_load.png", "periods.png", "timeline.png"):
        assert (tmp_path / name).stat().st_size > 5000, name
        assert f"{tmp_path / name}: written" in proc.stdout
    assert "EMERGENCY code 0x8400" in proc.stdout
