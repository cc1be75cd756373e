"""One pass over a log: timing, E2E, bus load, the drive's timeline and latencies, in bounded memory.

:func:`inspect_log` streams the log in chunks (:mod:`.frames`), groups each chunk by identifier and feeds
the per-identifier analyses (:mod:`.timing`, :mod:`.e2e`), the load meter (:mod:`.busload`) and, for the
drive's messages named by :class:`~.protocol.DriveRoles`, the timeline and latency matchers. The result is
an :class:`Inspection`; :mod:`.report` turns it into JSON and text.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from cantools.database.can import Message as DbcMessage
from cantools.database.can import Signal

from host.errors import HostError
from host.inspect.busload import LoadMeter, frame_bits_actual, worst_case_bits
from host.inspect.e2e import IdE2E
from host.inspect.frames import CHUNK_FRAMES, FrameChunk, LogError, LogSummary, iter_chunks
from host.inspect.latency import LatencyKind
from host.inspect.protocol import DriveRoles, KnownFrame, MessageMatcher, load_databases
from host.inspect.signals import can_extract, extract_signal
from host.inspect.timeline import DriveTimeline
from host.inspect.timing import IdTiming, Tolerance

__all__ = ["BitrateError", "InspectOptions", "Inspection", "inspect_log"]

_SPEED_POINTS = 8192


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
    """

    dbc: tuple[Path, ...] | None = None
    use_dbc: bool = True
    bitrate: int | None = None
    tolerance: Tolerance = field(default_factory=Tolerance)
    window_s: float = 0.1
    step_s: float = 0.01
    exact_ids: bool = False
    roles: DriveRoles = field(default_factory=DriveRoles)
    chunk_frames: int = CHUNK_FRAMES


@dataclass
class _Decimated:
    """(t, value) samples kept to at most :data:`_SPEED_POINTS` by doubling the stride."""

    stride: int = 1
    seen: int = 0
    t: list[float] = field(default_factory=list)
    v: list[float] = field(default_factory=list)

    def add(self, t: np.ndarray, v: np.ndarray) -> None:
        start = (-self.seen) % self.stride
        self.t.extend(t[start::self.stride].tolist())
        self.v.extend(v[start::self.stride].tolist())
        self.seen += t.size
        while len(self.t) > _SPEED_POINTS:
            self.t, self.v = self.t[::2], self.v[::2]
            self.stride *= 2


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
    speed: _Decimated = field(default_factory=_Decimated)
    warnings: list[str] = field(default_factory=list)


def _key(arb_id: int, extended: bool) -> int:
    return int(arb_id) | (int(extended) << 32)


def key_text(key: int) -> str:
    """``0x021`` (11-bit) or ``0x18FF0001x`` (29-bit, x marks extended)."""
    arb, ext = key & 0x1FFFFFFF, bool(key >> 32)
    return f"0x{arb:08X}x" if ext else f"0x{arb:03X}"


class _Roles:
    """The roles found in the databases: message name → handler setup."""

    def __init__(self, matcher: MessageMatcher, roles: DriveRoles) -> None:
        self.by_name: dict[str, DbcMessage] = {}
        for _, db in matcher.databases:
            for m in db.messages:
                self.by_name.setdefault(m.name, m)
        self.roles = roles
        self.missing: list[str] = []

    def signal(self, pair: tuple[str, str]) -> Signal | None:
        message = self.by_name.get(pair[0])
        if message is None:
            self.missing.append(f"{pair[0]}.{pair[1]}")
            return None
        try:
            signal = message.get_signal_by_name(pair[1])
        except KeyError:
            self.missing.append(f"{pair[0]}.{pair[1]}")
            return None
        return signal if can_extract(message, signal) else None

    def message(self, name: str) -> DbcMessage | None:
        message = self.by_name.get(name)
        if message is None:
            self.missing.append(name)
        return message


def _changes(values: np.ndarray, last: float | None) -> np.ndarray:
    """Indices where ``values`` differs from the value before (``last`` before the first)."""
    if values.size == 0:
        return np.zeros(0, np.int64)
    prev = np.empty_like(values)
    prev[1:] = values[:-1]
    prev[0] = values[0] if last is None else last
    changed = values != prev
    if last is None:
        changed[0] = True
    return np.flatnonzero(changed)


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

    roles = _Roles(matcher, options.roles)
    r = options.roles
    tl = result.timeline
    tl.state_signal, tl.fault_signal = roles.signal(r.state), roles.signal(r.fault)
    tl.controller_signal, tl.controlword_signal = roles.signal(r.controller), roles.signal(r.controlword)
    emergency = roles.message(r.emergency)
    tl.emergency_signals = {s.name: s for s in emergency.signals} if emergency is not None else {}
    response = roles.message(r.param_response)
    request = roles.message(r.param_request)
    select_signal = roles.signal(r.controller_select)
    if response is not None:
        try:
            tl.status_signal = response.get_signal_by_name(r.param_status)
        except KeyError:
            roles.missing.append(f"{r.param_response}.{r.param_status}")
    setpoint_signal, echo_signal, speed_signal = roles.signal(r.setpoint), roles.signal(r.setpoint_echo), \
        roles.signal(r.speed)
    if setpoint_signal is not None and echo_signal is not None:
        scale = abs(float(echo_signal.conversion.scale)) or 1.0
        result.setpoint_latency = LatencyKind("setpoint", 0.5 * scale if echo_signal.conversion.scale != 1 else 1e-9)
    result.roles_missing = roles.missing if databases else []
    write_op = None
    if request is not None:
        try:
            op_signal = request.get_signal_by_name(r.param_op)
            write_op = next((int(k) for k, v in (op_signal.choices or {}).items() if str(v) == r.param_write), None)
        except KeyError:
            roles.missing.append(f"{r.param_request}.{r.param_op}")
    last_values: dict[tuple[int, str], float] = {}
    lat = result.setpoint_latency

    def watch(key: int, name: str, values: np.ndarray) -> np.ndarray:
        idx = _changes(values, last_values.get((key, name)))
        if values.size:
            last_values[(key, name)] = float(values[-1])
        return idx

    def per_frame(message: DbcMessage, chunk: FrameChunk, i: int) -> dict[str, float] | None:
        try:
            return message.decode(bytes(chunk.data[i, : min(int(chunk.dlc[i]), 8)]), decode_choices=False,
                                  allow_truncated=True)
        except Exception:  # cantools DecodeError and friends: count, never stop
            result.undecodable += 1
            return None

    for chunk in iter_chunks(path, summary, options.chunk_frames):
        n = len(chunk)
        result.frames += n
        lo, hi = float(chunk.t.min()), float(chunk.t.max())
        result.first_t = lo if result.first_t is None else min(result.first_t, lo)
        result.last_t = hi if result.last_t is None else max(result.last_t, hi)
        result.error_frames += int(chunk.error.sum())
        result.fd_frames += int((chunk.fd & ~chunk.error).sum())
        result.remote_frames += int((chunk.remote & ~chunk.error).sum())
        result.extended_frames += int((chunk.extended & ~chunk.error).sum())
        frames = np.flatnonzero(~chunk.error)
        keys = chunk.arb_id[frames].astype(np.int64) | (chunk.extended[frames].astype(np.int64) << 32)
        order = np.argsort(keys, kind="stable")
        sorted_keys = keys[order]
        cuts = np.flatnonzero(np.diff(sorted_keys)) + 1
        records: list[tuple[int, Callable[[], None]]] = []
        for group in np.split(order, cuts):
            if group.size == 0:
                continue
            idx = frames[group]
            key = int(keys[group[0]])
            if key not in result.timing:
                known = matcher.match(key & 0x1FFFFFFF, bool(key >> 32)) if databases else None
                result.known[key] = known
                cycle = known.message.cycle_time if known is not None else None
                result.timing[key] = IdTiming(cycle / 1000.0 if cycle else None, options.tolerance)
                if known is not None and known.protected:
                    result.e2e[key] = IdE2E(known, key & 0x1FFFFFFF)
            known = result.known[key]
            t = chunk.t[idx]
            result.timing[key].add(t)
            if known is None:
                continue
            result.known_frames += idx.size
            classic = ~chunk.fd[idx]
            if key in result.e2e:
                ci = idx[classic]
                result.e2e[key].add(chunk.t[ci], chunk.data[ci], chunk.dlc[ci], chunk.remote[ci],
                                    [chunk.payload[i] for i in ci.tolist()])
            data_idx = idx[classic & ~chunk.remote[idx]]
            if data_idx.size == 0:
                continue
            node = known.node
            name = known.message.name
            data = chunk.data[data_idx]
            stamps = chunk.t[data_idx]
            if name == r.state[0] and tl.state_signal is not None:
                cols = [extract_signal(data, s) if s is not None else None
                        for s in (tl.state_signal, tl.fault_signal, tl.controller_signal)]
                changed = np.unique(np.concatenate([watch(key, sig_name, c) for sig_name, c in
                                                    zip(("state", "fault", "controller"), cols, strict=True)
                                                    if c is not None]))
                for j in changed.tolist():
                    vals = [None if c is None else int(c[j]) for c in cols]
                    records.append((int(data_idx[j]), lambda t=float(stamps[j]), v=vals, nd=node:
                                    tl.heartbeat(t, nd, *v)))
            if name == r.controlword[0] and tl.controlword_signal is not None:
                cw = extract_signal(data, tl.controlword_signal)
                for j in watch(key, "cw", cw).tolist():
                    records.append((int(data_idx[j]), lambda t=float(stamps[j]), v=int(cw[j]), nd=node:
                                    tl.controlword(t, nd, v)))
            if lat is not None and name == r.setpoint[0]:
                sp = extract_signal(data, setpoint_signal)  # type: ignore[arg-type]
                first = (key, "sp") not in last_values
                for j in watch(key, "sp", sp).tolist():
                    if first and j == 0:
                        continue
                    records.append((int(data_idx[j]), lambda t=float(stamps[j]), v=float(sp[j]), nd=node:
                                    lat.command(nd, t, v)))
            if name == r.setpoint_echo[0]:
                if lat is not None:
                    echo = extract_signal(data, echo_signal)  # type: ignore[arg-type]
                    for j in watch(key, "echo", echo).tolist():
                        records.append((int(data_idx[j]), lambda t=float(stamps[j]), v=float(echo[j]), nd=node:
                                        lat.effect(nd, t, v)))
                if speed_signal is not None and name == r.speed[0]:
                    result.speed.add(stamps, extract_signal(data, speed_signal))
            if emergency is not None and name == r.emergency:
                for j, i in enumerate(data_idx.tolist()):
                    sig = per_frame(known.message, chunk, i)
                    if sig is not None:
                        records.append((i, lambda t=float(stamps[j]), s=sig, nd=node: tl.emergency(
                            t, nd, s, r.emergency_code, r.emergency_register)))
            if select_signal is not None and name == r.controller_select[0]:
                for j, i in enumerate(data_idx.tolist()):
                    sig = per_frame(known.message, chunk, i)
                    if sig is not None:
                        extra = {k: v for k, v in sig.items() if k not in ("Crc", "Counter", r.controller_select[1])}
                        records.append((i, lambda t=float(stamps[j]), s=sig, e=extra, nd=node: tl.controller_select(
                            t, nd, int(s[r.controller_select[1]]), select_signal, e)))
            if request is not None and write_op is not None and name == r.param_request:
                for j, i in enumerate(data_idx.tolist()):
                    sig = per_frame(known.message, chunk, i)
                    if sig is not None and int(sig.get(r.param_op, -1)) == write_op:
                        records.append((i, lambda t=float(stamps[j]), s=sig, nd=node: tl.param_write(
                            t, nd, int(s[r.param_index]), float(s[r.param_value]))))
            if response is not None and name == r.param_response:
                for j, i in enumerate(data_idx.tolist()):
                    sig = per_frame(known.message, chunk, i)
                    if sig is not None:
                        records.append((i, lambda t=float(stamps[j]), s=sig, nd=node: tl.param_response(
                            t, nd, int(s[r.param_index]), int(s.get(r.param_status, 0)), float(s[r.param_value]))))
        records.sort(key=lambda rec: rec[0])
        for _, apply in records:
            apply()
        if result.load is not None:
            load_idx = np.flatnonzero(~chunk.error & ~chunk.fd)
            ext, rem, dlc = chunk.extended[load_idx], chunk.remote[load_idx], chunk.dlc[load_idx]
            result.load.add(chunk.t[load_idx], worst_case_bits(dlc, ext, rem),
                            frame_bits_actual(chunk.arb_id[load_idx], ext, rem, dlc, chunk.data[load_idx]))
        if progress is not None:
            progress(n)
    if result.frames == 0:
        raise LogError(f"{path}: the log holds no frames" + (f" ({summary.truncated_tail})"
                                                             if summary.truncated_tail else ""))
    if summary.truncated_tail:
        result.warnings.append(summary.truncated_tail)
    if databases and result.known_frames == 0:
        ids = ", ".join(key_text(k) for k in sorted(result.timing)[:8])
        raise HostError(f"{path}: none of the log's {len(result.timing)} identifiers ({ids}"
                        f"{', ...' if len(result.timing) > 8 else ''}) is in {', '.join(result.databases)}; "
                        "give the bus's DBC with --dbc, or --no-dbc for timing and load per identifier")
    if result.load is not None:
        result.load.finish()
        mean = result.load.mean(actual=False)
        actual = result.load.mean(actual=True)
        if actual is not None and actual > 1.0:
            raise BitrateError(
                f"{path}: {result.load.bitrate} bit/s ({result.bitrate_source}) cannot carry this traffic: "
                f"{actual * result.load.bitrate:.0f} bit/s on average ({actual:.0%} load, worst case "
                f"{mean:.0%}); give the bus's bit rate with --bitrate")
        if result.load.peak_actual > 1.0:
            result.warnings.append(
                f"the busiest {result.load.window_s * 1e3:g} ms window needs {result.load.peak_actual:.0%} of "
                f"{result.load.bitrate} bit/s: the time stamps are not bus-accurate or the bit rate is wrong")
    return result
