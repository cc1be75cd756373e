"""One pass over a log: timing, E2E, bus load, the drive's timeline and latencies, in bounded memory.

:func:`inspect_log` streams the log in chunks (:mod:`host.canlog_reader`), groups each chunk by identifier and feeds
the per-identifier analyses (:mod:`.timing`, :mod:`.e2e`), the load meter (:mod:`.busload`) and, for the
drive's messages named by :class:`~.protocol.DriveRoles`, the timeline and latency matchers. The result is
an :class:`Inspection`; :mod:`.report` turns it into JSON and text.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from host.canlog_reader import CHUNK_FRAMES, FrameChunk, LogError, LogSummary, iter_chunks
from host.errors import HostError
from host.inspect.busload import LoadMeter, frame_bits_actual, worst_case_bits
from host.inspect.drivefeed import Decimated, DriveFeed
from host.inspect.e2e import IdE2E
from host.inspect.latency import LatencyKind
from host.inspect.protocol import DriveRoles, KnownFrame, MessageMatcher, load_databases
from host.inspect.timeline import DriveTimeline
from host.inspect.timing import IdTiming, Tolerance

__all__ = ["BitrateError", "InspectOptions", "Inspection", "inspect_log", "key_text"]


class BitrateError(HostError):
    """The bit rate cannot carry the log's traffic (mean load above 100 %)."""


@dataclass(frozen=True)
class InspectOptions:
    """What to inspect with.

    :param dbc: databases; None for the project's drive and bench DBCs.
    :param use_dbc: False to inspect without any database (timing and load per identifier only).
    :param bitrate: bus bit rate (bit/s); None for the databases' ``Baudrate`` attribute.
    :param tolerance: period tolerance against ``GenMsgCycleTime``.
    :param window_s, step_s: bus-load sliding window and its bin width (s).
    :param exact_ids: match frame ids to the databases exactly (no drive node addressing).
    :param channel: inspect only the frames of this interface (required for a log of several).
    """

    dbc: tuple[Path, ...] | None = None
    use_dbc: bool = True
    bitrate: int | None = None
    tolerance: Tolerance = field(default_factory=Tolerance)
    window_s: float = 0.1
    step_s: float = 0.01
    exact_ids: bool = False
    channel: str | None = None
    roles: DriveRoles = field(default_factory=DriveRoles)
    chunk_frames: int = CHUNK_FRAMES


@dataclass
class Inspection:
    """Everything one pass found; see :func:`host.inspect.report.to_json` for the schema."""

    path: Path
    summary: LogSummary
    options: InspectOptions
    databases: list[str]
    first_t: float | None = None
    last_t: float | None = None
    frames: int = 0
    error_frames: int = 0
    fd_frames: int = 0
    remote_frames: int = 0
    extended_frames: int = 0
    known_frames: int = 0
    undecodable: int = 0
    timing: dict[int, IdTiming] = field(default_factory=dict)
    known: dict[int, KnownFrame | None] = field(default_factory=dict)
    e2e: dict[int, IdE2E] = field(default_factory=dict)
    load: LoadMeter | None = None
    bitrate_source: str | None = None
    timeline: DriveTimeline = field(default_factory=DriveTimeline)
    setpoint_latency: LatencyKind | None = None
    roles_missing: list[str] = field(default_factory=list)
    speed: Decimated = field(default_factory=Decimated)
    warnings: list[str] = field(default_factory=list)


def key_text(key: int) -> str:
    """Text of an identifier key (``arbitration id | extended << 32``): ``0x021`` (11-bit) or ``0x18FF0001x``
    (29-bit, x marks extended)."""
    arb, ext = key & 0x1FFFFFFF, bool(key >> 32)
    return f"0x{arb:08X}x" if ext else f"0x{arb:03X}"


def inspect_log(path: str | Path, options: InspectOptions | None = None,
                progress: Callable[[int], None] | None = None) -> Inspection:
    """Inspect ``path``; ``progress`` is called with the number of frames of each chunk.

    :raises LogError: unreadable or empty log.
    :raises DbcError: a database that does not load.
    :raises BitrateError: a bit rate that cannot carry the traffic.
    :raises HostError: a log with no frame the databases know.
    """
    options = options or InspectOptions()
    path = Path(path)
    databases = load_databases(list(options.dbc) if options.dbc else None) if options.use_dbc else []
    matcher = MessageMatcher(databases, exact_only=options.exact_ids)
    summary = LogSummary(path, path.suffix.lower())
    result = Inspection(path, summary, options, [label for label, _ in databases])
    bitrate, source = options.bitrate, "--bitrate"
    if bitrate is None and databases:
        bitrate, source = matcher.bitrate(), "the DBC's Baudrate attribute"
    if bitrate is not None:
        result.load = LoadMeter(bitrate, options.window_s, options.step_s)
        result.bitrate_source = source

    feed = None
    if databases:
        feed = DriveFeed(matcher, options.roles, undecodable=lambda: setattr(result, "undecodable",
                                                                              result.undecodable + 1))
        result.timeline, result.setpoint_latency, result.speed = feed.timeline, feed.setpoint_latency, feed.speed
        result.roles_missing = feed.missing

    for chunk in iter_chunks(path, summary, options.chunk_frames):
        chunk = _one_channel(chunk, summary, options.channel)
        if not len(chunk):
            continue
        _count(result, chunk)
        frames = np.flatnonzero(~chunk.error)
        keys = chunk.arb_id[frames].astype(np.int64) | (chunk.extended[frames].astype(np.int64) << 32)
        order = np.argsort(keys, kind="stable")
        for group in np.split(order, np.flatnonzero(np.diff(keys[order])) + 1):
            if group.size:
                _identifier(result, matcher if databases else None, feed, chunk, int(keys[group[0]]), frames[group])
        if feed is not None:
            feed.flush()
        if result.load is not None:
            load_idx = np.flatnonzero(~chunk.error & ~chunk.fd)
            ext, rem, dlc = chunk.extended[load_idx], chunk.remote[load_idx], chunk.dlc[load_idx]
            result.load.add(chunk.t[load_idx], worst_case_bits(dlc, ext, rem),
                            frame_bits_actual(chunk.arb_id[load_idx], ext, rem, dlc, chunk.data[load_idx]))
        if progress is not None:
            progress(len(chunk))
    _finish(result)
    return result


def _one_channel(chunk: FrameChunk, summary: LogSummary, channel: str | None) -> FrameChunk:
    """The chunk's frames of ``channel``; refuses a log of several interfaces without one."""
    if channel is not None:
        if channel not in summary.channels:
            return chunk.select(np.zeros(len(chunk), bool))
        return chunk.select(chunk.channel == summary.channels.index(channel))
    if len(summary.channels) > 1:
        raise HostError(f"{summary.path}: the log holds frames of {len(summary.channels)} interfaces "
                        f"({', '.join(summary.channels)}); inspect one bus at a time with --channel NAME")
    return chunk


def _count(result: Inspection, chunk: FrameChunk) -> None:
    """Frame counts and the log's time span."""
    result.frames += len(chunk)
    lo, hi = float(chunk.t.min()), float(chunk.t.max())
    result.first_t = lo if result.first_t is None else min(result.first_t, lo)
    result.last_t = hi if result.last_t is None else max(result.last_t, hi)
    result.error_frames += int(chunk.error.sum())
    result.fd_frames += int((chunk.fd & ~chunk.error).sum())
    result.remote_frames += int((chunk.remote & ~chunk.error).sum())
    result.extended_frames += int((chunk.extended & ~chunk.error).sum())


def _identifier(result: Inspection, matcher: MessageMatcher | None, feed: DriveFeed | None, chunk: FrameChunk,
                key: int, idx: np.ndarray) -> None:
    """One identifier's frames (indices ``idx``) of a chunk: timing, E2E and the drive's events."""
    if key not in result.timing:
        known = matcher.match(key & 0x1FFFFFFF, bool(key >> 32)) if matcher is not None else None
        result.known[key] = known
        cycle = known.message.cycle_time if known is not None else None
        result.timing[key] = IdTiming(cycle / 1000.0 if cycle else None, result.options.tolerance)
        if known is not None and known.protected:
            result.e2e[key] = IdE2E(known, key & 0x1FFFFFFF)
    known = result.known[key]
    result.timing[key].add(chunk.t[idx])
    if known is None:
        return
    result.known_frames += idx.size
    classic = ~chunk.fd[idx]
    if key in result.e2e:
        ci = idx[classic]
        result.e2e[key].add(chunk.t[ci], chunk.data[ci], chunk.dlc[ci], chunk.remote[ci],
                            [chunk.payload[i] for i in ci.tolist()])
    data_idx = idx[classic & ~chunk.remote[idx]]
    if feed is not None and data_idx.size:
        feed.frames(key, known, data_idx, chunk.t[data_idx], chunk.data[data_idx], chunk.dlc[data_idx])


def _finish(result: Inspection) -> None:
    """Close the load bins; refuse what cannot be judged at all."""
    path, summary = result.path, result.summary
    if result.frames == 0 and result.options.channel is not None and summary.frames:
        raise HostError(f"{path}: no frame on interface {result.options.channel!r}; the log has "
                        f"{', '.join(repr(c) for c in summary.channels)}")
    if result.frames == 0:
        raise LogError(f"{path}: the log holds no frames" + (f" ({summary.truncated_tail})"
                                                             if summary.truncated_tail else ""))
    if summary.truncated_tail:
        result.warnings.append(summary.truncated_tail)
    if result.databases and result.known_frames == 0:
        ids = ", ".join(key_text(k) for k in sorted(result.timing)[:8])
        raise HostError(f"{path}: none of the log's {len(result.timing)} identifiers ({ids}"
                        f"{', ...' if len(result.timing) > 8 else ''}) is in {', '.join(result.databases)}; "
                        "give the bus's DBC with --dbc, or --no-dbc for timing and load per identifier")
    load = result.load
    if load is not None:
        load.finish()
        worst, actual = load.mean(actual=False), load.mean(actual=True)
        if actual is not None and actual > 1.0:
            raise BitrateError(
                f"{path}: {load.bitrate} bit/s ({result.bitrate_source}) cannot carry this traffic: "
                f"{actual * load.bitrate:.0f} bit/s on average ({actual:.0%} load, worst case "
                f"{worst:.0%}); give the bus's bit rate with --bitrate")
        if load.peak_actual > 1.0:
            result.warnings.append(
                f"the busiest {load.window_s * 1e3:g} ms window needs {load.peak_actual:.0%} of "
                f"{load.bitrate} bit/s: the time stamps are not bus-accurate or the bit rate is wrong")
