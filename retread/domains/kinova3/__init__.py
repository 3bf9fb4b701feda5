"""Kinova3 pick-and-place (paper section V.A): robosuite/MuJoCo, a cup, a target, five options.

Importing this package is cheap: the option predicates are pure numpy and
robosuite/MuJoCo are loaded only when a simulator is built
(:meth:`Kinova3Domain.make_simulator`). The Gymnasium ids
``retread/Kinova3PickPlace-{Reach,Grasp,Lift,Carry,Place}-v0`` are registered
by :mod:`retread.domains`.
"""

from __future__ import annotations

import numpy as np

from retread.domains.base import Domain, Stager
from retread.domains.kinova3.options import LAYOUT, OPTION_NAMES, SPECS, cup_axis_cos
from retread.domains.kinova3.options import facts as _facts
from retread.errors import choose
from retread.skills.option import OptionSpec

__all__ = ["Kinova3Domain"]


class Kinova3Domain(Domain):
    """Kinova Gen3 arm, green cup, green target; reach -> grasp -> lift -> carry -> place."""

    name = "kinova3"
    layout = LAYOUT
    option_names = OPTION_NAMES

    def make_simulator(self, seed: int | None = None):
        from retread.domains.kinova3.simulator import Kinova3Simulator

        return Kinova3Simulator(seed=seed)

    def option_specs(self) -> dict[str, OptionSpec]:
        return SPECS

    def origin_stagers(self) -> dict[str, Stager]:
        from retread.domains.kinova3.staging import ORIGIN_STAGERS  # loads robosuite

        return ORIGIN_STAGERS

    def probe_stagers(self) -> dict[str, Stager]:
        from retread.domains.kinova3.staging import PROBE_STAGERS  # loads robosuite

        return PROBE_STAGERS

    def facts(self, features: np.ndarray) -> dict[str, bool]:
        return _facts(features)

    def oracle_embedding(self, features) -> np.ndarray:
        """Gripper relative to the cup, cup relative to target and table, hand orientation, grip state, cup tilt.

        Tilt is cos(cup axis, up), not a quaternion component: the cup's w also changes with
        yaw, which place does not care about, so it would blur tilted starts with yawed ones.
        """
        ee, cup, target = (np.atleast_2d(features[k]) for k in ("ee_pos", "cup_pos", "target_pos"))
        table_z = np.atleast_1d(features["table_z"])
        return np.column_stack([
            ee - cup, np.atleast_2d(features["ee_quat"]), np.atleast_1d(features["gripper"]),
            np.atleast_1d(features["grasped"]), cup[:, 2] - table_z, (cup - target)[:, :2],
            np.atleast_1d(cup_axis_cos(features)), np.atleast_1d(features["context"]),
        ])  # fmt: skip

    def start_pose(self, option: str, features) -> tuple[np.ndarray, np.ndarray]:
        """reach: the absolute hand pose (as the paper); grasp/lift: the hand relative to the cup;
        carry: the cup's position above the table; place: the cup relative to the target."""
        choose("option", option, self.option_names)
        ee, cup, quat = (np.atleast_2d(features[k]) for k in ("ee_pos", "cup_pos", "ee_quat"))
        if option == "reach":
            return ee, quat
        if option == "carry":
            return cup - np.column_stack([np.zeros((len(cup), 2)), np.atleast_1d(features["table_z"])]), quat
        if option == "place":
            return cup - np.atleast_2d(features["target_pos"]), quat
        return ee - cup, quat
