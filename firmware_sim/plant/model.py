"""The physical world in float64: surface PMSM d-q model (paper eqs. 1-3), load, average inverter.

State x = (i_d (A), i_q (A), ω (rad/s, mechanical), θ_m (rad, mechanical, wrapped to [0, 2π))).
The inverter holds the stationary-frame voltage (v_α, v_β) constant over a PWM period (zero-order
hold of an average-value inverter) and delivers at most V_dc/√3 (the SVPWM linear range); the
machine sees it in its own rotating frame, so the d-q voltage turns with the rotor within a tick.
"""

from __future__ import annotations

import numpy as np

from firmware_sim._jit import jit
from firmware_sim.control.transforms import inverse_park, limit_magnitude, park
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


@jit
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
def stator_current_step(i_alpha, i_beta, v_alpha, v_beta, theta_e, w_e, R_s, L, psi_f, h):
    """Stationary-frame stator current after h (s), exact for a held voltage and a constant ω_e.

    With L_d = L_q the α-β equations are linear: L di/dt = v − R i − e(t), whose back-EMF
    e(t) = j ω_e ψ_f e^{j(θ_e + ω_e t)} turns at the constant electrical speed ω_e (rad/s). In complex
    notation (x = x_α + j x_β, a = R/L, E = e^{−a h})::

        i(h) = i(0)·E + (v/R)(1 − E) − (j ω_e ψ_f / L)·e^{jθ_e}·(e^{jω_e h} − E)/(a + jω_e)

    Returns (i_α, i_β) (A) at t = h.
    """
    a = R_s / L
    E = np.exp(-a * h)
    g = (1.0 - E) / R_s
    # q = (e^{jω_e h} − E)/(a + jω_e), in real arithmetic (a NaN, not an exception, if L = 0)
    x_re = np.cos(w_e * h) - E
    x_im = np.sin(w_e * h)
    den = a * a + w_e * w_e
    q_re = (x_re * a + x_im * w_e) / den
    q_im = (x_im * a - x_re * w_e) / den
    # the back-EMF term j·(ω_e ψ_f / L)·e^{jθ_e}·q
    k = w_e * psi_f / L
    c = np.cos(theta_e)
    s = np.sin(theta_e)
    p_re = c * q_re - s * q_im
    p_im = s * q_re + c * q_im
    return (i_alpha * E + v_alpha * g + k * p_im,
            i_beta * E + v_beta * g - k * p_re)


@jit
def viscous_speed_step(omega, torque_avg, J, B, h):
    """Speed (rad/s) after h (s) of J dω/dt = T − Bω with the torque T held at ``torque_avg`` (N·m).

    Exact for constant T: ω(h) = ω e^{−Bh/J} + T (1 − e^{−Bh/J})/B (→ T h/J for B = 0).
    """
    x = B * h / J
    if x == 0.0:
        return omega + torque_avg * h / J
    decay = np.exp(-x)
    return omega * decay - torque_avg * (np.expm1(-x) / B)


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
    w_n = n_p * psi_f * np.sqrt(1.5 / (J * L))
    steps = np.ceil(T_s * w_n / EXACT_MAX_COUPLING_STEP)
    if not steps < EXACT_MAX_SUBSTEPS:  # also NaN or inf (L or J zero: the state turns NaN, as it should)
        return EXACT_MAX_SUBSTEPS
    return int(steps)


@jit
def _advance_exact(ps, pp, v_alpha, v_beta, pwm_on, h):
    """One step of h (s): exact electrical step at a predicted mid-step speed, trapezoidal torque.

    1. ω_mid = ω + (h/2)·dω/dt at the start (the speed changes by < 1.3 rad/s per 100 µs tick at the
       current limit, so the error of freezing it is second order);
    2. currents from :func:`stator_current_step` with ω_e = n_p ω_mid (zero with the bridge open);
    3. speed from :func:`viscous_speed_step` with the mean of the start and end torques T_e − T_L
       (the load at the end evaluated at the predicted angle θ + h ω_mid);
    4. angle by the trapezoidal rule on ω.
    """
    n_p = pp.n_p
    t = ps.t
    theta_e = n_p * ps.theta_m
    T_L0 = load_torque(t, theta_e, pp.load_base, pp.sine_amp, pp.sine_freq, pp.sine_t0, pp.cog_order_1,
                       pp.cog_amp_1, pp.cog_order_2, pp.cog_amp_2)
    T_e0 = electromagnetic_torque(ps.i_q, pp.psi_f, n_p)
    w0 = ps.omega
    w_mid = w0 + 0.5 * h * (T_e0 - T_L0 - pp.B * w0) / pp.J
    theta_m_pred = ps.theta_m + h * w_mid
    if pwm_on:
        i_alpha, i_beta = inverse_park(ps.i_d, ps.i_q, theta_e)
        i_alpha, i_beta = stator_current_step(i_alpha, i_beta, v_alpha, v_beta, theta_e, n_p * w_mid, pp.R_s,
                                              pp.L, pp.psi_f, h)
        i_d, i_q = park(i_alpha, i_beta, n_p * theta_m_pred)
    else:
        i_d, i_q = 0.0, 0.0
    T_L1 = load_torque(t + h, n_p * theta_m_pred, pp.load_base, pp.sine_amp, pp.sine_freq, pp.sine_t0,
                       pp.cog_order_1, pp.cog_amp_1, pp.cog_order_2, pp.cog_amp_2)
    T_e1 = electromagnetic_torque(i_q, pp.psi_f, n_p)
    w1 = viscous_speed_step(w0, 0.5 * (T_e0 + T_e1 - T_L0 - T_L1), pp.J, pp.B, h)
    ps.i_d, ps.i_q, ps.omega = i_d, i_q, w1
    ps.theta_m = ps.theta_m + 0.5 * h * (w0 + w1)
    ps.t = t + h


@jit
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
    and the rotor coasts.
    """
    v_alpha, v_beta = limit_magnitude(v_alpha, v_beta, pp.v_dc / np.sqrt(3.0))
    plant_integrate(ps, pp, v_alpha, v_beta, pwm_on, T_s, int(pp.substeps))


@jit
def plant_integrate(ps, pp, v_alpha, v_beta, pwm_on, T_s, n):
    """Integrate ``ps`` over T_s (s) in n steps of ``pp.integrator`` (the exact one takes at least
    ``exact_substeps``) with (v_α, v_β) (V) held and not limited (see plant_advance)."""
    if not pwm_on:
        ps.i_d = 0.0
        ps.i_q = 0.0
    exact = pp.integrator == PLANT_EXACT
    if exact:
        n = max(n, exact_substeps(T_s, pp.n_p, pp.psi_f, pp.J, pp.L))
    h = T_s / n
    t_end = ps.t + T_s
    for _ in range(n):
        if exact:
            _advance_exact(ps, pp, v_alpha, v_beta, pwm_on, h)
        else:
            _advance_rk4(ps, pp, v_alpha, v_beta, pwm_on, h)
    two_pi = 2.0 * np.pi
    ps.theta_m = ps.theta_m - two_pi * np.floor(ps.theta_m / two_pi)
    ps.t = t_end
    ps.T_e = electromagnetic_torque(ps.i_q, pp.psi_f, pp.n_p)
    ps.T_L = load_torque(t_end, pp.n_p * ps.theta_m, pp.load_base, pp.sine_amp, pp.sine_freq, pp.sine_t0,
                         pp.cog_order_1, pp.cog_amp_1, pp.cog_order_2, pp.cog_amp_2)
