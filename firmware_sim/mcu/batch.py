"""Many drives per compiled call: :func:`run_ticks` of firmware_sim.mcu.tick over an array of drive records,
in parallel over cores (numba ``prange``).

Each drive is one element of a record array of ``layout.drive_record_dtype`` (the record a single
``Drive`` owns), so the batch runs exactly the single drive's compiled tick on each element: no second
copy of any equation, and a batch of one is the single drive bit for bit. The layout is an array of
records (each drive's state contiguous), not a structure of arrays over drives: the tick is written
for one record, and vectorising it across drives would need a second copy of it. Drives do not share
anything (each record has its own noise generator), so threads never race and the result of each
drive does not depend on the batch it runs in or on the number of threads.

Compiled with the project's options (firmware_sim._jit) plus ``parallel=True``; the thread count is
numba's (``numba.set_num_threads``). Not cached on disk: numba refreshes a cached kernel only when its
own file changes, so a cached batch kernel would keep running an old tick after tick.py changed (the
stale-cache problem of _jit). Compiling it costs a few seconds once per process; the tick kernels it
calls come from their own caches, the same code ``Drive.run`` calls.
"""

from __future__ import annotations

import numba
import numpy as np

from firmware_sim.mcu.tick import run_ticks


@numba.njit(cache=False, error_model="numpy", fastmath=False, parallel=True)
def run_batch(n, records, inputs, logs, done):
    """Run n ticks on every drive of ``records`` (shape (B,)); ``done[i]`` = ticks drive i ran (< n: diverged).

    ``inputs`` is (B, n, 3) float64 per-tick ω* (rad/s), dω*/dt (rad/s²) and base load (N·m) of each
    drive (layout.INPUT_COLUMNS); ``logs`` is (B, n, len(LOG_COLUMNS)) float64 filled per tick, or
    (B, 0, len(LOG_COLUMNS)) for no log.
    """
    for i in numba.prange(records.shape[0]):
        done[i] = run_ticks(n, records[i:i + 1], 0.0, 0.0, 0.0, inputs[i], logs[i])


def run_drives(records: np.ndarray, inputs: np.ndarray, log: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Run every drive of ``records`` over its (n, 3) input table; returns (logs, ticks done per drive).

    ``records`` is modified in place (the drives advance), as ``Drive.run`` modifies its own record.
    """
    b, n = inputs.shape[0], inputs.shape[1]
    if records.shape != (b,):
        raise ValueError(f"records must have shape ({b},), got {records.shape}")
    from firmware_sim.mcu.layout import LOG_COLUMNS

    logs = np.empty((b, n if log else 0, len(LOG_COLUMNS)))
    done = np.zeros(b, dtype=np.int64)
    if b:
        run_batch(n, records, np.ascontiguousarray(inputs, dtype=np.float64), logs, done)
    return logs, done
