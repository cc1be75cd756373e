"""The tick's hoisted helpers give the values of the code they replaced, bit for bit.

The reference functions below are frozen copies of the plant kernels as they were before their per-call
terms were hoisted out of the tick (plant/model.py ``dq_current_step``, ``_advance_exact``, ``plant_integrate``
and ``plant_advance_cs``). Every comparison is on the bytes of the float64 results (``==`` would let
0.0 / -0.0 and NaN payloads slip through), for the compiled kernels and their ``py_func``.
"""

import numba
import numpy as np
import pytest

from firmware_sim.mcu.layout import PLANT_EXACT, PLANT_PARAM_DTYPE, PLANT_RK4, PLANT_STATE_DTYPE
from firmware_sim.plant import model
from firmware_sim.plant.inverter import phase_currents, switching_advance, switching_advance_cs, switching_segments
from firmware_sim.plant.model import (
    EXACT_MAX_COUPLING_STEP,
    EXACT_MAX_SUBSTEPS,
    _advance_rk4,
    dq_current_step,
    dq_current_step_pre,
    electromagnetic_torque,
    exact_constants,
    exact_natural_frequency,
    exact_plant_terms,
    exact_substeps,
    exact_substeps_at,
    load_torque,
    plant_integrate,
    plant_integrate_pre,
    plant_integrate_terms,
    plant_steps,
)
from firmware_sim.plant.motor import MotorPars

M = MotorPars()
_njit = numba.njit(error_model="numpy", fastmath=False)


def _bits(*values: float) -> bytes:
    return np.array(values, dtype=np.float64).tobytes()


# --- frozen reference: the kernels before the hoisting ---------------------------------------------------
@_njit
def _ref_dq_current_step(i_d, i_q, v_d, v_q, w_r, omega, R_s, L, psi_f, n_p, h):
    a = R_s / L
    phi = w_r * h
    c_phi = np.cos(phi)
    s_phi = np.sin(phi)
    turn = complex(c_phi, -s_phi)
    E = np.exp(-a * h) * turn
    inv_b = complex(a, -w_r) / (a * a + w_r * w_r)
    one_minus_E = 1.0 - E
    B = one_minus_E * inv_b
    h_minus_B = h - B
    if abs(phi) < 1e-4:
        W = complex(h * (1.0 - phi * phi / 6.0), -0.5 * h * phi)
    else:
        W = complex(s_phi / w_r, (c_phi - 1.0) / w_r)
    z = complex(i_d, i_q)
    w = complex(v_d, v_q) * (1.0 / R_s)
    G = complex(0.0, -n_p * psi_f / L)
    emf = (G * omega) * inv_b
    z0 = z * E + w * (turn - E) + emf * one_minus_E
    G_over_b = G * inv_b
    z_alpha = G_over_b * h_minus_B
    mean0 = (z * B + w * (W - B) + emf * h_minus_B).imag / h
    mean_alpha = (G_over_b * (0.5 * h * h - h_minus_B * inv_b)).imag / h
    return z0.real, z0.imag, z_alpha.real, z_alpha.imag, mean0, mean_alpha


@_njit
def _ref_advance_exact(ps, pp, v_alpha, v_beta, pwm_on, h, cos_e, sin_e):
    n_p = pp.n_p
    t = ps.t
    theta_e = n_p * ps.theta_m
    T_L0 = load_torque(t, theta_e, pp.load_base, pp.sine_amp, pp.sine_freq, pp.sine_t0, pp.cog_order_1,
                       pp.cog_amp_1, pp.cog_order_2, pp.cog_amp_2)
    w0 = ps.omega
    w_mid = w0 + 0.5 * h * (electromagnetic_torque(ps.i_q, pp.psi_f, n_p) - T_L0 - pp.B * w0) / pp.J
    T_L1 = load_torque(t + h, n_p * (ps.theta_m + h * w_mid), pp.load_base, pp.sine_amp, pp.sine_freq, pp.sine_t0,
                       pp.cog_order_1, pp.cog_amp_1, pp.cog_order_2, pp.cog_amp_2)
    K_t = electromagnetic_torque(1.0, pp.psi_f, n_p)
    if pwm_on:
        v_d, v_q = cos_e * v_alpha + sin_e * v_beta, -sin_e * v_alpha + cos_e * v_beta
        d0, q0, d_a, q_a, mean0, mean_a = _ref_dq_current_step(ps.i_d, ps.i_q, v_d, v_q, n_p * w_mid, w0, pp.R_s,
                                                               pp.L, pp.psi_f, n_p, h)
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


@_njit
def _ref_exact_substeps(T_s, n_p, psi_f, J, L):
    w_n = n_p * psi_f * np.sqrt(1.5 / (J * L))
    steps = np.ceil(T_s * w_n / EXACT_MAX_COUPLING_STEP)
    if not steps < EXACT_MAX_SUBSTEPS:
        return EXACT_MAX_SUBSTEPS
    return int(steps)


@_njit
def _ref_switching_advance(ps, pp, v_alpha, v_beta, segments):
    i_a, i_b, i_c = phase_currents(ps.i_d, ps.i_q, pp.n_p * ps.theta_m)
    n = switching_segments(v_alpha, v_beta, i_a, i_b, i_c, pp.v_dc, pp.T_s, pp.dead_time, pp.device_drop,
                           segments)
    h_max = pp.T_s / pp.substeps
    for k in range(n):
        duration = segments[k, 0]
        steps = max(1, int(np.ceil(duration / h_max - 1e-9)))
        theta_e = pp.n_p * ps.theta_m
        _ref_plant_integrate(ps, pp, segments[k, 1], segments[k, 2], True, duration, steps, np.cos(theta_e),
                             np.sin(theta_e))


@_njit
def _ref_plant_integrate(ps, pp, v_alpha, v_beta, pwm_on, T_s, n, cos_e, sin_e):
    if not pwm_on:
        ps.i_d = 0.0
        ps.i_q = 0.0
    exact = pp.integrator == PLANT_EXACT
    if exact:
        n = max(n, _ref_exact_substeps(T_s, pp.n_p, pp.psi_f, pp.J, pp.L))
    h = T_s / n
    t_end = ps.t + T_s
    for k in range(n):
        if exact:
            if k > 0:
                theta_e = pp.n_p * ps.theta_m
                cos_e = np.cos(theta_e)
                sin_e = np.sin(theta_e)
            _ref_advance_exact(ps, pp, v_alpha, v_beta, pwm_on, h, cos_e, sin_e)
        else:
            _advance_rk4(ps, pp, v_alpha, v_beta, pwm_on, h)
    two_pi = 2.0 * np.pi
    ps.theta_m = ps.theta_m - two_pi * np.floor(ps.theta_m / two_pi)
    ps.t = t_end
    ps.T_e = electromagnetic_torque(ps.i_q, pp.psi_f, pp.n_p)
    ps.T_L = load_torque(t_end, pp.n_p * ps.theta_m, pp.load_base, pp.sine_amp, pp.sine_freq, pp.sine_t0,
                         pp.cog_order_1, pp.cog_amp_1, pp.cog_order_2, pp.cog_amp_2)


# --- the new kernels against it -------------------------------------------------------------------------
def _dq_cases(rng: np.random.Generator, count: int):
    for _ in range(count):
        scale = rng.choice([1.0, 0.3, 0.01])  # plant shifts down to 1 % of L
        yield (rng.normal(0, 10), rng.normal(0, 10), rng.normal(0, 150), rng.normal(0, 150),
               rng.choice([0.0, 1e-3, rng.normal(0, 2000)]), rng.normal(0, 300), M.R_s * rng.uniform(0.5, 2),
               M.L * scale, M.psi_f * rng.uniform(0.8, 1.2), float(M.n_p), 1e-4 / rng.choice([1, 3, 60]))


def test_dq_current_step_pre_is_the_old_dq_current_step() -> None:
    rng = np.random.default_rng(5)
    for args in _dq_cases(rng, 400):
        i_d, i_q, v_d, v_q, w_r, omega, R_s, L, psi_f, n_p, h = args
        a = R_s / L
        pre = (i_d, i_q, v_d, v_q, w_r, omega, h, a, np.exp(-a * h), a * a, 1.0 / R_s, -n_p * psi_f / L,
               0.5 * h * h)
        want = _bits(*_ref_dq_current_step(*args))
        assert _bits(*dq_current_step(*args)) == want
        assert _bits(*dq_current_step.py_func(*args)) == want
        assert _bits(*dq_current_step_pre(*pre)) == want
        assert _bits(*dq_current_step_pre.py_func(*pre)) == want


def test_a_wrong_constant_changes_dq_current_step_pre() -> None:
    """The identity test above can fail: one ulp in a hoisted constant shows in the result."""
    args = next(_dq_cases(np.random.default_rng(1), 1))
    i_d, i_q, v_d, v_q, w_r, omega, R_s, L, psi_f, n_p, h = args
    a = R_s / L
    decay = np.nextafter(np.exp(-a * h), 2.0)
    got = dq_current_step_pre(i_d, i_q, v_d, v_q, w_r, omega, h, a, decay, a * a, 1.0 / R_s, -n_p * psi_f / L,
                              0.5 * h * h)
    assert _bits(*got) != _bits(*_ref_dq_current_step(*args))


def _plant(integrator: int, L_scale: float, J_scale: float, substeps: int, rng: np.random.Generator):
    pp = np.zeros(1, PLANT_PARAM_DTYPE)
    ps = np.zeros(1, PLANT_STATE_DTYPE)
    p = pp[0]
    p["R_s"], p["L"], p["psi_f"], p["n_p"] = M.R_s * 1.2, M.L * L_scale, M.psi_f, M.n_p
    p["J"], p["B"], p["v_dc"], p["substeps"], p["T_s"] = M.J * J_scale, M.B, 400.0, substeps, 1e-4
    p["integrator"], p["load_base"] = integrator, 1.5
    p["sine_amp"], p["sine_freq"], p["sine_t0"] = 0.4, 30.0, 0.0
    p["cog_order_1"], p["cog_amp_1"], p["cog_order_2"], p["cog_amp_2"] = 6.0, 0.05, 12.0, 0.02
    s = ps[0]
    s["i_d"], s["i_q"], s["omega"], s["theta_m"] = rng.normal(0, 3), rng.normal(0, 10), rng.normal(0, 200), 1.0
    return pp, ps


@pytest.mark.parametrize("integrator", [PLANT_EXACT, PLANT_RK4])
@pytest.mark.parametrize(("L_scale", "J_scale"), [(1.0, 1.0), (0.01, 0.01)])  # stiff: many exact steps
@pytest.mark.parametrize("substeps", [1, 3])
def test_plant_integrate_and_its_pre_form_are_the_old_plant_integrate(integrator, L_scale, J_scale,
                                                                      substeps) -> None:
    rng = np.random.default_rng(11)
    pp, ps = _plant(integrator, L_scale, J_scale, substeps, rng)
    ps_ref, ps_new, ps_pre = ps.copy(), ps.copy(), ps.copy()
    T_s = pp[0]["T_s"]
    n = plant_steps(pp[0], T_s, substeps)
    assert n == (max(substeps, exact_substeps(T_s, M.n_p, M.psi_f, pp[0]["J"], pp[0]["L"]))
                 if integrator == PLANT_EXACT else substeps)
    h = T_s / n
    c = exact_constants(pp[0], h)
    w_n = exact_natural_frequency(M.n_p, pp[0]["psi_f"], pp[0]["J"], pp[0]["L"])
    terms = exact_plant_terms(pp[0])
    ps_terms = ps.copy()
    for k in range(300):
        v_alpha, v_beta = rng.normal(0, 120, 2)
        pwm_on = k % 50 != 7
        theta_e = M.n_p * ps_ref[0]["theta_m"]
        cs = np.cos(theta_e), np.sin(theta_e)
        _ref_plant_integrate(ps_ref[0], pp[0], v_alpha, v_beta, pwm_on, T_s, substeps, *cs)
        plant_integrate(ps_new[0], pp[0], v_alpha, v_beta, pwm_on, T_s, substeps, *cs)
        plant_integrate_pre(ps_pre[0], pp[0], v_alpha, v_beta, pwm_on, T_s, n, h, c, *cs)
        plant_integrate_terms(ps_terms[0], pp[0], v_alpha, v_beta, pwm_on, T_s, substeps, *cs, w_n, terms)
        assert ps_new.tobytes() == ps_ref.tobytes()
        assert ps_pre.tobytes() == ps_ref.tobytes()
        assert ps_terms.tobytes() == ps_ref.tobytes()


def test_exact_constants_are_the_terms_the_exact_step_computed() -> None:
    rng = np.random.default_rng(2)
    pp, _ = _plant(PLANT_EXACT, 0.5, 2.0, 1, rng)
    p = pp[0]
    h = 1e-4 / 3
    a = p["R_s"] / p["L"]
    want = (electromagnetic_torque(1.0, p["psi_f"], p["n_p"]), a, np.exp(-a * h), a * a, 1.0 / p["R_s"],
            -p["n_p"] * p["psi_f"] / p["L"], 0.5 * h * h)
    assert _bits(*exact_constants(p, h)) == _bits(*want)
    assert _bits(*model.exact_constants.py_func(pp.view(np.recarray)[0], h)) == _bits(*want)


def test_exact_substeps_at_the_natural_frequency_is_the_old_exact_substeps() -> None:
    rng = np.random.default_rng(3)
    for _ in range(300):
        args = (1e-4 / rng.choice([1, 7]), float(M.n_p), M.psi_f * rng.uniform(0.5, 3),
                M.J * rng.choice([1, 0.01, 0.0]), M.L * rng.choice([1, 0.01, 1e-6]))
        want = _ref_exact_substeps(*args)
        assert exact_substeps(*args) == want
        assert exact_substeps_at(args[0], exact_natural_frequency(*args[1:])) == want


@pytest.mark.parametrize("integrator", [PLANT_EXACT, PLANT_RK4])
@pytest.mark.parametrize(("dead_time", "drop"), [(0.0, 0.0), (2e-6, 1.0)])
def test_switching_advance_and_its_cs_form_are_the_old_switching_advance(integrator, dead_time, drop) -> None:
    rng = np.random.default_rng(17)
    pp, ps = _plant(integrator, 0.3, 0.5, 2, rng)
    pp[0]["inverter"], pp[0]["dead_time"], pp[0]["device_drop"] = 1.0, dead_time, drop
    ps_ref, ps_new, ps_cs = ps.copy(), ps.copy(), ps.copy()
    seg = np.empty((7, 3))
    edges = np.empty(8)
    w_n = exact_natural_frequency(M.n_p, pp[0]["psi_f"], pp[0]["J"], pp[0]["L"])
    terms = exact_plant_terms(pp[0])
    for _ in range(200):
        v_alpha, v_beta = rng.normal(0, 150, 2)
        _ref_switching_advance(ps_ref[0], pp[0], v_alpha, v_beta, seg)
        switching_advance(ps_new[0], pp[0], v_alpha, v_beta, seg)
        theta_e = M.n_p * ps_cs[0]["theta_m"]
        switching_advance_cs(ps_cs[0], pp[0], v_alpha, v_beta, seg, edges, np.cos(theta_e), np.sin(theta_e), w_n,
                             terms)
        assert ps_new.tobytes() == ps_ref.tobytes()
        assert ps_cs.tobytes() == ps_ref.tobytes()
