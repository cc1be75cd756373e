"""Calling a compiled kernel without numba's per-call type dispatch, once its argument types are fixed.

numba's dispatcher works out the numba type of every argument on every call, to pick (or compile)
the matching machine code. For the drive's nested record of about 80 fields that costs about 0.25 µs
a call, a tenth of the compiled time of a 1 ms slice (10 ticks). A drive calls its tick with the
same argument types every time, so after the first call through the dispatcher the matching compiled
entry point is looked up once and called directly. The caller guarantees the types stay the same (the
same record dtype, Python floats or ints, float64 C-contiguous arrays of the same dimensions).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numba


class CompiledCall:
    """A callable that runs ``kernel`` through its dispatcher once, then through the compiled entry point.

    Parameters
    ----------
    kernel : numba dispatcher
        An ``@jit`` kernel.
    """

    def __init__(self, kernel: Any) -> None:
        self.kernel = kernel
        self._call: Callable[..., Any] = self._first_call

    def __call__(self, *args: Any) -> Any:
        return self._call(*args)

    @property
    def direct(self) -> bool:
        """True once calls bypass the dispatcher."""
        return self._call is not self._first_call and self._call is not self.kernel

    def _first_call(self, *args: Any) -> Any:
        result = self.kernel(*args)
        self._call = _entry_point(self.kernel, args) or self.kernel
        return result


def _entry_point(kernel: Any, args: tuple[Any, ...]) -> Callable[..., Any] | None:
    """The compiled entry point of ``kernel`` for these arguments' types, or None if numba hides it."""
    try:
        sig = tuple(numba.typeof(a) for a in args)
        overload = kernel.overloads[sig]
        return overload.entry_point  # type: ignore[no-any-return]
    except (AttributeError, KeyError, TypeError, ValueError):
        return None
