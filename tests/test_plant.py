"""The float64 plant: equations, integrator accuracy, torque balance, open bridge."""

import numpy as np
import pytest

from firmware_sim.drive import Drive, PlantShift
from firmware_sim.mcu.layout import PLANT_PARAM_DTYPE, PLANT_STATE_DTYPE
from firmware_sim.plant.model import load_torque, plant_advance, pmsm_derivatives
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


def test_rk4_matches_the_rl_step_response_at_standstill():
    """Locked rotor (huge J), constant v_q at θ = 0: i_q(t) = V/R (1 − exp(−t R/L))."""
    pp, ps = _records()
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


def test_open_bridge_zeroes_currents_and_the_rotor_coasts():
    pp, ps = _records(J=M.J)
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
