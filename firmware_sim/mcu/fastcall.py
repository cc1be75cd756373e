"""Calling a compiled kernel without numba's per-call type dispatch, once its argument types are fixed.

numba's dispatcher works out the numba type of every argument on every call, to pick (or compile)
the matching machine code. For the drive's nested record of about 80 fields that costs about 0.25 µs
a call, a tenth of the compiled time of a 1 ms slice (10 ticks). A drive calls its tick with the
same argument types every time, so after the first call through the dispatcher the matching compiled
entry point is looked up once and called directly. The caller guarantees the types stay the same (the
same record dtype, Python floats or ints, float64 C-contiguous arrays of the same dimensions).
The caller stores the entry point in an attribute and calls it, with no Python frame in between.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numba


def compiled_entry_point(kernel: Any, args: tuple[Any, ...]) -> Callable[..., Any] | None:
    """The compiled entry point of ``kernel`` for these arguments' types (already compiled), or None.

    None when the kernel has no overload for them or numba's internals hide it; the caller then keeps
    calling the dispatcher.
    """
    try:
        sig = tuple(numba.typeof(a) for a in args)
        overload = kernel.overloads[sig]
        return overload.entry_point  # type: ignore[no-any-return]
    except (AttributeError, KeyError, TypeError, ValueError):
        return None
