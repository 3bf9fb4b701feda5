"""Stable-Baselines3 checkpoints: atomic saves, loads that check file and spaces."""

from __future__ import annotations

import zipfile
from pathlib import Path

from retread.errors import RetreadError, did_you_mean
from retread.skills.io import atomic_path
from retread.skills.observation import is_leading_part, widen_observation


ALGORITHM_NAMES = ("SAC", "TD3", "PPO")


def algorithm(name: str):
    """The SB3 algorithm class called ``name`` (imported lazily: SB3 pulls in torch)."""
    if name not in ALGORITHM_NAMES:
        raise did_you_mean("algorithm", name, ALGORITHM_NAMES)
    import stable_baselines3

    return getattr(stable_baselines3, name)


def save_model(model, path: str | Path) -> Path:
    """Save an SB3 model (no replay buffer) atomically."""
    path = Path(path)
    with atomic_path(path) as tmp:
        # SB3 appends ".zip" to names without it; our temp name ends in .tmp
        model.save(tmp.with_suffix(".zip"))
        tmp.with_suffix(".zip").replace(tmp)
    return path


def check_spaces(path: Path, model, observation_space=None, action_space=None, regenerate: str = "") -> None:
    """Refuse the checkpoint at ``path`` if ``model`` was trained with other spaces than the env's (None: not
    checked). An observation space that is the leading part of the env's passes: the policy was trained before the
    observation grew at its end (:mod:`retread.skills.observation`)."""
    fix = f"; regenerate it with `{regenerate}`" if regenerate else ""
    for what, saved, expected in (("observation", model.observation_space, observation_space),
                                  ("action", model.action_space, action_space)):
        if what == "observation" and expected is not None and is_leading_part(saved, expected):
            continue
        if expected is not None and saved != expected:
            raise RetreadError(
                f"checkpoint {path} was trained with {what} space {saved}, but the env has {expected}: "
                f"it belongs to another domain or version{fix}"
            )


def load_model(path: str | Path, algo: str = "SAC", env=None, *, observation_space=None, action_space=None, regenerate: str = ""):
    """Load a checkpoint; a corrupt file or spaces that differ from the env's are clear errors. With ``env`` (to
    train on it), a model trained on the leading part of its observation is widened to all of it first."""
    path = Path(path)
    fix = f"; regenerate it with `{regenerate}`" if regenerate else ""
    algo_cls = algorithm(algo)
    if not path.exists():
        raise RetreadError(f"checkpoint {path} does not exist{fix}")
    try:
        model = algo_cls.load(path, env=None, device="cpu")
    except (zipfile.BadZipFile, EOFError, KeyError, ValueError, RuntimeError) as exc:
        raise RetreadError(f"checkpoint {path} is corrupt or not a {algo} model ({exc.__class__.__name__}){fix}") from None
    check_spaces(path, model, env.observation_space if env is not None else observation_space,
                 env.action_space if env is not None else action_space, regenerate)
    if env is not None:
        if is_leading_part(model.observation_space, env.observation_space):
            model = widen_observation(model, env.observation_space)
        model.set_env(env)
    return model
