"""Training tasks of the result methods: end where the downstream option can start.

All keep the upstream option's TERM as part of success (it must still do its
job) and change where it should finish:

- :class:`GoalPoseTask` (RM-Centroid / RM-Median / RM-Density, paper eqs. 2-4):
  reward -10 tanh(d)^2, d = ||p_goal - p|| + w (1 - |q . q_goal|), success when
  d <= 0.01 and TERM holds. Poses are the downstream option's *start pose*
  (the domain says in which frame, e.g. gripper relative to the cup), so a goal
  taken from one scene means the same thing in every other scene.
- :class:`SupportTask` (RM-Support, ours): success when TERM holds and the
  downstream competence model predicts success from here; shaping is the pose
  distance to the nearest origin sample where the downstream option succeeded.
- :class:`SuffixBonusTask` (RM-Suffix-finetune, ours): success is TERM, paid in
  proportion to the suffix feasibility F_k where the option ends; shaped as
  RM-Support toward the plan's downstream starts where F_k is high.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from retread.composability.distance import PoseIndex, pose_distance
from retread.composability.oracle import CompetenceModel, Embedding
from retread.domains.base import OptionTask
from retread.skills.features import FeatureView
from retread.skills.option import TERM_BONUS, OptionSpec

PoseFn = Callable[[FeatureView], tuple[np.ndarray, np.ndarray]]

RM_SCALE = 10.0  # paper eq. 2
RM_TOLERANCE = 0.01  # paper: success when the pose distance is at most 0.01


class GoalPoseTask(OptionTask):
    scale, asks_more_than_term = RM_SCALE, True

    def __init__(self, spec: OptionSpec, pose: PoseFn, goal_pos: np.ndarray, goal_quat: np.ndarray,
                 rotation_weight: float = 1.0, tolerance: float = RM_TOLERANCE):
        super().__init__(spec)
        self.shaping_scale = 1.0  # paper eq. 2 uses tanh(d) of the raw pose distance
        self.pose, self.goal_pos, self.goal_quat = pose, np.asarray(goal_pos), np.asarray(goal_quat)
        self.w, self.tolerance = rotation_weight, tolerance

    def distance(self, features) -> float:
        pos, quat = self.pose(features)
        return float(pose_distance(pos, quat, self.goal_pos, self.goal_quat, self.w))

    def success(self, features) -> bool:
        return bool(self.spec.term(features)) and self.distance(features) <= self.tolerance

    def describe(self) -> str:
        return f"goal-pose(tol={self.tolerance})"


class _NearestStartTask(OptionTask):
    """Shaping toward the nearest of a set of downstream start poses, and a competence-like model of where ending
    pays (``model.predict`` of the domain's embedding)."""

    scale = RM_SCALE

    def __init__(self, spec: OptionSpec, pose: PoseFn, embed: Embedding, model: CompetenceModel,
                 good_pos: np.ndarray, good_quat: np.ndarray, rotation_weight: float = 1.0):
        super().__init__(spec)
        self.shaping_scale = 1.0  # as the goal-pose task: tanh of the raw pose distance
        self.pose, self.embed, self.model = pose, embed, model
        self.index = PoseIndex(good_pos, good_quat, rotation_weight)

    def distance(self, features) -> float:
        pos, quat = self.pose(features)
        return float(self.index.knn(pos, quat, 1)[0][0, 0])

    def predicted(self, features) -> float:
        return float(self.model.predict(self.embed(features))[0])


class SupportTask(_NearestStartTask):
    asks_more_than_term = True

    def __init__(self, *args, min_competence: float = 0.9, **kwargs):
        super().__init__(*args, **kwargs)
        self.min_competence = min_competence

    def success(self, features) -> bool:
        return bool(self.spec.term(features)) and self.predicted(features) >= self.min_competence

    def describe(self) -> str:
        return f"support(competence>={self.min_competence})"


class SuffixBonusTask(_NearestStartTask):
    """Success is TERM, where a plan stops the option; it is worth TERM_BONUS x F_k there (``model`` is the suffix
    feasibility), so the option learns to end where the rest of the plan succeeds without a bar to clear first."""

    def success_bonus(self, features) -> float:
        return TERM_BONUS * self.predicted(features)

    def describe(self) -> str:
        return "suffix-bonus(TERM_BONUS x F_k)"
