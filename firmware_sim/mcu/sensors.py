"""Sampled measurements: the phase-current ADC and the incremental encoder."""

from __future__ import annotations

import numpy as np

from firmware_sim._jit import jit


@jit
def adc_sample(i, lsb, full_scale):
    """ADC reading of a current i (A): rounded to the step ``lsb`` (A) and clipped to ±full_scale.

    lsb = 0 means an ideal converter (only the clipping applies).
    """
    F = type(i)
    if i > full_scale:
        i = full_scale
    elif i < -full_scale:
        i = -full_scale
    if lsb > F(0.0):
        return np.floor(i / lsb + F(0.5)) * lsb
    return i


@jit
def encoder_count(theta_m, counts):
    """Encoder count (0..counts-1) of a mechanical angle θ_m in [0, 2π) (rad)."""
    c = int(theta_m * counts / (2.0 * np.pi))
    if c >= counts:
        c = counts - 1
    elif c < 0:
        c = 0
    return c


@jit
def encoder_speed(count, previous, counts, period):
    """Speed (rad/s) from two encoder counts ``period`` s apart (M-method, wrap-safe)."""
    delta = count - previous
    half = counts // 2
    if delta > half:
        delta -= counts
    elif delta < -half:
        delta += counts
    return delta * (2.0 * np.pi / counts) / period
