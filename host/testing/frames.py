"""A bounded recorder of the frames on a bus, printed as a candump-style tail when a test fails."""

from __future__ import annotations

import threading
from collections import deque

import can

from firmware_sim.can_node.database import Codec, Decoded

__all__ = ["FrameTail", "candump_line"]


def candump_line(msg: can.Message, channel: str, note: str = "") -> str:
    """``(1.000100) vcan0 1BE08021#0102...`` (candump -L form), with ``  ; note`` if given."""
    can_id = f"{msg.arbitration_id:08X}" if msg.is_extended_id else f"{msg.arbitration_id:03X}"
    line = f"({msg.timestamp:.6f}) {channel} {can_id}#{bytes(msg.data).hex().upper()}"
    return f"{line}  ; {note}" if note else line


class FrameTail(can.Listener):
    """Keeps the last ``size`` frames seen on one bus connection (a python-can listener).

    Parameters
    ----------
    size : int
        Frames kept (older ones are dropped).
    channel : str
        Channel name printed in the tail.
    """

    def __init__(self, size: int = 40, channel: str = "vcan0") -> None:
        self.channel = channel
        self._frames: deque[can.Message] = deque(maxlen=size)
        self._lock = threading.Lock()
        self.total = 0

    def on_message_received(self, msg: can.Message) -> None:
        """Record one received frame (python-can listener callback)."""
        with self._lock:
            self._frames.append(msg)
            self.total += 1

    def add(self, msg: can.Message) -> None:
        """Record a frame sent through this connection (a bus does not receive its own frames)."""
        self.on_message_received(msg)

    def frames(self) -> list[can.Message]:
        """The frames kept, oldest first."""
        with self._lock:
            return list(self._frames)

    def render(self, node_ids: tuple[int, ...] = ()) -> str:
        """The tail, one candump line per frame, each annotated with its message name for ``node_ids``."""
        codecs = [Codec(n) for n in node_ids if 1 <= n <= 31]
        lines = []
        frames = self.frames()
        for msg in frames:
            note = ""
            for codec in codecs:
                decoded = codec.decode_or_error(msg, e2e=False)
                if decoded is not None:
                    name = decoded.name if isinstance(decoded, Decoded) else f"{decoded.name or '?'} (refused)"
                    note = f"node {codec.node_id} {name}"
                    break
            lines.append(candump_line(msg, self.channel, note))
        head = f"last {len(frames)} of {self.total} frames on the bus"
        return "\n".join([head, *lines])
