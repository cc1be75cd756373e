"""Lockstep ``pmsm-host run`` ≡ ``pmsm-host simulate`` for ramps, sine loads and multi-step scenarios.

Issue 9 item 3: over CAN the host sends, at the start of each 1 ms slice in which its reference changes,
the reference of its profile and that reference's derivative (``SpeedSetpoint``); the drive's reference
generator (:mod:`firmware_sim.core.reference`) gives every tick of the slice ``start + slope·k·T_s``
with ``slope`` as the feed-forward, as profile velocity mode interpolates. The offline simulator
evaluates the same profile per tick. The CAN series must therefore be simulate's series at the slice
ends, up to the CAN resolutions (SpeedSetpoint 0.001 rad/s and 1 rad/s², telemetry 0.001 rad/s),
and the metrics must agree within the tolerances that follow from them (``test_supervisor._tolerances``).
On old main a 0→150 rad/s ramp gave IAE 0.083 rad over CAN vs 0.0048 rad offline.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from host.analysis.canlog import analyze_log
from host.analysis.evaluate import evaluate
from host.scenario import load_scenario
from host.simulate import simulate

try:  # the lockstep harness of the supervisor tests
    from test_supervisor import QW, _tolerances, decimate, run_over_can
except ImportError:  # pragma: no cover - run from another rootdir
    from tests.test_supervisor import QW, _tolerances, decimate, run_over_can

REPO = Path(__file__).resolve().parents[1]

RAMP = """
name = "ramp_equivalence"
description = "0 -> 150 rad/s ramp over 0.1 s, a 1 N·m load step, then a ramp down to 50 rad/s"
duration_s = 0.6
controllers = ["ptasmsc-v2"]

[[speed]]
t_s = 0.0
target_rad_s = 150.0
ramp_s = 0.1

[[speed]]
t_s = 0.35
target_rad_s = 50.0
ramp_s = 0.075

[[load.steps]]
t_s = 0.25
torque_nm = 1.0

[[windows]]
name = "ramp"
event = "speed_step"
event_t_s = 0.0
t_start_s = 0.0
t_end_s = 0.25
metrics = ["overshoot_pct", "iae", "iq_peak_a"]

[[windows]]
name = "down"
event = "steady"
t_start_s = 0.35
t_end_s = 0.6
metrics = ["tracking_std_rad_s"]
"""


QUANTISATION_SLACK = {"phase_lag_deg": 0.5, "iq_thd_pct": 0.5}
"""Metrics the supervisor tests give no tolerance for. Over CAN, T_e and i_q come from the firmware's ADC
measurement (12 bit over ±60 A) in 0.01 A / 0.005 N·m steps, offline from the true currents; the
0.2 ° and 0.15 %-point differences measured on case6b are that quantisation, not the trajectory
(the speeds agree to 0.0005 rad/s)."""

OFF_GRID = 0.0755
"""A ramp that ends inside a slice (0.4255 s): the (value, slope) of that slice is the secant between its
ends, so the kink inside it is not reproduced; the speed deviates there for a few ms."""


def _scenario(tmp_path: Path, name: str):
    if name.startswith("ramp"):
        path = tmp_path / f"{name}.toml"
        text = RAMP if name == "ramp" else RAMP.replace("ramp_s = 0.075\n", f"ramp_s = {OFF_GRID}\n")
        assert text != RAMP or name == "ramp"
        path.write_text(text, encoding="utf-8")
        return path
    return REPO / "scenarios" / f"{name}.toml"


@pytest.mark.parametrize(("name", "controller"), [
    ("ramp", "ptasmsc-v2"),
    ("ramp", "pi-paper"),
    ("ramp_off_grid", "ptasmsc-v2"),
    ("case6b_sine_load", "ptasmsc-v2"),
    ("case5_multistep", "ptsmc"),
    ("case3_reversal", "ptasmsc-v2"),
])
def test_lockstep_run_reproduces_simulate(tmp_path, name, controller):
    path = _scenario(tmp_path, name)
    sc = load_scenario(path)
    sim = simulate(sc, controller)
    run = run_over_can_path(path, controller, tmp_path / "run.log")
    result = analyze_log(run["log"], sc, 1, run["t0"])
    dec = decimate(sim.series)
    t = result.series["t"]
    keep = (t > 1e-9) & (t <= dec["t"][-1] + 1e-9)
    series = {k: v[keep] for k, v in result.series.items()}
    assert series["t"] == pytest.approx(dec["t"], abs=1e-9)
    # the reference the drive tracked is the profile's: TelemetrySpeed.SpeedRef is the reference of the
    # slice's last tick (0.001 rad/s steps)
    last_tick_ref = np.asarray(sim.series["omega_ref"])[np.arange(9, len(sim.series["t"]), 10)][: len(series["t"])]
    ref_err = np.abs(series["omega_ref"] - last_tick_ref)
    print(f"{name} {controller}: max |ω*_CAN − ω*_sim| = {ref_err.max():.4g} rad/s at t = "
          f"{series['t'][np.argmax(ref_err)]:.4f} s")
    # only a slice in which a ramp ends off the slice grid (0.4255 s in RAMP) differs: its secant is not the
    # kinked profile inside the slice
    # kinked profile inside the slice. Elsewhere: setpoint step 0.001 rad/s, AccelFeedForward step 1 rad/s²
    # over the slice's last tick (0.9 ms), telemetry step 0.001 rad/s
    resolution = QW + 0.5 * 0.9e-3 + QW + 1e-6
    assert np.count_nonzero(ref_err > resolution) <= 1 and ref_err.max() <= 0.1
    # and the speed follows the same trajectory: on old main the ramp ran 0.7 rad/s ahead
    err = np.abs(series["omega"] - dec["omega"])
    print(f"{name} {controller}: max |ω_CAN − ω_sim| = {err.max():.4g} rad/s at t = {series['t'][np.argmax(err)]:.4f}")
    assert err.max() <= (0.25 if name == "ramp_off_grid" else 0.02)
    # the metrics of the same trajectory: simulate's series with the reference the drive reports (that
    # of each slice's last tick: a step at t lands in the sample at t + 1 ms, not at t)
    dec = {**dec, "omega_ref": last_tick_ref}
    expected, got = evaluate(sc, dec), evaluate(sc, series)
    tol = _tolerances_all(sc, dec, expected)
    for key, want in expected.items():
        if want is None:
            assert got[key] is None, key
            continue
        # 2 %: the 1 rad/s² feed-forward and 0.001 rad/s setpoint resolutions on ramps; 10 % with the kink
        # inside a slice
        rel = 0.1 if name == "ramp_off_grid" else 0.02
        slack = rel * abs(want) + tol.get(key, QUANTISATION_SLACK.get(key, 0.0))
        assert got[key] == pytest.approx(want, abs=slack), f"{key}: CAN {got[key]} vs simulate {want}"


def _tolerances_all(sc, dec: dict, expected: dict) -> dict[str, float]:
    """The supervisor tests' resolution tolerances; metrics they do not cover get the relative slack only."""
    try:
        return _tolerances(sc, dec, expected)
    except KeyError:
        return {}


def run_over_can_path(path: Path, controller: str, log: Path) -> dict:
    """``run_over_can`` for a scenario file outside scenarios/."""
    import test_supervisor as ts

    original = ts.SCENARIOS
    ts.SCENARIOS = path.parent
    try:
        return run_over_can(path.stem, controller, log)
    finally:
        ts.SCENARIOS = original
