"""Record layouts of the firmware and plant state, as numpy structured dtypes.

The compiled tick works on one-element structured arrays (records): readable field names inside
numba code, no Python objects in the hot loop. Firmware records use the firmware precision
(float32 by default), plant records always float64.
"""

from __future__ import annotations

import numpy as np

CTRL_PI = 0
"""Speed controller kind: PI."""
CTRL_SMC = 1
"""Speed controller kind: predefined-time sliding mode (PTSMC / PTASMSC)."""

FAULT_NONE = 0
FAULT_OVER_CURRENT = 1
FAULT_OVER_SPEED = 2
FAULT_DC_LINK_OVER_VOLTAGE = 3
FAULT_DC_LINK_UNDER_VOLTAGE = 4
FAULT_COMMAND_TIMEOUT = 5
FAULT_INTERNAL_OVERRUN = 6
FAULT_PLANT_DIVERGED = 7

_FW_PARAM_FLOATS = (
    "T_s",              # tick period (s)
    "T_speed",          # speed-loop period (s)
    "kp_cur",           # current PI proportional gain (V/A)
    "ki_cur",           # current PI integral gain (V/(A·s))
    "L_hat", "psi_hat",  # decoupling model (H, V·s)
    "i_max",            # |i_q*| limit (A)
    "gain_to_current",  # Ĵ/K̂_t (A·s²/rad)
    "B_over_J",         # B̂/Ĵ (1/s), speed feed-forward of the SMC law
    "pi_kp", "pi_ki",   # speed PI (A·s/rad, A/rad)
    "c1", "c2", "c4", "c5", "eps", "k", "delta", "nu", "mu", "beta1", "beta2", "b",
    "adc_lsb",          # ADC step (A); 0 = ideal
    "adc_fs",           # ADC range ±(A)
    "oc_trip", "os_trip", "vdc_max", "vdc_min",
    "delay_comp",       # ticks of angle advance in the inverse Park (1.5 for one-tick delay + ZOH)
    "obs_a", "obs_g", "obs_m1", "obs_m2",  # load-torque observer (control/observer.py)
    "obs_log_p", "obs_noise_gain", "obs_noise_floor",  # its bandwidth adaptation
    "obs_lead",         # current-loop lag compensation τ_c/T_speed (1)
    "K_t_hat",          # K̂_t (N·m/A), the observer's torque model
    "inv_J_hat",        # 1/Ĵ (1/(kg·m²)), T̂_L into the SMC feed-forward
    "torque_max",       # torque mode: |T*| limit (N·m), applied before the current limit
)
_FW_PARAM_INTS = ("speed_divider", "ctrl_kind", "pi_anti_windup", "dual_gain", "n_p", "enc_counts",
                  "dob")  # dob: 1 = feed the observer's T̂_L forward (the *-dob controllers)

_FW_STATE_FLOATS = (
    "theta_e", "omega",          # measured electrical angle (rad), mechanical speed (rad/s)
    "i_d", "i_q",                # measured currents (A)
    "i_q_ref",                   # speed-loop output (A)
    "int_d", "int_q",            # current PI integrators (V)
    "v_d", "v_q",                # realised (limited) voltage command of this tick (V)
    "v_alpha", "v_beta",         # stationary voltage to apply on the next tick (V)
    "speed_int",                 # PI integrator (A) or the s-integral of the SMC (rad/s)
    "s",                         # sliding variable (rad/s), for logs
    "omega_ref",                 # latched speed reference (rad/s)
    "omega_hat", "T_hat",        # load-torque observer: estimated speed (rad/s) and T_L (N·m)
    "i_q_obs",                   # the i_q (A) the observer saw on its last period
    "obs_var",                   # mean square of its innovation ((rad/s)²)
    "torque_ref",                # torque mode: the torque reference T* (N·m)
)
_FW_STATE_INTS = ("enc_prev", "div_count", "enabled", "pwm_on", "fault",
                  "torque_mode")  # torque_mode: 1 = speed controller bypassed, i_q* = T*/K̂_t

PLANT_PARAM_FIELDS = (
    "R_s", "L", "psi_f", "n_p", "J", "B", "v_dc", "load_base", "sine_amp", "sine_freq", "sine_t0",
    "cog_order_1", "cog_amp_1", "cog_order_2", "cog_amp_2", "substeps", "T_s",
    "inverter", "dead_time", "device_drop",  # plant/inverter.py: model index, t_d (s), V_f (V)
    "integrator",       # PLANT_EXACT or PLANT_RK4
)

PLANT_EXACT = 0
"""Plant integrator: exact solution of the electrical d-q dynamics under the held voltage (ω frozen at a
predicted mid-step value), trapezoidal mechanical step with exact viscous decay."""
PLANT_RK4 = 1
"""Plant integrator: classical RK4 on the full state (the reference)."""
PLANT_INTEGRATORS: dict[str, int] = {"exact": PLANT_EXACT, "rk4": PLANT_RK4}
"""Names of the plant integrators (DriveCfg.plant_integrator) and their codes."""
PLANT_STATE_FIELDS = ("t", "i_d", "i_q", "omega", "theta_m", "v_alpha", "v_beta", "pwm_on", "T_e", "T_L")

LOG_COLUMNS = ("t", "omega_ref", "omega", "omega_meas", "i_d", "i_q", "i_q_ref", "v_d", "v_q", "T_e", "T_L",
               "s", "T_L_hat")
"""Columns of a tick log (SI units): one row per tick, sampled at the start of the tick."""


def firmware_param_dtype(float_type: type[np.floating]) -> np.dtype:
    """Structured dtype of the firmware parameters in the given precision."""
    return np.dtype([(n, float_type) for n in _FW_PARAM_FLOATS] + [(n, np.int32) for n in _FW_PARAM_INTS])


def firmware_state_dtype(float_type: type[np.floating]) -> np.dtype:
    """Structured dtype of the firmware state in the given precision (plus a 64-bit tick counter)."""
    return np.dtype([(n, float_type) for n in _FW_STATE_FLOATS] + [(n, np.int32) for n in _FW_STATE_INTS]
                    + [("ticks", np.int64)])


PLANT_PARAM_DTYPE = np.dtype([(n, np.float64) for n in PLANT_PARAM_FIELDS])
PLANT_STATE_DTYPE = np.dtype([(n, np.float64) for n in PLANT_STATE_FIELDS])

NOISE_DTYPE = np.dtype([("speed_std", np.float64), ("current_std", np.float64), ("rng", np.uint64, (4,))])
"""Measurement noise: standard deviations (rad/s, A) and the PCG64 generator state (firmware_sim.mcu.rng)."""


def drive_record_dtype(float_type: type[np.floating]) -> np.dtype:
    """One record holding everything the compiled tick works on, as nested records.

    ``fp``/``fs``: firmware parameters and state (firmware precision), ``pp``/``ps``: plant parameters
    and state (float64), ``ns``: measurement noise. One argument per compiled call instead of five
    keeps numba's dispatch cheap; ``Drive`` exposes each part as a view (``drive.fw_state`` ...).
    """
    return np.dtype([("fp", firmware_param_dtype(float_type)), ("fs", firmware_state_dtype(float_type)),
                     ("pp", PLANT_PARAM_DTYPE), ("ps", PLANT_STATE_DTYPE), ("ns", NOISE_DTYPE)])


INPUT_COLUMNS = ("omega_ref", "omega_ref_rate", "load")
"""Columns of a per-tick input table (rad/s, rad/s², N·m)."""
