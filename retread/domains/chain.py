"""Run options one after another in one simulator episode.

Each option gets its own :class:`OptionEnv` over a shared simulator; the first
starts from a start distribution (normally its own origin set), every later one
continues from where the previous one stopped. This is how pair and sequence
success is *measured* (adaptation, evaluation) and what the executor builds on.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from retread.domains.base import Continue, Domain, OwnOrigin, StartDistribution
from retread.skills.option import Policy



@dataclass
class StepOutcome:
    option: str
    success: bool
    reason: str  # "term", "init" (INIT did not hold at start), "horizon", or a violation name
    steps: int
    start_features: np.ndarray
    end_features: np.ndarray
    end_state: np.ndarray  # the simulator state it stopped in: a later option can be trained from there


@dataclass
class ChainOutcome:
    steps: list[StepOutcome] = field(default_factory=list)

    @property
    def success(self) -> bool:
        return bool(self.steps) and all(s.success for s in self.steps)

    @property
    def completed(self) -> int:
        """How many options succeeded before the first failure."""
        count = 0
        for step in self.steps:
            if not step.success:
                break
            count += 1
        return count


class ChainRunner:
    """One simulator and one env per option, reused across episodes."""

    def __init__(self, domain: Domain, option_names: Sequence[str]):
        self.domain = domain
        self.sim = domain.make_simulator()
        self.envs = {name: domain.make_env(name, sim=self.sim) for name in dict.fromkeys(option_names)}

    def run_option(self, name: str, policy: Policy, *, start: StartDistribution, seed: int | None = None) -> StepOutcome:
        env = self.envs[name]
        obs, info = env.reset(seed=seed, options={"start": start})
        start_features = info["features"]
        if not info["init_holds"]:
            return StepOutcome(name, False, "init", 0, start_features, start_features, self.sim.get_state())
        while True:
            obs, _, terminated, truncated, info = env.step(policy(obs))
            if terminated or truncated:
                reason = "term" if info["is_success"] else (info["violation"] or "horizon")
                return StepOutcome(name, bool(info["is_success"]), reason, info["steps"], start_features, info["features"],
                                   info["end_state"])

    def run(self, options: Sequence[tuple[str, Policy]], *, seed: int, start: StartDistribution | None = None) -> ChainOutcome:
        """Run ``options`` in order; stop at the first failure."""
        outcome = ChainOutcome()
        for position, (name, policy) in enumerate(options):
            first = position == 0
            step = self.run_option(name, policy, start=(start or OwnOrigin()) if first else Continue(), seed=seed if first else None)
            outcome.steps.append(step)
            if not step.success:
                break
        return outcome

    def close(self) -> None:
        self.sim.close()


def measure_chain(domain: Domain, options: Sequence[tuple[str, Policy]], episodes: int, seed: int,
                  start: StartDistribution | None = None) -> list[ChainOutcome]:
    """``episodes`` runs of the chain from ``start`` (default: the first option's own origin), episode e seeded ``seed + e``."""
    runner = ChainRunner(domain, [name for name, _ in options])
    try:
        return [runner.run(options, seed=seed + e, start=start) for e in range(episodes)]
    finally:
        runner.close()


def chain_end_states(domain: Domain, options: Sequence[tuple[str, Policy]], episodes: int, seed: int,
                     start: StartDistribution | None = None) -> list[np.ndarray]:
    """Per option of the chain, the simulator states it really ended in when it succeeded, over ``episodes`` runs
    from ``start`` (default: the first option's own origin): where the plan leaves each option (a later option's
    training pool)."""
    ends: list[list[np.ndarray]] = [[] for _ in options]
    for outcome in measure_chain(domain, options, episodes, seed, start):
        for position, step in enumerate(outcome.steps):
            if step.success:
                ends[position].append(step.end_state)
    return [np.array(states) for states in ends]


def suffix_samples(outcomes: Sequence[ChainOutcome], position: int) -> tuple[np.ndarray, np.ndarray]:
    """From chain runs, the start features of the option at ``position`` in each run that reached it, and whether it
    and every option after it succeeded: what suffix feasibility (F_k) is fitted on."""
    reached = [o for o in outcomes if len(o.steps) > position]
    starts = np.array([o.steps[position].start_features for o in reached])
    return starts, np.array([o.success for o in reached], dtype=bool)
