"""Shared helpers for the CAN node, supervisor and command-line tests.

``node_rig`` builds a :class:`Rig`: a host ``can.Bus`` and a :class:`DriveNode` on its own bus, both on
a fresh channel of python-can's ``virtual`` interface. The test steps the node directly (``receive`` of
what the host sent, then ``run_slice``), so drive time advances only when the test says so and every
measurement below is in drive time, exact to the slice.
"""

from __future__ import annotations

import sys
import uuid
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import can
import pytest

from firmware_sim.can_node.cia402 import Controlword, State
from firmware_sim.can_node.database import Codec, FrameError
from firmware_sim.can_node.e2e import protect, read_counter
from firmware_sim.can_node.node import DriveNode, NodeCfg
from firmware_sim.config import DriveCfg
from firmware_sim.drive import Drive

REPO = Path(__file__).resolve().parents[1]
VENV_BIN = REPO / ".venv" / "bin"
PMSM_HOST = VENV_BIN / "pmsm-host"
PMSM_DRIVE = VENV_BIN / "pmsm-drive"
PYTHON = VENV_BIN / "python" if (VENV_BIN / "python").exists() else Path(sys.executable)
SCENARIOS = REPO / "scenarios"


@dataclass(frozen=True)
class Frame:
    """A frame the node sent, as the host received it."""

    t: float
    """Drive time (s) when the host saw it: the end of the slice that produced it."""
    name: str
    signals: dict
    msg: can.Message = field(repr=False)


class Rig:
    """One node on a private virtual channel, stepped slice by slice by the test."""

    def __init__(self, drive_cfg: DriveCfg | None = None, node_cfg: NodeCfg | None = None,
                 controller: str = "ptasmsc-v2") -> None:
        self.channel = f"pmsm-test-{uuid.uuid4().hex}"
        self.host_bus = can.Bus(interface="virtual", channel=self.channel)
        self.node_bus = can.Bus(interface="virtual", channel=self.channel)
        self.drive = Drive(cfg=drive_cfg or DriveCfg(), controller=controller)
        self.node = DriveNode(self.node_bus, self.drive, node_cfg or NodeCfg())
        self.codec = Codec(self.node.cfg.node_id)
        self.frames: list[Frame] = []
        self.undecodable: list[can.Message] = []
        self.last_feed_s: float | None = None
        """Drive time of the last Command/SpeedSetpoint the host sent (what feeds the watchdog)."""

    # --- host side ---------------------------------------------------------------------------------
    def send(self, name: str, **signals: float | int | str) -> can.Message:
        """Encode (E2E managed by the host codec), send and let the node take it."""
        msg = self.codec.encode(name, **signals)
        self.send_raw(msg)
        return msg

    def send_raw(self, msg: can.Message) -> None:
        self.host_bus.send(msg)
        self.deliver()

    def command(self, cw: int) -> None:
        """A valid Command frame (feeds the watchdog)."""
        self.send("Command", Controlword=int(cw))
        self.last_feed_s = self.node.time_s

    def setpoint(self, speed: float, accel: int = 0) -> None:
        """A valid, in-limit SpeedSetpoint frame (feeds the watchdog)."""
        self.send("SpeedSetpoint", SpeedRef=speed, AccelFeedForward=accel)
        self.last_feed_s = self.node.time_s

    def raw_protected(self, name: str, **raw_signals: float | int) -> can.Message:
        """A frame of ``name`` with signal values the DBC would refuse (no range check), E2E valid.

        Takes the next counter from the host codec (by encoding a valid frame first and discarding it),
        so the frame is in sequence and only its content is wrong.
        """
        message = self.codec.message(name)
        template = self.codec.encode(name, **{s.name: _valid_default(s) for s in message.signals
                                              if s.name not in ("Crc", "Counter")})
        counter = read_counter(bytes(template.data))
        values = {s.name: _valid_default(s) for s in message.signals}
        values.update(raw_signals)
        values["Crc"], values["Counter"] = 0, counter
        data = message.encode(values, strict=False, scaling=True)
        fid = self.codec.frame_id(name)
        return can.Message(arbitration_id=fid, data=protect(fid, data, counter), is_extended_id=False, dlc=8)

    # --- node side ---------------------------------------------------------------------------------
    def deliver(self) -> None:
        """Hand every frame waiting in the node's mailbox to ``DriveNode.receive`` (a slice boundary)."""
        while (msg := self.node_bus.recv(timeout=0.0)) is not None:
            self.node.receive(msg)
        self.collect()

    def collect(self) -> None:
        while (msg := self.host_bus.recv(timeout=0.0)) is not None:
            try:
                decoded = self.codec.decode(msg, e2e=False)
            except FrameError:
                self.undecodable.append(msg)
                continue
            if decoded is not None:
                self.frames.append(Frame(self.node.time_s, decoded.name, decoded.signals, msg))

    def step(self, slices: int = 1) -> None:
        for _ in range(slices):
            self.deliver()
            self.node.run_slice()
            self.collect()

    def run(self, seconds: float, speed: float | None = None, period_s: float = 0.010) -> None:
        """Advance ``seconds`` of drive time, sending SpeedSetpoint(speed) every ``period_s`` (None: silent)."""
        slices = int(round(seconds / self.node.slice_s))
        every = max(1, int(round(period_s / self.node.slice_s)))
        for k in range(slices):
            if speed is not None and k % every == 0:
                self.setpoint(speed)
            self.step()

    # --- queries -----------------------------------------------------------------------------------
    def mark(self) -> int:
        """Index into ``frames``: pass it as ``since`` to look only at frames sent afterwards."""
        return len(self.frames)

    def named(self, name: str, since: int = 0) -> list[Frame]:
        return [f for f in self.frames[since:] if f.name == name]

    def heartbeat_states(self, since: int = 0) -> list[State]:
        return [State(int(f.signals["State"])) for f in self.named("Heartbeat", since)]

    def state_changes(self, since: int = 0) -> list[State]:
        """Heartbeat states with consecutive repeats (the cyclic heartbeats) folded."""
        out: list[State] = []
        for state in self.heartbeat_states(since):
            if not out or out[-1] != state:
                out.append(state)
        return out

    def last_heartbeat(self) -> dict:
        beats = self.named("Heartbeat")
        assert beats, "the node sent no heartbeat"
        return beats[-1].signals

    def enable(self) -> None:
        """Shutdown, switch on, enable operation, each answered by a heartbeat with the new state."""
        for cw, wanted in ((Controlword.SHUTDOWN, State.READY_TO_SWITCH_ON),
                           (Controlword.SWITCH_ON, State.SWITCHED_ON),
                           (Controlword.ENABLE_OPERATION, State.OPERATION_ENABLED)):
            since = self.mark()
            self.command(cw)
            assert self.heartbeat_states(since) == [wanted]
        assert self.node.state == State.OPERATION_ENABLED and self.drive.enabled

    def speed(self) -> float:
        """The drive's measured mechanical speed (rad/s)."""
        return self.drive.firmware_value("omega")

    def close(self) -> None:
        self.host_bus.shutdown()
        self.node_bus.shutdown()


def _valid_default(signal) -> float | int:
    if signal.choices:
        return min(signal.choices)
    low = signal.minimum if signal.minimum is not None else 0
    high = signal.maximum if signal.maximum is not None else 0
    return 0 if low <= 0 <= high else low


@pytest.fixture
def node_rig() -> Iterator[Callable[..., Rig]]:
    """Factory of :class:`Rig` objects; their buses are shut down after the test."""
    rigs: list[Rig] = []

    def make(drive_cfg: DriveCfg | None = None, node_cfg: NodeCfg | None = None, **kwargs: object) -> Rig:
        rig = Rig(drive_cfg, node_cfg, **kwargs)  # type: ignore[arg-type]
        rigs.append(rig)
        return rig

    yield make
    for rig in rigs:
        rig.close()


@pytest.fixture
def private_netns() -> None:
    """Skip (with the reason) where no private network namespace for udp_multicast can be made
    (firmware_sim.testing.netns); tests that open udp_multicast run their scripts in one."""
    from firmware_sim.testing import netns

    reason = netns.unavailable()
    if reason is not None:
        pytest.skip(reason)
