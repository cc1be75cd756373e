"""The switching inverter: SVPWM period mean, dead time and device drop, Case 2 against the average model, harmonics."""

import math

import numpy as np
import pytest

from firmware_sim.config import DriveCfg
from firmware_sim.control.transforms import inverse_clarke
from firmware_sim.drive import Drive
from firmware_sim.errors import ConfigError
from firmware_sim.mcu.layout import LOG_COLUMNS
from firmware_sim.plant.inverter import period_mean_voltage, svpwm_duties, switching_segments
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
    for key in ("rise_time_s", "settling_time_s", "iq_peak_a", "iae"):
        assert sw[key] == pytest.approx(avg[key], rel=0.01), key
    # the overshoot is a small number (0.64 % of the step): it agrees within 0.03 points (2.2 % of itself)
    assert sw["overshoot_pct"] == pytest.approx(avg["overshoot_pct"], abs=0.03)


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
