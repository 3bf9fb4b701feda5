"""Where the sets of an evaluation, and the repairs a plan-level repair trains at once, run: in-process, on a
local process pool, or as Ray tasks.

One task is one (method, start, set), :class:`SetTask`; every backend runs it with :func:`run_set`, which
returns the set's ledger rows. ``local`` runs the tasks in-process with ``workers=1``, else on a spawn process
pool; ``ray`` runs the same function as Ray tasks, retried if a worker is lost. A worker keeps its library,
simulator and loaded policies for every set it runs. The results come back to the driver, the only ledger writer.
A repair (:class:`~retread.adaptation.selection.AdaptJob`) runs the same way (:func:`repair_jobs_runner`): each
writes only its own run folder and zoo entry, and resumes from its checkpoint if run again.
"""

from __future__ import annotations

from concurrent.futures import FIRST_COMPLETED, wait
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Callable

from retread.adaptation.library import Library
from retread.errors import RetreadError, choose
from retread.experiments.pool import spawn_pool

if TYPE_CHECKING:  # a repair's worker imports them: evaluation's need not load what trains
    from retread.adaptation.adapters import Adaptation
    from retread.adaptation.selection import AdaptJob

BACKENDS = ("local", "ray")
RAY_MAX_RETRIES = 2


@dataclass(frozen=True)
class SetTask:
    """One (method, start, set): run the chain from ``start`` for the listed (episode, seed)."""

    domain: str
    zoo: str | None
    method: str  # the evaluated method (the ledger's variant column)
    start: str
    set_index: int
    chain: tuple[tuple[str, str | None, str], ...]  # (option, adapted variant or None, model sha256)
    episodes: tuple[tuple[int, int], ...]  # (episode index, seed)
    single_thread: bool = False


@dataclass
class _WorkerState:
    library: Library
    runner: object
    policies: dict = field(default_factory=dict)
    starts: dict = field(default_factory=dict)


_WORKERS: dict[tuple[str, str | None], _WorkerState] = {}


def _worker_state(domain: str, zoo: str | None, single_thread: bool) -> _WorkerState:
    """This process's library, simulator and loaded policies, built once and reused by every set it runs."""
    key = (domain, zoo)
    if key not in _WORKERS:
        if single_thread:
            import torch

            torch.set_num_threads(1)  # one process per core: threads inside would only fight
        from retread.domains.chain import ChainRunner

        library = Library.of(domain, zoo=Path(zoo) if zoo else None)
        _WORKERS[key] = _WorkerState(library, ChainRunner(library.domain, library.domain.option_names))
    return _WORKERS[key]


def _close_workers() -> None:
    while _WORKERS:
        _, state = _WORKERS.popitem()
        state.runner.close()


def _policy(state: _WorkerState, option: str, variant: str | None, sha: str):
    key = (option, variant, sha)
    if key not in state.policies:
        loaded = state.library.option(option, variant)
        found = loaded.source["files"]["model.zip"]
        if found != sha:
            raise RetreadError(
                f"zoo entry {state.library.entry_path(option, variant)} changed while evaluating "
                f"(model {found[:12]}, the ledger expects {sha[:12]}): refused, not mixed; evaluate again once the zoo is stable"
            )
        state.policies[key] = loaded.policy
    return state.policies[key]


def _start(state: _WorkerState, option: str, variant: str | None):
    from retread.domains.base import OwnOrigin, StatePool

    if variant is None:
        return OwnOrigin()
    if (option, variant) not in state.starts:
        # an adapted option starts from where it was trained from: its origin set
        state.starts[(option, variant)] = StatePool(state.library.record(option, variant).origin.states)
    return state.starts[(option, variant)]


def run_set(task: SetTask) -> list[dict]:
    """Run one set; returns one ledger row (as a dict) per episode. Used by every backend."""
    state = _worker_state(task.domain, task.zoo, task.single_thread)
    options = [(option, _policy(state, option, variant, sha)) for option, variant, sha in task.chain]
    start = _start(state, task.chain[0][0], task.chain[0][1])
    rows = []
    for episode, seed in task.episodes:
        outcome = state.runner.run(options, seed=seed, start=start)
        steps = [{"option": s.option, "success": bool(s.success), "reason": s.reason, "steps": int(s.steps)} for s in outcome.steps]
        rows.append({"variant": task.method, "start": task.start, "set_index": task.set_index, "episode": episode,
                     "seed": seed, "steps": steps, "total_steps": sum(s["steps"] for s in steps)})
    return rows


def run_local(tasks: list[SetTask], workers: int, on_result: Callable[[list[dict]], None]) -> None:
    if workers <= 1 or len(tasks) <= 1:
        import torch

        threads = torch.get_num_threads()
        torch.set_num_threads(1)  # batch-1 inference of small MLPs: threads only add overhead (restored below)
        try:
            for task in tasks:
                on_result(run_set(replace(task, single_thread=False)))
        finally:
            torch.set_num_threads(threads)
            _close_workers()
        return
    run_pool(run_set, tasks, workers, on_result)


def run_pool(work: Callable, tasks: list, workers: int, on_result: Callable) -> None:
    """``work`` on every task, on a spawn pool of up to ``workers`` processes, each result to ``on_result``."""
    with spawn_pool(min(workers, len(tasks))) as pool:
        pending = {pool.submit(work, task) for task in tasks}
        try:
            while pending:
                done, pending = wait(pending, return_when=FIRST_COMPLETED)
                for future in done:
                    on_result(future.result())
        except BaseException:
            for future in pending:
                future.cancel()
            raise


def run_ray(tasks: list, workers: int, address: str | None, on_result: Callable, work: Callable = run_set) -> None:
    try:
        import ray
    except ImportError:
        raise RetreadError("the ray backend needs Ray, which is not installed: pip install 'retread[ray]'") from None
    started = not ray.is_initialized()
    if started:
        if address:
            ray.init(address=address)
        else:
            ray.init(num_cpus=workers)
    try:
        # max_retries: a lost worker (crash, preempted node) loses only its set, which Ray runs again
        remote = ray.remote(num_cpus=1, max_retries=RAY_MAX_RETRIES)(work)
        pending = [remote.remote(task) for task in tasks]
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            for ref in done:
                try:
                    rows = ray.get(ref)
                except ray.exceptions.RayTaskError as exc:
                    cause = getattr(exc, "cause", None)
                    if isinstance(cause, RetreadError):
                        raise RetreadError(str(cause)) from None
                    raise
                on_result(rows)
    finally:
        if started:
            ray.shutdown()


def run_sets(tasks: list[SetTask], backend: str, workers: int, address: str | None,
             on_result: Callable[[list[dict]], None]) -> None:
    """Run every task on ``backend``, handing each set's rows to ``on_result`` as it finishes."""
    if backend == "ray":
        run_ray(tasks, workers, address, on_result)
    else:
        run_local(tasks, workers, on_result)


def _indexed_repair(item: tuple[int, AdaptJob]) -> tuple[int, Adaptation]:
    from retread.adaptation.selection import run_adapt_job

    index, job = item
    return index, run_adapt_job(job)


def repair_jobs_runner(backend: str, workers: int, address: str | None = None) -> Callable[[list[AdaptJob]], list[Adaptation]]:
    """``run_jobs`` for :func:`~retread.adaptation.selection.repair_plan`: each repair on its own worker process (or
    Ray task), their adaptations back in the jobs' order."""
    choose("backend", backend, BACKENDS)

    def run_jobs(jobs: list[AdaptJob]) -> list[Adaptation]:
        done: dict[int, Adaptation] = {}
        items = list(enumerate(jobs))
        collect = lambda result: done.__setitem__(*result)  # noqa: E731
        if backend == "ray":
            run_ray(items, workers, address, collect, work=_indexed_repair)
        else:
            run_pool(_indexed_repair, items, workers, collect)
        return [done[i] for i in range(len(jobs))]

    return run_jobs
