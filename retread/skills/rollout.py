"""Run a policy in an option env for whole episodes, keeping what the sets need."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from retread.skills.features import FeatureLayout
from retread.skills.samples import SampleSet


@dataclass
class Episode:
    start_features: np.ndarray
    start_state: np.ndarray
    end_features: np.ndarray
    end_state: np.ndarray
    success: bool
    violation: str | None
    steps: int


def episode_from_info(info: dict) -> Episode:
    """Build an :class:`Episode` from the final-step ``info`` of an OptionEnv."""
    return Episode(
        info["start_features"],
        info["start_state"],
        info["features"],
        info["end_state"],
        bool(info["is_success"]),
        info.get("violation"),
        int(info["steps"]),
    )


def run_episode(env, policy, *, seed: int | None = None, options: dict | None = None) -> Episode:
    obs, _ = env.reset(seed=seed, options=options)
    while True:
        obs, _, terminated, truncated, info = env.step(policy(obs))
        if terminated or truncated:
            return episode_from_info(info)


def rollout(env, policy, episodes: int, seed: int) -> list[Episode]:
    """``episodes`` episodes; the env is seeded once so the run is reproducible."""
    out = [run_episode(env, policy, seed=seed)]
    out += [run_episode(env, policy) for _ in range(episodes - 1)]
    return out


def success_rate(episodes: list[Episode]) -> float:
    return float(np.mean([e.success for e in episodes])) if episodes else 0.0


SOURCE_CODES = {"train": 0, "eval": 1, "probe": 2, "result": 3, "practised": 4}  # practised: from an upstream's recorded ends


def without_sources(episodes: SampleSet, *sources: str) -> SampleSet:
    """``episodes`` less those recorded as any of ``sources`` (names of :data:`SOURCE_CODES`)."""
    return episodes.subset(~np.isin(episodes.extras["source"], [SOURCE_CODES[name] for name in sources]))


def episodes_set(
    episodes: list[Episode], *, source: str, option: str, domain: str, layout: FeatureLayout, seed: int | None
) -> SampleSet:
    """Start features -> outcome records: what the competence model and the forward map learn from."""
    n = len(episodes)
    return SampleSet(
        "episodes",
        option,
        domain,
        layout,
        np.array([e.start_features for e in episodes]).reshape(n, layout.size),
        None,
        {
            "end_features": np.array([e.end_features for e in episodes]).reshape(n, layout.size),
            "success": np.array([e.success for e in episodes], dtype=bool),
            "steps": np.array([e.steps for e in episodes], dtype=np.int32),
            "source": np.full(n, SOURCE_CODES[source], dtype=np.int8),
        },
        seed,
    )


def merge_sets(sets: list[SampleSet]) -> SampleSet:
    first = sets[0]
    states = None if any(s.states is None for s in sets) else np.concatenate([s.states for s in sets])
    return SampleSet(
        first.kind,
        first.option,
        first.domain,
        first.layout,
        np.concatenate([s.features for s in sets]),
        states,
        {k: np.concatenate([s.extras[k] for s in sets]) for k in first.extras},
        first.seed,
        dict(first.meta),
    )
