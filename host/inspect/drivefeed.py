"""Turns the drive's frames of a chunk into timeline and latency events, in log order.

:class:`DriveFeed` resolves :class:`~.protocol.DriveRoles` against the databases once. For each chunk it
is handed one identifier's frames at a time (:meth:`DriveFeed.frames`) and queues events (log index,
action); :meth:`DriveFeed.flush` applies them sorted by log index, so the timeline and the latency
matchers see the frames of different identifiers in the order they were on the bus.

High-rate signals (states in heartbeats, controlwords, setpoints, telemetry) are decoded for a whole
chunk with :func:`~.signals.extract_signal` and only their changes become events; rare messages
(emergencies, controller selection, parameter access) are decoded one frame at a time with cantools.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from cantools.database.can import Message as DbcMessage
from cantools.database.can import Signal

from host.inspect.latency import LatencyKind
from host.inspect.protocol import DriveRoles, KnownFrame, MessageMatcher
from host.inspect.signals import can_extract, extract_signal
from host.inspect.timeline import DriveTimeline

__all__ = ["Decimated", "DriveFeed"]

_SPEED_POINTS = 8192


@dataclass
class Decimated:
    """(t, value) samples kept to at most :data:`_SPEED_POINTS` by doubling the stride (for the figure)."""

    stride: int = 1
    seen: int = 0
    t: list[float] = field(default_factory=list)
    v: list[float] = field(default_factory=list)

    def add(self, t: np.ndarray, v: np.ndarray) -> None:
        start = (-self.seen) % self.stride
        self.t.extend(t[start::self.stride].tolist())
        self.v.extend(v[start::self.stride].tolist())
        self.seen += t.size
        while len(self.t) > _SPEED_POINTS:
            self.t, self.v = self.t[::2], self.v[::2]
            self.stride *= 2


def changes(values: np.ndarray, last: float | None) -> np.ndarray:
    """Indices where ``values`` differs from the value before it (``last`` before the first; None: first counts)."""
    if values.size == 0:
        return np.zeros(0, np.int64)
    prev = np.empty_like(values)
    prev[1:] = values[:-1]
    prev[0] = values[0] if last is None else last
    changed = values != prev
    if last is None:
        changed[0] = True
    return np.flatnonzero(changed)


class _Lookup:
    """Message and signal look-ups by name across the databases, remembering what is missing."""

    def __init__(self, matcher: MessageMatcher) -> None:
        self.by_name: dict[str, DbcMessage] = {}
        for _, db in matcher.databases:
            for m in db.messages:
                self.by_name.setdefault(m.name, m)
        self.missing: list[str] = []

    def message(self, name: str) -> DbcMessage | None:
        message = self.by_name.get(name)
        if message is None:
            self.missing.append(name)
        return message

    def signal(self, message_name: str, signal_name: str, vector: bool = True) -> Signal | None:
        message = self.by_name.get(message_name)
        try:
            signal = message.get_signal_by_name(signal_name) if message is not None else None
        except KeyError:
            signal = None
        if signal is None:
            self.missing.append(f"{message_name}.{signal_name}")
            return None
        return signal if not vector or can_extract(message, signal) else None


class DriveFeed:
    """Feeds the drive's frames to ``timeline`` and the latency matchers.

    :param undecodable: called once per frame cantools cannot decode.
    """

    def __init__(self, matcher: MessageMatcher, roles: DriveRoles, undecodable: Callable[[], None]) -> None:
        look = _Lookup(matcher)
        self.roles = r = roles
        self.timeline = tl = DriveTimeline()
        tl.state_signal = look.signal(*r.state)
        tl.fault_signal = look.signal(*r.fault)
        tl.controller_signal = look.signal(*r.controller)
        tl.controlword_signal = look.signal(*r.controlword)
        self.emergency = look.message(r.emergency)
        tl.emergency_signals = {s.name: s for s in self.emergency.signals} if self.emergency is not None else {}
        self.request = look.message(r.param_request)
        self.response = look.message(r.param_response)
        if self.response is not None:
            tl.status_signal = look.signal(r.param_response, r.param_status, vector=False)
        self.select_signal = look.signal(*r.controller_select)
        self.setpoint_signal = look.signal(*r.setpoint)
        self.echo_signal = look.signal(*r.setpoint_echo)
        self.speed_signal = look.signal(*r.speed)
        self.setpoint_latency: LatencyKind | None = None
        if self.setpoint_signal is not None and self.echo_signal is not None:
            scale = abs(float(self.echo_signal.conversion.scale))
            self.setpoint_latency = LatencyKind("setpoint", 0.5 * scale if scale != 1 else 1e-9)
        self.write_op: int | None = None
        if self.request is not None:
            op = look.signal(r.param_request, r.param_op, vector=False)
            if op is not None:
                self.write_op = next((int(k) for k, v in (op.choices or {}).items() if str(v) == r.param_write), None)
        self.missing = look.missing
        self.speed = Decimated()
        self._undecodable = undecodable
        self._last: dict[tuple[int, str], float] = {}
        self._queue: list[tuple[int, Callable[[], None]]] = []

    def _watch(self, key: int, name: str, values: np.ndarray) -> np.ndarray:
        idx = changes(values, self._last.get((key, name)))
        if values.size:
            self._last[(key, name)] = float(values[-1])
        return idx

    def _decode(self, message: DbcMessage, data: np.ndarray, dlc: int) -> dict[str, float] | None:
        try:
            return message.decode(bytes(data[: min(dlc, 8)]), decode_choices=False, allow_truncated=True)
        except Exception:  # cantools DecodeError and friends: count, never stop
            self._undecodable()
            return None

    def frames(self, key: int, known: KnownFrame, index: np.ndarray, t: np.ndarray, data: np.ndarray,
               dlc: np.ndarray) -> None:
        """One identifier's classic data frames of a chunk: log indices, stamps, payloads, lengths."""
        r, tl, node, name = self.roles, self.timeline, known.node, known.message.name
        queue = self._queue
        if name == r.state[0] and tl.state_signal is not None:
            cols = [None if s is None else extract_signal(data, s)
                    for s in (tl.state_signal, tl.fault_signal, tl.controller_signal)]
            changed = np.unique(np.concatenate([self._watch(key, label, c) for label, c in
                                                zip(("state", "fault", "controller"), cols, strict=True)
                                                if c is not None]))
            for j in changed.tolist():
                values = [None if c is None else int(c[j]) for c in cols]
                queue.append((int(index[j]), lambda t=float(t[j]), v=values: tl.heartbeat(t, node, *v)))
        if name == r.controlword[0] and tl.controlword_signal is not None:
            cw = extract_signal(data, tl.controlword_signal)
            for j in self._watch(key, "cw", cw).tolist():
                queue.append((int(index[j]), lambda t=float(t[j]), v=int(cw[j]): tl.controlword(t, node, v)))
        latency = self.setpoint_latency
        if latency is not None and name == r.setpoint[0]:
            first = (key, "sp") not in self._last
            sp = extract_signal(data, self.setpoint_signal)  # type: ignore[arg-type]
            for j in self._watch(key, "sp", sp).tolist():
                if not (first and j == 0):  # the first setpoint of a stream is not a change
                    queue.append((int(index[j]), lambda t=float(t[j]), v=float(sp[j]): latency.command(node, t, v)))
        if latency is not None and name == r.setpoint_echo[0]:
            echo = extract_signal(data, self.echo_signal)  # type: ignore[arg-type]
            for j in self._watch(key, "echo", echo).tolist():
                queue.append((int(index[j]), lambda t=float(t[j]), v=float(echo[j]): latency.effect(node, t, v)))
        if self.speed_signal is not None and name == r.speed[0]:
            self.speed.add(t, extract_signal(data, self.speed_signal))
        if name in (r.emergency, r.controller_select[0], r.param_request, r.param_response):
            for j in range(index.size):
                self._rare(int(index[j]), float(t[j]), node, known.message, data[j], int(dlc[j]))

    def _rare(self, i: int, t: float, node: int | None, message: DbcMessage, data: np.ndarray, dlc: int) -> None:
        r, tl = self.roles, self.timeline
        s = self._decode(message, data, dlc)
        if s is None:
            return
        name = message.name
        if name == r.emergency:
            self._queue.append((i, lambda: tl.emergency(t, node, s, r.emergency_code, r.emergency_register)))
        elif name == r.controller_select[0] and self.select_signal is not None:
            extra = {k: v for k, v in s.items() if k not in ("Crc", "Counter", r.controller_select[1])}
            self._queue.append((i, lambda: tl.controller_select(t, node, int(s[r.controller_select[1]]),
                                                                self.select_signal, extra)))
        elif name == r.param_request and self.write_op is not None and int(s.get(r.param_op, -1)) == self.write_op:
            self._queue.append((i, lambda: tl.param_write(t, node, int(s[r.param_index]), float(s[r.param_value]))))
        elif name == r.param_response and r.param_index in s:
            self._queue.append((i, lambda: tl.param_response(t, node, int(s[r.param_index]),
                                                             int(s.get(r.param_status, 0)),
                                                             float(s.get(r.param_value, 0.0)))))

    def flush(self) -> None:
        """Apply the chunk's queued events in log order."""
        self._queue.sort(key=lambda item: item[0])
        for _, apply in self._queue:
            apply()
        self._queue.clear()
