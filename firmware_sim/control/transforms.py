"""Clarke and Park transforms (amplitude-invariant), as scalar kernels.

Angles are electrical (rad). ``clarke`` takes two measured phase currents (a, b) of a star
connection without neutral (i_c = -i_a - i_b).
"""

from __future__ import annotations

import numpy as np

from firmware_sim._jit import jit


@jit
def clarke(i_a, i_b):
    """Phase currents a, b (A) to stationary α, β (A): i_α = i_a, i_β = (i_a + 2 i_b)/√3."""
    F = type(i_a)
    return i_a, (i_a + F(2.0) * i_b) / F(np.sqrt(3.0))


@jit
def inverse_clarke(x_alpha, x_beta):
    """Stationary α, β to phases a, b: x_a = x_α, x_b = -x_α/2 + (√3/2) x_β."""
    F = type(x_alpha)
    return x_alpha, -F(0.5) * x_alpha + F(np.sqrt(3.0) / 2.0) * x_beta


@jit
def park_cs(x_alpha, x_beta, c, s):
    """Stationary α, β to rotor d, q, given c = cos θ_e and s = sin θ_e."""
    return c * x_alpha + s * x_beta, -s * x_alpha + c * x_beta


@jit
def inverse_park_cs(x_d, x_q, c, s):
    """Rotor d, q to stationary α, β, given c = cos θ_e and s = sin θ_e."""
    return c * x_d - s * x_q, s * x_d + c * x_q


@jit
def park(x_alpha, x_beta, theta_e):
    """Stationary α, β to rotor d, q at electrical angle θ_e (rad)."""
    return park_cs(x_alpha, x_beta, np.cos(theta_e), np.sin(theta_e))


@jit
def inverse_park(x_d, x_q, theta_e):
    """Rotor d, q at electrical angle θ_e (rad) to stationary α, β."""
    return inverse_park_cs(x_d, x_q, np.cos(theta_e), np.sin(theta_e))


@jit
def wrap_angle(theta):
    """Wrap an angle (rad) into [0, 2π), so float32 keeps its resolution over long runs."""
    F = type(theta)
    two_pi = F(2.0 * np.pi)
    wrapped = theta - two_pi * np.floor(theta / two_pi)
    if wrapped >= two_pi:  # rounding can land exactly on 2π
        wrapped = wrapped - two_pi
    return wrapped


@jit
def limit_magnitude(x_1, x_2, limit):
    """Scale the vector (x_1, x_2) down to magnitude ``limit`` if it is longer; returns the pair."""
    F = type(x_1)
    mag = np.sqrt(x_1 * x_1 + x_2 * x_2)
    if mag > limit and mag > F(0.0):
        scale = limit / mag
        return x_1 * scale, x_2 * scale
    return x_1, x_2
