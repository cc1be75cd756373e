"""Regression per paper case: bounds that encode the physics, not snapshots of our numbers.

Each test runs the scenario offline (``host.simulate.simulate``) and checks what no controller on
this drive can beat (current-limited start-up, loop delay after a load step) and the comparisons the
paper's physics implies. The bounds come from ``host.report.bounds``, computed from DriveCfg and
MotorPars.
"""

from __future__ import annotations

import math
from functools import cache
from pathlib import Path

import numpy as np
import pytest

from firmware_sim.plant.motor import MotorPars
from host.analysis import metrics as m
from host.report import bounds as bd
from host.scenario import load_scenario, speed_reference
from host.simulate import SimResult, simulate

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"
ALL = ("pi-paper", "pi", "ptsmc", "ptasmsc-v1", "ptasmsc-v2")
SMCS = ("ptsmc", "ptasmsc-v1", "ptasmsc-v2")
MOTOR = MotorPars()


@cache
def run(case: str, controller: str) -> SimResult:
    return simulate(load_scenario(SCENARIOS / f"{case}.toml"), controller)


def _i_bound(r: SimResult) -> float:
    """Current for a lower time bound: the limit, or the measured peak if the current loop overshot it."""
    return max(r.cfg.current_limit_a, float(np.max(np.abs(r.series["i_q"]))))


def _settling(r: SimResult, t0: float, t1: float, w0: float, w1: float, band_pct: float = 2.0) -> float | None:
    t = r.series["t"]
    sel = (t >= t0 - 1e-12) & (t < t1 - 1e-12)
    return m.settling_time_s(t[sel], r.series["omega"][sel], y_initial=w0, y_final=w1, t_event=t0,
                             band_pct=band_pct)


# ------------------------------------------------------------------------------------ Case 2

@pytest.mark.parametrize("ctrl", ALL)
def test_case2_settling_not_faster_than_the_current_limit_allows(ctrl: str) -> None:
    r = run("case2_step", ctrl)
    band = 0.02 * 200.0
    t_min = bd.min_step_time(MOTOR, _i_bound(r), 0.0, 200.0 - band)
    assert r.metrics["settling_time_s"] is not None
    assert r.metrics["settling_time_s"] >= t_min
    # the textbook form J·Δω/(K_t I_max − Bω) (friction at the final speed) is only slightly longer
    assert bd.simple_step_time(MOTOR, r.cfg.current_limit_a, 0.0, 200.0) >= bd.min_step_time(
        MOTOR, r.cfg.current_limit_a, 0.0, 200.0)
    t_rise = bd.accel_time(MOTOR, MOTOR.K_t * _i_bound(r), 20.0, 180.0)
    assert r.metrics["rise_time_s"] >= t_rise


def test_case2_ptasmsc_v2_beats_the_paper_like_pi() -> None:
    v2, pi = run("case2_step", "ptasmsc-v2").metrics, run("case2_step", "pi-paper").metrics
    assert v2["overshoot_pct"] < pi["overshoot_pct"]
    assert v2["settling_time_s"] < pi["settling_time_s"]


def test_case2_paper_like_pi_has_the_papers_character() -> None:
    """The pi-paper preset stands for the paper's PI: ~19 % overshoot, ~0.13 s settling (Table 5)."""
    pi = run("case2_step", "pi-paper").metrics
    assert 15.0 <= pi["overshoot_pct"] <= 25.0
    assert 0.10 <= pi["settling_time_s"] <= 0.18


# ------------------------------------------------------------------------------------ Case 3

@pytest.mark.parametrize("ctrl", ALL)
def test_case3_reversal_reaches_minus_250_within_the_current_limit(ctrl: str) -> None:
    r = run("case3_reversal", ctrl)
    s, limit = r.series, r.cfg.current_limit_a
    after = s["t"] >= 0.4
    assert np.min(s["omega"][after]) <= -250.0 * 0.98
    settle = _settling(r, 0.4, 0.8 + 1e-9, 250.0, -250.0)
    assert settle is not None, "never settled at -250 rad/s"
    assert settle >= bd.min_step_time(MOTOR, _i_bound(r), 250.0, -250.0 + 0.02 * 500.0)
    assert np.max(np.abs(s["i_q_ref"])) <= limit * (1 + 1e-6)  # the command is clipped exactly
    assert np.max(np.abs(s["i_q"])) <= limit * 1.01  # the current loop may overshoot by < 1 %


# ------------------------------------------------------------------------------------ Case 4 / 6(1)

@pytest.mark.parametrize("case", ["case4_load_step", "case6a_step_load"])
@pytest.mark.parametrize("ctrl", ALL)
def test_load_step_drop_at_least_the_loop_delay_allows(case: str, ctrl: str) -> None:
    r = run(case, ctrl)
    sc = r.scenario
    omega = float(speed_reference(sc, np.array([0.4]))[0][0])
    T_L = sc.load_steps[0].torque_nm
    drop = r.metrics["speed_drop_rad_s"]
    assert drop is not None
    one_tick = T_L / MOTOR.J * r.cfg.T_s
    assert drop >= one_tick
    # stronger: T_speed + T_s of dead time (the step lands on a sample), then the voltage-limited
    # current slew; 2 % allowance for the back-EMF change during the dead time that the bound neglects
    d = bd.loop_delay(MOTOR, r.cfg, omega, 0.0, T_L)
    assert drop >= 0.98 * bd.min_load_drop(MOTOR, T_L, d.hard_aligned)
    assert r.metrics["recovery_time_s"] is not None, "did not recover"


def test_load_step_delay_bound_scales_with_the_tick() -> None:
    from dataclasses import replace

    r = run("case4_load_step", "ptasmsc-v2")
    fast = replace(r.cfg, tick_hz=20_000)
    assert bd.loop_delay(MOTOR, fast, 250.0, 0.0, 5.0).hard_min < bd.loop_delay(MOTOR, r.cfg, 250.0, 0.0, 5.0).hard_min
    # the paper's 0.05 rad/s needs a total delay of 30 µs: far below one 10 kHz tick
    assert r.cfg.T_s > 0.05 / (5.0 / MOTOR.J)


# ------------------------------------------------------------------------------------ Case 5

@pytest.mark.parametrize("ctrl", ALL)
def test_case5_each_step_settles(ctrl: str) -> None:
    r = run("case5_multistep", ctrl)
    events = r.scenario.speed
    prev = 0.0
    for k, ev in enumerate(events):
        t1 = events[k + 1].t_s if k + 1 < len(events) else r.scenario.duration_s + 1e-9
        settle = _settling(r, ev.t_s, t1, prev, ev.target_rad_s)
        assert settle is not None, f"step to {ev.target_rad_s} rad/s at {ev.t_s} s did not settle before {t1} s"
        edge = ev.target_rad_s - math.copysign(0.02 * abs(ev.target_rad_s - prev), ev.target_rad_s - prev)
        assert settle >= bd.min_step_time(MOTOR, _i_bound(r), prev, edge)
        prev = ev.target_rad_s


# ------------------------------------------------------------------------------------ Case 6(2)

def test_case6b_sliding_modes_lag_less_than_the_paper_like_pi() -> None:
    lag_pi = run("case6b_sine_load", "pi-paper").metrics["phase_lag_deg"]
    for ctrl in SMCS:
        assert run("case6b_sine_load", ctrl).metrics["phase_lag_deg"] < lag_pi, ctrl


def test_case6b_pi_matches_its_linear_model() -> None:
    r = run("case6b_sine_load", "pi-paper")
    from firmware_sim.control.presets import speed_controller

    pi = speed_controller("pi-paper", MOTOR, r.cfg)
    est = bd.pi_phase_lag_deg(pi, MOTOR, r.cfg, 5.0)
    assert abs(r.metrics["phase_lag_deg"] - est) < 2.0
    ripple_est = bd.pi_ripple_pp(pi, MOTOR, r.cfg, 2.0, 5.0)
    assert r.metrics["speed_ripple_pp_rad_s"] == pytest.approx(ripple_est, rel=0.1)


@pytest.mark.parametrize("ctrl", ALL)
def test_case6b_ripple_consistent_with_own_phase_lag(ctrl: str) -> None:
    """T_e lagging T_L by φ leaves A·sin φ of load unbalanced: the speed must ripple at least that much."""
    mt = run("case6b_sine_load", ctrl).metrics
    need = bd.ripple_from_lag(MOTOR, 2.0, 5.0, max(mt["phase_lag_deg"], 0.0))
    assert mt["speed_ripple_pp_rad_s"] >= need


# ------------------------------------------------------------------------------------ Case 6(3)

@pytest.mark.parametrize("ctrl", ALL)
def test_case6c_cogging_ripple_is_of_the_inertia_bound_order(ctrl: str) -> None:
    """Inertia alone bounds the cogging speed ripple to 2·Σ A_n/(J n p ω); quantisation adds a little.

    A controller far slower than 764 Hz cannot change it much; none may show the paper's ±1.5 rad/s.
    """
    r = run("case6c_cogging", ctrl)
    pp = 2 * sum(a for *_, a in bd.cogging_amplitudes(MOTOR, 200.0, r.scenario.cogging.amplitudes_nm))
    ripple = r.metrics["speed_ripple_pp_rad_s"]
    assert 0.5 * pp <= ripple <= 5.0 * pp


# ------------------------------------------------------------------------------------ Case 6(4)

@pytest.mark.parametrize("ctrl", ALL)
def test_case6d_tracking_std_finite_and_below_the_sensor_noise(ctrl: str) -> None:
    r = run("case6d_noise_shift", ctrl)
    std = r.metrics["tracking_std_rad_s"]
    assert std is not None and math.isfinite(std)
    assert std < r.scenario.noise.speed_std_rad_s


def test_case6d_measurement_noise_reaches_the_true_speed_in_proportion_to_loop_bandwidth() -> None:
    """Speed-sensor noise enters the true speed through the loop's complementary sensitivity.

    The higher the loop bandwidth, the more of the σ = 1.22 rad/s noise passes: pi-paper (50 rad/s
    crossover) < pi (200 rad/s) < PTASMSC-V2. This is the reverse of the paper's Table 6 (PI 6.82
    vs PTASMSC 0.12 rad/s), which the report lists as not reproduced.
    """
    std = {c: run("case6d_noise_shift", c).metrics["tracking_std_rad_s"] for c in ("pi-paper", "pi", "ptasmsc-v2")}
    assert std["pi-paper"] < std["pi"] < std["ptasmsc-v2"], std


# ------------------------------------------------------------------------------------ Case 1 / 7

@pytest.mark.parametrize("ctrl", ["ptasmsc-v1", "ptasmsc-v2"])
def test_case1_both_versions_settle_within_their_predefined_time(ctrl: str) -> None:
    r = run("case1_tuning", ctrl)
    T_p = {"ptasmsc-v1": 0.05, "ptasmsc-v2": 0.08}[ctrl]
    t_min = bd.min_step_time(MOTOR, _i_bound(r), 0.0, 196.0)
    assert t_min <= r.metrics["settling_time_s"] <= t_min + 2 * T_p


@pytest.mark.parametrize("case", ["case7_hil_100", "case7_hil_200"])
def test_case7_zero_steady_state_error(case: str) -> None:
    r = run(case, "ptasmsc-v2")
    s = r.series
    tail = s["t"] >= 0.4
    assert abs(float(np.mean(s["omega"][tail] - s["omega_ref"][tail]))) < 0.01
