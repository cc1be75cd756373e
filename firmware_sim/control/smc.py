"""Predefined-time sliding-mode speed laws: PTASMSC (paper eqs. 15-19) and the standard PTSMC.

The law, for the speed error e = ω* − ω (rad/s)::

    P(x)  = |x|^(2k−1+δ·σ(|x|−1)) · h(|x|) · tanh(μx)        the switching-power term
    h(a)  = β1·a^b + β2/a^b  (dual gain)   or  2  (standard PTSMC: h's lower bound)
    s     = e + ∫ (c1·e + c2·P(e)) dt                         sliding variable, s(0) = e(0)
    u     = F + c1·e + c2·P(e) + c4·s + c5·P(s) + ε·tanh(μs)  (rad/s²)
    i_q*  = (Ĵ/K̂_t)·u, clipped to ±I_max

σ is sign(), or tanh(ν·) when ν > 0 (Table 3's "sign smooth"). F = dω*/dt + B̂ω/Ĵ (nominal T_L = 0).
While i_q* is clipped, the s-integral stops integrating in the direction that deepens saturation
(conditional integration): the paper has no current limit, and without this the integral winds up.
See ``IMPLEMENTATION-NOTES.md`` for every resolution of the paper's text used here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from firmware_sim._jit import jit, jit_inline
from firmware_sim.errors import ConfigError

LN3 = math.log(3.0)
TANH_IS_ONE_F32 = 9.02
"""|x| from which tanh(x) rounded to float32 is ±1: 1 − tanh x = 2/(e^{2x} + 1) < 2^−25, half the spacing of
float32 below 1, for x > ln(2^26 − 1)/2 = 9.0109 (a margin of 0.009 kept)."""
TANH_IS_ONE_F64 = 19.07
"""The same for float64: 2/(e^{2x} + 1) < 2^−54 for x > ln(2^55 − 1)/2 = 19.0617."""


@jit_inline
def saturating_tanh(x):
    """tanh(x), returning ±1 without the libm call where tanh x rounds to ±1 in x's precision.

    The law's tanh(μx) and σ's tanh(ν·) sit at ±1 for most of a run (μ = 50/(rad/s): any error above
    0.18 rad/s); the correctly rounded value there is exactly ±1, which is also what glibc's tanhf/tanh
    return, so the result does not change, only the ~40 cycles of the call are saved.
    """
    F = type(x)
    is_f32 = F(1.0) + F(2.0 ** -30) == F(1.0)  # a constant of the type: 2^-30 vanishes beside 1 in float32
    one_from = F(TANH_IS_ONE_F32) if is_f32 else F(TANH_IS_ONE_F64)
    if x >= one_from:
        return F(1.0)
    if x <= -one_from:
        return F(-1.0)
    return np.tanh(x)


@jit
def switching_exponent(a, k, delta, nu):
    """Exponent 2k − 1 + δ·σ(a − 1) for a = |x|; σ = tanh(ν·) if ν > 0, else sign()."""
    F = type(a)
    y = a - F(1.0)
    if nu > F(0.0):
        sigma = saturating_tanh(nu * y)
    elif y > F(0.0):
        sigma = F(1.0)
    elif y < F(0.0):
        sigma = F(-1.0)
    else:
        sigma = F(0.0)
    return F(2.0) * k - F(1.0) + delta * sigma


@jit
def power_magnitude(a, k, delta, nu, beta1, beta2, b, dual_gain):
    """|x|^p · h(|x|) for a = |x| > 0 (the magnitude of P(x) without its tanh(μx) sign factor).

    With the dual gain, |x|^p·h = β1·|x|^(p+b) + β2·|x|^(p−b) = a^p (β1 a^b + β2 / a^b), bounded at 0
    because b < 2k−1−δ. The powers are taken as exp(y·ln a): one logarithm for both, as an MCU's
    firmware would write it instead of two powf calls.
    """
    F = type(a)
    p = switching_exponent(a, k, delta, nu)
    log_a = np.log(a)
    a_p = np.exp(p * log_a)
    if dual_gain:
        a_b = np.exp(b * log_a)
        return a_p * (beta1 * a_b + beta2 / a_b)
    return F(2.0) * a_p


@jit
def power_term(x, k, delta, nu, mu, beta1, beta2, b, dual_gain):
    """P(x) = |x|^p · h(|x|) · tanh(μx), with P(0) = 0 (guards β2/|x|^b = inf at x = 0)."""
    F = type(x)
    a = abs(x)
    if a == F(0.0):
        return F(0.0)
    return power_magnitude(a, k, delta, nu, beta1, beta2, b, dual_gain) * saturating_tanh(mu * x)


@jit_inline
def smc_speed_step(e, sigma_int, feedforward, c1, c2, c4, c5, eps, k, delta, nu, mu, beta1, beta2, b,
                   dual_gain, T_s, gain_to_current, i_max):
    """One speed-loop period of the sliding-mode law.

    Parameters: e (rad/s), sigma_int the s-integral (rad/s), feedforward F (rad/s²), gains c1, c4
    (1/s), c2, c5 (units that make c·P(x) rad/s²), ε (rad/s²), T_s the speed-loop period (s),
    gain_to_current Ĵ/K̂_t (A·s²/rad), i_max (A).
    Returns (i_q* clipped (A), new s-integral (rad/s), s (rad/s)).
    """
    F = type(e)
    reach_e = c1 * e + c2 * power_term(e, k, delta, nu, mu, beta1, beta2, b, dual_gain)
    s = e + sigma_int
    tanh_s = saturating_tanh(mu * s)  # shared by P(s) and the ε term
    a_s = abs(s)
    p_s = power_magnitude(a_s, k, delta, nu, beta1, beta2, b, dual_gain) * tanh_s if a_s > F(0.0) else F(0.0)
    u = feedforward + reach_e + c4 * s + c5 * p_s + eps * tanh_s
    i_ref = gain_to_current * u
    clipped = i_ref
    if clipped > i_max:
        clipped = i_max
    elif clipped < -i_max:
        clipped = -i_max
    increment = reach_e * T_s
    deepening = (i_ref > i_max and increment > F(0.0)) or (i_ref < -i_max and increment < F(0.0))
    if not deepening:
        sigma_int = sigma_int + increment
    return clipped, sigma_int, s


def predefined_time_gains(k: float, delta: float, T_p: float) -> tuple[float, float]:
    """Gains of eqs. 16a/16b (or 18a/18b): (c_lin = 2S/T_p (1/s), c_pow = S/(2T_p)).

    S = ln3/A1 + ln3/A2 with A1 = 2 − 2k + δ and A2 = 2k + δ − 2.
    """
    S = LN3 / (2.0 - 2.0 * k + delta) + LN3 / (2.0 * k + delta - 2.0)
    return 2.0 * S / T_p, S / (2.0 * T_p)


def paper_table_gains(k: float, delta: float, T_p: float) -> tuple[float, float]:
    """Table 3's printed gain c1 = (2 ln3/A1 + ln3/A2)/T_p (the factor 2 on the first term only).

    The table gives no c2; the equations' ratio c2 = c1/4 is kept.
    """
    c_lin = (2.0 * LN3 / (2.0 - 2.0 * k + delta) + LN3 / (2.0 * k + delta - 2.0)) / T_p
    return c_lin, c_lin / 4.0


@dataclass(frozen=True, slots=True)
class SmcPars:
    """Tuning of a predefined-time sliding-mode speed law.

    Parameters
    ----------
    k : float
        Switchable power exponent, 1 <= k < 2 (k = 1 for the standard PTSMC).
    delta : float
        Switching coefficient δ, 0 < δ < 1, with 2k < 2 + δ.
    T_p1, T_p2 : float
        Predefined sliding and reaching times (s), > 0.
    mu : float
        tanh factor μ (1/(rad/s)); 1/μ is the boundary layer width (rad/s).
    nu : float
        Smoothing of sign(|x|−1) in the exponent; 0 means the exact sign().
    eps : float
        Disturbance compensation gain ε (rad/s²), >= 0.
    beta1, beta2, b : float
        Dual-gain function h = β1|x|^b + β2/|x|^b, β1 > β2 > 1, 0 < b < 1 and b < 2k − 1 − δ.
    dual_gain : bool
        False replaces h by its lower bound 2 (the standard PTSMC).
    gains : str
        "equations" (eqs. 16/18) or "paper-table" (Table 3's printed c1 = c4).
    """

    k: float
    delta: float
    T_p1: float
    T_p2: float
    mu: float
    nu: float
    eps: float
    beta1: float = 1.5
    beta2: float = 1.1
    b: float = 0.3
    dual_gain: bool = True
    gains: str = "equations"

    def __post_init__(self) -> None:
        k, d = self.k, self.delta
        checks = [
            (1.0 <= k < 2.0, f"1 <= k < 2, got k = {k}"),
            (0.0 < d < 1.0, f"0 < δ < 1, got δ = {d}"),
            (2.0 * k < 2.0 + d, f"2k < 2 + δ, got 2k = {2 * k:g} and 2 + δ = {2 + d:g}"),
            (self.T_p1 > 0.0, f"T_p1 > 0, got T_p1 = {self.T_p1} s"),
            (self.T_p2 > 0.0, f"T_p2 > 0, got T_p2 = {self.T_p2} s"),
            (self.mu > 0.0, f"μ > 0, got μ = {self.mu}"),
            (self.nu >= 0.0, f"ν >= 0, got ν = {self.nu}"),
            (self.eps >= 0.0, f"ε >= 0, got ε = {self.eps} rad/s²"),
            (self.gains in ("equations", "paper-table"),
             f"gains is 'equations' or 'paper-table', got {self.gains!r}"),
        ]
        if self.dual_gain:
            checks += [
                (self.beta1 > self.beta2 > 1.0, f"β1 > β2 > 1, got β1 = {self.beta1}, β2 = {self.beta2}"),
                (0.0 < self.b < 1.0, f"0 < b < 1, got b = {self.b}"),
                (self.b < 2.0 * k - 1.0 - d,
                 f"b < 2k − 1 − δ (law bounded at e = 0), got b = {self.b} and 2k − 1 − δ = {2 * k - 1 - d:g}"),
            ]
        for ok, constraint in checks:
            if not ok:
                raise ConfigError(f"sliding-mode parameters violate {constraint}")

    def gain_values(self) -> tuple[float, float, float, float]:
        """(c1, c2, c4, c5) from the chosen gain source."""
        rule = predefined_time_gains if self.gains == "equations" else paper_table_gains
        c1, c2 = rule(self.k, self.delta, self.T_p1)
        c4, c5 = rule(self.k, self.delta, self.T_p2)
        return c1, c2, c4, c5
