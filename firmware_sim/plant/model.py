"""The physical world in float64: surface PMSM d-q model (paper eqs. 1-3), load, average inverter.

State x = (i_d (A), i_q (A), ω (rad/s, mechanical), θ_m (rad, mechanical, wrapped to [0, 2π))).
The inverter holds the stationary-frame voltage (v_α, v_β) constant over a PWM period (zero-order
hold of an average-value inverter) and delivers at most V_dc/√3 (the SVPWM linear range); the
machine sees it in its own rotating frame, so the d-q voltage turns with the rotor within a tick.
"""

from __future__ import annotations

import numpy as np

from firmware_sim._jit import jit, jit_inline
from firmware_sim.control.transforms import limit_magnitude, park, park_cs
from firmware_sim.mcu.layout import PLANT_EXACT


@jit
def load_torque(t, theta_e, base, sine_amp, sine_freq, sine_t0, cog_order_1, cog_amp_1, cog_order_2,
                cog_amp_2):
    """Load torque T_L (N·m) at time t (s) and electrical angle θ_e (rad).

    base + sine_amp·sin(2π·sine_freq·(t − sine_t0)) (for t >= sine_t0) + Σ cog_amp·sin(order·θ_e).
    Cogging orders are electrical harmonics (6 and 12 by default).
    """
    torque = base
    if sine_amp != 0.0 and t >= sine_t0:
        torque += sine_amp * np.sin(2.0 * np.pi * sine_freq * (t - sine_t0))
    if cog_amp_1 != 0.0:
        torque += cog_amp_1 * np.sin(cog_order_1 * theta_e)
    if cog_amp_2 != 0.0:
        torque += cog_amp_2 * np.sin(cog_order_2 * theta_e)
    return torque


@jit
def electromagnetic_torque(i_q, psi_f, n_p):
    """T_e = 1.5·n_p·ψ_f·i_q (N·m), surface PMSM (L_d = L_q), paper eq. 2."""
    return 1.5 * n_p * psi_f * i_q


@jit
def pmsm_derivatives(i_d, i_q, omega, v_d, v_q, T_L, R_s, L, psi_f, n_p, J, B):
    """d/dt of (i_d, i_q, ω) for the surface PMSM (eqs. 1 and 3); dθ_m/dt = ω.

    di_d/dt = (v_d − R i_d + ω_e L i_q)/L,  di_q/dt = (v_q − R i_q − ω_e L i_d − ω_e ψ_f)/L,
    dω/dt = (T_e − T_L − Bω)/J, with ω_e = n_p ω.
    """
    w_e = n_p * omega
    did = (v_d - R_s * i_d + w_e * L * i_q) / L
    diq = (v_q - R_s * i_q - w_e * L * i_d - w_e * psi_f) / L
    dw = (electromagnetic_torque(i_q, psi_f, n_p) - T_L - B * omega) / J
    return did, diq, dw


@jit_inline
def _rhs(t, x_id, x_iq, x_w, x_th, v_alpha, v_beta, pwm_on, pp):
    theta_e = pp.n_p * x_th
    T_L = load_torque(t, theta_e, pp.load_base, pp.sine_amp, pp.sine_freq, pp.sine_t0, pp.cog_order_1,
                      pp.cog_amp_1, pp.cog_order_2, pp.cog_amp_2)
    v_d, v_q = park(v_alpha, v_beta, theta_e)
    did, diq, dw = pmsm_derivatives(x_id, x_iq, x_w, v_d, v_q, T_L, pp.R_s, pp.L, pp.psi_f, pp.n_p, pp.J,
                                    pp.B)
    if not pwm_on:
        did = 0.0
        diq = 0.0
    return did, diq, dw, x_w


@jit
def dq_current_step(i_d, i_q, v_d, v_q, w_r, omega, R_s, L, psi_f, n_p, h):
    """Exact d-q current response over a step of h (s) to a held voltage and a speed ramp.

    In the rotor frame, with z = i_d + j i_q, the held stationary voltage v seen as v·e^{−jθ(t)},
    θ(t) = θ_e + ω_r t, L_d = L_q = L, and the speed ω(t) = ω + α t in the back-EMF (eq. 1)::

        L dz/dt = v e^{−jθ(t)} − (R + jω_r L) z − j n_p ψ_f (ω + α t)

    ω_r (electrical rad/s) is the frozen speed of the frame rotation and cross-coupling. The response
    is linear in the unknown acceleration α (rad/s²), z = z_0 + α z_α. The voltage is given as
    v_d + j v_q = v e^{−jθ_e}, in the rotor frame at the start of the step. With a = R/L, b = a + jω_r,
    w = v e^{−jθ_e}/R, G = −j n_p ψ_f/L, E = e^{−bh}, B = (1 − E)/b, W = (1 − e^{−jω_r h})/(jω_r)::

        z_0(h) = z(0) E + w (e^{−jω_r h} − E) + (G ω/b)(1 − E)      z_α(h) = G (h − B)/b
        ∫z_0   = z(0) B + w (W − B) + (G ω/b)(h − B)                 ∫z_α   = G (h²/2 − (h − B)/b)/b

    Returns (i_d, i_q at h for α = 0; d(i_d, i_q)/dα at h; mean i_q over the step for α = 0;
    d(mean i_q)/dα), in A and A·s²/rad.
    """
    a = R_s / L
    return dq_current_step_pre(i_d, i_q, v_d, v_q, w_r, omega, h, a, np.exp(-a * h), a * a, 1.0 / R_s,
                               -n_p * psi_f / L, 0.5 * h * h)


@jit_inline
def dq_current_step_pre(i_d, i_q, v_d, v_q, w_r, omega, h, a, decay, a2, inv_R, g_im, half_h2):
    """:func:`dq_current_step` with the terms that depend only on the plant and h given: a = R_s/L,
    decay = exp(−a·h), a2 = a·a, inv_R = 1/R_s, g_im = −n_p·ψ_f/L, half_h2 = 0.5·h·h (as computed there).
    A tick's steps all share them (:func:`exact_constants`), so they are computed once per call of the tick."""
    phi = w_r * h
    c_phi = np.cos(phi)
    s_phi = np.sin(phi)
    turn = complex(c_phi, -s_phi)  # e^{−jω_r h}
    E = decay * turn
    inv_b = complex(a, -w_r) / (a2 + w_r * w_r)  # 1/b, so that no complex division is left
    one_minus_E = 1.0 - E
    B = one_minus_E * inv_b
    h_minus_B = h - B
    if abs(phi) < 1e-4:  # series of sin φ/φ and (1 − cos φ)/φ
        W = complex(h * (1.0 - phi * phi / 6.0), -0.5 * h * phi)
    else:
        W = complex(s_phi / w_r, (c_phi - 1.0) / w_r)
    z = complex(i_d, i_q)
    w = complex(v_d, v_q) * inv_R
    G = complex(0.0, g_im)
    emf = (G * omega) * inv_b
    z0 = z * E + w * (turn - E) + emf * one_minus_E
    G_over_b = G * inv_b
    z_alpha = G_over_b * h_minus_B
    mean0 = (z * B + w * (W - B) + emf * h_minus_B).imag / h
    mean_alpha = (G_over_b * (half_h2 - h_minus_B * inv_b)).imag / h
    return z0.real, z0.imag, z_alpha.real, z_alpha.imag, mean0, mean_alpha


EXACT_MAX_COUPLING_STEP = 0.25
"""Largest step of the exact integrator, in radians of the electromechanical natural frequency."""
EXACT_MAX_SUBSTEPS = 1024
"""Cap on the exact integrator's steps per tick."""


@jit
def exact_substeps(T_s, n_p, psi_f, J, L):
    """Steps per tick the exact integrator needs so that h·ω_n <= EXACT_MAX_COUPLING_STEP.

    It freezes the speed over a step, so it resolves the exchange between the back-EMF and the
    torque only if the step is short against ω_n = n_p ψ_f √(1.5/(J L)) (rad/s), the natural frequency
    of the loop ω → back-EMF → i_q → T_e → ω. The paper's motor has ω_n ≈ 570 rad/s: one step per
    100 µs tick; a plant shifted to 1 % of its L and J needs about 60.
    """
    return exact_substeps_at(T_s, exact_natural_frequency(n_p, psi_f, J, L))


@jit
def exact_natural_frequency(n_p, psi_f, J, L):
    """ω_n = n_p ψ_f √(1.5/(J L)) (rad/s) of :func:`exact_substeps`."""
    return n_p * psi_f * np.sqrt(1.5 / (J * L))


@jit
def exact_substeps_at(T_s, w_n):
    """:func:`exact_substeps` given ω_n = :func:`exact_natural_frequency` (rad/s)."""
    steps = np.ceil(T_s * w_n / EXACT_MAX_COUPLING_STEP)
    if not steps < EXACT_MAX_SUBSTEPS:  # also NaN or inf (L or J zero: the state turns NaN, as it should)
        return EXACT_MAX_SUBSTEPS
    return int(steps)


@jit
def _advance_exact(ps, pp, v_alpha, v_beta, pwm_on, h, cos_e, sin_e):
    """One step of h (s): exact electrical response, the speed ramp solved with it, trapezoidal angle.

    The speed is taken as a ramp ω + α t over the step. :func:`dq_current_step` gives the currents,
    and their mean, as linear functions of α; the mean torque balance
    J α = K_t·mean(i_q) − mean(T_L) − B (ω + α h/2) then fixes α (implicitly: the back-EMF ↔ torque
    loop cannot go unstable). cos_e, sin_e are of the electrical angle at the start. The frame rotation
    uses the speed predicted at mid-step from the start torque (a second-order effect). The load's end
    value is taken at the predicted angle.
    """
    _advance_exact_pre(ps, pp, v_alpha, v_beta, pwm_on, h, cos_e, sin_e, exact_constants(pp, h))


@jit
def exact_constants(pp, h):
    """The terms of an exact step of h (s) that depend only on the plant parameters ``pp`` and h:
    (K_t (N·m/A), a = R_s/L (1/s), exp(−a·h), a·a, 1/R_s (1/Ω), −n_p·ψ_f/L, 0.5·h·h (s²)), computed as
    :func:`_advance_exact` and :func:`dq_current_step` compute them."""
    return exact_constants_at(exact_plant_terms(pp), h)


@jit
def exact_plant_terms(pp):
    """The part of :func:`exact_constants` that does not depend on h: (K_t, a = R_s/L, a·a, 1/R_s, −n_p·ψ_f/L)."""
    a = pp.R_s / pp.L
    return electromagnetic_torque(1.0, pp.psi_f, pp.n_p), a, a * a, 1.0 / pp.R_s, -pp.n_p * pp.psi_f / pp.L


@jit
def exact_constants_at(terms, h):
    """:func:`exact_constants` given ``terms = exact_plant_terms(pp)``."""
    K_t, a, a2, inv_R, g_im = terms
    return K_t, a, np.exp(-a * h), a2, inv_R, g_im, 0.5 * h * h


@jit_inline
def _advance_exact_pre(ps, pp, v_alpha, v_beta, pwm_on, h, cos_e, sin_e, c):
    """:func:`_advance_exact` given ``c = exact_constants(pp, h)``."""
    K_t, a, decay, a2, inv_R, g_im, half_h2 = c
    n_p = pp.n_p
    t = ps.t
    theta_e = n_p * ps.theta_m
    T_L0 = load_torque(t, theta_e, pp.load_base, pp.sine_amp, pp.sine_freq, pp.sine_t0, pp.cog_order_1,
                       pp.cog_amp_1, pp.cog_order_2, pp.cog_amp_2)
    w0 = ps.omega
    w_mid = w0 + 0.5 * h * (electromagnetic_torque(ps.i_q, pp.psi_f, n_p) - T_L0 - pp.B * w0) / pp.J
    T_L1 = load_torque(t + h, n_p * (ps.theta_m + h * w_mid), pp.load_base, pp.sine_amp, pp.sine_freq, pp.sine_t0,
                       pp.cog_order_1, pp.cog_amp_1, pp.cog_order_2, pp.cog_amp_2)
    if pwm_on:
        v_d, v_q = park_cs(v_alpha, v_beta, cos_e, sin_e)
        d0, q0, d_a, q_a, mean0, mean_a = dq_current_step_pre(ps.i_d, ps.i_q, v_d, v_q, n_p * w_mid, w0, h, a, decay,
                                                              a2, inv_R, g_im, half_h2)
    else:
        d0, q0, d_a, q_a, mean0, mean_a = 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    alpha = ((K_t * mean0 - 0.5 * (T_L0 + T_L1) - pp.B * w0)
             / (pp.J - K_t * mean_a + 0.5 * pp.B * h))
    w1 = w0 + alpha * h
    ps.i_d = d0 + alpha * d_a
    ps.i_q = q0 + alpha * q_a
    ps.omega = w1
    ps.theta_m = ps.theta_m + 0.5 * h * (w0 + w1)
    ps.t = t + h


@jit_inline
def _advance_rk4(ps, pp, v_alpha, v_beta, pwm_on, h):
    """One classical RK4 step of h (s) on (i_d, i_q, ω, θ_m)."""
    t = ps.t
    a, b, c, d = ps.i_d, ps.i_q, ps.omega, ps.theta_m
    k1a, k1b, k1c, k1d = _rhs(t, a, b, c, d, v_alpha, v_beta, pwm_on, pp)
    k2a, k2b, k2c, k2d = _rhs(t + 0.5 * h, a + 0.5 * h * k1a, b + 0.5 * h * k1b, c + 0.5 * h * k1c,
                              d + 0.5 * h * k1d, v_alpha, v_beta, pwm_on, pp)
    k3a, k3b, k3c, k3d = _rhs(t + 0.5 * h, a + 0.5 * h * k2a, b + 0.5 * h * k2b, c + 0.5 * h * k2c,
                              d + 0.5 * h * k2d, v_alpha, v_beta, pwm_on, pp)
    k4a, k4b, k4c, k4d = _rhs(t + h, a + h * k3a, b + h * k3b, c + h * k3c, d + h * k3d, v_alpha,
                              v_beta, pwm_on, pp)
    ps.i_d = a + h / 6.0 * (k1a + 2.0 * k2a + 2.0 * k3a + k4a)
    ps.i_q = b + h / 6.0 * (k1b + 2.0 * k2b + 2.0 * k3b + k4b)
    ps.omega = c + h / 6.0 * (k1c + 2.0 * k2c + 2.0 * k3c + k4c)
    ps.theta_m = d + h / 6.0 * (k1d + 2.0 * k2d + 2.0 * k3d + k4d)
    ps.t = t + h


@jit
def plant_advance(ps, pp, v_alpha, v_beta, pwm_on, T_s):
    """Integrate the plant record ``ps`` over T_s (s) in ``pp.substeps`` steps of ``pp.integrator``.

    The inverter output (v_α, v_β) is limited to V_dc/√3 and held over the period. With the PWM off
    the bridge is open: the currents are zero (the back-EMF stays below V_dc, so no diode conducts)
    and the rotor coasts. With the exact integrator the steps are at least :func:`exact_substeps`.
    """
    theta_e = pp.n_p * ps.theta_m
    plant_advance_cs(ps, pp, v_alpha, v_beta, pwm_on, T_s, np.cos(theta_e), np.sin(theta_e))


@jit
def plant_advance_cs(ps, pp, v_alpha, v_beta, pwm_on, T_s, cos_e, sin_e):
    """:func:`plant_advance`, given cos and sin of the electrical angle n_p·θ_m at the start (the tick
    has them from sampling the currents)."""
    v_alpha, v_beta = limit_magnitude(v_alpha, v_beta, pp.v_dc / np.sqrt(3.0))
    plant_integrate(ps, pp, v_alpha, v_beta, pwm_on, T_s, int(pp.substeps), cos_e, sin_e)


@jit
def plant_integrate(ps, pp, v_alpha, v_beta, pwm_on, T_s, n, cos_e, sin_e):
    """Integrate ``ps`` over T_s (s) in n steps of ``pp.integrator`` (the exact one takes at least
    ``exact_substeps``) with (v_α, v_β) (V) held and not limited (see plant_advance); cos_e, sin_e of
    the electrical angle at the start. The switching inverter calls it once per switch interval."""
    plant_integrate_terms(ps, pp, v_alpha, v_beta, pwm_on, T_s, n, cos_e, sin_e,
                          exact_natural_frequency(pp.n_p, pp.psi_f, pp.J, pp.L), exact_plant_terms(pp))


@jit_inline
def plant_integrate_terms(ps, pp, v_alpha, v_beta, pwm_on, T_s, n, cos_e, sin_e, w_n, terms):
    """:func:`plant_integrate` given the terms that depend only on pp: w_n = :func:`exact_natural_frequency`
    and ``terms = exact_plant_terms(pp)`` (the switching inverter's intervals of one call share them)."""
    n, h, c = step_plan(pp.integrator, T_s, n, w_n, terms)
    plant_integrate_pre(ps, pp, v_alpha, v_beta, pwm_on, T_s, n, h, c, cos_e, sin_e)


@jit_inline
def step_plan(integrator, T_s, n, w_n, terms):
    """How :func:`plant_integrate` integrates over T_s (s) when asked for n steps: (steps, h = T_s/steps (s),
    the exact step's constants :func:`exact_constants_at` (zeros for RK4)). The exact integrator takes at
    least :func:`exact_substeps_at` steps. w_n = :func:`exact_natural_frequency`, ``terms`` =
    :func:`exact_plant_terms` of the plant. The one rule for the tick and the switching inverter's intervals."""
    if integrator == PLANT_EXACT:
        n = max(n, exact_substeps_at(T_s, w_n))
        h = T_s / n
        return n, h, exact_constants_at(terms, h)
    return n, T_s / n, (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


@jit
def plant_steps(pp, T_s, n):
    """Steps :func:`plant_integrate` takes over T_s (s) when asked for n (:func:`step_plan`)."""
    return step_plan(pp.integrator, T_s, n, exact_natural_frequency(pp.n_p, pp.psi_f, pp.J, pp.L),
                     exact_plant_terms(pp))[0]


@jit_inline
def plant_integrate_pre(ps, pp, v_alpha, v_beta, pwm_on, T_s, n, h, c, cos_e, sin_e):
    """:func:`plant_integrate` given its plan (n, h, c) = :func:`step_plan`: the tick computes it once per call
    (pp is constant within one)."""
    if not pwm_on:
        ps.i_d = 0.0
        ps.i_q = 0.0
    exact = pp.integrator == PLANT_EXACT
    t_end = ps.t + T_s
    for k in range(n):
        if exact:
            if k > 0:
                theta_e = pp.n_p * ps.theta_m
                cos_e = np.cos(theta_e)
                sin_e = np.sin(theta_e)
            _advance_exact_pre(ps, pp, v_alpha, v_beta, pwm_on, h, cos_e, sin_e, c)
        else:
            _advance_rk4(ps, pp, v_alpha, v_beta, pwm_on, h)
    two_pi = 2.0 * np.pi
    ps.theta_m = ps.theta_m - two_pi * np.floor(ps.theta_m / two_pi)
    ps.t = t_end
    ps.T_e = electromagnetic_torque(ps.i_q, pp.psi_f, pp.n_p)
    ps.T_L = load_torque(t_end, pp.n_p * ps.theta_m, pp.load_base, pp.sine_amp, pp.sine_freq, pp.sine_t0,
                         pp.cog_order_1, pp.cog_amp_1, pp.cog_order_2, pp.cog_amp_2)
