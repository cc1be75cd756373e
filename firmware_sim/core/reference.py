"""The velocity reference generator: from the last setpoint to a (start value, slope) per slice.

The control ticks of a slice get ``start + slope·k·T_s`` at tick k (k = 0 .. slice_ticks − 1) and the
feed-forward ``slope``, so a host that sends, at the start of each slice, the reference of its profile
and that reference's derivative reproduces the profile tick by tick, as profile velocity mode
interpolates between cyclic targets. Without a new setpoint the last one is extrapolated along its
slope. Halt, quick stop and fault-reaction ramps use the same (start, slope) form: the slope of the
last slice of a ramp is shortened so that the ramp ends exactly on its target, without crossing it.
All values are rad/s (mechanical) and rad/s².
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field


@dataclass(slots=True)
class ReferenceGenerator:
    """Velocity demand of one drive, advanced one slice at a time.

    Parameters
    ----------
    slice_s : float
        Length of a slice (s).
    limit : float
        Maximum |velocity|; setpoints and their extrapolation are limited to it.
    """

    slice_s: float
    limit: float
    demand: float = field(default=0.0)
    """Reference at the start of the next slice."""
    limited: bool = field(default=False)
    """The last setpoint (or its extrapolation) was limited to ``limit``."""
    _value: float = field(default=0.0)
    _slope: float = field(default=0.0)
    _catch_up_rate: float = field(default=0.0)

    def setpoint(self, value: float, slope: float) -> bool:
        """A new setpoint, valid from the start of the next slice; returns whether it was limited."""
        self._value, self._slope = self._clamp(value, slope)
        self.limited = self._value != value
        return self.limited

    def _clamp(self, value: float, slope: float) -> tuple[float, float]:
        if value > self.limit:
            return self.limit, 0.0
        if value < -self.limit:
            return -self.limit, 0.0
        return value, slope

    @property
    def target(self) -> float:
        """The setpoint extrapolated to the start of the next slice."""
        return self._value

    def catch_up(self, rate: float) -> None:
        """Return to the setpoint on a ramp of ``rate`` before following it (after halt)."""
        self._catch_up_rate = rate

    def follow(self) -> tuple[float, float]:
        """(start, slope) of the next slice when following the setpoint."""
        if self._catch_up_rate > 0.0:
            start, slope = self.ramp_to(self._value, self._catch_up_rate)
            if self.demand == self._value:
                self._catch_up_rate = 0.0
            self._advance_setpoint()
            return start, slope
        start, slope = self._value, self._slope
        self._advance_setpoint()
        self.demand = self._value
        return start, slope

    def _advance_setpoint(self) -> None:
        if self._slope:
            value, slope = self._clamp(self._value + self._slope * self.slice_s, self._slope)
            self.limited = self.limited or value != self._value + self._slope * self.slice_s
            self._value, self._slope = value, slope

    def hold_setpoint(self) -> None:
        """Advance the setpoint's extrapolation by one slice without following it (halt, stops)."""
        self._advance_setpoint()

    def ramp_to(self, target: float, rate: float, landing_s: float = 0.0) -> tuple[float, float]:
        """(start, slope) of the next slice on a ramp of |slope| ≤ ``rate`` from the demand to ``target``.

        With ``landing_s`` > 0 the ramp lands softly: near the target |slope| ≤ sqrt(2·J·|gap|) with the
        jerk J = rate / landing_s, so the slope (the speed loop's acceleration feed-forward) falls to 0
        over about ``landing_s`` instead of jumping, and the speed does not swing past the target.
        The slice that reaches the target gets the slope that ends on it exactly; the ramp never
        crosses it.
        """
        start = self.demand
        gap = target - start
        magnitude = rate
        if landing_s > 0.0:
            magnitude = min(rate, math.sqrt(2.0 * rate / landing_s * abs(gap)))
        step = magnitude * self.slice_s
        if abs(gap) <= step or abs(gap) < 1e-6:
            slope = gap / self.slice_s
            self.demand = target
        else:
            slope = magnitude if gap > 0 else -magnitude
            self.demand = start + slope * self.slice_s
        return start, slope

    def hold(self, value: float = 0.0) -> tuple[float, float]:
        """(value, 0): hold a constant reference."""
        self.demand = value
        return value, 0.0

    def reset(self) -> None:
        """Bridge off: demand and setpoint back to 0."""
        self.demand = self._value = self._slope = self._catch_up_rate = 0.0
        self.limited = False
