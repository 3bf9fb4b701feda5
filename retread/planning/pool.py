"""The local process pool shared by ``plan_and_execute`` and the evaluation harness."""

from __future__ import annotations

import os
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context


def _single_threaded_worker() -> None:
    # one simulator and batch-1 inference of small MLPs per worker: extra BLAS/OpenMP threads only contend
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    os.environ.setdefault("MKL_NUM_THREADS", "1")


def spawn_pool(workers: int) -> ProcessPoolExecutor:
    """Spawn, not fork: the driver may hold torch/OpenMP threads, which do not survive a fork."""
    return ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn"), initializer=_single_threaded_worker)


def default_workers() -> int:
    return max(1, len(os.sched_getaffinity(0)))
