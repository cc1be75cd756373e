"""Compute a scenario's metrics from a recorded time series.

The series is a mapping of equal-length arrays with keys ``t`` (s), ``omega_ref``, ``omega``
(rad/s), ``i_d``, ``i_q``, ``i_q_ref`` (A), ``v_d``, ``v_q`` (V), ``T_e``, ``T_L`` (N·m), at any
uniform sample rate (10 kHz offline, 1 kHz from CAN telemetry). ``omega`` should be the true rotor
speed, not the noisy measurement the firmware sees. Only the signals the requested metrics need
must be present.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import lru_cache
from typing import TYPE_CHECKING

import numpy as np

# host.scenario imports host.analysis.metrics, whose package imports this module: take the
# scenario module (possibly still initialising) and look its functions up at call time.
from host import scenario as _scenario
from host.analysis import metrics as m
from host.errors import TimeSeriesError

if TYPE_CHECKING:
    from host.scenario import MetricWindow, Profiles, Scenario

_WINDOW_TOL = 1e-9  # s, so that a sample at exactly t_end_s is in the window despite rounding

_NEEDS: dict[str, tuple[str, ...]] = {
    "overshoot_pct": ("omega",), "rise_time_s": ("omega",), "settling_time_s": ("omega",),
    "speed_drop_rad_s": ("omega",), "speed_drop_pct": ("omega",), "recovery_time_s": ("omega",),
    "iq_peak_a": ("i_q",), "iq_ripple_pp_a": ("i_q",), "speed_ripple_pp_rad_s": ("omega_ref", "omega"),
    "tracking_std_rad_s": ("omega_ref", "omega"), "iae": ("omega_ref", "omega"),
    "phase_lag_deg": ("T_e",), "iq_thd_pct": ("i_q",), "torque_ripple_pct": ("T_e",),
}
"""Signals (besides ``t``) each metric reads."""

_KERNEL_SIGNALS = ("t", "omega_ref", "omega", "i_q", "T_e")
"""The signals host.analysis.metric_kernels.plan_metrics takes, in its argument order."""


def _series(ts: Mapping[str, object], names: set[str]) -> dict[str, np.ndarray]:
    if "t" not in ts:
        raise TimeSeriesError("time series has no 't' (time axis)")
    t = np.ascontiguousarray(ts["t"], dtype=float).ravel()
    if t.size >= 2 and not np.all(np.diff(t) > 0):
        raise TimeSeriesError("time series 't' is not strictly increasing")
    out = {"t": t}
    for name in sorted(names):
        if name not in ts:
            raise TimeSeriesError(f"time series has no {name!r}, which the scenario's metrics need")
        x = np.ascontiguousarray(ts[name], dtype=float).ravel()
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


@dataclass(frozen=True)
class WindowPlan:
    """What :func:`evaluate` computes for a scenario's windows, prepared once.

    ``rows`` is the compiled kernels' plan (host.analysis.metric_kernels, PLAN_* layout: one read-only row per
    window with its sample range, event, step levels, bands and requested metrics); ``compiled`` the
    (index in METRIC_KEYS, key) of each metric some window asks for that the kernels compute;
    ``spectral`` the windows that ask for a phase lag or THD (numpy, here).
    """

    rows: np.ndarray
    compiled: tuple[tuple[int, str], ...]
    spectral: tuple[MetricWindow, ...]


@lru_cache(maxsize=256)
def _plan(sc: Profiles, windows: tuple[MetricWindow, ...]) -> WindowPlan:
    k = _k()
    rows = np.zeros((len(windows), k.PLAN_WIDTH))
    for r, w in zip(rows, windows, strict=True):
        r[k.PLAN_T_LO] = w.t_start_s - _WINDOW_TOL
        r[k.PLAN_T_HI] = w.t_end_s + _WINDOW_TOL
        for key in w.metrics:
            r[k.PLAN_FLAGS + m.METRIC_KEYS.index(key)] = 1.0
        ev = w.event_t_s
        if ev is None or w.event not in ("speed_step", "load_step"):
            continue
        r[k.PLAN_T_AFTER] = ev - 1e-12
        r[k.PLAN_T_EVENT] = ev
        if w.event == "speed_step":
            # step levels from the scenario: the reference just before the event and the event's target
            # (not the reference at the window end, which a later step may already have changed)
            ref, _ = _scenario.speed_reference(sc, np.array([ev - 1e-9, w.t_end_s]))
            target = next((e.target_rad_s for e in sc.speed if abs(e.t_s - ev) < 1e-9), float(ref[1]))
            r[k.PLAN_EVENT] = k.EVENT_SPEED_STEP
            r[k.PLAN_Y_INITIAL] = float(ref[0])
            r[k.PLAN_Y_FINAL] = float(target)
            r[k.PLAN_SETTLING_BAND] = w.settling_band_pct
        else:
            before, after = _scenario.base_load_torque(sc, np.array([ev - 1e-9, ev]))
            r[k.PLAN_EVENT] = k.EVENT_LOAD_STEP
            r[k.PLAN_OMEGA_REF] = float(_scenario.speed_reference(sc, np.array([ev]))[0][0])
            r[k.PLAN_DIRECTION] = -1.0 if after < before else 1.0
            r[k.PLAN_RECOVERY_BAND] = w.recovery_band_pct
    rows.setflags(write=False)
    asked = {key for w in windows for key in w.metrics}
    compiled = tuple((i, key) for i, key in enumerate(m.METRIC_KEYS) if key in asked and key not in m.SPECTRAL_KEYS)
    spectral = tuple(w for w in windows if any(key in w.metrics for key in m.SPECTRAL_KEYS))
    return WindowPlan(rows, compiled, spectral)


def window_plan(sc: Scenario) -> WindowPlan:
    """The :class:`WindowPlan` of sc's windows; cached per profiles (speed, loads) and windows, so the plants
    of a sweep share one."""
    return _plan(sc.profiles, sc.windows)


def _k():
    from host.analysis import metric_kernels

    return metric_kernels


def _spectral(sc: Scenario, w: MetricWindow, s: Mapping[str, np.ndarray]) -> dict[str, float | None]:
    """Phase lag and THD of a sine-load window (None where the window has < 2 samples or no such load)."""
    asked = [key for key in m.SPECTRAL_KEYS if key in w.metrics]
    t_all = s["t"]
    sel = slice(int(np.searchsorted(t_all, w.t_start_s - _WINDOW_TOL, side="left")),
                int(np.searchsorted(t_all, w.t_end_s + _WINDOW_TOL, side="right")))
    t = t_all[sel]
    if t.size < 2 or w.event != "sine_load" or sc.sine_load is None:
        return dict.fromkeys(asked)
    f = sc.sine_load.freq_hz
    out: dict[str, float | None] = {}
    if "phase_lag_deg" in asked:
        load = _scenario.load_torque(sc, t) if "T_L" not in s else s["T_L"][sel]
        out["phase_lag_deg"] = _clean(m.phase_lag_deg(t, load, s["T_e"][sel], f))
    if "iq_thd_pct" in asked:
        out["iq_thd_pct"] = _clean(m.iq_thd_pct(t, s["i_q"][sel], f))
    return out


def metrics_from(sc: Scenario, plan: WindowPlan, values: np.ndarray,
                 series: Mapping[str, np.ndarray]) -> dict[str, float | None]:
    """The result of :func:`evaluate` from the kernels' ``values`` for sc's plan (14, NaN = undefined) and the
    series (read only for the spectral metrics)."""
    result: dict[str, float | None] = dict.fromkeys(m.METRIC_KEYS)
    computed = values.tolist()
    for i, key in plan.compiled:
        result[key] = _clean(computed[i])
    for w in plan.spectral:
        result.update(_spectral(sc, w, series))
    return result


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
    plan = window_plan(sc)
    values = np.full(len(m.METRIC_KEYS), np.nan)
    t = series["t"]
    _k().plan_metrics(t, *(series.get(name, t) for name in _KERNEL_SIGNALS[1:]), plan.rows, values)
    return metrics_from(sc, plan, values, series)


def batch_metric_values(scenarios: Sequence[Scenario], values: np.ndarray, columns: Sequence[str],
                        live: np.ndarray, in_parallel: bool = True) -> np.ndarray:
    """The compiled half of :func:`evaluate_batch`: (runs, 14) float64, NaN where undefined or not live.

    One compiled call that holds no GIL while it runs, in parallel over runs (or, ``in_parallel=False``, on
    the calling thread alone; the same values); :func:`batch_metrics_from` turns its rows into results.
    """
    n_runs = len(scenarios)
    if values.ndim != 3 or values.shape[:2] != (n_runs, len(columns)) or len(live) != n_runs:
        raise ValueError("values must be (runs, columns, samples) and live one flag per run")
    out = np.full((n_runs, len(m.METRIC_KEYS)), np.nan)
    if n_runs:
        signal_rows = np.array([list(columns).index(c) if c in columns else -1 for c in _KERNEL_SIGNALS],
                               np.int64)
        plans = np.stack([window_plan(sc).rows for sc in scenarios])
        kernel = _k().batch_metrics if in_parallel else _k().batch_metrics_serial
        kernel(np.ascontiguousarray(values, dtype=np.float64), signal_rows, plans, np.asarray(live, dtype=np.bool_),
               out)
    return out


def batch_metrics_from(scenarios: Sequence[Scenario], computed: np.ndarray, values: np.ndarray,
                       columns: Sequence[str], live: np.ndarray) -> list[dict[str, float | None] | None]:
    """Each live run's :func:`evaluate` result from :func:`batch_metric_values`' rows (``computed``) and, for
    the spectral metrics, its samples in ``values``; None for the others."""
    results: list[dict[str, float | None] | None] = [None] * len(scenarios)
    for i, sc in enumerate(scenarios):
        if live[i]:
            plan = window_plan(sc)
            series = {c: values[i, k] for k, c in enumerate(columns)} if plan.spectral else {}
            results[i] = metrics_from(sc, plan, computed[i], series)
    return results


def evaluate_batch(scenarios: Sequence[Scenario], values: np.ndarray, columns: Sequence[str],
                   live: np.ndarray) -> list[dict[str, float | None] | None]:
    """:func:`evaluate` of many runs at once, from a batch's kept samples (host.sweep.batch).

    ``values`` is (runs, len(columns), samples) float64, ``columns`` names its rows (``t`` and at least
    the :func:`signals_needed` of each scenario), ``live[i]`` says whether run i is to be evaluated (None
    in its place otherwise). The scenarios must have the same number of windows. Each result equals
    ``evaluate(scenarios[i], {c: values[i, k] ...})``: the same kernels on the same samples.
    """
    computed = batch_metric_values(scenarios, values, columns, live)
    return batch_metrics_from(scenarios, computed, values, columns, live)
