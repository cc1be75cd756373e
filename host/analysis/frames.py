"""CAN logs read as blocks of frames in numpy columns, and DBC signals decoded a block at a time.

Analysing a long log frame by frame in Python (python-can's reader, then cantools per frame) runs
at ~60k frames/s and holds everything in lists. Here a log is read in blocks of up to
``BLOCK_FRAMES`` frames (:class:`FrameBlock`: time stamps, ids, lengths, payload bytes), so memory
stays bounded, and a signal is decoded for a whole block with integer operations driven by the
cantools signal definition (start bit, length, sign, scale, offset: the DBC stays the only source of
the layout).

- candump ``.log`` (the supervisor's default format) has a vectorised reader that checks every line
  and names the line that is not candump;
- every other format python-can reads (``.asc``, ``.blf``, ...) goes through ``can.LogReader``.
"""

from __future__ import annotations

import re
import struct
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from host.errors import HostError

BLOCK_FRAMES = 200_000
BLOCK_BYTES = 8 << 20
"""Bytes of a candump log read per block (~150k frames)."""

# (timestamp) interface id#data  with an optional trailing direction / flags field
_CANDUMP = re.compile(rb"\((\d+(?:\.\d*)?)\) +(\S+) +([0-9A-Fa-f]{1,8})#(R\d?|[0-9A-Fa-f]*)(?: +\S+)?\s*")
_CANDUMP_LINE = re.compile(rb"^\((\d+(?:\.\d*)?)\) +\S+ +([0-9A-Fa-f]{1,8})#([0-9A-Fa-f]{0,16})(?: +\S+)?[ \t\r]*$",
                           re.MULTILINE)
"""One whole candump line, for the one-pass reader (anything else goes to the line-by-line reader)."""


class LogFormatError(HostError):
    """The file is not a CAN log of the format its suffix says; the message names where it goes wrong."""


@dataclass
class FrameBlock:
    """Frames in columns: stamp (s), arbitration id, extended flag, length, payload (n × 8, zero-padded)."""

    t: np.ndarray
    ids: np.ndarray
    ext: np.ndarray
    dlc: np.ndarray
    data: np.ndarray

    def __len__(self) -> int:
        return int(self.t.size)

    def select(self, mask: np.ndarray) -> FrameBlock:
        return FrameBlock(self.t[mask], self.ids[mask], self.ext[mask], self.dlc[mask], self.data[mask])


def read_blocks(path: Path) -> Iterator[FrameBlock]:
    """Blocks of frames of the log at ``path`` (LogFormatError, naming the place, if it is not one)."""
    path = Path(path)
    if path.suffix.lower() == ".log":
        yield from _candump_blocks(path)
    else:
        yield from _python_can_blocks(path)


def _candump_blocks(path: Path) -> Iterator[FrameBlock]:
    """Blocks of a candump log: one regex pass per block (C speed); a block with anything else (blank,
    comment, remote or malformed lines) is read line by line, which names a malformed line."""
    line_no = 0
    with open(path, "rb") as fh:
        while True:
            data = fh.read(BLOCK_BYTES)
            if not data:
                return
            if not data.endswith(b"\n"):
                data += fh.readline()  # whole lines only
            lines = data.count(b"\n") + (not data.endswith(b"\n"))
            found = _CANDUMP_LINE.findall(data)
            if len(found) == lines and data.endswith(b"\n") and not any(len(f[2]) % 2 for f in found):
                if found:
                    yield _block_from_text([f[0] for f in found], [f[1] for f in found], [f[2] for f in found])
            else:
                block = _parse_lines(path, data.splitlines(keepends=True), line_no, at_end=not fh.peek(1))
                if block is not None:
                    yield block
            line_no += lines


def _parse_lines(path: Path, raws: list[bytes], line_no: int, at_end: bool) -> FrameBlock | None:
    stamps, ids, datas = [], [], []
    for i, raw in enumerate(raws):
        line_no += 1
        if not raw.strip() or raw.startswith(b"#"):
            continue
        m = _CANDUMP.fullmatch(raw)
        if m is None and at_end and i == len(raws) - 1 and not raw.endswith(b"\n"):
            continue  # a last line cut short (the writer was interrupted): not a frame
        if m is None:
            raise LogFormatError(f"{path}: line {line_no} is not a candump frame "
                                 f"'(time) interface id#data': {_shown(raw)}")
        payload = m.group(4)
        if payload[:1] in (b"R", b"r"):
            continue  # remote frames carry no signals
        if len(payload) % 2 or len(payload) > 16:
            raise LogFormatError(f"{path}: line {line_no}: payload {payload.decode('ascii', 'replace')!r} "
                                 "is not 0 to 8 whole bytes of hex")
        stamps.append(m.group(1))
        ids.append(m.group(3))
        datas.append(payload)
    return _block_from_text(stamps, ids, datas) if stamps else None


def _shown(raw: bytes) -> str:
    text = raw.rstrip(b"\r\n")[:80]
    try:
        return repr(text.decode("utf-8"))
    except UnicodeDecodeError as exc:
        return f"byte {text[exc.start]:#04x} at column {exc.start + 1} is not text (a binary file?)"


def _block_from_text(stamps: list[bytes], ids: list[bytes], datas: list[bytes]) -> FrameBlock:
    n = len(stamps)
    t = np.array(stamps).astype(np.float64)
    id_cache: dict[bytes, tuple[int, bool]] = {}
    id_arr = np.empty(n, dtype=np.int64)
    ext = np.empty(n, dtype=bool)
    for i, text in enumerate(ids):
        hit = id_cache.get(text)
        if hit is None:
            hit = id_cache[text] = (int(text, 16), len(text) > 3)
        id_arr[i], ext[i] = hit
    dlc = np.fromiter((len(d) // 2 for d in datas), dtype=np.uint8, count=n)
    data = np.zeros((n, 8), dtype=np.uint8)
    full = dlc == 8
    if full.all():
        data[:] = np.frombuffer(bytes.fromhex(b"".join(datas).decode("ascii")), dtype=np.uint8).reshape(n, 8)
    else:
        for i, d in enumerate(datas):
            if d:
                row = bytes.fromhex(d.decode("ascii"))
                data[i, :len(row)] = np.frombuffer(row, dtype=np.uint8)
    return FrameBlock(t, id_arr, ext, dlc, data)


def _python_can_blocks(path: Path) -> Iterator[FrameBlock]:
    import can
    from can.io.blf import BLFParseError

    errors = (ValueError, struct.error, BLFParseError, EOFError, UnicodeDecodeError, IndexError, KeyError)
    try:
        reader = can.LogReader(str(path))
    except (*errors, OSError) as exc:
        raise LogFormatError(f"{path}: cannot read it as a {path.suffix or 'CAN'} log: {exc}") from None
    rows: list[tuple[float, int, bool, int, bytes]] = []
    count = 0
    try:
        for msg in reader:
            count += 1
            if msg.is_error_frame or msg.is_remote_frame:
                continue
            rows.append((float(msg.timestamp), int(msg.arbitration_id), bool(msg.is_extended_id), int(msg.dlc),
                         bytes(msg.data)))
            if len(rows) >= BLOCK_FRAMES:
                yield _block_from_rows(rows)
                rows = []
    except (*errors, OSError) as exc:
        raise LogFormatError(f"{path}: not a valid {path.suffix} log after {count} frames: {_reason(exc)}") from None
    finally:
        stop = getattr(reader, "stop", None)
        if stop is not None:
            stop()
    if rows:
        yield _block_from_rows(rows)


def _reason(exc: BaseException) -> str:
    """What python-can's reader tripped over, in words rather than Python's."""
    if isinstance(exc, UnicodeDecodeError):
        return (f"byte {exc.object[exc.start]:#04x} at offset {exc.start} of a line is not text "
                "(a binary file, or a log of another format?)")
    if isinstance(exc, ValueError) and "unpack" in str(exc):
        return "a line lacks the fields of a frame of this format"
    if isinstance(exc, struct.error | EOFError):
        return "the binary structure ends early or is corrupt (truncated or another format)"
    return f"{type(exc).__name__}: {exc}"


def _block_from_rows(rows: list[tuple[float, int, bool, int, bytes]]) -> FrameBlock:
    n = len(rows)
    data = np.zeros((n, 8), dtype=np.uint8)
    for i, (_, _, _, _, payload) in enumerate(rows):
        data[i, :min(8, len(payload))] = np.frombuffer(payload[:8], dtype=np.uint8)
    return FrameBlock(np.array([r[0] for r in rows]), np.array([r[1] for r in rows], dtype=np.int64),
                      np.array([r[2] for r in rows], dtype=bool), np.array([r[3] for r in rows], dtype=np.uint8),
                      data)


def decode_signal(signal: object, data: np.ndarray) -> np.ndarray:
    """Physical values of a cantools little-endian ``signal`` for every row of ``data`` (n × 8 bytes)."""
    if getattr(signal, "byte_order", "little_endian") != "little_endian":
        raise NotImplementedError(f"signal {signal.name}: only little-endian signals are decoded in bulk")  # type: ignore[attr-defined]
    words = np.ascontiguousarray(data).view("<u8").ravel()
    start, length = int(signal.start), int(signal.length)  # type: ignore[attr-defined]
    raw = words >> np.uint64(start)
    if length < 64:
        raw = raw & np.uint64((1 << length) - 1)
    if signal.is_signed:  # type: ignore[attr-defined]
        values = raw.astype(np.int64)
        if length < 64:
            values = np.where(values >= (1 << (length - 1)), values - (1 << length), values)
    else:
        values = raw
    return values.astype(np.float64) * float(signal.scale) + float(signal.offset)  # type: ignore[attr-defined]
