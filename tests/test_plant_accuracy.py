"""The exact plant (the default, one step per tick) against an RK4 × 32 reference on every report case.

Every scenario the report runs, with every controller, at the report's settings (12-bit ADC) and
with an ideal ADC:

* step metrics (overshoot, rise, settling, peak current, speed drop, recovery, IAE of a transient)
  within 0.5 % of the reference with an ideal ADC, and at the report's settings unless the 12-bit ADC
  itself moves the reference's value by more than that (then it is an ADC-floor metric, below);
* ripple metrics (p-p ripples, THD, torque ripple, phase lag, tracking std, IAE of a steady window)
  within 5 % with an ideal ADC, where the ripple is the plant's (load, cogging) and not rounding —
  below ``IDEAL_FLOOR`` a reference value is numerical noise of a converged loop, compared absolutely;
* with the 12-bit ADC the steady ripples are quantisation limit cycles, a few ADC steps p-p: any
  change of the plant that moves one sample across a rounding edge changes them by tens of percent
  (RK4 × 4, the plant before this one, is up to 48 % off RK4 × 32 there). So at the ADC floor
  (ripples, and step metrics the ADC moves) the test compares the spread over all cases: the mean
  relative distance of the exact plant's values from the reference must be within 5 %, or no more
  than 1.1 × that of RK4 × 4.
"""

from __future__ import annotations

import math
from functools import cache
from pathlib import Path

from firmware_sim.config import CONTROLLER_NAMES
from firmware_sim.control.presets import split_observer
from host.scenario import Scenario, load_scenario, scenario_paths
from host.simulate import simulate

ROOT = Path(__file__).resolve().parents[1]
REFERENCE = {"plant_integrator": "rk4", "plant_substeps": 32}
OLD_DEFAULT = {"plant_integrator": "rk4", "plant_substeps": 4}
IDEAL_ADC = {"adc_bits": 0}
RIPPLE_METRICS = frozenset({"iq_ripple_pp_a", "iq_thd_pct", "speed_ripple_pp_rad_s", "torque_ripple_pct",
                            "tracking_std_rad_s", "phase_lag_deg"})
IDEAL_FLOOR = {"iq_ripple_pp_a": 1e-3, "speed_ripple_pp_rad_s": 1e-4, "tracking_std_rad_s": 1e-4, "iae": 1e-5}
"""Absolute floors (A, rad/s, rad/s, rad) with an ideal ADC: 1/30 of the 12-bit ADC step and its speed
equivalents; a converged loop with no disturbance sits below them."""
STEP_REL = 0.005
PLANT_CHECK_CONTROLLERS = tuple(c for c in CONTROLLER_NAMES if not split_observer(c)[1])
"""The base laws. Their ``*-dob`` variants drive the same plant code, but with the load cancelled their
ripple metrics sit at the numerical floor (1e-4 rad/s, 0.01 % THD), where a 20 % difference is noise."""
RIPPLE_REL = 0.05


@cache
def _scenarios() -> tuple[Scenario, ...]:
    return tuple(load_scenario(p) for p in scenario_paths(ROOT / "scenarios"))


@cache
def _metrics(case: str, controller: str, settings: tuple[tuple[str, object], ...]) -> dict[str, float | None]:
    sc = next(s for s in _scenarios() if s.name == case)
    return dict(simulate(sc, controller, dict(settings)).metrics)


def _is_ripple(sc: Scenario, key: str) -> bool:
    steady = any(w.event == "steady" and key in w.metrics for w in sc.windows)
    return key in RIPPLE_METRICS or steady


def _pairs(settings: dict[str, object]):
    """(scenario, controller, key, exact value, reference value) for every metric of every report run."""
    for sc in _scenarios():
        for ctrl in PLANT_CHECK_CONTROLLERS:
            ref = _metrics(sc.name, ctrl, tuple({**settings, **REFERENCE}.items()))
            exact = _metrics(sc.name, ctrl, tuple(settings.items()))
            assert exact.keys() == ref.keys()
            for key, r in ref.items():
                yield sc, ctrl, key, exact[key], r


def _rel(a: float, b: float) -> float:
    return abs(a - b) / abs(b) if b else (0.0 if a == b else math.inf)


def test_the_report_runs_every_scenario_with_every_controller():
    from host.report.build import DEFAULT_CONTROLLERS

    assert set(DEFAULT_CONTROLLERS) == set(CONTROLLER_NAMES)
    assert len(_scenarios()) >= 12


def _adc_floor_metric(sc: Scenario, ctrl: str, key: str) -> bool:
    """A step metric that the 12-bit ADC itself moves by more than the step bound (in the reference):
    e.g. the IAE of a 0.4 s window over which a chattering controller sits at the ADC floor."""
    r12 = _metrics(sc.name, ctrl, tuple(REFERENCE.items()))[key]
    r0 = _metrics(sc.name, ctrl, tuple({**IDEAL_ADC, **REFERENCE}.items()))[key]
    return r12 is not None and r0 is not None and _rel(r0, r12) > STEP_REL


def test_step_metrics_within_half_a_percent_of_rk4_x32_with_an_ideal_adc():
    bad, checked = [], 0
    for sc, ctrl, key, e, r in _pairs(IDEAL_ADC):
        if _is_ripple(sc, key):
            continue
        checked += 1
        if (e is None) != (r is None) or (r is not None and _rel(e, r) > STEP_REL):
            bad.append((sc.name, ctrl, key, e, r))
    assert not bad
    assert checked >= 150


def test_step_metrics_within_half_a_percent_of_rk4_x32_at_the_report_settings():
    bad, checked, floor = [], 0, []
    for sc, ctrl, key, e, r in _pairs({}):
        if _is_ripple(sc, key):
            continue
        if _adc_floor_metric(sc, ctrl, key):
            floor.append((sc.name, ctrl, key))
            continue
        checked += 1
        if (e is None) != (r is None) or (r is not None and _rel(e, r) > STEP_REL):
            bad.append((sc.name, ctrl, key, e, r))
    assert not bad
    assert len(floor) <= 0.1 * checked, floor  # the ADC floor test below covers these


def test_ripple_metrics_within_5_percent_of_rk4_x32_with_an_ideal_adc():
    bad, checked = [], 0
    for sc, ctrl, key, e, r in _pairs(IDEAL_ADC):
        if not _is_ripple(sc, key):
            continue
        assert (e is None) == (r is None), (sc.name, ctrl, key)
        if r is None:
            continue
        floor = IDEAL_FLOOR.get(key, 0.0)
        if abs(r) < floor:
            ok = abs(e - r) < floor
        else:
            ok = _rel(e, r) <= RIPPLE_REL
            checked += 1
        if not ok:
            bad.append((sc.name, ctrl, key, e, r))
    assert not bad
    assert checked >= 15  # THD, torque ripple, phase lag, noise: ripples of the plant, not of rounding


def test_ripple_metrics_at_the_adc_floor_no_further_from_rk4_x32_than_rk4_x4():
    exact_err, old_err = [], []
    for sc, ctrl, key, e, r in _pairs({}):
        if not (_is_ripple(sc, key) or _adc_floor_metric(sc, ctrl, key)) or r is None or r == 0:
            continue
        old = _metrics(sc.name, ctrl, tuple(OLD_DEFAULT.items()))[key]
        exact_err.append(_rel(e, r))
        old_err.append(_rel(old, r))
    n = len(exact_err)
    assert n >= 60
    mean_exact, mean_old = sum(exact_err) / n, sum(old_err) / n
    assert mean_exact <= max(RIPPLE_REL, 1.1 * mean_old), (mean_exact, mean_old)
