"""Train one option with Stable-Baselines3 until it converges, resumably.

The trainer is generic over Gymnasium envs that follow the OptionEnv info
contract (``is_success`` and, at episode end, ``start_features``,
``start_state``, ``features``, ``end_state``, ``steps``). ``make_env(purpose)``
builds the env for ``"train"``, ``"eval"`` (the option's own origin sampler,
used for convergence and the result set) and ``"probe"`` (broad INIT, for the
competence model).

Run directory::

    config.yml            resolved hyperparameters
    checkpoint/           model.zip, replay.pkl, state.json, origin.npz (every checkpoint_every steps)
    best/model.zip        best evaluated policy
    tb/                   TensorBoard logs
    model.zip origin.npz result.npz episodes.npz report.json   (when finished)
"""

from __future__ import annotations

import json
import os
import random
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np
import yaml

from retread.errors import RetreadError
from retread.skills.checkpoint import algorithm, load_model, save_model
from retread.skills.config import TrainConfig
from retread.skills.features import FeatureLayout
from retread.skills.io import atomic_path, exclusive_dir, sha256_file, write_bytes_atomic, write_json_atomic
from retread.skills.option import SB3Policy
from retread.skills.rollout import episodes_set, merge_sets, rollout, success_rate
from retread.skills.samples import SampleSet
from retread.stats import rate_with_interval


PROBE_SEED_OFFSET = 40_000  # apart from the eval (+10k), confirmation (+20k) and result (+30k) episode seeds


@dataclass
class TrainingJob:
    """What to train: an env factory plus the names that go into the recorded sets."""

    option: str
    domain: str
    layout: FeatureLayout
    make_env: Callable[[str], object]
    warm_start: Path | None = None  # initialise the policy from this checkpoint (fine-tuning)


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


def _make_callback(trainer: "_Trainer"):
    from stable_baselines3.common.callbacks import BaseCallback

    class RetreadCallback(BaseCallback):
        """Records episode starts, evaluates for convergence, checkpoints (SB3 ``_on_step`` hook)."""

        def _on_step(self) -> bool:
            for done, info in zip(self.locals["dones"], self.locals["infos"]):
                if done:
                    trainer.recorder.add(info)
            return trainer.on_step(self.num_timesteps)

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
        self.state["steps"] = int(model.num_timesteps)
        self.state["wall_time"] = self.state.get("wall_time", 0.0) + time.time() - self.started
        self.started = time.time()
        self.state["rng"] = _rng_state(model)
        save_model(model, self.checkpoint_dir / "model.zip")
        with atomic_path(self.checkpoint_dir / "replay.pkl") as tmp:
            named = tmp.with_suffix(".pkl")  # SB3 appends ".pkl" to any other name
            model.save_replay_buffer(named)
            named.replace(tmp)
        self.recorder.to_set(self.config.seed).save(self.checkpoint_dir / "origin.npz")
        self.write_manifest(self.checkpoint_dir, int(model.num_timesteps), ("model.zip", "origin.npz"))
        # state.json last: a checkpoint is complete only when it names the step it was taken at
        write_json_atomic(self.checkpoint_dir / "state.json", self.state)

    def write_manifest(self, folder: Path, steps: int, files: tuple[str, ...]) -> None:
        """How the policy in ``folder`` was made: option, seed, steps, config, SHA-256 of its files."""
        write_json_atomic(folder / "manifest.json", {
            "option": self.job.option, "domain": self.job.domain, "seed": self.config.seed, "steps": steps,
            "config": self.config.to_dict(), "files": {name: sha256_file(folder / name) for name in files},
        })

    def load_checkpoint(self, env):
        state = json.loads((self.checkpoint_dir / "state.json").read_text())
        model = load_model(self.checkpoint_dir / "model.zip", self.config.algo, env=env)
        replay = self.checkpoint_dir / "replay.pkl"
        if replay.exists():
            model.load_replay_buffer(replay)
        else:
            # checkpoints carried between machines travel without their (large) replay buffer
            self.log(f"[{self.job.option}] {replay} is missing: resuming the policy with an empty replay buffer")
        self.recorder.load(SampleSet.load(self.checkpoint_dir / "origin.npz", kind="origin"))
        self.state = state
        _set_rng_state(model, state["rng"])
        return model

    # --- evaluation --------------------------------------------------------------
    def evaluate(self, model, episodes: int, seed: int) -> float:
        return success_rate(rollout(self.eval_env, SB3Policy(model), episodes, seed))

    def on_step(self, steps: int) -> bool:
        cfg = self.config
        if self._bar is not None:
            self._bar.update(self._task, completed=steps, success=self.recorder.recent_success())
        # Evaluate before checkpointing, so a checkpoint taken at an evaluation step already holds
        # its result and a resumed run does not evaluate the same step again.
        keep_going = True
        if steps - self.state["last_eval"] >= cfg.eval_every:
            keep_going = self.evaluate_for_convergence(steps)
        if steps - self.state["last_checkpoint"] >= cfg.checkpoint_every:
            self.state["last_checkpoint"] = steps
            self.save_checkpoint(self._model)
        return keep_going

    def evaluate_for_convergence(self, steps: int) -> bool:
        """Periodic evaluation from the own origin; False once converged (confirmed on more episodes)."""
        cfg, model = self.config, self._model
        self.state["last_eval"] = steps
        rate = self.evaluate(model, cfg.eval_episodes, seed=cfg.seed + 10_000 + steps)
        self.state["curve"].append([steps, rate])
        self.log(f"[{self.job.option}] step {steps}: eval success {rate:.0%} over {cfg.eval_episodes} episodes")
        if rate > self.state["best_success"]:
            self.state["best_success"] = rate
            save_model(model, self.run_dir / "best" / "model.zip")
            self.write_manifest(self.run_dir / "best", steps, ("model.zip",))
        if rate >= cfg.success_threshold:
            confirmed = self.evaluate(model, cfg.confirm_episodes, seed=cfg.seed + 20_000 + steps)
            self.log(f"[{self.job.option}] confirm: {confirmed:.0%} over {cfg.confirm_episodes} episodes")
            if confirmed >= cfg.success_threshold:
                save_model(model, self.run_dir / "best" / "model.zip")
                self.write_manifest(self.run_dir / "best", steps, ("model.zip",))
                self.state["converged_at"] = steps
                return False
        return True

    # --- the run -----------------------------------------------------------------
    def run(self, resume: bool) -> TrainResult:
        from stable_baselines3.common.vec_env import DummyVecEnv

        cfg = self.config
        env = DummyVecEnv([self._train_env] * cfg.n_envs)
        has_checkpoint = (self.checkpoint_dir / "state.json").exists()
        if has_checkpoint and not resume:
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
        self.run_dir.mkdir(parents=True, exist_ok=True)
        write_bytes_atomic(self.run_dir / "config.yml", yaml.safe_dump(cfg.to_dict(), sort_keys=True).encode())
        if has_checkpoint:
            model = self.load_checkpoint(env)
            self.log(f"[{self.job.option}] resumed at step {model.num_timesteps}")
        else:
            model = self._new_model(env)
        self._model = model
        remaining = cfg.total_steps - int(model.num_timesteps)
        if self.state["converged_at"] is None and remaining > 0:
            self._learn(model, remaining)
            self.save_checkpoint(model)
        return self.finish(model)

    def _train_env(self):
        from gymnasium.wrappers import TransformReward
        from stable_baselines3.common.monitor import Monitor

        env = self.job.make_env("train")
        if self.config.reward_scale != 1.0:
            env = TransformReward(env, lambda r, scale=self.config.reward_scale: r * scale)
        return Monitor(env)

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
        return algo(
            "MlpPolicy",
            env,
            seed=cfg.seed,
            verbose=0,
            device="cpu",
            tensorboard_log=str(self.run_dir / "tb"),
            policy_kwargs=cfg.policy_kwargs or None,
            **cfg.algo_kwargs,
        )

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
        self.recorder.to_set(cfg.seed).save(self.run_dir / "origin.npz")

        self.log(f"[{job.option}] rolling out {cfg.result_episodes} result episodes and {cfg.probe_episodes} probe episodes")
        results = rollout(self.eval_env, policy, cfg.result_episodes, seed=cfg.seed + 30_000)
        result_set = SampleSet(
            "result",
            job.option,
            job.domain,
            job.layout,
            np.array([e.end_features for e in results]),
            np.array([e.end_state for e in results]),
            {"success": np.array([e.success for e in results], dtype=bool),
             "start_features": np.array([e.start_features for e in results])},
            cfg.seed,
        )
        result_set.save(self.run_dir / "result.npz")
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

    envs = [e.unwrapped for e in model.get_env().envs]
    return {
        "python": repr(random.getstate()),
        "numpy": np.random.get_state()[1].tolist(),
        "numpy_pos": int(np.random.get_state()[2]),
        "torch": torch.get_rng_state().tolist(),
        "envs": [env.rng_state() for env in envs],
    }


def _set_rng_state(model, state: dict) -> None:
    import ast

    import torch

    random.setstate(ast.literal_eval(state["python"]))
    np.random.set_state(("MT19937", np.array(state["numpy"], dtype=np.uint32), state["numpy_pos"], 0, 0.0))
    torch.set_rng_state(torch.tensor(state["torch"], dtype=torch.uint8))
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

    algorithm(config.algo)  # fail on an unknown name before any work
    torch.set_num_threads(config.torch_threads)
    random.seed(config.seed)
    np.random.seed(config.seed)
    torch.manual_seed(config.seed)
    with exclusive_dir(run_dir):
        return _Trainer(job, config, Path(run_dir), progress, log).run(resume)


