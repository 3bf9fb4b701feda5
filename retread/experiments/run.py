"""``plan_and_execute``: plan -> predict -> adapt what is not composable -> execute -> report."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from retread.adaptation.library import Library
from retread.adaptation.selection import Repair, method_names, repair
from retread.defaults import (
    DEFAULT_EPISODES,
    DEFAULT_ESTIMATOR,
    DEFAULT_MAX_REPLANS,
    DEFAULT_METHOD,
    DEFAULT_REPAIR_BUDGET,
    DEFAULT_TARGET,
    DEFAULT_TASK,
    DEFAULT_THRESHOLD,
)
from retread.errors import RetreadError, choose, validated
from retread.experiments.pool import spawn_pool
from retread.planning.executor import EpisodeReport, Executor
from retread.planning.htn import task_domain
from retread.planning.predict import TaskPrediction, predict
from retread.stats import rate_with_interval


def first_pass_through(episode: EpisodeReport, k: int) -> bool:
    """Whether the episode's first ``k`` plan steps all succeeded on the first pass, before any replanning."""
    return len(episode.steps) >= k and all(s.success for s in episode.steps[:k])


@dataclass
class RunReport:
    task: str
    domain: str
    method: str
    independent: TaskPrediction  # before repair
    prediction: TaskPrediction  # of what is executed (after repair)
    repair: Repair = field(default_factory=Repair)
    episodes: list[EpisodeReport] = field(default_factory=list)

    @property
    def success(self) -> dict:
        return rate_with_interval([e.success for e in self.episodes])

    def first_pass_prefix(self) -> list[dict]:
        """Measured success after each plan step on the first pass (no replanning): what the oracle predicts."""
        plan = self.prediction.plan
        rows = []
        for k in range(1, len(plan) + 1):
            ok = [first_pass_through(e, k) for e in self.episodes]
            rows.append(rate_with_interval(ok))
        return rows

    def recovered(self) -> tuple[int, int]:
        """(first-pass failures that replanning turned into successes, first-pass failures)."""
        failed = [e for e in self.episodes if not first_pass_through(e, len(self.prediction.plan))]
        return sum(e.success for e in failed), len(failed)

    def against_prediction(self) -> tuple[int, int]:
        """(options launched though predicted to fail, because the plan had nothing else, that succeeded; launched)."""
        launched = [e.steps[i].success for e in self.episodes for i in e.against_prediction]
        return sum(launched), len(launched)

    def per_option(self) -> dict[str, dict]:
        """Success of each option over every time it was run (including after replanning)."""
        runs: dict[str, list[bool]] = {}
        for episode in self.episodes:
            for step in episode.steps:
                runs.setdefault(step.option, []).append(step.success)
        return {name: rate_with_interval(outcomes) for name, outcomes in runs.items()}

    def to_dict(self) -> dict:
        return {
            "task": self.task,
            "domain": self.domain,
            "method": self.method,
            "independent_prediction": self.independent.to_dict(),
            "prediction": self.prediction.to_dict(),
            "repair": {"variants": self.repair.variants, "reasons": self.repair.reasons,
                       "adaptations": [a.to_dict() for a in self.repair.adaptations]},
            # where the first pass of these episodes should land: the rate's interval widened by their binomial noise
            "predicted_first_pass_interval": list(self.prediction.sequence.interval_for_runs(max(len(self.episodes), 1))),
            "measured": {
                "task_success": self.success,
                "first_pass_prefix": self.first_pass_prefix(),
                "per_option": self.per_option(),
                "recovered_by_replanning": dict(zip(("successes", "of_first_pass_failures"), self.recovered())),
                "launched_against_prediction": dict(zip(("successes", "of_launches"), self.against_prediction())),
                "mean_replans": float(np.mean([e.replans for e in self.episodes])) if self.episodes else 0.0,
            },
        }


def _run_episodes(domain: str, zoo, task: str, variants: dict, max_replans: int, seeds: list[int],
                  on_episode: Callable[[EpisodeReport], None] | None = None) -> list[EpisodeReport]:
    """One worker's share: its own simulator and policies, the episodes of ``seeds`` in order."""
    executor = Executor(Library.of(domain, zoo), task, variants, max_replans=max_replans)
    episodes = []
    try:
        for seed in seeds:
            episodes.append(executor.run_episode(seed))
            if on_episode:
                on_episode(episodes[-1])
        return episodes
    finally:
        executor.close()


@validated
def plan_and_execute(
    task: str = DEFAULT_TASK,
    domain: str | None = None,
    *,
    method: str = DEFAULT_METHOD,
    episodes: int = DEFAULT_EPISODES,
    seed: int = 0,
    estimator: str = DEFAULT_ESTIMATOR,
    threshold: float = DEFAULT_THRESHOLD,
    max_replans: int = DEFAULT_MAX_REPLANS,
    budget: int = DEFAULT_REPAIR_BUDGET,
    target: float = DEFAULT_TARGET,
    workers: int = 1,
    on_episode: Callable[[int, EpisodeReport], None] | None = None,
    log: Callable[[str], None] = print,
) -> RunReport:
    """Plan ``task``, predict it, repair what is not composable with ``method``, run ``episodes`` episodes, report.

    Repairs reuse cached adaptations from the zoo; with ``budget`` > 0, missing ones are trained within that many
    env steps (``auto``: for the whole plan, until its predicted success reaches ``target``; a named method: each).
    Episode ``e`` runs with seed ``seed + e`` whatever ``workers`` is, so the report is the same for any
    worker count; ``workers > 1`` runs chunks of episodes on a process pool, one simulator per worker.
    """
    choose("method", method, method_names())
    domain = task_domain(task, domain)
    independent = predict(task, domain, estimator=estimator, threshold=threshold, seed=seed)
    library = Library.of(domain)
    fixes = repair(library, independent.pairs, method, budget, seed=seed, train=budget > 0, target=target, log=log)
    if fixes.missing:
        raise RetreadError(f"{method} needs adaptations the zoo does not have: "
                           + "; ".join(f"`{c}`" for c in fixes.missing) + " (or pass --budget to train them here)")
    prediction = predict(task, domain, estimator=estimator, threshold=threshold, seed=seed, variants=fixes.variants) if fixes.variants else independent
    report = RunReport(task, library.domain.name, method, independent, prediction, fixes)
    seeds = [seed + e for e in range(episodes)]
    share = (library.domain.name, library.zoo, task, prediction.variants, max_replans)

    def record(episode: EpisodeReport) -> None:
        report.episodes.append(episode)
        if on_episode:
            on_episode(len(report.episodes) - 1, episode)

    if workers <= 1 or episodes <= 1:
        _run_episodes(*share, seeds, record)
    else:
        # a few chunks per worker: progress arrives per chunk, and no worker idles long at the end
        size = -(-episodes // (4 * workers))
        chunks = [seeds[i:i + size] for i in range(0, episodes, size)]
        with spawn_pool(min(workers, len(chunks))) as pool:
            for chunk in pool.map(_run_episodes, *zip(*[(*share, c) for c in chunks])):
                for episode in chunk:
                    record(episode)
    return report
