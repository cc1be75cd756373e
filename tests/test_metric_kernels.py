"""The compiled metric loops give numpy's bits: sums, std, trapezoid, extremes, and evaluate's plan path."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from host.analysis import metric_kernels as k
from host.analysis.evaluate import batch_metric_values, evaluate, evaluate_batch, signals_needed, window_plan
from host.scenario import load_scenario
from host.simulate import simulate

REPO = Path(__file__).resolve().parents[1]
LENGTHS = [*range(0, 300), 511, 1000, 4097, 6001, 20000, 100003]


def _data(rng: np.random.Generator, n: int) -> np.ndarray:
    """Values over six decades, so that the order of additions shows in the last bits."""
    return rng.normal(size=n) * 10.0 ** rng.uniform(-3, 3, size=n)


def test_pairwise_sum_is_numpys_sum_bit_for_bit() -> None:
    rng = np.random.default_rng(1)
    for n in LENGTHS:
        x = _data(rng, n)
        assert k.pairwise_sum(x, 0, n) == np.sum(x), n
    x = _data(rng, 5000)
    assert k.pairwise_sum(x, 700, 3000) == np.sum(x[700:3700])


def test_a_naive_sum_would_differ() -> None:
    """The data above does tell summation orders apart (else the test before could not fail)."""
    rng = np.random.default_rng(1)
    x = _data(rng, 6001)
    naive = 0.0
    for v in x:
        naive += v
    assert naive != np.sum(x)


def test_reductions_equal_the_numpy_expressions() -> None:
    rng = np.random.default_rng(2)
    for n in [2, 3, 9, 129, 1000, 6001]:
        t = np.cumsum(rng.uniform(1e-4, 2e-4, n))
        ref, y = _data(rng, n), _data(rng, n)
        assert k.error_std(ref, y, 0, n) == np.std(ref - y)
        assert k.abs_error_integral(t, ref, y, 0, n) == np.trapezoid(np.abs(ref - y), t)
        assert k.ripple_factor(y, 0, n) == (np.max(y) - np.min(y)) / np.mean(np.abs(y)) * 100.0
        assert k.peak_to_peak(y, 0, n) == np.max(y) - np.min(y)
        assert k.deviation_peak_to_peak(ref, y, 0, n) == np.max(y - ref) - np.min(y - ref)
        assert k.abs_peak(y, 0, n) == np.max(np.abs(y))
        a, b = n // 3, n - 1
        assert k.error_std(ref, y, a, b) == np.std(ref[a:b] - y[a:b])


def test_nan_propagates_like_numpy_and_empty_is_undefined() -> None:
    y = np.array([1.0, np.nan, 3.0])
    assert np.isnan(k.nan_max(y, 0, 3)) and np.isnan(k.peak_to_peak(y, 0, 3)) and np.isnan(k.abs_peak(y, 0, 3))
    assert k.peak_to_peak(y, 2, 3) == 0.0
    empty = np.zeros(0)
    for value in (k.abs_peak(empty, 0, 0), k.peak_to_peak(empty, 0, 0), k.error_std(empty, empty, 0, 0),
                  k.abs_error_integral(empty, empty, empty, 0, 0), k.ripple_factor(empty, 0, 0)):
        assert np.isnan(value)


def test_window_range_is_searchsorted_left_and_right() -> None:
    t = np.arange(10) * 0.1
    assert k.window_range(t, 0.2, 0.5) == (np.searchsorted(t, 0.2, "left"), np.searchsorted(t, 0.5, "right"))
    assert k.window_range(t, 5.0, 6.0) == (10, 10)


@pytest.mark.parametrize("name", ["case2_step", "case4_load_step", "case6b_sine_load"])
def test_evaluate_batch_equals_evaluate_per_run(name: str) -> None:
    sc = load_scenario(REPO / "scenarios" / f"{name}.toml")
    runs = [simulate(sc, c) for c in sc.controllers]
    columns = ("t", *signals_needed(sc))
    values = np.stack([np.stack([r.series[c] for c in columns]) for r in runs])
    live = np.ones(len(runs), dtype=bool)
    live[0] = False
    got = evaluate_batch([sc] * len(runs), values, columns, live)
    assert got[0] is None
    on_threads = batch_metric_values([sc] * len(runs), values, columns, live)
    alone = batch_metric_values([sc] * len(runs), values, columns, live, in_parallel=False)
    assert np.isnan(alone[0]).all() and np.array_equal(on_threads, alone, equal_nan=True)
    for r, metrics in zip(runs[1:], got[1:], strict=True):
        assert metrics == evaluate(sc, r.series) == r.metrics
        assert any(v is not None for v in metrics.values())


def test_window_plan_is_shared_by_plants_of_one_profile() -> None:
    from dataclasses import replace

    sc = load_scenario(REPO / "scenarios" / "case2_step.toml")
    assert window_plan(replace(sc, noise=replace(sc.noise, seed=7))) is window_plan(sc)
    assert not window_plan(sc).rows.flags.writeable


def test_kernels_run_again_from_the_on_disk_cache(tmp_path: Path) -> None:
    """A second process loads the compiled kernels from numba's cache and gets the same values (a
    self-recursive kernel once crashed there)."""
    code = ("from host.analysis import metrics as m; import numpy as np; x = np.linspace(0, 1, 5000);"
            "print(repr(m.tracking_std_rad_s(x, x ** 2)), repr(m.iae(x, x, np.sin(x))))")
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path)}
    outs = [subprocess.run([sys.executable, "-c", code], cwd=REPO, env=env, capture_output=True, text=True,
                           timeout=300) for _ in range(2)]
    for out in outs:
        assert out.returncode == 0, out.stderr[-2000:]
    assert outs[0].stdout == outs[1].stdout and outs[0].stdout.strip()
    assert any(tmp_path.rglob("*.nbi")), "nothing was cached: the second run did not test the cache"
