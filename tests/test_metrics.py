"""Each metric on a synthetic signal whose answer is known in closed form."""

from __future__ import annotations

import math

import numpy as np
import pytest

from host.analysis import metrics as m

FS = 10_000.0  # Hz
TAU = 0.01  # s


def _t(t0: float, t1: float, fs: float = FS) -> np.ndarray:
    return t0 + np.arange(round((t1 - t0) * fs) + 1) / fs


def _first_order(t: np.ndarray, t_ev: float, y0: float, y1: float, tau: float = TAU) -> np.ndarray:
    return np.where(t < t_ev, y0, y1 + (y0 - y1) * np.exp(-(t - t_ev) / tau))


def test_metric_keys_order() -> None:
    assert m.METRIC_KEYS == (
        "overshoot_pct", "rise_time_s", "settling_time_s", "speed_drop_rad_s", "speed_drop_pct",
        "recovery_time_s", "iq_peak_a", "iq_ripple_pp_a", "speed_ripple_pp_rad_s", "tracking_std_rad_s",
        "iae", "phase_lag_deg", "iq_thd_pct", "torque_ripple_pct")


# ---------------------------------------------------------------------------------- step response

@pytest.mark.parametrize(("y0", "y1"), [(0.0, 200.0), (250.0, -250.0)])
def test_first_order_rise_and_settling(y0: float, y1: float) -> None:
    t = _t(0.0, 0.3)
    y = _first_order(t, 0.1, y0, y1)
    kw = {"y_initial": y0, "y_final": y1, "t_event": 0.1}
    assert m.rise_time_s(t, y, **kw) == pytest.approx(TAU * math.log(9), abs=2e-6)
    assert m.settling_time_s(t, y, **kw) == pytest.approx(TAU * math.log(50), abs=2e-6)
    assert m.settling_time_s(t, y, band_pct=5.0, **kw) == pytest.approx(TAU * math.log(20), abs=2e-6)
    assert m.overshoot_pct(t, y, **kw) == 0.0


@pytest.mark.parametrize("zeta", [0.2, 0.5, 0.7])
@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_second_order_overshoot(zeta: float, sign: float) -> None:
    wn = 200.0
    wd = wn * math.sqrt(1 - zeta**2)
    t = _t(0.0, 0.5)
    unit = 1 - np.exp(-zeta * wn * t) * (np.cos(wd * t) + zeta / math.sqrt(1 - zeta**2) * np.sin(wd * t))
    y = 100.0 + sign * 150.0 * unit
    expected = 100.0 * math.exp(-zeta * math.pi / math.sqrt(1 - zeta**2))
    os = m.overshoot_pct(t, y, y_initial=100.0, y_final=100.0 + sign * 150.0, t_event=0.0)
    assert os == pytest.approx(expected, rel=1e-4)


def test_step_metrics_ignore_samples_before_the_event() -> None:
    t = _t(0.0, 0.3)
    y = _first_order(t, 0.1, 0.0, 100.0)
    y[t < 0.1] = 150.0  # junk before the event must not count as overshoot
    assert m.overshoot_pct(t, y, y_initial=0.0, y_final=100.0, t_event=0.1) == pytest.approx(0.0)


def test_never_settles_and_zero_step_are_none() -> None:
    t = _t(0.0, 0.2)
    y = 100.0 + 10.0 * np.cos(2 * np.pi * 50 * t)  # rings for ever, outside ±2 % at the end
    assert m.settling_time_s(t, y, y_initial=0.0, y_final=100.0, t_event=0.0) is None
    assert m.rise_time_s(t, 0.5 * y, y_initial=0.0, y_final=100.0, t_event=0.0) is None
    flat = np.full_like(t, 5.0)
    assert m.overshoot_pct(t, flat, y_initial=5.0, y_final=5.0) is None
    assert m.settling_time_s(t, flat, y_initial=5.0, y_final=5.0) is None


def test_already_settled_is_zero() -> None:
    t = _t(0.0, 0.1)
    y = np.full_like(t, 100.5)
    assert m.settling_time_s(t, y, y_initial=0.0, y_final=100.0, t_event=0.0) == 0.0


# ------------------------------------------------------------------------------------ load events

def test_speed_drop_and_recovery_of_exponential_recovery() -> None:
    r, D, t_ev = 250.0, 10.0, 0.4
    t = _t(0.3, 0.6)
    omega = np.where(t < t_ev, r, r - D * np.exp(-(t - t_ev) / TAU))
    kw = {"omega_ref": r, "t_event": t_ev}
    assert m.speed_drop_rad_s(t, omega, **kw) == pytest.approx(D)
    assert m.speed_drop_pct(t, omega, **kw) == pytest.approx(D / r * 100)
    band = 0.5 / 100 * r  # ±1.25 rad/s
    assert m.recovery_time_s(t, omega, **kw) == pytest.approx(TAU * math.log(D / band), abs=2e-6)
    assert m.recovery_time_s(t, omega, band_pct=2.0, **kw) == pytest.approx(
        TAU * math.log(D / (0.02 * r)), abs=2e-6)


def test_speed_drop_direction_and_no_drop() -> None:
    t = _t(0.0, 0.1)
    rise = 100.0 + 3.0 * np.exp(-t / TAU)  # a load removal makes the speed rise
    assert m.speed_drop_rad_s(t, rise, omega_ref=100.0) == 0.0
    assert m.speed_drop_rad_s(t, rise, omega_ref=100.0, direction=-1.0) == pytest.approx(3.0)
    assert m.speed_drop_pct(t, rise, omega_ref=0.0) is None


def test_recovery_never_and_never_left() -> None:
    t = _t(0.0, 0.1)
    assert m.recovery_time_s(t, np.full_like(t, 90.0), omega_ref=100.0, t_event=0.0) is None
    assert m.recovery_time_s(t, np.full_like(t, 100.1), omega_ref=100.0, t_event=0.0) == 0.0


# ---------------------------------------------------------------------------------- steady state

def test_peaks_ripples_std() -> None:
    t = _t(0.0, 0.2)
    i_q = 2.0 + 0.3 * np.sin(2 * np.pi * 50 * t)
    i_q[100] = -7.0
    assert m.iq_peak_a(i_q) == 7.0
    assert m.iq_ripple_pp_a(i_q) == pytest.approx(2.3 + 7.0)
    ref = np.full_like(t, 200.0)
    omega = 200.0 + 1.5 * np.sin(2 * np.pi * 25 * t)  # whole periods: std = A/√2
    assert m.speed_ripple_pp_rad_s(ref, omega) == pytest.approx(3.0, rel=1e-6)
    assert m.tracking_std_rad_s(ref, omega) == pytest.approx(1.5 / math.sqrt(2), rel=1e-3)


def test_iae_of_decaying_exponential() -> None:
    A = 40.0
    t = _t(0.0, 20 * TAU)
    omega = 100.0 - A * np.exp(-t / TAU)
    # ∫ A e^(-t/τ) dt = A τ; the trapezoid rule errs by (dt/τ)²/12 = 8e-6 relative
    assert m.iae(t, np.full_like(t, 100.0), omega) == pytest.approx(A * TAU, rel=2e-5)
    assert m.iae(t[:1], omega[:1], omega[:1]) is None


# ------------------------------------------------------------------------------ sinusoidal signals

@pytest.mark.parametrize("lag_deg", [28.4, 4.5, 0.5, -10.0])
@pytest.mark.parametrize("fs", [10_000.0, 1_000.0])
def test_phase_lag_of_shifted_sine(lag_deg: float, fs: float) -> None:
    f = 5.0
    t = _t(0.6, 1.27, fs)  # 3.35 periods: only the first 3 whole periods are used
    load = 3.0 + 2.0 * np.sin(2 * np.pi * f * t)
    w = 2 * np.pi * f * t
    torque = 3.1 + 1.8 * np.sin(w - math.radians(lag_deg)) + 0.2 * np.sin(3 * w)
    assert m.phase_lag_deg(t, load, torque, f) == pytest.approx(lag_deg, abs=1e-6)


def test_phase_lag_needs_a_period() -> None:
    t = _t(0.0, 0.15)
    x = np.sin(2 * np.pi * 5 * t)
    assert m.phase_lag_deg(t, x, x, 5.0) is None
    assert m.iq_thd_pct(t, x, 5.0) is None


def test_whole_periods_mask() -> None:
    t = _t(0.6, 1.27)
    keep = m.whole_periods(t, 5.0)
    assert keep.sum() == 6000  # three periods of 0.2 s at 10 kHz
    assert t[keep][-1] == pytest.approx(1.1999)


@pytest.mark.parametrize("fs", [10_000.0, 1_000.0])
def test_thd_with_known_harmonics(fs: float) -> None:
    f = 5.0
    t = _t(0.6, 1.2, fs)
    w = 2 * np.pi * f * t
    i_q = 5.0 + 4.0 * np.sin(w + 0.4) + 0.4 * np.sin(3 * w + 0.3)
    assert m.iq_thd_pct(t, i_q, f) == pytest.approx(10.0, rel=1e-6)
    i_q2 = i_q + 0.3 * np.cos(2 * w)
    assert m.iq_thd_pct(t, i_q2, f) == pytest.approx(math.hypot(0.3, 0.4) / 4.0 * 100.0, rel=1e-6)


def test_thd_ignores_dc_and_pure_sine_is_zero() -> None:
    t = _t(0.0, 0.4)
    i_q = 7.0 + 2.0 * np.sin(2 * np.pi * 5 * t)
    assert m.iq_thd_pct(t, i_q, 5.0) == pytest.approx(0.0, abs=1e-9)


def test_harmonic_fit_recovers_amplitude_and_phase() -> None:
    t = _t(0.0, 0.4)
    x = 1.5 + 2.0 * np.sin(2 * np.pi * 5 * t + 0.7) + 0.5 * np.sin(2 * np.pi * 10 * t - 1.0)
    dc, c = m.harmonic_fit(t, x, 5.0, [1, 2])
    assert dc == pytest.approx(1.5)
    assert abs(c[0]) == pytest.approx(2.0) and np.angle(c[0]) == pytest.approx(0.7)
    assert abs(c[1]) == pytest.approx(0.5) and np.angle(c[1]) == pytest.approx(-1.0)


def test_torque_ripple_factor() -> None:
    t = _t(0.0, 0.2)
    T_e = 2.0 + 0.1 * np.sin(2 * np.pi * 764 * t)
    assert m.torque_ripple_pct(T_e) == pytest.approx(0.2 / 2.0 * 100, rel=1e-3)
    assert m.torque_ripple_pct(np.zeros(10)) is None
