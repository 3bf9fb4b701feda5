"""Hyperparameters: one YAML per domain, keyed by option, with a ``default:`` block.

rl-baselines3-zoo style. ``resolve`` merges ``default`` with the option's block
(option keys win, nested dicts merged) and validates the keys and values, so a
typo is an error rather than a silently ignored setting; the keys inside
``algo_kwargs``/``policy_kwargs``/``finetune_kwargs``/``residual_kwargs`` are checked against SB3's
signatures when a run starts (:meth:`TrainConfig.check_kwargs`; predict-only
never imports SB3). The resolved dict is saved next to every checkpoint.
"""

from __future__ import annotations

import inspect
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import ClassVar

import yaml

from retread.errors import MAX_EPISODES, MAX_SEED, MAX_STEPS, RetreadError, did_you_mean, finite, whole

# the settings a warm start applies on top of algo_kwargs (see TrainConfig.finetune_kwargs); critic_warmup is ours:
# the first that many steps of a warm start update the critics only, the policy acting as it was
FINETUNED = ("learning_starts", "learning_rate", "critic_warmup")
# ours among residual_kwargs (see TrainConfig.residual_kwargs): the log std the correction's policy starts with
INITIAL_LOG_STD = "initial_log_std"
# SB3 constructor arguments the trainer sets itself: in algo_kwargs they would collide with its own
_SET_BY_TRAINER = {"self", "policy", "env", "seed", "verbose", "device", "tensorboard_log", "policy_kwargs", "_init_setup_model"}
_SET_BY_ALGORITHM = {"self", "observation_space", "action_space", "lr_schedule"}
# range of every scalar setting
_RANGES = {
    "total_steps": (whole, 1, MAX_STEPS), "seed": (whole, 0, MAX_SEED), "eval_every": (whole, 1, MAX_STEPS),
    "eval_episodes": (whole, 1, MAX_EPISODES), "confirm_episodes": (whole, 1, MAX_EPISODES),
    "success_threshold": (finite, 0.0, 1.0), "checkpoint_every": (whole, 1, MAX_STEPS),
    "result_episodes": (whole, 1, MAX_EPISODES), "probe_episodes": (whole, 0, MAX_EPISODES),
    "torch_threads": (whole, 1, 1024), "n_envs": (whole, 1, 1024), "reward_scale": (finite, 1e-9, 1e9),
    "failure_penalty": (finite, 0.0, 1e9), "broad_start_fraction": (finite, 0.0, 1.0),
}


@dataclass
class TrainConfig:
    algo: str = "SAC"
    total_steps: int = 200_000
    seed: int = 0
    eval_every: int = 5_000  # env steps between convergence checks
    eval_episodes: int = 50
    confirm_episodes: int = 200  # a passing check is confirmed on this many episodes
    success_threshold: float = 0.95
    checkpoint_every: int = 10_000
    result_episodes: int = 1_000  # rollouts of the converged policy that form the result set
    probe_episodes: int = 1_000  # rollouts from the broad INIT sampler, for the competence model
    torch_threads: int = 1
    n_envs: int = 1  # envs stepped per update: cheap simulators trade samples for wall time
    # SAC's reward-scale hyperparameter (Haarnoja et al. 2018): the learner sees reward * reward_scale.
    # The option's reward itself (paper eq. 1, +1000 at TERM) is unchanged and so is what counts as success.
    reward_scale: float = 1.0
    # what the learner loses, beyond the option's reward, on a step that ends the episode in a violation (0: the
    # paper's reward, where failing costs only the bonus not earned). With a discount below 1 a sure success a few
    # steps later is worth less than a gamble now: Kinova3 place learned to drop the cup from ~10 cm and tipped 1 in 5
    failure_penalty: float = 0.0
    # share of an independent option's training episodes started from its probe stager (broad INIT) instead of its
    # origin: a far origin (door reach: home, ~50 cm from the lever) rarely ends near TERM early in training, so the
    # last centimetres are seldom seen; convergence and the result set are still judged from the origin alone, and the
    # origin set holds every start it trained from, probes included (O_j: where it was really trained to start)
    broad_start_fraction: float = 0.0
    algo_kwargs: dict = field(default_factory=dict)
    policy_kwargs: dict = field(default_factory=dict)
    # on top of algo_kwargs when the run warm-starts from a trained policy (origin-finetune): a random
    # warm-up and the from-scratch learning rate were measured to wreck a good policy within 4 000 steps
    finetune_kwargs: dict = field(default_factory=dict)
    # on top of algo_kwargs when the policy learns a correction to a reused one (retread train --residual): its mean
    # starts at zero, so the reused policy acts as it is, and SAC's own start (uniform random actions, then noise of
    # std ~1) would shake a policy that already brings the hand most of the way; initial_log_std sets that noise
    residual_kwargs: dict = field(default_factory=dict)
    source: ClassVar[str] = "hyperparameters"  # where the settings came from, for errors (set by from_dict)

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict, source: str = "config") -> "TrainConfig":
        known = {f.name for f in fields(cls)}
        for key, value in data.items():
            if key not in known:
                raise RetreadError(f"{source}: {did_you_mean('setting', key, known)}")
            if key in _RANGES:
                check, low, high = _RANGES[key]
                check(f"{source}: {key}", value, low, high)
            elif not isinstance(value, str if key == "algo" else dict):  # the *_kwargs are mappings
                raise RetreadError(f"{source}: {key} must be {'a name' if key == 'algo' else 'a mapping of settings'}, got {value!r}")
        if "critic_warmup" in data.get("finetune_kwargs", {}):  # SB3 checks its own settings, this one is ours
            whole(f"{source}: finetune_kwargs: critic_warmup", data["finetune_kwargs"]["critic_warmup"], 0, MAX_STEPS)
        if INITIAL_LOG_STD in data.get("residual_kwargs", {}):  # inside SAC's clip of its log std, [-20, 2]
            finite(f"{source}: residual_kwargs: {INITIAL_LOG_STD}", data["residual_kwargs"][INITIAL_LOG_STD], -10.0, 1.0)
        config = cls(**data)
        config.source = source
        return config

    def check_kwargs(self) -> None:
        """Every key inside algo_kwargs, policy_kwargs, finetune_kwargs and residual_kwargs must be one SB3 (or the
        warm start, or the residual) takes."""
        from retread.skills.checkpoint import algorithm

        algo = algorithm(self.algo)
        constructor = set(inspect.signature(algo).parameters) - _SET_BY_TRAINER
        valid = {
            "algo_kwargs": constructor,
            "policy_kwargs": set(inspect.signature(algo.policy_aliases["MlpPolicy"]).parameters) - _SET_BY_ALGORITHM,
            "finetune_kwargs": set(FINETUNED),
            "residual_kwargs": constructor | {INITIAL_LOG_STD},
        }
        for block, names in valid.items():
            for key in getattr(self, block):
                if key not in names:
                    where = f" ({key} belongs in residual_kwargs)" if key == INITIAL_LOG_STD else ""
                    raise RetreadError(f"{self.source}: {block}: {did_you_mean(f'{self.algo} setting', key, names)}{where}")


def _merge(base: dict, override: dict) -> dict:
    out = dict(base)
    for key, value in override.items():
        out[key] = _merge(out[key], value) if isinstance(value, dict) and isinstance(out.get(key), dict) else value
    return out


def load_yaml(path: Path) -> dict:
    try:
        data = yaml.safe_load(Path(path).read_text())
    except FileNotFoundError:
        raise RetreadError(f"hyperparameter file {path} does not exist") from None
    except yaml.YAMLError as exc:
        where = getattr(exc, "problem_mark", None)
        line = f" at line {where.line + 1}" if where else ""
        raise RetreadError(f"hyperparameter file {path} is not valid YAML{line}: fix it or restore it from git") from None
    if not isinstance(data, dict):
        raise RetreadError(f"hyperparameter file {path} must map option names to settings")
    return data


def resolve(path: Path, option: str, **overrides) -> TrainConfig:
    data = load_yaml(path)
    block = data.get(option) or {}
    merged = _merge(data.get("default") or {}, block)
    merged = _merge(merged, {k: v for k, v in overrides.items() if v is not None})
    return TrainConfig.from_dict(merged, source=f"{path} [{option}]")
