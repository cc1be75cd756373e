"""pmsm-host sweep: input parsing and errors, rows per run, faults recorded, reproducibility, Case 6(4)."""

from __future__ import annotations

import json
import math
import textwrap
from pathlib import Path

import pytest

from host.analysis.metrics import METRIC_KEYS
from host.cli.main import main
from host.errors import HostError
from host.scenario import load_scenario
from host.simulate import simulate
from host.sweep import run_sweep
from host.sweep.results import read_rows
from host.sweep.space import KEYS, Space, parse_grid, parse_vary

ROOT = Path(__file__).resolve().parents[1]

SHORT = """
name = "short_step"
description = "100 rad/s step, 2 N·m load step at 40 ms (sweep tests)"
duration_s = 0.06
[[speed]]
t_s = 0.0
target_rad_s = 100.0
[[load.steps]]
t_s = 0.04
torque_nm = 2.0
[[windows]]
name = "startup"
event = "speed_step"
event_t_s = 0.0
t_start_s = 0.0
t_end_s = 0.04
metrics = ["overshoot_pct", "rise_time_s", "iq_peak_a"]
[[windows]]
name = "load"
event = "load_step"
event_t_s = 0.04
t_start_s = 0.04
t_end_s = 0.06
metrics = ["speed_drop_rad_s", "iae"]
"""


@pytest.fixture
def short(tmp_path: Path) -> Path:
    path = tmp_path / "short_step.toml"
    path.write_text(textwrap.dedent(SHORT), encoding="utf-8")
    return path


def _usage_error(capsys: pytest.CaptureFixture[str], *argv: str) -> str:
    with pytest.raises(SystemExit) as info:
        main(["sweep", *argv])
    assert info.value.code == 2
    return capsys.readouterr().err


@pytest.mark.parametrize(("option", "needles"), [
    ("--vary=Q=uniform:0:1", ["'Q'", "R_s", "speed_loop_divider"]),
    ("--vary=J=gauss:1:0.1", ["'gauss'", "J", "uniform:a:b", "lognormal", "choice:v1,v2"]),
    ("--vary=J=uniform:1", ["J", "uniform:a:b"]),
    ("--vary=J=uniform:2:1", ["J", "a <= b"]),
    ("--vary=J=uniform:0:1", ["J", "> 0"]),
    ("--vary=J=normal:1:-1", ["J", "sigma"]),
    ("--vary=J=normal:1:x", ["J", "'x' is not a number"]),
    ("--vary=J", ["KEY=VALUE"]),
    ("--vary=adc_bits=uniform:8:12", ["adc_bits", "choice"]),
    ("--grid=J=1,,2", ["J", "v1,v2"]),
    ("--grid=J=1,nan", ["J", "finite"]),
    ("--grid=encoder_counts=100.5", ["encoder_counts", "whole number"]),
    ("--grid=speed_loop_divider=0", ["speed_loop_divider", ">= 1"]),
    ("--grid=foo=1,2", ["'foo'", "allowed keys", "current_limit_a"]),
    ("--runs=0", ["--runs"]),
    ("--spec=foo<=1", ["--spec", "overshoot_pct"]),
    ("--jobs=0", ["--jobs", ">= 1"]),
    ("--jobs=4097", ["--jobs 4097", "lanes here", "one per core"]),
])
def test_bad_input_is_a_usage_error_naming_the_key(capsys, short, option, needles):
    err = _usage_error(capsys, str(short), option, "--no-progress", "--no-figures", "--out", "/nonexistent/x")
    for needle in needles:
        assert needle in err, (needle, err)
    assert "Traceback" not in err


def test_key_given_twice_is_an_error():
    with pytest.raises(HostError, match="J is given more than once"):
        Space.from_options(["J=uniform:0.5:1.5"], ["J=1,2"], 1, 0)


def test_key_the_scenario_cannot_vary(capsys, short):
    # short_step has load steps but no sinusoidal load: the key is refused before any run
    assert main(["sweep", str(short), "--grid", "sine_amplitude_nm=1", "--no-progress", "--out", "/tmp/x"]) == 1
    assert "sine_amplitude_nm" in capsys.readouterr().err


def test_parsers_and_draws_are_per_run():
    assert parse_vary("J=uniform:0.5:1.5")[1].params == (0.5, 1.5)
    assert parse_grid("encoder_counts=0,1024") == ("encoder_counts", (0, 1024))
    space = Space.from_options(["J=uniform:0.5:1.5", "adc_bits=choice:10,12"], ["R_s=0.5,2"], 3, 7)
    assert space.n_runs == 6
    rows = [space.inputs(k) for k in range(6)]
    assert [r["R_s"] for r in rows] == [0.5, 0.5, 0.5, 2.0, 2.0, 2.0]
    assert all(0.5 <= r["J"] <= 1.5 and r["adc_bits"] in (10, 12) for r in rows)
    assert len({r["J"] for r in rows}) == 6 and len({r["noise_seed"] for r in rows}) == 6
    assert space.inputs(4) == rows[4]  # a run's draws depend on (seed, k) only
    assert Space.from_options(["J=uniform:0.5:1.5"], [], 3, 8).inputs(0)["J"] != rows[0]["J"]
    assert set(KEYS) >= {"R_s", "L", "psi_f", "J", "B", "load_scale", "speed_noise_std", "encoder_counts",
                         "adc_bits", "current_limit_a", "speed_loop_divider"}


def test_sweep_rows_faults_and_invalid_draws_are_recorded(short, tmp_path):
    # current limit 80 A drives i_q past the 60 A over-current trip: that run faults, the sweep goes on;
    # J ~ normal(1, 2) draws some J <= 0: those runs are recorded as invalid with the reason
    space = Space.from_options(["J=normal:1:2"], ["current_limit_a=35,80"], 4, 3)
    res = run_sweep(short, ["ptsmc", "pi"], space, tmp_path / "sw", progress=False, figures=False)
    rows = read_rows(tmp_path / "sw" / "rows.csv")
    assert len(rows) == 16 == len(res.rows)
    assert [r["run"] for r in rows] == list(range(16))
    statuses = {r["status"] for r in rows}
    faults = [r for r in rows if r["status"] == "fault"]
    assert faults and all(r["fault"] == "OverCurrent" and r["current_limit_a"] == 80 for r in faults)
    invalid = [r for r in rows if r["status"] == "invalid"]
    assert invalid and all(r["J"] <= 0 and "J must be > 0" in r["error"] for r in invalid)
    assert "ok" in statuses
    ok = [r for r in rows if r["status"] == "ok"]
    assert all(r["overshoot_pct"] is not None and r["iae"] is not None for r in ok)
    assert all(r["phase_lag_deg"] is None for r in rows)  # the scenario does not ask for it
    summary = json.loads((tmp_path / "sw" / "summary.json").read_text())
    for c in ("ptsmc", "pi"):
        entry = summary["controllers"][c]
        assert entry["runs"] == 8
        assert entry["status"]["fault"] + entry["status"]["invalid"] + entry["status"]["ok"] == 8
        assert math.isclose(entry["failure_rate"], 1 - entry["pass_rate"])
        iae = entry["metrics"]["iae"]
        assert iae["p5"] <= iae["p50"] <= iae["p95"] <= iae["worst"]["value"]
        assert set(iae["worst"]["inputs"]) == {"current_limit_a", "J"}
    report = (tmp_path / "sw" / "report.md").read_text()
    assert "which controller meets the spec" in report.lower() and "| ptsmc |" in report


def test_rows_reproduced_by_simulate_from_sweep(short, tmp_path, capsys):
    out = tmp_path / "sw"
    assert main(["sweep", str(short), "--controller", "ptasmsc-v2", "--controller", "pi-paper", "--runs", "2",
                 "--seed", "5", "--vary", "J=uniform:0.5:1.5", "--vary", "R_s=lognormal:0:0.3",
                 "--vary", "speed_noise_std=uniform:0:1", "--grid", "encoder_counts=0,4096",
                 "--out", str(out), "--no-progress"]) == 0
    rows = read_rows(out / "rows.csv")
    assert len(rows) == 8 and (out / "figures" / "pass_fail_map.png").exists()
    assert (out / "figures" / "ecdf_iae.png").exists() and (out / "figures" / "iae_vs_J.png").exists()
    capsys.readouterr()
    for k in (3, 6):
        assert main(["simulate", str(short), "--from-sweep", str(out), "--run", str(k), "--json",
                     "--out", str(tmp_path / f"r{k}")]) == 0
        payload = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
        assert payload["controller"] == rows[k]["controller"]
        for key in METRIC_KEYS:
            assert payload["metrics"][key] == rows[k][key], key  # bit for bit
        assert (tmp_path / f"r{k}" / "timeseries.npz").exists() and (tmp_path / f"r{k}" / "speed_iq.png").exists()


def test_from_sweep_usage_errors(short, tmp_path, capsys):
    with pytest.raises(SystemExit) as info:
        main(["simulate", str(short), "--run", "1"])
    assert info.value.code == 2 and "--from-sweep DIR and --run K" in capsys.readouterr().err
    assert main(["simulate", str(short), "--from-sweep", str(tmp_path), "--run", "0"]) == 1
    assert "not a sweep output folder" in capsys.readouterr().err


def test_case6d_point_of_the_sweep_is_the_case6d_scenario(tmp_path):
    path = ROOT / "scenarios" / "case6d_noise_shift.toml"
    sc = load_scenario(path)
    space = Space.from_options([], ["R_s=1,2", "J=1", f"noise_seed={sc.noise.seed}"], 1, 0)
    res = run_sweep(path, ["ptasmsc-v2"], space, tmp_path / "sw", progress=False, figures=False)
    nominal = next(r for r in res.rows if r["R_s"] == 1.0)
    shifted = next(r for r in res.rows if r["R_s"] == 2.0)
    ref = simulate(sc, "ptasmsc-v2").metrics
    for key in METRIC_KEYS:
        assert nominal[key] == ref[key], key
    assert shifted["tracking_std_rad_s"] != ref["tracking_std_rad_s"]


def test_batch_of_one_is_simulate_bit_for_bit():
    from host.sweep.batch import simulate_batch
    from host.sweep.run import apply_inputs

    sc0 = load_scenario(ROOT / "scenarios" / "case6d_noise_shift.toml")
    sc, overrides = apply_inputs(sc0, {"J": 0.7, "R_s": 1.3, "encoder_counts": 4096, "noise_seed": 9,
                                       "current_noise_std": 0.05})
    for controller in ("ptasmsc-v2", "pi-dob"):
        ref = simulate(sc, controller, overrides)
        (one,) = simulate_batch([(sc, controller, overrides)])
        assert one.fault == 0 and not one.diverged
        assert dict(one.metrics) == dict(ref.metrics)
    # and inside a batch of several different drives, each is still its own simulate()
    others = [apply_inputs(sc0, {"J": j, "noise_seed": 3}) for j in (0.5, 1.5)]
    batch = simulate_batch([(s, "ptsmc", o) for s, o in [others[0], (sc, overrides), others[1]]])
    assert dict(batch[1].metrics) == dict(simulate(sc, "ptsmc", overrides).metrics)
    assert dict(batch[2].metrics) == dict(simulate(others[1][0], "ptsmc", others[1][1]).metrics)


def test_rows_do_not_depend_on_threads_or_batch_size(short, tmp_path):
    space = Space.from_options(["J=uniform:0.5:1.5", "speed_noise_std=uniform:0:2"], ["R_s=0.5,2"], 3, 11)
    a = run_sweep(short, ["ptsmc", "pi-dob"], space, tmp_path / "a", jobs=1, batch_size=1, progress=False,
                  figures=False)
    b = run_sweep(short, ["ptsmc", "pi-dob"], space, tmp_path / "b", jobs=2, batch_size=5, progress=False,
                  figures=False)
    assert a.rows == b.rows
    assert (tmp_path / "a" / "rows.csv").read_bytes() == (tmp_path / "b" / "rows.csv").read_bytes()


def test_a_diverging_run_is_recorded_and_the_sweep_goes_on(short, tmp_path, monkeypatch):
    # the plant's own divergence check (tick.py: ticks done < n) is tested with the drive; here the
    # batch reports run 1's drive as diverged, and the sweep records it and finishes every other run
    import host.sweep.batch as batch

    real = batch.run_drives
    calls = []

    def diverging(records, tables, which, a, b, log, in_parallel=True):
        real(records, tables, which, a, b, log, in_parallel)
        calls.append(len(log.done))
        if len(calls) == 1 and len(log.done) > 1:
            log.done[1] = 3

    monkeypatch.setattr(batch, "run_drives", diverging)
    space = Space.from_options(["J=uniform:0.5:1.5"], [], 4, 1)
    res = run_sweep(short, ["ptsmc"], space, tmp_path / "sw", batch_size=4, progress=False, figures=False)
    assert [r["status"] for r in res.rows] == ["ok", "diverged", "ok", "ok"]
    assert res.rows[1]["fault"] == "PlantDiverged" and res.rows[1]["iae"] is None
    assert res.summary["ptsmc"]["status"]["diverged"] == 1 and res.summary["ptsmc"]["pass_rate"] <= 0.75


def test_dask_local_cluster_gives_the_in_process_rows(short, tmp_path):
    distributed = pytest.importorskip("dask.distributed")
    space = Space.from_options(["J=uniform:0.5:1.5", "R_s=uniform:0.5:2"], [], 5, 2)
    local = run_sweep(short, ["ptsmc", "ptasmsc-v2"], space, tmp_path / "local", batch_size=4, progress=False,
                      figures=False)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                                  silence_logs=50) as cluster:
        remote = run_sweep(short, ["ptsmc", "ptasmsc-v2"], space, tmp_path / "dask", batch_size=3,
                           scheduler=cluster.scheduler_address, progress=False, figures=False)
    assert remote.rows == local.rows
    assert (tmp_path / "local" / "rows.csv").read_bytes() == (tmp_path / "dask" / "rows.csv").read_bytes()


def test_sweep_without_scheduler_does_not_import_dask(short, tmp_path):
    import subprocess
    import sys

    code = ("import sys; from host.cli.main import main; "
            f"rc = main(['sweep', {str(short)!r}, '--controller', 'pi', '--runs', '2', '--no-progress', "
            f"'--no-figures', '--out', {str(tmp_path / 'sw')!r}]); "
            "assert rc == 0; assert 'dask' not in sys.modules and 'distributed' not in sys.modules, 'dask imported'")
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT)


def test_rows_csv_is_in_run_order_whatever_order_rows_arrive_in(tmp_path):
    from host.sweep.results import RowWriter, columns

    cols = columns(("J",))
    texts = []
    for name, arrival in (("in-order", [0, 1, 2, 3]), ("out-of-order", [2, 3, 0, 1])):
        out = tmp_path / name
        out.mkdir()
        writer = RowWriter(out, cols)
        for pair in (arrival[:2], arrival[2:]):
            writer.add([{"run": k, "controller": "pi", "plant": k, "J": 0.5 + k / 10, "noise_seed": 7 * k,
                         "status": "ok", "fault": "", "error": ""} for k in pair])
            assert (out / "rows.partial.csv").exists() and not (out / "rows.csv").exists()
        rows = writer.finish()
        assert [r["run"] for r in rows] == [0, 1, 2, 3]
        assert not (out / "rows.partial.csv").exists()
        back = read_rows(out / "rows.csv")
        assert [r["run"] for r in back] == [0, 1, 2, 3] and [r["J"] for r in back] == [0.5, 0.6, 0.7, 0.8]
        assert back[3]["noise_seed"] == 21 and back[0]["iae"] is None
        texts.append((out / "rows.csv").read_bytes())
    assert texts[0] == texts[1]  # the renamed partial file is the file a rewrite in order gives


def test_lanes_are_at_most_the_usable_cores(monkeypatch):
    import os

    from host.report import runner
    from host.sweep import engine

    assert 1 <= runner.usable_cores() <= (os.cpu_count() or 1)
    monkeypatch.setattr(runner, "usable_cores", lambda: 2)
    engine.check_jobs(1)
    engine.check_jobs(2)
    with pytest.raises(HostError, match="--jobs 3: at most 2 lanes here"):
        engine.check_jobs(3)
    with pytest.raises(HostError, match="--jobs must be >= 1, got 0"):
        engine.run_local(None, lambda rows: None, jobs=0)  # checked before anything runs
