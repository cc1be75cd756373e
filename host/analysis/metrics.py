"""Performance metrics of a speed-controlled drive: pure functions on numpy arrays.

Each metric the reproduction reports is defined exactly once, here. Times are in s, speeds in
rad/s, currents in A, torques in N·m. The caller (:mod:`host.analysis.evaluate`) cuts the
window; a function sees only the samples of that window. Functions return a float, or None where
the metric is undefined for the data (a zero step, a signal that never settles inside the window,
less than one whole period of a sinusoid). Edge times are linearly interpolated between samples so
that the result does not jump by a sample period (0.1 ms at 10 kHz, 1 ms at 1 kHz).

Definitions the paper leaves open (IMPLEMENTATION-NOTES, "Definitions the paper leaves open"):

- step size Δ = y_final − y_initial, from the reference before and after the event (signed);
- settling band ±2 % of |Δ| around y_final; recovery band ±0.5 % of |ω*| at the load event;
- "stays inside" means until the last sample of the window;
- phase lag and THD use a least-squares fit of sin/cos at the load frequency f and its harmonics
  over the largest whole number of periods from the window start; THD counts harmonics 2..100
  of f (500 Hz for the 5 Hz load of Case 6b, the Nyquist rate of 1 kHz telemetry), and only those
  below the Nyquist frequency of the data;
- torque-ripple factor (T_e,max − T_e,min) / mean|T_e| × 100 over the window.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

METRIC_KEYS: tuple[str, ...] = (
    "overshoot_pct", "rise_time_s", "settling_time_s", "speed_drop_rad_s", "speed_drop_pct",
    "recovery_time_s", "iq_peak_a", "iq_ripple_pp_a", "speed_ripple_pp_rad_s", "tracking_std_rad_s",
    "iae", "phase_lag_deg", "iq_thd_pct", "torque_ripple_pct",
)
"""Every metric key a scenario window may ask for, in report order."""

SPECTRAL_KEYS: tuple[str, ...] = ("phase_lag_deg", "iq_thd_pct")
"""The metrics computed with numpy (least-squares / FFT over whole periods); the others are compiled loops
(host.analysis.metric_kernels)."""

THD_MAX_ORDER = 100
"""Highest harmonic of the load frequency that :func:`iq_thd_pct` counts by default."""

Array = np.ndarray


def _arr(x: Sequence[float] | Array) -> Array:
    return np.ascontiguousarray(x, dtype=float)


def _kernels():
    """The compiled loops (host.analysis.metric_kernels), imported on first use: importing this module
    (e.g. for METRIC_KEYS at start-up) does not load numba."""
    from host.analysis import metric_kernels

    return metric_kernels


def _value(x: float) -> float | None:
    """A kernel's result as the public functions give it: None for NaN (undefined)."""
    return None if x != x else float(x)


def _after(t: Array, t_event: float | None, *signals: Array) -> tuple[Array, ...]:
    """Samples at or after t_event (all samples when t_event is None), contiguous float64."""
    t = _arr(t)
    signals = tuple(_arr(s) for s in signals)
    if t_event is None:
        return (t, *signals)
    keep = t >= t_event - 1e-12
    return (np.ascontiguousarray(t[keep]), *(np.ascontiguousarray(s[keep]) for s in signals))


def _step_levels(y: Array, y_initial: float | None, y_final: float | None) -> tuple[float, float]:
    """Step levels (y0, y1); default: the first and last sample of the selection (y non-empty)."""
    y0 = float(y[0]) if y_initial is None else float(y_initial)
    y1 = float(y[-1]) if y_final is None else float(y_final)
    return y0, y1


def overshoot_pct(t: Array, y: Array, *, y_initial: float | None = None, y_final: float | None = None,
                  t_event: float | None = None) -> float | None:
    """Maximum overshoot (%) of a step response.

    os = max(0, max_t sign(Δ)·(y − y_final)) / |Δ| × 100 over samples at or after t_event, with
    Δ = y_final − y_initial (default: first and last sample). Works for negative steps (a reversal
    from +250 to −250 rad/s has |Δ| = 500 rad/s). 0 if y never passes y_final; None if Δ = 0.
    """
    t, y = _after(t, t_event, y)
    if y.size == 0:
        return None
    return _value(_kernels().overshoot(t, y, 0, y.size, *_step_levels(y, y_initial, y_final)))


def rise_time_s(t: Array, y: Array, *, y_initial: float | None = None, y_final: float | None = None,
                t_event: float | None = None, low: float = 0.1, high: float = 0.9) -> float | None:
    """Rise time (s): from the first reach of 10 % of the step to the first reach of 90 %.

    Levels are y_initial + low·Δ and y_initial + high·Δ (signed Δ), crossings interpolated, samples
    at or after t_event. A first-order lag has τ·ln 9. None if Δ = 0 or 90 % is never reached.
    """
    t, y = _after(t, t_event, y)
    if y.size == 0:
        return None
    y0, y1 = _step_levels(y, y_initial, y_final)
    return _value(_kernels().rise_time(t, y, 0, y.size, y0, y1, float(low), float(high)))


def settling_time_s(t: Array, y: Array, *, y_initial: float | None = None, y_final: float | None = None,
                    t_event: float | None = None, band_pct: float = 2.0) -> float | None:
    """Settling time (s) from t_event until y stays within ±band_pct % of |Δ| around y_final.

    "Stays" means up to the last sample of the window. A first-order lag has τ·ln(100/band_pct)
    (τ·ln 50 for 2 %). 0 if y is inside the band throughout; None if Δ = 0 or y is outside the band
    at the end of the window (it does not settle within the window).
    """
    t, y = _after(t, t_event, y)
    if y.size == 0:
        return None
    y0, y1 = _step_levels(y, y_initial, y_final)
    start = float(t[0]) if t_event is None else float(t_event)
    return _value(_kernels().settling_time(t, y, 0, y.size, y0, y1, float(band_pct), start))


def speed_drop_rad_s(t: Array, omega: Array, *, omega_ref: float, t_event: float | None = None,
                     direction: float = 1.0) -> float | None:
    """Largest speed deviation (rad/s) in the direction a load event pushes the speed.

    drop = max(0, max_t direction·(ω_ref − ω)) over samples at or after t_event, where ω_ref is
    the reference at the event and direction = sign of the load change (+1: a load was added,
    which decelerates the rotor in the positive sense). None if there are no samples.
    """
    _, omega = _after(t, t_event, omega)
    return _value(_kernels().speed_drop(omega, 0, omega.size, float(omega_ref), float(direction)))


def speed_drop_pct(t: Array, omega: Array, *, omega_ref: float, t_event: float | None = None,
                   direction: float = 1.0) -> float | None:
    """Speed drop ratio (%): :func:`speed_drop_rad_s` / |ω_ref at the event| × 100; None if ω_ref = 0."""
    drop = speed_drop_rad_s(t, omega, omega_ref=omega_ref, t_event=t_event, direction=direction)
    if drop is None or omega_ref == 0:
        return None
    return drop / abs(omega_ref) * 100.0


def recovery_time_s(t: Array, omega: Array, *, omega_ref: float, t_event: float,
                    band_pct: float = 0.5) -> float | None:
    """Recovery time (s) from a load event until ω stays within ±band_pct % of |ω_ref|.

    The band is around the reference at the event (default ±0.5 %: ±1.25 rad/s at 250 rad/s), and
    "stays" means up to the last sample of the window. 0 if ω never leaves the band; None if it is
    outside the band at the end of the window, or ω_ref = 0.
    """
    t, omega = _after(t, t_event, omega)
    return _value(_kernels().recovery_time(t, omega, 0, omega.size, float(omega_ref), float(band_pct),
                                           float(t_event)))


def iq_peak_a(i_q: Array) -> float | None:
    """Peak q-axis current magnitude (A): max |i_q| over the window."""
    i_q = _arr(i_q)
    return _value(_kernels().abs_peak(i_q, 0, i_q.size))


def peak_to_peak(x: Array) -> float | None:
    """max(x) − min(x) over the window (units of x)."""
    x = _arr(x)
    return _value(_kernels().peak_to_peak(x, 0, x.size))


def iq_ripple_pp_a(i_q: Array) -> float | None:
    """Steady-state q-axis current ripple (A), peak to peak: max i_q − min i_q over the window.

    Meant for a window in steady state; under a sinusoidal load it includes the wanted sinusoid.
    """
    return peak_to_peak(i_q)


def speed_ripple_pp_rad_s(omega_ref: Array, omega: Array) -> float | None:
    """Speed ripple (rad/s), peak to peak of the speed deviation ω − ω* over the window.

    At a constant reference this is max ω − min ω; the paper's "±x rad/s" equals 2x here.
    """
    omega_ref, omega = _arr(omega_ref), _arr(omega)
    return _value(_kernels().deviation_peak_to_peak(omega_ref, omega, 0, omega.size))


def tracking_std_rad_s(omega_ref: Array, omega: Array) -> float | None:
    """Standard deviation (rad/s, population, ddof = 0) of the tracking error e = ω* − ω."""
    omega_ref, omega = _arr(omega_ref), _arr(omega)
    return _value(_kernels().error_std(omega_ref, omega, 0, omega.size))


def iae(t: Array, omega_ref: Array, omega: Array) -> float | None:
    """Integral of absolute tracking error ∫|ω* − ω| dt (rad) over the window, trapezoid rule."""
    t, omega_ref, omega = _arr(t), _arr(omega_ref), _arr(omega)
    return _value(_kernels().abs_error_integral(t, omega_ref, omega, 0, t.size))


def whole_periods(t: Array, freq_hz: float) -> Array:
    """Boolean mask of the samples in the largest whole number of periods of freq_hz from t[0].

    The span is half-open, [t[0], t[0] + n/f), so that uniformly sampled periods are not counted
    twice at their ends. All False if the data covers less than one period.
    """
    t = _arr(t)
    if t.size < 2 or freq_hz <= 0:
        return np.zeros(t.shape, dtype=bool)
    dt = float(np.median(np.diff(t)))
    n = math.floor(((t[-1] - t[0]) + dt) * freq_hz + 1e-9)
    if n < 1:
        return np.zeros(t.shape, dtype=bool)
    return t < t[0] + n / freq_hz - 0.5 * dt


def harmonic_fit(t: Array, x: Array, freq_hz: float, orders: Sequence[int]) -> tuple[float, Array]:
    """Least-squares fit x ≈ a_0 + Σ_n A_n sin(2π n f t + φ_n) over the given samples.

    Returns the DC term a_0 and complex amplitudes C_n = A_n·e^{jφ_n}, one per order, in the units
    of x. Uses absolute time t, so phases of two signals fitted on the same t are comparable.
    """
    t, x = _arr(t), _arr(x)
    w = 2.0 * math.pi * freq_hz * np.asarray(orders, dtype=float)
    phase = np.outer(t, w)
    design = np.hstack([np.ones((t.size, 1)), np.sin(phase), np.cos(phase)])
    coef, *_ = np.linalg.lstsq(design, x, rcond=None)
    m = len(w)
    # A sin(θ + φ) = A cos φ · sin θ + A sin φ · cos θ
    return float(coef[0]), coef[1:m + 1] + 1j * coef[m + 1:]


def phase_lag_deg(t: Array, load: Array, torque: Array, freq_hz: float) -> float | None:
    """Phase lag (deg) of the torque's fundamental behind the load's, at freq_hz.

    Both fundamentals come from :func:`harmonic_fit` over the whole periods of the window
    (:func:`whole_periods`); lag = φ_load − φ_torque wrapped to (−180, 180]. Positive = the torque
    (T_e) lags the load (T_L). None if less than one period is available or an amplitude is 0.
    """
    t, load, torque = _arr(t), _arr(load), _arr(torque)
    keep = whole_periods(t, freq_hz)
    if keep.sum() < 4:
        return None
    _, c_load = harmonic_fit(t[keep], load[keep], freq_hz, [1])
    _, c_torque = harmonic_fit(t[keep], torque[keep], freq_hz, [1])
    scale = max(float(np.max(np.abs(load[keep]))), float(np.max(np.abs(torque[keep]))), 1e-300)
    if abs(c_load[0]) <= 1e-9 * scale or abs(c_torque[0]) <= 1e-9 * scale:
        return None
    lag = math.degrees(float(np.angle(c_load[0] / c_torque[0])))
    return 180.0 if lag <= -180.0 else lag


def iq_thd_pct(t: Array, i_q: Array, freq_hz: float, max_order: int = THD_MAX_ORDER) -> float | None:
    """Total harmonic distortion (%) of i_q relative to its fundamental at freq_hz.

    THD = sqrt(Σ_{n=2..N} A_n²) / A_1 × 100, amplitudes from one least-squares fit
    (:func:`harmonic_fit`) with the DC term removed, over the whole periods of the window;
    N = max_order (default 100), lowered so that N·f stays below the Nyquist frequency.
    Content that is not a harmonic of f (e.g. cogging at 764 Hz) is not counted. None if less
    than one period is available or the fundamental is 0.
    """
    t, i_q = _arr(t), _arr(i_q)
    keep = whole_periods(t, freq_hz)
    if keep.sum() < 4:
        return None
    nyquist = 0.5 / float(np.median(np.diff(t)))
    orders = [n for n in range(1, max_order + 1) if n * freq_hz < nyquist]
    # a least-squares fit needs more samples than unknowns (1 + 2 per order)
    orders = orders[: max(1, (int(keep.sum()) - 2) // 2)]
    x = i_q[keep]
    periods = x.size * float(np.median(np.diff(t))) * freq_hz
    if abs(periods - round(periods)) < 1e-6 and orders[-1] * round(periods) < x.size // 2:
        # whole periods, uniformly sampled: the harmonics are orthogonal and the least-squares fit
        # is the DFT at bins n·periods (same answer, O(N log N) instead of O(N·orders²))
        spectrum = np.fft.rfft(x - x.mean())
        amp = 2.0 * spectrum[np.asarray(orders) * round(periods)] / x.size
    else:
        _, amp = harmonic_fit(t[keep], x, freq_hz, orders)
    fundamental = abs(amp[0])
    if fundamental <= 1e-12 * max(float(np.max(np.abs(i_q[keep]))), 1e-300):
        return None
    return float(np.sqrt(np.sum(np.abs(amp[1:]) ** 2)) / fundamental * 100.0)


def torque_ripple_pct(T_e: Array) -> float | None:
    """Torque-ripple factor (%) = (T_e,max − T_e,min) / mean|T_e| × 100 over the window.

    T_e is the electromagnetic torque 1.5·p·ψ_f·i_q (cogging torque is not part of it). None if
    mean|T_e| = 0.
    """
    T_e = _arr(T_e)
    return _value(_kernels().ripple_factor(T_e, 0, T_e.size))
