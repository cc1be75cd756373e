"""``pmsm-host repro`` on a reduced set, and the bound / verdict logic it relies on."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from scipy.integrate import quad

from firmware_sim.config import DriveCfg
from firmware_sim.plant.motor import MotorPars
from host.analysis.metrics import METRIC_KEYS
from host.cli.main import main
from host.report import bounds as bd
from host.report import verdicts as vd
from host.report.bounds import Bound
from host.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]
CASES = ("case2_step", "case4_load_step")
CTRLS = ("pi-paper", "ptasmsc-v2")


@pytest.fixture(scope="module")
def repro_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("repro")
    code = main(["repro", "--out", str(out), "--cases", *CASES, "--controllers", *CTRLS, "--jobs", "2",
                 "--scenarios", str(ROOT / "scenarios"), "--no-progress"])
    assert code == 0
    return out


def test_report_has_the_paper_vs_ours_rows(repro_dir: Path) -> None:
    text = (repro_dir / "report.md").read_text(encoding="utf-8")
    for row in ("| case2_step | Maximum overshoot (os%) | 19 % |",
                "| case2_step | Startup settling time (t_s) | 0.14 s |",
                "| case4_load_step | Speed drop (rad/s, text of Case 4) | 12.5 rad/s |",
                "| case4_load_step | Disturbance recovery time (t_rec) | 0.045 s |"):
        assert row in text, row
    for section in ("## 1.", "## 2.", "## 3.", "## 4.", "## 5.", "## 7. How to regenerate", "pmsm-host repro"):
        assert section in text
    assert "t_d,min" in text and "exact integral" in text


def test_report_has_a_verdict_line_per_claim(repro_dir: Path) -> None:
    text = (repro_dir / "report.md").read_text(encoding="utf-8")
    lines = [ln for ln in text.splitlines() if ln.startswith("- **")]
    statuses = (vd.REPRODUCED, vd.NOT_REPRODUCED, vd.IMPOSSIBLE, vd.NOT_TESTABLE)
    for case in CASES:
        sc = load_scenario(ROOT / "scenarios" / f"{case}.toml")
        for ctrl in CTRLS:
            col = {"pi-paper": "Conv. PI", "ptasmsc-v2": "Proposed PTASMSC"}[ctrl]
            for metric, value in sc.paper.get(ctrl, {}).items():
                hits = [ln for ln in lines if f", {col}: {vd.fmt(value, metric)}:" in ln]
                assert hits, f"no verdict for {case} {ctrl} {metric}"
                assert any(f"**{s}**" in ln for ln in hits for s in statuses)
    # the paper's 0.05 rad/s drop is below the loop-delay bound: a computed verdict
    drop = [ln for ln in lines if "Speed drop (rad/s, text of Case 4), Proposed PTASMSC" in ln]
    assert drop and vd.IMPOSSIBLE in drop[0]
    assert any("c1 reduced 7.8×" in ln and "6.67×" in ln for ln in lines)


def test_results_json_holds_every_run(repro_dir: Path) -> None:
    data = json.loads((repro_dir / "results.json").read_text(encoding="utf-8"))
    runs = data["runs"]
    base = {(r["case"], r["controller"]) for r in runs if r["variant"] == "base"}
    assert base == {(c, k) for c in CASES for k in CTRLS}
    variants = {r["variant"] for r in runs}
    assert {"base", "speed1k", "table", "speed1k_table"} <= variants
    for r in runs:
        assert set(r["metrics"]) == set(METRIC_KEYS)
        assert r["settings"]["drive"]["tick_hz"] == DriveCfg().tick_hz
        if r["variant"] == "speed1k":
            assert r["settings"]["overrides"] == {"speed_loop_divider": 10}
            assert r["settings"]["drive"]["speed_loop_divider"] == 10
        if r["variant"] == "table":
            assert r["settings"]["drive"]["gains"] == "paper-table"
            assert r["controller"] in ("ptasmsc-v1", "ptasmsc-v2")
    assert data["verdicts"] and data["bounds"]["case4_load_step"]


def test_figures_exist_and_are_pngs(repro_dir: Path) -> None:
    for name in ("fig5_case2_step.png", "fig7_case4_load_step.png"):
        p = repro_dir / name
        assert p.exists() and p.stat().st_size > 10_000
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not (repro_dir / "fig6_case3_reversal.png").exists()  # its case did not run


@pytest.mark.parametrize("argv", [["--cases", "case2_step", "no_such_case"], ["--controllers", "pid"],
                                  ["--jobs", "0"]])
def test_bad_names_give_one_error_line(argv: list[str], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["repro", "--out", str(tmp_path / "x"), "--no-progress", *argv])
    err = capsys.readouterr().err
    assert code == 1
    assert err.startswith("error: ") and err.count("\n") == 1
    assert "Traceback" not in err
    if "--cases" in argv:
        assert "no_such_case" in err and "case2_step" in err and "case6d_noise_shift" in err
    if "--controllers" in argv:
        assert "'pid'" in err and "ptasmsc-v2" in err
    assert not (tmp_path / "x" / "report.md").exists()


# ------------------------------------------------------------------------------ bounds and verdicts

def test_min_step_time_is_the_exact_integral() -> None:
    m, i_max = MotorPars(), 35.0
    exact, _ = quad(lambda w: m.J / (m.K_t * i_max - m.B * w), 0.0, 200.0)
    assert bd.min_step_time(m, i_max, 0.0, 200.0) == pytest.approx(exact, rel=1e-9)
    down, _ = quad(lambda w: m.J / (m.K_t * i_max + m.B * w), -250.0, 250.0)
    assert bd.min_step_time(m, i_max, 250.0, -250.0) == pytest.approx(down, rel=1e-9)
    assert bd.simple_step_time(m, i_max, 0.0, 200.0) > bd.min_step_time(m, i_max, 0.0, 200.0)
    assert math.isinf(bd.min_step_time(m, 0.1, 0.0, 200.0))  # 0.1 A cannot overcome friction at 200 rad/s


def test_bounds_follow_the_drive_settings() -> None:
    sc = load_scenario(ROOT / "scenarios" / "case4_load_step.toml")
    slow = {b.key: b.value for b in bd.case_bounds(sc, DriveCfg())}
    fast = {b.key: b.value for b in bd.case_bounds(sc, DriveCfg(tick_hz=40_000, current_limit_a=50.0))}
    assert fast["drop_min"] < slow["drop_min"]
    assert fast["t_min_settle"] < slow["t_min_settle"]
    assert slow["drop_min"] == pytest.approx(5.0 / 0.003 * slow["td_min"] * 1e-6)


def test_verdicts_follow_the_numbers() -> None:
    lower = [Bound("c", "drop_min", "min drop", 0.2, "rad/s", "lower", "", metric="speed_drop_rad_s")]
    assert vd.judge_number("ptasmsc-v2", "speed_drop_rad_s", 0.05, 3.0, lower)[0] == vd.IMPOSSIBLE
    assert vd.judge_number("ptasmsc-v2", "speed_drop_rad_s", 3.2, 3.0, lower)[0] == vd.REPRODUCED
    assert vd.judge_number("ptasmsc-v2", "speed_drop_rad_s", 0.6, 3.0, lower)[0] == vd.NOT_REPRODUCED
    lower[0] = Bound("c", "drop_min", "min drop", 0.01, "rad/s", "lower", "", metric="speed_drop_rad_s")
    assert vd.judge_number("ptasmsc-v2", "speed_drop_rad_s", 0.05, 3.0, lower)[0] == vd.NOT_REPRODUCED
    assert vd.judge_number("ptasmsc-v2", "phase_lag_deg", 0.5, 0.2, [], one_sided="<")[0] == vd.REPRODUCED
    assert vd.judge_number("ptasmsc-v2", "phase_lag_deg", 0.5, 0.7, [], one_sided="<")[0] == vd.NOT_REPRODUCED
    assert vd.judge_number("ptsmc", "settling_time_s", 0.06, None, [])[0] == vd.NOT_REPRODUCED


def test_ripple_from_lag() -> None:
    m = MotorPars()
    assert bd.ripple_from_lag(m, 2.0, 5.0, 0.0) == 0.0
    w = 2 * math.pi * 5.0
    assert bd.ripple_from_lag(m, 2.0, 5.0, 28.4) == pytest.approx(
        math.pi / 2 * 2.0 * math.sin(math.radians(28.4)) / abs(complex(m.B, w * m.J)))
