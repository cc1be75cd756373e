"""``pmsm-host run`` and ``pmsm-host analyze`` as a user runs them: the venv's console script, in a
subprocess. Output shape on success; on every user error one ``error:`` line, a non-zero exit status and
no traceback.
"""

from __future__ import annotations

import json
import subprocess
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from host.analysis.metrics import METRIC_KEYS

REPO = Path(__file__).resolve().parents[1]
PMSM_HOST = REPO / ".venv" / "bin" / "pmsm-host"
CASE2 = REPO / "scenarios" / "case2_step.toml"


def _host(args: list[str], cwd: Path, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([str(PMSM_HOST), *args], cwd=cwd, capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def successes(tmp_path_factory) -> dict[str, subprocess.CompletedProcess]:
    root = tmp_path_factory.mktemp("cli_ok")
    jobs = {
        "run": ["run", str(CASE2), "--controller", "ptasmsc-v2", "--out", str(root / "run"), "--json"],
        "simulate": ["simulate", str(CASE2), "--controller", "ptasmsc-v2", "--out", str(root / "sim"), "--json"],
    }
    with ThreadPoolExecutor(len(jobs)) as pool:
        futures = {k: pool.submit(_host, v, root) for k, v in jobs.items()}
        return {k: f.result() for k, f in futures.items()}


def test_run_prints_the_same_json_shape_as_simulate(successes):
    run, sim = successes["run"], successes["simulate"]
    assert run.returncode == 0, run.stderr
    assert sim.returncode == 0, sim.stderr
    assert "Traceback" not in run.stderr
    lines = run.stdout.strip().splitlines()
    assert len(lines) == 1, run.stdout  # --json: one JSON object and nothing else on stdout
    ran = json.loads(lines[0])
    simulated = json.loads(sim.stdout.strip().splitlines()[-1])
    assert list(ran) == list(simulated) == ["scenario", "controller", "metrics"]
    assert ran["scenario"] == simulated["scenario"] == "case2_step"
    assert ran["controller"] == simulated["controller"] == "ptasmsc-v2"
    assert list(ran["metrics"]) == list(simulated["metrics"]) == list(METRIC_KEYS)
    assert len(METRIC_KEYS) == 14
    for key in METRIC_KEYS:  # same metrics defined (numbers) and undefined (null) for the scenario
        assert (ran["metrics"][key] is None) == (simulated["metrics"][key] is None), key
        assert ran["metrics"][key] is None or isinstance(ran["metrics"][key], float), key
    assert ran["metrics"]["overshoot_pct"] == pytest.approx(simulated["metrics"]["overshoot_pct"], abs=0.01)


BAD_TOML_SYNTAX = 'name = "x"\nduration_s = \n'
BAD_TOML_TYPE = 'name = "x"\ndescription = "d"\nduration_s = "long"\n[[speed]]\nt_s = 0.0\ntarget_rad_s = 1.0\n'
SHORT_SCENARIO = """\
name = "short"
description = "50 ms at 50 rad/s"
duration_s = 0.05
[[speed]]
t_s = 0.0
target_rad_s = 50.0
[[windows]]
name = "all"
event = "steady"
t_start_s = 0.0
t_end_s = 0.05
metrics = ["iae"]
"""


def _error_cases(root: Path) -> dict[str, list[str]]:
    (root / "syntax.toml").write_text(BAD_TOML_SYNTAX, encoding="utf-8")
    (root / "type.toml").write_text(BAD_TOML_TYPE, encoding="utf-8")
    (root / "garbage.log").write_text("this is not a CAN log\nat all\n", encoding="utf-8")
    (root / "garbage.blf").write_bytes(bytes(range(256)) * 8)
    (root / "short.toml").write_text(SHORT_SCENARIO, encoding="utf-8")
    # a real candump line, but no meta file next to it and no --scenario
    (root / "lonely.log").write_text("(1700000000.001000) virtual0 030#0000000000000000 R\n", encoding="utf-8")
    s = str(CASE2)
    return {
        "missing-scenario": ["run", str(root / "nosuch.toml")],
        "unknown-controller": ["run", s, "--controller", "nosuch"],
        "malformed-toml": ["run", str(root / "syntax.toml")],
        "malformed-scenario": ["run", str(root / "type.toml")],
        "interface-without-channel": ["run", s, "--interface", "virtual"],
        "no-such-interface": ["run", s, "--interface", "nosuch", "--channel", "x"],
        "unsupported-log-suffix": ["run", str(root / "short.toml"), "--controller", "pi", "--log",
                                   str(root / "run.txt"),
                                   "--out", str(root / "out-txt")],
        "analyze-missing-log": ["analyze", str(root / "nosuch.log")],
        "analyze-missing-log-with-scenario": ["analyze", str(root / "nosuch.log"), "--scenario", s],
        "analyze-text-not-a-log": ["analyze", str(root / "garbage.log"), "--scenario", s],
        "analyze-binary-not-a-blf": ["analyze", str(root / "garbage.blf"), "--scenario", s],
        "analyze-without-scenario-or-meta": ["analyze", str(root / "lonely.log")],
    }


@pytest.fixture(scope="module")
def errors(tmp_path_factory) -> dict[str, tuple[list[str], subprocess.CompletedProcess, Path]]:
    root = tmp_path_factory.mktemp("cli_errors")
    cases = _error_cases(root)
    with ThreadPoolExecutor(3) as pool:
        futures = {k: pool.submit(_host, v, root) for k, v in cases.items()}
        return {k: (cases[k], f.result(), root) for k, f in futures.items()}


ERROR_CASES = ["missing-scenario", "unknown-controller", "malformed-toml", "malformed-scenario",
               "interface-without-channel", "no-such-interface", "unsupported-log-suffix", "analyze-missing-log",
               "analyze-missing-log-with-scenario", "analyze-text-not-a-log", "analyze-binary-not-a-blf",
               "analyze-without-scenario-or-meta"]


@pytest.mark.parametrize("case", ERROR_CASES)
def test_user_errors_give_one_error_line_and_no_traceback(errors, case):
    args, proc, _ = errors[case]
    assert proc.returncode != 0, f"{args}: exit status 0"
    assert "Traceback" not in proc.stderr, proc.stderr
    err_lines = [line for line in proc.stderr.splitlines() if "error:" in line]
    assert len(err_lines) == 1, proc.stderr
    if case == "unknown-controller":  # argparse: usage, then "pmsm-host run: error: ...", status 2
        assert proc.returncode == 2 and "invalid choice: 'nosuch'" in err_lines[0]
    elif case == "interface-without-channel":  # a usage error: status 2, as argparse gives
        assert proc.returncode == 2 and "pmsm-host run: error:" in err_lines[0]
    else:
        assert proc.returncode == 1
        assert proc.stderr.strip() == err_lines[0] and err_lines[0].startswith("error: "), proc.stderr
    assert proc.stdout.strip() == ""


@pytest.mark.parametrize(("case", "words"), [
    ("missing-scenario", ["nosuch.toml"]),
    ("malformed-toml", ["syntax.toml", "TOML"]),
    ("malformed-scenario", ["type.toml", "duration_s"]),
    ("interface-without-channel", ["--channel"]),
    ("no-such-interface", ["nosuch"]),
    ("analyze-missing-log", ["nosuch.log", "no such"]),
    ("analyze-missing-log-with-scenario", ["nosuch.log", "no such"]),
    ("analyze-text-not-a-log", ["garbage.log"]),
    ("analyze-binary-not-a-blf", ["garbage.blf"]),
    ("analyze-without-scenario-or-meta", ["--scenario"]),
])
def test_error_lines_name_what_is_wrong(errors, case, words):
    _, proc, _ = errors[case]
    for word in words:
        assert word.lower() in proc.stderr.lower(), f"{case}: {word!r} not in {proc.stderr!r}"


def test_an_unsupported_log_suffix_is_refused_before_the_run(errors):
    """--log takes .log, .asc or .blf: a .txt log must be refused up front, not after the whole run."""
    _, proc, root = errors["unsupported-log-suffix"]
    assert proc.returncode == 1
    assert not (root / "run.txt").exists(), "the run went ahead and wrote a log that analyze cannot read"


@pytest.mark.flaky(reruns=2)  # wall-clock real time or UDP on a shared machine: see pyproject.toml
def test_pmsm_drive_with_duration_stops_at_once_on_sigint_and_sigterm(tmp_path):
    """--duration is an upper bound: SIGINT/SIGTERM must still end the drive process promptly."""
    import signal
    import time
    import uuid

    procs = {}
    for sig in (signal.SIGINT, signal.SIGTERM):
        procs[sig] = subprocess.Popen(
            [str(REPO / ".venv" / "bin" / "pmsm-drive"), "--interface", "virtual", "--channel",
             f"drive-{uuid.uuid4().hex}", "--pacing", "lockstep", "--duration", "30"],
            cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        for proc in procs.values():
            assert "pmsm-drive: node 1" in proc.stderr.readline()
        for sig, proc in procs.items():
            proc.send_signal(sig)
        started = time.monotonic()
        for sig, proc in procs.items():
            try:
                rc = proc.wait(timeout=max(0.5, 5.0 - (time.monotonic() - started)))
            except subprocess.TimeoutExpired:
                pytest.fail(f"pmsm-drive --duration 30 still running 5 s after {sig.name}")
            assert rc == 0, proc.stderr.read()
    finally:
        for proc in procs.values():
            if proc.poll() is None:
                proc.kill()
            proc.communicate()
