"""The physical world in float64: surface PMSM d-q model (paper eqs. 1-3), load, average inverter.

State x = (i_d (A), i_q (A), ω (rad/s, mechanical), θ_m (rad, mechanical, wrapped to [0, 2π))).
The inverter holds the stationary-frame voltage (v_α, v_β) constant over a PWM period (zero-order
hold of an average-value inverter) and delivers at most V_dc/√3 (the SVPWM linear range); the
machine sees it in its own rotating frame, so the d-q voltage turns with the rotor within a tick.
"""

from __future__ import annotations

import numpy as np

from firmware_sim._jit import jit
from firmware_sim.control.transforms import limit_magnitude, park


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
def plant_advance(ps, pp, v_alpha, v_beta, pwm_on, T_s):
    """Integrate the plant record ``ps`` over T_s (s) with RK4 in ``pp.substeps`` steps.

    The inverter output (v_α, v_β) is limited to V_dc/√3 and held over the period. With the PWM off
    the bridge is open: the currents are zero (the back-EMF stays below V_dc, so no diode conducts)
    and the rotor coasts.
    """
    v_alpha, v_beta = limit_magnitude(v_alpha, v_beta, pp.v_dc / np.sqrt(3.0))
    plant_integrate(ps, pp, v_alpha, v_beta, pwm_on, T_s, int(pp.substeps))


@jit
def plant_integrate(ps, pp, v_alpha, v_beta, pwm_on, T_s, n):
    """Integrate ``ps`` over T_s (s) in n RK4 steps with (v_α, v_β) (V) held, unlimited (see plant_advance)."""
    if not pwm_on:
        ps.i_d = 0.0
        ps.i_q = 0.0
    h = T_s / n
    t = ps.t
    a, b, c, d = ps.i_d, ps.i_q, ps.omega, ps.theta_m
    for _ in range(n):
        k1a, k1b, k1c, k1d = _rhs(t, a, b, c, d, v_alpha, v_beta, pwm_on, pp)
        k2a, k2b, k2c, k2d = _rhs(t + 0.5 * h, a + 0.5 * h * k1a, b + 0.5 * h * k1b, c + 0.5 * h * k1c,
                                  d + 0.5 * h * k1d, v_alpha, v_beta, pwm_on, pp)
        k3a, k3b, k3c, k3d = _rhs(t + 0.5 * h, a + 0.5 * h * k2a, b + 0.5 * h * k2b, c + 0.5 * h * k2c,
                                  d + 0.5 * h * k2d, v_alpha, v_beta, pwm_on, pp)
        k4a, k4b, k4c, k4d = _rhs(t + h, a + h * k3a, b + h * k3b, c + h * k3c, d + h * k3d, v_alpha,
                                  v_beta, pwm_on, pp)
        a += h / 6.0 * (k1a + 2.0 * k2a + 2.0 * k3a + k4a)
        b += h / 6.0 * (k1b + 2.0 * k2b + 2.0 * k3b + k4b)
        c += h / 6.0 * (k1c + 2.0 * k2c + 2.0 * k3c + k4c)
        d += h / 6.0 * (k1d + 2.0 * k2d + 2.0 * k3d + k4d)
        t += h
    two_pi = 2.0 * np.pi
    ps.i_d, ps.i_q, ps.omega = a, b, c
    ps.theta_m = d - two_pi * np.floor(d / two_pi)
    ps.t = t
    theta_e = pp.n_p * ps.theta_m
    ps.T_e = electromagnetic_torque(ps.i_q, pp.psi_f, pp.n_p)
    ps.T_L = load_torque(t, theta_e, pp.load_base, pp.sine_amp, pp.sine_freq, pp.sine_t0, pp.cog_order_1,
                         pp.cog_amp_1, pp.cog_order_2, pp.cog_amp_2)
