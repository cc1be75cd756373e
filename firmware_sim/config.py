"""Drive configuration: MCU timing, sensing, limits and tuning (frozen, validated)."""

from __future__ import annotations

from dataclasses import dataclass, fields

from firmware_sim.errors import ConfigError

OBSERVER_SUFFIX = "-dob"
"""A controller name ending in this runs the base law with the load-torque observer's T̂_L fed forward."""

CONTROLLER_NAMES: tuple[str, ...] = ("pi-paper", "pi", "ptsmc", "ptasmsc-v1", "ptasmsc-v2",
                                     "pi-dob", "ptsmc-dob", "ptasmsc-v1-dob", "ptasmsc-v2-dob")
"""Speed controllers the firmware implements, by their command-line names (the index is the CAN id)."""

GAIN_SOURCES: tuple[str, ...] = ("equations", "paper-table")
"""Where PTASMSC gains c1, c2, c4, c5 come from: eqs. 16/18, or Table 3's printed c1 = c4."""

PRECISIONS: tuple[str, ...] = ("float32", "float64")

INVERTERS: tuple[str, ...] = ("average", "switching")
"""Plant inverter models (plant/model.py average-value, plant/inverter.py switching SVPWM)."""
PLANT_INTEGRATORS: tuple[str, ...] = ("exact", "rk4")
"""How the plant is integrated over a tick: "exact" (the electrical d-q dynamics solved exactly under
the held voltage, a trapezoidal mechanical step) or "rk4" (classical RK4, the reference)."""


@dataclass(frozen=True, slots=True)
class DriveCfg:
    """Settings of the emulated drive that a scenario may override.

    Parameters
    ----------
    tick_hz : int
        Firmware tick (PWM / current-loop) rate (Hz).
    speed_loop_divider : int
        The speed loop runs every this many ticks.
    current_limit_a : float
        Limit on the q-axis current reference |i_q*| (A).
    v_dc_v : float
        DC-link voltage (V). The average-value inverter delivers |v| <= V_dc/√3.
    speed_bandwidth_rad_s : float
        Nominal speed-loop bandwidth (rad/s); the PI presets and the current loop derive from it.
    current_bandwidth_rad_s : float
        Current-loop bandwidth (rad/s); 0 means 10 × the speed-loop bandwidth, as in the paper.
    adc_bits : int
        Phase-current ADC resolution (bits); 0 means ideal sampling.
    adc_full_scale_a : float
        ADC range is ±this (A).
    encoder_counts : int
        Encoder counts per mechanical revolution; 0 means ideal angle and speed.
    plant_substeps : int
        Plant integration steps per firmware tick.
    plant_integrator : str
        "exact" (default; one step per tick matches RK4 × 32 within the accuracy test's bounds) or
        "rk4" (the reference; needs about 4 steps per tick).
    precision : str
        Firmware arithmetic, "float32" (as on the MCU FPU) or "float64" (for comparison).
    gains : str
        PTASMSC gain source, "equations" (default) or "paper-table".
    overcurrent_trip_a : float
        Phase-current magnitude that trips the drive (A).
    overspeed_trip_rad_s : float
        Speed magnitude that trips the drive (rad/s).
    dc_link_max_v : float
        DC-link over-voltage trip (V).
    dc_link_min_v : float
        DC-link under-voltage trip (V).
    observer_bandwidth_rad_s : float
        Bandwidth ω_o of the load-torque observer of the ``*-dob`` controllers (rad/s): both poles of
        its error dynamics at exp(−ω_o·T_speed) (stable for any ω_o > 0; towards dead-beat as
        ω_o·T_speed grows). This is the bandwidth at low measurement noise (see
        observer_noise_floor_rad_s).
    observer_noise_floor_rad_s : float
        Innovation RMS (rad/s) up to which the observer keeps its full bandwidth; above it the
        bandwidth falls as floor/RMS (control/observer.py). 0 keeps the bandwidth fixed.
    inverter : str
        Plant inverter: "average" (average-value, the default) or "switching" (SVPWM at the tick
        rate with the switching instants integrated exactly, plant/inverter.py).
    dead_time_s : float
        Switching inverter's dead time (s), >= 0 and below a tenth of the PWM period.
    device_drop_v : float
        Switching inverter's conduction drop of a switch or diode (V), >= 0.
    """

    tick_hz: int = 10_000
    speed_loop_divider: int = 1
    current_limit_a: float = 35.0
    v_dc_v: float = 400.0
    speed_bandwidth_rad_s: float = 200.0
    current_bandwidth_rad_s: float = 0.0
    adc_bits: int = 12
    adc_full_scale_a: float = 60.0
    encoder_counts: int = 0
    plant_substeps: int = 1
    plant_integrator: str = "exact"
    precision: str = "float32"
    gains: str = "equations"
    overcurrent_trip_a: float = 60.0
    overspeed_trip_rad_s: float = 450.0
    dc_link_max_v: float = 450.0
    dc_link_min_v: float = 150.0
    observer_bandwidth_rad_s: float = 4000.0
    observer_noise_floor_rad_s: float = 0.1
    inverter: str = "average"
    dead_time_s: float = 0.0
    device_drop_v: float = 0.0

    def __post_init__(self) -> None:
        _require_int(self, "tick_hz", 1)
        _require_int(self, "speed_loop_divider", 1)
        _require_int(self, "adc_bits", 0)
        _require_int(self, "encoder_counts", 0)
        _require_int(self, "plant_substeps", 1)
        for name in ("current_limit_a", "v_dc_v", "speed_bandwidth_rad_s", "adc_full_scale_a",
                     "overcurrent_trip_a", "overspeed_trip_rad_s", "dc_link_max_v"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float) or not value > 0:
                raise ConfigError(f"drive setting {name} must be a number > 0, got {value!r}")
        if isinstance(self.observer_bandwidth_rad_s, bool) or not self.observer_bandwidth_rad_s > 0:
            raise ConfigError(
                f"drive setting observer_bandwidth_rad_s must be > 0, got {self.observer_bandwidth_rad_s!r}")
        if not self.observer_noise_floor_rad_s >= 0:
            raise ConfigError("drive setting observer_noise_floor_rad_s must be >= 0, got "
                              f"{self.observer_noise_floor_rad_s!r}")
        if self.current_bandwidth_rad_s < 0:
            raise ConfigError(
                f"drive setting current_bandwidth_rad_s must be >= 0, got {self.current_bandwidth_rad_s!r}")
        if self.adc_bits > 24:
            raise ConfigError(f"drive setting adc_bits must be 0 (ideal) to 24, got {self.adc_bits}")
        if self.precision not in PRECISIONS:
            raise ConfigError(f"drive setting precision must be one of {PRECISIONS}, got {self.precision!r}")
        if self.inverter not in INVERTERS:
            raise ConfigError(f"drive setting inverter must be one of {INVERTERS}, got {self.inverter!r}")
        if not 0 <= self.dead_time_s < 0.1 / self.tick_hz:
            raise ConfigError(f"drive setting dead_time_s must be >= 0 and below a tenth of the PWM period "
                              f"({0.1 / self.tick_hz:g} s), got {self.dead_time_s!r}")
        if not self.device_drop_v >= 0:
            raise ConfigError(f"drive setting device_drop_v must be >= 0, got {self.device_drop_v!r}")
        if self.plant_integrator not in PLANT_INTEGRATORS:
            raise ConfigError(
                f"drive setting plant_integrator must be one of {PLANT_INTEGRATORS}, got {self.plant_integrator!r}")
        if self.gains not in GAIN_SOURCES:
            raise ConfigError(f"drive setting gains must be one of {GAIN_SOURCES}, got {self.gains!r}")
        if not 0 <= self.dc_link_min_v < self.v_dc_v < self.dc_link_max_v:
            raise ConfigError(
                "drive settings need dc_link_min_v < v_dc_v < dc_link_max_v, got "
                f"{self.dc_link_min_v} < {self.v_dc_v} < {self.dc_link_max_v}")

    @property
    def T_s(self) -> float:
        """Tick period (s)."""
        return 1.0 / self.tick_hz

    @property
    def plant_description(self) -> str:
        """How the float64 plant is integrated, in words (for reports)."""
        steps = f"{self.plant_substeps} step{'s' if self.plant_substeps > 1 else ''} per tick"
        if self.plant_integrator == "rk4":
            return f"float64 plant, RK4 with {steps}"
        return (f"float64 plant, d-q currents solved exactly under the held voltage ({steps}, more where the "
                "plant is stiff)")

    @property
    def current_bandwidth(self) -> float:
        """Effective current-loop bandwidth (rad/s)."""
        return self.current_bandwidth_rad_s or 10.0 * self.speed_bandwidth_rad_s


def drive_setting_names() -> tuple[str, ...]:
    """Names a scenario's ``[drive]`` table may set."""
    return tuple(f.name for f in fields(DriveCfg))


def _require_int(cfg: DriveCfg, name: str, minimum: int) -> None:
    value = getattr(cfg, name)
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ConfigError(f"drive setting {name} must be a whole number >= {minimum}, got {value!r}")
