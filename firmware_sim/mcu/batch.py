"""Many drives per compiled call: :func:`run_ticks` of firmware_sim.mcu.tick over an array of drive records,
in parallel over cores (numba ``prange``, :func:`run_batch`) or drive after drive on the calling thread
(:func:`run_batch_serial`, for callers that run several batches side by side on threads of their own: the
sweep's lanes, host.sweep.engine), logging only what the caller asks for.

Layout: an array of records, one element of ``layout.drive_record_dtype`` per drive (the record a single
``Drive`` owns; ``Drive.copy(into=records[i:i + 1])`` puts a drive there), not a structure of arrays over
drives. This meets the intent of "structure of arrays over drives, built from the same kernels as the single
drive" where it matters: there is ONE copy of the tick (tick.py's ``run_ticks``, the code ``Drive.run`` calls),
run on each element, so a batch of one is the single drive bit for bit, and the drives are parallel over
cores. A true structure of arrays (each field an array over drives, the tick vectorised across drives)
would need a second, array-shaped copy of every equation of the firmware and the plant; its gain would be
SIMD across drives, which the tick's branches (speed-loop divider, PWM on/off, switching inverter
intervals, encoder, noise draws, faults) would mostly defeat, and the record of one drive (~1 KB) already
stays in L1 while its ticks run. The measured split (benchmarks/README.md, "Sweep throughput") puts the
compiled ticks at about 0.2 µs each, the same as the single drive's one-call figure: there is nothing a
second layout would recover that pays for a second copy of the equations.

Logging: ``run_ticks`` writes a full tick log row (layout.LOG_COLUMNS) per tick. The batch gives it a small
per-drive scratch of ``CHUNK_TICKS`` rows, which stays in cache, and copies out only the wanted columns of
the wanted ticks (e.g. the samples inside a scenario's metric windows, the signals its metrics read): a
batch's log is (drives, columns, kept ticks), not (drives, ticks, 13). The ticks are the same whatever the
chunking (``run_ticks`` keeps no state outside the record), so the kept samples equal ``Drive.run``'s log.

Drives do not share anything (each record has its own noise generator), so threads never race and each
drive's result does not depend on the batch it runs in or on the number of threads. The kernel releases
the GIL (``nogil``): a caller may prepare the next batch in Python while one runs (host.sweep.engine).
Compiled with the project's options (firmware_sim._jit) plus ``parallel`` and ``nogil`` (the serial twin:
``nogil``; both call the one inlined :func:`advance_drive`, so they give the same bits), cached in the
project's versioned cache folder (a change of any firmware_sim source, tick.py included, starts a new
folder, so a cached batch kernel never runs an old tick). The thread count is numba's
(``numba.set_num_threads``, per calling thread).
"""

from __future__ import annotations

import os

# numba's OpenMP threads spin for a while after each parallel call (GNU OpenMP's default wait policy),
# taking the cores the caller's Python work (the next batch's set-up, metrics) needs between batches: on 2
# cores about 0.45 ms of CPU per Case 2 run. Passive waiting costs nothing measurable here. Read by libgomp
# when numba first starts its threads; a value the user set is kept.
os.environ.setdefault("OMP_WAIT_POLICY", "passive")

import numba
import numpy as np

from firmware_sim._jit import jit_inline, jit_nogil, jit_parallel
from firmware_sim.mcu.layout import LOG_COLUMNS
from firmware_sim.mcu.tick import run_ticks

CHUNK_TICKS = 256
"""Ticks per call of ``run_ticks`` inside the batch (its scratch log: 256 × 13 float64 = 26 KB)."""

_N_LOG = len(LOG_COLUMNS)


@jit_inline
def advance_drive(i, a, b, records, tables, which, dest, columns, out, done, scratch):
    """Advance drive i of ``records`` from tick a to tick b if it is live (see :func:`run_batch`), logging
    through ``scratch`` (CHUNK_TICKS × len(LOG_COLUMNS) float64)."""
    if done[i] != a:
        return
    table = tables[which[i]]
    j = a
    while j < b:
        m = min(CHUNK_TICKS, b - j)
        got = run_ticks(m, records[i:i + 1], 0.0, 0.0, 0.0, table[j:j + m], scratch[:m])
        for r in range(got):
            k = dest[j + r]
            if k >= 0:
                for c in range(columns.shape[0]):
                    out[i, c, k] = scratch[r, columns[c]]
        j += got
        if got < m:
            break
    done[i] = j


@jit_parallel
def run_batch(a, b, records, tables, which, dest, columns, out, done):
    """Advance every live drive of ``records`` (shape (B,)) from tick a to tick b, in parallel over drives.

    A drive is live if ``done[i] == a`` (it ran every tick before a); afterwards ``done[i]`` is the ticks
    it has run (< b: it diverged, and later calls skip it). Drive i reads its per-tick inputs from
    ``tables[which[i], j]`` (``tables`` is (K, n, 3) float64 of layout.INPUT_COLUMNS, so drives that share a
    scenario share its table). Tick j's log row is kept if ``dest[j] >= 0``: its columns ``columns``
    (indices into LOG_COLUMNS) go to ``out[i, :, dest[j]]`` (``out`` is (B, len(columns), kept) float64).
    """
    for i in numba.prange(records.shape[0]):
        advance_drive(i, a, b, records, tables, which, dest, columns, out, done, np.empty((CHUNK_TICKS, _N_LOG)))


@jit_nogil
def run_batch_serial(a, b, records, tables, which, dest, columns, out, done):
    """:func:`run_batch` on the calling thread alone (drive after drive; the GIL released)."""
    scratch = np.empty((CHUNK_TICKS, _N_LOG))
    for i in range(records.shape[0]):
        advance_drive(i, a, b, records, tables, which, dest, columns, out, done, scratch)


class BatchLog:
    """What a batch keeps of its drives' tick logs: ``columns`` (LOG_COLUMNS names) at ticks ``keep``.

    ``values[i, c]`` is drive i's column ``columns[c]`` over the kept ticks (contiguous, float64; not
    initialised: only the ticks a drive ran are defined); ``done[i]`` the ticks drive i ran (< n: its plant
    diverged).
    """

    def __init__(self, n_drives: int, n_ticks: int, columns: tuple[str, ...], keep: np.ndarray) -> None:
        keep = np.asarray(keep, dtype=bool)
        if keep.shape != (n_ticks,):
            raise ValueError(f"keep must have shape ({n_ticks},), got {keep.shape}")
        self.columns = tuple(columns)
        self.n_ticks = n_ticks
        self.dest = np.where(keep, np.cumsum(keep) - 1, -1).astype(np.int64)
        self._cols = np.array([LOG_COLUMNS.index(c) for c in self.columns], dtype=np.int64)
        self.values = np.empty((n_drives, len(self.columns), int(keep.sum())))  # the kernel fills what is read
        self.done = np.zeros(n_drives, dtype=np.int64)

    def series(self, i: int) -> dict[str, np.ndarray]:
        """Drive i's kept samples by column name (views)."""
        return {c: self.values[i, k] for k, c in enumerate(self.columns)}


def run_drives(records: np.ndarray, tables: np.ndarray, which: np.ndarray, a: int, b: int,
               log: BatchLog, in_parallel: bool = True) -> None:
    """Run ticks [a, b) of every live drive of ``records`` (see :func:`run_batch`), in place.

    ``in_parallel``: over numba's threads (:func:`run_batch`), or False on the calling thread alone
    (:func:`run_batch_serial`, for a caller that runs batches side by side on threads of its own); the
    results are the same.

    ``records`` advance as ``Drive.run`` advances its own record; ``log`` collects the kept samples and the
    ticks done. Call it for consecutive ranges (e.g. between plant shifts set on the drives in between).
    """
    n_drives = records.shape[0]
    if tables.ndim != 3 or tables.shape[2] != 3 or tables.shape[1] < b:
        raise ValueError(f"tables must be (K, >= {b}, 3), got {tables.shape}")
    if which.shape != (n_drives,) or (n_drives and not 0 <= which.min() <= which.max() < tables.shape[0]):
        raise ValueError("which must give a table index for every drive")
    if log.values.shape[0] != n_drives or not 0 <= a <= b <= log.n_ticks:
        raise ValueError("log does not match the drives or the tick range")
    if n_drives and b > a:
        kernel = run_batch if in_parallel else run_batch_serial
        kernel(a, b, records, np.ascontiguousarray(tables, dtype=np.float64),
                  np.ascontiguousarray(which, dtype=np.int64), log.dest, log._cols, log.values, log.done)
