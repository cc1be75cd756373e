"""The command watchdog: named feeds, armed in operation enabled, expiry on drive time."""

from __future__ import annotations

from dataclasses import dataclass, field

FEED_CONTROLWORD = "controlword"
FEED_VELOCITY_TARGET = "velocity_target"
FEED_TORQUE_TARGET = "torque_target"
FEEDS = frozenset({FEED_CONTROLWORD, FEED_VELOCITY_TARGET, FEED_TORQUE_TARGET})
"""The streams that feed the watchdog: every valid, accepted controlword, velocity target and torque
target. (DBC face: ``Command`` and ``SpeedSetpoint``; CANopen: 0x6040, 0x60FF, 0x6071.) A refused or
E2E-rejected frame does not feed it."""


@dataclass(slots=True)
class Watchdog:
    """Expires when no feed arrived for more than ``timeout_s`` of drive time while armed.

    The core arms it on entering operation enabled (that transition counts as a feed) and checks it
    after every slice, so the measured expiry lies in (timeout, timeout + one slice].
    """

    timeout_s: float
    feeds: frozenset[str] = FEEDS
    last_feed_s: float = field(default=0.0)

    def feed(self, name: str, now_s: float) -> bool:
        """Record a feed from stream ``name`` at drive time ``now_s``; False if ``name`` does not feed."""
        if name not in self.feeds:
            return False
        self.last_feed_s = now_s
        return True

    def arm(self, now_s: float) -> None:
        self.last_feed_s = now_s

    def expired(self, now_s: float) -> bool:
        return now_s - self.last_feed_s > self.timeout_s + 1e-9
