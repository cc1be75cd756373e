"""The measurement-noise generator that runs inside the compiled tick: xoshiro256** and Box-Muller.

The generator state lives in the drive's noise record (``layout.NOISE_DTYPE``), so a run draws the
same stream however it is sliced into calls, and two drives in one process never share a stream.
xoshiro256** (Blackman and Vigna, 2018) gives 64-bit words; a double in [0, 1) takes the top 53
bits; Box-Muller turns two of them into two standard normals, the second kept for the next draw.
The state is seeded from one integer with splitmix64, as the generator's authors recommend.
"""

from __future__ import annotations

import numpy as np

from firmware_sim._jit import jit

_MASK64 = (1 << 64) - 1
_GOLDEN = 0x9E3779B97F4A7C15


def seed_state(seed: int) -> np.ndarray:
    """The four xoshiro256** state words (uint64) for an integer seed, by splitmix64."""
    x = seed & _MASK64
    words = []
    for _ in range(4):
        x = (x + _GOLDEN) & _MASK64
        z = x
        z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & _MASK64
        z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & _MASK64
        words.append(z ^ (z >> 31))
    return np.array(words, dtype=np.uint64)


@jit
def _rotl(x, k):
    return (x << np.uint64(k)) | (x >> np.uint64(64 - k))


@jit
def next_u64(s):
    """Next 64-bit word of the xoshiro256** generator with state ``s`` (uint64[4], updated in place)."""
    result = _rotl(s[1] * np.uint64(5), 7) * np.uint64(9)
    t = s[1] << np.uint64(17)
    s[2] ^= s[0]
    s[3] ^= s[1]
    s[1] ^= s[2]
    s[0] ^= s[3]
    s[2] ^= t
    s[3] = _rotl(s[3], 45)
    return result


@jit
def next_uniform(s):
    """A double uniform on [0, 1) from the top 53 bits of the next word."""
    return float(next_u64(s) >> np.uint64(11)) * (1.0 / 9007199254740992.0)


@jit
def next_normal(ns):
    """A standard normal from the noise record ``ns`` (Box-Muller; the pair's second value is kept)."""
    if ns.has_spare != 0:
        ns.has_spare = 0
        return ns.spare
    u1 = 1.0 - next_uniform(ns.rng)  # (0, 1]: log(u1) is finite
    u2 = next_uniform(ns.rng)
    r = np.sqrt(-2.0 * np.log(u1))
    phase = 2.0 * np.pi * u2
    ns.spare = r * np.sin(phase)
    ns.has_spare = 1
    return r * np.cos(phase)
