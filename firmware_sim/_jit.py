"""The one compile decorator of the project: numba ``njit`` with fixed options.

Every kernel is a small pure function on scalars (or on the drive's state records). Types follow
the arguments: called with float32 values a kernel computes in float32, as the MCU's FPU would, so
constants inside kernels are written ``F(0.5)`` with ``F = type(x)`` to avoid silent promotion to
float64. ``kernel.py_func`` is the same source run by the Python interpreter, which tests use to
check the compiled code against itself.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TypeVar

import numba

_Fn = TypeVar("_Fn", bound=Callable[..., object])


def jit(fn: _Fn) -> _Fn:
    """Compile ``fn`` in nopython mode, cached on disk, with numpy's floating-point error model."""
    return numba.njit(cache=True, error_model="numpy", fastmath=False)(fn)  # type: ignore[return-value]
