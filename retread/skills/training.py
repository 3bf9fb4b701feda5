"""Train one option with Stable-Baselines3 until it converges, resumably.

The trainer is generic over Gymnasium envs that follow the OptionEnv info
contract (``is_success`` and, at episode end, ``start_features``,
``start_state``, ``features``, ``end_state``, ``steps``). ``make_env(purpose)``
builds the env for ``"train"``, ``"eval"`` (where convergence is judged: the
option's own origin, or the starts a repair must fix), ``"record"`` (where the
result set is rolled out: the same starts, the option run as a plan runs it)
and ``"probe"`` (broad INIT, for the competence model).

Run directory::

    config.yml            resolved hyperparameters
    checkpoint/           every checkpoint_every steps, one unit swapped in whole (io.atomic_dir): model.zip,
                          replay.pkl, origin.npz, episode.npz (how each env's episode in progress came about),
                          state.json and manifest.json (SHA-256 of the parts, checked on load)
    best/model.zip        best evaluated policy
    tb/                   TensorBoard logs
    model.zip origin.npz result.npz episodes.npz report.json   (when finished)

A checkpoint is taken between two SB3 updates, and a resume replays each env's
episode in progress, so a run killed at any point and resumed trains exactly as
if it had not stopped. A checkpoint without replay.pkl (committed to git, carried
between machines) resumes the policy, optimisers, step count, RNG state and
origin set, but an empty replay buffer: the run goes on, not as it would have.
"""

from __future__ import annotations

import functools
import json
import os
import random
import time
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import gymnasium as gym
import numpy as np
import yaml

from retread.errors import RetreadError
from retread.skills.checkpoint import algorithm, check_spaces, load_model, save_model
from retread.skills.config import INITIAL_LOG_STD, TrainConfig
from retread.skills.features import FeatureLayout
from retread.skills.io import (atomic_dir, exclusive_dir, recover_dir, sha256_file, write_bytes_atomic, write_json_atomic,
                               write_npz_atomic)
from retread.skills.observation import LeadingObservation, width
from retread.skills.option import Policy, SB3Policy
from retread.skills.residual import start_at_zero
from retread.skills.rollout import Episode, episodes_set, merge_sets, rollout, success_rate
from retread.skills.samples import SampleSet
from retread.stats import rate_with_interval


RESULT_SEED_OFFSET = 30_000  # apart from the eval (+10k) and confirmation (+20k) episode seeds
PROBE_SEED_OFFSET = 40_000  # and from the result set's
PRACTISED_SEED_OFFSET = 45_000  # and from the probes'
CHECKPOINT_PARTS = ("model.zip", "replay.pkl", "origin.npz", "episode.npz", "state.json")
# parts a checkpoint travels without (git keeps neither): the resume is then not exact, and says so
TRAVELS_WITHOUT = ("replay.pkl", "episode.npz")


class Judge(ABC):
    """An evaluation a job brings instead of rolling out its eval env. It may learn from what it sees (the suffix refit
    method refits F_k on the live runs it judges by), so its state is its own to keep with the run:
    :meth:`restore` brings it back to what it was at a checkpoint, which makes a resume exact."""

    @abstractmethod
    def __call__(self, policy: Policy, episodes: int, seed: int, steps: int) -> float:
        """The rate (or mean score) the convergence bar is judged on, from ``episodes`` runs seeded from ``seed``."""

    def restore(self, steps: int) -> None:
        """Forget what was learnt after ``steps`` (a resume from a checkpoint taken there)."""


@dataclass
class TrainingJob:
    """What to train: an env factory plus the names that go into the recorded sets."""

    option: str
    domain: str
    layout: FeatureLayout
    make_env: Callable[[str], object]
    warm_start: Path | None = None  # initialise the policy from this checkpoint (fine-tuning)
    # what an evaluation episode is worth toward the convergence bar (None: 1 if it succeeded, else 0); a result
    # method that grades where its option ends passes the grade, and its bar is then on the mean grade
    score: Callable[[Episode], float] | None = None
    judge: Judge | None = None  # judges convergence instead of the eval env's episodes (and their score)
    # the policy learns a correction to a reused one (retread.skills.residual): residual_kwargs apply, and the
    # correction starts at zero
    residual: bool = False

    def __post_init__(self):
        if self.residual and self.warm_start is not None:  # the correction starts at zero; a warm start would not
            raise RetreadError(f"{self.option}: a residual trains a new correction and cannot also warm-start from "
                               f"{self.warm_start}; drop one of the two")


@dataclass
class TrainResult:
    run_dir: Path
    converged: bool
    steps: int
    samples_to_convergence: int | None
    success: dict  # own-origin success of the kept policy: rate, low, high, n
    curve: list = field(default_factory=list)  # [(steps, eval success)]
    wall_time: float = 0.0

    @classmethod
    def from_run(cls, run_dir: Path) -> "TrainResult | None":
        """The result of a finished run in ``run_dir``, or None if it has not finished."""
        path = Path(run_dir) / "report.json"
        if not path.exists():
            return None
        r = json.loads(path.read_text())
        return cls(Path(run_dir), r["converged"], r["steps"], r["samples_to_convergence"], r["success"], r["curve"], r["wall_time_s"])


class _Recorder:
    """Start features/states of every training episode: the option's origin set."""

    def __init__(self, job: TrainingJob):
        self.job = job
        self.features: list[np.ndarray] = []
        self.states: list[np.ndarray] = []
        self.successes: list[bool] = []

    def add(self, info: dict) -> None:
        self.features.append(np.asarray(info["start_features"]))
        self.states.append(np.asarray(info["start_state"]))
        self.successes.append(bool(info["is_success"]))

    def to_set(self, seed: int) -> SampleSet:
        n = len(self.features)
        return SampleSet(
            "origin",
            self.job.option,
            self.job.domain,
            self.job.layout,
            np.array(self.features).reshape(n, self.job.layout.size),
            np.array(self.states).reshape(n, -1) if n else None,
            {"success": np.array(self.successes, dtype=bool)},
            seed,
        )

    def load(self, origin: SampleSet) -> None:
        self.features = list(origin.features)
        self.states = list(origin.states) if origin.states is not None else []
        self.successes = list(origin.extras["success"])

    def recent_success(self, window: int = 50) -> float:
        recent = self.successes[-window:]
        return float(np.mean(recent)) if recent else 0.0


class _FailurePenalty(gym.Wrapper):
    """The learner's reward minus ``penalty`` on the step a violation ends the episode (TrainConfig.failure_penalty)."""

    def __init__(self, env, penalty: float):
        super().__init__(env)
        self.penalty = penalty

    def step(self, action):
        observation, reward, terminated, truncated, info = self.env.step(action)
        if terminated and info.get("violation") is not None:
            reward -= self.penalty
        return observation, reward, terminated, truncated, info


class _EpisodeTape(gym.Wrapper):
    """How the env's current episode came about: its generator before the reset, the reset's seed and every
    action since. Replayed into a fresh env, it re-creates the episode in progress exactly (the envs are
    deterministic given their generator), which SB3's ``set_env`` would otherwise drop."""

    def __init__(self, env):
        super().__init__(env)
        self.rng, self.seed, self.actions = None, None, []

    def reset(self, *, seed=None, options=None):
        self.rng, self.seed, self.actions = self.env.unwrapped.rng_state(), seed, []
        return self.env.reset(seed=seed, options=options)

    def step(self, action):
        self.actions.append(np.array(action, dtype=np.float64))  # a copy: SB3 reuses its action buffer
        return self.env.step(action)

    def save(self) -> tuple[dict, np.ndarray]:
        return {"rng": self.rng, "seed": self.seed}, np.array(self.actions).reshape(len(self.actions), *self.action_space.shape)

    def replay(self, start: dict, actions: np.ndarray):
        """Re-run the recorded episode; returns the observation it is at."""
        self.env.unwrapped.set_rng_state(start["rng"])
        observation, _ = self.reset(seed=start["seed"])
        for action in actions:
            observation, *_ = self.step(action)
        return observation


def _save_tapes(path: Path, envs) -> None:
    starts, actions = zip(*(env.save() for env in envs))
    write_npz_atomic(path, starts=np.array(json.dumps(starts)), **{f"actions{i}": a for i, a in enumerate(actions)})


def _load_tapes(path: Path) -> list[tuple[dict, np.ndarray]]:
    with np.load(path) as data:
        starts = json.loads(str(data["starts"]))
        return [(start, data[f"actions{i}"]) for i, start in enumerate(starts)]


def has_checkpoint(run_dir: Path) -> bool:
    """Does ``run_dir`` hold a checkpoint (after undoing what a crash mid-swap left)?"""
    recover_dir(Path(run_dir) / "checkpoint")
    return (Path(run_dir) / "checkpoint" / "state.json").exists()


def read_checkpoint(folder: Path) -> dict:
    """The state of the checkpoint in ``folder``, once its manifest vouches for every part present."""
    fix = f"delete {folder} to train the run from the start, or restore it with `git checkout -- {folder}`"
    try:
        state = json.loads((folder / "state.json").read_text())
        manifest = json.loads((folder / "manifest.json").read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise RetreadError(f"checkpoint {folder} is unreadable ({exc.__class__.__name__}); {fix}") from None
    for name, digest in manifest.get("files", {}).items():
        file = folder / name
        if not file.exists() and name in TRAVELS_WITHOUT:
            continue
        if not file.exists() or sha256_file(file) != digest:
            problem = "is missing" if not file.exists() else "does not match its SHA-256 in manifest.json"
            raise RetreadError(f"checkpoint {folder}: {name} {problem} (a save was interrupted or a part replaced); {fix}")
    if manifest.get("steps") != state.get("steps"):
        raise RetreadError(f"checkpoint {folder} mixes two saves (state.json at step {state.get('steps')}, "
                           f"manifest.json at {manifest.get('steps')}); {fix}")
    return state


def _make_callback(trainer: "_Trainer"):
    from stable_baselines3.common.callbacks import BaseCallback

    class RetreadCallback(BaseCallback):
        """Records episode starts and evaluates for convergence after each step; checkpoints between updates."""

        def _on_step(self) -> bool:
            for done, info in zip(self.locals["dones"], self.locals["infos"]):
                if done:
                    trainer.recorder.add(info)
            return trainer.on_step(self.num_timesteps)

        def _on_rollout_start(self) -> None:
            trainer.on_rollout_start(self.model.num_timesteps)

    return RetreadCallback()


class _Trainer:
    def __init__(self, job: TrainingJob, config: TrainConfig, run_dir: Path, progress: bool, log: Callable[[str], None]):
        self.job, self.config, self.run_dir = job, config, Path(run_dir)
        self.progress, self.log = progress, log
        self.recorder = _Recorder(job)
        self.state = {"steps": 0, "curve": [], "best_success": -1.0, "converged_at": None, "last_eval": 0, "last_checkpoint": 0}
        self.eval_env = job.make_env("eval")
        self.started = time.time()
        self._bar = None

    # --- checkpoint ---------------------------------------------------------
    @property
    def checkpoint_dir(self) -> Path:
        return self.run_dir / "checkpoint"

    def save_checkpoint(self, model) -> None:
        """Everything the run is at this moment, staged in full and then swapped in as one unit."""
        steps = int(model.num_timesteps)
        self.state["steps"] = steps
        self.state["wall_time"] = self.state.get("wall_time", 0.0) + time.time() - self.started
        self.started = time.time()
        self.state["rng"] = _rng_state(model)
        with atomic_dir(self.checkpoint_dir) as folder:
            save_model(model, folder / "model.zip")
            model.save_replay_buffer(folder / "replay.pkl")
            self.recorder.to_set(self.config.seed).save(folder / "origin.npz")
            _save_tapes(folder / "episode.npz", model.get_env().envs)
            write_json_atomic(folder / "state.json", self.state)
            self.write_manifest(folder, steps, CHECKPOINT_PARTS)

    def write_manifest(self, folder: Path, steps: int, files: tuple[str, ...]) -> None:
        """How the policy in ``folder`` was made: option, seed, steps, config, SHA-256 of its files."""
        write_json_atomic(folder / "manifest.json", {
            "option": self.job.option, "domain": self.job.domain, "seed": self.config.seed, "steps": steps,
            "config": self.config.to_dict(), "files": {name: sha256_file(folder / name) for name in files},
        })

    def load_checkpoint(self):
        folder = self.checkpoint_dir
        state = read_checkpoint(folder)
        model = load_model(folder / "model.zip", self.config.algo)
        # a run resumes on the observation it started with, even if the domain's has grown since
        env = self._train_envs(width(model.observation_space))
        check_spaces(folder / "model.zip", model, env.observation_space, env.action_space)
        if model.n_envs != env.num_envs:
            raise RetreadError(f"checkpoint {folder} was taken with n_envs {model.n_envs}, the config now has "
                               f"{env.num_envs}: set n_envs back to {model.n_envs} to resume it")
        model.set_env(env, force_reset=False)  # keeps the saved last observation: the episodes are replayed below
        replay = folder / "replay.pkl"
        if replay.exists():
            model.load_replay_buffer(replay)
        else:
            # checkpoints carried between machines travel without their (large) replay buffer
            self.log(f"[{self.job.option}] {replay} is missing: resuming the policy with an empty replay buffer")
        self.recorder.load(SampleSet.load(folder / "origin.npz", kind="origin"))
        self.state = state
        if self.job.judge is not None:
            self.job.judge.restore(state["steps"])
        replayed = self._replay_episodes(model, folder / "episode.npz")
        if not replayed:
            model._last_obs = None  # SB3 resets the envs when learning starts
        _set_rng_state(model, state["rng"], envs=not replayed)
        return model

    def _replay_episodes(self, model, path: Path) -> bool:
        """Bring each env back into the episode it was in at the checkpoint; False where that cannot be done exactly."""
        if not path.exists():
            self.log(f"[{self.job.option}] {path} is missing: the episodes in progress start over")
            return False
        for i, (env, (start, actions)) in enumerate(zip(model.get_env().envs, _load_tapes(path))):
            observation = np.asarray(env.replay(start, actions), dtype=model._last_obs.dtype)
            if not np.array_equal(observation, model._last_obs[i]):
                self.log(f"[{self.job.option}] replaying env {i}'s episode in progress did not reproduce it: the episodes start over")
                return False
        return True

    # --- evaluation --------------------------------------------------------------
    def evaluate(self, model, episodes: int, seed: int, steps: int) -> float:
        if self.job.judge is not None:
            return self.job.judge(SB3Policy(model), episodes, seed, steps)
        played = rollout(self.eval_env, SB3Policy(model), episodes, seed)
        return success_rate(played) if self.job.score is None else float(np.mean([self.job.score(e) for e in played]))

    def on_step(self, steps: int) -> bool:
        # SB3 trains after this call: the update at step ``steps`` moves the policy only once the warm-up is over
        # (a policy loaded after it, by a resume, learns as loaded)
        if self.job.warm_start is not None and steps <= self.critic_warmup + 1:
            for parameter in self._model.actor.parameters():
                parameter.requires_grad_(steps > self.critic_warmup)
        if self._bar is not None:
            self._bar.update(self._task, completed=steps, success=self.recorder.recent_success())
        if steps - self.state["last_eval"] >= self.config.eval_every:
            return self.evaluate_for_convergence(steps)
        return True

    def on_rollout_start(self, steps: int) -> None:
        # Between two updates: the step's transition is stored and trained on (in on_step it is not yet), and an
        # evaluation at this step is already in the state, so the checkpoint resumes as if the run never stopped.
        if steps - self.state["last_checkpoint"] >= self.config.checkpoint_every:
            self.state["last_checkpoint"] = steps
            self.save_checkpoint(self._model)

    def evaluate_for_convergence(self, steps: int) -> bool:
        """Periodic evaluation from the own origin; False once converged (confirmed on more episodes)."""
        cfg, model = self.config, self._model
        self.state["last_eval"] = steps
        rate = self.evaluate(model, cfg.eval_episodes, cfg.seed + 10_000 + steps, steps)
        self.state["curve"].append([steps, rate])
        self.log(f"[{self.job.option}] step {steps}: eval {'success' if self.job.score is None else 'score'} {rate:.1%} "
                 f"over {cfg.eval_episodes} episodes")
        if rate > self.state["best_success"]:
            self.state["best_success"] = rate
            self.save_best(model, steps)
        if rate >= cfg.success_threshold:
            confirmed = self.evaluate(model, cfg.confirm_episodes, cfg.seed + 20_000 + steps, steps)
            # one decimal: 97.5 % of 200 would print as "98%" and read as a pass of the 98 % bar
            self.log(f"[{self.job.option}] confirm: {confirmed:.1%} over {cfg.confirm_episodes} episodes "
                     f"(bar {cfg.success_threshold:.1%})")
            if confirmed >= cfg.success_threshold:
                self.save_best(model, steps)
                self.state["converged_at"] = steps
                return False
        return True

    def save_best(self, model, steps: int) -> None:
        with atomic_dir(self.run_dir / "best") as folder:
            save_model(model, folder / "model.zip")
            self.write_manifest(folder, steps, ("model.zip",))

    # --- the run -----------------------------------------------------------------
    def run(self, resume: bool) -> TrainResult:
        cfg = self.config
        recover_dir(self.run_dir / "best")
        checkpointed = has_checkpoint(self.run_dir)
        if checkpointed and not resume:
            raise RetreadError(
                f"{self.run_dir} already holds a training checkpoint; pass --resume to continue it "
                "or choose another --run-dir (nothing was changed)"
            )
        report = self.run_dir / "report.json"
        if report.exists():
            done = json.loads(report.read_text())
            if done["converged"]:
                raise RetreadError(f"{self.run_dir} holds a converged run; choose another --run-dir to train again")
            if cfg.total_steps <= done["steps"]:
                raise RetreadError(
                    f"{self.run_dir} already used {done['steps']} steps without converging; "
                    f"pass --resume with --steps above {done['steps']} to continue it"
                )
        if checkpointed:
            model = self.load_checkpoint()
            self.log(f"[{self.job.option}] resumed at step {model.num_timesteps}")
        else:
            model = self._new_model(self._train_envs())
        # only now: a resume refused above leaves the run's files as they were
        write_bytes_atomic(self.run_dir / "config.yml", yaml.safe_dump(cfg.to_dict(), sort_keys=True).encode())
        self._model = model
        if not checkpointed and self.job.warm_start is not None:
            self.evaluate_for_convergence(0)  # the warm start as it is: the curve's first point, and done if it already works
        remaining = cfg.total_steps - int(model.num_timesteps)
        if self.state["converged_at"] is None and remaining > 0:
            self._learn(model, remaining)
            self.save_checkpoint(model)
        return self.finish(model)

    def _train_envs(self, observation_width: int | None = None):
        """The run's ``n_envs`` training envs; ``observation_width`` cuts their observation to the part a resumed
        policy was trained on."""
        from stable_baselines3.common.vec_env import DummyVecEnv

        return DummyVecEnv([functools.partial(self._train_env, observation_width)] * self.config.n_envs)

    def _train_env(self, observation_width: int | None):
        from gymnasium.wrappers import TransformReward
        from stable_baselines3.common.monitor import Monitor

        env = self.job.make_env("train")
        if observation_width is not None and observation_width < width(env.observation_space):
            env = LeadingObservation(env, observation_width)
        if self.config.failure_penalty:
            env = _FailurePenalty(env, self.config.failure_penalty)
        if self.config.reward_scale != 1.0:
            env = TransformReward(env, lambda r, scale=self.config.reward_scale: r * scale)
        return _EpisodeTape(Monitor(env))

    @property
    def critic_warmup(self) -> int:
        """Steps of a warm start that update the critics only. The parent's critics learned the parent's reward
        (no failure penalty, no bonus from the rest of the plan): updated at once, the policy follows their errors."""
        return int(self.config.finetune_kwargs.get("critic_warmup", 0))

    def _new_model(self, env):
        cfg = self.config
        algo = algorithm(cfg.algo)
        if self.job.warm_start is not None:
            model = load_model(self.job.warm_start, cfg.algo, env=env)
            model.set_random_seed(cfg.seed)
            model.tensorboard_log = str(self.run_dir / "tb")
            model.num_timesteps = 0  # this run's budget counts from here, not from the parent's steps
            tuning = {**cfg.algo_kwargs, **cfg.finetune_kwargs}
            model.learning_starts = int(tuning.get("learning_starts", model.learning_starts))
            model.learning_rate = tuning.get("learning_rate", model.learning_rate)
            model._setup_lr_schedule()  # the optimisers read their rate from this schedule at every update
            return model
        kwargs = dict(cfg.algo_kwargs)
        if self.job.residual:
            kwargs.update({k: v for k, v in cfg.residual_kwargs.items() if k != INITIAL_LOG_STD})
            if cfg.algo != "SAC" or kwargs.get("use_sde") or cfg.policy_kwargs.get("use_sde"):  # start_at_zero's layers
                raise RetreadError(f"{cfg.source}: a residual trains a SAC policy without gSDE: set algo: SAC and "
                                   "remove use_sde from its settings")
        try:
            model = algo(
                "MlpPolicy",
                env,
                seed=cfg.seed,
                verbose=0,
                device="cpu",
                tensorboard_log=str(self.run_dir / "tb"),
                # a copy: SB3 adds use_sde to the dict it is given, which would then reach the run's config.yml
                policy_kwargs=dict(cfg.policy_kwargs) or None,
                **kwargs,
            )
        except (TypeError, ValueError, AssertionError) as exc:  # the keys are checked: a value SB3 cannot use
            blocks = "algo_kwargs, policy_kwargs or residual_kwargs" if self.job.residual else "algo_kwargs or policy_kwargs"
            raise RetreadError(f"{cfg.source}: {cfg.algo} refused a value of {blocks} "
                               f"({exc.__class__.__name__}: {exc}); fix it in the file") from None
        if self.job.residual:
            start_at_zero(model, cfg.residual_kwargs.get(INITIAL_LOG_STD))
        return model

    def _learn(self, model, steps: int) -> None:
        callback = _make_callback(self)
        if not self.progress:
            model.learn(steps, callback=callback, reset_num_timesteps=False, tb_log_name="run")
            return
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, ProgressColumn, TextColumn, TimeRemainingColumn
        from rich.text import Text

        class StepsPerSecond(ProgressColumn):
            def render(self, task):
                return Text(f"{task.speed or 0:.0f} steps/s")

        columns = [
            TextColumn(f"train {self.job.option}"),
            BarColumn(),
            MofNCompleteColumn(),
            StepsPerSecond(),
            TextColumn("success {task.fields[success]:.0%}"),
            TimeRemainingColumn(),
        ]
        with Progress(*columns, transient=False) as bar:
            self._bar = bar
            self._task = bar.add_task("train", total=self.config.total_steps, completed=model.num_timesteps, success=0.0)
            model.learn(steps, callback=callback, reset_num_timesteps=False, tb_log_name="run")
        self._bar = None

    def finish(self, model) -> TrainResult:
        cfg, job = self.config, self.job
        best_path = self.run_dir / "best" / "model.zip"
        kept = load_model(best_path, cfg.algo) if best_path.exists() else model
        policy = SB3Policy(kept)
        save_model(kept, self.run_dir / "model.zip")
        self.write_manifest(self.run_dir, int(model.num_timesteps), ("model.zip",))

        self.log(f"[{job.option}] rolling out {cfg.result_episodes} result episodes and {cfg.probe_episodes} probe episodes")
        results = result_episodes(job, policy, cfg.result_episodes, cfg.seed)
        if not self.recorder.features:  # a warm start that worked before any training episode: it ran from these
            for episode in results:
                self.recorder.add({"start_features": episode.start_features, "start_state": episode.start_state,
                                   "is_success": episode.success})
        self.recorder.to_set(cfg.seed).save(self.run_dir / "origin.npz")
        result_set_of(job, results, cfg.seed).save(self.run_dir / "result.npz")
        parts = [episodes_set(results, source="result", option=job.option, domain=job.domain, layout=job.layout, seed=cfg.seed)]
        if cfg.probe_episodes:
            parts.append(probe_set(job, policy, cfg.probe_episodes, cfg.seed))
        merge_sets(parts).save(self.run_dir / "episodes.npz")

        success = rate_with_interval([e.success for e in results])
        wall = self.state.get("wall_time", 0.0) + time.time() - self.started
        converged = self.state["converged_at"] is not None
        report = {
            "option": job.option,
            "domain": job.domain,
            "converged": converged,
            "steps": int(model.num_timesteps),
            "samples_to_convergence": self.state["converged_at"],
            "success": success,
            "curve": self.state["curve"],
            "wall_time_s": wall,
            "config": cfg.to_dict(),
        }
        write_json_atomic(self.run_dir / "report.json", report)
        self.eval_env.close()
        return TrainResult(self.run_dir, converged, int(model.num_timesteps), self.state["converged_at"], success, self.state["curve"], wall)


def result_episodes(job: TrainingJob, policy, episodes: int, seed: int) -> list[Episode]:
    """``episodes`` rollouts of ``policy`` from where it is judged, run as a plan runs it: its result set."""
    env = job.make_env("record")
    try:
        return rollout(env, policy, episodes, seed=seed + RESULT_SEED_OFFSET)
    finally:
        env.close()


def result_set_of(job: TrainingJob, results: list[Episode], seed: int) -> SampleSet:
    """The result set of ``results``: each end state and features, whether it succeeded and where it started."""
    return SampleSet(
        "result",
        job.option,
        job.domain,
        job.layout,
        np.array([e.end_features for e in results]),
        np.array([e.end_state for e in results]),
        {"success": np.array([e.success for e in results], dtype=bool),
         "start_features": np.array([e.start_features for e in results])},
        seed,
    )


def probe_set(job: TrainingJob, policy, episodes: int, seed: int) -> SampleSet:
    """``episodes`` rollouts of ``policy`` from the job's broad INIT sampler: where the competence model learns."""
    env = job.make_env("probe")
    try:
        probes = rollout(env, policy, episodes, seed=seed + PROBE_SEED_OFFSET)
    finally:
        env.close()
    return episodes_set(probes, source="probe", option=job.option, domain=job.domain, layout=job.layout, seed=seed)


def _rng_state(model) -> dict:
    import torch

    _, keys, pos, has_gauss, gauss = np.random.get_state()
    return {
        "python": repr(random.getstate()),
        "numpy": keys.tolist(),
        "numpy_pos": int(pos),
        "numpy_gauss": [int(has_gauss), float(gauss)],
        "torch": torch.get_rng_state().tolist(),
        "action_space": model.action_space.np_random.bit_generator.state,  # SB3's random warm-up actions
        "envs": [e.unwrapped.rng_state() for e in model.get_env().envs],
    }


def _set_rng_state(model, state: dict, *, envs: bool) -> None:
    """Restore the generators of ``state`` (``envs``: the envs' too, when their episodes were not replayed)."""
    import ast

    import torch

    random.setstate(ast.literal_eval(state["python"]))
    # older checkpoints kept neither the cached Gaussian nor the action space's generator
    np.random.set_state(("MT19937", np.array(state["numpy"], dtype=np.uint32), state["numpy_pos"], *state.get("numpy_gauss", (0, 0.0))))
    torch.set_rng_state(torch.tensor(state["torch"], dtype=torch.uint8))
    if "action_space" in state:
        model.action_space.np_random.bit_generator.state = state["action_space"]
    if envs:
        for env, env_state in zip(model.get_env().envs, state["envs"]):
            env.unwrapped.set_rng_state(env_state)


def train(
    job: TrainingJob,
    config: TrainConfig,
    run_dir: str | os.PathLike,
    *,
    resume: bool = False,
    progress: bool = True,
    log: Callable[[str], None] = print,
) -> TrainResult:
    """Train ``job`` with ``config`` in ``run_dir`` (resuming a checkpoint if asked)."""
    import torch

    config.check_kwargs()  # an unknown algorithm or setting fails before any work
    torch.set_num_threads(config.torch_threads)
    random.seed(config.seed)
    np.random.seed(config.seed)
    torch.manual_seed(config.seed)
    with exclusive_dir(run_dir):
        return _Trainer(job, config, Path(run_dir), progress, log).run(resume)


