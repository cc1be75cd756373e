"""Surface PMSM parameters and the d-q model derivatives (paper eqs. 1-3)."""

from __future__ import annotations

from dataclasses import dataclass

from firmware_sim.errors import ConfigError


@dataclass(frozen=True, slots=True)
class MotorPars:
    """Parameters of a surface-mounted PMSM (paper Table 2 by default).

    Parameters
    ----------
    R_s : float
        Stator resistance (Ω).
    L : float
        Stator inductance, L_d = L_q (H).
    psi_f : float
        Permanent-magnet flux linkage (V·s).
    n_p : int
        Pole pairs.
    J : float
        Moment of inertia of rotor and load (kg·m²).
    B : float
        Viscous friction coefficient (N·m·s/rad).
    """

    R_s: float = 0.958
    L: float = 0.000835
    psi_f: float = 0.1827
    n_p: int = 4
    J: float = 0.003
    B: float = 0.008

    def __post_init__(self) -> None:
        for name in ("R_s", "L", "psi_f", "J"):
            value = getattr(self, name)
            if not value > 0:
                raise ConfigError(f"motor parameter {name} must be > 0, got {value!r}")
        if self.B < 0:
            raise ConfigError(f"motor parameter B must be >= 0, got {self.B!r}")
        if not (isinstance(self.n_p, int) and self.n_p >= 1):
            raise ConfigError(f"motor parameter n_p must be a whole number >= 1, got {self.n_p!r}")

    @property
    def K_t(self) -> float:
        """Torque constant K_t = 1.5·n_p·ψ_f (N·m/A)."""
        return 1.5 * self.n_p * self.psi_f
