"""Residual reuse: a policy trained on another task acts through a *view* of this one, and a new policy learns
only the correction (residual policy learning, Silver et al. 2018; Johannink et al. 2019).

A view maps this task's observation to what the reused policy expects to see, and that policy's action back to
this task's action. The agent that trains sees this task's observation and outputs a correction, scaled per
action dimension and added to the mapped action: what the reused policy already does right (for the Kinova3
door, bring the hand to the grasp point) costs no samples, and the agent learns what it never did (turning the
hand to the lever). The correction's policy starts at zero (:func:`start_at_zero`): once SAC's uniform random
warm-up (a short one, ``residual_kwargs``) is over, the reused policy acts as it is and the noise explores around it.
"""

from __future__ import annotations

from typing import Callable, Protocol

import gymnasium as gym
import numpy as np

from retread.errors import RetreadError
from retread.skills.option import Policy


class View(Protocol):
    def __call__(self, observation: np.ndarray) -> tuple[np.ndarray, Callable[[np.ndarray], np.ndarray]]:
        """(the reused policy's observation, the map from its action to this task's action), for one observation."""


class ResidualAction:
    """The action of the reused policy seen through ``view``, plus ``scale`` times a correction, clipped to [-1, 1]."""

    def __init__(self, base: Policy, view: View, scale):
        self.base, self.view = base, view
        self.scale = np.asarray(scale, dtype=np.float64)

    def __call__(self, observation: np.ndarray, correction: np.ndarray) -> np.ndarray:
        seen, to_task = self.view(np.asarray(observation))
        action = to_task(np.asarray(self.base(seen), dtype=np.float64))
        return np.clip(action + self.scale * np.asarray(correction, dtype=np.float64), -1.0, 1.0)


class ResidualPolicy:
    """The deployed policy: the reused one through its view, corrected by the trained ``residual``."""

    def __init__(self, action: ResidualAction, residual: Policy):
        self.action, self.residual = action, residual

    @property
    def model(self):
        """The trained part's SB3 model (its spaces are the task's: the checks of a plain policy apply)."""
        return self.residual.model

    def __call__(self, observation: np.ndarray) -> np.ndarray:
        return self.action(observation, self.residual(observation))


def start_at_zero(model, log_std: float | None) -> None:
    """Make a new SAC ``model``'s policy output a zero correction, with ``log_std`` (None: SB3's own start) as the
    log std of its noise at every state: it first acts as the reused policy does, and explores around it."""
    import torch

    actor = model.actor
    if not all(isinstance(getattr(actor, layer, None), torch.nn.Linear) for layer in ("mu", "log_std")):
        raise RetreadError(f"a residual starts from a SAC policy without gSDE (use_sde); this one is "
                           f"{type(model).__name__}: set algo: SAC and leave use_sde out of its settings")
    with torch.no_grad():
        actor.mu.weight.zero_()
        actor.mu.bias.zero_()
        if log_std is not None:
            actor.log_std.weight.mul_(0.01)  # nearly the same noise at every state at first; it learns its own
            actor.log_std.bias.fill_(log_std)


class ResidualEnv(gym.Wrapper):
    """The env a residual trains in: its action is the correction, and the reused policy acts underneath."""

    def __init__(self, env, action: ResidualAction):
        super().__init__(env)
        self.action = action
        self._observation = None

    def reset(self, **kwargs):
        self._observation, info = self.env.reset(**kwargs)
        return self._observation, info

    def step(self, correction):
        result = self.env.step(self.action(self._observation, correction))
        self._observation = result[0]
        return result
