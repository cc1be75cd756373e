#!/usr/bin/env python3
"""A command script with python-can and cantools only: bring a drive up, play a speed profile, log every frame.

    pmsm-drive --interface socketcan --channel vcan0 &                    # the drive (real time)
    python examples/command_script.py --interface socketcan --channel vcan0 --log run.log

    python examples/command_script.py --embedded --log run.log            # no vcan: a drive in this process

The script uses the drive's DBC as data (``cantools``), the frame id rule ``node_id << 5 | cmd`` and the
drive's E2E protection (AUTOSAR Profile 1: byte 0 CRC-8 over the Data ID = frame id and bytes 1..7, a 4-bit
counter 0..14 per message) -- what a script written from docs/protocol.md does on real hardware.
It exits 0 when the drive followed the profile within 5 rad/s, 1 otherwise, 2 on usage errors.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import can
import cantools

from firmware_sim.can_node.database import DRIVE_DBC
from firmware_sim.can_node.e2e import next_counter, protect

PROFILE = ((0.0, 0.0), (0.3, 60.0), (1.2, 120.0), (2.1, -40.0), (3.0, 0.0))
"""(time s, speed rad/s): the speed held from each time on."""
SETPOINT_PERIOD_S, COMMAND_EVERY = 0.010, 5
STATES = {0: "NOT_READY", 1: "SWITCH_ON_DISABLED", 2: "READY_TO_SWITCH_ON", 3: "SWITCHED_ON",
          4: "OPERATION_ENABLED", 5: "QUICK_STOP_ACTIVE", 6: "FAULT_REACTION_ACTIVE", 7: "FAULT"}


class DriveLink:
    """Encode and decode the drive's messages for one node with cantools, E2E-protect what the host sends."""

    def __init__(self, bus: can.BusABC, node_id: int, writer: can.Listener) -> None:
        self.bus, self.node_id, self.writer = bus, node_id, writer
        self.db = cantools.database.load_file(str(DRIVE_DBC))
        self.counters: dict[str, int] = {}
        self.state = 0
        self.speed = 0.0

    def send(self, name: str, **signals: float) -> None:
        message = self.db.get_message_by_name(name)
        frame_id = self.node_id << 5 | message.frame_id
        counter = self.counters.get(name, 0)
        data = protect(frame_id & 0xFFFF, message.encode({"Crc": 0, "Counter": counter, **signals}), counter)
        self.counters[name] = next_counter(counter)
        msg = can.Message(arbitration_id=frame_id, data=data, is_extended_id=False, timestamp=time.time())
        self.bus.send(msg)
        self.writer.on_message_received(msg)

    def receive(self) -> None:
        while (msg := self.bus.recv(timeout=0.0)) is not None:
            self.writer.on_message_received(msg)
            if msg.is_extended_id or msg.arbitration_id >> 5 != self.node_id:
                continue  # the bench's 29-bit frames, other nodes
            try:
                message = self.db.get_message_by_frame_id(msg.arbitration_id & 0x1F)
            except KeyError:
                continue
            signals = message.decode(msg.data, decode_choices=False)
            if message.name == "Heartbeat":
                self.state = int(signals["State"])
            elif message.name == "TelemetrySpeed":
                self.speed = float(signals["Speed"])


def target(t: float) -> float:
    return next(speed for start, speed in reversed(PROFILE) if t >= start)


def run(link: DriveLink) -> int:
    cycle = 0
    controlword = 0x06  # shutdown -> READY_TO_SWITCH_ON, then switch on (0x07), enable operation (0x0F)
    t0 = time.monotonic()
    worst = 0.0
    while (t := time.monotonic() - t0) < PROFILE[-1][0] + 0.5:
        link.receive()
        controlword = {1: 0x06, 2: 0x07, 3: 0x0F, 4: 0x0F}.get(link.state, controlword)
        if link.state == 7:
            print(f"drive in FAULT at t = {t:.2f} s", file=sys.stderr)
            return 1
        link.send("SpeedSetpoint", SpeedRef=target(t), AccelFeedForward=0.0)
        if cycle % COMMAND_EVERY == 0 or link.state != 4:
            link.send("Command", Controlword=controlword)
        for start, _ in PROFILE:  # the speed just before each change must have settled
            if start - 0.05 < t < start and start > 0.3:
                worst = max(worst, abs(link.speed - target(t)))
        cycle += 1
        time.sleep(max(0.0, t0 + cycle * SETPOINT_PERIOD_S - time.monotonic()))
    link.send("Command", Controlword=0x02)  # quick stop
    print(f"followed the profile: worst settled error {worst:.2f} rad/s, state {STATES[link.state]}")
    return 0 if worst < 5.0 else 1


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("-i", "--interface", default=None, help="python-can interface, e.g. socketcan")
    p.add_argument("-c", "--channel", default=None, help="channel, e.g. vcan0")
    p.add_argument("--node-id", type=int, default=1)
    p.add_argument("--embedded", action="store_true", help="start a real-time drive in this process (virtual bus)")
    p.add_argument("--log", type=Path, default=Path("command_script.log"), help="candump log of every frame")
    args = p.parse_args(argv)
    if args.embedded == (args.interface is not None):
        p.error("give either --embedded or --interface/--channel")
    rig = None
    if args.embedded:
        from host.testing import DriveRig

        rig = DriveRig()
        rig.start(args.node_id, pacing="realtime")
        kwargs = rig.bus_kwargs
    else:
        if args.channel is None:
            p.error("--interface needs --channel")
        kwargs = {"interface": args.interface, "channel": args.channel}
    bus = can.Bus(**kwargs)
    writer = can.Logger(str(args.log))
    try:
        return run(DriveLink(bus, args.node_id, writer))
    finally:
        writer.stop()
        bus.shutdown()
        if rig is not None:
            rig.close()


if __name__ == "__main__":
    sys.exit(main())
