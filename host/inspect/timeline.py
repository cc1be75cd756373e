"""The drive's timeline: CiA 402 states, faults, emergencies, controller changes, commands, parameter writes.

Fed decoded frames in log order (:class:`DriveTimeline`); names of states, faults and codes come from
the DBC's value tables. Emergency error registers are decoded with the CiA 301 bit names
(:data:`ERROR_REGISTER_BITS`). Events are kept up to :data:`TIMELINE_LIMIT`; counts are complete.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

from cantools.database.can import Signal

from host.inspect.latency import LatencyKind

__all__ = ["ERROR_REGISTER_BITS", "TIMELINE_LIMIT", "DriveTimeline", "choice_name"]

TIMELINE_LIMIT = 10_000

ERROR_REGISTER_BITS = {0: "generic", 1: "current", 2: "voltage", 3: "temperature", 4: "communication",
                       5: "device profile", 7: "manufacturer"}
"""CiA 301 object 1001h (error register) bits."""


def choice_name(signal: Signal | None, value: float) -> str | None:
    """The value-table name of ``value`` in ``signal``, or None."""
    if signal is None or not signal.choices:
        return None
    name = signal.choices.get(int(value)) if float(value).is_integer() else None
    return None if name is None else str(name)


def _register_bits(register: int) -> list[str]:
    return [ERROR_REGISTER_BITS.get(b, f"bit {b}") for b in range(8) if register >> b & 1]


@dataclass
class _NodeState:
    state: int | None = None
    fault: int | None = None
    controller: int | None = None
    controlword: int | None = None
    writes: dict[int, float] = field(default_factory=dict)


@dataclass
class DriveTimeline:
    """Builds the event list (``t``: log stamps, s; :meth:`summary` makes them relative)."""

    state_signal: Signal | None = None
    fault_signal: Signal | None = None
    controller_signal: Signal | None = None
    controlword_signal: Signal | None = None
    emergency_signals: dict[str, Signal] = field(default_factory=dict)
    status_signal: Signal | None = None
    controlword_latency: LatencyKind = field(default_factory=lambda: LatencyKind("controlword", None))
    events: list[dict] = field(default_factory=list)
    counts: Counter = field(default_factory=Counter)
    _nodes: dict[object, _NodeState] = field(default_factory=dict)

    def _emit(self, t: float, node: object, kind: str, **info: object) -> None:
        self.counts[kind] += 1
        if len(self.events) < TIMELINE_LIMIT:
            self.events.append({"t": t, "node": node, "kind": kind, **info})

    def _node(self, node: object) -> _NodeState:
        return self._nodes.setdefault(node, _NodeState())

    def _name(self, signal: Signal | None, value: int) -> str:
        return choice_name(signal, value) or str(value)

    def heartbeat(self, t: float, node: object, state: int | None, fault: int | None,
                  controller: int | None) -> None:
        ns = self._node(node)
        if state is not None and state != ns.state:
            self._emit(t, node, "state", state=self._name(self.state_signal, state),
                       previous=None if ns.state is None else self._name(self.state_signal, ns.state))
            if ns.state is not None:
                self.controlword_latency.effect(node, t, float(state))
            ns.state = state
        if fault is not None and fault != ns.fault:
            if fault:
                self._emit(t, node, "fault", fault=self._name(self.fault_signal, fault), code=fault)
            elif ns.fault:
                self._emit(t, node, "fault_cleared", fault=self._name(self.fault_signal, ns.fault))
            ns.fault = fault
        if controller is not None and controller != ns.controller:
            self._emit(t, node, "controller", controller=self._name(self.controller_signal, controller),
                       previous=None if ns.controller is None else self._name(self.controller_signal, ns.controller))
            ns.controller = controller

    def emergency(self, t: float, node: object, signals: dict[str, float], code_signal: str,
                  register_signal: str) -> None:
        info: dict[str, object] = {}
        for name, value in signals.items():
            sig = self.emergency_signals.get(name)
            label = choice_name(sig, value)
            info[name] = int(value) if float(value).is_integer() else value
            if label is not None:
                info[f"{name}Name"] = label
        code = int(signals.get(code_signal, 0))
        register = int(signals.get(register_signal, 0))
        info["code_hex"] = f"0x{code:04X}"
        info["register_bits"] = _register_bits(register)
        self._emit(t, node, "emergency" if code else "emergency_reset", **info)

    def controlword(self, t: float, node: object, value: int) -> None:
        ns = self._node(node)
        if value == ns.controlword:
            return
        ns.controlword = value
        self._emit(t, node, "controlword", value=f"0x{value:04X}",
                   command=choice_name(self.controlword_signal, value))
        self.controlword_latency.command(node, t, float(value))

    def controller_select(self, t: float, node: object, controller: int, signal: Signal | None,
                          extra: dict[str, float]) -> None:
        self._emit(t, node, "controller_select", controller=self._name(signal, controller),
                   **{k: int(v) for k, v in extra.items()})

    def param_write(self, t: float, node: object, index: int, value: float) -> None:
        self._node(node).writes[index] = value
        self._emit(t, node, "param_write", index=f"0x{index:04X}", value=value)

    def param_response(self, t: float, node: object, index: int, status: int, value: float) -> None:
        ns = self._node(node)
        if index in ns.writes:
            ns.writes.pop(index)
            self._emit(t, node, "param_write_response", index=f"0x{index:04X}",
                       status=self._name(self.status_signal, status), value=value)

    def summary(self, t0: float) -> dict:
        """JSON-ready: events with ``t`` in s since ``t0``, counts by kind, each node's last state."""
        final = {str(node): {"state": None if ns.state is None else self._name(self.state_signal, ns.state),
                             "fault": None if ns.fault is None else self._name(self.fault_signal, ns.fault)}
                 for node, ns in self._nodes.items()}
        events = [{**e, "t": round(e["t"] - t0, 9)} for e in self.events]
        return {"events": events, "counts": dict(self.counts), "truncated": len(self.events) >= TIMELINE_LIMIT,
                "final": final}
