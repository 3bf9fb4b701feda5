"""Kinova3 pick-and-place (paper section V.A): robosuite/MuJoCo, a cup, a target, five options.

Importing this package is cheap: the option predicates are pure numpy and
robosuite/MuJoCo are loaded only when a simulator is built
(:meth:`Kinova3Domain.make_simulator`). Importing it also registers the
Gymnasium ids ``retread/Kinova3PickPlace-{Reach,Grasp,Lift,Carry,Place}-v0``.
"""

from __future__ import annotations

import numpy as np

from retread.domains.base import Domain, Stager
from retread.domains.kinova3.options import LAYOUT, OPTION_NAMES, SPECS
from retread.domains.kinova3.options import facts as _facts
from retread.errors import choose
from retread.skills.option import OptionSpec

__all__ = ["Kinova3Domain", "GYM_IDS", "register_gym_envs"]


class Kinova3Domain(Domain):
    """Kinova Gen3 arm, green cup, green target; reach -> grasp -> lift -> carry -> place."""

    name = "kinova3"
    layout = LAYOUT
    option_names = OPTION_NAMES

    def make_simulator(self, seed: int | None = None):
        from retread.domains.kinova3.simulator import Kinova3Simulator

        return Kinova3Simulator(seed=seed)

    def spec(self, option: str) -> OptionSpec:
        return SPECS[choose("option", option, self.option_names)]

    def origin_stager(self, option: str) -> Stager:
        from retread.domains.kinova3.staging import ORIGIN_STAGERS

        return ORIGIN_STAGERS[choose("option", option, self.option_names)]

    def probe_stager(self, option: str) -> Stager:
        from retread.domains.kinova3.staging import PROBE_STAGERS

        return PROBE_STAGERS[choose("option", option, self.option_names)]

    def facts(self, features: np.ndarray) -> dict[str, bool]:
        return _facts(features)


# --- Gymnasium -------------------------------------------------------------------

GYM_IDS = {option: f"retread/Kinova3PickPlace-{option.capitalize()}-v0" for option in OPTION_NAMES}


def make_gym_env(option: str, **kwargs):
    """Gymnasium entry point: the option's :class:`~retread.domains.base.OptionEnv` (own-origin starts)."""
    return Kinova3Domain().make_env(option, **kwargs)


def register_gym_envs() -> None:
    import gymnasium as gym

    for option, env_id in GYM_IDS.items():
        if env_id not in gym.registry:
            gym.register(
                id=env_id,
                entry_point="retread.domains.kinova3:make_gym_env",
                kwargs={"option": option},
                disable_env_checker=False,
            )


register_gym_envs()
