"""The emulated test bench (``dbc/bench.dbc``) next to the CANopen face.

Not part of the drive's CANopen device: the bench frames (load machine, cogging, plant shifts, sensor
noise in; ``BenchStatus`` out) keep the DBC bench's identifiers and E2E protection whatever face the
drive speaks, so a scenario's bench profile plays the same way through both faces. The bench addresses
drives by the DBC node id, so it serves CANopen node ids 1..31.
"""

from __future__ import annotations

import can

from firmware_sim.can_node.database import Codec, FrameError
from firmware_sim.core import DriveCore

BENCH_NODE_MAX = 31


class BenchPort:
    """Decodes bench frames for ``core`` and produces its ``BenchStatus`` frames."""

    def __init__(self, core: DriveCore, node_id: int) -> None:
        self.core = core
        self.codec = Codec(node_id)
        self._names = {m.name for m in self.codec.bench_db.messages}
        self._inputs = {m.name for m in self.codec.bench_db.messages if "Host" in m.senders}
        slice_ms = core.slice_s * 1e3
        cycle = self.codec.message("BenchStatus").cycle_time or 0
        self.status_period = max(1, int(round(cycle / slice_ms))) if cycle else 0

    def handle(self, msg: can.Message) -> bool:
        """Apply ``msg`` if it is a bench frame for this drive (True), counting a bad one; else False."""
        try:
            decoded = self.codec.decode(msg)
        except FrameError as exc:
            if exc.name not in self._names:
                return False
            if exc.name in self._inputs:
                self.core.counters.error(exc.kind)
            return True
        if decoded is None or decoded.name not in self._names:
            return False
        if decoded.name not in self._inputs:
            return True  # the bench's own frame, echoed by the interface (udp_multicast does)
        s, bench = decoded.signals, self.core.bench
        name = decoded.name
        if name == "BenchLoad":
            bench.set_load(float(s["LoadTorque"]), float(s["SineAmplitude"]), float(s["SineFrequency"]),
                           bool(s["SineEnable"]), bool(s["SinePhaseReset"]))
        elif name == "BenchCogging":
            bench.set_cogging(float(s["Harmonic6Amp"]), float(s["Harmonic12Amp"]))
        elif name == "BenchPlantShift":
            bench.set_plant_shift(s["RsFactor"], s["LFactor"], s["PsiFactor"], s["JFactor"], s["BFactor"])
        elif name == "BenchNoise":
            bench.set_noise(float(s["SpeedStd"]), float(s["CurrentStd"]), int(s["Seed"]))
        else:  # BenchSync belongs to the DBC face's lockstep; the CANopen clock is SYNC
            self.core.counters.error("refused")
            return True
        self.core.counters.accept(name)
        return True

    def status(self, slice_number: int) -> can.Message | None:
        """``BenchStatus`` when it is due after slice ``slice_number``."""
        if not self.status_period or slice_number % self.status_period:
            return None
        load, speed = self.core.bench.status()
        return self.codec.encode_saturated("BenchStatus", LoadTorque=load, TrueSpeed=speed)
