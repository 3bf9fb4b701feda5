"""Training pipeline on a tiny budget: runs, checkpoints, resumes, publishes, verifies."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from retread.domains import get_domain
from retread.domains.base import BroadInit, OwnOrigin
from retread.domains.training import option_config, option_job, reprobe
from retread.errors import RetreadError
from retread.skills.config import resolve
from retread.skills.rollout import SOURCE_CODES
from retread.skills.samples import SampleSet
from retread.skills.training import train
from retread.skills.zoo import publish, read_entry

TINY = dict(
    eval_every=300,
    eval_episodes=3,
    confirm_episodes=3,
    checkpoint_every=200,
    result_episodes=20,
    probe_episodes=10,
    algo_kwargs={"learning_starts": 100, "buffer_size": 5000, "batch_size": 32},
    policy_kwargs={"net_arch": [16, 16]},
)


def tiny_config(steps, **extra):
    domain = get_domain("kinematic")
    config = option_config(domain, "lift", total_steps=steps, seed=3)
    for key, value in {**TINY, **extra}.items():
        setattr(config, key, value)
    return config


@pytest.fixture
def job():
    return option_job(get_domain("kinematic"), "lift")


def test_train_checkpoint_resume_and_publish(tmp_path, job):
    run = tmp_path / "run"
    # an unreachable threshold makes the run use its whole budget, so it stops at a checkpoint
    first = train(job, tiny_config(400, success_threshold=2.0), run, progress=False, log=lambda _: None)
    assert first.steps == 400 and not first.converged
    state = json.loads((run / "checkpoint" / "state.json").read_text())
    assert state["steps"] == 400

    # an unconverged run continues only with a larger budget, and loses nothing otherwise
    with pytest.raises(RetreadError, match="--steps above 400"):
        train(job, tiny_config(400), run, resume=True, progress=False, log=lambda _: None)

    # resuming continues counting from the checkpoint, not from zero
    resumed = train(job, tiny_config(700, success_threshold=2.0), run, resume=True, progress=False, log=lambda _: None)
    assert resumed.steps == 700

    origin = SampleSet.load(run / "origin.npz", kind="origin")
    result = SampleSet.load(run / "result.npz", kind="result")
    episodes = SampleSet.load(run / "episodes.npz", kind="episodes")
    assert len(origin) > 0 and origin.states is not None
    assert len(result) == 20 and result.states is not None
    assert len(episodes) == 30 and set(episodes.extras) >= {"success", "end_features", "source"}
    domain = get_domain("kinematic")
    assert domain.spec("lift").holds("init", origin.view()).all()

    entry = publish(run, tmp_path / "zoo" / "lift", {"name": "lift", "kind": "independent", "command": "retread train lift"}, force=True)
    loaded = read_entry(entry.path)
    assert loaded.manifest["steps"] == 700 and loaded.manifest["converged"] is False
    assert set(loaded.manifest["files"]) == {"model.zip", "origin.npz", "result.npz", "episodes.npz", "config.yml"}
    sim = domain.make_simulator()
    model = loaded.model(observation_space=sim.observation_space, action_space=sim.action_space)
    assert model.observation_space == sim.observation_space


def test_existing_checkpoint_needs_resume(tmp_path, job):
    run = tmp_path / "run"
    train(job, tiny_config(300, success_threshold=2.0), run, progress=False, log=lambda _: None)
    with pytest.raises(RetreadError, match="--resume"):
        train(job, tiny_config(600), run, progress=False, log=lambda _: None)


def test_a_run_directory_in_use_is_refused(tmp_path, job):
    """Two trainers writing one run would interleave checkpoints; the second is refused before any work."""
    import subprocess
    import sys

    run = tmp_path / "run"
    holder = subprocess.Popen(
        [sys.executable, "-c", f"from retread.skills.io import exclusive_dir\nwith exclusive_dir({str(run)!r}):\n print('held', flush=True)\n input()"],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
    )
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(RetreadError, match=f"pid {holder.pid}"):
            train(job, tiny_config(300), run, progress=False, log=lambda _: None)
        assert not (run / "checkpoint").exists()
    finally:
        holder.communicate("\n")
    # the lock dies with its holder
    train(job, tiny_config(300, success_threshold=2.0), run, progress=False, log=lambda _: None)


def test_manifest_hash_mismatch_is_detected(tmp_path, job):
    run = tmp_path / "run"
    train(job, tiny_config(300, success_threshold=2.0), run, progress=False, log=lambda _: None)
    entry = publish(run, tmp_path / "zoo" / "lift", {"command": "retread train lift"})
    with open(entry.path / "origin.npz", "ab") as f:
        f.write(b"tampered")
    with pytest.raises(RetreadError, match="SHA-256"):
        read_entry(entry.path)


def test_mismatched_checkpoint_spaces_are_refused(tmp_path, job):
    import gymnasium as gym
    import numpy as np

    run = tmp_path / "run"
    train(job, tiny_config(300, success_threshold=2.0), run, progress=False, log=lambda _: None)
    entry = publish(run, tmp_path / "zoo" / "lift", {"command": "retread train lift"})
    other = gym.spaces.Box(-1, 1, shape=(3,), dtype=np.float32)
    with pytest.raises(RetreadError, match="observation space"):
        read_entry(entry.path).model(observation_space=other)


def test_broken_yaml_names_the_file(tmp_path):
    from retread.skills.config import resolve

    bad = tmp_path / "bad.yml"
    bad.write_text("default:\n  total_steps: [1, 2\n")
    with pytest.raises(RetreadError, match="not valid YAML at line"):
        resolve(bad, "lift")
    typo = tmp_path / "typo.yml"
    typo.write_text("default:\n  total_stepz: 5\n")
    with pytest.raises(RetreadError, match="did you mean 'total_steps'"):
        resolve(typo, "lift")


def test_warm_start_uses_the_finetune_settings(tmp_path, job):
    """A warm-started run acts with its policy from step one and learns at the finetune rate."""
    from dataclasses import replace

    from retread.skills.training import _Trainer

    parent = tmp_path / "parent"
    train(job, tiny_config(300, success_threshold=2.0), parent, progress=False, log=lambda _: None)
    warm = replace(job, warm_start=parent / "model.zip")
    config = tiny_config(300, finetune_kwargs={"learning_starts": 0, "learning_rate": 1e-5})
    run = _Trainer(warm, config, tmp_path / "child", progress=False, log=lambda _: None)
    model = run._new_model(run._train_envs())
    assert model.num_timesteps == 0 and model.learning_starts == 0
    assert model.lr_schedule(1.0) == pytest.approx(1e-5)


def test_a_residual_starts_at_zero_correction_with_its_own_settings(tmp_path, job):
    """A residual's policy first outputs no correction, with the noise residual_kwargs set; a plain run ignores them."""
    from dataclasses import replace

    import torch

    from retread.skills.training import _Trainer

    config = tiny_config(300, residual_kwargs={"learning_starts": 7, "ent_coef": "auto_0.01", "initial_log_std": -2.0})
    config.check_kwargs()

    def model(residual):
        run = _Trainer(replace(job, residual=residual), config, tmp_path / f"run-{residual}", progress=False, log=lambda _: None)
        return run._new_model(run._train_envs())

    plain, residual = model(False), model(True)
    assert plain.learning_starts == 100 and residual.learning_starts == 7
    assert residual.log_ent_coef.exp().item() == pytest.approx(0.01) and plain.log_ent_coef.exp().item() == 1.0
    observations = torch.as_tensor(np.random.default_rng(0).uniform(-1, 1, (5, *residual.observation_space.shape)),
                                   dtype=torch.float32)
    mean, log_std, _ = residual.actor.get_action_dist_params(observations)
    assert torch.all(mean == 0) and torch.allclose(log_std, torch.full_like(log_std, -2.0), atol=0.05)
    assert not torch.all(plain.actor.get_action_dist_params(observations)[0] == 0)


def test_a_residual_neither_warm_starts_nor_trains_other_than_a_gaussian_sac(tmp_path, job):
    from dataclasses import replace

    from retread.skills.training import _Trainer

    with pytest.raises(RetreadError, match="cannot also warm-start"):
        replace(job, residual=True, warm_start=tmp_path / "model.zip")
    config = tiny_config(300, residual_kwargs={"use_sde": True})
    run = _Trainer(replace(job, residual=True), config, tmp_path / "run", progress=False, log=lambda _: None)
    with pytest.raises(RetreadError, match="without gSDE: set algo: SAC and remove use_sde"):
        run._new_model(run._train_envs())


def test_a_critic_warmup_moves_the_critics_and_not_the_policy(tmp_path, job):
    """For its first ``critic_warmup`` steps a warm start updates only the critics: the policy acts as the parent did
    while the critics learn the new reward; after them both learn."""
    from dataclasses import replace

    import torch

    from retread.skills.checkpoint import load_model

    parent = tmp_path / "parent"
    train(job, tiny_config(300, success_threshold=2.0), parent, progress=False, log=lambda _: None)
    warm = replace(job, warm_start=parent / "model.zip")

    def trained(warmup, steps):
        config = tiny_config(steps, success_threshold=2.0, finetune_kwargs={"learning_starts": 0, "critic_warmup": warmup})
        train(warm, config, tmp_path / f"child-{warmup}-{steps}", progress=False, log=lambda _: None)
        return load_model(tmp_path / f"child-{warmup}-{steps}" / "checkpoint" / "model.zip", config.algo).policy

    before = load_model(parent / "model.zip", "SAC").policy
    same = lambda a, b: all(torch.equal(x, y) for x, y in zip(a.parameters(), b.parameters()))  # noqa: E731
    during = trained(200, 200)
    assert same(during.actor, before.actor) and not same(during.critic, before.critic)
    assert not same(trained(100, 200).actor, before.actor)


def test_reprobe_replaces_only_the_probe_episodes(tmp_path):
    domain = get_domain("kinematic")
    shutil.copytree(domain.zoo_dir / "lift", tmp_path / "lift")
    before = read_entry(tmp_path / "lift")
    old = before.sample_set("episodes")
    kept = old.extras["source"] != SOURCE_CODES["probe"]

    entry, probes = reprobe(domain, "lift", 12, zoo=tmp_path)

    after = read_entry(tmp_path / "lift")  # verifies every hash, the new episodes.npz included
    new = after.sample_set("episodes")
    assert len(new) == kept.sum() + 12 and (new.extras["source"] == SOURCE_CODES["probe"]).sum() == 12
    for name, column in old.extras.items():  # the result episodes are untouched
        assert np.array_equal(new.extras[name][: kept.sum()], column[kept]), name
    assert np.array_equal(new.features[: kept.sum()], old.features[kept])
    assert np.array_equal(new.features[kept.sum():], probes.features)
    assert after.manifest["files"]["model.zip"] == before.manifest["files"]["model.zip"]  # same policy hash
    assert after.manifest["probes"]["command"] == f"retread probe lift --domain kinematic --episodes 12 --seed {before.manifest['seed']}"
    assert entry.manifest == after.manifest
    assert domain.spec("lift").holds("init", new.view()).all()

    with pytest.raises(RetreadError, match="retread train carry"):
        reprobe(domain, "carry", 12, zoo=tmp_path)


def test_practised_episodes_start_where_the_upstream_ends_replace_earlier_ones_and_stay_out_of_a_priori_predictions(tmp_path):
    from retread.adaptation.library import Library
    from retread.composability.sets import mode_of
    from retread.domains.training import practise

    domain = get_domain("kinematic")
    for option in ("grasp", "lift"):
        shutil.copytree(domain.zoo_dir / option, tmp_path / option)
    old = read_entry(tmp_path / "lift").sample_set("episodes")

    practise(domain, "lift", "grasp", 6, seed=1, zoo=tmp_path)
    entry, runs = practise(domain, "lift", "grasp", 8, zoo=tmp_path)  # replaces the 6

    new = read_entry(tmp_path / "lift").sample_set("episodes")  # verifies the new hash
    practised = new.extras["source"] == SOURCE_CODES["practised"]
    assert practised.sum() == 8 and len(new) == len(old) + 8
    assert np.array_equal(new.features[~practised], old.features)
    ends = read_entry(tmp_path / "grasp").sample_set("result")
    assert {tuple(f) for f in runs.features} <= {tuple(f) for f in ends.features}  # started at grasp's recorded ends
    assert entry.manifest["practised"]["command"] == (
        f"retread probe lift --domain kinematic --practised-from grasp --episodes 8 --seed {entry.manifest['seed']}")
    assert entry.manifest["practised"]["upstream_result.npz"] == read_entry(tmp_path / "grasp").manifest["files"]["result.npz"]

    practised_library = Library.of(domain, tmp_path, practised=True)
    assert len(Library.of(domain, tmp_path).record("lift", after=("grasp", None)).episodes) == len(old)  # a priori
    assert len(practised_library.record("lift", after=("grasp", None)).episodes) == len(new)
    for after in (None, ("reach", None), ("grasp", "grasp-some-adapted-entry")):  # after another upstream: a priori
        assert not practised_library.record("lift", after=after).practised
    records = practised_library.records(["grasp", "lift"], {})
    assert [r.practised for r in records] == [False, True] and mode_of(records) == "practised"

    grasp = read_entry(tmp_path / "grasp")  # grasp's result set re-recorded: the practised episodes are stale
    grasp.replace_set("result", grasp.sample_set("result").subset(np.arange(10)))
    with pytest.raises(RetreadError, match="--practised-from grasp"):
        Library.of(domain, tmp_path, practised=True).record("lift", after=("grasp", None))
    with pytest.raises(RetreadError, match="itself|own ends"):
        practise(domain, "lift", "lift", 2, zoo=tmp_path)


def test_a_practised_prediction_of_a_plan_with_nothing_practised_says_how_to_practise():
    from retread.planning.predict import predict

    assert predict("pick_place", "kinematic").mode == "a priori"
    with pytest.raises(RetreadError, match="retread probe OPTION --practised-from UPSTREAM"):
        predict("pick_place", "kinematic", practised=True)


def test_a_broad_start_fraction_trains_that_share_from_the_probe_stager_and_judges_from_the_origin_alone():
    from retread.domains.training import independent_job

    domain = get_domain("kinematic")
    config = option_config(domain, "reach")
    assert isinstance(independent_job(domain, "reach", config).make_env("train").start, OwnOrigin)
    config.broad_start_fraction = 0.25
    job = independent_job(domain, "reach", config)
    train_start = job.make_env("train").start
    assert [type(p) for p in train_start.parts] == [OwnOrigin, BroadInit]
    assert np.allclose(train_start.weights, [0.75, 0.25])
    assert isinstance(job.make_env("eval").start, OwnOrigin)


def test_a_broad_start_fraction_outside_zero_to_one_is_refused(tmp_path):
    path = tmp_path / "h.yml"
    path.write_text("default: {broad_start_fraction: 1.5}\n")
    with pytest.raises(RetreadError, match="broad_start_fraction"):
        resolve(path, "reach")


def test_a_failure_penalty_costs_the_learner_only_on_a_step_a_violation_ends():
    import gymnasium as gym

    from retread.skills.training import _FailurePenalty

    class Scripted(gym.Env):  # three steps: on the way, a violation, a success
        observation_space, action_space = gym.spaces.Box(-1, 1, (1,)), gym.spaces.Box(-1, 1, (1,))
        outcomes = [(False, None), (True, "cup_tipped"), (True, None)]

        def reset(self, *, seed=None, options=None):
            return np.zeros(1, dtype=np.float32), {}

        def step(self, action):
            terminated, violation = self.outcomes.pop(0)
            return np.zeros(1, dtype=np.float32), 1.0, terminated, False, {"violation": violation}

    env = _FailurePenalty(Scripted(), 1000.0)
    env.reset()
    assert [env.step(np.zeros(1))[1] for _ in range(3)] == [1.0, -999.0, 1.0]


def test_a_negative_failure_penalty_is_refused(tmp_path):
    path = tmp_path / "h.yml"
    path.write_text("default: {failure_penalty: -5}\n")
    with pytest.raises(RetreadError, match="failure_penalty"):
        resolve(path, "reach")
