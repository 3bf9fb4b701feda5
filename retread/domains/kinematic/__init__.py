"""A fast kinematic tabletop pick-and-place domain (pure Python/numpy, no MuJoCo).

It exists to reproduce, in minutes, the paper's phenomenon: options that are
*connected* (TERM_i implies INIT_j) but not *composable* (option i's result set
is not inside option j's origin set), for tests and demos.

The modules follow the Kinova3 domain's layout (:mod:`retread.domains.kinova3`), the template for a new domain:
:mod:`.constants` (the world's numbers), :mod:`.options` (the feature layout and the options' predicates),
:mod:`.simulator` (the physics, observation and state), :mod:`.staging` (origin and probe stagers) and this
module's :class:`KinematicDomain`, which ties them together.
"""

from __future__ import annotations

import numpy as np

from retread.domains.base import Domain, Stager
from retread.domains.kinematic.options import (
    CONTENTS,
    CUP_TARGET_YAW,
    CUP_X,
    CUP_Z,
    EE_CUP_YAW,
    EE_X,
    FACTS,
    GRASPED,
    GRIPPER,
    LAYOUT,
    OPTION_NAMES,
    SPECS,
    TARGET_X,
    TIPPED,
)
from retread.domains.kinematic.simulator import KinematicSimulator
from retread.domains.kinematic.staging import ORIGIN_STAGERS, PROBE_STAGERS
from retread.errors import choose
from retread.skills.features import FeatureView
from retread.skills.option import OptionSpec

__all__ = ["KinematicDomain"]


def _yaw_quat(angle: np.ndarray) -> np.ndarray:
    """wxyz quaternions of rotations by ``angle`` about z."""
    half = 0.5 * np.asarray(angle, dtype=np.float64)
    return np.column_stack([np.cos(half), np.zeros_like(half), np.zeros_like(half), np.sin(half)])


class KinematicDomain(Domain):
    """Reach, grasp, lift, carry, place a cup on a kinematic tabletop."""

    name = "kinematic"
    summary = "fast numpy, for tests and demos"
    layout = LAYOUT
    option_names = OPTION_NAMES

    def make_simulator(self, seed: int | None = None) -> KinematicSimulator:
        return KinematicSimulator(seed)

    def option_specs(self) -> dict[str, OptionSpec]:
        return SPECS

    def origin_stagers(self) -> dict[str, Stager]:
        return ORIGIN_STAGERS

    def probe_stagers(self) -> dict[str, Stager]:
        return PROBE_STAGERS

    def oracle_embedding(self, features: FeatureView) -> np.ndarray:
        """States relative to the objects: where the cup and target are on the table does not matter."""
        a = np.atleast_2d(features.array)
        rel_cup = a[:, EE_X:EE_X + 3] - a[:, CUP_X:CUP_X + 3]
        cup_to_target = a[:, CUP_X:CUP_X + 2] - a[:, TARGET_X:TARGET_X + 2]
        return np.column_stack([
            rel_cup, a[:, EE_CUP_YAW], a[:, GRIPPER], a[:, GRASPED], a[:, CUP_Z],
            cup_to_target, a[:, CUP_TARGET_YAW], a[:, TIPPED], a[:, CONTENTS],
        ])  # fmt: skip

    def start_pose(self, option: str, features: FeatureView) -> tuple[np.ndarray, np.ndarray]:
        """The pose a start of ``option`` is judged by, in the frame that matters to it.

        reach/grasp/lift: gripper relative to the cup, with the gripper-handle yaw;
        carry: the cup's position (its height is what carry cares about);
        place: the cup relative to the target, with the cup-slot yaw.
        """
        a = np.atleast_2d(features.array)
        choose("option", option, self.option_names)
        if option == "carry":
            return a[:, CUP_X:CUP_X + 3], _yaw_quat(np.zeros(len(a)))
        if option == "place":
            return a[:, CUP_X:CUP_X + 3] - a[:, TARGET_X:TARGET_X + 3], _yaw_quat(a[:, CUP_TARGET_YAW])
        return a[:, EE_X:EE_X + 3] - a[:, CUP_X:CUP_X + 3], _yaw_quat(a[:, EE_CUP_YAW])

    def facts(self, features: np.ndarray) -> dict[str, bool]:
        view = LAYOUT.view(features)
        if view.array.ndim == 1:
            return {name: bool(fn(view)) for name, fn in FACTS.items()}
        return {name: np.asarray(fn(view), dtype=bool) for name, fn in FACTS.items()}
