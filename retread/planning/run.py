"""``plan_and_execute``: plan -> predict -> adapt what is not composable -> execute -> report."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from retread.adaptation.library import Library
from retread.adaptation.selection import METHODS, Repair, repair
from retread.errors import choose
from retread.planning.executor import EpisodeReport, Executor
from retread.planning.predict import DEFAULT_DOMAIN, TaskPrediction, predict
from retread.stats import rate_with_interval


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
            ok = [len(e.steps) >= k and all(s.success for s in e.steps[:k]) for e in self.episodes]
            rows.append(rate_with_interval(ok))
        return rows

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
            "measured": {
                "task_success": self.success,
                "first_pass_prefix": self.first_pass_prefix(),
                "per_option": self.per_option(),
                "mean_replans": float(np.mean([e.replans for e in self.episodes])) if self.episodes else 0.0,
            },
        }


def plan_and_execute(
    task: str = "pick_place",
    domain: str = DEFAULT_DOMAIN,
    *,
    method: str = "none",
    episodes: int = 20,
    seed: int = 0,
    estimator: str = "competence",
    threshold: float = 0.8,
    max_replans: int = 2,
    budget: int = 50_000,
    on_episode: Callable[[int, EpisodeReport], None] | None = None,
    log: Callable[[str], None] = print,
) -> RunReport:
    """Plan ``task``, predict it, repair what is not composable with ``method``, run ``episodes`` episodes, report.

    Repairs reuse cached adaptations from the zoo; missing ones are trained within ``budget`` env steps each.
    """
    choose("method", method, METHODS)
    independent = predict(task, domain, estimator=estimator, threshold=threshold, seed=seed)
    library = Library.of(domain)
    fixes = repair(library, independent.pairs, method, budget, seed=seed, log=log)
    prediction = predict(task, domain, estimator=estimator, threshold=threshold, seed=seed, variants=fixes.variants) if fixes.variants else independent
    executor = Executor(library, task, prediction.variants, max_replans=max_replans)
    report = RunReport(task, library.domain.name, method, independent, prediction, fixes)
    try:
        for e in range(episodes):
            episode = executor.run_episode(seed + e)
            report.episodes.append(episode)
            if on_episode:
                on_episode(e, episode)
    finally:
        executor.close()
    return report
