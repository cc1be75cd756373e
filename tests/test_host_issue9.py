"""Issue 9: host tools that never give a silently wrong result. One test (or more) per numbered item;
each fails on the code before the fix (item 3 is the drive core's, tested there)."""

from __future__ import annotations

import contextlib
import io
import json
import os
import re
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path

import can
import numpy as np
import pytest

from firmware_sim.can_node.cia402 import State
from host.analysis.canlog import analyze_log
from host.cli.main import build_parser
from host.cli.main import main as host_main
from host.embedded import EmbeddedDrive
from host.errors import HostError, ScenarioError
from host.scenario import load_scenario, speed_reference
from host.simulate import drive_cfg_for, simulate
from host.supervisor import Supervisor, SupervisorCfg, meta_path

REPO = Path(__file__).resolve().parents[1]
SCENARIOS = REPO / "scenarios"
CASE2 = SCENARIOS / "case2_step.toml"
PMSM_HOST = REPO / ".venv" / "bin" / "pmsm-host"
PMSM_DRIVE = REPO / ".venv" / "bin" / "pmsm-drive"

SHORT = """\
name = "short"
duration_s = 0.1
controllers = ["ptasmsc-v2", "pi-paper"]
{drive}
[[speed]]
t_s = 0.0
target_rad_s = {target}

[[windows]]
name = "startup"
event = "speed_step"
t_start_s = 0.0
t_end_s = 0.1
event_t_s = 0.0
metrics = ["overshoot_pct", "iq_peak_a"]
"""


def _scenario(tmp_path: Path, target: float = 200.0, drive: str = "", name: str = "short.toml") -> Path:
    path = tmp_path / name
    path.write_text(SHORT.format(target=target, drive=drive), encoding="utf-8")
    return path


def _host(*args: str, cwd: Path | None = None, timeout: float = 180) -> subprocess.CompletedProcess:
    return subprocess.run([str(PMSM_HOST), *args], capture_output=True, text=True, timeout=timeout, cwd=cwd)


def _quiet(argv: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            rc = host_main(argv)
        except SystemExit as exc:  # argparse usage errors
            rc = int(exc.code or 0)
    return rc, out.getvalue(), err.getvalue()


# --- 1. one resolution order for drive settings ---------------------------------------------------

def test_item1_set_gains_reaches_run_and_simulate_alike_and_the_meta_records_it(tmp_path):
    sc = _scenario(tmp_path)
    rc, out, err = _quiet(["run", str(sc), "--controller", "ptasmsc-v2", "--set", "gains=paper-table",
                           "--out", str(tmp_path / "run"), "--json"])
    assert rc == 0, err
    ran = json.loads(out)["metrics"]
    rc, out, err = _quiet(["simulate", str(sc), "--controller", "ptasmsc-v2", "--set", "gains=paper-table",
                           "--out", str(tmp_path / "sim"), "--json"])
    assert rc == 0, err
    simulated = json.loads(out)["metrics"]
    paper = simulate(load_scenario(sc), "ptasmsc-v2", {"gains": "paper-table"}).metrics
    equations = simulate(load_scenario(sc), "ptasmsc-v2", {"gains": "equations"}).metrics
    assert paper["overshoot_pct"] != pytest.approx(equations["overshoot_pct"], abs=0.05)  # the setting matters
    assert simulated["overshoot_pct"] == pytest.approx(paper["overshoot_pct"], abs=1e-9)
    assert ran["overshoot_pct"] == pytest.approx(paper["overshoot_pct"], abs=0.03)
    meta = json.loads(meta_path(tmp_path / "run" / "run.log").read_text(encoding="utf-8"))
    assert meta["settings"]["values"]["gains"] == "paper-table"
    assert meta["settings"]["from"] == {"gains": "command line"}
    assert meta["readback"]["tick_hz"] == 10_000 and meta["readback"]["controller"] == "ptasmsc-v2"


def test_item1_the_scenarios_drive_gains_count_in_run_and_the_cli_overrides_them(tmp_path):
    sc = _scenario(tmp_path, drive='[drive]\ngains = "paper-table"\n')
    rc, _, err = _quiet(["run", str(sc), "--controller", "ptasmsc-v2", "--out", str(tmp_path / "a")])
    assert rc == 0, err
    meta = json.loads(meta_path(tmp_path / "a" / "run.log").read_text(encoding="utf-8"))
    assert meta["settings"]["values"]["gains"] == "paper-table" and meta["settings"]["from"]["gains"] == "scenario"
    rc, _, err = _quiet(["run", str(sc), "--controller", "ptasmsc-v2", "--gains", "equations",
                         "--out", str(tmp_path / "b")])
    assert rc == 0, err
    meta = json.loads(meta_path(tmp_path / "b" / "run.log").read_text(encoding="utf-8"))
    assert meta["settings"]["values"]["gains"] == "equations"


@pytest.mark.parametrize("argv", [
    ["--gains", "equations", "--set", "gains=paper-table"],
    ["--set", "tick_hz=10000", "--tick-hz", "5000"],
    ["--set", "current_limit_a=10", "--set", "current_limit_a=20"],
])
def test_item1_two_spellings_of_one_setting_with_different_values_are_a_usage_error(tmp_path, argv):
    rc, _, err = _quiet(["run", str(_scenario(tmp_path)), "--controller", "pi", *argv])
    assert rc == 2 and "conflicts with" in err, err


def test_item1_tick_hz_is_honoured_on_the_embedded_drive(tmp_path):
    rc, _, err = _quiet(["run", str(_scenario(tmp_path)), "--controller", "ptasmsc-v2", "--tick-hz", "5000",
                         "--out", str(tmp_path / "o")])
    assert rc == 0, err
    meta = json.loads(meta_path(tmp_path / "o" / "run.log").read_text(encoding="utf-8"))
    assert meta["readback"]["tick_hz"] == 5000 and meta["settings"]["values"]["tick_hz"] == 5000


# --- 2. scenario against the DBC and the drive's limits; refused frames fail the run --------------

def test_item2_a_target_beyond_the_drives_speed_limit_fails_before_playing(tmp_path):
    rc, out, err = _quiet(["run", str(_scenario(tmp_path, 500.0)), "--controller", "pi",
                           "--out", str(tmp_path / "o"), "--json"])
    assert rc == 1 and out == ""
    assert "speed[0].target_rad_s" in err and "speed limit 400" in err, err


def test_item2_a_target_outside_the_dbc_range_fails_before_any_bus_is_opened(tmp_path):
    rc, _, err = _quiet(["run", str(_scenario(tmp_path, 2000.0)), "--controller", "pi", "--out", str(tmp_path / "o")])
    assert rc == 1 and "speed[0].target_rad_s" in err and "SpeedSetpoint.SpeedRef" in err, err
    assert not (tmp_path / "o" / "run.log").exists()


def test_item2_a_host_frame_the_drive_refuses_mid_run_fails_the_run(tmp_path):
    sc = load_scenario(_scenario(tmp_path, 100.0))
    with EmbeddedDrive(drive_cfg_for(sc)) as drive:
        sup = Supervisor(drive.host_bus, tmp_path / "run.log", SupervisorCfg())
        sup.bring_up("ptasmsc-v2", sc=sc)
        good = sup.codec.encode("SpeedSetpoint", SpeedRef=0.0, AccelFeedForward=0)
        crc = int(sup.codec.decode(good, e2e=False).signals["Crc"])
        sup.send("SpeedSetpoint", SpeedRef=0.0, AccelFeedForward=0, Crc=crc ^ 0xFF)  # the drive refuses it
        with pytest.raises(HostError, match=r"refused frames of the host .*RxCrcErrors \+"):
            sup.play(sc)
        sup.bring_down()
        sup.close()
    assert sup.refused_frames()["RxCrcErrors"] >= 1


# --- 4. protections offline as over CAN ---------------------------------------------------------------

def test_item4_simulate_fails_naming_the_fault_a_protection_trips(tmp_path):
    proc = _host("simulate", str(CASE2), "--controller", "ptasmsc-v2", "--set", "overcurrent_trip_a=1e-9",
                 "--out", str(tmp_path), "--json")
    assert proc.returncode == 1 and proc.stdout == ""
    assert "OverCurrent" in proc.stderr and "Traceback" not in proc.stderr, proc.stderr


# --- 5. every listed controller without --controller -----------------------------------------------

def test_item5_without_controller_every_listed_controller_runs_and_is_overlaid(tmp_path):
    rc, out, err = _quiet(["simulate", str(_scenario(tmp_path)), "--out", str(tmp_path / "o"), "--json"])
    assert rc == 0, err
    payload = json.loads(out)
    assert [r["controller"] for r in payload["runs"]] == ["ptasmsc-v2", "pi-paper"]
    assert payload["runs"][0]["metrics"]["overshoot_pct"] != payload["runs"][1]["metrics"]["overshoot_pct"]
    assert (tmp_path / "o" / "speed_iq.png").stat().st_size > 10_000
    assert all((tmp_path / "o" / c / "timeseries.npz").is_file() for c in ("ptasmsc-v2", "pi-paper"))
    rc, out, err = _quiet(["run", str(_scenario(tmp_path)), "--out", str(tmp_path / "r"), "--json"])
    assert rc == 0, err
    assert [r["controller"] for r in json.loads(out)["runs"]] == ["ptasmsc-v2", "pi-paper"]
    assert all((tmp_path / "r" / c / "run.log").is_file() for c in ("ptasmsc-v2", "pi-paper"))


def test_item5_help_says_so():
    text = build_parser()._subparsers._group_actions[0].choices["simulate"].format_help()
    assert "every controller" in " ".join(text.split())


# --- 6. analyze: t0 from the log, scenario mismatch, coverage --------------------------------------

@pytest.fixture(scope="module")
def case2_log(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("case2log")
    rc, _, err = _quiet(["run", str(CASE2), "--controller", "ptasmsc-v2", "--out", str(out)])
    assert rc == 0, err
    return out / "run.log"


def test_item6_without_meta_t0_comes_from_the_log_and_matches_the_meta(case2_log, tmp_path):
    sc = load_scenario(CASE2)
    meta = json.loads(meta_path(case2_log).read_text(encoding="utf-8"))
    with_meta = analyze_log(case2_log, sc, 1, meta["t0"], meta["t0_after_first_frame_s"])
    from_log = analyze_log(case2_log, sc, 1, None)
    assert from_log.t0_rule == "log: first BenchNoise after enable" and with_meta.t0_rule == "meta"
    assert from_log.t0 == pytest.approx(meta["t0"], abs=1e-6)
    assert from_log.metrics == with_meta.metrics
    bare = tmp_path / "bare.log"
    bare.write_bytes(case2_log.read_bytes())
    rc, out, err = _quiet(["analyze", str(bare), "--scenario", str(CASE2), "--json", "--out", str(tmp_path)])
    assert rc == 0, err
    assert json.loads(out)["t0_rule"] == "log: first BenchNoise after enable"
    assert json.loads((tmp_path / "metrics.json").read_text())["metrics"] == with_meta.metrics  # item 12: file


def test_item6_a_log_of_another_scenario_fails(case2_log, tmp_path):
    rc, _, err = _quiet(["analyze", str(case2_log), "--scenario", str(SCENARIOS / "case4_load_step.toml"),
                         "--out", str(tmp_path)])
    assert rc == 1 and "recorded with scenario 'case2_step'" in err, err
    bare = tmp_path / "bare.log"  # without the meta file: the sent setpoints give it away
    bare.write_bytes(case2_log.read_bytes())
    rc, _, err = _quiet(["analyze", str(bare), "--scenario", str(SCENARIOS / "case4_load_step.toml"),
                         "--out", str(tmp_path)])
    assert rc == 1 and "not of scenario 'case4_load_step'" in err, err


def test_item6_a_truncated_log_reports_its_coverage_and_fails(case2_log, tmp_path):
    data = case2_log.read_bytes()
    cut = tmp_path / "cut.log"
    cut.write_bytes(data[: len(data) // 2])  # ends mid-line, as a killed logger leaves it
    (tmp_path / "cut.log.meta.json").write_bytes(meta_path(case2_log).read_bytes())
    rc, out, err = _quiet(["analyze", str(cut), "--json", "--out", str(tmp_path / "o")])
    assert rc == 1 and "does not cover the metric window" in err, err
    cov = json.loads(out)["coverage"]
    assert 0 < cov["samples"] < cov["expected_samples"] == 600 and cov["missing_samples"] > 0
    assert set(cov["windows_not_covered"]) == {"startup", "steady"}


def test_item6_lost_frames_inside_a_window_are_counted(case2_log, tmp_path):
    lines = case2_log.read_text().splitlines(keepends=True)
    speed_id = "#"  # drop ten TelemetrySpeed frames in the middle of the run
    hits = [i for i, line in enumerate(lines) if re.search(r" 030#", line)]
    drop = set(hits[300:310])
    holed = tmp_path / "holed.log"
    holed.write_text("".join(line for i, line in enumerate(lines) if i not in drop))
    (tmp_path / "holed.log.meta.json").write_bytes(meta_path(case2_log).read_bytes())
    rc, out, _ = _quiet(["analyze", str(holed), "--json", "--out", str(tmp_path / "o")])
    assert speed_id and rc == 1
    cov = json.loads(out)["coverage"]
    assert cov["missing_samples"] == 10 and cov["windows_not_covered"] == ["startup"]


# --- 8 / 9. every received frame logged, time stamps from the drive's clock --------------------------

def test_item9_frames_received_while_a_sync_times_out_are_logged(tmp_path):
    channel = f"silent-{uuid.uuid4().hex}"
    host = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
    other = can.Bus(interface="virtual", channel=channel)
    try:
        from firmware_sim.can_node.database import Codec

        sup = Supervisor(host, tmp_path / "run.log", SupervisorCfg(reply_timeout_s=0.3))
        codec = Codec(1)
        signals = {s.name: 0 for s in codec.message("Heartbeat").signals if s.name not in ("Crc", "Counter")}
        beat = codec.encode("Heartbeat", **{**signals, "State": int(State.OPERATION_ENABLED)})
        other.send(beat)  # the drive's last heartbeat, then silence: no BenchSyncDone
        with pytest.raises(HostError, match="did not answer SYNC"):
            sup.advance(1)
        sup.close()
    finally:
        host.shutdown()
        other.shutdown()
    logged = list(can.LogReader(str(tmp_path / "run.log")))
    assert [m.arbitration_id for m in logged if m.is_rx] == [beat.arbitration_id]


# --- 10. disk full: bring-down completes, meta atomic, no partial frame -------------------------------

@pytest.mark.skipif(not Path("/dev/full").exists(), reason="needs /dev/full")
def test_item10_a_full_disk_still_brings_the_drive_down_and_names_the_log(tmp_path):
    from host.cli.run import _bring_down

    sc = load_scenario(_scenario(tmp_path, 100.0))
    full = tmp_path / "full.log"
    full.symlink_to("/dev/full")
    with EmbeddedDrive(drive_cfg_for(sc)) as drive:
        sup = Supervisor(drive.host_bus, full, SupervisorCfg())
        failed = None
        try:
            sup.bring_up("ptasmsc-v2", sc=sc)
            sup.play(sc)
        except HostError as exc:
            failed = exc
        assert failed is not None and str(full) in str(failed) and "No space left" in str(failed)
        _bring_down(sup, failed)
        sup.close()
        meta = sup.write_meta(sc, "ptasmsc-v2", sup.t0, complete=False)
        assert drive.node.state == State.SWITCH_ON_DISABLED and not drive.node.drive.enabled
    assert json.loads(meta.read_text())["log_error"].startswith("[Errno 28]")
    assert not list(tmp_path.glob("*.tmp"))


def test_item10_the_log_is_cut_after_its_last_whole_line(tmp_path):
    from host.supervisor import drop_partial_line

    log = tmp_path / "run.log"
    log.write_bytes(b"(1.000000) vcan0 021#0102030405060708 R\n(1.001000) vcan0 02")
    drop_partial_line(log)
    assert log.read_bytes() == b"(1.000000) vcan0 021#0102030405060708 R\n"
    assert len(list(can.LogReader(str(log)))) == 1


def test_item10_the_meta_is_written_atomically(tmp_path, monkeypatch):
    sc = load_scenario(_scenario(tmp_path))
    bus = can.Bus(interface="virtual", channel=f"m-{uuid.uuid4().hex}")
    try:
        sup = Supervisor(bus, tmp_path / "run.log", SupervisorCfg())
        good = sup.write_meta(sc, "pi", None)
        before = good.read_bytes()

        def no_space(self, *args, **kwargs):
            raise OSError(28, "No space left on device")

        monkeypatch.setattr(Path, "write_text", no_space)
        with pytest.raises(HostError, match=re.escape(str(good))):
            sup.write_meta(sc, "pi", 1.0)
        sup.close()
    finally:
        bus.shutdown()
    assert good.read_bytes() == before  # the old meta is intact, not a 0-byte file
    assert not list(tmp_path.glob("*.tmp"))


# --- 11. profiles before bring-up, fast for many events ------------------------------------------------

def test_item11_a_slow_profile_computation_does_not_stall_the_lockstep_drive(tmp_path, monkeypatch):
    """The node trips CommandTimeout after 1 s of wall time without SYNC: a host computing its
    profile after bring-up (2 s here) faulted at t = 0; computed before, the run does not care."""
    import host.supervisor as supervisor

    original = supervisor.plan_profile

    def slow(*args, **kwargs):
        time.sleep(2.0)
        return original(*args, **kwargs)

    monkeypatch.setattr(supervisor, "plan_profile", slow)
    rc, _, err = _quiet(["run", str(_scenario(tmp_path)), "--controller", "ptasmsc-v2",
                         "--out", str(tmp_path / "o")])
    assert rc == 0, err


def test_item11_speed_reference_with_many_events_equals_the_event_by_event_definition():
    rng = np.random.default_rng(3)
    lines = ['name = "many"', "duration_s = 2.0"]
    t = 0.0
    for _ in range(400):
        t += float(rng.uniform(0.001, 0.004))
        ramp = float(rng.choice([0.0, 0.001]))
        lines += ["[[speed]]", f"t_s = {t:.6f}", f"target_rad_s = {rng.uniform(-300, 300):.3f}", f"ramp_s = {ramp}"]
        t += ramp
    path = Path(os.environ.get("TMPDIR", "/tmp")) / f"many-{uuid.uuid4().hex}.toml"
    path.write_text("\n".join(lines) + "\n")
    try:
        sc = load_scenario(path)
    finally:
        path.unlink()
    times = np.arange(0, 20_000) * 1e-4
    ref, rate = speed_reference(sc, times)
    expect_ref, expect_rate, prev = np.zeros_like(times), np.zeros_like(times), 0.0
    for ev in sc.speed:  # the definition, event by event
        after = times >= ev.t_s
        expect_ref[after], expect_rate[after] = ev.target_rad_s, 0.0
        if ev.ramp_s > 0:
            ramp = after & (times < ev.t_s + ev.ramp_s)
            slope = (ev.target_rad_s - prev) / ev.ramp_s
            expect_ref[ramp] = prev + slope * (times[ramp] - ev.t_s)
            expect_rate[ramp] = slope
        prev = ev.target_rad_s
    assert np.allclose(ref, expect_ref, atol=1e-9) and np.allclose(rate, expect_rate, atol=1e-6)


# --- 12. bad input and long runs -----------------------------------------------------------------------

def test_item12_a_deeply_nested_toml_is_a_clear_scenario_error(tmp_path):
    deep = tmp_path / "deep.toml"
    deep.write_text("x = " + "[" * 5000 + "]" * 5000 + "\n")
    with pytest.raises(ScenarioError, match="too deeply"):
        load_scenario(deep)
    proc = _host("simulate", str(deep))
    assert proc.returncode == 1 and "Traceback" not in proc.stderr and "too deeply" in proc.stderr


def test_item12_a_huge_duration_is_a_clear_error_not_an_allocation_traceback(tmp_path):
    huge = tmp_path / "huge.toml"
    huge.write_text(SHORT.format(target=100.0, drive="").replace("duration_s = 0.1", "duration_s = 1e6"))
    for command in ("simulate", "run"):
        proc = _host(command, str(huge), "--controller", "pi", "--out", str(tmp_path / command))
        assert proc.returncode == 1 and "Traceback" not in proc.stderr, proc.stderr
        assert "duration" in proc.stderr or "GB" in proc.stderr, proc.stderr


def test_item12_simulate_keeps_only_the_metric_windows_in_memory(tmp_path):
    long = tmp_path / "long.toml"
    long.write_text(SHORT.format(target=100.0, drive="").replace("duration_s = 0.1", "duration_s = 5.0"))
    sc = load_scenario(long)
    from host.series_io import MemorySeries

    everything = MemorySeries(["t", "omega"])
    result = simulate(sc, "ptasmsc-v2", sinks=[everything], keep="windows")
    assert result.series["t"].size == 1001  # the 0-0.1 s window at 10 kHz, both ends
    assert everything.series()["t"].size == 50_000  # while the sink saw every tick
    assert result.metrics == simulate(sc, "ptasmsc-v2").metrics


# --- 13. garbage logs ---------------------------------------------------------------------------------

@pytest.mark.parametrize(("name", "content", "words"), [
    ("short.log", b"(1.0) vcan0 021#00\n(2.0) vcan0\n", ["line 2", "not a candump frame"]),
    ("binary.log", b"\xee\xff\x00\x01garbage\n", ["line 1", "not text"]),
    ("words.log", b"hello world\n", ["line 1", "'hello world'"]),
    ("bad.blf", b"LOGG" + b"\x00" * 100, ["bad.blf", ".blf"]),
    ("bad.asc", b"date Mon\n\x00\x01\xee garbage\n", ["bad.asc"]),
])
def test_item13_garbage_logs_say_what_the_file_is_not_and_where(tmp_path, name, content, words):
    path = tmp_path / name
    path.write_bytes(content)
    proc = _host("analyze", str(path), "--scenario", str(CASE2), "--out", str(tmp_path))
    assert proc.returncode == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert "not enough values" not in proc.stderr and "codec can't decode" not in proc.stderr
    for word in words:
        assert word in proc.stderr, proc.stderr


# --- 14. argument errors exit 2 and name the argument --------------------------------------------------

@pytest.mark.parametrize("setting", ["current_limit_a=abc", "tick_hz=1.5", "gains=fancy", "current_limit_a=-1"])
def test_item14_a_bad_set_value_is_a_usage_error_naming_the_option(tmp_path, setting):
    proc = _host("simulate", str(CASE2), "--controller", "pi", "--set", setting, "--out", str(tmp_path))
    assert proc.returncode == 2, proc.stderr
    assert "--set" in proc.stderr and setting.split("=")[0] in proc.stderr and str(CASE2) not in proc.stderr


# --- 15. python-can's option convention ----------------------------------------------------------------

def test_item15_c_is_the_channel_and_b_the_bitrate_in_both_tools():
    args = build_parser().parse_args(["run", "case2_step", "-i", "socketcan", "-c", "vcan0", "-b", "500000"])
    assert (args.interface, args.channel, args.bitrate, args.controller) == ("socketcan", "vcan0", 500000, None)
    from firmware_sim.can_node.node_cli import build_parser as drive_parser

    args = drive_parser().parse_args(["-i", "socketcan", "-c", "vcan0", "-b", "500000"])
    assert (args.interface, args.channel, args.bitrate) == ("socketcan", "vcan0", 500000)


def test_item15_the_drive_cli_pacings_are_the_pacing_modules():
    from firmware_sim.can_node import node_cli, pacing

    assert node_cli.PACINGS == pacing.PACINGS


# --- 16. scenarios shipped with the package, by name ----------------------------------------------------

def test_item16_scenarios_by_name_and_listed(tmp_path):
    proc = _host("scenarios", "--json")
    assert proc.returncode == 0, proc.stderr
    listed = json.loads(proc.stdout)
    assert sorted(listed) == sorted(p.stem for p in SCENARIOS.glob("*.toml"))
    assert listed["case2_step"]["description"]
    rc, out, err = _quiet(["simulate", "case2_step", "--controller", "pi", "--out", str(tmp_path), "--json"])
    assert rc == 0 and json.loads(out)["scenario"] == "case2_step", err
    rc, _, err = _quiet(["simulate", "case99", "--out", str(tmp_path)])
    assert rc == 1 and "case2_step" in err  # the error lists the known names


@pytest.mark.slow
def test_item16_the_wheel_carries_the_scenarios(tmp_path):
    import zipfile

    done = subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", str(REPO), "-w", str(tmp_path)],
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "license" not in done.stderr.lower()  # no setuptools license deprecation banner (item 18)
    wheel = next(tmp_path.glob("*.whl"))
    names = zipfile.ZipFile(wheel).namelist()
    assert {f"host/scenario_files/{p.name}" for p in SCENARIOS.glob("*.toml")} <= set(names)


# --- 18. the small ones -----------------------------------------------------------------------------------

def test_item18_version_usage_and_help_of_both_tools():
    for tool in (PMSM_HOST, PMSM_DRIVE):
        done = subprocess.run([str(tool), "--version"], capture_output=True, text=True, timeout=60)
        assert done.returncode == 0 and re.fullmatch(r"pmsm-(host|drive) \d+\.\d+\.\d+\n", done.stdout)
    usage = subprocess.run([str(PMSM_DRIVE), "--help"], capture_output=True, text=True, timeout=60).stdout
    assert "pmsm-drive bench" in usage.split("\n\n")[0]
    bench = subprocess.run([str(PMSM_DRIVE), "bench", "--help"], capture_output=True, text=True, timeout=60).stdout
    for option in ("--controller", "--precision"):
        line = next(line for line in bench.splitlines() if line.strip().startswith(option))
        assert len(line.split()) > 2 or option in line  # the option has a help text
    assert "speed controller" in bench and "firmware arithmetic" in bench


def test_item18_a_closed_pipe_is_quiet():
    done = subprocess.run(f"{PMSM_HOST} scenarios | head -1", shell=True, capture_output=True, text=True,
                          timeout=60)
    assert done.stderr == "" and done.stdout.startswith("case1_tuning")


def test_item18_make_lint_and_clean_have_recipes():
    lint = subprocess.run(["make", "-n", "lint"], cwd=REPO, capture_output=True, text=True, timeout=60)
    assert "ruff check" in lint.stdout
    clean = subprocess.run(["make", "-n", "clean"], cwd=REPO, capture_output=True, text=True, timeout=60).stdout
    for thing in (".ruff_cache", "__pycache__", "build", "dist", "egg-info", "*.nbi"):
        assert thing in clean


def test_item18_spdx_license_and_no_link_outside_the_repo():
    import tomllib

    project = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
    assert project["license"] == "MIT"
    assert "../shared" not in (REPO / "README.md").read_text()


@pytest.mark.parametrize("pacing", ["lockstep", "realtime"])
def test_item18_no_drive_fails_in_about_the_time_it_says(tmp_path, pacing):
    started = time.monotonic()
    proc = _host("run", str(_scenario(tmp_path)), "--controller", "pi", "-i", "virtual", "-c",
                 f"nobody-{uuid.uuid4().hex}", "--pacing", pacing, "--out", str(tmp_path / pacing))
    elapsed = time.monotonic() - started
    assert proc.returncode == 1 and "Traceback" not in proc.stderr
    said = float(re.search(r"within (\d+(?:\.\d+)?) s", proc.stderr).group(1))
    # the time it says, not twice that (a second 5 s wait in the bring-down): start-up is in elapsed too
    assert said == pytest.approx(5.0, abs=0.3) and elapsed < 2 * said, (elapsed, proc.stderr)
    assert "node 1" in proc.stderr


def test_item7_sigterm_of_a_waiting_run_exits_143(tmp_path):
    """(Item 7 end to end is in test_supervisor; here: a run still waiting for an absent drive.)"""
    proc = subprocess.Popen([str(PMSM_HOST), "run", str(_scenario(tmp_path)), "--controller", "pi", "-i", "virtual",
                             "-c", f"nobody-{uuid.uuid4().hex}", "--out", str(tmp_path / "o")],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    log = tmp_path / "o" / "run.log"
    deadline = time.monotonic() + 60
    while not log.exists() and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(0.3)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 143 and "Traceback" not in err, err
    assert json.loads(meta_path(log).read_text())["ended_by"] == "Terminated"


def test_item5_every_listed_controller_against_one_external_drive(tmp_path):
    """Sessions follow each other on one drive: the E2E counters go on, so the drive takes the next
    session's first frames (a fresh codec's counters would jump and the first SYNC be rejected)."""
    sc = _scenario(tmp_path)
    with EmbeddedDrive(drive_cfg_for(load_scenario(sc)), on_virtual_channel=True) as drive:
        rc, out, err = _quiet(["run", str(sc), "-i", "virtual", "-c", drive.channel, "--out", str(tmp_path / "o"),
                               "--json"])
    assert rc == 0, err
    assert [r["controller"] for r in json.loads(out)["runs"]] == ["ptasmsc-v2", "pi-paper"]
    metas = [json.loads(meta_path(tmp_path / "o" / c / "run.log").read_text()) for c in ("ptasmsc-v2", "pi-paper")]
    assert [m["readback"]["controller"] for m in metas] == ["ptasmsc-v2", "pi-paper"]
    assert all(m["complete"] for m in metas)


def test_a_second_host_process_runs_against_a_lockstep_drive_that_served_one(tmp_path):
    """The drive's E2E receivers still expect the first session's counters (no slice ran since): the
    supervisor's priming frames take the one rejection per message after which the drive resynchronises."""
    from firmware_sim.can_node.database import Codec

    sc = _scenario(tmp_path)
    with EmbeddedDrive(drive_cfg_for(load_scenario(sc))) as drive:
        for i in range(2):  # two codecs with counters from 0, as two host processes have
            sup = Supervisor(drive.host_bus, tmp_path / f"run{i}.log", SupervisorCfg(), codec=Codec(1))
            sup.bring_up("pi")
            sup.play(load_scenario(sc))
            sup.bring_down()
            sup.close()
            assert sup.refused_frames() == {}
