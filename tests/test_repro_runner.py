"""The report runner: how many processes it uses, and that a slow worker never holds it up."""

from __future__ import annotations

import os
from concurrent.futures import Future

import pytest

from host.report.runner import WORKER_START_S, _execute, choose_jobs


@pytest.mark.parametrize("cores, load, work_s, jobs", [
    (2, 0.0, 10.0, 2),     # an idle 2-core machine and enough work: both cores
    (2, 7.0, 10.0, 1),     # the cores are busy with other work: a second process only competes
    (2, 1.0, 10.0, 1),     # one core busy: this process takes the other
    (2, 0.4, 10.0, 2),     # a light background load leaves most of the second core
    (8, 0.0, 1.0, 1),      # too little work to pay for a worker's start-up
    (8, 0.0, 2 * WORKER_START_S * 3, 4),
    (8, 0.0, 1000.0, 8),
    (8, 4.0, 1000.0, 4),
])
def test_choose_jobs_counts_idle_cores_and_start_up(cores, load, work_s, jobs):
    assert choose_jobs(work_s, cores=cores, load=load) == jobs


class _StuckPool:
    """A pool whose workers never start: its futures never finish."""

    def __init__(self) -> None:
        self.submitted: list[int] = []

    def submit(self, fn, *args):
        self.submitted.append(args[0])
        return Future()


def test_a_worker_that_never_answers_does_not_hold_the_run_up():
    pool = _StuckPool()
    state = {"answered": False}
    done = []
    results = _execute([(abs, (-i,)) for i in range(6)], pool, 2, state, lambda: done.append(1))
    assert results == list(range(6))
    assert pool.submitted == [0, -1]  # the pool was given the first two, this process ran them too
    assert len(done) == 6 and not state["answered"]


def _pid_and(x: int) -> tuple[int, int]:
    return os.getpid(), x * x


def test_tasks_run_in_this_process_and_in_the_workers_in_order():
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn")) as pool:
        pool.submit(abs, 1).result()  # the worker is up
        state = {"answered": True}
        results = _execute([(_pid_and, (i,)) for i in range(40)], pool, 1, state, lambda: None)
    assert [r[1] for r in results] == [i * i for i in range(40)]
    assert os.getpid() in {r[0] for r in results}
