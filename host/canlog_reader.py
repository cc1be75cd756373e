"""Streaming a CAN log as column chunks (numpy arrays), with bounded memory: the one log reader of
``pmsm-host inspect`` / ``compare`` (:mod:`host.inspect`) and ``pmsm-host analyze`` (:mod:`host.analysis.canlog`).

``candump -L`` logs (``.log``) are parsed here directly, a block of lines at a time (python-can's reader
builds one :class:`can.Message` per frame and runs at about 120k frames/s; this one at 800k+). Every other
format python-can reads (``.asc``, ``.blf``, ...) goes through :class:`can.LogReader` and is batched into
the same chunks. Blank lines and ``#`` comment lines of a ``.log`` are skipped; a malformed line is a
:class:`LogError` naming its number and showing it (or saying it is not text).

A chunk holds up to ``chunk_frames`` frames in log order. ``data`` keeps the first 8 payload bytes of each
frame (zero padded); ``payload`` keeps each frame's whole payload as hex text (CAN FD frames carry up to
64 bytes), for the frame-by-frame comparison.
"""

from __future__ import annotations

import struct
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from host.errors import HostError

__all__ = ["CHUNK_FRAMES", "FrameChunk", "LogError", "LogSummary", "iter_chunks"]

CHUNK_FRAMES = 65_536
"""Frames per chunk: large enough for numpy to pay, small enough to keep memory flat (~10 MB)."""

_CAN_ERR_FLAG = 0x20000000
_CAN_ID_MASK = 0x1FFFFFFF
_DIRECTIONS = (b"R", b"T", b"r", b"t")
_DIRECTION_SET = set(_DIRECTIONS)
_READ_ERRORS = (ValueError, struct.error, EOFError, UnicodeDecodeError, OSError, IndexError, KeyError)
"""What python-can's readers raise on a file that is not of their format (plus BLFParseError)."""


class LogError(HostError):
    """A log that cannot be read: missing, empty, garbage, or a malformed line (the message names it).

    Example scenarios:
    - a text file that is not a candump log (``line 1: not a candump -L line``);
    - a ``.blf`` file that is really something else;
    - a log with no frames at all.
    """


@dataclass
class FrameChunk:
    """Frames of a log, as columns. Times are the log's stamps (s)."""

    t: np.ndarray
    """Time stamps (s) relative to :attr:`LogSummary.origin`, float64."""
    arb_id: np.ndarray
    """Arbitration ids (11 or 29 bits), uint32."""
    extended: np.ndarray
    remote: np.ndarray
    fd: np.ndarray
    error: np.ndarray
    """Error frames (their id, dlc and data mean nothing)."""
    dlc: np.ndarray
    """Data bytes of data frames; the requested length (DLC field) of remote frames; uint8."""
    data: np.ndarray
    """First 8 payload bytes, (n, 8) uint8, zero padded."""
    payload: list[bytes]
    """Whole payload of each frame as hex text, as in the log (b"" for remote and error frames)."""
    channel: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int16))
    """Interface of each frame, as an index into :attr:`LogSummary.channels`; int16."""
    first_line: int = 0
    """Line (``.log``) or frame number (other formats) of the chunk's first frame, 1-based."""

    def __len__(self) -> int:
        return int(self.t.size)

    def select(self, mask: np.ndarray) -> FrameChunk:
        """The frames where ``mask`` is true, in order."""
        idx = np.flatnonzero(mask)
        return FrameChunk(self.t[idx], self.arb_id[idx], self.extended[idx], self.remote[idx], self.fd[idx],
                          self.error[idx], self.dlc[idx], self.data[idx], [self.payload[i] for i in idx.tolist()],
                          self.channel[idx], self.first_line)


@dataclass
class LogSummary:
    """What the reader noticed besides the frames (filled while streaming)."""

    path: Path
    format: str
    frames: int = 0
    truncated_tail: str | None = None
    """Set when the file ends in a cut-off line, which is ignored: the reason, in words."""
    origin: float | None = None
    """Whole seconds of the first stamp; chunk times are relative to it (log stamp = origin + t)."""
    channels: list[str] = field(default_factory=list)
    """Interface names in order of first appearance (``can0``, ``vcan0``; python-can's channel for other
    formats, ``""`` when it records none)."""

    def channel_code(self, name: str) -> int:
        """Index of interface ``name`` in :attr:`channels` (added on first sight)."""
        try:
            return self.channels.index(name)
        except ValueError:
            self.channels.append(name)
            return len(self.channels) - 1

    def relative(self, t: np.ndarray, decimals: int | None) -> np.ndarray:
        """``t − origin`` (setting the origin on the first call), rounded to the format's resolution.

        An epoch stamp in float64 has a step of 0.24 µs; relative to whole seconds and rounded to the
        log's µs the periods come out exact.
        """
        if t.size == 0:
            return t
        if self.origin is None:
            self.origin = float(np.floor(t[0]))
        rel = t - self.origin
        return np.round(rel, decimals) if decimals is not None else rel


def _empty_chunk() -> FrameChunk:
    z = np.zeros(0, bool)
    return FrameChunk(np.zeros(0), np.zeros(0, np.uint32), z, z, z, z, np.zeros(0, np.uint8),
                      np.zeros((0, 8), np.uint8), [], np.zeros(0, np.int16))


# --- candump -L ------------------------------------------------------------------------------------
@dataclass(slots=True)
class _Line:
    t: float
    arb_id: int
    extended: bool
    remote: bool
    fd: bool
    error: bool
    dlc: int
    payload: bytes
    channel: str = ""


def _parse_line(raw: bytes) -> _Line:
    """One candump -L line, strictly; ValueError with the reason in words."""
    parts = raw.split()
    if len(parts) not in (3, 4):
        raise ValueError("not a candump frame '(time) interface id#data'")
    stamp, channel, frame = parts[0], parts[1], parts[2]
    if len(parts) == 4 and parts[3] not in _DIRECTIONS:
        raise ValueError(f"unexpected field {parts[3]!r} after the frame")
    if not (stamp.startswith(b"(") and stamp.endswith(b")")):
        raise ValueError(f"time stamp {stamp!r} is not '(seconds)'")
    t = float(stamp[1:-1])
    if not np.isfinite(t):
        raise ValueError(f"time stamp {stamp!r} is not finite")
    id_hex, sep, rest = frame.partition(b"#")
    if not sep or len(id_hex) not in (3, 8):
        raise ValueError(f"frame {frame!r} has no 3- or 8-digit hex id before '#'")
    value = int(id_hex, 16)
    error = bool(len(id_hex) == 8 and value & _CAN_ERR_FLAG)
    extended = len(id_hex) == 8
    fd = rest.startswith(b"#")
    if fd:
        if len(rest) < 2 or rest[1:2] not in b"0123456789ABCDEFabcdef":
            raise ValueError(f"CAN FD frame {frame!r} lacks its flags digit")
        rest = rest[2:]
    remote = False
    if rest[:1] in (b"R", b"r"):
        remote = True
        dlc = int(rest[1:2], 16) if len(rest) > 1 else 0
        payload = b""
    else:
        rest = rest.split(b"_", 1)[0]  # classic CAN raw DLC 9..15 suffix (candump -8)
        if len(rest) % 2:
            raise ValueError(f"data {rest!r} has an odd number of hex digits")
        bytes.fromhex(rest.decode("ascii"))  # validates
        dlc = len(rest) // 2
        if dlc > (64 if fd else 8):
            raise ValueError(f"{dlc} data bytes is too long for a {'CAN FD' if fd else 'classic CAN'} frame")
        payload = rest
    return _Line(t, value & _CAN_ID_MASK, extended, remote, fd, error, dlc, payload, channel.decode("utf-8", "replace"))


def _skipped(raw: bytes) -> bool:
    """A blank or ``#`` comment line (no frame)."""
    text = raw.strip()
    return not text or text.startswith(b"#")


def _shown(raw: bytes) -> str:
    """A log line as the user should see it in an error: quoted text, or where it stops being text."""
    text = raw.rstrip(b"\r\n")[:80]
    try:
        return repr(text.decode("utf-8"))
    except UnicodeDecodeError as exc:
        return f"byte {text[exc.start]:#04x} at column {exc.start + 1} is not text (a binary file?)"


def _reason(exc: BaseException) -> str:
    """What python-can's reader tripped over, in words rather than Python's."""
    if isinstance(exc, UnicodeDecodeError):
        return (f"byte {exc.object[exc.start]:#04x} at offset {exc.start} of a line is not text "
                "(a binary file, or a log of another format?)")
    if isinstance(exc, ValueError) and "unpack" in str(exc):
        return "a line lacks the fields of a frame of this format"
    if isinstance(exc, struct.error | EOFError):
        return "the binary structure ends early or is corrupt (truncated or another format)"
    return f"{type(exc).__name__}: {exc}" if not isinstance(exc, OSError | ValueError) else str(exc)


def _chunk_from_lines(lines: list[_Line], first_line: int, summary: LogSummary) -> FrameChunk:
    n = len(lines)
    data = np.zeros((n, 8), np.uint8)
    for i, ln in enumerate(lines):
        if ln.payload:
            b = bytes.fromhex(ln.payload[:16].decode())
            data[i, : len(b)] = np.frombuffer(b, np.uint8)
    return FrameChunk(
        t=np.fromiter((ln.t for ln in lines), np.float64, n),
        arb_id=np.fromiter((ln.arb_id for ln in lines), np.uint32, n),
        extended=np.fromiter((ln.extended for ln in lines), bool, n),
        remote=np.fromiter((ln.remote for ln in lines), bool, n),
        fd=np.fromiter((ln.fd for ln in lines), bool, n),
        error=np.fromiter((ln.error for ln in lines), bool, n),
        dlc=np.fromiter((ln.dlc for ln in lines), np.uint8, n),
        data=data, payload=[ln.payload for ln in lines],
        channel=np.fromiter((summary.channel_code(ln.channel) for ln in lines), np.int16, n), first_line=first_line)


def _fast_chunk(lines: list[bytes], first_line: int, summary: LogSummary) -> FrameChunk | None:
    """The common case, vectorised: classic data frames, no blank lines, every line with or without the
    R/T field. None if any line needs the careful parser (which then names the faulty line)."""
    n = len(lines)
    tokens = b"".join(lines).split()
    per = len(tokens) // n if len(tokens) in (3 * n, 4 * n) else 0
    if not per or (per == 4 and not set(tokens[3::4]) <= _DIRECTION_SET):
        return None
    stamps = tokens[0::per]
    joined_stamps = b"".join(stamps)
    if joined_stamps.count(b"(") != n or joined_stamps.count(b")") != n:
        return None
    parts = b"#".join(tokens[2::per]).split(b"#")
    if len(parts) != 2 * n:
        return None  # a frame without '#', or a CAN FD frame ('##')
    ids = parts[0::2]
    datas = parts[1::2]
    names = tokens[1::per]
    try:
        t = np.fromiter(map(float, (x[1:-1] for x in stamps)), np.float64, n)
        id_len = np.fromiter(map(len, ids), np.int8, n)
        if not np.isin(id_len, (3, 8)).all():
            return None
        unique = {x: int(x, 16) for x in set(ids)}  # a log has few distinct ids
        arb = np.fromiter(map(unique.__getitem__, ids), np.int64, n)
        lens = np.fromiter(map(len, datas), np.int16, n)
        if (lens > 16).any() or (lens % 2).any():
            return None  # FD, RTR, odd digits: careful parser
        joined = b"".join(datas) if (lens == 16).all() else b"".join(d.ljust(16, b"0") for d in datas)
        data = np.frombuffer(bytes.fromhex(joined.decode("ascii")), np.uint8).reshape(n, 8)
    except (ValueError, UnicodeDecodeError):
        return None
    if not np.isfinite(t).all() or (arb > 0xFFFFFFFF).any():
        return None
    extended = id_len == 8
    error = extended & ((arb & _CAN_ERR_FLAG) != 0)
    codes = {x: summary.channel_code(x.decode("utf-8", "replace")) for x in dict.fromkeys(names)}  # log order
    return FrameChunk(t=t, arb_id=(arb & _CAN_ID_MASK).astype(np.uint32), extended=extended,
                      remote=np.zeros(n, bool), fd=np.zeros(n, bool), error=error,
                      dlc=(lens // 2).astype(np.uint8), data=data, payload=datas,
                      channel=np.fromiter(map(codes.__getitem__, names), np.int16, n), first_line=first_line)


def _mixed_chunk(block: list[bytes], start: int, summary: LogSummary) -> FrameChunk | None:
    """A block with a few remote, CAN FD or blank lines: those parsed one by one, the rest vectorised.

    None if the block is not like that (the careful parser then reads it all and names any bad line).
    """
    special = [k for k, ln in enumerate(block) if b"##" in ln or b"#R" in ln or b"#r" in ln or _skipped(ln)]
    if not special or len(special) > len(block) // 4:
        return None
    skip = set(special)
    plain_idx = [k for k in range(len(block)) if k not in skip]
    try:
        odd = [(k, _parse_line(block[k])) for k in special if not _skipped(block[k])]
    except (ValueError, UnicodeDecodeError):
        return None
    plain = _fast_chunk([block[k] for k in plain_idx], start, summary) if plain_idx else _empty_chunk()
    if plain is None:
        return None
    if not odd:
        plain.first_line = start
        return plain
    extra = _chunk_from_lines([ln for _, ln in odd], start, summary)
    order = np.argsort(np.array(plain_idx + [k for k, _ in odd]), kind="stable")
    payload = plain.payload + extra.payload
    return FrameChunk(
        t=np.concatenate([plain.t, extra.t])[order], arb_id=np.concatenate([plain.arb_id, extra.arb_id])[order],
        extended=np.concatenate([plain.extended, extra.extended])[order],
        remote=np.concatenate([plain.remote, extra.remote])[order], fd=np.concatenate([plain.fd, extra.fd])[order],
        error=np.concatenate([plain.error, extra.error])[order], dlc=np.concatenate([plain.dlc, extra.dlc])[order],
        data=np.concatenate([plain.data, extra.data])[order], payload=[payload[i] for i in order.tolist()],
        channel=np.concatenate([plain.channel, extra.channel])[order], first_line=start)


def _candump_chunks(path: Path, summary: LogSummary, chunk_frames: int) -> Iterator[FrameChunk]:
    line_no = 0
    with path.open("rb") as f:
        while True:
            block = f.readlines(chunk_frames * 56)
            if not block:
                return
            start = line_no + 1
            line_no += len(block)
            at_end = not block[-1].endswith(b"\n")
            chunk = _fast_chunk(block, start, summary)
            if chunk is None and not at_end:
                chunk = _mixed_chunk(block, start, summary)
            if chunk is None:
                parsed: list[_Line] = []
                for k, raw in enumerate(block):
                    if _skipped(raw):
                        continue
                    try:
                        parsed.append(_parse_line(raw))
                    except (ValueError, UnicodeDecodeError) as exc:
                        number = start + k
                        reason = "not text" if isinstance(exc, UnicodeDecodeError) else str(exc)
                        if at_end and k == len(block) - 1:
                            summary.truncated_tail = (f"line {number} is cut off ({reason}); it was ignored")
                            break
                        raise LogError(f"{path}: line {number}: {reason}: {_shown(raw)}") from None
                if not parsed:
                    continue
                chunk = _chunk_from_lines(parsed, start, summary)
            if at_end and summary.truncated_tail is None and not _skipped(block[-1]):
                summary.truncated_tail = (f"the file does not end with a newline: its last line ({line_no}) may be "
                                          "cut off; it was read as it stands")
            if not len(chunk):
                continue
            chunk.t = summary.relative(chunk.t, 6)  # candump stamps are whole µs
            summary.frames += len(chunk)
            yield chunk


# --- other formats (python-can) --------------------------------------------------------------------
def _python_can_chunks(path: Path, summary: LogSummary, chunk_frames: int) -> Iterator[FrameChunk]:
    import can
    from can.io.blf import BLFParseError

    errors = (*_READ_ERRORS, BLFParseError)
    if path.suffix.lower() == ".blf":
        with path.open("rb") as f:
            magic = f.read(4)
        if magic != b"LOGG":  # python-can's reader would leave the file open when it refuses it
            raise LogError(f"{path}: cannot read the log: not a BLF file (no LOGG signature)")
    try:
        reader = can.LogReader(str(path))
    except errors as exc:
        raise LogError(f"{path}: cannot read the log (not a valid {path.suffix} log): {_reason(exc)}") from None
    lines: list[_Line] = []
    number = 0
    try:
        for msg in reader:
            number += 1
            payload = bytes(msg.data or b"").hex().upper().encode() if not msg.is_remote_frame else b""
            lines.append(_Line(float(msg.timestamp), int(msg.arbitration_id) & _CAN_ID_MASK,
                               bool(msg.is_extended_id), bool(msg.is_remote_frame), bool(msg.is_fd),
                               bool(msg.is_error_frame), int(msg.dlc) if msg.is_remote_frame else len(msg.data),
                               payload, "" if msg.channel is None else str(msg.channel)))
            if len(lines) >= chunk_frames:
                summary.frames += len(lines)
                chunk = _chunk_from_lines(lines, number - len(lines) + 1, summary)
                chunk.t = summary.relative(chunk.t, 9)
                yield chunk
                lines = []
    except errors as exc:
        raise LogError(f"{path}: cannot read the log (not a valid {path.suffix} log) after frame {number}: "
                       f"{_reason(exc)}") from None
    finally:
        stop = getattr(reader, "stop", None)
        if stop is not None:
            stop()
    if lines:
        summary.frames += len(lines)
        chunk = _chunk_from_lines(lines, number - len(lines) + 1, summary)
        chunk.t = summary.relative(chunk.t, 9)
        yield chunk


def iter_chunks(path: str | Path, summary: LogSummary | None = None,
                chunk_frames: int = CHUNK_FRAMES) -> Iterator[FrameChunk]:
    """Stream ``path`` as :class:`FrameChunk` s in log order.

    :param summary: filled while streaming (frame count, a cut-off last line).
    :raises LogError: for a missing file, an unreadable format or a malformed line (with its number).
        An empty log yields nothing; the caller decides what that means.
    """
    path = Path(path)
    if not path.is_file():
        raise LogError(f"{path}: no such log file")
    summary = summary or LogSummary(path, path.suffix.lower())
    if path.suffix.lower() == ".log":
        yield from _candump_chunks(path, summary, chunk_frames)
    else:
        yield from _python_can_chunks(path, summary, chunk_frames)
