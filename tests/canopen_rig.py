"""A CANopen face on a private virtual channel, stepped slice by slice by the test (no threads).

``CanopenRig.send(id, data)`` puts a frame on the bus and hands it to the face (a slice boundary);
``step(n)`` runs slices; ``frames`` holds everything the face sent, stamped with drive time.
"""

from __future__ import annotations

import struct
import uuid
from dataclasses import dataclass

import can

from firmware_sim.canopen_face.face import CanopenFace
from firmware_sim.config import DriveCfg
from firmware_sim.core import CoreCfg
from firmware_sim.drive import Drive


@dataclass(frozen=True)
class Sent:
    t_us: int
    can_id: int
    data: bytes


class CanopenRig:
    def __init__(self, node_id: int = 5, *, lockstep: bool = False, core_cfg: CoreCfg | None = None,
                 controller: str = "ptasmsc-v2", bench: bool = True) -> None:
        self.channel = f"pmsm-co-{uuid.uuid4().hex}"
        self.host_bus = can.Bus(interface="virtual", channel=self.channel)
        self.node_bus = can.Bus(interface="virtual", channel=self.channel)
        self.node_id = node_id
        self.face = CanopenFace.for_drive(self.node_bus, Drive(cfg=DriveCfg(), controller=controller), node_id,
                                          lockstep=lockstep, core_cfg=core_cfg, bench=bench)
        self.core = self.face.core
        self.frames: list[Sent] = []
        self.collect()

    def close(self) -> None:
        self.host_bus.shutdown()
        self.node_bus.shutdown()

    # --- host side ------------------------------------------------------------------------------
    def send(self, can_id: int, data: bytes = b"", **kw) -> object:
        msg = can.Message(arbitration_id=can_id, data=data, is_extended_id=kw.pop("is_extended_id", False), **kw)
        self.host_bus.send(msg)
        result = None
        while (got := self.node_bus.recv(timeout=0.0)) is not None:
            if self.face.accepts(got):
                result = self.face.receive(got)
        self.collect()
        return result

    def collect(self) -> None:
        while (msg := self.host_bus.recv(timeout=0.0)) is not None:
            self.frames.append(Sent(self.core.time_us, msg.arbitration_id, bytes(msg.data)))

    def step(self, slices: int = 1) -> None:
        for _ in range(slices):
            self.face.run_slice()
            self.collect()

    def sync(self) -> None:
        """A SYNC; in lockstep also its cycle and answer, as the pacing loop runs them."""
        request = self.send(0x080)
        if request is not None:
            for _ in range(request.ticks // self.core.slice_ticks):
                self.face.run_slice()
            self.face.answer_sync(request)
            self.collect()

    # --- services -------------------------------------------------------------------------------
    def nmt(self, command: int, node: int | None = None) -> None:
        self.send(0x000, bytes([command, self.node_id if node is None else node]))

    def sdo_raw(self, data: bytes) -> bytes | None:
        mark = len(self.frames)
        self.send(0x600 + self.node_id, data)
        answers = [f.data for f in self.frames[mark:] if f.can_id == 0x580 + self.node_id]
        return answers[-1] if answers else None

    def download(self, index: int, sub: int, value: int, size: int, signed: bool = False) -> int | None:
        """Expedited download; returns the abort code or None on success."""
        fmt = {1: "b", 2: "h", 4: "i"}[size] if signed else {1: "B", 2: "H", 4: "I"}[size]
        payload = struct.pack("<" + fmt, value).ljust(4, b"\0")
        answer = self.sdo_raw(struct.pack("<BHB", 0x23 | (4 - size) << 2, index, sub) + payload)
        return abort_code(answer)

    def upload(self, index: int, sub: int = 0) -> bytes | int:
        """Expedited or segmented upload: the data, or the abort code (int)."""
        answer = self.sdo_raw(struct.pack("<BHB", 0x40, index, sub) + b"\0" * 4)
        assert answer is not None
        if answer[0] == 0x80:
            return struct.unpack_from("<L", answer, 4)[0]
        if answer[0] & 0x02:  # expedited
            n = 4 - ((answer[0] >> 2) & 3)
            return answer[4:4 + n]
        size = struct.unpack_from("<L", answer, 4)[0]
        out, toggle = b"", 0
        while True:
            seg = self.sdo_raw(bytes([0x60 | toggle]) + b"\0" * 7)
            assert seg is not None and seg[0] != 0x80, seg
            out += seg[1:8 - ((seg[0] >> 1) & 7)]
            toggle ^= 0x10
            if seg[0] & 1:
                assert len(out) == size
                return out

    def read_int(self, index: int, sub: int = 0, signed: bool = False) -> int:
        data = self.upload(index, sub)
        assert isinstance(data, bytes), f"abort 0x{data:08X}"
        return int.from_bytes(data, "little", signed=signed)

    def operational_enabled(self, cw_sequence=(0x06, 0x07, 0x0F)) -> None:
        """NMT start and the CiA 402 walk to operation enabled by SDO."""
        self.nmt(0x01)
        for cw in cw_sequence:
            assert self.download(0x6040, 0, cw, 2) is None

    def sent(self, can_id: int, since: int = 0) -> list[Sent]:
        return [f for f in self.frames[since:] if f.can_id == can_id]

    def emcy_codes(self, since: int = 0) -> list[int]:
        return [struct.unpack_from("<H", f.data)[0] for f in self.sent(0x80 + self.node_id, since)]


def abort_code(answer: bytes | None) -> int | None:
    assert answer is not None, "no SDO answer"
    if answer[0] == 0x80:
        return struct.unpack_from("<L", answer, 4)[0]
    return None
