"""Where a sweep's runs execute: this process (on threads of its own), or a Dask distributed cluster.

Rows are cut into batches of consecutive run indices; a batch is one task (:func:`host.sweep.run.run_rows`).
Every run is seeded by its own index (host.sweep.space), so the rows do not depend on the number of
workers, the batch size or the engine. Results stream back as batches finish and are handed to
``on_batch`` (the writer and the progress bar), so memory is bounded by the batches in flight, not by N.

Dask is imported only by :func:`run_dask` (``pip install 'pmsm-drive-emu[sweep]'``).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Any

from host.errors import HostError
from host.sweep.run import RowsBatch, SweepSpec, run_rows

DEFAULT_BATCH_SIZE = 16
"""Runs per batch (task) unless told: enough to spread the per-batch set-up, few enough that the last batches of
a sweep leave no lane idle for long (a batch of 16 Case 2 runs is ~25 ms of one core)."""

Rows = list[dict[str, Any]]
OnBatch = Callable[[Rows], None]


def check_jobs(jobs: int) -> None:
    """HostError unless 1 <= jobs <= the usable cores: a lane per core at most (more would only hold more
    batches in memory and time-share the cores)."""
    from host.report.runner import usable_cores  # repro's; imported here, not at `pmsm-host --help`

    if jobs < 1:
        raise HostError(f"--jobs must be >= 1, got {jobs}")
    cores = usable_cores()
    if jobs > cores:
        raise HostError(f"--jobs {jobs}: at most {cores} lanes here, one per core this process may use")


def batches(n_rows: int, batch_size: int) -> Iterator[range]:
    """Consecutive row ranges of at most batch_size rows."""
    if batch_size < 1:
        raise HostError(f"--batch-size must be >= 1, got {batch_size}")
    for start in range(0, n_rows, batch_size):
        yield range(start, min(n_rows, start + batch_size))


def run_local(spec: SweepSpec, on_batch: OnBatch, jobs: int = 1, batch_size: int = DEFAULT_BATCH_SIZE) -> None:
    """Run every row in this process, batch after batch, on ``jobs`` lanes: threads that each run whole
    batches on their own (the compiled ticks and metrics of a batch, one drive after another, with the GIL
    released), side by side.

    Meanwhile this thread sets up the next batch and turns finished ones into rows, so that Python work hides
    behind the compiled work. Lanes never wait for each other: a batch that ends late (its core was lent
    to this thread's Python a while) delays no other, where one batch spread over all cores by numba's
    threads would end at its slowest thread's pace every time (on 2 cores: 82 % of them busy instead of
    92 %, benchmarks/README.md). Batches are handed to ``on_batch`` in order. Memory: the tick logs of at
    most ``jobs + 1`` batches at a time.
    """
    check_jobs(jobs)
    from host.sweep.batch import SetupCache

    cache = SetupCache()  # settings and template drives, made once for the whole sweep
    with ThreadPoolExecutor(jobs, thread_name_prefix="sweep-kernel") as lanes:
        in_flight: deque[Future[RowsBatch]] = deque()
        for b in batches(spec.n_rows, batch_size):
            in_flight.append(lanes.submit(RowsBatch(spec, b, cache).run, False))
            while len(in_flight) > jobs or (in_flight and in_flight[0].done()):
                on_batch(in_flight.popleft().result().rows())
        while in_flight:
            on_batch(in_flight.popleft().result().rows())


def run_dask(spec: SweepSpec, on_batch: OnBatch, scheduler: str, batch_size: int = DEFAULT_BATCH_SIZE) -> None:
    """Send the batches to the Dask scheduler at ``scheduler`` (e.g. tcp://host:8786) and collect them.

    At most 4 × (the cluster's worker threads) batches are submitted ahead of the results.
    """
    try:
        from dask.distributed import Client, as_completed
    except ImportError:
        raise HostError("--scheduler needs Dask: pip install 'pmsm-drive-emu[sweep]' (dask[distributed])") from None
    try:
        client = Client(scheduler, timeout="10s")
    except OSError as exc:
        raise HostError(f"--scheduler {scheduler}: cannot connect: {exc}") from None
    try:
        threads = max(1, sum(client.nthreads().values()))
        todo = batches(spec.n_rows, batch_size)
        futures = as_completed()
        for b in todo:
            futures.add(client.submit(run_rows, spec, list(b), pure=False))
            if futures.count() >= 4 * threads:
                break
        for f in futures:
            on_batch(f.result())
            f.release()
            nxt = next(todo, None)
            if nxt is not None:
                futures.add(client.submit(run_rows, spec, list(nxt), pure=False))
    finally:
        client.close()
