"""Compare two CAN logs: frame by frame when they are lockstep runs, else signal by signal.

**Frames** (lockstep runs of the same scenario: the same frames at the same times since the first
frame): the logs are walked together; the first frame whose time, identifier, kind or payload differs is
the answer, decoded with the DBCs and said in words. With ``signals``, only those signals' messages are
compared by content; with tolerances, a payload whose decoded signals all agree within them counts as
equal.

**Signals** (any two runs): each selected signal of each log is put on a common time base — the first
log's sample times inside the overlap of both logs (times since each log's first frame) — with the second
log's most recent value at or before each time; the first time ``|a − b|`` exceeds the signal's tolerance
is the answer. Memory grows with the selected signals' samples (16 bytes each), not with the log.

``mode="auto"`` picks frames when at least 95 % of the first :data:`PROBE_FRAMES` frames of both logs are
the same (time, identifier) pairs.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from host.canlog_reader import FrameChunk, LogError, LogSummary, iter_chunks
from host.errors import HostError
from host.inspect.inspector import key_text
from host.inspect.protocol import E2E_SIGNALS, DriveRoles, KnownFrame, MessageMatcher, load_databases
from host.inspect.signals import can_extract, extract_signal
from host.inspect.timeline import choice_name

__all__ = ["PROBE_FRAMES", "CompareOptions", "CompareResult", "compare_logs"]

PROBE_FRAMES = 1000


@dataclass(frozen=True)
class CompareOptions:
    """:param signals: ``Message.Signal`` or bare signal names; empty for all.
    :param tolerances: absolute tolerance by signal name (``Message.Signal`` or bare), ``"*"`` for all others.
    :param mode: ``"auto"``, ``"frames"`` or ``"signals"``.
    """

    signals: tuple[str, ...] = ()
    tolerances: dict[str, float] = field(default_factory=dict)
    mode: str = "auto"
    dbc: tuple[Path, ...] | None = None
    use_dbc: bool = True
    ignore: tuple[str, ...] = DriveRoles().wall_clock
    """Messages (``Message``) or signals (``Message.Signal``) whose content is not compared."""


@dataclass
class CompareResult:
    """Outcome: ``equal`` and, when not, the first difference in words."""

    mode: str
    equal: bool
    summary: str
    first_difference: dict | None = None
    compared: dict = field(default_factory=dict)

    def to_json(self) -> dict:
        return {"mode": self.mode, "equal": self.equal, "summary": self.summary,
                "first_difference": self.first_difference, "compared": self.compared}


def _single_bus(path: Path) -> Iterator[FrameChunk]:
    """The log's chunks; a log of several interfaces is refused (compare one bus at a time)."""
    summary = LogSummary(path, path.suffix.lower())
    for chunk in iter_chunks(path, summary):
        if len(summary.channels) > 1:
            raise HostError(f"{path}: the log holds frames of {len(summary.channels)} interfaces "
                            f"({', '.join(summary.channels)}); compare logs of one bus")
        yield chunk


class _Frames:
    """A log as a stream of frame columns relative to its first frame (µs), re-chunked on demand."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self._chunks: Iterator[FrameChunk] = _single_bus(path)
        self._buf: list[FrameChunk] = []
        self._offset = 0  # frames of _buf[0] already consumed
        self.t0: float | None = None
        self.consumed = 0
        self.done = False

    def _fill(self, need: int) -> int:
        have = sum(len(c) for c in self._buf) - self._offset
        while have < need and not self.done:
            try:
                chunk = next(self._chunks)
            except StopIteration:
                self.done = True
                break
            if self.t0 is None and len(chunk):
                self.t0 = float(chunk.t[0])
            self._buf.append(chunk)
            have += len(chunk)
        return have

    def take(self, n: int) -> dict | None:
        """The next ``n`` frames (fewer at the end) as columns, or None when the log is exhausted."""
        have = self._fill(n)
        if have == 0:
            return None
        n = min(n, have)
        parts: dict[str, list] = {k: [] for k in ("t", "arb", "ext", "remote", "fd", "error", "dlc", "data", "payload")}
        left = n
        while left:
            c = self._buf[0]
            a = self._offset
            b = min(len(c), a + left)
            parts["t"].append(c.t[a:b])
            parts["arb"].append(c.arb_id[a:b])
            parts["ext"].append(c.extended[a:b])
            parts["remote"].append(c.remote[a:b])
            parts["fd"].append(c.fd[a:b])
            parts["error"].append(c.error[a:b])
            parts["dlc"].append(c.dlc[a:b])
            parts["data"].append(c.data[a:b])
            parts["payload"].append(c.payload[a:b])
            left -= b - a
            if b == len(c):
                self._buf.pop(0)
                self._offset = 0
            else:
                self._offset = b
        out = {k: np.concatenate(v) for k, v in parts.items() if k != "payload"}
        out["payload"] = [p.upper() for chunk in parts["payload"] for p in chunk]
        out["t_us"] = np.rint((out["t"] - (self.t0 or 0.0)) * 1e6).astype(np.int64)
        out["index"] = np.arange(self.consumed, self.consumed + n)
        self.consumed += n
        return out


def _label(known: KnownFrame | None, arb: int, ext: bool) -> str:
    key = key_text(int(arb) | (int(ext) << 32))
    return f"{known.label} ({key})" if known else f"unknown frame {key}"


def _describe(cols: dict, i: int, matcher: MessageMatcher | None) -> str:
    """``TelemetrySpeed@1 (0x030) at t = 0.005000 s`` (with the frame kind when it is not a data frame)."""
    arb, ext = int(cols["arb"][i]), bool(cols["ext"][i])
    known = matcher.match(arb, ext) if matcher else None
    if cols["error"][i]:
        what = "an error frame"
    else:
        kind = "remote frame " if cols["remote"][i] else "CAN FD frame " if cols["fd"][i] else ""
        what = f"{kind}{_label(known, arb, ext)}"
    return f"{what} at t = {cols['t_us'][i] / 1e6:.6f} s"


class _Selection:
    """Which signals are compared, and with what tolerance."""

    def __init__(self, matcher: MessageMatcher | None, options: CompareOptions) -> None:
        self.options = options
        self.wanted: set[tuple[str, str]] | None = None
        if options.signals:
            if matcher is None:
                raise HostError("--signals needs a DBC to decode the frames")
            self.wanted = set()
            names = {(m.name, s.name) for _, db in matcher.databases for m in db.messages for s in m.signals}
            for spec in options.signals:
                if "." in spec:
                    msg, sig = spec.split(".", 1)
                    if (msg, sig) not in names:
                        raise HostError(f"--signals {spec}: no signal {sig} in message {msg} of the DBCs")
                    self.wanted.add((msg, sig))
                else:
                    hits = {p for p in names if p[1] == spec}
                    if not hits:
                        raise HostError(f"--signals {spec}: no signal of that name in the DBCs")
                    self.wanted |= hits
        for name in options.tolerances:
            if name != "*" and matcher is not None:
                known = {f"{m.name}.{s.name}" for _, db in matcher.databases for m in db.messages for s in m.signals}
                bare = {n.split(".", 1)[1] for n in known}
                if name not in known and name not in bare:
                    raise HostError(f"--tol {name}=...: no signal of that name in the DBCs")

    def selects(self, message: str, signal: str) -> bool:
        if message in self.options.ignore or f"{message}.{signal}" in self.options.ignore:
            return False
        if signal in E2E_SIGNALS and self.wanted is None:
            return False  # the E2E bytes follow the payload; the signals themselves are compared
        return self.wanted is None or (message, signal) in self.wanted

    def message_selected(self, message: str) -> bool:
        if message in self.options.ignore:
            return False
        return self.wanted is None or any(m == message for m, _ in self.wanted)

    def tolerance(self, message: str, signal: str) -> float:
        tol = self.options.tolerances
        return float(tol.get(f"{message}.{signal}", tol.get(signal, tol.get("*", 0.0))))


def _payload_difference(known: KnownFrame, a: bytes, b: bytes, sel: _Selection) -> list[dict]:
    """Signals (selected) that differ beyond tolerance between payloads ``a`` and ``b`` (hex)."""
    message = known.message
    try:
        va = message.decode(bytes.fromhex(a.decode()), decode_choices=False, allow_truncated=True)
        vb = message.decode(bytes.fromhex(b.decode()), decode_choices=False, allow_truncated=True)
    except Exception as exc:  # cantools decode errors: the bytes differ and cannot be decoded
        return [{"signal": None, "a": a.decode(), "b": b.decode(), "reason": f"undecodable: {exc}"}]
    out = []
    for signal in message.signals:
        name = signal.name
        if not sel.selects(message.name, name) or name not in va or name not in vb:
            continue
        x, y = float(va[name]), float(vb[name])
        if not (abs(x - y) <= sel.tolerance(message.name, name) or (x != x and y != y)):
            out.append({"signal": name, "a": x, "b": y, "unit": signal.unit or "",
                        "a_name": choice_name(signal, x), "b_name": choice_name(signal, y),
                        "tolerance": sel.tolerance(message.name, name)})
    return out


def _value_words(value: float, name: str | None, unit: str) -> str:
    text = f"{name} ({value:g})" if name else f"{value:g}"
    return f"{text} {unit}" if unit else text


def _signal_words(d: dict) -> str:
    if not d["signal"]:
        return d["reason"]
    return (f"{d['signal']} {_value_words(d['a'], d['a_name'], d['unit'])} in A, "
            f"{_value_words(d['b'], d['b_name'], d['unit'])} in B")


def _ends(compared: int, ca: dict | None, cb: dict | None, k: int, matcher: MessageMatcher | None) -> CompareResult:
    """One log ended after ``compared`` frames; the other goes on with its frame ``k`` of this block."""
    longer, other, cols = ("B", "A", cb) if ca is None or (cb is not None and len(cb["t_us"]) > k) else ("A", "B", ca)
    text = (f"{other} ends after {compared} frames; {longer} goes on with frame {compared + 1}: "
            f"{_describe(cols, k, matcher)}")  # type: ignore[arg-type]
    return CompareResult("frames", False, text, {"frame": compared + 1, "kind": "length", "text": text},
                         {"frames": compared})


def _content_difference(ca: dict, cb: dict, i: int, matcher: MessageMatcher | None,
                        sel: _Selection) -> CompareResult | None:
    """The difference of two frames at the same time and id whose payloads differ, or None if it does not count."""
    arb, ext = int(ca["arb"][i]), bool(ca["ext"][i])
    known = matcher.match(arb, ext) if matcher else None
    frame, where = int(ca["index"][i]) + 1, _describe(ca, i, matcher)
    base = {"frame": frame, "t": ca["t_us"][i] / 1e6, "id": key_text(arb | ext << 32)}
    if known is None:
        if sel.wanted is not None:
            return None  # only the selected signals count
        text = f"frame {frame}: {where}: payload {ca['payload'][i].decode()} in A, {cb['payload'][i].decode()} in B"
        return CompareResult("frames", False, text, {**base, "kind": "payload", "text": text})
    if not sel.message_selected(known.message.name):
        return None
    diffs = _payload_difference(known, ca["payload"][i], cb["payload"][i], sel)
    if not diffs:
        return None
    text = f"frame {frame}: {where}: " + "; ".join(_signal_words(d) for d in diffs)
    return CompareResult("frames", False, text, {**base, "kind": "signals", "message": known.label,
                                                 "signals": diffs, "text": text})


def _frames_mode(a: _Frames, b: _Frames, matcher: MessageMatcher | None, sel: _Selection) -> CompareResult:
    """Walk both logs a block at a time; the first frame that differs in time, id, kind or content."""
    compared = 0
    while True:
        ca, cb = a.take(65_536), b.take(65_536)
        if ca is None and cb is None:
            scope = "" if sel.wanted is None and not sel.options.tolerances else \
                " (within the selected signals and tolerances)"
            return CompareResult("frames", True, f"identical: {compared} frames, same times, ids and content{scope}",
                                 compared={"frames": compared})
        if ca is None or cb is None:
            return _ends(compared, ca, cb, 0, matcher)
        n = min(len(ca["t_us"]), len(cb["t_us"]))  # fewer than asked: that log is at its end
        same_frame = np.ones(n, bool)
        for column in ("t_us", "arb", "ext", "remote", "fd", "error", "dlc"):
            same_frame &= ca[column][:n] == cb[column][:n]
        bad_frame = np.flatnonzero(~same_frame)
        limit = int(bad_frame[0]) if bad_frame.size else n
        same_bytes = (ca["data"][:limit] == cb["data"][:limit]).all(axis=1)
        for i in np.flatnonzero(ca["fd"][:limit] & (ca["dlc"][:limit] > 8)).tolist():  # beyond the 8 bytes
            same_bytes[i] = ca["payload"][i] == cb["payload"][i]
        for i in np.flatnonzero(~same_bytes).tolist():
            found = _content_difference(ca, cb, i, matcher, sel)
            if found is not None:
                found.compared = {"frames": compared + i}
                return found
        if bad_frame.size:
            i = int(bad_frame[0])
            frame = int(ca["index"][i]) + 1
            text = f"frame {frame}: A has {_describe(ca, i, matcher)}, B has {_describe(cb, i, matcher)}"
            return CompareResult("frames", False, text, {"frame": frame, "kind": "sequence", "text": text},
                                 {"frames": compared + i})
        compared += n
        if len(ca["t_us"]) != len(cb["t_us"]):
            return _ends(compared, ca, cb, n, matcher)


def _collect_series(path: Path, matcher: MessageMatcher, sel: _Selection) -> tuple[dict, float]:
    """(label, signal) → (t since first frame, values) of the selected signals; and the log's duration."""
    series: dict[tuple[str, str], tuple[list, list, object]] = {}
    t0 = None
    last = 0.0
    for chunk in _single_bus(path):
        if t0 is None and len(chunk):
            t0 = float(chunk.t[0])
        if len(chunk):
            last = max(last, float(chunk.t.max()))
        ok = ~chunk.error & ~chunk.remote & ~chunk.fd
        keys = chunk.arb_id.astype(np.int64) | (chunk.extended.astype(np.int64) << 32)
        for key in np.unique(keys[ok]).tolist():
            known = matcher.match(key & 0x1FFFFFFF, bool(key >> 32))
            if known is None or not sel.message_selected(known.message.name):
                continue
            cyclic = bool(known.message.cycle_time)
            idx = np.flatnonzero(ok & (keys == key))
            for signal in known.message.signals:
                if not sel.selects(known.message.name, signal.name) or not can_extract(known.message, signal):
                    continue
                if sel.wanted is None and not cyclic:
                    continue
                entry = series.setdefault((known.label, signal.name), ([], [], signal))
                entry[0].append(chunk.t[idx])
                entry[1].append(extract_signal(chunk.data[idx], signal))
    if t0 is None:
        raise LogError(f"{path}: the log holds no frames")
    out = {k: (np.concatenate(v[0]) - t0, np.concatenate(v[1]), v[2]) for k, v in series.items()}
    return out, last - t0


def _signals_mode(path_a: Path, path_b: Path, matcher: MessageMatcher | None, sel: _Selection) -> CompareResult:
    if matcher is None:
        raise HostError("comparing signal by signal needs a DBC; these logs are not lockstep runs "
                        "(use the DBC of the bus, or --mode frames)")
    sa, dur_a = _collect_series(path_a, matcher, sel)
    sb, dur_b = _collect_series(path_b, matcher, sel)
    common = sorted(set(sa) & set(sb))
    only = sorted(set(sa) ^ set(sb))
    if not common:
        raise HostError("the two logs have no selected signal in common"
                        + (f" (only in one: {', '.join(f'{m}.{s}' for m, s in only[:6])})" if only else ""))
    end = min(dur_a, dur_b)
    worst: list[tuple[float, str, dict]] = []
    checked = {}
    for label, name in common:
        ta, va, signal = sa[(label, name)]
        tb, vb, _ = sb[(label, name)]
        keep = (ta >= max(0.0, tb[0] - 5e-7)) & (ta <= end + 5e-7)
        ta, va = ta[keep], va[keep]
        if ta.size == 0:
            continue
        j = np.searchsorted(tb, ta + 5e-7, side="right") - 1
        vb_on_a = vb[np.clip(j, 0, vb.size - 1)]
        message = label.split("@", 1)[0]
        tol = sel.tolerance(message, name)
        diff = np.abs(va - vb_on_a)
        bad = np.flatnonzero(diff > tol + 1e-12)
        checked[f"{label}.{name}"] = {"samples": int(ta.size), "max_difference": float(diff.max()),
                                      "tolerance": tol}
        if bad.size:
            i = int(bad[0])
            worst.append((float(ta[i]), f"{label}.{name}", {
                "signal": f"{label}.{name}", "t": float(ta[i]), "a": float(va[i]), "b": float(vb_on_a[i]),
                "unit": signal.unit or "", "tolerance": tol, "max_difference": float(diff.max()),
                "max_difference_t": float(ta[int(diff.argmax())]), "samples_beyond": int(bad.size)}))
    compared = {"signals": checked, "only_in_one_log": [f"{m}.{s}" for m, s in only], "common_time_s": end}
    if not checked:
        raise HostError("the two logs do not overlap in time for any selected signal")
    if not worst:
        return CompareResult("signals", True, f"equal within tolerance: {len(checked)} signals over the common "
                             f"{end:.3f} s", compared=compared)
    worst.sort()
    t, name, d = worst[0]
    unit = f" {d['unit']}" if d["unit"] else ""
    text = (f"{name} differs first at t = {t:.6f} s: {d['a']:g}{unit} in A, {d['b']:g}{unit} in B "
            f"(tolerance {d['tolerance']:g}; largest difference {d['max_difference']:g}{unit} at "
            f"t = {d['max_difference_t']:.6f} s; {len(worst)} of {len(checked)} signals differ)")
    d["text"] = text
    return CompareResult("signals", False, text, d, compared)


def _probe_lockstep(path_a: Path, path_b: Path) -> bool:
    """Lockstep runs: at least 95 % of the first frames of both logs are the same (time, id) pairs.

    A multiset, not the sequence: one extra or missing frame early on must still be named frame by frame.
    """
    a, b = _Frames(path_a), _Frames(path_b)
    ca, cb = a.take(PROBE_FRAMES), b.take(PROBE_FRAMES)
    if ca is None or cb is None:
        return False
    n = min(len(ca["t_us"]), len(cb["t_us"]))
    pairs_a = Counter(zip(ca["t_us"][:n].tolist(), ca["arb"][:n].tolist(), strict=True))
    pairs_b = Counter(zip(cb["t_us"][:n].tolist(), cb["arb"][:n].tolist(), strict=True))
    return n > 0 and sum((pairs_a & pairs_b).values()) >= 0.95 * n


def compare_logs(path_a: str | Path, path_b: str | Path, options: CompareOptions | None = None) -> CompareResult:
    """Compare two logs (see the module docstring).

    :raises LogError: unreadable or empty log; :raises HostError: bad selection or nothing to compare.
    """
    options = options or CompareOptions()
    path_a, path_b = Path(path_a), Path(path_b)
    matcher = MessageMatcher(load_databases(list(options.dbc) if options.dbc else None)) if options.use_dbc else None
    sel = _Selection(matcher, options)
    for p in (path_a, path_b):  # an empty log is an error, not "identical"
        if next(iter_chunks(p), None) is None:
            raise LogError(f"{p}: the log holds no frames")
    mode = options.mode
    if mode == "auto":
        mode = "frames" if _probe_lockstep(path_a, path_b) else "signals"
    if mode == "frames":
        return _frames_mode(_Frames(path_a), _Frames(path_b), matcher, sel)
    return _signals_mode(path_a, path_b, matcher, sel)
