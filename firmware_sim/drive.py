"""The emulated drive: firmware records, plant records and the compiled tick, behind one object.

``Drive`` owns its state (no globals). It knows nothing of CAN or scenarios: a CAN node or the
offline simulator set references, loads and enable flags on it and call :meth:`Drive.run`.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field, replace

import numpy as np

from firmware_sim.config import INVERTERS, DriveCfg
from firmware_sim.control.observer import observer_gains
from firmware_sim.control.presets import PiPars, speed_controller, split_observer
from firmware_sim.control.smc import SmcPars
from firmware_sim.errors import ConfigError, SimulationDivergedError
from firmware_sim.mcu.fastcall import compiled_entry_point
from firmware_sim.mcu.layout import (
    CTRL_PI,
    CTRL_SMC,
    INPUT_COLUMNS,
    LOG_COLUMNS,
    PLANT_INTEGRATORS,
    PLANT_STATE_DTYPE,
    drive_record_dtype,
)
from firmware_sim.mcu.rng import seed_state
from firmware_sim.mcu.tick import run_ticks
from firmware_sim.plant.motor import MotorPars

_NO_INPUTS = np.zeros((0, len(INPUT_COLUMNS)))
_NO_LOG = np.zeros((0, len(LOG_COLUMNS)))


@dataclass(frozen=True, slots=True)
class PlantShift:
    """Factors on the true plant parameters (1.0 = nominal)."""

    R_s: float = 1.0
    L: float = 1.0
    psi_f: float = 1.0
    J: float = 1.0
    B: float = 1.0

    def __post_init__(self) -> None:
        for name in ("R_s", "L", "psi_f", "J", "B"):
            value = getattr(self, name)
            if not value > 0:
                raise ConfigError(f"plant shift factor {name} must be > 0, got {value!r}")


@dataclass(frozen=True, slots=True)
class NoiseCfg:
    """Gaussian measurement noise: speed (rad/s std) and each phase current (A std), seeded."""

    speed_std: float = 0.0
    current_std: float = 0.0
    seed: int = 0

    def __post_init__(self) -> None:
        if self.speed_std < 0 or self.current_std < 0:
            raise ConfigError(f"noise standard deviations must be >= 0, got {self.speed_std}, {self.current_std}")


@dataclass
class Drive:
    """One emulated drive: MCU firmware in ``cfg.precision`` and a float64 plant.

    Parameters
    ----------
    motor : MotorPars
        The true plant.
    cfg : DriveCfg
        MCU timing, sensing, limits and tuning.
    controller : str
        Speed controller name (see ``firmware_sim.config.CONTROLLER_NAMES``).
    motor_est : MotorPars | None
        The firmware's motor model; None means it equals ``motor``.
    """

    motor: MotorPars = field(default_factory=MotorPars)
    cfg: DriveCfg = field(default_factory=DriveCfg)
    controller: str = "ptasmsc-v2"
    motor_est: MotorPars | None = None

    def __post_init__(self) -> None:
        self.float_type = np.float32 if self.cfg.precision == "float32" else np.float64
        # one record for the compiled tick; the four parts are views into it
        self._bind(np.zeros(1, drive_record_dtype(self.float_type)))
        self.set_noise(NoiseCfg())
        self._run_ticks = self._first_run_ticks
        self._configure_firmware()
        self.set_controller(self.controller)
        self.set_plant_shift(PlantShift())
        pp = self.plant_params[0]
        pp["v_dc"] = self.cfg.v_dc_v
        pp["substeps"] = self.cfg.plant_substeps
        pp["integrator"] = PLANT_INTEGRATORS[self.cfg.plant_integrator]
        pp["T_s"] = self.cfg.T_s
        pp["cog_order_1"], pp["cog_order_2"] = 6.0, 12.0
        pp["inverter"] = float(INVERTERS.index(self.cfg.inverter))
        pp["dead_time"], pp["device_drop"] = self.cfg.dead_time_s, self.cfg.device_drop_v

    def _bind(self, record: np.ndarray) -> None:
        """Make ``record`` (a one-element record array) this drive's state; the four parts view into it."""
        self._record = record
        self.fw_params = record["fp"]
        self.fw_state = record["fs"]
        self.plant_params = record["pp"]
        self.plant_state = record["ps"]

    @property
    def record(self) -> np.ndarray:
        """The drive's whole state: a one-element array of ``layout.drive_record_dtype`` (firmware
        parameters and state, plant parameters and state, noise generator) that the compiled tick runs on.

        A view, not a copy; batch runs (firmware_sim.mcu.batch.run_drives) advance many drives' records
        in place, and the setters and read-outs of each drive act on its record.
        """
        return self._record

    def copy(self, into: np.ndarray | None = None) -> Drive:
        """An independent drive in the same configuration and state (no tuning recomputed).

        ``into``: a one-element slice of a record array of this drive's dtype (e.g. ``batch[i:i + 1]``);
        the copy's record is then that slice, so many copies can live side by side in one array and run
        together (firmware_sim.mcu.batch.run_drives) while each stays a Drive. Default: a new record.
        """
        if into is None:
            into = self._record.copy()
        else:
            if into.shape != (1,) or into.dtype != self._record.dtype:
                raise ConfigError(f"into must be a one-element record array of the drive's dtype, got "
                                  f"shape {into.shape}")
            into[0] = self._record[0]
        twin = copy.copy(self)
        twin._bind(into)
        if getattr(self._run_ticks, "__self__", None) is self:  # not called yet: the twin's own first call
            twin._run_ticks = twin._first_run_ticks
        return twin

    # --- configuration -------------------------------------------------------------------------
    def _configure_firmware(self) -> None:
        est = self.motor_est or self.motor
        cfg = self.cfg
        fp = self.fw_params[0]
        fp["T_s"] = cfg.T_s
        fp["T_speed"] = cfg.T_s * cfg.speed_loop_divider
        fp["speed_divider"] = cfg.speed_loop_divider
        alpha_c = cfg.current_bandwidth
        fp["kp_cur"] = alpha_c * est.L
        fp["ki_cur"] = alpha_c * est.R_s
        fp["L_hat"] = est.L
        fp["psi_hat"] = est.psi_f
        fp["i_max"] = cfg.current_limit_a
        fp["gain_to_current"] = est.J / est.K_t
        fp["B_over_J"] = est.B / est.J
        fp["n_p"] = est.n_p
        fp["adc_fs"] = cfg.adc_full_scale_a
        fp["adc_lsb"] = 2.0 * cfg.adc_full_scale_a / 2**cfg.adc_bits if cfg.adc_bits else 0.0
        fp["enc_counts"] = cfg.encoder_counts
        fp["oc_trip"] = cfg.overcurrent_trip_a
        fp["os_trip"] = cfg.overspeed_trip_rad_s
        fp["vdc_max"] = cfg.dc_link_max_v
        fp["vdc_min"] = cfg.dc_link_min_v
        fp["delay_comp"] = 1.5
        T_speed = cfg.T_s * cfg.speed_loop_divider
        obs = observer_gains(cfg.observer_bandwidth_rad_s, T_speed, est.J, est.B, cfg.observer_noise_floor_rad_s)
        fp["obs_a"], fp["obs_g"], fp["obs_m1"], fp["obs_m2"] = obs.a, obs.g, obs.m1, obs.m2
        fp["obs_log_p"], fp["obs_noise_gain"], fp["obs_noise_floor"] = obs.log_p_max, obs.noise_gain, obs.noise_floor
        fp["obs_lead"] = 1.0 / (alpha_c * T_speed)
        fp["K_t_hat"] = est.K_t
        fp["inv_J_hat"] = 1.0 / est.J
        fp["torque_max"] = np.finfo(self.float_type).max  # torque mode: only the current limit until set

    def set_controller(self, name: str, gains: str | None = None) -> PiPars | SmcPars:
        """Select a speed controller by name (and optionally a PTASMSC gain source); resets its state."""
        cfg = self.cfg if gains is None else replace(self.cfg, gains=gains)
        pars = speed_controller(name, self.motor_est or self.motor, cfg)
        fp = self.fw_params[0]
        if isinstance(pars, PiPars):
            fp["ctrl_kind"] = CTRL_PI
            fp["pi_kp"], fp["pi_ki"], fp["pi_anti_windup"] = pars.kp, pars.ki, int(pars.anti_windup)
        else:
            fp["ctrl_kind"] = CTRL_SMC
            fp["c1"], fp["c2"], fp["c4"], fp["c5"] = pars.gain_values()
            for name_ in ("eps", "k", "delta", "nu", "mu", "beta1", "beta2", "b"):
                fp[name_] = getattr(pars, name_)
            fp["dual_gain"] = int(pars.dual_gain)
        fp["dob"] = int(split_observer(name)[1])
        self.controller = name
        self.fw_state[0]["speed_int"] = 0.0
        self.fw_state[0]["T_hat"] = 0.0
        self.fw_state[0]["omega_hat"] = self.fw_state[0]["omega"]
        return pars

    def set_torque_mode(self, on: bool) -> None:
        """Torque mode on: the speed controller is bypassed and i_q* = T*/K̂_t (see :meth:`set_torque_ref`).

        Takes effect on the next speed-loop tick; off returns to the speed controller.
        """
        self.fw_state["torque_mode"][0] = int(bool(on))  # column, then element: every slice, cheaply

    def set_torque_ref(self, torque_nm: float) -> None:
        """The torque reference T* (N·m) of torque mode, clipped to ±torque limit, then to ±current limit."""
        self.fw_state[0]["torque_ref"] = torque_nm

    def set_torque_limit(self, torque_nm: float) -> None:
        """|T*| limit of torque mode (N·m, > 0 or inf); the current limit still applies after it."""
        if not torque_nm > 0:
            raise ConfigError(f"torque limit must be > 0 N·m, got {torque_nm!r}")
        self.fw_params[0]["torque_max"] = min(float(torque_nm), float(np.finfo(self.float_type).max))

    @property
    def torque_mode(self) -> bool:
        return bool(self.fw_state["torque_mode"][0])

    def set_plant_shift(self, shift: PlantShift) -> None:
        """Set the true plant parameters to the nominal motor times the factors in ``shift``."""
        pp = self.plant_params[0]
        m = self.motor
        pp["R_s"], pp["L"], pp["psi_f"] = m.R_s * shift.R_s, m.L * shift.L, m.psi_f * shift.psi_f
        pp["J"], pp["B"], pp["n_p"] = m.J * shift.J, m.B * shift.B, m.n_p

    def set_sine_load(self, amplitude_nm: float, freq_hz: float, t0_s: float) -> None:
        """Add amplitude·sin(2π f (t − t0)) N·m to the load from t0 on (0 amplitude removes it)."""
        pp = self.plant_params[0]
        pp["sine_amp"], pp["sine_freq"], pp["sine_t0"] = amplitude_nm, freq_hz, t0_s

    def set_cogging(self, harmonics: tuple[tuple[int, float], ...]) -> None:
        """Cogging torque Σ A·sin(order·θ_e) (N·m); at most two (order, amplitude) pairs."""
        if len(harmonics) > 2:
            raise ConfigError(f"at most two cogging harmonics are modelled, got {len(harmonics)}")
        pairs = [*harmonics, (6, 0.0), (12, 0.0)][:2]
        pp = self.plant_params[0]
        (pp["cog_order_1"], pp["cog_amp_1"]), (pp["cog_order_2"], pp["cog_amp_2"]) = pairs

    def set_noise(self, noise: NoiseCfg) -> None:
        """Set measurement noise; reseeds the drive's own generator: the stream of np.random.default_rng(seed)."""
        ns = self._record["ns"]
        ns["speed_std"], ns["current_std"] = noise.speed_std, noise.current_std
        ns["rng"][0] = seed_state(noise.seed)
        self._noise = noise

    def set_dc_link(self, v_dc: float) -> None:
        """True DC-link voltage (V) seen by the inverter and the firmware's measurement."""
        self.plant_params[0]["v_dc"] = v_dc

    def reset_plant(self) -> None:
        """Put the plant back at rest (currents, speed, angle and PWM register zero); parameters are kept."""
        self.plant_state[0] = np.zeros(1, PLANT_STATE_DTYPE)[0]
        self.plant_state[0]["t"] = self.time_s

    def enable(self) -> None:
        """Enable the PWM and the control loops (operation enabled)."""
        self.fw_state[0]["enabled"] = 1

    def disable(self) -> None:
        """Switch the bridge off; control states reset on the next tick."""
        self.fw_state[0]["enabled"] = 0

    def clear_fault(self) -> None:
        """Clear a latched fault (the drive stays disabled)."""
        self.fw_state[0]["fault"] = 0
        self.fw_state[0]["enabled"] = 0

    # --- running ---------------------------------------------------------------------------------
    def run(self, n: int, omega_ref: float | np.ndarray = 0.0, omega_ref_rate: float | np.ndarray = 0.0,
            load_nm: float | np.ndarray = 0.0, log: bool = False) -> np.ndarray | None:
        """Run n ticks. Inputs are per-tick arrays of length n or constants.

        A scalar ``omega_ref`` (rad/s) is the reference at the first tick, interpolated with the rate:
        tick k (k = 0..n-1) uses omega_ref + T_s·Σ_{j<k} rate_j, i.e. omega_ref + omega_ref_rate·k·T_s
        for a scalar rate (a ramp, as profile velocity mode generates it). ``omega_ref_rate``
        (rad/s²) is also the speed loop's acceleration feed-forward. A per-tick ``omega_ref`` array is
        used as given. ``load_nm`` is the base load torque (N·m).

        Returns the (n, len(LOG_COLUMNS)) float64 tick log when ``log`` is set, else None.
        Raises SimulationDivergedError if the plant state becomes NaN or infinite.
        """
        out = np.empty((n, len(LOG_COLUMNS))) if log else _NO_LOG
        if type(omega_ref) is float and type(omega_ref_rate) is float and type(load_nm) is float:
            done = self._run_ticks(n, self._record, omega_ref, omega_ref_rate, load_nm, _NO_INPUTS, out)
        elif _is_number(omega_ref) and _is_number(omega_ref_rate) and _is_number(load_nm):
            done = self._run_ticks(n, self._record, float(omega_ref), float(omega_ref_rate), float(load_nm),
                                   _NO_INPUTS, out)
        else:
            done = self._run_ticks(n, self._record, 0.0, 0.0, 0.0,
                                   self._input_table(n, omega_ref, omega_ref_rate, load_nm), out)
        if done < n:
            raise SimulationDivergedError(
                f"plant state is not finite after {self.time_s:.6f} s ({self.controller}); see the last log rows")
        return out if log else None

    def _first_run_ticks(self, *args: object) -> int:
        """The first call goes through numba's dispatcher (compiling or loading the cache); later ones
        call the compiled entry point for this drive's record directly (firmware_sim.mcu.fastcall)."""
        done = run_ticks(*args)
        self._run_ticks = compiled_entry_point(run_ticks, args) or run_ticks
        return done

    def _input_table(self, n: int, omega_ref: float | np.ndarray, omega_ref_rate: float | np.ndarray,
                     load_nm: float | np.ndarray) -> np.ndarray:
        """The (n, 3) per-tick input table (layout.INPUT_COLUMNS) of a call with at least one array."""
        table = np.empty((n, len(INPUT_COLUMNS)))
        table[:, 1] = _per_tick(omega_ref_rate, n)
        table[:, 0] = (_interpolated(omega_ref, table[:, 1], self.cfg.T_s) if np.isscalar(omega_ref)
                       else _per_tick(omega_ref, n))
        table[:, 2] = _per_tick(load_nm, n)
        return table

    # --- read-outs -------------------------------------------------------------------------------
    @property
    def time_s(self) -> float:
        """Drive time (s) = ticks × T_s."""
        return float(self.fw_state["ticks"][0]) * self.cfg.T_s

    @property
    def ticks(self) -> int:
        return int(self.fw_state["ticks"][0])  # column, then element: half the cost of record, then field

    @property
    def fault(self) -> int:
        """Latched fault code (firmware_sim.mcu.layout.FAULT_*), 0 if none."""
        return int(self.fw_state["fault"][0])

    @property
    def enabled(self) -> bool:
        return bool(self.fw_state["enabled"][0])

    def firmware_value(self, name: str) -> float:
        """A firmware state field (measured speed, i_q*, voltages ...), as a Python float."""
        return float(self.fw_state[name][0])

    def plant_value(self, name: str) -> float:
        """A plant state field (true speed, currents, torque ...), as a Python float."""
        return float(self.plant_state[0][name])


def _is_number(value: object) -> bool:
    return isinstance(value, float | int) and not isinstance(value, bool)


def _interpolated(start: float, rate: np.ndarray, T_s: float) -> np.ndarray:
    """Per-tick reference start + T_s·Σ_{j<k} rate_j (rad/s) for k = 0..len(rate)-1."""
    ref = np.empty(rate.shape[0])
    if ref.shape[0]:
        ref[0] = 0.0
        np.cumsum(rate[:-1], out=ref[1:])
    return float(start) + T_s * ref


def _per_tick(value: float | np.ndarray, n: int) -> np.ndarray:
    if isinstance(value, np.ndarray) and value.dtype == np.float64 and value.shape == (n,) \
            and value.flags.c_contiguous:
        return value
    if np.isscalar(value):
        return np.full(n, float(value))  # type: ignore[arg-type]
    arr = np.ascontiguousarray(value, dtype=np.float64)
    if arr.shape != (n,):
        raise ConfigError(f"per-tick input must have shape ({n},), got {arr.shape}")
    return arr

