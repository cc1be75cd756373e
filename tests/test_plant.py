"""The float64 plant: equations, integrator accuracy, torque balance, open bridge."""

import numpy as np
import pytest

from firmware_sim.config import DriveCfg
from firmware_sim.drive import Drive, PlantShift
from firmware_sim.errors import ConfigError
from firmware_sim.mcu.layout import PLANT_EXACT, PLANT_PARAM_DTYPE, PLANT_RK4, PLANT_STATE_DTYPE
from firmware_sim.plant.model import (
    EXACT_MAX_SUBSTEPS,
    dq_current_step,
    exact_substeps,
    load_torque,
    plant_advance,
    pmsm_derivatives,
)
from firmware_sim.plant.motor import MotorPars

M = MotorPars()


def test_derivatives_are_eqs_1_to_3():
    i_d, i_q, w, v_d, v_q, T_L = 1.5, 12.0, 150.0, 20.0, 140.0, 2.0
    did, diq, dw = pmsm_derivatives(i_d, i_q, w, v_d, v_q, T_L, M.R_s, M.L, M.psi_f, M.n_p, M.J, M.B)
    w_e = M.n_p * w
    assert did == pytest.approx((v_d - M.R_s * i_d + w_e * M.L * i_q) / M.L)
    assert diq == pytest.approx((v_q - M.R_s * i_q - w_e * M.L * i_d - w_e * M.psi_f) / M.L)
    assert dw == pytest.approx((1.5 * M.n_p * M.psi_f * i_q - T_L - M.B * w) / M.J)
    assert M.K_t == pytest.approx(1.0962, abs=1e-4)


def test_load_torque_sums_base_sine_and_cogging():
    t, th = 0.35, 0.4
    got = load_torque(t, th, 3.0, 2.0, 5.0, 0.3, 6.0, 0.05, 12.0, 0.02)
    assert got == pytest.approx(3.0 + 2.0 * np.sin(2 * np.pi * 5.0 * 0.05) + 0.05 * np.sin(6 * th)
                                + 0.02 * np.sin(12 * th))
    assert load_torque(0.2, th, 3.0, 2.0, 5.0, 0.3, 6.0, 0.0, 12.0, 0.0) == 3.0  # sine not started


def _records(J=1e9):
    pp = np.zeros(1, PLANT_PARAM_DTYPE)
    ps = np.zeros(1, PLANT_STATE_DTYPE)
    p = pp[0]
    p["R_s"], p["L"], p["psi_f"], p["n_p"], p["J"], p["B"] = M.R_s, M.L, M.psi_f, M.n_p, J, M.B
    p["v_dc"], p["substeps"], p["T_s"] = 400.0, 4, 1e-4
    return pp, ps


@pytest.mark.parametrize("integrator", [PLANT_EXACT, PLANT_RK4])
def test_plant_matches_the_rl_step_response_at_standstill(integrator):
    """Locked rotor (huge J), constant v_q at θ = 0: i_q(t) = V/R (1 − exp(−t R/L))."""
    pp, ps = _records()
    pp[0]["integrator"] = integrator
    V = 10.0
    for _ in range(20):  # 2 ms ≈ 2.3 electrical time constants
        plant_advance(ps[0], pp[0], 0.0, V, True, 1e-4)
    tau = M.L / M.R_s
    expected = V / M.R_s * (1 - np.exp(-2e-3 / tau))
    assert ps[0]["i_q"] == pytest.approx(expected, rel=1e-7)
    assert abs(ps[0]["i_d"]) < 1e-9


def test_inverter_limits_voltage_to_the_svpwm_linear_range():
    pp, ps = _records()
    for _ in range(200):
        plant_advance(ps[0], pp[0], 0.0, 1000.0, True, 1e-4)
    assert ps[0]["i_q"] == pytest.approx(400.0 / np.sqrt(3) / M.R_s, rel=1e-3)


@pytest.mark.parametrize("integrator", [PLANT_EXACT, PLANT_RK4])
def test_open_bridge_zeroes_currents_and_the_rotor_coasts(integrator):
    pp, ps = _records(J=M.J)
    pp[0]["integrator"] = integrator
    ps[0]["omega"], ps[0]["i_q"] = 100.0, 5.0
    plant_advance(ps[0], pp[0], 0.0, 50.0, False, 1e-4)
    assert ps[0]["i_q"] == 0.0
    assert ps[0]["omega"] == pytest.approx(100.0 * np.exp(-M.B / M.J * 1e-4), rel=1e-9)


def test_steady_state_torque_balance():
    """At constant speed T_e = T_L + Bω (eq. 3 with dω/dt = 0).

    T_e is sampled at tick boundaries while i_q ripples inside a tick (the inverter holds the
    stationary-frame voltage): the sampled mean differs from the true mean by about 0.04 %.
    """
    d = Drive(controller="pi")
    d.enable()
    log = d.run(8000, 150.0, 0.0, 2.5, log=True)
    tail = log[-1000:]
    w = tail[:, 2]
    T_e, T_L = tail[:, 9], tail[:, 10]
    assert np.ptp(w) < 0.01
    assert T_e.mean() == pytest.approx(T_L.mean() + M.B * w.mean(), rel=1e-3)


def test_parameter_shift_changes_the_true_plant_only():
    d = Drive()
    d.set_plant_shift(PlantShift(R_s=2.0, J=1.5))
    assert d.plant_params[0]["R_s"] == pytest.approx(2 * M.R_s)
    assert d.plant_params[0]["J"] == pytest.approx(1.5 * M.J)
    assert d.fw_params[0]["gain_to_current"] == pytest.approx(M.J / M.K_t)
    assert d.fw_params[0]["ki_cur"] == pytest.approx(d.cfg.current_bandwidth * M.R_s, rel=1e-6)


def _ode_rk4(i_d, i_q, w, v_alpha, v_beta, theta_e, w_frame, alpha, h, steps=4000):
    """Reference for dq_current_step: eq. 1 in the rotor frame, θ(t) = θ_e + ω_r t, ω(t) = w + α t."""
    def f(t, x):
        th = theta_e + w_frame * t
        v_d = np.cos(th) * v_alpha + np.sin(th) * v_beta
        v_q = -np.sin(th) * v_alpha + np.cos(th) * v_beta
        speed = w + alpha * t
        return np.array([(v_d - M.R_s * x[0] + w_frame * M.L * x[1]) / M.L,
                         (v_q - M.R_s * x[1] - w_frame * M.L * x[0] - M.n_p * M.psi_f * speed) / M.L,
                         x[1]])  # the last one integrates i_q: its mean over the step
    x, dt = np.array([i_d, i_q, 0.0]), h / steps
    for k in range(steps):
        t = k * dt
        k1 = f(t, x)
        k2 = f(t + dt / 2, x + dt / 2 * k1)
        k3 = f(t + dt / 2, x + dt / 2 * k2)
        k4 = f(t + dt, x + dt * k3)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x[0], x[1], x[2] / h


@pytest.mark.parametrize("w_frame, w, alpha", [(0.0, 0.0, 0.0), (4 * 180.0, 180.0, 0.0), (4 * 180.0, 180.0, 900.0),
                                               (-4 * 250.0, -250.0, -3000.0), (4 * 1e-7, 1e-7, 50.0)])
def test_exact_current_step_solves_eq_1_for_a_held_voltage_and_a_speed_ramp(w_frame, w, alpha):
    h, theta = 1e-4, 0.7
    v_alpha, v_beta = 35.0, -120.0
    v_d, v_q = np.cos(theta) * v_alpha + np.sin(theta) * v_beta, -np.sin(theta) * v_alpha + np.cos(theta) * v_beta
    d0, q0, d_a, q_a, mean0, mean_a = dq_current_step(2.0, 9.0, v_d, v_q, w_frame, w, M.R_s, M.L, M.psi_f, M.n_p, h)
    ref_d, ref_q, ref_mean = _ode_rk4(2.0, 9.0, w, v_alpha, v_beta, theta, w_frame, alpha, h)
    assert d0 + alpha * d_a == pytest.approx(ref_d, abs=1e-9)
    assert q0 + alpha * q_a == pytest.approx(ref_q, abs=1e-9)
    assert mean0 + alpha * mean_a == pytest.approx(ref_mean, abs=1e-9)


def test_exact_plant_follows_rk4_x32_open_loop():
    """The default plant (exact, one step per tick) against RK4 × 32 on the same voltage sequence.

    Open loop nothing corrects the error, and the currents swing by tens of amperes per tick: the
    exact step (second order in the speed's coupling) stays within 0.1 % of the speed swing. (RK4 × 1
    does better here, 2e-5 rad/s; closed loop both sit far inside the report-metric bounds of
    tests/test_plant_accuracy.py, and the exact step is the cheaper and stays stable on stiff plants.)
    """
    states = []
    for integrator, substeps in ((PLANT_EXACT, 1), (PLANT_RK4, 32)):
        pp, ps = _records(J=M.J)
        pp[0]["integrator"], pp[0]["substeps"] = integrator, substeps
        pp[0]["load_base"], pp[0]["cog_amp_1"], pp[0]["cog_order_1"] = 1.5, 0.2, 6.0
        trace = []
        for k in range(3000):  # a rotating 80 V vector speeding up: the rotor follows, currents ripple
            angle = 1e-4 * k * 2 * np.pi * (5 + 0.02 * k)
            plant_advance(ps[0], pp[0], 80.0 * np.cos(angle), 80.0 * np.sin(angle), True, 1e-4)
            trace.append((ps[0]["omega"], ps[0]["i_q"]))
        states.append(np.array(trace))
    exact, ref = states
    swing = np.abs(ref[:, 0]).max()
    assert swing > 50.0  # it moved
    assert np.abs(exact[:, 0] - ref[:, 0]).max() < 1e-3 * swing
    assert np.abs(exact[:, 1] - ref[:, 1]).max() < 0.3


def test_exact_plant_sub_steps_a_stiff_plant_and_stays_with_rk4_x32():
    """At 1 % of L and J (the bench's DBC minimum) ω_n T_s ≈ 14: RK4 × 4 blows up, the exact plant sub-steps."""
    assert exact_substeps(1e-4, M.n_p, M.psi_f, M.J, M.L) == 1
    assert exact_substeps(1e-4, M.n_p, 2.55 * M.psi_f, 0.01 * M.J, 0.01 * M.L) > 20
    assert exact_substeps(1e-4, M.n_p, M.psi_f, M.J, 0.0) == EXACT_MAX_SUBSTEPS  # capped, then NaN
    peaks = {}
    for name, integrator, substeps in (("exact", "exact", 1), ("rk4x32", "rk4", 32)):
        d = Drive(cfg=DriveCfg(plant_integrator=integrator, plant_substeps=substeps))
        d.enable()
        d.run(2000, 100.0)
        d.set_plant_shift(PlantShift(R_s=0.01, L=0.01, psi_f=2.55, J=0.01, B=1e-9))
        log = d.run(3000, 100.0, log=True)
        assert np.isfinite(log).all()
        peaks[name] = np.abs(log[:, 5]).max()
    assert peaks["exact"] == pytest.approx(peaks["rk4x32"], rel=0.02)


def test_rk4_reference_is_still_available():
    d = Drive(cfg=DriveCfg(plant_integrator="rk4", plant_substeps=4))
    assert d.plant_params[0]["integrator"] == PLANT_RK4 and d.plant_params[0]["substeps"] == 4
    assert Drive().plant_params[0]["integrator"] == PLANT_EXACT
    with pytest.raises(ConfigError, match="plant_integrator"):
        DriveCfg(plant_integrator="euler")
