"""Report section 8 (the ``*-dob`` controllers): computed targets, the current-loop drop bound, the figure."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from firmware_sim.config import DriveCfg
from firmware_sim.plant.motor import MotorPars
from host.cli.main import main
from host.report import bounds as bd
from host.report import observer as ob
from host.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def report(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, str]:
    out = tmp_path_factory.mktemp("repro_dob")
    code = main(["repro", "--out", str(out), "--cases", ob.LOAD_CASE, ob.NOISE_CASE, "--controllers", "ptasmsc-v2",
                 "ptasmsc-v2-dob", "--jobs", "1", "--scenarios", str(ROOT / "scenarios"), "--no-progress"])
    assert code == 0
    return out, (out / "report.md").read_text(encoding="utf-8")


def test_section_8_states_the_targets_with_verdicts_decided_from_the_runs(report: tuple[Path, str]) -> None:
    out, text = report
    section = text[text.index("## 8. Beyond the paper"):]
    targets = section[section.index("### 8.1"):section.index("### 8.2")]
    assert targets.count("**met**") == 3 and "not met" not in targets
    assert "bound for this current loop" in section and "What sets it" in section
    assert "ptasmsc-v2-dob | ω_o = 8000 rad/s" in section  # the bandwidth variants ran
    assert (out / f"{ob.FIGURE_NAME}.png").stat().st_size > 10_000
    assert f"]({ob.FIGURE_NAME}.png)" in section


def test_report_without_dob_controllers_has_no_section_8(tmp_path: Path) -> None:
    code = main(["repro", "--out", str(tmp_path), "--cases", ob.LOAD_CASE, "--controllers", "ptasmsc-v2",
                 "--jobs", "1", "--scenarios", str(ROOT / "scenarios"), "--no-progress"])
    assert code == 0
    assert "## 8." not in (tmp_path / "report.md").read_text(encoding="utf-8")


def test_current_loop_rise_is_the_slower_of_the_pi_and_the_voltage_headroom() -> None:
    m, cfg = MotorPars(), DriveCfg()
    i0, di = 1.8, 4.56
    t_pi = math.log((35.0 - i0) / (35.0 - i0 - di)) / cfg.current_bandwidth
    assert ob.pi_rise_time(cfg, i0, di) == pytest.approx(t_pi)
    for omega in (0.0, 250.0):
        assert ob.current_loop_rise_time(m, cfg, omega, i0, di) == pytest.approx(
            max(t_pi, bd.current_slew_time(m, cfg, omega, i0, di)))
    assert ob.current_loop_rise_time(m, cfg, 0.0, i0, 40.0) == math.inf  # beyond the current limit
    b = ob.drop_budget(load_scenario(ROOT / "scenarios" / f"{ob.LOAD_CASE}.toml"), cfg)
    assert b is not None and b.bound == pytest.approx(5.0 / m.J * (cfg.T_s + b.rise / 2))
    assert b.aligned - b.bound == pytest.approx(5.0 / m.J * cfg.T_s)
