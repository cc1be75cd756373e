"""Load-torque observer: a discrete extended-state observer on the measured speed and i_q.

The mechanical model of the firmware (Ĵ, B̂, K̂_t) with the load as an extra, constant state::

    Ĵ dω/dt = K̂_t i_q − B̂ ω − T_L,    dT_L/dt = 0

discretised over one speed-loop period T with the mean of the two current samples (exact for a
held current, and for B̂ = 0 also for a current ramping linearly between the samples)::

    ω(k+1) = a·ω(k) + g·(K̂_t (i_q(k) + i_q(k+1))/2 − T_L),   a = exp(−B̂T/Ĵ),  g = (1 − a)/B̂ (T/Ĵ if B̂ = 0)

The observer is in the *current* (filter) form, so the estimate the speed law uses on tick k
already contains the speed measured on tick k (no extra period of delay)::

    predict:  ω̂⁻ = a·ω̂ + g·(K̂_t·(i_q(k−1) + i_q(k))/2 − T̂_L)
    correct:  ε = ω_meas(k) − ω̂⁻,   ω̂ = ω̂⁻ + m1·ε,   T̂_L += m2·ε

With m1 = 1 − p²/a and m2 = −(1 − p)²/g the error dynamics Φ(I − MC) have a double pole at
p = exp(−ω_o T): ω_o (rad/s) is the observer bandwidth, 1/ω_o its time constant. A load step is
then estimated as T_L·(1 − (1 + ω_o t)·e^(−ω_o t)) (within 2 % after 5.83/ω_o).

Noise: fed forward, T̂_L makes the true speed follow the *measured* speed within about ω_o, so a
speed-sensor noise of std σ (sampled at f_s) reaches the rotor as about σ·sqrt(ω_o/(4 f_s)). The
observer therefore trades bandwidth against the noise it sees, as a Kalman filter would: it keeps
an exponential average (time constant ``NOISE_TIME_CONSTANT_S``) of the innovation's square, and
while its RMS σ_ε exceeds the noise floor σ_0 the bandwidth is ω_o,max·σ_0/σ_ε (never below
ω_o,max/``MIN_BANDWIDTH_RATIO``). σ_0 = 0 keeps the bandwidth fixed. Every ω_o > 0 puts the poles
at 0 < p < 1 (stable error dynamics), and the bandwidth moves slowly (over ~20 ms), so the adaptation
does not destabilise it.

Saturation: it uses the *measured* i_q, not the reference i_q*: while the current limit or the
inverter's voltage limit keeps i_q from following i_q*, the observer still sees the torque actually
produced, so saturation does not wind it up (it integrates only the speed innovation ε).
The estimate holds everything the model lacks: T̂_L = T_L + (B − B̂)ω + (J − Ĵ)dω/dt in steady state.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from firmware_sim._jit import jit
from firmware_sim.errors import ConfigError

NOISE_TIME_CONSTANT_S = 0.02
"""Averaging time (s) of the innovation's mean square that sets the adaptive bandwidth."""
MIN_BANDWIDTH_RATIO = 20.0
"""The adaptive bandwidth never falls below ω_o,max / this."""


@dataclass(frozen=True, slots=True)
class ObserverGains:
    """Discrete observer model for one speed-loop period T and its fixed-bandwidth gains.

    a (1), g (s/(kg·m²) = rad/s per N·m), m1 (1), m2 (N·m per rad/s) for ω_o,max; log_p_max =
    −ω_o,max·T; noise_gain = T/NOISE_TIME_CONSTANT_S (1) and noise_floor σ_0 (rad/s) of the adaptation.
    """

    a: float
    g: float
    m1: float
    m2: float
    log_p_max: float
    noise_gain: float
    noise_floor: float


def observer_gains(bandwidth_rad_s: float, T_s: float, J: float, B: float, noise_floor_rad_s: float = 0.0
                   ) -> ObserverGains:
    """Model and gains placing both poles at p = exp(−ω_o·T) for period T (s), Ĵ (kg·m²), B̂ (N·m·s/rad)."""
    if not bandwidth_rad_s > 0:
        raise ConfigError(f"observer bandwidth must be > 0 rad/s, got {bandwidth_rad_s!r}")
    if not (T_s > 0 and J > 0 and B >= 0 and noise_floor_rad_s >= 0):
        raise ConfigError(f"observer needs T > 0, J > 0, B >= 0, σ_0 >= 0, got T = {T_s}, J = {J}, B = {B}, "
                          f"σ_0 = {noise_floor_rad_s}")
    a = math.exp(-B * T_s / J)
    g = (1.0 - a) / B if B > 0 else T_s / J
    m1, m2 = pole_gains(-bandwidth_rad_s * T_s, a, g)
    return ObserverGains(a=a, g=g, m1=m1, m2=m2, log_p_max=-bandwidth_rad_s * T_s,
                         noise_gain=min(1.0, T_s / NOISE_TIME_CONSTANT_S), noise_floor=noise_floor_rad_s)


@jit
def pole_gains(log_p, a, g):
    """(m1, m2) that put both error poles at p = exp(log_p): m1 = 1 − p²/a, m2 = −(1 − p)²/g."""
    F = type(a)
    p = np.exp(log_p)
    return F(1.0) - p * p / a, -(F(1.0) - p) * (F(1.0) - p) / g


@jit
def adaptive_log_pole(log_p_max, noise_var, noise_floor):
    """log p of the bandwidth for an innovation mean square noise_var ((rad/s)²): ω_o,max·min(1, σ_0/σ_ε)."""
    F = type(log_p_max)
    if noise_floor <= F(0.0) or noise_var <= noise_floor * noise_floor:
        return log_p_max
    ratio = noise_floor / np.sqrt(noise_var)
    floor = F(1.0) / F(MIN_BANDWIDTH_RATIO)
    if ratio < floor:
        ratio = floor
    return log_p_max * ratio


@jit
def load_observer_step(omega_hat, T_hat, i_q_prev, omega_meas, i_q, a, g, m1, m2, K_t):
    """One speed-loop period of the observer with gains m1, m2 (all in the firmware precision).

    omega_hat (rad/s) and T_hat (N·m) are the estimates of the previous period, i_q_prev (A) the
    q current measured then; omega_meas (rad/s) and i_q (A) are measured now; K_t (N·m/A) is the
    model torque constant. The prediction over the period uses the mean of the two current samples
    (the current ramps between them). Returns the corrected (ω̂ (rad/s), T̂_L (N·m)) of this period
    and the innovation ε (rad/s).
    """
    F = type(omega_hat)
    w_pred = a * omega_hat + g * (K_t * F(0.5) * (i_q_prev + i_q) - T_hat)
    innovation = omega_meas - w_pred
    return w_pred + m1 * innovation, T_hat + m2 * innovation, innovation
