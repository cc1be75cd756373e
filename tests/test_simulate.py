"""Offline simulation end to end: integration accuracy, precision, controllers compared, CLI."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from host.scenario import load_scenario
from host.simulate import simulate

ROOT = Path(__file__).resolve().parents[1]
CASE2 = ROOT / "scenarios" / "case2_step.toml"
KEYS = ("overshoot_pct", "rise_time_s", "settling_time_s", "iq_peak_a", "iae")


@pytest.fixture(scope="module")
def case2():
    return load_scenario(CASE2)


def test_halving_the_plant_step_changes_case2_metrics_by_less_than_1_percent(case2):
    """RK4 with 4 sub-steps per 100 µs tick is converged: 8 sub-steps change no metric by 1 %."""
    for controller in ("ptasmsc-v2", "pi-paper"):
        coarse = simulate(case2, controller, {"plant_substeps": 4}).metrics
        fine = simulate(case2, controller, {"plant_substeps": 8}).metrics
        for key in KEYS:
            assert fine[key] == pytest.approx(coarse[key], rel=0.01), (controller, key, coarse[key], fine[key])


def test_float32_and_float64_firmware_agree_on_case2_metrics(case2):
    for controller in ("ptasmsc-v2", "ptsmc", "pi-paper"):
        f32 = simulate(case2, controller, {"precision": "float32"}).metrics
        f64 = simulate(case2, controller, {"precision": "float64"}).metrics
        for key in KEYS:
            assert f32[key] == pytest.approx(f64[key], rel=2e-3, abs=1e-4), (controller, key, f32[key], f64[key])


def test_ptasmsc_v2_settles_faster_and_overshoots_less_than_pi_paper(case2):
    v2 = simulate(case2, "ptasmsc-v2").metrics
    pi = simulate(case2, "pi-paper").metrics
    assert v2["settling_time_s"] < pi["settling_time_s"]
    assert v2["overshoot_pct"] < pi["overshoot_pct"]


def test_every_controller_simulates_every_series_key(case2):
    for controller in ("pi-paper", "pi", "ptsmc", "ptasmsc-v1", "ptasmsc-v2"):
        result = simulate(case2, controller)
        n = int(round(case2.duration_s * result.cfg.tick_hz))
        assert all(len(v) == n for v in result.series.values())
        assert result.metrics["settling_time_s"] is not None


def _cli(*args, cwd=ROOT):
    return subprocess.run([sys.executable, "-m", "host.cli.main", *args], capture_output=True, text=True, cwd=cwd,
                          timeout=120)


def test_simulate_cli_writes_series_plot_and_json(tmp_path):
    proc = _cli("simulate", str(CASE2), "--controller", "ptsmc", "--out", str(tmp_path), "--json", "--csv")
    assert proc.returncode == 0, proc.stderr
    payload = json.loads(proc.stdout)
    assert payload["scenario"] == "case2_step" and payload["controller"] == "ptsmc"
    assert len(payload["metrics"]) == 14 and payload["metrics"]["settling_time_s"] > 0
    assert (tmp_path / "speed_iq.png").stat().st_size > 10_000
    keys = ["t", "omega_ref", "omega", "omega_meas", "i_d", "i_q", "i_q_ref", "v_d", "v_q", "T_e", "T_L", "T_L_hat"]
    header = (tmp_path / "timeseries.csv").read_text().splitlines()[0]
    assert header.split(",") == keys
    with np.load(tmp_path / "timeseries.npz") as data:  # the binary series: every tick, the same columns
        assert sorted(data.files) == sorted(keys) and data["t"].size == 6000
        csv_rows = np.loadtxt(tmp_path / "timeseries.csv", delimiter=",", skiprows=1)
        assert np.allclose(csv_rows[:, 2], data["omega"], rtol=1e-8)


def test_simulate_cli_drive_settings_override(tmp_path):
    fast = _cli("simulate", str(CASE2), "--controller", "ptasmsc-v2",
                "--json", "--out", str(tmp_path / "a"), "--set", "current_limit_a=35")
    slow = _cli("simulate", str(CASE2), "--controller", "ptasmsc-v2",
                "--json", "--out", str(tmp_path / "b"), "--set", "current_limit_a=15")
    t_fast = json.loads(fast.stdout)["metrics"]["rise_time_s"]
    t_slow = json.loads(slow.stdout)["metrics"]["rise_time_s"]
    assert t_slow > 2 * t_fast  # less current, proportionally slower acceleration


@pytest.mark.parametrize("args, fragment", [
    (("simulate", "scenarios/missing.toml"), "no such file"),
    (("simulate", str(CASE2), "--controller", "lqr"), "invalid choice: 'lqr'"),
    (("simulate", str(CASE2), "--set", "warp=9"), "unknown drive setting 'warp'"),
    (("simulate", str(CASE2), "--set", "tick_hz=0"), "tick_hz"),
])
def test_simulate_cli_errors_are_one_line_without_traceback(args, fragment):
    proc = _cli(*args)
    assert proc.returncode != 0
    assert fragment in proc.stderr
    assert "Traceback" not in proc.stderr


def test_malformed_scenario_is_reported_with_file_and_key(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('duration_s = 0.5\n[[speed]]\nt_s = 0.0\ntarget_rad_s = "fast"\n')
    proc = _cli("simulate", str(bad))
    assert proc.returncode == 1
    assert "bad.toml" in proc.stderr and "target_rad_s" in proc.stderr
    assert "Traceback" not in proc.stderr
    broken = tmp_path / "broken.toml"
    broken.write_text("duration_s = = 1\n")
    proc = _cli("simulate", str(broken))
    assert proc.returncode == 1 and "broken.toml" in proc.stderr and "Traceback" not in proc.stderr


def test_bench_reports_its_figures_as_json():
    proc = subprocess.run([sys.executable, "-m", "firmware_sim.cli", "bench", "--json", "--seconds", "0.2"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    figures = json.loads(proc.stdout)
    assert {"rtf", "ticks_per_s", "tick_us_p50", "tick_us_p99"} <= set(figures)
    assert figures["tick_us_p99"] >= figures["tick_us_p50"] > 0
    assert figures["ticks_per_s"] == pytest.approx(figures["rtf"] * 10_000, rel=1e-6)
