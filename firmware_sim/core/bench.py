"""The emulated test bench seen by the core: load machine, cogging, plant shifts, sensor noise.

Not part of a real drive. Both faces take the bench's frames from ``dbc/bench.dbc`` and call these
setters; the core applies ``load_base_nm`` in every slice.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from firmware_sim.drive import Drive, NoiseCfg, PlantShift


@dataclass(slots=True)
class Bench:
    """The bench of one drive."""

    drive: Drive
    load_base_nm: float = field(default=0.0)

    def set_load(self, torque_nm: float, sine_amplitude_nm: float = 0.0, sine_freq_hz: float = 0.0,
                 sine_enable: bool = False, sine_phase_reset: bool = False) -> None:
        """Constant load plus an optional sine; the sine keeps its phase unless ``sine_phase_reset``."""
        self.load_base_nm = float(torque_nm)
        if sine_enable:
            pp = self.drive.plant_params[0]
            keep = not sine_phase_reset and pp["sine_amp"]
            t0 = float(pp["sine_t0"]) if keep else self.drive.time_s
            self.drive.set_sine_load(float(sine_amplitude_nm), float(sine_freq_hz), t0)
        else:
            self.drive.set_sine_load(0.0, 0.0, 0.0)

    def set_cogging(self, harmonic6_nm: float, harmonic12_nm: float) -> None:
        self.drive.set_cogging(((6, float(harmonic6_nm)), (12, float(harmonic12_nm))))

    def set_plant_shift(self, R_s: float, L: float, psi_f: float, J: float, B: float) -> None:
        """Factors on the true plant parameters (B = 0 is taken as 1e-9: the plant needs B > 0)."""
        self.drive.set_plant_shift(PlantShift(R_s=R_s, L=L, psi_f=psi_f, J=J, B=max(float(B), 1e-9)))

    def set_noise(self, speed_std: float, current_std: float, seed: int) -> None:
        self.drive.set_noise(NoiseCfg(float(speed_std), float(current_std), int(seed)))

    def status(self) -> tuple[float, float]:
        """(load torque now (N·m), true mechanical speed (rad/s))."""
        ps = self.drive.plant_state[0]
        return float(ps["T_L"]), float(ps["omega"])
