"""The one compile decorator of the project: numba ``njit`` with fixed options.

Every kernel is a small pure function on scalars (or on the drive's state records). Types follow
the arguments: called with float32 values a kernel computes in float32, as the MCU's FPU would, so
constants inside kernels are written ``F(0.5)`` with ``F = type(x)`` to avoid silent promotion to
float64. ``kernel.py_func`` is the same source run by the Python interpreter, which tests use to
check the compiled code against itself.

Compiled code is cached on disk in one folder per version of the firmware's sources,
``$NUMBA_CACHE_DIR/<digest>`` or else ``~/.cache/pmsm-drive-emu/numba/<digest>`` (``XDG_CACHE_HOME`` is
honoured), where the digest hashes every ``firmware_sim/**/*.py``: numba's own index only notices a change
of the file that holds a kernel, not of a kernel it calls in another module, and would otherwise run stale
compiled code after an update. Folders of other digests unused for a week are removed when a new one is
made. Where numba finds no writable place (a read-only install and HOME), kernels compile without a cache, with one
warning, instead of the import failing.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import time
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import TypeVar

import numba

_Fn = TypeVar("_Fn", bound=Callable[..., object])

_OPTIONS = {"error_model": "numpy", "fastmath": False}
_warned: list[str] = []
_KEEP_OTHER_VERSIONS_S = 7 * 86400.0
"""Cache folders of other source versions are removed once unused for this long (s)."""


class NumbaCacheWarning(UserWarning):
    """numba cannot cache compiled kernels here; every process compiles them again (slower start)."""


def source_digest(root: Path) -> str:
    """16 hex digits of SHA-256 over every ``*.py`` below ``root`` (relative path and content, sorted)."""
    h = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        h.update(path.relative_to(root).as_posix().encode())
        h.update(b"\0")
        h.update(path.read_bytes())
    return h.hexdigest()[:16]


def cache_base(environ: dict[str, str] | os._Environ[str] = os.environ) -> Path:
    """Folder that holds one cache folder per source digest (``NUMBA_CACHE_DIR`` if set)."""
    if environ.get("NUMBA_CACHE_DIR"):
        return Path(environ["NUMBA_CACHE_DIR"])
    xdg = environ.get("XDG_CACHE_HOME")
    return (Path(xdg) if xdg else Path.home() / ".cache") / "pmsm-drive-emu" / "numba"


def _use_versioned_cache() -> None:
    """Point numba's cache at ``cache_base()/<digest of firmware_sim>``; drop other digests' folders."""
    base = cache_base()
    folder = base / source_digest(Path(__file__).resolve().parent)
    if not folder.is_dir():
        try:
            folder.mkdir(parents=True, exist_ok=True)
        except OSError:
            return  # not writable: numba falls back to its own locators (or jit() warns)
        stale = time.time() - _KEEP_OTHER_VERSIONS_S  # another checkout may be using a recent one right now
        for old in base.iterdir():
            if old != folder and old.is_dir() and len(old.name) == 16 and old.stat().st_mtime < stale:
                shutil.rmtree(old, ignore_errors=True)
    numba.config.CACHE_DIR = str(folder)


_use_versioned_cache()


def jit(fn: _Fn) -> _Fn:
    """Compile ``fn`` in nopython mode, cached on disk when possible, with numpy's floating-point error model."""
    return _compile(fn)


def jit_parallel(fn: _Fn) -> _Fn:
    """:func:`jit` plus ``parallel`` (``numba.prange`` over cores) and ``nogil`` (the caller's other threads
    run while it does): for kernels that run many drives at once (firmware_sim.mcu.batch)."""
    return _compile(fn, parallel=True, nogil=True)


def jit_nogil(fn: _Fn) -> _Fn:
    """:func:`jit` plus ``nogil``, run by the calling thread alone: the one-thread twin of a
    :func:`jit_parallel` kernel, for callers that run several of them side by side on their own threads
    (host.sweep.engine). Twins are separate functions (numba's cache keys a kernel by its function, not
    its options), both calling the same inlined body."""
    return _compile(fn, nogil=True)


def jit_inline(fn: _Fn) -> _Fn:
    """:func:`jit`, inlined into its compiled callers by numba (``inline="always"``): the tick's hot kernels, so
    the whole tick is one function the compiler schedules (the same operations; called directly it is compiled
    on its own, as before)."""
    return _compile(fn, inline="always")


def _compile(fn: _Fn, **extra: bool | str) -> _Fn:
    try:
        return numba.njit(cache=True, **_OPTIONS, **extra)(fn)  # type: ignore[return-value]
    except RuntimeError as exc:  # "cannot cache function ...: no locator available for file ..."
        if "cannot cache" not in str(exc):
            raise
        if not _warned:
            _warned.append(str(exc))
            warnings.warn(f"numba cannot cache compiled code here ({exc}); compiling without a cache "
                          "(set NUMBA_CACHE_DIR to a writable folder to cache)", NumbaCacheWarning, stacklevel=3)
        return numba.njit(cache=False, **_OPTIONS, **extra)(fn)  # type: ignore[return-value]
