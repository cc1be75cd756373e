"""Test scenarios as data: TOML files in ``scenarios/``, parsed into frozen dataclasses.

A scenario says what the drive is asked to do (speed profile), what the world does to it (load
steps, a sinusoidal load, cogging, parameter shifts, sensor noise), how the drive is set up
(``[drive]`` overrides of :class:`firmware_sim.config.DriveCfg`), which controllers run, which
metrics are computed over which time windows, and what the paper claims for them. The schema is in
``scenarios/README.md``. :func:`load_scenario` rejects every malformed file with a
:class:`~host.errors.ScenarioError` that names the file, the key and the reason.
"""

from __future__ import annotations

import math
import re
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from types import MappingProxyType
from typing import Any, NoReturn

import numpy as np

from firmware_sim.config import CONTROLLER_NAMES, DriveCfg, drive_setting_names
from firmware_sim.errors import ConfigError
from host.analysis.metrics import METRIC_KEYS
from host.errors import ScenarioError

EVENT_KINDS: tuple[str, ...] = ("speed_step", "load_step", "steady", "sine_load", "cogging")
"""What a metric window looks at."""

EVENT_ONLY_METRICS: Mapping[str, str] = MappingProxyType({
    "overshoot_pct": "speed_step", "rise_time_s": "speed_step", "settling_time_s": "speed_step",
    "speed_drop_rad_s": "load_step", "speed_drop_pct": "load_step", "recovery_time_s": "load_step",
    "phase_lag_deg": "sine_load", "iq_thd_pct": "sine_load",
})
"""Metrics that only one event kind defines; all other metrics are allowed in any window."""

DEFAULT_CONTROLLERS: tuple[str, ...] = ("pi-paper", "ptsmc", "ptasmsc-v2")
"""The paper's three controllers, run when a scenario names none."""

_TIME_TOL = 1e-9  # s; two times closer than this are the same instant


@dataclass(frozen=True, slots=True)
class SpeedEvent:
    """Speed command: from t_s, go to target_rad_s (rad/s), as a step (ramp_s = 0) or a linear
    ramp of ramp_s seconds from the previous reference."""

    t_s: float
    target_rad_s: float
    ramp_s: float = 0.0


@dataclass(frozen=True, slots=True)
class LoadStep:
    """Absolute base load torque torque_nm (N·m) from t_s (s) on; 0 before the first step."""

    t_s: float
    torque_nm: float


@dataclass(frozen=True, slots=True)
class SineLoad:
    """Sinusoidal load added to the base load for t >= t_s:
    T = offset_nm + amplitude_nm·sin(2π·freq_hz·(t − t_s)) (N·m)."""

    t_s: float
    offset_nm: float
    amplitude_nm: float
    freq_hz: float


@dataclass(frozen=True, slots=True)
class Cogging:
    """Cogging torque Σ A_n·sin(n·θ_e), as (electrical harmonic order n, amplitude A_n in N·m).

    Position dependent and present for the whole run; the plant evaluates it.
    """

    amplitudes_nm: tuple[tuple[int, float], ...]


@dataclass(frozen=True, slots=True)
class ParamShift:
    """Plant parameters become factor × nominal (Table 2) from t_s (s) on.

    Factors are relative to the nominal values, not to the previous shift.
    """

    t_s: float
    R_s: float = 1.0
    L: float = 1.0
    psi_f: float = 1.0
    J: float = 1.0
    B: float = 1.0


@dataclass(frozen=True, slots=True)
class Noise:
    """Gaussian measurement noise: standard deviations of the speed (rad/s) and phase-current (A)
    measurements the firmware sees, and the seed of the random generator."""

    speed_std_rad_s: float = 0.0
    current_std_a: float = 0.0
    seed: int = 0


@dataclass(frozen=True, slots=True)
class MetricWindow:
    """A time window [t_start_s, t_end_s] (s) over which the named metrics are computed.

    event is one of :data:`EVENT_KINDS`; event_t_s (s) is the step or load event the window
    measures from (required for ``speed_step`` and ``load_step``). settling_band_pct is the
    settling band (% of the step size), recovery_band_pct the recovery band (% of the reference
    at the load event).
    """

    name: str
    metrics: tuple[str, ...]
    t_start_s: float
    t_end_s: float
    event_t_s: float | None
    event: str
    settling_band_pct: float = 2.0
    recovery_band_pct: float = 0.5


@dataclass(frozen=True, slots=True)
class Scenario:
    """One test case, as loaded from a TOML file (see ``scenarios/README.md``).

    ``paper`` maps a controller name to {metric key: value the paper claims}; ``drive`` holds
    (setting, value) overrides of :class:`firmware_sim.config.DriveCfg`.
    """

    name: str
    description: str
    path: Path
    duration_s: float
    speed: tuple[SpeedEvent, ...]
    load_steps: tuple[LoadStep, ...]
    sine_load: SineLoad | None
    cogging: Cogging | None
    param_shifts: tuple[ParamShift, ...]
    noise: Noise
    windows: tuple[MetricWindow, ...]
    drive: tuple[tuple[str, object], ...]
    controllers: tuple[str, ...]
    paper: Mapping[str, Mapping[str, float]] = field(default_factory=dict, hash=False)
    paper_notes: str = ""

    @property
    def profiles(self) -> Profiles:
        """The speed profile and loads (:class:`Profiles`): all that the time-profile functions of
        host.scenario read."""
        return Profiles(self.speed, self.load_steps, self.sine_load)


@dataclass(frozen=True, slots=True)
class Profiles:
    """A scenario's speed profile and loads, all that :func:`speed_reference`, :func:`base_load_torque`,
    :func:`sine_load_torque` and :func:`load_torque` read (they take it in place of a Scenario). Hashable and
    small: the key of what is computed from the profiles, which the plants of a sweep share."""

    speed: tuple[SpeedEvent, ...]
    load_steps: tuple[LoadStep, ...]
    sine_load: SineLoad | None


# ---------------------------------------------------------------------------------------- parsing

_MISSING: Any = object()


def _describe(value: object) -> str:
    if isinstance(value, bool):
        return f"a boolean ({str(value).lower()})"
    if isinstance(value, int | float):
        return f"a number ({value!r})"
    if isinstance(value, str):
        return f"a string ({value!r})"
    if isinstance(value, list):
        return "an array"
    if isinstance(value, dict):
        return "a table"
    return f"a {type(value).__name__}"


def _join(prefix: str, name: str) -> str:
    return f"{prefix}.{name}" if prefix else name


class _Reader:
    """Typed access to the parsed TOML with error messages that name file and key."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def fail(self, key: str | None, reason: str) -> NoReturn:
        raise ScenarioError(self.path, key, reason)

    def table(self, value: object, key: str, allowed: tuple[str, ...],
              required: tuple[str, ...] = (), what: str = "") -> dict[str, Any]:
        if not isinstance(value, dict):
            self.fail(key or None, f"expected a table, got {_describe(value)}")
        for name in value:
            if name not in allowed:
                reason = (f"unknown {what} {name!r} (known: {', '.join(allowed)})" if what
                          else f"unknown key (allowed: {', '.join(allowed)})")
                self.fail(_join(key, name), reason)
        for name in required:
            if name not in value:
                self.fail(_join(key, name), "missing required key")
        return value

    def array_of_tables(self, tbl: dict[str, Any], name: str, prefix: str) -> list[tuple[str, Any]]:
        key = _join(prefix, name)
        value = tbl.get(name, [])
        if not isinstance(value, list):
            self.fail(key, f"expected an array of tables ([[{key}]]), got {_describe(value)}")
        return [(f"{key}[{i}]", item) for i, item in enumerate(value)]

    def number(self, tbl: dict[str, Any], name: str, prefix: str, default: Any = _MISSING,
               minimum: float | None = None, strict: bool = False) -> float:
        key = _join(prefix, name)
        value = tbl.get(name, default)
        if value is _MISSING:
            self.fail(key, "missing required key")
        if isinstance(value, bool) or not isinstance(value, int | float):
            self.fail(key, f"expected a number, got {_describe(value)}")
        if not math.isfinite(value):
            self.fail(key, f"expected a finite number, got {value!r}")
        if minimum is not None and (value <= minimum if strict else value < minimum):
            self.fail(key, f"must be {'>' if strict else '>='} {minimum:g}, got {value!r}")
        return float(value)

    def integer(self, tbl: dict[str, Any], name: str, prefix: str, default: Any = _MISSING,
                minimum: int | None = None) -> int:
        key = _join(prefix, name)
        value = tbl.get(name, default)
        if value is _MISSING:
            self.fail(key, "missing required key")
        if isinstance(value, bool) or not isinstance(value, int):
            self.fail(key, f"expected a whole number, got {_describe(value)}")
        if minimum is not None and value < minimum:
            self.fail(key, f"must be >= {minimum}, got {value!r}")
        return value

    def string(self, tbl: dict[str, Any], name: str, prefix: str, default: Any = _MISSING,
               choices: tuple[str, ...] | None = None, what: str = "value") -> str:
        key = _join(prefix, name)
        value = tbl.get(name, default)
        if value is _MISSING:
            self.fail(key, "missing required key")
        if not isinstance(value, str):
            self.fail(key, f"expected a string, got {_describe(value)}")
        if choices is not None and value not in choices:
            self.fail(key, f"unknown {what} {value!r} (known: {', '.join(choices)})")
        return value

    def strings(self, tbl: dict[str, Any], name: str, prefix: str, default: Any = _MISSING,
                choices: tuple[str, ...] | None = None, what: str = "value") -> tuple[str, ...]:
        key = _join(prefix, name)
        value = tbl.get(name, default)
        if value is _MISSING:
            self.fail(key, "missing required key")
        if not isinstance(value, list | tuple):
            self.fail(key, f"expected an array of strings, got {_describe(value)}")
        if not value:
            self.fail(key, "must not be empty")
        out = [self._item_string(v, f"{key}[{i}]", choices, what) for i, v in enumerate(value)]
        if len(set(out)) != len(out):
            dup = next(v for v in out if out.count(v) > 1)
            self.fail(key, f"{what} {dup!r} is listed twice")
        return tuple(out)

    def _item_string(self, value: object, key: str, choices: tuple[str, ...] | None, what: str) -> str:
        if not isinstance(value, str):
            self.fail(key, f"expected a string, got {_describe(value)}")
        if choices is not None and value not in choices:
            self.fail(key, f"unknown {what} {value!r} (known: {', '.join(choices)})")
        return value

    def time(self, tbl: dict[str, Any], name: str, prefix: str, duration_s: float,
             default: Any = _MISSING) -> float:
        value = self.number(tbl, name, prefix, default)
        self.check_time(value, _join(prefix, name), duration_s)
        return value

    def check_time(self, value: float, key: str, duration_s: float, what: str = "time") -> None:
        if not -_TIME_TOL <= value <= duration_s + _TIME_TOL:
            self.fail(key, f"{what} {value:g} s is outside the run (0 to {duration_s:g} s)")


_TOP_KEYS = ("name", "description", "duration_s", "controllers", "paper_notes", "speed", "load",
             "cogging", "param_shifts", "noise", "drive", "windows", "paper")


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate one scenario file.

    Raises
    ------
    ScenarioError
        The file is missing or unreadable, is not valid TOML, or breaks the schema (unknown key,
        wrong type, time outside [0, duration_s], unknown metric / controller / drive setting /
        event kind, a window that ends before it starts, a metric produced by two windows...).
    """
    path = Path(path)
    rd = _Reader(path)
    try:
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        rd.fail(None, "no such file")
    except tomllib.TOMLDecodeError as exc:
        rd.fail(None, f"not valid TOML: {exc}")
    except RecursionError:
        rd.fail(None, "not a scenario: its TOML nests arrays or tables too deeply to read")
    except (OSError, UnicodeDecodeError) as exc:
        rd.fail(None, f"cannot read the file: {exc}")
    top = rd.table(raw, "", _TOP_KEYS, required=("duration_s",))
    duration = rd.number(top, "duration_s", "", minimum=0.0, strict=True)

    speed = _parse_speed(rd, top, duration)
    load_steps, sine = _parse_load(rd, top, duration)
    cogging = _parse_cogging(rd, top)
    shifts = _parse_param_shifts(rd, top, duration)
    noise = _parse_noise(rd, top)
    drive = _parse_drive(rd, top)
    controllers = rd.strings(top, "controllers", "", default=list(DEFAULT_CONTROLLERS),
                             choices=CONTROLLER_NAMES, what="controller")
    sc = Scenario(
        name=rd.string(top, "name", "", default=path.stem),
        description=rd.string(top, "description", "", default=""),
        path=path, duration_s=duration, speed=speed, load_steps=load_steps, sine_load=sine,
        cogging=cogging, param_shifts=shifts, noise=noise, windows=(), drive=drive,
        controllers=controllers, paper=_parse_paper(rd, top),
        paper_notes=rd.string(top, "paper_notes", "", default=""),
    )
    windows = _parse_windows(rd, top, sc)
    return replace(sc, windows=windows)


def _parse_speed(rd: _Reader, top: dict[str, Any], duration: float) -> tuple[SpeedEvent, ...]:
    events: list[SpeedEvent] = []
    for key, item in rd.array_of_tables(top, "speed", ""):
        tbl = rd.table(item, key, ("t_s", "target_rad_s", "ramp_s"), required=("t_s", "target_rad_s"))
        t_s = rd.time(tbl, "t_s", key, duration)
        ramp = rd.number(tbl, "ramp_s", key, default=0.0, minimum=0.0)
        rd.check_time(t_s + ramp, f"{key}.ramp_s", duration, what="ramp end")
        if events:
            prev = events[-1]
            prev_end = prev.t_s + prev.ramp_s
            if t_s <= prev.t_s or t_s < prev_end - _TIME_TOL:
                rd.fail(f"{key}.t_s", f"event at {t_s:g} s does not come after the previous one "
                        f"(at {prev.t_s:g} s, ending at {prev_end:g} s)")
        events.append(SpeedEvent(t_s, rd.number(tbl, "target_rad_s", key), ramp))
    return tuple(events)


def _increasing(rd: _Reader, key: str, t_s: float, prev: float | None) -> None:
    if prev is not None and t_s <= prev:
        rd.fail(f"{key}.t_s", f"time {t_s:g} s does not come after the previous one ({prev:g} s)")


def _parse_load(rd: _Reader, top: dict[str, Any], duration: float
                ) -> tuple[tuple[LoadStep, ...], SineLoad | None]:
    tbl = rd.table(top.get("load", {}), "load", ("steps", "sine"))
    steps: list[LoadStep] = []
    for key, item in rd.array_of_tables(tbl, "steps", "load"):
        st = rd.table(item, key, ("t_s", "torque_nm"), required=("t_s", "torque_nm"))
        t_s = rd.time(st, "t_s", key, duration)
        _increasing(rd, key, t_s, steps[-1].t_s if steps else None)
        steps.append(LoadStep(t_s, rd.number(st, "torque_nm", key)))
    sine = None
    if "sine" in tbl:
        names = ("t_s", "offset_nm", "amplitude_nm", "freq_hz")
        s = rd.table(tbl["sine"], "load.sine", names, required=names)
        sine = SineLoad(rd.time(s, "t_s", "load.sine", duration), rd.number(s, "offset_nm", "load.sine"),
                        rd.number(s, "amplitude_nm", "load.sine"),
                        rd.number(s, "freq_hz", "load.sine", minimum=0.0, strict=True))
    return tuple(steps), sine


def _parse_cogging(rd: _Reader, top: dict[str, Any]) -> Cogging | None:
    if "cogging" not in top:
        return None
    tbl = rd.table(top["cogging"], "cogging", ("harmonics",), required=("harmonics",))
    items = rd.array_of_tables(tbl, "harmonics", "cogging")
    if not items:
        rd.fail("cogging.harmonics", "must not be empty")
    amps: list[tuple[int, float]] = []
    for key, item in items:
        h = rd.table(item, key, ("order", "amplitude_nm"), required=("order", "amplitude_nm"))
        order = rd.integer(h, "order", key, minimum=1)
        if any(order == o for o, _ in amps):
            rd.fail(f"{key}.order", f"harmonic order {order} is listed twice")
        amps.append((order, rd.number(h, "amplitude_nm", key)))
    return Cogging(tuple(amps))


def _parse_param_shifts(rd: _Reader, top: dict[str, Any], duration: float) -> tuple[ParamShift, ...]:
    shifts: list[ParamShift] = []
    factors = ("R_s", "L", "psi_f", "J", "B")
    for key, item in rd.array_of_tables(top, "param_shifts", ""):
        tbl = rd.table(item, key, ("t_s", *factors), required=("t_s",))
        t_s = rd.time(tbl, "t_s", key, duration)
        _increasing(rd, key, t_s, shifts[-1].t_s if shifts else None)
        values = {n: rd.number(tbl, n, key, default=1.0, minimum=0.0, strict=n != "B") for n in factors}
        shifts.append(ParamShift(t_s, **values))
    return tuple(shifts)


def _parse_noise(rd: _Reader, top: dict[str, Any]) -> Noise:
    tbl = rd.table(top.get("noise", {}), "noise", ("speed_std_rad_s", "current_std_a", "seed"))
    return Noise(rd.number(tbl, "speed_std_rad_s", "noise", default=0.0, minimum=0.0),
                 rd.number(tbl, "current_std_a", "noise", default=0.0, minimum=0.0),
                 rd.integer(tbl, "seed", "noise", default=0, minimum=0))


def _parse_drive(rd: _Reader, top: dict[str, Any]) -> tuple[tuple[str, object], ...]:
    tbl = rd.table(top.get("drive", {}), "drive", drive_setting_names(), what="drive setting")
    defaults = {f.name: f.default for f in fields(DriveCfg)}
    overrides: dict[str, object] = {}
    for name, value in tbl.items():
        key = f"drive.{name}"
        if isinstance(defaults[name], str):
            overrides[name] = rd.string(tbl, name, "drive")
        elif isinstance(defaults[name], float):
            overrides[name] = rd.number(tbl, name, "drive")
        else:
            if isinstance(value, float) and value.is_integer():
                rd.fail(key, f"expected a whole number, got {value!r} (write {int(value)})")
            overrides[name] = rd.integer(tbl, name, "drive")
    try:
        DriveCfg(**overrides)
    except (ConfigError, TypeError, ValueError) as exc:
        message = str(exc)
        found = {n: m.start() for n in overrides if (m := re.search(rf"\b{re.escape(n)}\b", message))}
        first = min(found, key=found.__getitem__) if found else None
        rd.fail(f"drive.{first}" if first else "drive", message)
    return tuple(overrides.items())


def _parse_paper(rd: _Reader, top: dict[str, Any]) -> Mapping[str, Mapping[str, float]]:
    tbl = rd.table(top.get("paper", {}), "paper", CONTROLLER_NAMES, what="controller")
    out: dict[str, Mapping[str, float]] = {}
    for ctrl, values in tbl.items():
        key = f"paper.{ctrl}"
        vt = rd.table(values, key, METRIC_KEYS, what="metric")
        out[ctrl] = MappingProxyType({m: rd.number(vt, m, key) for m in vt})
    return MappingProxyType(out)


_WINDOW_KEYS = ("name", "event", "t_start_s", "t_end_s", "event_t_s", "metrics", "settling_band_pct",
                "recovery_band_pct")


def _parse_windows(rd: _Reader, top: dict[str, Any], sc: Scenario) -> tuple[MetricWindow, ...]:
    windows: list[MetricWindow] = []
    producer: dict[str, str] = {}
    for key, item in rd.array_of_tables(top, "windows", ""):
        tbl = rd.table(item, key, _WINDOW_KEYS, required=("name", "event", "t_start_s", "t_end_s",
                                                           "metrics"))
        name = rd.string(tbl, "name", key)
        if any(w.name == name for w in windows):
            rd.fail(f"{key}.name", f"window name {name!r} is used twice")
        event = rd.string(tbl, "event", key, choices=EVENT_KINDS, what="event kind")
        t0 = rd.time(tbl, "t_start_s", key, sc.duration_s)
        t1 = rd.time(tbl, "t_end_s", key, sc.duration_s)
        if t1 <= t0:
            rd.fail(f"{key}.t_end_s", f"window ends at {t1:g} s, not after it starts at {t0:g} s")
        t_ev = _window_event_time(rd, tbl, key, event, t0, t1, sc)
        metrics = rd.strings(tbl, "metrics", key, choices=METRIC_KEYS, what="metric")
        for i, m in enumerate(metrics):
            mkey = f"{key}.metrics[{i}]"
            needs = EVENT_ONLY_METRICS.get(m)
            if needs is not None and needs != event:
                rd.fail(mkey, f"metric {m!r} needs a {needs!r} window, this one is {event!r}")
            if m in producer:
                rd.fail(mkey, f"metric {m!r} is already produced by window {producer[m]!r}")
            producer[m] = name
        windows.append(MetricWindow(
            name=name, metrics=metrics, t_start_s=t0, t_end_s=t1, event_t_s=t_ev, event=event,
            settling_band_pct=rd.number(tbl, "settling_band_pct", key, default=2.0, minimum=0.0,
                                        strict=True),
            recovery_band_pct=rd.number(tbl, "recovery_band_pct", key, default=0.5, minimum=0.0,
                                        strict=True)))
    return tuple(windows)


def _window_event_time(rd: _Reader, tbl: dict[str, Any], key: str, event: str, t0: float, t1: float,
                       sc: Scenario) -> float | None:
    ekey = f"{key}.event_t_s"
    if "event_t_s" not in tbl:
        if event in ("speed_step", "load_step"):
            rd.fail(ekey, f"missing required key (a {event!r} window measures from its event)")
        t_ev = None
    else:
        t_ev = rd.time(tbl, "event_t_s", key, sc.duration_s)
        if not t0 - _TIME_TOL <= t_ev <= t1 + _TIME_TOL:
            rd.fail(ekey, f"event at {t_ev:g} s is outside the window ({t0:g} to {t1:g} s)")
    if event == "speed_step":
        known = [e.t_s for e in sc.speed]
        if not any(abs(t_ev - k) <= _TIME_TOL for k in known):  # type: ignore[operator]
            rd.fail(ekey, f"no speed event at {t_ev:g} s (speed events at: "
                    f"{', '.join(f'{k:g}' for k in known) or 'none'})")
    elif event == "load_step":
        known = [s.t_s for s in sc.load_steps]
        if not any(abs(t_ev - k) <= _TIME_TOL for k in known):  # type: ignore[operator]
            rd.fail(ekey, f"no load step at {t_ev:g} s (load steps at: "
                    f"{', '.join(f'{k:g}' for k in known) or 'none'})")
    elif event == "sine_load":
        if sc.sine_load is None:
            rd.fail(f"{key}.event", "a 'sine_load' window needs a [load.sine] table")
        if t0 < sc.sine_load.t_s - _TIME_TOL:
            rd.fail(f"{key}.t_start_s", f"window starts at {t0:g} s, before the sinusoidal load "
                    f"(from {sc.sine_load.t_s:g} s)")
    elif event == "cogging" and sc.cogging is None:
        rd.fail(f"{key}.event", "a 'cogging' window needs a [cogging] table")
    return t_ev


# ------------------------------------------------------------------------------------ time profiles

def speed_reference(sc: Scenario | Profiles, t: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
    """Speed reference ω* (rad/s) and its rate dω*/dt (rad/s²) at each time in t (s).

    0 before the first event. A step (ramp_s = 0) changes ω* at t_s with rate 0 (no impulse);
    a ramp moves linearly from the previous reference to the target over [t_s, t_s + ramp_s).
    Right-continuous: at an event time the new value (and the new rate) applies. Vectorised over
    the events (a binary search per time), so scenarios with many events stay fast.
    """
    t = np.asarray(t, dtype=float)
    if not sc.speed:
        return np.zeros(t.shape), np.zeros(t.shape)
    starts = np.array([ev.t_s for ev in sc.speed])
    targets = np.array([ev.target_rad_s for ev in sc.speed])
    ramps = np.array([ev.ramp_s for ev in sc.speed])
    prevs = np.concatenate([[0.0], targets[:-1]])
    idx = np.searchsorted(starts, t, side="right") - 1
    active = idx >= 0
    i = np.clip(idx, 0, None)
    elapsed = t - starts[i]
    ramping = active & (ramps[i] > 0) & (elapsed < ramps[i])
    slope = np.divide(targets[i] - prevs[i], ramps[i], out=np.zeros(t.shape), where=ramps[i] > 0)
    ref = np.where(active, np.where(ramping, prevs[i] + slope * elapsed, targets[i]), 0.0)
    rate = np.where(ramping, slope, 0.0)
    return ref, rate


def base_load_torque(sc: Scenario | Profiles, t: np.ndarray | float) -> np.ndarray:
    """Piecewise-constant base load torque (N·m) from the load steps; 0 before the first."""
    t = np.asarray(t, dtype=float)
    if not sc.load_steps:
        return np.zeros(t.shape)
    starts = np.array([st.t_s for st in sc.load_steps])
    torques = np.concatenate([[0.0], [st.torque_nm for st in sc.load_steps]])
    return torques[np.searchsorted(starts, t, side="right")]


def sine_load_torque(sc: Scenario | Profiles, t: np.ndarray | float) -> np.ndarray:
    """Sinusoidal load torque (N·m): offset + amplitude·sin(2πf(t − t_s)) for t >= t_s, else 0."""
    t = np.asarray(t, dtype=float)
    out = np.zeros(t.shape)
    s = sc.sine_load
    if s is not None:
        on = t >= s.t_s
        out[on] = s.offset_nm + s.amplitude_nm * np.sin(2.0 * np.pi * s.freq_hz * (t[on] - s.t_s))
    return out


def load_torque(sc: Scenario | Profiles, t: np.ndarray | float) -> np.ndarray:
    """Total position-independent load torque T_L (N·m): base load + sinusoidal load (no cogging)."""
    return base_load_torque(sc, t) + sine_load_torque(sc, t)


def param_factors(sc: Scenario, t: float) -> dict[str, float]:
    """Plant parameter factors {R_s, L, psi_f, J, B} in force at time t (s); all 1 before a shift."""
    active = ParamShift(0.0)
    for shift in sc.param_shifts:
        if t >= shift.t_s:
            active = shift
    return {n: getattr(active, n) for n in ("R_s", "L", "psi_f", "J", "B")}


def event_times(sc: Scenario) -> list[float]:
    """Sorted unique times (s) where something discrete changes: speed events and ramp ends,
    load steps, the start of the sinusoidal load, parameter shifts. 0 and duration_s are not
    added unless an event is there."""
    times: set[float] = set()
    for ev in sc.speed:
        times.add(ev.t_s)
        if ev.ramp_s > 0:
            times.add(ev.t_s + ev.ramp_s)
    times.update(st.t_s for st in sc.load_steps)
    if sc.sine_load is not None:
        times.add(sc.sine_load.t_s)
    times.update(sh.t_s for sh in sc.param_shifts)
    return sorted(times)


def drive_overrides(sc: Scenario) -> dict[str, object]:
    """The scenario's ``[drive]`` settings, ready for ``DriveCfg(**drive_overrides(sc))``."""
    return dict(sc.drive)


def scenario_paths(directory: str | Path = "scenarios") -> list[Path]:
    """The ``*.toml`` files of a scenario directory, sorted by name."""
    return sorted(Path(directory).glob("*.toml"))
