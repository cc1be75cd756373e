"""evaluate(): scenario windows over a synthetic time series with known metric values."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from host.analysis import evaluate as evaluate_from_package
from host.analysis.evaluate import evaluate
from host.analysis.metrics import METRIC_KEYS
from host.errors import HostError, TimeSeriesError
from host.scenario import Scenario, load_scenario, load_torque, speed_reference

TAU = 0.01  # s
LAG_DEG = 10.0
SCENARIO = """\
duration_s = 1.2

[[speed]]
t_s = 0.0
target_rad_s = 200.0

[[load.steps]]
t_s = 0.3
torque_nm = 5.0

[load.sine]
t_s = 0.6
offset_nm = 3.0
amplitude_nm = 2.0
freq_hz = 5.0

[cogging]
harmonics = [{ order = 6, amplitude_nm = 0.1 }]

[[windows]]
name = "startup"
event = "speed_step"
event_t_s = 0.0
t_start_s = 0.0
t_end_s = 0.3
metrics = ["overshoot_pct", "rise_time_s", "settling_time_s", "iq_peak_a", "iae"]

[[windows]]
name = "load"
event = "load_step"
event_t_s = 0.3
t_start_s = 0.3
t_end_s = 0.6
metrics = ["speed_drop_rad_s", "speed_drop_pct", "recovery_time_s"]

[[windows]]
name = "cog"
event = "cogging"
t_start_s = 0.2
t_end_s = 0.3
metrics = ["torque_ripple_pct"]

[[windows]]
name = "sine"
event = "sine_load"
t_start_s = 0.6
t_end_s = 1.2
metrics = ["phase_lag_deg", "iq_thd_pct", "speed_ripple_pp_rad_s"]
"""


@pytest.fixture
def scenario(tmp_path: Path) -> Scenario:
    p = tmp_path / "synthetic.toml"
    p.write_text(SCENARIO, encoding="utf-8")
    return load_scenario(p)


def synthetic_series(sc: Scenario, fs: float) -> dict[str, np.ndarray]:
    """First-order start-up, a 4 rad/s drop at the load step, a lagging torque under the sine load."""
    t = np.arange(round(sc.duration_s * fs) + 1) / fs
    ref, _ = speed_reference(sc, t)
    omega = 200.0 * (1 - np.exp(-t / TAU))
    omega = np.where(t >= 0.3, 200.0 - 4.0 * np.exp(-(t - 0.3) / TAU), omega)
    w = 2 * np.pi * 5.0 * t
    sine = t >= 0.6
    omega = np.where(sine, 200.0 + 0.05 * np.sin(w), omega)
    i_q = np.where(t < 0.3, 30.0 * np.exp(-t / TAU), 6.0)
    i_q = np.where(sine, 5.0 + 4.0 * np.sin(w) + 0.4 * np.sin(3 * w), i_q)
    T_e = np.where(t < 0.6, 2.0 + 0.1 * np.sin(2 * np.pi * 764.0 * t), 0.0)
    T_e = np.where(sine, 3.0 + 1.8 * np.sin(w - math.radians(LAG_DEG)), T_e)
    zeros = np.zeros_like(t)
    return {"t": t, "omega_ref": ref, "omega": omega, "i_d": zeros, "i_q": i_q, "i_q_ref": i_q,
            "v_d": zeros, "v_q": zeros, "T_e": T_e, "T_L": load_torque(sc, t)}


@pytest.mark.parametrize(("fs", "tol"), [(10_000.0, 1e-5), (1_000.0, 2e-4)])
def test_evaluate_synthetic(scenario: Scenario, fs: float, tol: float) -> None:
    res = evaluate(scenario, synthetic_series(scenario, fs))
    assert tuple(res) == METRIC_KEYS
    # not asked for by any window
    assert res["iq_ripple_pp_a"] is None and res["tracking_std_rad_s"] is None
    for key, value in res.items():
        assert value is None or type(value) is float, key
    json.dumps(res, allow_nan=False)

    assert res["overshoot_pct"] == 0.0
    assert res["rise_time_s"] == pytest.approx(TAU * math.log(9), abs=tol)
    assert res["settling_time_s"] == pytest.approx(TAU * math.log(50), abs=tol)
    assert res["iq_peak_a"] == pytest.approx(30.0)
    # 200 τ, plus the trapezoid error and the half sample of the 4 rad/s drop at t = 0.3 s
    assert res["iae"] == pytest.approx(200.0 * TAU, rel=2e-3)
    assert res["speed_drop_rad_s"] == pytest.approx(4.0)
    assert res["speed_drop_pct"] == pytest.approx(2.0)
    assert res["recovery_time_s"] == pytest.approx(TAU * math.log(4.0), abs=tol)  # band ±1 rad/s
    assert res["torque_ripple_pct"] == pytest.approx(10.0, rel=2e-2)
    assert res["phase_lag_deg"] == pytest.approx(LAG_DEG, abs=1e-6)
    assert res["iq_thd_pct"] == pytest.approx(10.0, rel=1e-6)
    assert res["speed_ripple_pp_rad_s"] == pytest.approx(0.1, rel=1e-3)


@pytest.mark.parametrize("first", ["host.scenario", "host.analysis", "host.analysis.evaluate"])
def test_package_exports_evaluate_whatever_is_imported_first(first: str) -> None:
    assert evaluate_from_package is evaluate
    code = (f"import {first}\nfrom host.analysis import evaluate\n"
            "import host.scenario, host.analysis.evaluate\nassert callable(evaluate), evaluate\n"
            "assert host.analysis.evaluate is evaluate\n")
    done = subprocess.run([sys.executable, "-c", code], cwd=Path(__file__).resolve().parents[1],
                          capture_output=True, text=True, check=False)
    assert done.returncode == 0, done.stderr


def test_missing_load_series_falls_back_to_scenario(scenario: Scenario) -> None:
    ts = synthetic_series(scenario, 10_000.0)
    del ts["T_L"]
    assert evaluate(scenario, ts)["phase_lag_deg"] == pytest.approx(LAG_DEG, abs=1e-6)


def test_missing_signal_is_a_host_error(scenario: Scenario) -> None:
    ts = synthetic_series(scenario, 10_000.0)
    del ts["T_e"]
    with pytest.raises(TimeSeriesError, match="'T_e'") as info:
        evaluate(scenario, ts)
    assert isinstance(info.value, HostError)


def test_length_mismatch_and_bad_time_axis(scenario: Scenario) -> None:
    ts = synthetic_series(scenario, 1_000.0)
    with pytest.raises(TimeSeriesError, match="samples"):
        evaluate(scenario, {**ts, "omega": ts["omega"][:-1]})
    with pytest.raises(TimeSeriesError, match="increasing"):
        evaluate(scenario, {**ts, "t": ts["t"][::-1]})


def test_short_series_gives_none_not_nan(scenario: Scenario) -> None:
    ts = {k: v[:200] for k, v in synthetic_series(scenario, 1_000.0).items()}  # 0 to 0.2 s only
    res = evaluate(scenario, ts)
    assert tuple(res) == METRIC_KEYS
    # the load and sine windows have no samples; the start-up window is cut at 0.2 s
    assert res["speed_drop_rad_s"] is None and res["phase_lag_deg"] is None and res["iq_thd_pct"] is None
    assert res["rise_time_s"] == pytest.approx(TAU * math.log(9), abs=2e-4)
    json.dumps(res, allow_nan=False)


def test_shipped_scenario_with_perfect_tracking() -> None:
    sc = load_scenario(Path(__file__).resolve().parents[1] / "scenarios" / "case2_step.toml")
    t = np.arange(6001) / 10_000.0
    ref, _ = speed_reference(sc, t)
    omega = 200.0 * (1 - np.exp(-t / 0.02))
    ones = np.ones_like(t)
    ts = {"t": t, "omega_ref": ref, "omega": omega, "i_q": 2.0 * ones, "T_e": 1.6 * ones}
    res = evaluate(sc, ts)
    asked = {k for w in sc.windows for k in w.metrics}
    assert {k for k, v in res.items() if v is not None} == asked
    assert res["settling_time_s"] == pytest.approx(0.02 * math.log(50), abs=1e-5)
    assert res["iq_ripple_pp_a"] == 0.0


def test_step_metrics_use_the_events_target_even_if_the_window_reaches_the_next_step(tmp_path: Path) -> None:
    """A window from a 50 → 200 step to past the next step (→ 100) still judges against 200 rad/s."""
    path = tmp_path / "two_steps.toml"
    path.write_text(
        "duration_s = 0.4\n"
        "[[speed]]\nt_s = 0.0\ntarget_rad_s = 50.0\n"
        "[[speed]]\nt_s = 0.1\ntarget_rad_s = 200.0\n"
        "[[speed]]\nt_s = 0.3\ntarget_rad_s = 100.0\n"
        '[[windows]]\nname = "up"\nevent = "speed_step"\nevent_t_s = 0.1\nt_start_s = 0.1\nt_end_s = 0.3\n'
        'metrics = ["overshoot_pct", "settling_time_s"]\n')
    sc = load_scenario(path)
    t = np.arange(0, 0.4, 1e-4)
    ref, _ = speed_reference(sc, t)
    tau = 0.01
    omega = np.where(t < 0.1, 50.0, 200.0 - 150.0 * np.exp(-(t - 0.1) / tau))
    omega = np.where(t > 0.3 + 1e-6, 100.0, omega)  # the drive answers the next step after it
    zeros = np.zeros_like(t)
    ts = {"t": t, "omega_ref": ref, "omega": omega, "i_d": zeros, "i_q": zeros, "i_q_ref": zeros, "v_d": zeros,
          "v_q": zeros, "T_e": zeros, "T_L": zeros}
    got = evaluate(sc, ts)
    assert got["overshoot_pct"] == pytest.approx(0.0, abs=1e-9)
    assert got["settling_time_s"] == pytest.approx(tau * math.log(50), rel=0.01)
