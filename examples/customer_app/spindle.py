"""A small "customer" host application: a spindle controller that runs one drive over CAN.

It is what a user of the emulated drive would test: bring the drive up (CiA 402 states), hold a speed,
watch the drive's Heartbeat, and go to a safe stop when the drive faults or falls silent. It knows nothing
of the emulator: only ``can.Bus`` and the drive's protocol (dbc/drive.dbc, E2E by the package's Codec).

The application is stepped: ``step()`` is one 10 ms control cycle (send the setpoint, the controlword every
50 ms, read what arrived). A real deployment calls it from a timer; the tests call it between
``drive.advance(0.01)`` so that they are deterministic.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import can

from firmware_sim.can_node import Codec, Decoded
from firmware_sim.can_node.cia402 import Controlword, State

CYCLE_S = 0.010
COMMAND_EVERY = 5
"""Controlword every 5th cycle (50 ms), as the DBC's cycle time says."""


@dataclass
class Spindle:
    """Spindle controller of one drive on ``bus``; ``speed_rad_s`` is the setpoint it holds."""

    bus: can.BusABC
    node_id: int = 1
    heartbeat_timeout_s: float = 0.3
    speed_rad_s: float = 0.0
    state: State | None = None
    fault_code: int = 0
    alarm: str | None = None
    measured_speed: float = 0.0
    _codec: Codec = field(init=False)
    _cycle: int = field(default=0, init=False)
    _since_heartbeat_s: float = field(default=0.0, init=False)
    _controlword: int = field(default=int(Controlword.SHUTDOWN), init=False)
    _sent_controlword: int | None = field(default=None, init=False)

    def __post_init__(self) -> None:
        self._codec = Codec(self.node_id)

    def start(self) -> None:
        """Ask for operation enabled (the state machine is walked over the next cycles)."""
        self.alarm = None
        self._controlword = int(Controlword.SHUTDOWN)

    def stop(self) -> None:
        self.speed_rad_s = 0.0
        self._controlword = int(Controlword.QUICK_STOP)

    def step(self) -> None:
        """One control cycle: read feedback, walk the state machine, send setpoint and controlword."""
        self._read()
        self._since_heartbeat_s += CYCLE_S
        if self._since_heartbeat_s > self.heartbeat_timeout_s and self.alarm is None:
            self.alarm = "drive silent"
            self.stop()
        if self.state == State.FAULT and self.alarm is None:
            self.alarm = f"drive fault {self.fault_code}"
            self.stop()
        if self.alarm is None:
            self._controlword = {State.SWITCH_ON_DISABLED: Controlword.SHUTDOWN,
                                 State.READY_TO_SWITCH_ON: Controlword.SWITCH_ON,
                                 State.SWITCHED_ON: Controlword.ENABLE_OPERATION,
                                 State.OPERATION_ENABLED: Controlword.ENABLE_OPERATION}.get(
                                     self.state, self._controlword)
        self._send("SpeedSetpoint", SpeedRef=self.speed_rad_s if self.alarm is None else 0.0, AccelFeedForward=0.0)
        if self._cycle % COMMAND_EVERY == 0 or self._controlword != self._sent_controlword:
            self._send("Command", Controlword=self._controlword)  # on its 50 ms cycle, and at once on a change
            self._sent_controlword = self._controlword
        self._cycle += 1

    def _send(self, name: str, **signals: float | int) -> None:
        self.bus.send(self._codec.encode(name, **signals))

    def _read(self) -> None:
        while (msg := self.bus.recv(timeout=0.0)) is not None:
            decoded = self._codec.decode_or_error(msg, e2e=False)
            if not isinstance(decoded, Decoded):
                continue
            if decoded.name == "Heartbeat":
                self.state = State(int(decoded.signals["State"]))
                self.fault_code = int(decoded.signals["FaultCode"])
                self._since_heartbeat_s = 0.0
            elif decoded.name == "TelemetrySpeed":
                self.measured_speed = float(decoded.signals["Speed"])
