"""Command → effect latency: from a command's change to the first frame that shows the drive acting on it.

Two kinds, each per node:

- **setpoint**: a change of the setpoint signal (``SpeedSetpoint.SpeedRef``) to a value ``v`` → the first
  later change of its telemetry echo (``TelemetrySpeed.SpeedRef``) to ``v`` (within half the echo's
  scale step, or 1e-9 for unscaled signals). A newer setpoint before the effect supersedes the older one.
- **controlword**: a change of the controlword → the first later change of the drive's state
  (``Heartbeat.State``). A newer controlword supersedes the older one; one that never changes the
  state (e.g. re-enabling an enabled drive) is counted as *no effect*.

Latencies are collected in a :class:`~host.inspect.stats.StreamStats` (µs resolution): p50, p99, max.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

from host.inspect.stats import StreamStats

__all__ = ["PENDING_LIMIT", "LatencyKind"]

PENDING_LIMIT = 1000
"""Commands waiting for their effect per node; older ones are counted as no effect."""


@dataclass
class _Pending:
    t: float
    value: float


@dataclass
class LatencyKind:
    """Matching of one kind of command to its effect, for every node."""

    name: str
    match_tolerance: float | None
    """Effect value must equal the command's within this; None: any change of the effect counts."""
    stats: StreamStats = field(default_factory=StreamStats)
    superseded: int = 0
    no_effect: int = 0
    commands: int = 0
    _pending: dict[object, deque] = field(default_factory=dict)

    def command(self, node: object, t: float, value: float) -> None:
        """A command changed to ``value`` at ``t``."""
        self.commands += 1
        queue = self._pending.setdefault(node, deque())
        if self.match_tolerance is None and queue:  # a state-changing command replaces the previous one
            self.no_effect += len(queue)
            queue.clear()
        queue.append(_Pending(t, value))
        if len(queue) > PENDING_LIMIT:
            queue.popleft()
            self.no_effect += 1

    def effect(self, node: object, t: float, value: float) -> None:
        """The effect signal changed to ``value`` at ``t``."""
        queue = self._pending.get(node)
        if not queue:
            return
        if self.match_tolerance is None:
            hit = len(queue) - 1
        else:
            hit = -1
            for i in range(len(queue) - 1, -1, -1):
                if queue[i].t <= t and abs(queue[i].value - value) <= self.match_tolerance:
                    hit = i
                    break
            if hit < 0:
                return
        chosen = queue[hit]
        if chosen.t > t:
            return
        self.stats.add([t - chosen.t])
        self.superseded += hit  # older commands never took effect on their own
        for _ in range(hit + 1):
            queue.popleft()

    def summary(self) -> dict:
        s = self.stats
        waiting = sum(len(q) for q in self._pending.values())
        return {
            "commands": self.commands,
            "matched": s.count,
            "p50_ms": s.quantile(0.5) * 1e3 if s.count else None,
            "p99_ms": s.quantile(0.99) * 1e3 if s.count else None,
            "max_ms": s.maximum * 1e3 if s.count else None,
            "superseded": self.superseded,
            "no_effect": self.no_effect + waiting,
        }
