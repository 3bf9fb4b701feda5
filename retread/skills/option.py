"""The option (skill) type: policy + INIT + TERM + maintenance + reward + horizon.

An :class:`OptionSpec` is what a domain declares: the conditions and reward of
``reach(cup)`` or ``carry(cup, target)``, written once as predicates over a
:class:`~retread.skills.features.FeatureView` so that training, the oracle, the
planner's state abstraction and the executor all use the same definition.
An :class:`Option` binds a spec to a trained policy.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Protocol, runtime_checkable

import numpy as np

from retread.skills.features import FeatureView
from retread.skills.observation import width

Predicate = Callable[[FeatureView], "np.ndarray | bool"]
Shaping = Callable[[FeatureView], "np.ndarray | float"]

TERM_BONUS = 1000.0  # paper eq. 1: reward when TERM holds


@dataclass(frozen=True)
class OptionSpec:
    """A parameterised goal skill.

    ``distance`` returns the distance (metres) of the paper's reward
    ``-tanh(shaping_scale * dist)^2`` (eq. 1; ``shaping_scale`` turns metres
    into the range where tanh still has slope); the env adds
    :data:`TERM_BONUS` when ``term`` holds. ``progress_weight`` adds the
    potential-based term ``progress_weight * (dist_before - dist_after)``
    (Ng et al. 1999), which leaves the optimal policy unchanged but gives a
    signal at every distance, where tanh^2 is flat both far away and close in.
    ``maintain`` defaults to ``init`` (the paper's goal skills). ``training_constraint``, if given, holds
    the option's training and convergence episodes to more than its definition: a step that breaks it ends
    the episode as a violation there (``"careless"``), while the option's recorded sets, measurements and
    plans still judge it by INIT, TERM and maintenance alone, so what the zoo recorded stays valid. It is for
    a success reached by luck that the reward would otherwise teach (Kinova3 place letting go in the air).
    """

    name: str
    params: tuple[str, ...]
    init: Predicate
    term: Predicate
    distance: Shaping
    horizon: int
    maintain: Predicate | None = None
    description: str = ""
    training_constraint: Predicate | None = None
    shaping_scale: float = 1.0
    progress_weight: float = 0.0

    def holds(self, condition: str, features: FeatureView) -> np.ndarray:
        predicate = {"init": self.init, "term": self.term, "maintain": self.maintain or self.init}[condition]
        return np.asarray(predicate(features), dtype=bool)

    @property
    def signature(self) -> str:
        return f"{self.name}({', '.join(self.params)})"


@runtime_checkable
class Policy(Protocol):
    def __call__(self, observation: np.ndarray) -> np.ndarray: ...


class SB3Policy:
    """A Stable-Baselines3 model used deterministically, on the leading part of the observation it was trained on
    (:mod:`retread.skills.observation`)."""

    def __init__(self, model):
        self.model = model
        self.width = width(model.observation_space)

    def __call__(self, observation: np.ndarray) -> np.ndarray:
        if self.width is not None:
            observation = np.asarray(observation)[..., : self.width]
        action, _ = self.model.predict(observation, deterministic=True)
        return action


@dataclass
class Option:
    """A spec bound to a trained policy, with where its checkpoint came from."""

    spec: OptionSpec
    policy: Policy
    observation_space: object = None
    action_space: object = None
    source: dict = field(default_factory=dict)  # manifest of the checkpoint, if any

    @property
    def name(self) -> str:
        return self.spec.name
