"""The sweep's batch path: Drive.copy/record, the shared shift segments, the batch kernel's reduced log,
shared input tables, and the two-batch pipeline of run_local."""

from __future__ import annotations

import threading
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from firmware_sim.drive import Drive, PlantShift
from firmware_sim.errors import ConfigError
from firmware_sim.mcu.batch import CHUNK_TICKS, BatchLog, run_drives
from firmware_sim.mcu.layout import LOG_COLUMNS
from host.analysis.evaluate import evaluate, signals_needed
from host.scenario import ParamShift, load_scenario
from host.simulate import CHUNK_S, segments, simulate

ROOT = Path(__file__).resolve().parents[1]


def _drive() -> Drive:
    d = Drive(controller="ptasmsc-v2")
    d.enable()
    return d


def test_copy_is_independent_and_equal():
    d = _drive()
    twin = d.copy()
    assert twin.record is not d.record and twin.record.dtype == d.record.dtype
    a = d.run(500, 150.0, log=True)
    assert twin.ticks == 0  # the copy did not move
    b = twin.run(500, 150.0, log=True)
    assert np.array_equal(a, b)  # same configuration and state: the same ticks bit for bit
    twin.set_plant_shift(PlantShift(J=2.0))
    assert d.plant_params[0]["J"] != twin.plant_params[0]["J"]


def test_copy_into_a_batch_array_lives_there():
    d = _drive()
    arr = np.zeros(3, d.record.dtype)
    c = d.copy(arr[1:2])
    c.run(10, 50.0)
    assert list(arr["fs"]["ticks"]) == [0, 10, 0] and c.ticks == 10
    c.set_plant_shift(PlantShift(R_s=2.0))
    assert arr["pp"]["R_s"][1] == 2.0 * d.motor.R_s
    with pytest.raises(ConfigError, match="one-element record array"):
        d.copy(arr[0:2])
    other = Drive(controller="pi", cfg=replace(d.cfg, precision="float64"))
    with pytest.raises(ConfigError, match="one-element record array"):
        other.copy(arr[0:1])


def test_segments_cut_at_shifts_and_chunks():
    sc = load_scenario(ROOT / "scenarios" / "case6d_noise_shift.toml")
    shifts = (ParamShift(t_s=0.0, J=1.5), ParamShift(t_s=0.25, R_s=2.0), ParamShift(t_s=0.25, R_s=3.0),
              ParamShift(t_s=9.0, J=0.5))
    sc = replace(sc, param_shifts=shifts)
    segs = segments(sc, 10_000, 5000)
    assert [(a, b) for a, b, _ in segs] == [(0, 2500), (2500, 5000)]
    assert segs[0][2] == PlantShift(J=1.5)
    assert segs[1][2] == PlantShift(R_s=3.0)  # of two shifts on one tick the later in the list wins
    chunked = segments(sc, 10_000, 5000, chunk_ticks=2000)
    assert [(a, b) for a, b, _ in chunked] == [(0, 2000), (2000, 2500), (2500, 4000), (4000, 5000)]
    assert [s for _, _, s in chunked] == [PlantShift(J=1.5), None, PlantShift(R_s=3.0), None]
    assert segments(replace(sc, param_shifts=()), 10_000, 100) == [(0, 100, None)]
    assert CHUNK_S == 1.0


@pytest.mark.parametrize("in_parallel", [True, False], ids=["numba-threads", "calling-thread"])
def test_batch_log_keeps_only_the_asked_samples_bit_for_bit(in_parallel):
    d = _drive()
    n = 3 * CHUNK_TICKS + 17  # several chunks of the kernel and a partial one
    ref = d.copy().run(n, 120.0, 0.0, 0.5, log=True)
    records = np.zeros(2, d.record.dtype)
    drives = [d.copy(records[i:i + 1]) for i in range(2)]
    drives[1].set_plant_shift(PlantShift(J=1.4))
    tables = np.zeros((2, n, 3))
    tables[0, :, 0], tables[0, :, 2] = 120.0, 0.5
    tables[1, :, 0] = 80.0
    keep = np.zeros(n, dtype=bool)
    keep[100:400] = keep[n - 5:] = True
    log = BatchLog(2, n, ("t", "omega", "i_q"), keep)
    run_drives(records, tables, np.array([0, 1]), 0, 300, log, in_parallel)  # in two calls, as between shifts
    run_drives(records, tables, np.array([0, 1]), 300, n, log, in_parallel)
    assert log.values.shape == (2, 3, 305) and list(log.done) == [n, n]
    got = log.series(0)
    for name in ("t", "omega", "i_q"):
        assert np.array_equal(got[name], ref[keep, LOG_COLUMNS.index(name)]), name
    other = Drive(controller="ptasmsc-v2")
    other.enable()
    other.set_plant_shift(PlantShift(J=1.4))
    assert np.array_equal(log.series(1)["omega"], other.run(n, 80.0, log=True)[keep, LOG_COLUMNS.index("omega")])
    assert drives[0].ticks == n  # the drives' own read-outs see the batch's records


def test_a_diverged_drive_is_skipped_in_later_ranges():
    d = _drive()
    records = np.zeros(2, d.record.dtype)
    [d.copy(records[i:i + 1]) for i in range(2)]
    tables = np.zeros((1, 100, 3))
    log = BatchLog(2, 100, ("t",), np.ones(100, dtype=bool))
    log.done[1] = -1  # e.g. not set up
    run_drives(records, tables, np.zeros(2, dtype=np.int64), 0, 50, log)
    run_drives(records, tables, np.zeros(2, dtype=np.int64), 50, 100, log)
    assert list(log.done) == [100, -1] and records["fs"]["ticks"][1] == 0


def test_batch_keeps_only_what_evaluate_reads():
    from host.sweep.batch import Batch

    sc = load_scenario(ROOT / "scenarios" / "case2_step.toml")
    sc = replace(sc, windows=(sc.windows[1],), duration_s=0.5)  # steady window 0.4-0.6 only
    batch = Batch([(sc, "ptsmc", {}), (sc, "pi", {})])
    (log,) = batch._logs.values()
    assert log.columns == ("t", *signals_needed(sc)) == ("t", "i_q", "omega", "omega_ref")
    assert log.values.shape[:2] == (2, 4) and 1000 <= log.values.shape[2] <= 1003  # 0.4-0.5 s of 5000 ticks
    (tables,) = [g.tables for g in batch._groups]
    assert len(tables) == 1  # both runs share the scenario's input table
    res = batch.run().results()
    for r, controller in zip(res, ("ptsmc", "pi"), strict=True):
        assert dict(r.metrics) == dict(simulate(sc, controller).metrics)


def test_signals_needed_are_enough_for_evaluate():
    sc = load_scenario(ROOT / "scenarios" / "case6b_sine_load.toml")
    assert "T_L" in signals_needed(sc) and "T_L" not in signals_needed(sc, with_load=False)
    res = simulate(sc, "ptasmsc-v2")
    only = {k: res.series[k] for k in ("t", *signals_needed(sc))}
    assert evaluate(sc, only) == dict(res.metrics)


@pytest.mark.parametrize("jobs", [1, 2])
def test_run_local_runs_batches_on_its_lanes_and_keeps_batch_order(monkeypatch, tmp_path, jobs):
    import host.sweep.batch as batch
    from host.sweep.engine import run_local
    from host.sweep.run import SweepSpec, run_rows
    from host.sweep.space import Space

    threads: list[tuple[str, bool]] = []
    real = batch.run_drives

    def spy(*args):
        threads.append((threading.current_thread().name, args[-1]))
        real(*args)

    monkeypatch.setattr(batch, "run_drives", spy)
    spec = SweepSpec(str(ROOT / "scenarios" / "case2_step.toml"), ("ptsmc",),
                     Space.from_options(["J=uniform:0.5:1.5"], [], 5, 4))
    got: list[list[int]] = []
    rows: list[dict] = []
    run_local(spec, lambda b: (got.append([r["run"] for r in b]), rows.extend(b)), jobs=jobs, batch_size=2)
    assert got == [[0, 1], [2, 3], [4]]
    # every batch on a lane of its own, each lane running its drives alone (not over numba's threads)
    assert len(threads) == 3 and all(name.startswith("sweep-kernel") and not par for name, par in threads)
    assert rows == run_rows(spec, range(5))  # one batch of all five on numba's threads: the same rows


def test_mixed_batch_each_run_is_its_own_simulate_and_bad_settings_are_errors():
    from host.sweep.batch import simulate_batch

    case2 = load_scenario(ROOT / "scenarios" / "case2_step.toml")
    case4 = load_scenario(ROOT / "scenarios" / "case4_load_step.toml")
    case2 = replace(case2, duration_s=0.2, windows=(replace(case2.windows[0], t_end_s=0.2),))
    items = [(case2, "ptsmc", {}), (case4, "pi", {"encoder_counts": 4096}), (case2, "ptsmc", {"adc_bits": -1}),
             (case2, "pi", {}), (case2, "ptsmc", {"adc_bits": -1})]
    res = simulate_batch(items)
    for k in (0, 1, 3):
        sc, controller, overrides = items[k]
        assert dict(res[k].metrics) == dict(simulate(sc, controller, overrides).metrics), k
    for k in (2, 4):  # the same bad setting twice: the cached error is reported for both
        assert res[k].metrics is None and "adc_bits" in res[k].error and not res[k].diverged


def test_setup_cache_reuses_templates_across_batches_and_stays_bounded():
    from host.sweep.batch import Batch, SetupCache

    case2 = load_scenario(ROOT / "scenarios" / "case2_step.toml")
    case2 = replace(case2, duration_s=0.1, windows=(replace(case2.windows[0], t_end_s=0.1),))
    cache = SetupCache(limit=2)
    first = Batch([(case2, "ptsmc", {}), (case2, "ptsmc", {"adc_bits": -1})], cache).run().results()
    ((key, template),) = cache.templates.items()  # the bad setting made no template
    again = Batch([(case2, "ptsmc", {}), (case2, "ptsmc", {"adc_bits": -1})], cache).run().results()
    assert cache.templates[key] is template  # made once, reused
    assert again[0] == first[0] and dict(first[0].metrics) == dict(simulate(case2, "ptsmc").metrics)
    assert again[1].metrics is None and "adc_bits" in again[1].error  # the kept error, raised again
    for bits in (10, 11, 13):
        Batch([(case2, "ptsmc", {"adc_bits": bits})], cache)
    assert len(cache.cfgs) == 2 and len(cache.templates) == 2  # the least recently used went
