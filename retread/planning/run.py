"""``plan_and_execute``: plan -> predict -> adapt what is not composable -> execute -> report."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from retread.errors import choose
from retread.planning.executor import EpisodeReport, Executor
from retread.adaptation.library import Library
from retread.planning.predict import DEFAULT_DOMAIN, TaskPrediction, predict
from retread.stats import rate_with_interval

METHODS = ("none",)


@dataclass
class RunReport:
    task: str
    domain: str
    method: str
    prediction: TaskPrediction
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
            "prediction": self.prediction.to_dict(),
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
    on_episode: Callable[[int, EpisodeReport], None] | None = None,
) -> RunReport:
    """Plan ``task``, predict it, repair it with ``method``, run ``episodes`` episodes and report."""
    choose("method", method, METHODS)
    prediction = predict(task, domain, estimator=estimator, threshold=threshold, seed=seed)
    library = Library.of(domain)
    executor = Executor(library, task, prediction.variants, max_replans=max_replans)
    report = RunReport(task, library.domain.name, method, prediction)
    try:
        for e in range(episodes):
            episode = executor.run_episode(seed + e)
            report.episodes.append(episode)
            if on_episode:
                on_episode(e, episode)
    finally:
        executor.close()
    return report
