"""The MCU tick: sample, run FOC and the speed loop, update the PWM register, advance the plant.

One call of :func:`run_ticks` runs n ticks in compiled code. Within tick k (time t_k):

1. sample phase currents, angle and speed of the plant at t_k (ADC, encoder, noise);
2. the firmware computes a new voltage command from them (Clarke, Park, speed loop every
   ``speed_divider`` ticks, d/q current PI with decoupling and voltage-limit anti-windup, inverse
   Park with the angle advanced by ``delay_comp``·T_s·ω_e);
3. the plant integrates t_k → t_k + T_s with the voltage computed on tick k − 1: that is the
   one-tick computational delay of a real MCU, whose PWM registers take effect next period;
4. the PWM register takes the new command.

Steps 2 and 3 share no data (the plant uses the command of tick k − 1, the firmware only the samples of
step 1), so the code runs 3 before 2: the same values, with the two dependency chains overlapping in the CPU.
"""

from __future__ import annotations

import numpy as np

from firmware_sim._jit import jit, jit_inline
from firmware_sim.control.observer import adaptive_log_pole, load_observer_step, pole_gains
from firmware_sim.control.pi import pi_integrate_back_calculation, pi_output, speed_pi_step
from firmware_sim.control.smc import smc_speed_step
from firmware_sim.control.transforms import (
    clarke,
    inverse_clarke,
    inverse_park,
    inverse_park_cs,
    limit_magnitude,
    park,
    wrap_angle,
)
from firmware_sim.mcu.layout import (
    CTRL_PI,
    FAULT_DC_LINK_OVER_VOLTAGE,
    FAULT_DC_LINK_UNDER_VOLTAGE,
    FAULT_NONE,
    FAULT_OVER_CURRENT,
    FAULT_OVER_SPEED,
    FAULT_PLANT_DIVERGED,
)
from firmware_sim.mcu.rng import next_normal
from firmware_sim.mcu.sensors import adc_sample, encoder_count, encoder_speed
from firmware_sim.plant.inverter import INVERTER_SWITCHING, switching_advance_cs
from firmware_sim.plant.model import (
    exact_natural_frequency,
    exact_plant_terms,
    plant_integrate_pre,
    step_plan,
)


@jit
def check_protections(fp, i_d, i_q, omega, v_dc):
    """Fault code (0 = none) for the measured currents (A), speed (rad/s) and DC link (V)."""
    if np.sqrt(i_d * i_d + i_q * i_q) > fp.oc_trip:
        return FAULT_OVER_CURRENT
    if abs(omega) > fp.os_trip:
        return FAULT_OVER_SPEED
    if v_dc > fp.vdc_max:
        return FAULT_DC_LINK_OVER_VOLTAGE
    if v_dc < fp.vdc_min:
        return FAULT_DC_LINK_UNDER_VOLTAGE
    return FAULT_NONE


@jit
def load_feedforward(fp, fs):
    """Run the load-torque observer once; returns the torque to feed forward (N·m).

    T̂_L + τ_c·dT̂_L/dt, τ_c = 1/α_c: the lead inverts the current loop's first-order lag, so the
    produced torque follows T̂_L instead of T̂_L delayed by 1/α_c (fp.obs_lead = τ_c/T_speed).
    """
    T_prev = fs.T_hat
    m1, m2 = fp.obs_m1, fp.obs_m2
    if fp.obs_noise_floor > 0 and fs.obs_var > fp.obs_noise_floor * fp.obs_noise_floor:
        m1, m2 = pole_gains(adaptive_log_pole(fp.obs_log_p, fs.obs_var, fp.obs_noise_floor), fp.obs_a, fp.obs_g)
    fs.omega_hat, fs.T_hat, innovation = load_observer_step(fs.omega_hat, fs.T_hat, fs.i_q_obs, fs.omega, fs.i_q,
                                                            fp.obs_a, fp.obs_g, m1, m2, fp.K_t_hat)
    fs.obs_var += fp.obs_noise_gain * (innovation * innovation - fs.obs_var)
    fs.i_q_obs = fs.i_q
    return fs.T_hat + fp.obs_lead * (fs.T_hat - T_prev)


@jit
def torque_current(T_ref, T_max, K_t_hat, i_max):
    """Torque mode: i_q* (A) = clip(T*, ±T_max)/K̂_t, clipped to ±i_max. T*, T_max in N·m, K̂_t in N·m/A."""
    torque = T_ref
    if torque > T_max:
        torque = T_max
    elif torque < -T_max:
        torque = -T_max
    i = torque / K_t_hat
    if i > i_max:
        i = i_max
    elif i < -i_max:
        i = -i_max
    return i


@jit_inline
def speed_loop(fp, fs, omega_ref, omega_ref_rate):
    """Run the selected speed controller once; sets fs.i_q_ref (A), fs.speed_int and fs.s.

    With fp.dob set, the load-torque observer runs first and its T̂_L is fed forward: T̂_L/K̂_t (A) into
    the PI, T̂_L/Ĵ (rad/s²) into the SMC's F(ω, t).

    In torque mode (fs.torque_mode) the speed controller is bypassed: i_q* = :func:`torque_current`.
    The observer keeps running; the PI integrator tracks i_q* − K_p·e − T̂_L/K̂_t and the SMC's
    s-integral is held at 0, so a return to velocity mode starts from the current being applied (PI)
    or from a fresh sliding surface (SMC) instead of a wound-up integrator.
    """
    F = type(fp.T_s)
    e = omega_ref - fs.omega
    load = F(0.0)
    if fp.dob != 0:
        load = load_feedforward(fp, fs)
    if fs.torque_mode != 0:
        fs.i_q_ref = torque_current(fs.torque_ref, fp.torque_max, fp.K_t_hat, fp.i_max)
        fs.speed_int = fs.i_q_ref - fp.pi_kp * e - load / fp.K_t_hat if fp.ctrl_kind == CTRL_PI else F(0.0)
        fs.s = e
    elif fp.ctrl_kind == CTRL_PI:
        fs.i_q_ref, fs.speed_int = speed_pi_step(e, fs.speed_int, fp.pi_kp, fp.pi_ki, fp.T_speed, fp.i_max,
                                                 fp.pi_anti_windup != 0, load / fp.K_t_hat)
        fs.s = e
    else:
        feedforward = omega_ref_rate + fp.B_over_J * fs.omega + load * fp.inv_J_hat
        fs.i_q_ref, fs.speed_int, fs.s = smc_speed_step(
            e, fs.speed_int, feedforward, fp.c1, fp.c2, fp.c4, fp.c5, fp.eps, fp.k, fp.delta, fp.nu, fp.mu,
            fp.beta1, fp.beta2, fp.b, fp.dual_gain != 0, fp.T_speed, fp.gain_to_current, fp.i_max)


@jit_inline
def current_loop(fp, fs, v_dc):
    """d/q PI current control (i_d* = 0) with decoupling; sets the limited fs.v_d, fs.v_q (V)."""
    F = type(fp.T_s)
    w_e = F(fp.n_p) * fs.omega
    e_d = -fs.i_d
    e_q = fs.i_q_ref - fs.i_q
    u_d = pi_output(e_d, fs.int_d, fp.kp_cur) - w_e * fp.L_hat * fs.i_q
    u_q = pi_output(e_q, fs.int_q, fp.kp_cur) + w_e * (fp.L_hat * fs.i_d + fp.psi_hat)
    v_d, v_q = limit_magnitude(u_d, u_q, v_dc / F(np.sqrt(3.0)))
    fs.int_d = pi_integrate_back_calculation(fs.int_d, e_d, u_d, v_d, fp.kp_cur, fp.ki_cur, fp.T_s)
    fs.int_q = pi_integrate_back_calculation(fs.int_q, e_q, u_q, v_q, fp.kp_cur, fp.ki_cur, fp.T_s)
    fs.v_d = v_d
    fs.v_q = v_q


@jit_inline
def firmware_tick(fp, fs, i_a, i_b, theta_e, omega, v_dc, omega_ref, omega_ref_rate):
    """One firmware tick on sampled inputs (all in the firmware precision).

    i_a, i_b phase currents (A); θ_e electrical angle (rad); ω mechanical speed (rad/s); V_dc (V);
    ω* (rad/s) and dω*/dt (rad/s²). Leaves the next PWM command in fs.v_alpha, fs.v_beta.
    """
    F = type(fp.T_s)
    i_alpha, i_beta = clarke(i_a, i_b)
    fs.i_d, fs.i_q = park(i_alpha, i_beta, theta_e)
    fs.theta_e = theta_e
    fs.omega = omega
    fs.omega_ref = omega_ref
    if fs.fault == FAULT_NONE:
        fs.fault = check_protections(fp, fs.i_d, fs.i_q, omega, v_dc)
    if fs.fault != FAULT_NONE:
        fs.enabled = 0
    if fs.enabled == 0:
        fs.pwm_on = 0
        fs.int_d = F(0.0)
        fs.int_q = F(0.0)
        fs.speed_int = F(0.0)
        fs.i_q_ref = F(0.0)
        fs.s = F(0.0)
        fs.v_d = F(0.0)
        fs.v_q = F(0.0)
        fs.v_alpha = F(0.0)
        fs.v_beta = F(0.0)
        fs.div_count = 0
        fs.omega_hat = omega
        fs.T_hat = F(0.0)
        fs.i_q_obs = F(0.0)
        fs.obs_var = F(0.0)
        return
    fs.pwm_on = 1
    if fs.div_count == 0:
        speed_loop(fp, fs, omega_ref, omega_ref_rate)
    fs.div_count = (fs.div_count + 1) % fp.speed_divider
    current_loop(fp, fs, v_dc)
    theta_next = theta_e + fp.delay_comp * fp.T_s * F(fp.n_p) * omega
    fs.v_alpha, fs.v_beta = inverse_park(fs.v_d, fs.v_q, theta_next)


@jit
def run_ticks(n, drive_arr, omega_ref0, omega_ref_rate, load_nm, inputs, log):
    """Run n ticks of firmware + plant on the drive record. Returns the ticks run (< n if the plant diverged).

    ``drive_arr`` is a one-element array of ``layout.drive_record_dtype`` (firmware, plant, noise).
    Inputs: if ``inputs`` is empty, tick k (k = 0..n-1) uses the reference ω*_0 + (dω*/dt)·k·T_s
    (rad/s), the feed-forward dω*/dt (rad/s²) and the base load torque ``load_nm`` (N·m); otherwise
    ``inputs`` is an (n, 3) float64 table of those per tick (``layout.INPUT_COLUMNS``). Noise is drawn
    inside the loop from the drive's own generator (one speed and two phase-current normals per tick,
    when a standard deviation is set). ``log`` is either (n, len(LOG_COLUMNS)) float64, filled one row
    per tick, or empty.
    """
    rec = drive_arr[0]
    fp = rec.fp
    fs = rec.fs
    pp = rec.pp
    ps = rec.ps
    ns = rec.ns
    F = type(fp.T_s)
    tabled = inputs.shape[0] == n and n > 0
    noisy = ns.speed_std > 0.0 or ns.current_std > 0.0
    logging = log.shape[0] == n
    two_pi = 2.0 * np.pi
    segments = np.empty((7, 3))  # switching inverter: the period's constant-voltage intervals
    edges = np.empty(8)  # and its switching instants
    # pp is constant within a call (only pp.load_base changes, per tick): the plant step's plan once, for the
    # average inverter's whole tick and (w_n, terms) for the switching inverter's intervals
    v_limit = pp.v_dc / np.sqrt(3.0)
    w_n = exact_natural_frequency(pp.n_p, pp.psi_f, pp.J, pp.L)
    terms = exact_plant_terms(pp)
    n_steps, h, c_exact = step_plan(pp.integrator, pp.T_s, int(pp.substeps), w_n, terms)
    pp.load_base = load_nm
    for j in range(n):
        if tabled:
            ref = inputs[j, 0]
            rate = inputs[j, 1]
            pp.load_base = inputs[j, 2]
        else:
            ref = omega_ref0 + (omega_ref_rate * j) * pp.T_s
            rate = omega_ref_rate
        theta_e_true = pp.n_p * ps.theta_m
        cos_e = np.cos(theta_e_true)
        sin_e = np.sin(theta_e_true)
        i_alpha, i_beta = inverse_park_cs(ps.i_d, ps.i_q, cos_e, sin_e)
        i_a, i_b = inverse_clarke(i_alpha, i_beta)
        w = ps.omega
        n_speed = 0.0
        if noisy:
            # always three draws in this order, so the stream does not depend on which std is zero
            n_speed = next_normal(ns)
            i_a += ns.current_std * next_normal(ns)
            i_b += ns.current_std * next_normal(ns)
        if fp.enc_counts > 0:
            count = encoder_count(ps.theta_m, fp.enc_counts)
            theta_m = count * (two_pi / fp.enc_counts)
            if fs.div_count == 0:  # a speed-loop tick: M-method over one speed period
                period = (fp.speed_divider if fs.enabled != 0 else 1) * pp.T_s
                w_meas = encoder_speed(count, fs.enc_prev, fp.enc_counts, period)
                fs.enc_prev = count
            else:
                w_meas = float(fs.omega)
        else:
            theta_m = ps.theta_m
            w_meas = w
        if noisy:
            w_meas += ns.speed_std * n_speed
        theta_e = wrap_angle(F(pp.n_p * theta_m - two_pi * np.floor(pp.n_p * theta_m / two_pi)))
        i_a_adc = adc_sample(F(i_a), fp.adc_lsb, fp.adc_fs)
        i_b_adc = adc_sample(F(i_b), fp.adc_lsb, fp.adc_fs)
        if logging:  # the plant's and the inputs' columns, before the plant advances
            log[j, 0] = ps.t
            log[j, 1] = ref
            log[j, 2] = ps.omega
            log[j, 3] = w_meas
            log[j, 4] = ps.i_d
            log[j, 5] = ps.i_q
            log[j, 9] = ps.T_e
            log[j, 10] = ps.T_L
        # The plant advances on the command of tick k − 1 (ps.v_alpha, ps.v_beta, ps.pwm_on), so it does not
        # depend on this tick's firmware, which reads only the samples above: advancing it first changes no
        # value, and lets the CPU overlap the two long dependency chains.
        if pp.inverter == INVERTER_SWITCHING and ps.pwm_on != 0.0:
            switching_advance_cs(ps, pp, ps.v_alpha, ps.v_beta, segments, edges, cos_e, sin_e, w_n, terms)
        else:
            v_alpha, v_beta = limit_magnitude(ps.v_alpha, ps.v_beta, v_limit)  # as plant_advance_cs
            plant_integrate_pre(ps, pp, v_alpha, v_beta, ps.pwm_on != 0.0, pp.T_s, n_steps, h, c_exact, cos_e, sin_e)
        firmware_tick(fp, fs, i_a_adc, i_b_adc, theta_e, F(w_meas), F(pp.v_dc), F(ref), F(rate))
        if logging:
            log[j, 6] = fs.i_q_ref
            log[j, 7] = fs.v_d
            log[j, 8] = fs.v_q
            log[j, 11] = fs.s
            log[j, 12] = fs.T_hat
        ps.v_alpha = float(fs.v_alpha)
        ps.v_beta = float(fs.v_beta)
        ps.pwm_on = float(fs.pwm_on)
        fs.ticks += 1
        ps.t = fs.ticks * pp.T_s
        if not (np.isfinite(ps.omega) and np.isfinite(ps.i_d) and np.isfinite(ps.i_q)):
            fs.fault = FAULT_PLANT_DIVERGED
            fs.enabled = 0
            return j + 1
    return n
