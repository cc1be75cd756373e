"""The measurement-noise generator inside the compiled tick: numpy's default stream, drawn in the loop.

``np.random.default_rng(seed).standard_normal()`` is PCG64 (the 128-bit LCG with the XSL-RR output)
feeding numpy's 256-layer ziggurat. The kernels here are the same two algorithms, so a drive seeded
with ``seed`` draws exactly the normals ``default_rng(seed)`` would, one at a time inside the loop.
The generator state lives in the drive's noise record (``layout.NOISE_DTYPE``), so a run draws the
same stream however it is sliced into calls, and two drives in one process never share a stream.
The ziggurat tables are numpy's, as numba ships them for its own ``Generator`` support.
"""

from __future__ import annotations

import numpy as np
from numba.np.random._constants import fi_double, ki_double, wi_double, ziggurat_nor_inv_r, ziggurat_nor_r

from firmware_sim._jit import jit

_MASK64 = (1 << 64) - 1
_MULT_HI = np.uint64(0x2360ED051FC65DA4)
_MULT_LO = np.uint64(0x4385DF649FCCF645)
"""PCG's default 128-bit multiplier, as numpy's PCG64 uses it."""
_M32 = np.uint64(0xFFFFFFFF)
_KI = np.asarray(ki_double, dtype=np.uint64)
_WI = np.asarray(wi_double, dtype=np.float64)
_FI = np.asarray(fi_double, dtype=np.float64)
_R = float(ziggurat_nor_r)
_INV_R = float(ziggurat_nor_inv_r)


def seed_state(seed: int) -> np.ndarray:
    """PCG64 state words (state_hi, state_lo, inc_hi, inc_lo) of ``np.random.default_rng(seed)``."""
    st = np.random.PCG64(seed).state["state"]
    s, inc = int(st["state"]), int(st["inc"])
    return np.array([s >> 64, s & _MASK64, inc >> 64, inc & _MASK64], dtype=np.uint64)


@jit
def _mul_hi(a, b):
    """High 64 bits of the 128-bit product of two uint64."""
    a0, a1 = a & _M32, a >> np.uint64(32)
    b0, b1 = b & _M32, b >> np.uint64(32)
    p00, p01, p10, p11 = a0 * b0, a0 * b1, a1 * b0, a1 * b1
    mid = (p00 >> np.uint64(32)) + (p01 & _M32) + (p10 & _M32)
    return p11 + (p01 >> np.uint64(32)) + (p10 >> np.uint64(32)) + (mid >> np.uint64(32))


@jit
def next_u64(s):
    """Next 64-bit word of PCG64 with state ``s`` (uint64[4], updated in place): step, then XSL-RR."""
    hi, lo = s[0], s[1]
    new_lo = lo * _MULT_LO
    new_hi = _mul_hi(lo, _MULT_LO) + hi * _MULT_LO + lo * _MULT_HI
    out_lo = new_lo + s[3]
    carry = np.uint64(1) if out_lo < new_lo else np.uint64(0)
    out_hi = new_hi + s[2] + carry
    s[0], s[1] = out_hi, out_lo
    value = out_hi ^ out_lo
    rot = out_hi >> np.uint64(58)
    return (value >> rot) | (value << ((np.uint64(64) - rot) & np.uint64(63)))


@jit
def next_uniform(s):
    """A double uniform on [0, 1) from the top 53 bits of the next word (numpy's next_double)."""
    return float(next_u64(s) >> np.uint64(11)) * (1.0 / 9007199254740992.0)


@jit
def next_normal(ns):
    """A standard normal from the noise record ``ns``: numpy's ziggurat (random_standard_normal)."""
    s = ns.rng
    while True:
        r = next_u64(s)
        idx = int(r & np.uint64(0xFF))
        r = r >> np.uint64(8)
        negative = (r & np.uint64(1)) != np.uint64(0)
        rabs = (r >> np.uint64(1)) & np.uint64(0x000FFFFFFFFFFFFF)
        x = float(rabs) * _WI[idx]
        if negative:
            x = -x
        if rabs < _KI[idx]:
            return x
        if idx == 0:  # the base strip's tail beyond r
            while True:
                xx = -_INV_R * np.log1p(-next_uniform(s))
                yy = -np.log1p(-next_uniform(s))
                if yy + yy > xx * xx:
                    return -(_R + xx) if ((rabs >> np.uint64(8)) & np.uint64(1)) != np.uint64(0) else _R + xx
        elif (_FI[idx - 1] - _FI[idx]) * next_uniform(s) + _FI[idx] < np.exp(-0.5 * x * x):
            return x
