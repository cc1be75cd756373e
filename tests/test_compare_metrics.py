"""docker/compare_metrics.py: the container lane's comparison of two ``--json`` metric outputs.

The lane (docker/container-lane.sh) trusts this script to fail when the image's run differs from the
run outside it; these tests show that it does, and that it passes only what it should.
"""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "docker" / "compare_metrics.py"
_spec = importlib.util.spec_from_file_location("compare_metrics", SCRIPT)
assert _spec is not None and _spec.loader is not None
cm = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(cm)


def _result(**metrics: float | None) -> dict:
    return {"scenario": "case2_step", "controller": "ptasmsc-v2", "metrics": metrics}


def _write(path: Path, obj: dict, noise: str = "") -> Path:
    path.write_text(noise + json.dumps(obj) + "\n")
    return path


def test_equal_results_have_no_differences():
    a = _result(overshoot_pct=0.631, iae=1.4967, speed_drop_pct=None)
    assert cm.differences(a, json.loads(json.dumps(a)), rel=0, abs_=0) == []


def test_exact_comparison_catches_the_last_bit():
    want = _result(overshoot_pct=0.6310000000000002)
    got = _result(overshoot_pct=0.6310000000000003)
    assert cm.differences(got, want, rel=0, abs_=0) == [
        "overshoot_pct: 0.6310000000000003 vs 0.6310000000000002 (diff 1.11e-16)"]


def test_tolerance_is_relative_or_absolute_whichever_is_larger():
    want = _result(big=1000.0, small=0.0)
    assert cm.differences(_result(big=1000.9, small=5e-6), want, rel=1e-3, abs_=1e-5) == []
    diffs = cm.differences(_result(big=1001.1, small=2e-5), want, rel=1e-3, abs_=1e-5)
    assert [d.split(":")[0] for d in diffs] == ["big", "small"]


def test_null_in_one_only_is_a_difference_and_ignored_keys_are_not_compared():
    want = _result(speed_drop_pct=None, iae=1.0)
    got = _result(speed_drop_pct=3.2, iae=2.0)
    diffs = cm.differences(got, want, rel=1, abs_=1, ignore=frozenset({"iae"}))
    assert diffs == ["speed_drop_pct: 3.2 vs None (null in one only)"]


def test_other_scenario_controller_or_keys_are_differences():
    want = _result(a=1.0, b=2.0)
    got = {"scenario": "case3", "controller": "pi", "metrics": {"a": 1.0}}
    diffs = cm.differences(got, want, rel=0, abs_=0)
    assert diffs[0].startswith("scenario:") and diffs[1].startswith("controller:")
    assert "metric keys differ: ['b']" in diffs


def test_nan_equals_nan_but_not_a_number():
    want = _result(x=float("nan"))
    assert cm.differences(_result(x=float("nan")), want, rel=0, abs_=0) == []
    assert cm.differences(_result(x=1.0), want, rel=1, abs_=1) == ["x: 1.0 vs nan"]


@pytest.mark.parametrize(("got", "rc"), [(_result(a=1.0), 0), (_result(a=1.5), 1)])
def test_command_line_exit_status(tmp_path, got, rc):
    # the last line is the JSON object; progress or log lines before it are skipped
    g = _write(tmp_path / "got.json", got, noise="progress 100%\n")
    w = _write(tmp_path / "want.json", _result(a=1.0))
    proc = subprocess.run([sys.executable, str(SCRIPT), str(g), str(w), "--label", "demo"],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == rc, proc.stdout + proc.stderr
    assert ("1 metrics equal exactly" in proc.stdout) == (rc == 0)


def test_command_line_unreadable_input_is_exit_2(tmp_path):
    empty = tmp_path / "empty.json"
    empty.write_text("")
    not_metrics = tmp_path / "other.json"
    not_metrics.write_text('{"error": "no drive"}\n')
    for bad in (empty, not_metrics, tmp_path / "missing.json"):
        proc = subprocess.run([sys.executable, str(SCRIPT), str(bad), str(not_metrics)],
                              capture_output=True, text=True, timeout=60)
        assert proc.returncode == 2, (bad, proc.stdout, proc.stderr)
        assert "compare_metrics:" in proc.stderr and "Traceback" not in proc.stderr
