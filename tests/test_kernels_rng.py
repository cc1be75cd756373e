"""The noise generator of the compiled tick: numpy's default_rng stream (PCG64 + ziggurat), drawn in the loop."""

from __future__ import annotations

import numba
import numpy as np
import pytest

from firmware_sim.mcu.layout import NOISE_DTYPE
from firmware_sim.mcu.rng import next_normal, next_u64, next_uniform, seed_state


def _noise_record(seed: int) -> np.ndarray:
    ns = np.zeros(1, NOISE_DTYPE)
    ns["rng"][0] = seed_state(seed)
    return ns


@numba.njit
def _draw_words(s, n):
    out = np.empty(n, dtype=np.uint64)
    for i in range(n):
        out[i] = next_u64(s)
    return out


@numba.njit
def _draw_uniforms(s, n):
    out = np.empty(n)
    for i in range(n):
        out[i] = next_uniform(s)
    return out


@numba.njit
def _draw_normals(ns_arr, n):
    ns = ns_arr[0]
    out = np.empty(n)
    for i in range(n):
        out[i] = next_normal(ns)
    return out


@pytest.mark.parametrize("seed", [0, 3, 2**40 + 17])
def test_words_and_uniforms_are_numpys_pcg64(seed):
    assert np.array_equal(_draw_words(seed_state(seed), 2000), np.random.PCG64(seed).random_raw(2000))
    assert np.array_equal(_draw_uniforms(seed_state(seed), 2000), np.random.default_rng(seed).random(2000))


@pytest.mark.parametrize("seed", [0, 3, 12345])
def test_normals_are_numpys_standard_normal_stream(seed):
    """200k draws: the ziggurat's tail and wedge branches are taken too (|z| > 3.65 about 50 times)."""
    got = _draw_normals(_noise_record(seed), 200_000)
    assert np.array_equal(got, np.random.default_rng(seed).standard_normal(200_000))
    assert np.sum(np.abs(got) > 3.6541528853610088) > 10


def test_stream_survives_being_split():
    whole = _draw_normals(_noise_record(3), 1001)
    ns = _noise_record(3)
    parts = np.concatenate([_draw_normals(ns, 1), _draw_normals(ns, 500), _draw_normals(ns, 500)])
    assert np.array_equal(whole, parts)
    assert not np.array_equal(whole, _draw_normals(_noise_record(4), 1001))
