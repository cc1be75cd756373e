"""The host supervisor over CAN against the offline simulator, its log, and Ctrl-C.

Lockstep equivalence: the drive over the bus (EmbeddedDrive + Supervisor, python-can virtual bus) runs
the same firmware and plant on the same per-tick inputs as ``simulate``, so the CAN series must be
``simulate``'s series sampled at the slice ends, up to the CAN scaling. The CAN series is the 1 kHz
telemetry: ``omega`` is BenchStatus.TrueSpeed (0.001 rad/s), ``i_q`` is TelemetryCurrent.Iq (0.01 A), the
firmware's ADC measurement (12 bit over ±60 A: LSB 0.0293 A). It is compared with ``simulate``'s series
decimated to t = k·1 ms, k >= 1, both evaluated by host.analysis.evaluate.evaluate. The tolerances follow
from those resolutions (see ``_tolerances``).
"""

from __future__ import annotations

import itertools
import json
import math
import re
import signal
import subprocess
import time
from pathlib import Path

import can
import numpy as np
import pytest

from firmware_sim.can_node.cia402 import Controlword, State
from firmware_sim.can_node.database import Codec
from host.analysis.canlog import analyze_log
from host.analysis.evaluate import evaluate
from host.cli.main import main as host_main
from host.embedded import EmbeddedDrive
from host.scenario import load_scenario
from host.simulate import drive_cfg_for, simulate
from host.supervisor import Supervisor, SupervisorCfg, meta_path

REPO = Path(__file__).resolve().parents[1]
SCENARIOS = REPO / "scenarios"
PMSM_HOST = REPO / ".venv" / "bin" / "pmsm-host"

EPOCH = 1_700_000_000.0
"""Log time of drive time 0 in these runs, pinned so that every stamp is a whole µs (see the t0 test)."""

QW = 0.0005
"""Largest error of a logged speed: half the 0.001 rad/s LSB (cantools rounds to the nearest step)."""
ADC_LSB = 2 * 60.0 / 2**12
QI = ADC_LSB + 0.005
"""Largest error of a logged i_q against the true current: the phase ADC rounds each phase by at most
LSB/2, which Clarke/Park turn into at most LSB on i_q (|(e, (e + 2e)/√3)| = 2e), plus half the 0.01 A
telemetry step."""

CASES = [("case2_step", "ptasmsc-v2"), ("case2_step", "pi-paper"), ("case4_load_step", "ptasmsc-v2")]


class Recorder:
    """Wraps a bus's send to keep every frame that went out through it."""

    def __init__(self, bus: can.BusABC) -> None:
        self.frames: list[can.Message] = []
        self._send = bus.send

        def send(msg: can.Message, timeout: float | None = None) -> None:
            self._send(msg, timeout)
            self.frames.append(msg)

        bus.send = send  # type: ignore[method-assign]


def run_over_can(scenario: str, controller: str, log_path: Path, epoch: float = EPOCH) -> dict:
    """bring_up, play, bring_down over the embedded drive; returns what the test needs."""
    sc = load_scenario(SCENARIOS / f"{scenario}.toml")
    emb = EmbeddedDrive(drive_cfg_for(sc), controller=controller)
    node_tx = Recorder(emb.node.bus)
    host_tx = Recorder(emb.host_bus)
    with emb:
        sup = Supervisor(emb.host_bus, log_path, SupervisorCfg(pacing="lockstep", node_id=1))
        sup.epoch = epoch
        try:
            sup.bring_up(controller)
            t0 = sup.play(sc)
        finally:
            sup.bring_down()
            sup.close()
            sup.write_meta(sc, controller, t0, complete=True)
    return {"sc": sc, "t0": t0, "sup": sup, "node_tx": node_tx.frames, "host_tx": host_tx.frames,
            "log": log_path, "final_state": emb.node.state, "final_fault": emb.node.fault_code}


@pytest.fixture(scope="module")
def can_runs(tmp_path_factory) -> dict:
    root = tmp_path_factory.mktemp("can_runs")
    return {(s, c): run_over_can(s, c, root / f"{s}-{c}" / "run.log") for s, c in CASES}


@pytest.fixture(scope="module")
def sim_runs() -> dict:
    return {(s, c): simulate(load_scenario(SCENARIOS / f"{s}.toml"), c) for s, c in CASES}


def decimate(series: dict, tick_hz: int = 10_000, slice_ticks: int = 10) -> dict:
    """The simulator's per-tick series at t = k·1 ms, k >= 1 (the slice ends the telemetry samples)."""
    idx = np.arange(slice_ticks, len(series["t"]), slice_ticks)
    return {k: np.asarray(v)[idx] for k, v in series.items()}


def _tolerances(sc, dec: dict, metrics: dict) -> dict[str, float]:
    """Largest difference each metric may show from the resolutions alone (CAN vs decimated simulate)."""
    t, w = dec["t"], dec["omega"]
    slope = np.abs(np.gradient(w, t))

    def crossing_tol(at: float | None) -> float:
        # a crossing time interpolated between samples moves by QW / |dω/dt| when ω moves by QW; where
        # the speed only grazes a band edge it can move to the neighbouring sample, so at most 1 ms
        if at is None:
            return 0.0
        k = int(np.clip(np.searchsorted(t, at), 1, len(t) - 1))
        s = max(slope[k - 1], slope[k], 1e-9)
        return min(1e-3, 2 * QW / s) + 1e-9

    tol: dict[str, float] = {}
    for win in sc.windows:
        length = win.t_end_s - win.t_start_s
        ev = win.event_t_s or 0.0
        ref = float(np.interp(win.t_end_s, t, dec["omega_ref"]))
        for key in win.metrics:
            tol[key] = {
                "overshoot_pct": 100 * QW / abs(ref) + 1e-9,
                "rise_time_s": 1e-6,  # both crossings on a current-limited slope > 1e3 rad/s²: QW/slope < 0.5 µs
                "settling_time_s": crossing_tol(None if metrics.get(key) is None else ev + metrics[key]),
                "recovery_time_s": crossing_tol(None if metrics.get(key) is None else ev + metrics[key]),
                "speed_drop_rad_s": QW + 1e-9,
                "speed_drop_pct": 100 * QW / abs(ref) + 1e-9,
                "iq_peak_a": QI,
                "iq_ripple_pp_a": 2 * QI,
                "speed_ripple_pp_rad_s": 2 * QW + 1e-9,
                "tracking_std_rad_s": QW,  # |std(x + e) - std(x)| <= std(e) <= max |e|
                "iae": QW * length + 1e-9,  # ∫|e| moves by at most QW over the window
            }[key]
    return tol


@pytest.mark.parametrize(("scenario", "controller"), CASES)
def test_lockstep_run_over_can_gives_the_offline_metrics(can_runs, sim_runs, scenario, controller):
    run, sim = can_runs[(scenario, controller)], sim_runs[(scenario, controller)]
    sc = run["sc"]
    can_result = analyze_log(run["log"], sc, 1, run["t0"])
    assert can_result.metrics == evaluate(sc, can_result.series)
    dec = decimate(sim.series)  # k = 1 .. n-1: simulate's series ends one tick before duration_s
    # compare on the common samples t = k·1 ms, 1 <= k <= n-1
    t = can_result.series["t"]
    keep = (t > 1e-9) & (t <= dec["t"][-1] + 1e-9)
    series = {k: v[keep] for k, v in can_result.series.items()}
    assert series["t"] == pytest.approx(dec["t"], abs=1e-9)
    # the same trajectory as the simulator, sample by sample, up to the speed resolution
    assert np.max(np.abs(series["omega"] - dec["omega"])) <= QW + 1e-6
    assert np.array_equal(series["omega_ref"], dec["omega_ref"])
    expected = evaluate(sc, dec)
    got_all = evaluate(sc, series)
    tol = _tolerances(sc, dec, expected)
    deltas = {}
    for key, want in expected.items():
        got = got_all[key]
        if want is None:
            assert got is None, key
            continue
        deltas[key] = got - want
        assert got == pytest.approx(want, abs=tol[key]), f"{key}: CAN {got} vs simulate {want} (tol {tol[key]:.3g})"
    print(f"{scenario} {controller} deltas (CAN - simulate decimated): "
          + ", ".join(f"{k}={v:+.3g} (tol {tol[k]:.2g})" for k, v in deltas.items()))


@pytest.mark.parametrize(("scenario", "controller"), CASES)
def test_the_can_series_is_every_slice_end_of_the_scenario(can_runs, scenario, controller):
    """Scenario slices 0..n-1 end at t = 1..n ms; the analysis must keep exactly these telemetry samples."""
    run = can_runs[(scenario, controller)]
    series = analyze_log(run["log"], run["sc"], 1, run["t0"]).series
    n = int(round(run["sc"].duration_s / 0.001))
    assert series["t"][0] == pytest.approx(0.001) and series["t"][-1] == pytest.approx(n * 0.001), \
        f"series from {series['t'][0]} to {series['t'][-1]} s, {len(series['t'])} samples"
    assert series["t"] == pytest.approx(np.arange(1, n + 1) * 1e-3, abs=1e-9)


def test_the_log_holds_every_frame_of_both_directions(can_runs):
    run = can_runs[("case2_step", "ptasmsc-v2")]
    logged = list(can.LogReader(str(run["log"])))
    assert len(logged) == run["sup"].frames_logged
    host = [m for m in logged if not m.is_rx]
    drive = [m for m in logged if m.is_rx]

    def key(m: can.Message) -> tuple:
        return m.arbitration_id, bytes(m.data), m.dlc, m.is_extended_id, m.is_remote_frame

    # every frame the supervisor sent is logged once, in order, marked T
    assert [key(m) for m in host] == [key(m) for m in run["host_tx"]]
    # every frame the drive sent up to its last SYNC answer is logged once, in order, marked R; after it
    # only the node's exit heartbeat can follow (sent when the embedded drive stops)
    codec = Codec(1)
    names = [codec.decode(m, e2e=False).name for m in run["node_tx"]]
    last_done = len(names) - 1 - names[::-1].index("BenchSyncDone")
    assert [key(m) for m in drive] == [key(m) for m in run["node_tx"][:last_done + 1]]
    assert set(names[last_done + 1:]) <= {"Heartbeat"}  # the idle and exit heartbeats of the node
    # time stamps are drive time: the host's SYNC frames are as far apart as the ticks the earlier one ran
    syncs = [codec.decode(m, e2e=False) for m in host if codec.decode(m, e2e=False).name == "BenchSync"]
    stamps = np.array([m.timestamp for m in host if codec.decode(m, e2e=False).name == "BenchSync"])
    ticks = np.array([d.signals["Ticks"] for d in syncs])
    assert np.diff(stamps) == pytest.approx(ticks[:-1] / 10_000, abs=2e-6)
    assert set(ticks) <= {10 * k for k in range(1, 51)}  # whole 1 ms slices, at most 50 per SYNC


def test_the_log_time_stamps_give_the_dbc_cycle_times(can_runs):
    run = can_runs[("case2_step", "ptasmsc-v2")]
    codec = Codec(1)
    stamps: dict[str, list[float]] = {}
    for m in can.LogReader(str(run["log"])):
        if m.is_rx:
            d = codec.decode(m, e2e=False)
            stamps.setdefault(d.name, []).append(m.timestamp)
    for name in ("TelemetrySpeed", "TelemetryCurrent", "BenchStatus", "TelemetryVoltage", "TelemetryTime",
                 "McuStatus"):
        cycle = codec.message(name).cycle_time * 1e-3
        assert np.median(np.diff(stamps[name])) == pytest.approx(cycle, abs=2e-6), name
        assert np.max(np.abs(np.diff(stamps[name]) - cycle)) <= 2e-6, name


def test_a_run_ends_with_the_drive_stopped_by_quick_stop_not_by_a_fault(can_runs):
    """bring_down's quick stop must end in switch on disabled without tripping the command watchdog."""
    run = can_runs[("case2_step", "ptasmsc-v2")]
    codec = Codec(1)
    decoded = [(m, codec.decode(m, e2e=False)) for m in can.LogReader(str(run["log"]))]
    emergencies = [d.signals for m, d in decoded if d.name == "Emergency"]
    assert emergencies == [], f"the drive reported faults during the run: {emergencies}"
    states = [State(int(d.signals["State"])) for m, d in decoded if d.name == "Heartbeat"]
    i_qs = max(i for i, (m, d) in enumerate(decoded) if d.name == "Command"
               and d.signals["Controlword"] == Controlword.QUICK_STOP)
    after = [State(int(d.signals["State"])) for m, d in decoded[i_qs:] if d.name == "Heartbeat"]
    assert State.SWITCH_ON_DISABLED in after and State.FAULT not in after, after
    assert states[-1] == State.SWITCH_ON_DISABLED
    assert run["final_state"] == State.SWITCH_ON_DISABLED and run["final_fault"] == 0


def test_the_command_stream_keeps_its_cycle_through_bring_down(can_runs):
    """drive.dbc: Command "on change, at least every 50 ms" — while the quick stop runs down too."""
    run = can_runs[("case2_step", "ptasmsc-v2")]
    codec = Codec(1)
    stamps = [m.timestamp for m in can.LogReader(str(run["log"]))
              if not m.is_rx and codec.decode(m, e2e=False).name == "Command"]
    period = codec.message("Command").cycle_time * 1e-3
    assert len(stamps) > 10 and np.max(np.diff(stamps)) <= period + 1e-6, np.max(np.diff(stamps))


@pytest.mark.parametrize("shift", [2e-7, 6e-7])
def test_analysis_does_not_depend_on_the_sub_microsecond_part_of_the_log_epoch(can_runs, tmp_path, shift):
    """The same run stamped a fraction of a µs later (as a run whose epoch is not a whole µs would be)
    gives the same samples and metrics.

    candump logs keep 6 decimals, the meta file keeps t0 at full precision: the first telemetry sample
    (at t0 itself, before the scenario's first slice) must not slip into the series and the last one (at
    t0 + duration) must not drop out. (Half a µs is left out: there the candump writer's own rounding
    jitters the stamps by 1 µs; the next test checks that the supervisor's stamps never are.)
    """
    run = can_runs[("case2_step", "ptasmsc-v2")]
    shifted = tmp_path / "shifted.log"
    writer = can.Logger(str(shifted), channel="virtual0")
    for m in can.LogReader(str(run["log"])):
        m.timestamp += shift
        writer.on_message_received(m)
    writer.stop()
    base = analyze_log(run["log"], run["sc"], 1, run["t0"])
    moved = analyze_log(shifted, run["sc"], 1, run["t0"] + shift)
    n = int(round(run["sc"].duration_s / 0.001))
    assert len(moved.series["t"]) == len(base.series["t"]) == n
    assert np.array_equal(moved.series["t"], base.series["t"])
    for key in ("omega", "i_q", "omega_ref"):
        assert np.array_equal(moved.series[key], base.series[key]), key
    for key, value in base.metrics.items():
        assert moved.metrics[key] == pytest.approx(value, abs=1e-9), key


def _deterministic(frames) -> list[tuple]:
    """(id, data, direction) of the frames a lockstep run repeats exactly: all but McuStatus (wall-clock
    load figures) and Heartbeat (the node also beats when the host is idle for 0.1 s of wall time)."""
    codec = Codec(1)
    out = []
    for m in frames:
        name = codec.decode(m, e2e=False).name
        if name not in ("McuStatus", "Heartbeat"):
            out.append((m.arbitration_id, bytes(m.data), m.is_rx))
    return out


@pytest.mark.parametrize("suffix", [".asc", ".blf"])
def test_asc_and_blf_logs_work_and_analyze_gives_the_same_metrics(can_runs, tmp_path, capsys, suffix):
    """The same lockstep run logged as .asc / .blf: same frames, and ``pmsm-host analyze`` (reading t0
    from the meta file, as a user would) gives the metrics of the candump log."""
    reference = can_runs[("case2_step", "ptasmsc-v2")]
    run = run_over_can("case2_step", "ptasmsc-v2", tmp_path / f"run{suffix}")
    frames = list(can.LogReader(str(run["log"])))
    assert len(frames) == run["sup"].frames_logged
    assert _deterministic(frames) == _deterministic(can.LogReader(str(reference["log"])))
    assert host_main(["analyze", str(reference["log"]), "--json", "--out", str(tmp_path / "ref")]) == 0
    want = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    rc = host_main(["analyze", str(run["log"]), "--json", "--out", str(tmp_path / "out")])
    out, err = capsys.readouterr()
    assert rc == 0, err
    got = json.loads(out.strip().splitlines()[-1])
    assert got["metrics"] == pytest.approx(want["metrics"], abs=1e-9)
    # the run command itself with --log run<suffix>: it analyses its own log at the end
    cli_log = tmp_path / "cli" / f"run{suffix}"
    rc = host_main(["run", str(SCENARIOS / "case2_step.toml"), "--controller", "ptasmsc-v2",
                   "--out", str(tmp_path / "cli"), "--log", str(cli_log),
                    "--json"])
    out, err = capsys.readouterr()
    assert rc == 0, err
    ran = json.loads(out.strip().splitlines()[-1])["metrics"]
    # its epoch is the wall clock, yet the lockstep stamps are whole slices apart (to the µs) ...
    codec = Codec(1)
    stamps = np.array([m.timestamp for m in can.LogReader(str(cli_log))
                       if m.arbitration_id == codec.frame_id("TelemetrySpeed")])
    steps = np.round(np.diff(stamps), 6)
    assert np.all(steps == 0.001), sorted(set(steps.tolist()))
    # ... so it reports the metrics of the pinned-epoch run
    assert ran == pytest.approx(want["metrics"], abs=1e-9)


# --- Ctrl-C ----------------------------------------------------------------------------------------
LONG_SCENARIO = """\
name = "long_run"
description = "300 s at 100 rad/s: long enough to be interrupted (the embedded lockstep run plays ~30 drive-s/s)"
duration_s = 300.0
controllers = ["ptasmsc-v2"]

[[speed]]
t_s = 0.0
target_rad_s = 100.0

[[windows]]
name = "steady"
event = "steady"
t_start_s = 1.0
t_end_s = 300.0
metrics = ["tracking_std_rad_s"]
"""

_CANDUMP_LINE = re.compile(r"^\((\d+\.\d{6})\) virtual0 ([0-9A-F]{3}|[0-9A-F]{8})#([0-9A-F]{16}) [RT]$")


@pytest.mark.parametrize(("signum", "status", "said"), [(signal.SIGINT, 130, "interrupted"),
                                                      (signal.SIGTERM, 143, "SIGTERM"),
                                                      (signal.SIGHUP, 129, "SIGHUP")])
def test_a_signal_brings_the_drive_down_and_leaves_a_complete_analysable_log(tmp_path, signum, status, said):
    """Issue 9 items 7 and 8: SIGTERM and SIGHUP as SIGINT; the interrupted run's log and meta stay usable."""
    toml = tmp_path / "long.toml"
    toml.write_text(LONG_SCENARIO, encoding="utf-8")
    load_scenario(toml)  # the scenario itself is valid
    out = tmp_path / "out"
    log = out / "run.log"
    proc = subprocess.Popen([str(PMSM_HOST), "run", str(toml), "--controller", "ptasmsc-v2", "--out", str(out)],
                            cwd=tmp_path,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 30
        while not (log.exists() and log.stat().st_size > 0) and time.monotonic() < deadline:
            assert proc.poll() is None, proc.communicate()
            time.sleep(0.05)
        time.sleep(1.0)
        assert proc.poll() is None, "the 300 s run ended by itself"
        proc.send_signal(signum)
        _, stderr = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == status, stderr
    assert "Traceback" not in stderr
    assert said in stderr
    # the log is complete: every line is a whole candump line and python-can reads them all
    text = log.read_text(encoding="ascii")
    assert text.endswith("\n")
    lines = text.splitlines()
    assert lines and all(_CANDUMP_LINE.match(line) for line in lines)
    frames = list(can.LogReader(str(log)))
    assert len(frames) == len(lines) > 1000  # about a second of lockstep traffic
    # the last commands are the bring-down: quick stop, then disable voltage
    codec = Codec(1)
    named = [(m, codec.decode(m, e2e=False)) for m in frames]
    commands = [int(d.signals["Controlword"]) for m, d in named if not m.is_rx and d.name == "Command"]
    assert commands[-2:] == [int(Controlword.QUICK_STOP), int(Controlword.DISABLE_VOLTAGE)]
    last_dv = max(i for i, (m, d) in enumerate(named) if d.name == "Command")
    assert {d.name for m, d in named[last_dv + 1:] if not m.is_rx} <= {"BenchSync"}
    # the meta file says the run is incomplete
    meta = json.loads(meta_path(log).read_text(encoding="utf-8"))
    assert meta["complete"] is False and meta["t0"] is not None  # playback had started
    # frames are stamped slice by slice from the drive's clock: telemetry stamps strictly increase
    speed_stamps = [m.timestamp for m, d in named if d is not None and d.name == "TelemetrySpeed"]
    assert all(b > a for a, b in itertools.pairwise(speed_stamps))
    # and analyze reads what the log covers (the window past the interrupt is reported, not a crash)
    done = subprocess.run([str(PMSM_HOST), "analyze", str(log), "--json", "--out", str(tmp_path / "an")],
                          capture_output=True, text=True, timeout=120)
    assert "Traceback" not in done.stderr
    assert "not strictly increasing" not in done.stderr
    assert done.returncode == 1 and "does not cover" in done.stderr, done.stderr
    analysed = json.loads(done.stdout)
    assert analysed["coverage"]["samples"] > 500 and analysed["coverage"]["windows_not_covered"] == ["steady"]
    assert meta["frames"] == len(frames)
    assert math.isclose(meta["duration_s"], 300.0)
