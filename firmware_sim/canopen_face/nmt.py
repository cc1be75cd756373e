"""CiA 301 NMT slave states, commands and the heartbeat protocol (producer 0x1017, consumer 0x1016).

Hand-written (the ``canopen`` package's ``NmtSlave`` produces heartbeats from a wall-clock thread);
here every timer runs on drive time, advanced by the node at slice ends, so lockstep runs are
deterministic. Only the state codes and command names come from ``canopen.nmt``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from canopen.nmt import NMT_STATES

INITIALISING, STOPPED, OPERATIONAL, PRE_OPERATIONAL = 0x00, 0x04, 0x05, 0x7F
START, STOP, ENTER_PRE_OPERATIONAL, RESET_NODE, RESET_COMMUNICATION = 0x01, 0x02, 0x80, 0x81, 0x82
COMMANDS = frozenset({START, STOP, ENTER_PRE_OPERATIONAL, RESET_NODE, RESET_COMMUNICATION})
NMT_ID = 0x000
HEARTBEAT_BASE = 0x700



def state_name(code: int) -> str:
    """'OPERATIONAL', 'PRE-OPERATIONAL', ... (the canopen package's names)."""
    return NMT_STATES.get(code, f"0x{code:02X}")


def parse_command(data: bytes, node_id: int) -> int | None:
    """The NMT command of a frame on id 0 addressed to ``node_id`` (or to all), else None.

    A frame that is not 2 bytes long or names an unknown command is not an NMT command (None).
    """
    if len(data) != 2 or data[0] not in COMMANDS:
        return None
    return data[0] if data[1] in (0, node_id) else None


def next_state(state: int, command: int) -> int:
    """NMT state after ``command`` (resets come back through boot-up into pre-operational)."""
    if command == START:
        return OPERATIONAL
    if command == STOP:
        return STOPPED
    if command == ENTER_PRE_OPERATIONAL:
        return PRE_OPERATIONAL
    return PRE_OPERATIONAL  # reset node / reset communication: boot-up, then pre-operational


@dataclass
class HeartbeatConsumer:
    """Monitors the heartbeats named in 0x1016 (entry: node id in bits 16-23, time (ms) in bits 0-15).

    Monitoring of a producer starts with its first heartbeat (CiA 301); a timeout is reported once
    and monitoring resumes with the next heartbeat of that producer.
    """

    last_us: dict[int, int] = field(default_factory=dict)
    expired: set[int] = field(default_factory=set)
    timeouts: int = 0

    @staticmethod
    def entries(raw: list[int]) -> dict[int, int]:
        """{producer node id: time (µs)} of the active entries."""
        out = {}
        for value in raw:
            node, ms = (value >> 16) & 0xFF, value & 0xFFFF
            if node and ms and node <= 127:
                out[node] = ms * 1000
        return out

    def heard(self, node: int, now_us: int) -> None:
        self.last_us[node] = now_us
        self.expired.discard(node)

    def check(self, entries: dict[int, int], now_us: int) -> list[int]:
        """Producers whose heartbeat is overdue (each reported once per loss)."""
        lost = []
        for node, period_us in entries.items():
            last = self.last_us.get(node)
            if last is not None and node not in self.expired and now_us - last > period_us:
                self.expired.add(node)
                self.timeouts += 1
                lost.append(node)
        return lost

    def reset(self) -> None:
        self.last_us.clear()
        self.expired.clear()
