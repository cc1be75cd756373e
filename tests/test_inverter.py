"""The switching inverter: SVPWM period mean, dead time and device drop, Case 2 against the average model, harmonics."""

import math

import numba
import numpy as np
import pytest

from firmware_sim.config import DriveCfg
from firmware_sim.control.transforms import inverse_clarke, inverse_park
from firmware_sim.drive import Drive
from firmware_sim.errors import ConfigError
from firmware_sim.mcu.layout import LOG_COLUMNS
from firmware_sim.plant.inverter import period_mean_voltage, svpwm_duties, switching_segments
from firmware_sim.plant.model import plant_integrate
from host.scenario import load_scenario
from host.simulate import simulate

V_DC = 400.0
T_S = 1e-4


def _mean(v_alpha, v_beta, currents=(1.0, -0.5, -0.5), dead_time=0.0, drop=0.0):
    seg = np.empty((7, 3))
    n = switching_segments(v_alpha, v_beta, *currents, V_DC, T_S, dead_time, drop, seg)
    assert seg[:n, 0].sum() == pytest.approx(T_S, rel=1e-12)
    return np.array(period_mean_voltage(seg, n)), seg[:n]


def test_period_mean_voltage_equals_the_average_model_in_the_linear_range():
    rng = np.random.default_rng(3)
    for _ in range(200):
        mag = rng.uniform(0.0, V_DC / math.sqrt(3.0))
        ang = rng.uniform(-math.pi, math.pi)
        v = np.array([mag * math.cos(ang), mag * math.sin(ang)])
        mean, seg = _mean(*v)
        assert mean == pytest.approx(v, abs=1e-9)
        # piecewise constant: only the 8 switch states' vectors, magnitude 0 or 2/3 V_dc
        mags = np.hypot(seg[:, 1], seg[:, 2])
        assert np.all(np.isclose(mags, 0.0, atol=1e-9) | np.isclose(mags, 2.0 / 3.0 * V_DC))


def test_svpwm_duties_are_centred_and_clip_beyond_the_linear_range():
    d = np.array(svpwm_duties(100.0, 50.0, V_DC))
    assert (d.max() + d.min()) / 2 == pytest.approx(0.5)  # min-max injection centres the duties
    over = np.array(svpwm_duties(400.0, 0.0, V_DC))
    assert np.all((over >= 0) & (over <= 1))


@pytest.mark.parametrize("currents", [(5.0, -2.0, -3.0), (-4.0, 1.0, 3.0), (2.0, 2.0, -4.0)])
def test_dead_time_and_device_drop_shift_each_pole_by_the_textbook_amount(currents):
    """Pole mean − sign(i)·(t_d/T_s·V_dc + V_f); phases see it minus the common mode."""
    t_d, v_f = 2e-6, 1.5
    v = (120.0, -40.0)
    ideal, _ = _mean(*v, currents)
    shifted, _ = _mean(*v, currents, dead_time=t_d, drop=v_f)
    pole = -np.sign(currents) * (t_d / T_S * V_DC + v_f)
    phase = pole - pole.mean()
    expected = np.array([phase[0], (phase[1] - phase[2]) / math.sqrt(3.0)])
    assert shifted - ideal == pytest.approx(expected, abs=1e-9)
    a, b = inverse_clarke(*(shifted - ideal))
    assert (a, b) == pytest.approx((phase[0], phase[1]), abs=1e-9)


def test_zero_dead_time_keeps_case2_step_metrics_within_1_percent_of_the_average_model():
    sc = load_scenario("scenarios/case2_step.toml")
    avg = simulate(sc, "ptasmsc-v2").metrics
    sw = simulate(sc, "ptasmsc-v2", {"inverter": "switching"}).metrics
    for key in ("overshoot_pct", "rise_time_s", "settling_time_s", "iq_peak_a", "iae"):
        assert sw[key] == pytest.approx(avg[key], rel=0.01), key  # measured: overshoot −0.9 %, the rest <= 0.1 %


def _iq_harmonic(log, order, omega):
    """Amplitude (A) of the order-th electrical harmonic of i_q over whole periods (DFT)."""
    w_h = order * 4 * omega
    t = log[:, 0]
    n_per = int((t[-1] - t[0]) * w_h / (2 * math.pi))
    keep = t - t[0] < n_per * 2 * math.pi / w_h
    x = log[keep, LOG_COLUMNS.index("i_q")]
    ph = np.exp(-1j * w_h * t[keep])
    return 2 * abs(np.mean((x - x.mean()) * ph))


def test_dead_time_puts_5th_and_7th_phase_harmonics_into_i_q_as_its_6th():
    out = {}
    for t_d in (0.0, 2e-6):
        d = Drive(cfg=DriveCfg(inverter="switching", dead_time_s=t_d), controller="ptasmsc-v2")
        d.enable()
        d.run(3000, 100.0, load_nm=2.0)
        log = d.run(4000, 100.0, load_nm=2.0, log=True)
        out[t_d] = (_iq_harmonic(log, 6, 100.0), _iq_harmonic(log, 12, 100.0))
    assert out[2e-6][0] > 10 * max(out[0.0][0], 1e-4)
    assert out[2e-6][0] > 0.2  # ~0.4 A at 2 µs (0.2 A at 1 µs): a 6·ω_e ripple in i_q


def test_inverter_settings_are_checked():
    with pytest.raises(ConfigError, match="inverter"):
        DriveCfg(inverter="ideal")
    with pytest.raises(ConfigError, match="dead_time_s"):
        DriveCfg(dead_time_s=1e-5)
    with pytest.raises(ConfigError, match="device_drop_v"):
        DriveCfg(device_drop_v=-1.0)


@numba.njit(cache=False)
def _period_trajectory(ps_arr, pp_arr, segments, n):
    """Stationary currents (A) at every interval edge of one period, integrating the plant interval by interval."""
    ps = ps_arr[0]
    pp = pp_arr[0]
    out = np.empty((n + 1, 2))
    out[0, 0], out[0, 1] = inverse_park(ps.i_d, ps.i_q, pp.n_p * ps.theta_m)
    for k in range(n):
        theta_e = pp.n_p * ps.theta_m
        plant_integrate(ps, pp, segments[k, 1], segments[k, 2], True, segments[k, 0], 1, np.cos(theta_e),
                        np.sin(theta_e))
        out[k + 1, 0], out[k + 1, 1] = inverse_park(ps.i_d, ps.i_q, pp.n_p * ps.theta_m)
    return out


def _ideal_ripple(segments, L):
    """Ripple of an ideal inductor, ∫(v − v̄)/L dt, at the interval edges (A): the analytic SVPWM ripple."""
    mean = np.array(period_mean_voltage(segments, len(segments)))
    steps = segments[:, :1] * (segments[:, 1:] - mean) / L
    return np.vstack([np.zeros(2), np.cumsum(steps, axis=0)])


@pytest.mark.parametrize("v_ref", [(150.0, 0.0), (80.0, 120.0), (-30.0, -200.0)])
def test_plant_current_ripple_is_the_analytic_svpwm_ripple_and_sampling_sees_its_mean(v_ref):
    d = Drive(cfg=DriveCfg(inverter="switching"))
    pp, ps = d.plant_params.copy(), d.plant_state.copy()
    m = d.motor
    seg = np.empty((7, 3))
    n = switching_segments(*v_ref, 0.0, 0.0, 0.0, V_DC, T_S, 0.0, 0.0, seg)
    traj = _period_trajectory(ps, pp, seg, n)  # standstill, zero current: ripple plus the mean voltage's drift
    t = np.concatenate([[0.0], np.cumsum(seg[:n, 0])])
    mean = np.array(period_mean_voltage(seg, n))
    drift = np.outer(-np.expm1(-m.R_s * t / m.L), mean) / m.R_s  # the mean voltage's RL response
    ripple = _ideal_ripple(seg[:n], m.L)
    pp_ideal = np.ptp(ripple, axis=0)
    assert np.max(pp_ideal) > 1.0  # amperes: V_dc·T_s/L scale (the average model has none)
    # the plant's within-period current is the ideal-inductor ripple on top of it (R damps the ripple by < R·T_s/L)
    assert np.max(np.abs(traj - drift - ripple)) < 0.025 * np.max(pp_ideal)  # measured: 1.2 %
    # centre-aligned PWM: the ripple is odd about T_s/2, so its period mean is zero and the sample at the
    # period start (the ADC instant) reads the mean current
    r = ripple
    dt = np.diff(t)
    period_mean = np.sum(0.5 * (r[1:] + r[:-1]) * dt[:, None], axis=0) / T_S
    assert np.all(np.abs(period_mean) < 1e-9 * max(1.0, np.max(pp_ideal)))
