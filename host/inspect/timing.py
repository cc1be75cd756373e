"""Per-identifier timing: periods (mean, std, p99, largest gap) against the DBC's cycle time.

A period is the time between two consecutive frames of one identifier. Against a cycle time ``T``
(``GenMsgCycleTime``) with tolerance band ``b = max(rel · T, abs)``:

- a period above ``T + b`` is a **violation** (a late frame: a receiver's deadline monitor would see the
  gap; a lost frame makes a period of about ``2T``), reported with its time;
- a period below ``T − b`` is counted as **early** (an extra, event-triggered transmission such as a
  heartbeat sent on a state change); it is not a violation, since no deadline is missed.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from host.inspect.stats import StreamStats

__all__ = ["EVENT_LIMIT", "IdTiming", "Tolerance"]

EVENT_LIMIT = 1000
"""Violations (and other events) kept with their times per message; the counts are always complete."""


@dataclass(frozen=True, slots=True)
class Tolerance:
    """Period tolerance band around a cycle time: ``max(rel · T, abs_s)``."""

    rel: float = 0.10
    abs_s: float = 0.0002

    def band(self, cycle_s: float) -> float:
        return max(self.rel * cycle_s, self.abs_s)


@dataclass
class IdTiming:
    """Timing of one identifier, fed a chunk of its stamps at a time."""

    cycle_s: float | None
    tolerance: Tolerance
    count: int = 0
    first_t: float | None = None
    last_t: float | None = None
    periods: StreamStats = field(default_factory=StreamStats)
    late: int = 0
    early: int = 0
    backwards: int = 0
    """Stamps earlier than the previous one of the same id (not counted as periods)."""
    violations: list[tuple[float, float]] = field(default_factory=list)
    """(time of the late frame, period) for the first :data:`EVENT_LIMIT` violations (s)."""

    def add(self, t: np.ndarray) -> None:
        if t.size == 0:
            return
        if self.first_t is None:
            self.first_t = float(t[0])
        stamps = t if self.last_t is None else np.concatenate(([self.last_t], t))
        self.count += int(t.size)
        self.last_t = float(t[-1])
        if stamps.size < 2:
            return
        periods = np.diff(stamps)
        after = stamps[1:]
        back = periods < 0
        if back.any():
            self.backwards += int(back.sum())
            periods, after = periods[~back], after[~back]
        self.periods.add(periods)
        if self.cycle_s:
            band = self.tolerance.band(self.cycle_s)
            # 0.5 µs slack: stamps are whole µs, a float64 epoch stamp is not
            late = periods > self.cycle_s + band + 5e-7
            self.early += int((periods < self.cycle_s - band - 5e-7).sum())
            n_late = int(late.sum())
            if n_late:
                self.late += n_late
                room = EVENT_LIMIT - len(self.violations)
                if room > 0:
                    idx = np.flatnonzero(late)[:room]
                    self.violations.extend(zip(after[idx].tolist(), periods[idx].tolist(), strict=True))

    def summary(self, t0: float) -> dict:
        """JSON-ready figures; times relative to ``t0`` (s), periods in ms."""
        p = self.periods
        period = None
        if p.count:
            period = {"mean": p.mean * 1e3, "std": p.std * 1e3, "p50": p.quantile(0.5) * 1e3,
                      "p99": p.quantile(0.99) * 1e3, "min": p.minimum * 1e3, "max": p.maximum * 1e3}
        cycle_ms = self.cycle_s * 1e3 if self.cycle_s else None
        if not self.cycle_s:
            verdict = "not cyclic"
        elif p.count == 0:
            verdict = "too few frames"
        else:
            verdict = "ok" if self.late == 0 else "late"
        return {
            "count": self.count,
            "first_t": None if self.first_t is None else self.first_t - t0,
            "last_t": None if self.last_t is None else self.last_t - t0,
            "period_ms": period,
            "cycle_ms": cycle_ms,
            "tolerance_ms": self.tolerance.band(self.cycle_s) * 1e3 if self.cycle_s else None,
            "late": self.late,
            "early": self.early,
            "backwards": self.backwards,
            "violations": [{"t": a - t0, "period_ms": b * 1e3} for a, b in self.violations],
            "verdict": verdict,
        }

