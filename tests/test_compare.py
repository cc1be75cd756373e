"""``pmsm-host compare``: two lockstep runs of one scenario are identical; with one changed gain the first
differing frame is named, decoded, in words; signal-by-signal comparison with tolerances; exit 0/1/2."""

from __future__ import annotations

import json
import subprocess
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from host.cli.main import main
from host.inspect.compare import CompareOptions, compare_logs

REPO = Path(__file__).resolve().parents[1]
PYTHON = REPO / ".venv" / "bin" / "python"
CASE2 = REPO / "scenarios" / "case2_step.toml"

# `pmsm-host run` as it is: lockstep logs no longer depend on wall time (the embedded drive has no
# wall-clock idle heartbeat; tests/test_lockstep_determinism.py covers a threaded lockstep node), so two
# runs of one scenario are the same frames.
_RUN = ("import sys\n"
        "from host.cli.main import main\n"
        "sys.exit(main(sys.argv[1:]))\n")


def _host(args: list[str], cwd: Path, timeout: float = 180) -> subprocess.CompletedProcess:
    return subprocess.run([str(PYTHON), "-c", _RUN, *args], cwd=cwd, capture_output=True, text=True,
                          timeout=timeout)


@pytest.fixture(scope="module")
def logs(tmp_path_factory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("compare_runs")
    settings = {"a": [], "b": [], "gain": ["--set", "speed_bandwidth_rad_s=150"]}
    jobs = {k: ["run", str(CASE2), "--controller", "ptasmsc-v2", "--out", str(root / k),
                "--log", str(root / k / "run.log"), *extra] for k, extra in settings.items()}
    with ThreadPoolExecutor(2) as pool:
        done = {k: pool.submit(_host, v, root) for k, v in jobs.items()}
        for k, f in done.items():
            proc = f.result()
            assert proc.returncode == 0, (k, proc.stderr)
    return {k: root / k / "run.log" for k in jobs}


def _first_differing_line(a: Path, b: Path, skip_ids: tuple[str, ...] = ("034",)) -> int:
    """Independently: the first line whose frame (time since start, id, data) differs, McuStatus data aside."""
    la, lb = a.read_text().splitlines(), b.read_text().splitlines()
    t0a, t0b = float(la[0].split()[0][1:-1]), float(lb[0].split()[0][1:-1])
    for n, (x, y) in enumerate(zip(la, lb, strict=False), start=1):
        ta, _, fa, *_ = x.split()
        tb, _, fb, *_ = y.split()
        same_time = round((float(ta[1:-1]) - t0a) * 1e6) == round((float(tb[1:-1]) - t0b) * 1e6)
        ida, da = fa.split("#", 1)
        idb, db = fb.split("#", 1)
        if not same_time or ida != idb or (da != db and ida[-3:] not in skip_ids):
            return n
    raise AssertionError("no difference")


def test_two_lockstep_runs_are_identical(logs, capsys):
    assert main(["compare", str(logs["a"]), str(logs["b"])]) == 0
    out = capsys.readouterr().out
    assert "(frames): identical:" in out
    frames = len(logs["a"].read_text().splitlines())
    assert f"{frames} frames" in out


def test_wall_clock_content_is_the_only_difference_of_identical_runs(logs):
    # McuStatus reports the host machine's tick execution times: compared too, they differ
    result = compare_logs(logs["a"], logs["b"], CompareOptions(ignore=()))
    assert not result.equal
    assert result.first_difference["message"] == "McuStatus@1"


def test_a_changed_gain_names_the_first_differing_frame(logs, capsys):
    assert main(["compare", str(logs["a"]), str(logs["gain"]), "--json"]) == 1
    result = json.loads(capsys.readouterr().out)
    assert result["mode"] == "frames" and result["equal"] is False
    first = result["first_difference"]
    assert first["frame"] == _first_differing_line(logs["a"], logs["gain"])
    assert first["kind"] == "signals"
    name = first["message"].split("@")[0]
    assert name in {"TelemetrySpeed", "TelemetryCurrent", "TelemetryVoltage", "BenchStatus"}
    assert first["signals"] and all(d["a"] != d["b"] for d in first["signals"])
    assert f"frame {first['frame']}: {first['message']}" in result["summary"]
    assert " in A, " in result["summary"] and " in B" in result["summary"]
    # with a tolerance larger than every change the contents agree; what can be left is timing (a quick
    # stop that takes longer with the other gain parts the frame sequences in the bring-down)
    loose = compare_logs(logs["a"], logs["gain"], CompareOptions(tolerances={"*": 1e6}))
    if not loose.equal:
        assert loose.first_difference["kind"] in ("sequence", "length"), loose.summary
        assert loose.first_difference["frame"] > first["frame"]


def test_signal_by_signal_with_tolerances(logs, capsys):
    args = ["compare", str(logs["a"]), str(logs["gain"]), "--mode", "signals", "--signals", "TelemetrySpeed.Speed"]
    assert main(args) == 1
    out = capsys.readouterr().out
    assert "TelemetrySpeed@1.Speed differs first at t = " in out and "rad/s in A" in out
    result = compare_logs(logs["a"], logs["gain"], CompareOptions(signals=("Speed",), mode="signals"))
    largest = result.first_difference["max_difference"]
    assert largest > 0
    assert main([*args, "--tol", f"Speed={largest * 1.01}"]) == 0
    assert "equal within tolerance: 1 signals" in capsys.readouterr().out
    assert main([*args, "--tol", f"TelemetrySpeed.Speed={largest * 0.5}"]) == 1
    capsys.readouterr()


def test_shifted_log_is_compared_by_signals(logs, tmp_path, capsys):
    # drop the frames at the first time stamp (the session's bring-up and E2E priming frames) and 5 more:
    # the time origin moves, no longer lockstep-aligned, so auto picks signals
    lines = logs["a"].read_text().splitlines()
    first = next(i for i, ln in enumerate(lines) if ln.split()[0] != lines[0].split()[0])
    shifted = tmp_path / "shifted.log"
    shifted.write_text("\n".join(lines[first + 5:]) + "\n")
    result = compare_logs(logs["a"], shifted, CompareOptions(signals=("Heartbeat.State",)))
    assert result.mode == "signals"
    assert main(["compare", str(logs["a"]), str(shifted), "--mode", "frames"]) == 1
    assert "frame 1: A has" in capsys.readouterr().out


def test_an_extra_frame_is_named(logs, tmp_path, capsys):
    # what a wall-clock heartbeat does to a lockstep log: one more frame in the first slice
    lines = logs["a"].read_text().splitlines()
    k = next(i for i, ln in enumerate(lines) if ln.split()[0] != lines[0].split()[0])  # first frame of slice 1
    stamp = lines[k].split()[0]
    extra = tmp_path / "extra.log"
    extra.write_text("\n".join([*lines[:k], f"{stamp} virtual0 021#0100140000000000 R", *lines[k:]]) + "\n")
    assert main(["compare", str(logs["a"]), str(extra)]) == 1
    out = capsys.readouterr().out
    same = k  # the drive's own first frame of the slice may be that very heartbeat: then the next one differs
    while lines[same].split()[2] == "021#0100140000000000":
        same += 1
    assert f"(frames): frame {same + 1}: A has " in out and "B has Heartbeat@1 (0x021) at t = 0.001000 s" in out


def test_truncated_run_names_the_end(logs, tmp_path, capsys):
    lines = logs["a"].read_text().splitlines()
    short = tmp_path / "short.log"
    short.write_text("\n".join(lines[:1000]) + "\n")
    assert main(["compare", str(logs["a"]), str(short)]) == 1
    assert "B ends after 1000 frames; A goes on with frame 1001" in capsys.readouterr().out


def test_bad_input(logs, tmp_path, capsys):
    empty = tmp_path / "empty.log"
    empty.write_text("")
    garbage = tmp_path / "garbage.log"
    garbage.write_text("not a log\n")
    for args in (["compare", str(logs["a"]), str(empty)], ["compare", str(garbage), str(logs["a"])],
                 ["compare", str(logs["a"]), str(tmp_path / "nosuch.log")],
                 ["compare", str(logs["a"]), str(logs["b"]), "--signals", "NoSuchSignal"],
                 ["compare", str(logs["a"]), str(logs["b"]), "--tol", "NoSuch=1"]):
        assert main(args) == 1, args
        err = capsys.readouterr().err
        assert err.startswith("error: ") and err.count("\n") == 1, err
    for args in (["--tol", "-1"], ["--tol", "x=abc"], ["--mode", "bytes"], ["--no-dbc", "--signals", "Speed"]):
        with pytest.raises(SystemExit) as exc:
            main(["compare", str(logs["a"]), str(logs["b"]), *args])
        assert exc.value.code == 2, args
    capsys.readouterr()
