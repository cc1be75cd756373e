"""The load-torque observer: pole placement, convergence, steady-state exactness and bias, precision, DOB laws."""

import math

import numba
import numpy as np
import pytest

from firmware_sim.config import CONTROLLER_NAMES, DriveCfg
from firmware_sim.control.observer import (
    adaptive_log_pole,
    load_observer_step,
    observer_gains,
    pole_gains,
)
from firmware_sim.control.presets import speed_controller, split_observer
from firmware_sim.drive import Drive, PlantShift
from firmware_sim.errors import ConfigError
from firmware_sim.mcu.layout import LOG_COLUMNS
from firmware_sim.plant.motor import MotorPars
from host.scenario import load_scenario
from host.simulate import simulate

M = MotorPars()
T_S = 1e-4
COL = LOG_COLUMNS.index


def _exact_plant(n, load, i_q, omega0=100.0):
    """Speeds of J dω/dt = K_t i_q − Bω − T_L sampled every T_S (constant i_q and load)."""
    a = math.exp(-M.B * T_S / M.J)
    w = np.empty(n)
    w[0] = omega0
    for k in range(1, n):
        w[k] = a * w[k - 1] + (1 - a) / M.B * (M.K_t * i_q - load)
    return w


def _run_kernel(kernel, w, i_q, gains, float_type):
    F = float_type
    wh, Th, out = F(w[0]), F(0.0), []
    for wk in w[1:]:
        wh, Th, _ = kernel(wh, Th, F(i_q), F(wk), F(i_q), F(gains.a), F(gains.g), F(gains.m1), F(gains.m2),
                           F(M.K_t))
        out.append(float(Th))
    return np.array(out)


def test_gains_put_both_error_poles_at_exp_minus_bandwidth_times_period():
    for bw in (500.0, 4000.0, 20000.0):
        g = observer_gains(bw, T_S, M.J, M.B)
        phi = np.array([[g.a, -g.g], [0.0, 1.0]])
        err = phi @ (np.eye(2) - np.array([[g.m1], [g.m2]]) @ np.array([[1.0, 0.0]]))
        assert np.allclose(np.linalg.eigvals(err), math.exp(-bw * T_S), atol=1e-6), bw


@pytest.mark.parametrize("bandwidth", [1000.0, 4000.0])
def test_kernel_converges_to_a_constant_load_within_its_bandwidth_time_constants(bandwidth):
    """Exact model, load 3 N·m from the start: error (1 + ω_o t)e^(−ω_o t)·T_L; 2 % band at 5.83/ω_o."""
    gains = observer_gains(bandwidth, T_S, M.J, M.B)
    load, i_q = 3.0, 2.0
    n = int(40 / (bandwidth * T_S)) + 2
    est = _run_kernel(load_observer_step.py_func, _exact_plant(n, load, i_q), i_q, gains, np.float64)
    t = np.arange(1, n) * T_S
    k_band = int(np.ceil(5.83 / bandwidth / T_S))
    assert np.all(np.abs(est[k_band:] - load) < 0.02 * load)
    # ... and not much earlier: at one time constant it has covered about 1 − 2/e of the step
    k_tau = int(round(1 / bandwidth / T_S))
    assert est[k_tau - 1] == pytest.approx(load * (1 - 2 / math.e), rel=0.25)
    assert est[-1] == pytest.approx(load, rel=1e-9)
    # the discrete response is the double pole's: |error| <= (1 + ω_o t)e^(−ω_o t) T_L (+ one step)
    assert np.all(np.abs(est - load) <= load * (1 + bandwidth * (t - T_S)) * np.exp(-bandwidth * (t - T_S)) + 1e-9)


def test_compiled_float32_kernel_agrees_with_float64():
    gains = observer_gains(4000.0, T_S, M.J, M.B)
    w = _exact_plant(200, 3.0, 2.0)
    e64 = _run_kernel(load_observer_step.py_func, w, 2.0, gains, np.float64)
    e32 = _run_kernel(load_observer_step, w, 2.0, gains, np.float32)
    assert np.max(np.abs(e32 - e64)) < 0.02  # 100 rad/s in float32 carries ~1e-5 rad/s of rounding
    sigs = [s for s in load_observer_step.nopython_signatures if s.args[0] == numba.float32]
    assert sigs and all(t == numba.float32 for s in sigs for t in s.return_type.types)


def test_adaptive_bandwidth_falls_as_the_noise_floor_over_the_innovation_rms():
    log_p = -0.4
    assert adaptive_log_pole(log_p, 0.0, 0.1) == log_p  # quiet: full bandwidth
    assert adaptive_log_pole(log_p, 0.01, 0.1) == log_p  # at the floor
    assert adaptive_log_pole(log_p, 1.0, 0.1) == pytest.approx(log_p * 0.1)  # RMS 1 rad/s: a tenth
    assert adaptive_log_pole(log_p, 1e6, 0.1) == pytest.approx(log_p / 20)  # never below ω_max/20
    assert adaptive_log_pole(log_p, 1.0, 0.0) == log_p  # floor 0: fixed bandwidth
    m1, m2 = pole_gains(log_p, 0.99, 0.03)
    assert (m1, m2) == pytest.approx((1 - math.exp(-0.8) / 0.99, -(1 - math.exp(-0.4)) ** 2 / 0.03))


def _steady_drive(controller="ptasmsc-v2-dob", shift: PlantShift | None = None, **cfg):
    d = Drive(cfg=DriveCfg(**cfg), controller=controller)
    d.enable()
    d.set_plant_shift(shift or PlantShift())
    return d


@pytest.mark.parametrize("bandwidth", [2000.0, 4000.0])
def test_closed_loop_estimate_converges_to_a_load_step_within_its_time_constants(bandwidth):
    d = _steady_drive(observer_bandwidth_rad_s=bandwidth)
    d.run(3000, 200.0)
    log = d.run(200, 200.0, load_nm=3.0, log=True)
    est = log[:, COL("T_L_hat")]  # row k: the estimate from the speed sampled at tick k (the load acts from row 0)
    k_band = int(np.ceil(5.83 / bandwidth / T_S)) + 1
    assert np.all(np.abs(est[k_band:] - 3.0) < 0.02 * 3.0)
    assert abs(est[int(0.5 / bandwidth / T_S)] - 3.0) > 0.2 * 3.0  # not faster than its bandwidth


def test_estimate_is_exact_in_steady_state_with_nominal_parameters():
    """Ideal ADC, float64: within 5 mN·m (the in-tick current ripple of the zero-order-hold inverter) and constant."""
    d = _steady_drive(precision="float64", adc_bits=0)
    d.run(3000, 200.0)
    log = d.run(3000, 200.0, load_nm=3.0, log=True)
    est = log[-1000:, COL("T_L_hat")]
    assert abs(est.mean() - 3.0) < 5e-3
    assert est.std() < 1e-9
    d32 = _steady_drive()  # float32 firmware, 12-bit ADC
    d32.run(3000, 200.0)
    est32 = d32.run(3000, 200.0, load_nm=3.0, log=True)[-1000:, COL("T_L_hat")]
    assert abs(est32.mean() - 3.0) < 0.01


def test_viscous_friction_shift_biases_the_estimate_by_delta_b_times_omega():
    d = _steady_drive(shift=PlantShift(B=2.0))
    log = d.run(5000, 200.0, load_nm=1.0, log=True)
    bias = log[-1000:, COL("T_L_hat")].mean() - 1.0
    assert bias == pytest.approx((2.0 - 1.0) * M.B * 200.0, rel=0.01)


@pytest.mark.parametrize("controller", ["pi-dob", "ptasmsc-v2-dob"])
def test_inertia_shift_biases_the_estimate_by_delta_j_times_acceleration(controller):
    d = _steady_drive(controller, shift=PlantShift(J=1.5))
    d.run(2000, 50.0)
    n, alpha = 3000, 500.0
    ref = 50.0 + alpha * np.arange(n) * T_S
    log = d.run(n, ref, np.full(n, alpha), log=True)[1000:]
    accel = np.polyfit(log[:, 0], log[:, COL("omega")], 1)[0]
    assert accel == pytest.approx(alpha, rel=0.01)
    assert log[:, COL("T_L_hat")].mean() == pytest.approx(0.5 * M.J * accel, rel=0.01)


def test_float32_and_float64_firmware_agree_on_the_dob_load_step():
    sc = load_scenario("scenarios/case4_load_step.toml")
    r32 = simulate(sc, "ptasmsc-v2-dob")
    r64 = simulate(sc, "ptasmsc-v2-dob", {"precision": "float64"})
    for key in ("speed_drop_rad_s", "iae"):
        assert r32.metrics[key] == pytest.approx(r64.metrics[key], rel=0.02), key
    assert np.max(np.abs(np.asarray(r32.series["T_L_hat"]) - np.asarray(r64.series["T_L_hat"]))) < 0.05


def test_dob_cuts_the_case4_drop_at_least_threefold_and_stays_stable_with_noise_and_shifts():
    case4 = load_scenario("scenarios/case4_load_step.toml")
    base, dob = (simulate(case4, c).metrics["speed_drop_rad_s"] for c in ("ptasmsc-v2", "ptasmsc-v2-dob"))
    assert dob * 3.0 <= base
    case6d = load_scenario("scenarios/case6d_noise_shift.toml")
    std = {c: simulate(case6d, c).metrics["tracking_std_rad_s"] for c in ("ptasmsc-v2", "ptasmsc-v2-dob")}
    assert std["ptasmsc-v2-dob"] <= 1.5 * std["ptasmsc-v2"]
    for name in ("pi-dob", "ptsmc-dob", "ptasmsc-v2-dob"):
        r = simulate(case6d, name)
        assert r.metrics["tracking_std_rad_s"] < 0.3, name  # stable across the R_s ×2, J ×1.5 shift


def test_dob_names_map_to_their_base_laws_and_observer_settings_are_checked():
    assert [split_observer(n) for n in ("ptsmc-dob", "ptasmsc-v2", "pi-dob")] == [
        ("ptsmc", True), ("ptasmsc-v2", False), ("pi", True)]
    for name in CONTROLLER_NAMES:
        base, dob = split_observer(name)
        assert speed_controller(name, M, DriveCfg()) == speed_controller(base, M, DriveCfg())
        assert Drive(controller=name).fw_params[0]["dob"] == int(dob)
    with pytest.raises(ConfigError, match="observer_bandwidth_rad_s"):
        DriveCfg(observer_bandwidth_rad_s=0.0)
    with pytest.raises(ConfigError, match="observer_noise_floor_rad_s"):
        DriveCfg(observer_noise_floor_rad_s=-1.0)


@pytest.mark.parametrize("controller", ["pi-dob", "ptasmsc-v2-dob"])
def test_current_and_voltage_saturation_do_not_wind_the_observer_up(controller):
    """200 → 300 rad/s under 2 N·m: i_q* at the limit, i_q up to ~30 A behind it; T̂_L stays on T_L."""
    d = _steady_drive(controller)
    d.run(3000, 200.0, load_nm=2.0)
    log = d.run(3000, 300.0, load_nm=2.0, log=True)
    lag = np.abs(log[:, COL("i_q_ref")] - log[:, COL("i_q")])
    assert lag.max() > 20.0 and np.abs(log[:, COL("i_q_ref")]).max() == pytest.approx(35.0, abs=1e-3)
    assert np.abs(log[:, COL("T_L_hat")] - 2.0).max() < 0.1  # fed i_q* it would be off by K_t·20 A = 22 N·m
    assert log[-1, COL("omega")] == pytest.approx(300.0, abs=0.05)
