"""Observations that grow at their end.

A domain may append inputs to its observation (the Kinova3 scenes added the object's up-axis) without
retiring the policies trained before: such a policy's observation space is the leading part of the new one,
so it runs on that part (:class:`~retread.skills.option.SB3Policy` slices it), a run resumes on the observation
it started with (:class:`LeadingObservation`), and a fine-tune widens it (:func:`widen_observation`) so training
can use the new inputs from a policy that, before it learns, acts exactly as it did.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np


def width(space) -> int | None:
    """The length of a flat Box observation; None for any other space."""
    if isinstance(space, gym.spaces.Box) and len(space.shape) == 1:
        return int(space.shape[0])
    return None


def is_leading_part(part, space) -> bool:
    """True if the flat Box ``part`` is the first dimensions of the flat Box ``space``, bounds and dtype included."""
    n, total = width(part), width(space)
    if n is None or total is None or n >= total or part.dtype != space.dtype:
        return False
    return bool(np.array_equal(part.low, space.low[:n]) and np.array_equal(part.high, space.high[:n]))


def leading_space(space, n: int) -> gym.spaces.Box:
    return gym.spaces.Box(space.low[:n], space.high[:n], dtype=space.dtype)


class LeadingObservation(gym.ObservationWrapper):
    """The env's observation cut to its first ``n`` values: what a policy trained before it grew sees."""

    def __init__(self, env, n: int):
        super().__init__(env)
        self.n = n
        self.observation_space = leading_space(env.observation_space, n)

    def observation(self, observation):
        return observation[: self.n]


def widen_observation(model, space):
    """``model`` (SB3, flat Box observations, MLP policy) rebuilt for ``space``, whose leading part its
    observation space is. The new inputs enter every network's first layer through zero weights, so actor and
    critics compute what they did before; the optimisers' moments start afresh (their shapes changed), the
    entropy coefficient and every other setting carry over."""
    import torch
    from stable_baselines3.common.save_util import recursive_getattr

    old = width(model.observation_space)
    extra = width(space) - old
    actions = int(np.prod(model.action_space.shape))
    state = model.policy.state_dict()
    for key, weight in state.items():
        # a first layer reads the observation, or the observation then the action (a Q-network): new columns go
        # right after the old observation's
        if key.endswith(".0.weight") and weight.ndim == 2 and weight.shape[1] in (old, old + actions):
            state[key] = torch.cat([weight[:, :old], weight.new_zeros(weight.shape[0], extra), weight[:, old:]], dim=1)
    variables = {name: recursive_getattr(model, name).data.clone() for name in model._get_torch_save_params()[1]}
    model.observation_space = space
    if hasattr(model, "replay_buffer"):
        model.replay_buffer = None  # an off-policy model keeps a buffer it has; this one is for the old width
    model._setup_model()  # networks, optimisers and replay buffer for the new width
    model.policy.load_state_dict(state)
    for name, value in variables.items():
        recursive_getattr(model, name).data.copy_(value)
    return model
