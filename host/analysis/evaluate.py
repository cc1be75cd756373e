"""Compute a scenario's metrics from a recorded time series.

The series is a mapping of equal-length arrays with keys ``t`` (s), ``omega_ref``, ``omega``
(rad/s), ``i_d``, ``i_q``, ``i_q_ref`` (A), ``v_d``, ``v_q`` (V), ``T_e``, ``T_L`` (N·m), at any
uniform sample rate (10 kHz offline, 1 kHz from CAN telemetry). ``omega`` should be the true rotor
speed, not the noisy measurement the firmware sees. Only the signals the requested metrics need
must be present.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING

import numpy as np

# host.scenario imports host.analysis.metrics, whose package imports this module: take the
# scenario module (possibly still initialising) and look its functions up at call time.
from host import scenario as _scenario
from host.analysis import metrics as m
from host.errors import TimeSeriesError

if TYPE_CHECKING:
    from host.scenario import MetricWindow, Scenario

_WINDOW_TOL = 1e-9  # s, so that a sample at exactly t_end_s is in the window despite rounding

_NEEDS: dict[str, tuple[str, ...]] = {
    "overshoot_pct": ("omega",), "rise_time_s": ("omega",), "settling_time_s": ("omega",),
    "speed_drop_rad_s": ("omega",), "speed_drop_pct": ("omega",), "recovery_time_s": ("omega",),
    "iq_peak_a": ("i_q",), "iq_ripple_pp_a": ("i_q",), "speed_ripple_pp_rad_s": ("omega_ref", "omega"),
    "tracking_std_rad_s": ("omega_ref", "omega"), "iae": ("omega_ref", "omega"),
    "phase_lag_deg": ("T_e",), "iq_thd_pct": ("i_q",), "torque_ripple_pct": ("T_e",),
}
"""Signals (besides ``t``) each metric reads."""


def _series(ts: Mapping[str, object], names: set[str]) -> dict[str, np.ndarray]:
    if "t" not in ts:
        raise TimeSeriesError("time series has no 't' (time axis)")
    t = np.asarray(ts["t"], dtype=float).ravel()
    if t.size >= 2 and not np.all(np.diff(t) > 0):
        raise TimeSeriesError("time series 't' is not strictly increasing")
    out = {"t": t}
    for name in sorted(names):
        if name not in ts:
            raise TimeSeriesError(f"time series has no {name!r}, which the scenario's metrics need")
        x = np.asarray(ts[name], dtype=float).ravel()
        if x.shape != t.shape:
            raise TimeSeriesError(f"time series {name!r} has {x.size} samples, 't' has {t.size}")
        out[name] = x
    return out


def _clean(value: float | None) -> float | None:
    """A plain Python float, or None for undefined / non-finite results."""
    if value is None:
        return None
    value = float(value)
    return value if math.isfinite(value) else None


def _window_metrics(sc: Scenario, w: MetricWindow, s: dict[str, np.ndarray]) -> dict[str, float | None]:
    t_all = s["t"]
    # t is strictly increasing (_series), so the samples with t_start - tol <= t <= t_end + tol are one
    # contiguous range: slice views instead of masked copies (the same samples)
    sel = slice(int(np.searchsorted(t_all, w.t_start_s - _WINDOW_TOL, side="left")),
                int(np.searchsorted(t_all, w.t_end_s + _WINDOW_TOL, side="right")))
    t = t_all[sel]
    if t.size < 2:
        return dict.fromkeys(w.metrics)
    cut: dict[str, np.ndarray] = {}

    def sig(name: str) -> np.ndarray:
        if name not in cut:
            cut[name] = _scenario.load_torque(sc, t) if name == "T_L" and "T_L" not in s else s[name][sel]
        return cut[name]

    ev = w.event_t_s
    calc: dict[str, Callable[[], float | None]] = {
        "iq_peak_a": lambda: m.iq_peak_a(sig("i_q")),
        "iq_ripple_pp_a": lambda: m.iq_ripple_pp_a(sig("i_q")),
        "speed_ripple_pp_rad_s": lambda: m.speed_ripple_pp_rad_s(sig("omega_ref"), sig("omega")),
        "tracking_std_rad_s": lambda: m.tracking_std_rad_s(sig("omega_ref"), sig("omega")),
        "iae": lambda: m.iae(t, sig("omega_ref"), sig("omega")),
        "torque_ripple_pct": lambda: m.torque_ripple_pct(sig("T_e")),
    }
    if w.event == "speed_step" and ev is not None:
        # step levels from the scenario: the reference just before the event and the event's target
        # (not the reference at the window end, which a later step may already have changed)
        ref, _ = _scenario.speed_reference(sc, np.array([ev - 1e-9, w.t_end_s]))
        target = next((e.target_rad_s for e in sc.speed if abs(e.t_s - ev) < 1e-9), float(ref[1]))
        step = {"y_initial": float(ref[0]), "y_final": float(target), "t_event": ev}
        calc["overshoot_pct"] = lambda: m.overshoot_pct(t, sig("omega"), **step)
        calc["rise_time_s"] = lambda: m.rise_time_s(t, sig("omega"), **step)
        calc["settling_time_s"] = lambda: m.settling_time_s(
            t, sig("omega"), band_pct=w.settling_band_pct, **step)
    if w.event == "load_step" and ev is not None:
        ref_ev = float(_scenario.speed_reference(sc, np.array([ev]))[0][0])
        before, after = _scenario.base_load_torque(sc, np.array([ev - 1e-9, ev]))
        direction = -1.0 if after < before else 1.0
        kw = {"omega_ref": ref_ev, "t_event": ev}
        calc["speed_drop_rad_s"] = lambda: m.speed_drop_rad_s(t, sig("omega"), direction=direction, **kw)
        calc["speed_drop_pct"] = lambda: m.speed_drop_pct(t, sig("omega"), direction=direction, **kw)
        calc["recovery_time_s"] = lambda: m.recovery_time_s(
            t, sig("omega"), band_pct=w.recovery_band_pct, **kw)
    if w.event == "sine_load" and sc.sine_load is not None:
        f = sc.sine_load.freq_hz
        calc["phase_lag_deg"] = lambda: m.phase_lag_deg(t, sig("T_L"), sig("T_e"), f)
        calc["iq_thd_pct"] = lambda: m.iq_thd_pct(t, sig("i_q"), f)
    return {key: _clean(calc[key]()) if key in calc else None for key in w.metrics}


def signals_needed(sc: Scenario, with_load: bool = True) -> tuple[str, ...]:
    """The signals besides ``t`` that :func:`evaluate` reads for scenario sc, sorted.

    ``T_L`` is read for the phase lag only if the series has it (``with_load``); else the scenario's
    load profile stands in. Samples outside the scenario's windows are never read.
    """
    needed = {name for w in sc.windows for key in w.metrics for name in _NEEDS[key]}
    if with_load and any(w.event == "sine_load" and "phase_lag_deg" in w.metrics for w in sc.windows):
        needed.add("T_L")
    return tuple(sorted(needed))


def evaluate(sc: Scenario, ts: Mapping[str, object]) -> dict[str, float | None]:
    """All :data:`~host.analysis.metrics.METRIC_KEYS` for one run of scenario sc.

    Each window of the scenario computes its metrics over the samples with
    t_start_s <= t <= t_end_s; keys no window asks for are None, and so are metrics undefined for
    the data (see :mod:`host.analysis.metrics`). Step levels and the reference at a load event come
    from the scenario; the tracking error uses the recorded ``omega_ref``. Phase lag and THD use the
    frequency of the scenario's sinusoidal load; the lag is of ``T_e`` behind ``T_L`` (the
    scenario's load profile if the series has no ``T_L``). Values are plain floats, never NaN.

    Raises
    ------
    TimeSeriesError
        A signal that a requested metric needs is missing, has the wrong length, or ``t`` is not
        increasing.
    """
    needed = set(signals_needed(sc, with_load="T_L" in ts))
    series = _series(ts, needed)
    result: dict[str, float | None] = dict.fromkeys(m.METRIC_KEYS)
    for w in sc.windows:
        result.update(_window_metrics(sc, w, series))
    return result
