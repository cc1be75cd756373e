"""The named speed controllers: PI presets and the sliding-mode presets of Table 3."""

from __future__ import annotations

from dataclasses import dataclass, replace

from firmware_sim.config import CONTROLLER_NAMES, OBSERVER_SUFFIX, DriveCfg
from firmware_sim.control.smc import SmcPars
from firmware_sim.errors import ConfigError, UnknownControllerError
from firmware_sim.plant.motor import MotorPars


@dataclass(frozen=True, slots=True)
class PiPars:
    """Speed PI: i_q* = kp·e + ki·∫e.

    Parameters
    ----------
    kp : float
        Proportional gain (A·s/rad).
    ki : float
        Integral gain (A/rad).
    anti_windup : bool
        Conditional integration while i_q* is clipped.
    """

    kp: float
    ki: float
    anti_windup: bool

    def __post_init__(self) -> None:
        if not (self.kp > 0 and self.ki >= 0):
            raise ConfigError(f"PI gains need kp > 0 and ki >= 0, got kp = {self.kp}, ki = {self.ki}")


PAPER_PI_CROSSOVER_RAD_S = 50.0
"""Crossover of the paper-like PI baseline (rad/s): with no anti-windup it reproduces the paper's
~19 % overshoot and ~0.13 s settling on the 200 rad/s step (see tests/test_presets.py)."""
PAPER_PI_INTEGRAL_RATIO = 1.8
"""Integral corner of that PI at crossover/ratio."""
FAIR_PI_INTEGRAL_RATIO = 4.0

PTASMSC_V1 = SmcPars(k=1.2, delta=0.5, T_p1=0.05, T_p2=0.05, mu=100.0, nu=0.0, eps=5.0)
"""Table 3, V1 (no "sign smooth": exact sign() in the exponent)."""
PTASMSC_V2 = SmcPars(k=1.1, delta=0.8, T_p1=0.08, T_p2=0.08, mu=50.0, nu=10.0, eps=50.0)
"""Table 3, V2."""
PTSMC = SmcPars(k=1.0, delta=0.8, T_p1=0.08, T_p2=0.08, mu=50.0, nu=10.0, eps=50.0, dual_gain=False)
"""Standard predefined-time SMC baseline: k = 1 and h(e) replaced by its lower bound 2; δ, T_p, μ,
ε as V2 (the paper does not specify it; IMPLEMENTATION-NOTES.md)."""


def pi_from_crossover(motor: MotorPars, crossover_rad_s: float, integral_ratio: float,
                      anti_windup: bool) -> PiPars:
    """PI for the inertia J s ω = K_t i_q: kp = Ĵ ω_c / K̂_t, ki = kp ω_c / ratio."""
    kp = motor.J * crossover_rad_s / motor.K_t
    return PiPars(kp=kp, ki=kp * crossover_rad_s / integral_ratio, anti_windup=anti_windup)


def split_observer(name: str) -> tuple[str, bool]:
    """(base law, uses the load-torque observer) of a controller name: "ptsmc-dob" -> ("ptsmc", True)."""
    if name.endswith(OBSERVER_SUFFIX) and name in CONTROLLER_NAMES:
        return name[: -len(OBSERVER_SUFFIX)], True
    return name, False


def speed_controller(name: str, motor_est: MotorPars, cfg: DriveCfg) -> PiPars | SmcPars:
    """Tuning of the named speed controller for the firmware's motor model and drive settings.

    A ``*-dob`` name has the tuning of its base law; the observer is switched on by the drive.
    """
    name, _ = split_observer(name)
    if name == "pi-paper":
        return pi_from_crossover(motor_est, PAPER_PI_CROSSOVER_RAD_S, PAPER_PI_INTEGRAL_RATIO, anti_windup=False)
    if name == "pi":
        return pi_from_crossover(motor_est, cfg.speed_bandwidth_rad_s, FAIR_PI_INTEGRAL_RATIO, anti_windup=True)
    presets = {"ptsmc": PTSMC, "ptasmsc-v1": PTASMSC_V1, "ptasmsc-v2": PTASMSC_V2}
    if name in presets:
        return replace(presets[name], gains=cfg.gains)
    raise UnknownControllerError(f"unknown controller {name!r}; choose one of: {', '.join(CONTROLLER_NAMES)}")
