"""The local process pool shared by ``plan_and_execute`` and the evaluation harness.

Each worker starts with the driver's registrations (:mod:`retread.registrations`): a task or domain a script
registered works in the workers too.
"""

from __future__ import annotations

import os
import threading
import time
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context

from retread.registrations import Registration, replay, snapshot

ORPHAN_POLL_S = 0.5  # how often a worker checks that its driver is still alive


def _worker_start(driver: int, registrations: tuple[Registration, ...]) -> None:
    # one simulator and batch-1 inference of small MLPs per worker: extra BLAS/OpenMP threads only contend
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    os.environ.setdefault("MKL_NUM_THREADS", "1")
    threading.Thread(target=_exit_when_orphaned, args=(driver,), name="retread-orphan-watch", daemon=True).start()
    replay(registrations)


def _exit_when_orphaned(driver: int) -> None:
    """A driver killed outright (kill -9, OOM) never shuts its pool down: its workers, each holding a simulator
    and the policies, would run on, and keep its resource tracker alive. When the driver is gone the worker
    has been re-parented, so it exits."""
    while os.getppid() == driver:
        time.sleep(ORPHAN_POLL_S)
    os._exit(1)


def spawn_pool(workers: int) -> ProcessPoolExecutor:
    """Spawn, not fork: the driver may hold torch/OpenMP threads, which do not survive a fork."""
    return ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn"), initializer=_worker_start,
                               initargs=(os.getpid(), snapshot()))


def default_workers() -> int:
    return max(1, len(os.sched_getaffinity(0)))
