"""Residual reuse (retread.skills.residual): the reused policy acts through its view, the residual corrects it."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from retread.domains import get_domain
from retread.domains.training import train_independent
from retread.errors import RetreadError
from retread.skills.residual import ResidualAction, ResidualEnv, ResidualPolicy


class _Recorder(gym.Env):
    """Observation: the step count in a 2-vector; records every action it is given."""

    observation_space = gym.spaces.Box(-10.0, 10.0, shape=(2,), dtype=np.float32)
    action_space = gym.spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t, self.actions = 0, []
        return self._obs(), {}

    def step(self, action):
        self.actions.append(np.array(action))
        self.t += 1
        return self._obs(), 0.0, False, self.t >= 3, {}

    def _obs(self):
        return np.array([self.t, -self.t], dtype=np.float32)


def _swap_view(observation):
    """The base sees the observation reversed; its action comes back negated."""
    return observation[::-1].copy(), lambda action: -action


def _base(seen):
    return np.array([0.1 * seen[0], 0.5])


def test_the_reused_policy_acts_through_its_view_and_the_residual_is_scaled_on_top():
    action = ResidualAction(_base, _swap_view, scale=[1.0, 0.0])
    obs = np.array([2.0, -3.0])  # the base sees (-3, 2): it acts (-0.3, 0.5), which comes back as (0.3, -0.5)
    np.testing.assert_allclose(action(obs, [0.0, 0.0]), [0.3, -0.5])
    np.testing.assert_allclose(action(obs, [0.2, 1.0]), [0.5, -0.5])  # the second dimension is not corrected
    np.testing.assert_allclose(action(obs, [1.0, 0.0]), [1.0, -0.5])  # clipped to the action bounds


def test_the_env_steps_with_the_corrected_action_of_the_current_observation():
    action = ResidualAction(_base, _swap_view, scale=[0.5, 0.5])
    env = ResidualEnv(_Recorder(), action)
    obs, _ = env.reset(seed=0)
    expected = []
    for correction in ([0.0, 0.0], [1.0, -1.0], [-0.4, 0.2]):
        expected.append(action(obs, correction))
        obs, *_ = env.step(np.array(correction))
    np.testing.assert_allclose(env.unwrapped.actions, expected)


def test_the_deployed_policy_is_the_trained_one_in_its_env():
    class Residual:
        model = "the SB3 model"

        def __call__(self, observation):
            return np.array([observation[0] * 0.01, 0.0])

    action = ResidualAction(_base, _swap_view, scale=[1.0, 1.0])
    policy = ResidualPolicy(action, Residual())
    obs = np.array([4.0, -1.0])
    np.testing.assert_allclose(policy(obs), action(obs, [0.04, 0.0]))
    assert policy.model == "the SB3 model"  # what space checks read


def test_a_residual_needs_a_reused_policy_and_a_domain_view():
    kinematic = get_domain("kinematic")
    with pytest.raises(RetreadError, match="--reuse"):
        train_independent(kinematic, "reach", residual=True, publish_to_zoo=False)
    with pytest.raises(RetreadError, match="drop --residual"):
        kinematic.residual_view(get_domain("kinova3"), "reach")
    with pytest.raises(RetreadError, match="no view"):
        get_domain("kinova3-door").residual_view(get_domain("kinova3"), "grasp")


def test_a_residual_entry_refuses_a_reused_policy_that_changed_since():
    from retread.domains.training import deployed_policy
    from retread.skills.zoo import ZooEntry

    door = get_domain("kinova3-door")
    manifest = {"residual": {"cup_observation": [0.0] * 59, "max_turn_deg": 20.0, "scale": [0.0] * 7},
                "reused_from": {"domain": "kinova3", "option": "reach", "model.zip": "0" * 64},
                "command": "retread train reach --domain kinova3-door --reuse kinova3 --residual"}
    with pytest.raises(RetreadError, match="has changed since.*--residual"):
        deployed_policy(door, ZooEntry(door.zoo_dir / "reach", manifest), policy=None, spaces=None)


def test_a_residual_job_is_marked_so_and_a_residual_entry_is_never_warm_started(monkeypatch):
    import retread.domains.training as training
    from retread.domains.training import option_job, residual_job, warm_start_model
    from retread.skills.zoo import ZooEntry

    kinematic = get_domain("kinematic")
    monkeypatch.setattr(training, "_residual_action", lambda *args: ResidualAction(_base, _swap_view, [1.0, 1.0]))
    assert residual_job(kinematic, option_job(kinematic, "reach"), {}, kinematic, None).residual
    entry = ZooEntry(kinematic.zoo_dir / "reach", {"residual": {}, "reused_from": {"domain": "kinova3", "option": "reach"}})
    with pytest.raises(RetreadError, match="residual correction of kinova3's reach.*reuse it with --residual"):
        warm_start_model(entry, "reuse it with --residual")


def test_a_run_keeps_the_view_settings_it_started_with(tmp_path):
    from retread.domains.training import residual_settings

    class Door:
        calls = 0

        def residual_view(self, source, option):
            Door.calls += 1
            return {"drawn": Door.calls}

    first = residual_settings(Door(), None, "reach", tmp_path)
    assert residual_settings(Door(), None, "reach", tmp_path) == first == {"drawn": 1}  # not drawn again


def test_a_residual_starts_only_from_a_gaussian_sac_policy():
    from stable_baselines3 import SAC, TD3

    from retread.skills.residual import start_at_zero

    with pytest.raises(RetreadError, match="use_sde"):
        start_at_zero(TD3("MlpPolicy", _Recorder(), policy_kwargs={"net_arch": [8]}), -2.0)
    with pytest.raises(RetreadError, match="use_sde"):
        start_at_zero(SAC("MlpPolicy", _Recorder(), use_sde=True, policy_kwargs={"net_arch": [8]}), -2.0)
