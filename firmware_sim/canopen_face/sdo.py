"""SDO server (CiA 301 expedited and segmented transfer), written by hand for the drive.

The ``canopen`` package's ``SdoServer`` sends its answers from inside the network's receive thread
and leaves a few protocol errors unanswered (a segment with no transfer open; an abort before any
request). This server is a pure function of the request bytes and its own transfer state: the node
calls :meth:`SdoServer.handle` at a slice boundary and sends what it returns, so timing stays
deterministic and every malformed request is answered with an abort, never an exception.
Block transfer is not supported (answered with abort 0x05040001, as CiA 301 allows).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

from firmware_sim.canopen_face import objects as ob
from firmware_sim.canopen_face.objects import ObjectStore, SdoAbortError

_HEAD = struct.Struct("<BHB")


@dataclass
class _Transfer:
    """An open segmented transfer."""

    upload: bool
    index: int
    subindex: int
    toggle: int = 0
    buffer: bytearray | None = None
    size: int | None = None


class SdoServer:
    """One SDO server channel over an :class:`ObjectStore`.

    ``aborts`` counts the abort responses sent (the face reports it in 0x2010).
    """

    def __init__(self, store: ObjectStore) -> None:
        self.store = store
        self._transfer: _Transfer | None = None
        self.aborts = 0
        self.last_abort: int | None = None
        self.writes = 0

    def reset(self) -> None:
        """Drop an open transfer (NMT reset communication)."""
        self._transfer = None

    def handle(self, data: bytes) -> bytes | None:
        """The 8-byte response to one request frame, or None (a client's abort needs no answer)."""
        if len(data) != 8:
            index, sub = (_HEAD.unpack_from(bytes(data).ljust(4, b"\0"))[1:] if data else (0, 0))
            return self._abort(index, sub, ob.INVALID_COMMAND_SPECIFIER)
        command, index, sub = _HEAD.unpack_from(data)
        ccs = command >> 5
        transfer = self._transfer
        try:
            if ccs == 1:
                return self._initiate_download(command, index, sub, data)
            if ccs == 2:
                return self._initiate_upload(index, sub)
            if ccs == 0:
                return self._download_segment(command, data)
            if ccs == 3:
                return self._upload_segment(command)
            if ccs == 4:  # abort from the client: drop the transfer, no answer
                self._transfer = None
                return None
            raise SdoAbortError(ob.INVALID_COMMAND_SPECIFIER)  # 5/6 block transfer, 7 undefined
        except SdoAbortError as exc:
            self._transfer = None
            if ccs in (0, 3) and transfer is not None:
                index, sub = transfer.index, transfer.subindex
            elif ccs in (0, 3):
                index = sub = 0
            return self._abort(index, sub, exc.code)

    def _abort(self, index: int, sub: int, code: int) -> bytes:
        self.aborts += 1
        self.last_abort = code
        return struct.pack("<BHBL", 0x80, index, sub, code)

    # --- download (client writes) ---------------------------------------------------------------
    def _initiate_download(self, command: int, index: int, sub: int, data: bytes) -> bytes:
        self._transfer = None
        expedited, size_given = bool(command & 0x02), bool(command & 0x01)
        var = self.store.variable(index, sub)  # object / sub-index must exist before anything else
        if not var.writable:
            raise SdoAbortError(ob.WRITE_READ_ONLY)
        if expedited:
            if size_given:
                payload = data[4:8 - ((command >> 2) & 0x3)]
            else:
                payload = data[4:4 + min(4, max(1, len(var) // 8))]
            self.store.write(index, sub, payload)
            self.writes += 1
        else:
            size = struct.unpack_from("<L", data, 4)[0] if size_given else None
            self._transfer = _Transfer(False, index, sub, buffer=bytearray(), size=size)
        return _HEAD.pack(0x60, index, sub) + b"\0" * 4

    def _download_segment(self, command: int, data: bytes) -> bytes:
        t = self._transfer
        if t is None or t.upload or t.buffer is None:
            raise SdoAbortError(ob.INVALID_COMMAND_SPECIFIER)
        toggle = command & 0x10
        if toggle != t.toggle:
            raise SdoAbortError(ob.TOGGLE_NOT_ALTERNATED)
        unused = (command >> 1) & 0x7
        t.buffer.extend(data[1:8 - unused])
        if t.size is not None and len(t.buffer) > t.size:
            raise SdoAbortError(ob.LENGTH_TOO_HIGH)
        if len(t.buffer) > 4096:
            raise SdoAbortError(ob.LENGTH_TOO_HIGH)
        t.toggle ^= 0x10
        if command & 0x01:  # last segment
            self._transfer = None
            if t.size is not None and len(t.buffer) != t.size:
                raise SdoAbortError(ob.LENGTH_MISMATCH)
            self.store.write(t.index, t.subindex, bytes(t.buffer))
            self.writes += 1
        return bytes([0x20 | toggle]) + b"\0" * 7

    # --- upload (client reads) ------------------------------------------------------------------
    def _initiate_upload(self, index: int, sub: int) -> bytes:
        self._transfer = None
        payload = self.store.read(index, sub)
        if 0 < len(payload) <= 4:
            n = 4 - len(payload)
            return _HEAD.pack(0x43 | n << 2, index, sub) + payload + b"\0" * n
        self._transfer = _Transfer(True, index, sub, buffer=bytearray(payload))
        return _HEAD.pack(0x41, index, sub) + struct.pack("<L", len(payload))

    def _upload_segment(self, command: int) -> bytes:
        t = self._transfer
        if t is None or not t.upload or t.buffer is None:
            raise SdoAbortError(ob.INVALID_COMMAND_SPECIFIER)
        toggle = command & 0x10
        if toggle != t.toggle:
            raise SdoAbortError(ob.TOGGLE_NOT_ALTERNATED)
        chunk, t.buffer = t.buffer[:7], t.buffer[7:]
        t.toggle ^= 0x10
        last = not t.buffer
        if last:
            self._transfer = None
        return bytes([toggle | (7 - len(chunk)) << 1 | int(last)]) + bytes(chunk) + b"\0" * (7 - len(chunk))
