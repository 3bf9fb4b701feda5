"""Hyperparameters small enough that a training run takes seconds (tests only)."""

from __future__ import annotations

from retread.domains.training import option_config


def tiny_config(domain, option, **overrides):
    # set after the YAML is read, so a test may use what no YAML may hold (success_threshold=2.0: never converges)
    config = option_config(domain, option)
    for key, value in overrides.items():
        if value is not None:  # as option_config treats an override of None
            setattr(config, key, value)
    config.eval_every, config.eval_episodes, config.confirm_episodes = 200, 2, 2
    config.checkpoint_every, config.result_episodes, config.probe_episodes = 200, 10, 10
    config.algo_kwargs = {**config.algo_kwargs, "learning_starts": 100, "buffer_size": 2000, "batch_size": 32}
    config.policy_kwargs = {"net_arch": [16, 16]}
    return config
