"""The one compile decorator of the project: numba ``njit`` with fixed options.

Every kernel is a small pure function on scalars (or on the drive's state records). Types follow
the arguments: called with float32 values a kernel computes in float32, as the MCU's FPU would, so
constants inside kernels are written ``F(0.5)`` with ``F = type(x)`` to avoid silent promotion to
float64. ``kernel.py_func`` is the same source run by the Python interpreter, which tests use to
check the compiled code against itself.

Compiled code is cached on disk (next to the sources, else in numba's user cache dir). Where numba
finds no writable place (a read-only install and HOME), kernels compile without a cache, with one
warning, instead of the import failing.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from typing import TypeVar

import numba

_Fn = TypeVar("_Fn", bound=Callable[..., object])

_OPTIONS = {"error_model": "numpy", "fastmath": False}
_warned: list[str] = []


class NumbaCacheWarning(UserWarning):
    """numba cannot cache compiled kernels here; every process compiles them again (slower start)."""


def jit(fn: _Fn) -> _Fn:
    """Compile ``fn`` in nopython mode, cached on disk when possible, with numpy's floating-point error model."""
    try:
        return numba.njit(cache=True, **_OPTIONS)(fn)  # type: ignore[return-value]
    except RuntimeError as exc:  # "cannot cache function ...: no locator available for file ..."
        if "cannot cache" not in str(exc):
            raise
        if not _warned:
            _warned.append(str(exc))
            warnings.warn(f"numba cannot cache compiled code here ({exc}); compiling without a cache "
                          "(set NUMBA_CACHE_DIR to a writable folder to cache)", NumbaCacheWarning, stacklevel=2)
        return numba.njit(cache=False, **_OPTIONS)(fn)  # type: ignore[return-value]
