"""Observations that grow at their end: old policies run on the leading part, resume on it, and widen exactly."""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np
import pytest
import torch

from retread.domains import get_domain
from retread.domains.training import option_job
from retread.errors import RetreadError
from retread.skills.checkpoint import check_spaces, load_model
from retread.skills.observation import LeadingObservation, is_leading_part, widen_observation
from retread.skills.option import SB3Policy
from retread.skills.training import train
from tiny import tiny_config

EXTRA = 2  # values the grown observation appends


class Grown(gym.ObservationWrapper):
    """The env with EXTRA values appended to its observation, as a domain that grew its observation would give."""

    def __init__(self, env):
        super().__init__(env)
        low, high = env.observation_space.low, env.observation_space.high
        self.observation_space = gym.spaces.Box(np.append(low, [-1.0] * EXTRA).astype(np.float32),
                                                np.append(high, [1.0] * EXTRA).astype(np.float32), dtype=np.float32)

    def observation(self, observation):
        return np.append(observation, np.linspace(-0.5, 0.5, EXTRA)).astype(np.float32)


def config(steps: int):
    # never converges, so every run uses its whole budget and stops at a checkpoint
    return tiny_config(get_domain("kinematic"), "lift", total_steps=steps, success_threshold=2.0, seed=3)


def grown(job):
    return dataclasses.replace(job, make_env=lambda kind: Grown(job.make_env(kind)))


@pytest.fixture
def job():
    return option_job(get_domain("kinematic"), "lift")


def test_leading_part_is_the_first_dimensions_with_their_bounds():
    space = gym.spaces.Box(np.array([-1, -2, -3], np.float32), np.array([1, 2, 3], np.float32))
    assert is_leading_part(gym.spaces.Box(np.array([-1, -2], np.float32), np.array([1, 2], np.float32)), space)
    assert not is_leading_part(space, space)  # the same space is not a part of itself
    assert not is_leading_part(gym.spaces.Box(np.array([-1, -9], np.float32), np.array([1, 2], np.float32)), space)
    env = LeadingObservation(Grown(gym.make("Pendulum-v1")), 3)
    assert env.observation_space == gym.make("Pendulum-v1").observation_space
    assert env.reset(seed=0)[0].shape == (3,)


def test_widened_model_acts_and_values_as_before(tmp_path, job):
    run = tmp_path / "run"
    train(job, config(300), run, progress=False, log=lambda _: None)
    narrow = load_model(run / "model.zip")
    wide_env = Grown(job.make_env("eval"))
    wide = widen_observation(load_model(run / "model.zip"), wide_env.observation_space)
    assert wide.observation_space == wide_env.observation_space

    observations = np.stack([wide_env.observation_space.sample() for _ in range(32)])
    np.testing.assert_allclose(wide.predict(observations, deterministic=True)[0],
                               narrow.predict(observations[:, :-EXTRA], deterministic=True)[0], atol=1e-6)
    actions = torch.as_tensor(np.stack([wide_env.action_space.sample() for _ in range(32)]))
    with torch.no_grad():
        for net in ("critic", "critic_target"):
            before = getattr(narrow.policy, net)(torch.as_tensor(observations[:, :-EXTRA]), actions)
            after = getattr(wide.policy, net)(torch.as_tensor(observations), actions)
            for q_before, q_after in zip(before, after):
                np.testing.assert_allclose(q_after.numpy(), q_before.numpy(), atol=1e-5)
    assert float(wide.log_ent_coef.detach()) == pytest.approx(float(narrow.log_ent_coef.detach()))
    # the narrow policy runs on the grown observation's leading part; a space it is no part of is refused
    assert np.allclose(SB3Policy(narrow)(observations[0]), SB3Policy(wide)(observations[0]), atol=1e-6)
    check_spaces(run / "model.zip", narrow, wide_env.observation_space)
    with pytest.raises(RetreadError, match="observation space"):
        check_spaces(run / "model.zip", wide, job.make_env("eval").observation_space)


def test_a_run_resumes_on_the_observation_it_started_with(tmp_path, job):
    run = tmp_path / "run"
    train(job, config(400), run, progress=False, log=lambda _: None)
    resumed = train(grown(job), config(700), run, resume=True, progress=False,
                    log=lambda _: None)
    assert resumed.steps == 700
    assert load_model(run / "model.zip").observation_space == job.make_env("eval").observation_space


def test_a_fine_tune_from_a_narrower_policy_widens_it(tmp_path, job):
    parent = tmp_path / "parent"
    train(job, config(300), parent, progress=False, log=lambda _: None)
    child = tmp_path / "child"
    result = train(dataclasses.replace(grown(job), warm_start=parent / "model.zip"),
                   config(300), child, progress=False, log=lambda _: None)
    assert result.steps == 300
    assert load_model(child / "model.zip").observation_space == Grown(job.make_env("eval")).observation_space
