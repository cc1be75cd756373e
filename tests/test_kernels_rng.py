"""The noise generator of the compiled tick: splitmix64 seeding, xoshiro256**, Box-Muller normals."""

from __future__ import annotations

import numba
import numpy as np
import pytest

from firmware_sim.mcu.layout import NOISE_DTYPE
from firmware_sim.mcu.rng import next_normal, next_u64, next_uniform, seed_state

MASK = (1 << 64) - 1


def _xoshiro256ss(state: list[int]) -> int:
    """Reference xoshiro256** on Python integers (Blackman and Vigna's C code, line by line)."""
    s0, s1, s2, s3 = state

    def rotl(x: int, k: int) -> int:
        return ((x << k) | (x >> (64 - k))) & MASK

    result = (rotl((s1 * 5) & MASK, 7) * 9) & MASK
    t = (s1 << 17) & MASK
    s2 ^= s0
    s3 ^= s1
    s1 ^= s2
    s0 ^= s3
    s2 ^= t
    s3 = rotl(s3, 45)
    state[:] = [s0, s1, s2, s3]
    return result


def test_seeding_is_splitmix64():
    """Rosetta Code's splitmix64 sequence for seed 1234567."""
    assert [int(w) for w in seed_state(1234567)] == [6457827717110365317, 3203168211198807973,
                                                     9817491932198370423, 4593380528125082431]


@numba.njit
def _draw_words(s, n):
    out = np.empty(n, dtype=np.uint64)
    for i in range(n):
        out[i] = next_u64(s)
    return out


def test_compiled_generator_is_xoshiro256_starstar():
    s = seed_state(42)
    ref = [int(w) for w in s]
    words = _draw_words(s, 1000)
    assert [int(w) for w in words] == [_xoshiro256ss(ref) for _ in range(1000)]
    assert [int(w) for w in s] == ref  # the state array was advanced in place


@numba.njit
def _draw_normals(ns_arr, n):
    ns = ns_arr[0]
    out = np.empty(n)
    for i in range(n):
        out[i] = next_normal(ns)
    return out


@numba.njit
def _draw_uniforms(s, n):
    out = np.empty(n)
    for i in range(n):
        out[i] = next_uniform(s)
    return out


def _noise_record(seed: int) -> np.ndarray:
    ns = np.zeros(1, NOISE_DTYPE)
    ns["rng"][0] = seed_state(seed)
    return ns


def test_uniforms_and_normals_have_the_right_moments():
    u = _draw_uniforms(seed_state(7), 200_000)
    assert u.min() >= 0.0 and u.max() < 1.0
    assert u.mean() == pytest.approx(0.5, abs=0.003)
    z = _draw_normals(_noise_record(7), 200_000)
    assert z.mean() == pytest.approx(0.0, abs=0.01)
    assert z.std() == pytest.approx(1.0, abs=0.01)
    assert np.mean(np.abs(z) > 1.96) == pytest.approx(0.05, abs=0.003)
    assert abs(np.corrcoef(z[:-1], z[1:])[0, 1]) < 0.01  # the two values of a Box-Muller pair too


def test_stream_is_the_seeds_and_survives_being_split():
    whole = _draw_normals(_noise_record(3), 1001)
    ns = _noise_record(3)
    parts = np.concatenate([_draw_normals(ns, 1), _draw_normals(ns, 500), _draw_normals(ns, 500)])
    assert np.array_equal(whole, parts)  # the spare of a pair is kept in the record
    assert not np.array_equal(whole, _draw_normals(_noise_record(4), 1001))
