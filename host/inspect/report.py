"""The inspection as JSON (schema ``pmsm-inspect/1``, documented in docs/inspect.md) and as text.

Every time ``t`` in the report is in seconds since the log's first frame (``log.start_stamp`` is that
frame's stamp). A part that could not be judged says so: ``"judged": false`` with a ``"reason"``, and no
figures; a figure is ``null`` when there is nothing to compute it from.
"""

from __future__ import annotations

import math

from host.inspect.inspector import Inspection, key_text

__all__ = ["SCHEMA", "to_json", "to_text"]

SCHEMA = "pmsm-inspect/1"


def _clean(value: object) -> object:
    """NaN and infinities become null (JSON has neither)."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_clean(v) for v in value]
    return value


def _messages(ins: Inspection, t0: float) -> list[dict]:
    out = []
    for key in sorted(ins.timing):
        known = ins.known.get(key)
        out.append({
            "id": key_text(key), "arbitration_id": key & 0x1FFFFFFF, "extended": bool(key >> 32),
            "name": known.message.name if known else None, "node": known.node if known else None,
            "database": known.database if known else None,
            "send_type": (known.message.send_type if known else None),
            **ins.timing[key].summary(t0),
        })
    return out


def _e2e(ins: Inspection, t0: float) -> dict:
    if not ins.databases:
        return {"judged": False, "reason": "no DBC (--no-dbc): which messages are protected is not known",
                "messages": []}
    if not ins.e2e:
        return {"judged": False, "reason": "the log holds no message with Crc and Counter signals in the DBCs",
                "messages": []}
    rows = []
    for key in sorted(ins.e2e):
        e = ins.e2e[key]
        rows.append({"id": key_text(key), "name": e.known.message.name, "node": e.known.node, **e.summary(t0)})
    return {"judged": True, "reason": None, "messages": rows}


def _bus_load(ins: Inspection, t0: float) -> dict:
    load = ins.load
    if load is None:
        return {"judged": False, "reason": "no bit rate: give --bitrate (the DBCs define no Baudrate)"}
    base = {"bitrate": load.bitrate, "bitrate_source": ins.bitrate_source, "window_s": load.window_s,
            "step_s": load.step_s, "frames": load.frames, "fd_frames_not_counted": ins.fd_frames,
            "error_frames_not_counted": ins.error_frames, "late_frames": load.late_frames}
    if load.frames == 0 or load.span_s <= 0:
        return {"judged": False, "reason": "the log has no time span (fewer than two distinct stamps)", **base}
    peak: dict[str, object] = {"worst_case": None, "worst_case_t": None, "actual": None, "actual_t": None}
    reason = None
    if load.windows:
        peak = {"worst_case": load.peak_worst, "worst_case_t": load.peak_worst_t,
                "actual": load.peak_actual, "actual_t": load.peak_actual_t}
    else:
        reason = f"the log is shorter than one {load.window_s:g} s window: no peak"
    offset = (load.origin or 0.0) - t0  # series times are relative to the meter's origin
    series_t, series_worst, series_actual = load.series_arrays()
    return {"judged": True, "reason": reason, **base,
            "mean": {"worst_case": load.mean(actual=False), "actual": load.mean(actual=True)},
            "peak": {k: (v + offset if k.endswith("_t") and v is not None else v) for k, v in peak.items()},
            "series": {"t": (series_t + offset).round(6).tolist(), "worst_case": series_worst.round(6).tolist(),
                       "actual": series_actual.round(6).tolist()}}


def _drive_reason(ins: Inspection) -> str | None:
    if not ins.databases:
        return "no DBC (--no-dbc)"
    state = ins.options.roles.state
    if ins.timeline.state_signal is None:
        return f"the DBCs define no {state[0]}.{state[1]} signal"
    if not any(k.message.name == state[0] for k in ins.known.values() if k is not None):
        return f"the log holds no {state[0]} frame"
    return None


def _timeline(ins: Inspection, t0: float) -> dict:
    reason = _drive_reason(ins)
    if reason is not None and not ins.timeline.events:
        return {"judged": False, "reason": reason, "events": [], "counts": {}, "truncated": False, "final": {}}
    return {"judged": True, "reason": reason, **ins.timeline.summary(t0)}


def _latency(ins: Inspection) -> dict:
    """Setpoint latency needs the setpoint and telemetry messages; controlword latency the state frames."""
    if not ins.databases:
        return {"judged": False, "reason": "no DBC (--no-dbc)", "setpoint": None, "controlword": None}
    state_reason = _drive_reason(ins)
    setpoint = ins.setpoint_latency.summary() if ins.setpoint_latency is not None else None
    reasons = [r for r in (None if setpoint else "the DBCs lack the setpoint or its telemetry echo",
                           None if state_reason is None else f"controlword: {state_reason}") if r]
    return {"judged": True, "reason": "; ".join(reasons) or None, "setpoint": setpoint,
            "controlword": ins.timeline.controlword_latency.summary() if state_reason is None else None}


def to_json(ins: Inspection) -> dict:
    """The report as a JSON-ready dict (top-level keys: see docs/inspect.md)."""
    t0 = ins.first_t if ins.first_t is not None else 0.0
    unknown = sum(ins.timing[k].count for k, v in ins.known.items() if v is None)
    log = {"path": str(ins.path), "format": ins.summary.format, "frames": ins.frames,
           "start_stamp": (ins.summary.origin or 0.0) + t0,
           "duration_s": (ins.last_t - t0) if ins.last_t is not None else None,
           "identifiers": len(ins.timing), "error_frames": ins.error_frames, "fd_frames": ins.fd_frames,
           "remote_frames": ins.remote_frames, "extended_frames": ins.extended_frames,
           "unknown_frames": unknown, "undecodable_frames": ins.undecodable, "databases": ins.databases,
           "channel": ins.options.channel if ins.options.channel is not None else
           (ins.summary.channels[0] if ins.summary.channels else None),
           "period_tolerance": {"rel": ins.options.tolerance.rel, "abs_ms": ins.options.tolerance.abs_s * 1e3}}
    return _clean({
        "schema": SCHEMA, "log": log, "warnings": list(ins.warnings),
        "messages": _messages(ins, t0), "e2e": _e2e(ins, t0), "bus_load": _bus_load(ins, t0),
        "timeline": _timeline(ins, t0), "latency": _latency(ins),
    })  # type: ignore[return-value]


def _ms(x: object, digits: int = 3) -> str:
    return "-" if x is None else f"{x:.{digits}f}"


def _event_text(e: dict) -> str:
    kind = e["kind"]
    if kind == "state":
        return f"state {e['previous'] or '(first)'} -> {e['state']}"
    if kind == "fault":
        return f"FAULT {e['fault']} (code {e['code']})"
    if kind == "fault_cleared":
        return f"fault {e['fault']} cleared"
    if kind in ("emergency", "emergency_reset"):
        names = [f"{k}={e[k + 'Name']}" for k in e if k + "Name" in e]
        regs = ", ".join(e["register_bits"]) or "none"
        label = "EMERGENCY" if kind == "emergency" else "emergency reset"
        return f"{label} code {e['code_hex']} ({'; '.join(names)}), error register bits: {regs}"
    if kind == "controller":
        return f"controller {e['previous'] or '(first)'} -> {e['controller']}"
    if kind == "controller_select":
        return f"host selects controller {e['controller']}"
    if kind == "controlword":
        return f"controlword {e['value']}" + (f" ({e['command']})" if e.get("command") else "")
    if kind == "param_write":
        return f"parameter write {e['index']} = {e['value']:g}"
    if kind == "param_write_response":
        return f"parameter {e['index']} write answered {e['status']} (value {e['value']:g})"
    return kind


def to_text(report: dict, max_events: int = 40) -> str:
    """A human-readable rendering of :func:`to_json`'s result."""
    log = report["log"]
    lines = [f"{log['path']}: {log['frames']} frames, {log['identifiers']} identifiers over "
             f"{_ms(log['duration_s'])} s; {log['unknown_frames']} frames not in "
             f"{', '.join(log['databases']) or 'any DBC'}"
             + (f", {log['error_frames']} error frames" if log["error_frames"] else "")
             + (f", {log['fd_frames']} CAN FD" if log["fd_frames"] else "")]
    lines += [f"warning: {w}" for w in report["warnings"]]
    lines.append("")
    lines.append("messages (periods in ms; violations: period > cycle + tolerance)")
    lines.append(f"  {'id':<11} {'name':<22} {'count':>7} {'mean':>8} {'std':>7} {'p99':>8} {'max':>8} "
                 f"{'cycle':>6} {'late':>5} {'early':>5}  verdict")
    for m in report["messages"]:
        p = m["period_ms"] or {}
        name = (m["name"] or "?") + (f"@{m['node']}" if m["node"] is not None else "")
        lines.append(f"  {m['id']:<11} {name:<22} {m['count']:>7} {_ms(p.get('mean')):>8} {_ms(p.get('std')):>7} "
                     f"{_ms(p.get('p99')):>8} {_ms(p.get('max')):>8} {_ms(m['cycle_ms'], 0):>6} {m['late']:>5} "
                     f"{m['early']:>5}  {m['verdict']}")
        for v in m["violations"][:3]:
            lines.append(f"      late at t = {v['t']:.6f} s: period {v['period_ms']:.3f} ms")
        if m["late"] > 3:
            lines.append(f"      ... {m['late'] - 3} more")
    lines.append("")
    e2e = report["e2e"]
    if not e2e["judged"]:
        lines.append(f"E2E: not judged: {e2e['reason']}")
    else:
        lines.append("E2E (per protected message)")
        for m in e2e["messages"]:
            name = m["name"] + (f"@{m['node']}" if m["node"] is not None else "")
            lines.append(f"  {m['id']:<11} {name:<22} {m['frames']:>7} frames: {m['crc_errors']} CRC errors, "
                         f"{m['repeated']} repeated, {m['gaps']} gaps ({m['lost_frames']} frames lost), "
                         f"{m['invalid_counters']} invalid counters  {m['verdict']}")
            for ev in m["events"][:3]:
                detail = ", ".join(f"{k} {v}" for k, v in ev.items() if k not in ("t", "kind"))
                lines.append(f"      {ev['kind']} at t = {ev['t']:.6f} s ({detail})")
    lines.append("")
    bl = report["bus_load"]
    if not bl["judged"]:
        lines.append(f"bus load: not judged: {bl['reason']}")
    else:
        pk = bl["peak"]
        peak = ("-" if pk["worst_case"] is None else
                f"{pk['worst_case']:.2%} worst case (window at t = {pk['worst_case_t']:.3f} s), "
                f"{pk['actual']:.2%} actual")
        lines.append(f"bus load at {bl['bitrate']} bit/s ({bl['bitrate_source']}): mean "
                     f"{bl['mean']['worst_case']:.2%} worst-case stuffing, {bl['mean']['actual']:.2%} actual "
                     f"stuffing; peak over {bl['window_s'] * 1e3:g} ms: {peak}")
        if bl["reason"]:
            lines.append(f"  {bl['reason']}")
        if bl["fd_frames_not_counted"]:
            lines.append(f"  {bl['fd_frames_not_counted']} CAN FD frames not counted (data bit rate unknown)")
    lines.append("")
    tl = report["timeline"]
    if not tl["judged"]:
        lines.append(f"drive timeline: not judged: {tl['reason']}")
    else:
        lines.append(f"drive timeline ({sum(tl['counts'].values())} events)")
        shown = tl["events"][:max_events]
        for e in shown:
            node = f"node {e['node']}: " if e["node"] is not None else ""
            lines.append(f"  t = {e['t']:10.6f} s  {node}{_event_text(e)}")
        if len(tl["events"]) > len(shown):
            lines.append(f"  ... {len(tl['events']) - len(shown)} more in --json")
    lines.append("")
    lat = report["latency"]
    if not lat["judged"]:
        lines.append(f"latency: not judged: {lat['reason']}")
    else:
        if lat["reason"]:
            lines.append(f"latency: not judged for {lat['reason']}")
        for kind in ("setpoint", "controlword"):
            s = lat[kind]
            if s is None:
                continue
            lines.append(f"latency {kind} -> effect: {s['matched']} of {s['commands']} commands matched; "
                         f"p50 {_ms(s['p50_ms'])} ms, p99 {_ms(s['p99_ms'])} ms, max {_ms(s['max_ms'])} ms"
                         f" ({s['superseded']} superseded, {s['no_effect']} without effect)")
    return "\n".join(lines)
