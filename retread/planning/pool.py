"""The local process pool shared by ``plan_and_execute`` and the evaluation harness.

Each worker starts with the driver's registrations (:mod:`retread.registrations`): a task or domain a script
registered works in the workers too.
"""

from __future__ import annotations

import os
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context

from retread.registrations import Registration, replay, snapshot


def _single_threaded_worker() -> None:
    # one simulator and batch-1 inference of small MLPs per worker: extra BLAS/OpenMP threads only contend
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    os.environ.setdefault("MKL_NUM_THREADS", "1")


def _start_worker(registrations: tuple[Registration, ...]) -> None:
    _single_threaded_worker()
    replay(registrations)


def spawn_pool(workers: int) -> ProcessPoolExecutor:
    """Spawn, not fork: the driver may hold torch/OpenMP threads, which do not survive a fork."""
    return ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn"), initializer=_start_worker,
                               initargs=(snapshot(),))


def default_workers() -> int:
    return max(1, len(os.sched_getaffinity(0)))
