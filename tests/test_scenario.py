"""Scenario files: every shipped file loads, bad files fail clearly, time profiles are right."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from firmware_sim.config import DriveCfg
from host.analysis.metrics import METRIC_KEYS
from host.errors import HostError, ScenarioError
from host.scenario import (
    base_load_torque,
    drive_overrides,
    event_times,
    load_scenario,
    load_torque,
    param_factors,
    scenario_paths,
    speed_reference,
)

SCENARIO_DIR = Path(__file__).resolve().parents[1] / "scenarios"
EXPECTED_FILES = {
    "case1_tuning", "case2_step", "case3_reversal", "case4_load_step", "case5_multistep",
    "case6a_step_load", "case6b_sine_load", "case6c_cogging", "case6d_noise_shift",
    "case7_hil_100", "case7_hil_200", "case7_hil_100_200",
}


# ------------------------------------------------------------------------------ shipped scenarios

def test_all_cases_are_present() -> None:
    assert {p.stem for p in scenario_paths(SCENARIO_DIR)} == EXPECTED_FILES


@pytest.mark.parametrize("path", scenario_paths(SCENARIO_DIR), ids=lambda p: p.stem)
def test_every_scenario_loads(path: Path) -> None:
    sc = load_scenario(path)
    assert sc.name == path.stem
    assert sc.duration_s > 0
    assert sc.windows, "every case computes some metrics"
    assert sc.paper_notes.strip()
    produced = [m for w in sc.windows for m in w.metrics]
    assert len(produced) == len(set(produced))
    for values in sc.paper.values():
        assert set(values) <= set(METRIC_KEYS)
    DriveCfg(**drive_overrides(sc))


def test_paper_numbers_of_case2_and_case4() -> None:
    c2 = load_scenario(SCENARIO_DIR / "case2_step.toml")
    assert c2.paper["pi-paper"] == {"overshoot_pct": 19.0, "settling_time_s": 0.14}
    assert c2.paper["ptasmsc-v2"]["settling_time_s"] == 0.035
    c4 = load_scenario(SCENARIO_DIR / "case4_load_step.toml")
    assert [c4.paper[c]["speed_drop_pct"] for c in ("pi-paper", "ptsmc", "ptasmsc-v2")] == [6.25, 0.30, 0.025]
    assert c4.paper["ptsmc"]["iq_peak_a"] == 35.0
    assert c4.load_steps[0].torque_nm == 5.0 and c4.speed[0].target_rad_s == 250.0


def test_case6_disturbances() -> None:
    sine = load_scenario(SCENARIO_DIR / "case6b_sine_load.toml").sine_load
    assert sine is not None and (sine.offset_nm, sine.amplitude_nm, sine.freq_hz) == (3.0, 2.0, 5.0)
    cog = load_scenario(SCENARIO_DIR / "case6c_cogging.toml").cogging
    assert cog is not None and [o for o, _ in cog.amplitudes_nm] == [6, 12]
    d = load_scenario(SCENARIO_DIR / "case6d_noise_shift.toml")
    assert d.noise.speed_std_rad_s ** 2 == pytest.approx(1.5)
    assert param_factors(d, 0.35)["R_s"] == 2.0 and param_factors(d, 0.35)["J"] == 1.5
    assert param_factors(d, 0.1) == {"R_s": 1.0, "L": 1.0, "psi_f": 1.0, "J": 1.0, "B": 1.0}


def test_readme_example_loads(tmp_path: Path) -> None:
    text = (SCENARIO_DIR / "README.md").read_text(encoding="utf-8")
    block = re.search(r"```toml\n(.*?)```", text, re.S)
    assert block is not None
    p = tmp_path / "example.toml"
    p.write_text(block.group(1), encoding="utf-8")
    sc = load_scenario(p)
    assert sc.speed[0].ramp_s == 0.1
    assert drive_overrides(sc) == {"current_limit_a": 30.0, "gains": "paper-table"}


# ------------------------------------------------------------------------------------- bad files

BASE = """\
duration_s = 0.6
controllers = ["pi-paper", "ptasmsc-v2"]

[[speed]]
t_s = 0.0
target_rad_s = 200.0

[[load.steps]]
t_s = 0.4
torque_nm = 5.0

[[windows]]
name = "step"
event = "speed_step"
event_t_s = 0.0
t_start_s = 0.0
t_end_s = 0.4
metrics = ["overshoot_pct", "iae"]
"""

BAD_CASES = [
    # (id, replace-this (or "<end>": append), with-this, key, reason fragment)
    ("unknown top key", "duration_s = 0.6", "duration_s = 0.6\nfoo = 1", "foo", "unknown key"),
    ("unknown nested key", "target_rad_s = 200.0", "target = 200.0", "speed[0].target", "unknown key"),
    ("unknown window key", 'name = "step"', 'name = "step"\nmetric = 1', "windows[0].metric", "unknown key"),
    ("unknown load key", "torque_nm = 5.0", "torque_nm = 5.0\nramp_s = 1", "load.steps[0].ramp_s",
     "unknown key"),
    ("wrong type", "duration_s = 0.6", 'duration_s = "0.6"', "duration_s", "expected a number"),
    ("bool as number", "target_rad_s = 200.0", "target_rad_s = true", "speed[0].target_rad_s",
     "expected a number"),
    ("nan", "target_rad_s = 200.0", "target_rad_s = nan", "speed[0].target_rad_s", "finite"),
    ("zero duration", "duration_s = 0.6", "duration_s = 0", "duration_s", "must be > 0"),
    ("negative duration", "duration_s = 0.6", "duration_s = -1.0", "duration_s", "must be > 0"),
    ("missing duration", "duration_s = 0.6", "", "duration_s", "missing required key"),
    ("missing target", "target_rad_s = 200.0", "", "speed[0].target_rad_s", "missing required key"),
    ("time outside run", "t_s = 0.4\ntorque", "t_s = 0.9\ntorque", "load.steps[0].t_s",
     "time 0.9 s is outside the run (0 to 0.6 s)"),
    ("negative time", "t_s = 0.0\ntarget", "t_s = -0.1\ntarget", "speed[0].t_s", "outside the run"),
    ("ramp beyond run", "target_rad_s = 200.0", "target_rad_s = 200.0\nramp_s = 1.0", "speed[0].ramp_s",
     "ramp end 1 s is outside the run"),
    ("speed as table", "[[speed]]", "[speed]", "speed", "expected an array of tables"),
    ("unknown metric", '"iae"]', '"iae", "jitter"]', "windows[0].metrics[2]", "unknown metric 'jitter'"),
    ("metric of other kind", 'metrics = ["overshoot_pct", "iae"]', 'metrics = ["speed_drop_rad_s"]',
     "windows[0].metrics[0]", "needs a 'load_step' window"),
    ("unknown controller", '"ptasmsc-v2"]', '"ptasmsc-v3"]', "controllers[1]",
     "unknown controller 'ptasmsc-v3'"),
    ("repeated controller", '"ptasmsc-v2"]', '"pi-paper"]', "controllers", "listed twice"),
    ("unknown drive setting", "<end>", "[drive]\nturbo = true", "drive.turbo",
     "unknown drive setting 'turbo'"),
    ("bad drive value", "<end>", "[drive]\ncurrent_limit_a = -1.0",
     "drive.current_limit_a", "must be a number > 0"),
    ("drive cross check", "<end>", "[drive]\nv_dc_v = 500.0", "drive.v_dc_v",
     "dc_link_min_v < v_dc_v < dc_link_max_v"),
    ("drive wrong type", "<end>", "[drive]\nprecision = 32", "drive.precision",
     "expected a string"),
    ("drive float for int", "<end>", "[drive]\ntick_hz = 10000.0",
     "drive.tick_hz", "expected a whole number"),
    ("unknown event kind", 'event = "speed_step"', 'event = "brake"', "windows[0].event",
     "unknown event kind 'brake'"),
    ("window ends before start", "t_end_s = 0.4", "t_end_s = 0.0", "windows[0].t_end_s",
     "not after it starts"),
    ("window outside run", "t_end_s = 0.4", "t_end_s = 0.7", "windows[0].t_end_s", "outside the run"),
    ("event outside window", "t_start_s = 0.0", "t_start_s = 0.1", "windows[0].event_t_s",
     "outside the window"),
    ("event is not a speed event", "event_t_s = 0.0\nt_start_s = 0.0", "event_t_s = 0.1\nt_start_s = 0.0",
     "windows[0].event_t_s", "no speed event at 0.1 s"),
    ("step window without event", "event_t_s = 0.0\n", "", "windows[0].event_t_s", "missing required key"),
    ("metric from two windows", "metrics = [\"overshoot_pct\", \"iae\"]",
     'metrics = ["overshoot_pct", "iae"]\n[[windows]]\nname = "b"\nevent = "steady"\n'
     't_start_s = 0.4\nt_end_s = 0.6\nmetrics = ["iq_peak_a", "iae"]',
     "windows[1].metrics[1]", "metric 'iae' is already produced by window 'step'"),
    ("sine window without sine", 'event = "speed_step"\nevent_t_s = 0.0',
     'event = "sine_load"', "windows[0].event", "needs a [load.sine] table"),
    ("load steps out of order", "torque_nm = 5.0",
     "torque_nm = 5.0\n[[load.steps]]\nt_s = 0.3\ntorque_nm = 1.0",
     "load.steps[1].t_s", "does not come after the previous one"),
    ("speed events out of order", "target_rad_s = 200.0",
     "target_rad_s = 200.0\nramp_s = 0.2\n[[speed]]\nt_s = 0.1\ntarget_rad_s = 50.0",
     "speed[1].t_s", "does not come after the previous one"),
    ("negative noise", "<end>", "[noise]\nspeed_std_rad_s = -1.0",
     "noise.speed_std_rad_s", "must be >= 0"),
    ("float seed", "<end>", "[noise]\nseed = 1.5", "noise.seed",
     "expected a whole number"),
    ("zero factor", "<end>", "[[param_shifts]]\nt_s = 0.3\nJ = 0.0",
     "param_shifts[0].J", "must be > 0"),
    ("cogging order 0", "<end>",
     "[cogging]\nharmonics = [{ order = 0, amplitude_nm = 0.1 }]",
     "cogging.harmonics[0].order", "must be >= 1"),
    ("sine without frequency", "<end>",
     "[load.sine]\nt_s = 0.3\noffset_nm = 3.0\namplitude_nm = 2.0", "load.sine.freq_hz",
     "missing required key"),
    ("paper unknown controller", "<end>", "[paper.matlab]\niae = 1.0",
     "paper.matlab", "unknown controller 'matlab'"),
    ("paper unknown metric", "<end>", "[paper.pi-paper]\nspeed = 1.0",
     "paper.pi-paper.speed", "unknown metric 'speed'"),
    ("paper value not a number", "<end>",
     '[paper.pi-paper]\niae = "small"', "paper.pi-paper.iae", "expected a number"),
]


@pytest.mark.parametrize(("old", "new", "key", "reason"), [c[1:] for c in BAD_CASES],
                         ids=[c[0] for c in BAD_CASES])
def test_bad_file_names_file_key_and_reason(tmp_path: Path, old: str, new: str, key: str,
                                            reason: str) -> None:
    text = BASE + "\n" + new + "\n" if old == "<end>" else BASE.replace(old, new, 1)
    assert old == "<end>" or old in BASE
    path = tmp_path / "bad.toml"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    err = info.value
    assert isinstance(err, HostError) and isinstance(err, ValueError)
    assert err.path == str(path)
    assert err.key == key
    assert reason in err.reason
    assert str(err) == f"{path}: key '{key}': {err.reason}"


def test_base_file_is_valid(tmp_path: Path) -> None:
    path = tmp_path / "ok.toml"
    path.write_text(BASE, encoding="utf-8")
    sc = load_scenario(path)
    assert sc.controllers == ("pi-paper", "ptasmsc-v2")
    assert sc.windows[0].metrics == ("overshoot_pct", "iae")
    assert sc.windows[0].settling_band_pct == 2.0 and sc.windows[0].recovery_band_pct == 0.5


def test_exact_message_format(tmp_path: Path) -> None:
    path = tmp_path / "x.toml"
    path.write_text(BASE.replace("t_s = 0.4\ntorque", "t_s = 0.9\ntorque"), encoding="utf-8")
    with pytest.raises(ScenarioError, match=re.escape(
            f"{path}: key 'load.steps[0].t_s': time 0.9 s is outside the run (0 to 0.6 s)")):
        load_scenario(path)


def test_missing_file(tmp_path: Path) -> None:
    path = tmp_path / "nope.toml"
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert info.value.key is None
    assert str(info.value) == f"{path}: no such file"


def test_malformed_toml(tmp_path: Path) -> None:
    path = tmp_path / "broken.toml"
    path.write_text("duration_s = 0.6\n[[speed]\nt_s = 0\n", encoding="utf-8")
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert info.value.key is None
    assert str(path) in str(info.value)
    assert "not valid TOML" in info.value.reason and "line 2" in info.value.reason


def test_scenario_error_pickles() -> None:
    import pickle

    err = pickle.loads(pickle.dumps(ScenarioError("a.toml", "b", "c")))
    assert (err.path, err.key, err.reason, str(err)) == ("a.toml", "b", "c", "a.toml: key 'b': c")


# ---------------------------------------------------------------------------------- time profiles

def _write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "s.toml"
    p.write_text(text, encoding="utf-8")
    return p


PROFILE = """\
duration_s = 1.0

[[speed]]
t_s = 0.1
target_rad_s = 100.0

[[speed]]
t_s = 0.3
target_rad_s = 300.0
ramp_s = 0.2

[[speed]]
t_s = 0.6
target_rad_s = -50.0

[[load.steps]]
t_s = 0.3
torque_nm = 5.0

[[load.steps]]
t_s = 0.7
torque_nm = 2.0

[load.sine]
t_s = 0.8
offset_nm = 3.0
amplitude_nm = 2.0
freq_hz = 5.0

[[param_shifts]]
t_s = 0.45
J = 1.5
"""


def test_speed_reference_steps_and_ramps(tmp_path: Path) -> None:
    sc = load_scenario(_write(tmp_path, PROFILE))
    t = np.array([0.0, 0.0999, 0.1, 0.2, 0.3, 0.4, 0.45, 0.5, 0.55, 0.6, 0.9])
    ref, rate = speed_reference(sc, t)
    # hand-computed: 0 before the first event; ramp 100 -> 300 over 0.3..0.5 s (1000 rad/s²)
    np.testing.assert_allclose(ref, [0, 0, 100, 100, 100, 200, 250, 300, 300, -50, -50], atol=1e-9)
    np.testing.assert_allclose(rate, [0, 0, 0, 0, 1000, 1000, 1000, 0, 0, 0, 0], atol=1e-9)


def test_speed_reference_ramp_from_zero_and_scalar(tmp_path: Path) -> None:
    sc = load_scenario(_write(tmp_path, "duration_s = 1.0\n[[speed]]\nt_s = 0.0\ntarget_rad_s = 200.0\n"
                                        "ramp_s = 0.4\n"))
    ref, rate = speed_reference(sc, np.array([0.0, 0.1, 0.4, 0.8]))
    np.testing.assert_allclose(ref, [0.0, 50.0, 200.0, 200.0])
    np.testing.assert_allclose(rate, [500.0, 500.0, 0.0, 0.0])
    r, d = speed_reference(sc, 0.2)
    assert float(r) == pytest.approx(100.0) and float(d) == pytest.approx(500.0)


def test_no_speed_events_gives_zero(tmp_path: Path) -> None:
    sc = load_scenario(_write(tmp_path, "duration_s = 0.5\n"))
    ref, rate = speed_reference(sc, np.linspace(0, 0.5, 6))
    assert not ref.any() and not rate.any()
    assert event_times(sc) == []


def test_base_load_and_total_load(tmp_path: Path) -> None:
    sc = load_scenario(_write(tmp_path, PROFILE))
    t = np.array([0.0, 0.2999, 0.3, 0.69, 0.7, 0.8, 0.85, 0.9])
    np.testing.assert_allclose(base_load_torque(sc, t), [0, 0, 5, 5, 2, 2, 2, 2])
    # sine from 0.8 s: 3 + 2 sin(2π·5·(t − 0.8)); at 0.85 s that is 3 + 2·sin(π/2) = 5
    np.testing.assert_allclose(load_torque(sc, t), [0, 0, 5, 5, 2, 5, 7, 5], atol=1e-9)


def test_event_times(tmp_path: Path) -> None:
    sc = load_scenario(_write(tmp_path, PROFILE))
    # speed 0.1, 0.3 (+ ramp end 0.5), 0.6; load 0.3 (duplicate), 0.7; sine 0.8; shift 0.45
    assert event_times(sc) == pytest.approx([0.1, 0.3, 0.45, 0.5, 0.6, 0.7, 0.8])
    assert event_times(sc) == sorted(set(event_times(sc)))


def test_drive_overrides_feed_drivecfg(tmp_path: Path) -> None:
    sc = load_scenario(_write(tmp_path, "duration_s = 0.5\n[drive]\ncurrent_limit_a = 30\ntick_hz = 20000\n"
                                        'gains = "paper-table"\n'))
    ov = drive_overrides(sc)
    assert ov == {"current_limit_a": 30.0, "tick_hz": 20000, "gains": "paper-table"}
    assert isinstance(ov["current_limit_a"], float) and isinstance(ov["tick_hz"], int)
    cfg = DriveCfg(**ov)
    assert cfg.current_limit_a == 30.0 and cfg.gains == "paper-table"
