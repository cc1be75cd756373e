"""Switching two-level inverter: carrier-based space-vector PWM with dead time and device drop.

The average-value inverter of ``plant/model.py`` holds (v_α, v_β) over the PWM period. This one
holds the *switch states*: over each period the plant sees up to seven intervals of constant phase
voltages, and it is integrated interval by interval with the edges placed exactly.

Modulation (per period T_s, the firmware's tick): the phase references v_x of (v_α, v_β) get the
min-max zero-sequence v_0 = −(max v_x + min v_x)/2 (carrier-based SVPWM, linear up to
|v| = V_dc/√3), duty d_x = 1/2 + (v_x + v_0)/V_dc clipped to [0, 1]. The carrier is symmetric
(centre-aligned): the upper switch of phase x is commanded on from (1 − d_x)T_s/2 to (1 + d_x)T_s/2.
A period therefore starts and ends in the middle of the zero vector 000, where the ripple of every
phase current crosses its period mean: the ADC sampling at the tick instant reads the mean, as a
real drive's synchronous sampling does.

Dead time t_d: each switch turns on t_d after its complement turns off; meanwhile the diode set by
the current's sign conducts. For i_x > 0 the pole stays low for t_d after the commanded rising
edge, for i_x < 0 it stays high for t_d after the commanded falling edge, so the period-mean pole
voltage is d_x·V_dc − sign(i_x)·(t_d/T_s)·V_dc. Device drop V_f (IGBT and diode alike): the pole
voltage is s_x·V_dc − sign(i_x)·V_f. The current sign is taken at the start of the period.
The machine's star point floats, so the phase voltages are the pole voltages minus their mean.
"""

from __future__ import annotations

import numpy as np

from firmware_sim._jit import jit
from firmware_sim.control.transforms import inverse_clarke, inverse_park, inverse_park_cs
from firmware_sim.plant.model import exact_natural_frequency, exact_plant_terms, plant_integrate_terms

INVERTER_SWITCHING = 1.0
"""Plant parameter ``inverter`` for this model: the index of "switching" in ``config.INVERTERS``."""


@jit
def svpwm_duties(v_alpha, v_beta, v_dc):
    """Duty cycles (d_a, d_b, d_c) in [0, 1] of min-max-injection SVPWM for (v_α, v_β) (V) on V_dc (V)."""
    va, vb = inverse_clarke(v_alpha, v_beta)
    vc = -va - vb
    v0 = -0.5 * (max(va, vb, vc) + min(va, vb, vc))
    da = min(1.0, max(0.0, 0.5 + (va + v0) / v_dc))
    db = min(1.0, max(0.0, 0.5 + (vb + v0) / v_dc))
    dc = min(1.0, max(0.0, 0.5 + (vc + v0) / v_dc))
    return da, db, dc


@jit
def pole_edges(duty, current, T_s, dead_time):
    """(t_high, t_low) (s, within [0, T_s]) of one phase's pole with dead time, for the current's sign."""
    on = 0.5 * (1.0 - duty) * T_s
    off = 0.5 * (1.0 + duty) * T_s
    if duty <= 0.0:
        return T_s, T_s  # never high: no edge, no dead time
    if duty >= 1.0:
        return 0.0, T_s  # always high
    if current > 0.0:
        on = min(on + dead_time, off)
    elif current < 0.0 and duty < 1.0:
        off = min(off + dead_time, T_s)
    return on, off


@jit
def _sign(x):
    if x > 0.0:
        return 1.0
    if x < 0.0:
        return -1.0
    return 0.0


@jit
def switching_segments(v_alpha, v_beta, i_a, i_b, i_c, v_dc, T_s, dead_time, device_drop, out):
    """Fill ``out`` (7, 3) with (duration (s), v_α, v_β (V)) of each constant-voltage interval of the period.

    Returns the number of intervals. Phase currents i_a, i_b, i_c (A) set the dead-time and drop signs.
    """
    return switching_segments_into(v_alpha, v_beta, i_a, i_b, i_c, v_dc, T_s, dead_time, device_drop, out,
                                   np.empty(8))


@jit
def switching_segments_into(v_alpha, v_beta, i_a, i_b, i_c, v_dc, T_s, dead_time, device_drop, out, edges):
    """:func:`switching_segments` with its eight switching instants sorted in the scratch array ``edges``
    (float64, length 8) instead of a new one: the tick allocates nothing per period."""
    da, db, dc = svpwm_duties(v_alpha, v_beta, v_dc)
    on_a, off_a = pole_edges(da, i_a, T_s, dead_time)
    on_b, off_b = pole_edges(db, i_b, T_s, dead_time)
    on_c, off_c = pole_edges(dc, i_c, T_s, dead_time)
    edges[0], edges[1], edges[2], edges[3] = 0.0, on_a, off_a, on_b
    edges[4], edges[5], edges[6], edges[7] = off_b, on_c, off_c, T_s
    edges.sort()
    drop_a, drop_b, drop_c = device_drop * _sign(i_a), device_drop * _sign(i_b), device_drop * _sign(i_c)
    n = 0
    for k in range(7):
        t0, t1 = edges[k], edges[k + 1]
        if t1 - t0 <= 0.0:
            continue
        tm = 0.5 * (t0 + t1)
        pa = (v_dc if on_a <= tm < off_a else 0.0) - drop_a
        pb = (v_dc if on_b <= tm < off_b else 0.0) - drop_b
        pc = (v_dc if on_c <= tm < off_c else 0.0) - drop_c
        out[n, 0] = t1 - t0
        out[n, 1] = (2.0 * pa - pb - pc) / 3.0
        out[n, 2] = (pb - pc) / np.sqrt(3.0)
        n += 1
    return n


@jit
def period_mean_voltage(segments, n):
    """Time-weighted mean (v_α, v_β) (V) of the first n intervals of ``segments``."""
    T = 0.0
    a = 0.0
    b = 0.0
    for k in range(n):
        T += segments[k, 0]
        a += segments[k, 0] * segments[k, 1]
        b += segments[k, 0] * segments[k, 2]
    return a / T, b / T


@jit
def phase_currents(i_d, i_q, theta_e):
    """Phase currents (i_a, i_b, i_c) (A) of the d-q currents at electrical angle θ_e (rad)."""
    i_alpha, i_beta = inverse_park(i_d, i_q, theta_e)
    i_a, i_b = inverse_clarke(i_alpha, i_beta)
    return i_a, i_b, -i_a - i_b


@jit
def switching_advance(ps, pp, v_alpha, v_beta, segments):
    """Advance the plant over one PWM period T_s = pp.T_s on the switching inverter (bridge enabled).

    The period's intervals are integrated one after the other, each in steps of at most
    T_s/pp.substeps (at least one step per interval). ``segments`` is a (7, 3) float64 scratch array.
    """
    theta_e = pp.n_p * ps.theta_m
    switching_advance_cs(ps, pp, v_alpha, v_beta, segments, np.empty(8), np.cos(theta_e), np.sin(theta_e),
                         exact_natural_frequency(pp.n_p, pp.psi_f, pp.J, pp.L), exact_plant_terms(pp))


@jit
def switching_advance_cs(ps, pp, v_alpha, v_beta, segments, edges, cos_e, sin_e, w_n, terms):
    """:func:`switching_advance` given a float64 scratch ``edges`` of length 8, cos_e, sin_e of the electrical
    angle n_p·θ_m at the start (the tick has them from sampling the currents: the phase currents and the first
    interval use them) and the plant's w_n = exact_natural_frequency and terms = exact_plant_terms (constant
    within a call of the tick)."""
    i_alpha, i_beta = inverse_park_cs(ps.i_d, ps.i_q, cos_e, sin_e)  # as phase_currents
    i_a, i_b = inverse_clarke(i_alpha, i_beta)
    n = switching_segments_into(v_alpha, v_beta, i_a, i_b, -i_a - i_b, pp.v_dc, pp.T_s, pp.dead_time,
                                pp.device_drop, segments, edges)
    h_max = pp.T_s / pp.substeps
    for k in range(n):
        duration = segments[k, 0]
        steps = max(1, int(np.ceil(duration / h_max - 1e-9)))
        if k > 0:
            theta_e = pp.n_p * ps.theta_m
            cos_e = np.cos(theta_e)
            sin_e = np.sin(theta_e)
        plant_integrate_terms(ps, pp, segments[k, 1], segments[k, 2], True, duration, steps, cos_e, sin_e, w_n, terms)
