"""The front door: ``import retread`` (cheap, registers the gym ids), the public API, the extension points and
their spawn workers, on a two-option toy domain that is planned, trained (tiny), predicted and executed."""

from __future__ import annotations

import json
import subprocess
import sys
from importlib import metadata
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import retread
import retread.adaptation.adapters as adapters_module
import retread.domains as domains_module
import retread.domains.training as training_module
import retread.registrations as registrations_module
from retread.adaptation.adapters import ADAPTERS, OriginAdapter
from retread.errors import RetreadError
from retread.planning import htn
from retread.experiments.pool import spawn_pool
from tiny import tiny_config
import toy_domain

ROOT = Path(__file__).resolve().parents[1]
HEAVY = ("torch", "stable_baselines3", "robosuite", "mujoco", "sklearn", "scipy", "gtpyhop")


def test_import_is_cheap_and_registers_every_domains_gym_ids():
    code = ("import json, sys, gymnasium as gym, retread; "
            "print(json.dumps({'loaded': sorted(sys.modules), 'ids': sorted(k for k in gym.registry if k.startswith('retread/'))}))")
    out = json.loads(subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd="/").stdout)
    assert not [m for m in out["loaded"] if m.split(".")[0] in HEAVY]
    for name in domains_module.domain_names():
        for option in domains_module.get_domain(name).option_names:
            assert retread.env_id(name, option) in out["ids"]
    assert "retread/Kinova3PickPlace-Reach-v0" in out["ids"] and "retread/KinematicPickPlace-Place-v0" in out["ids"]


def test_version_and_public_names():
    assert retread.__version__ == metadata.version("retread")
    for name in retread.__all__:
        assert getattr(retread, name) is not None, name
    assert retread.plan_and_execute.__module__ == "retread.experiments.run"
    with pytest.raises(AttributeError):
        retread.no_such_thing


def test_load_option_checks_hashes_and_builds_no_simulator_until_asked(monkeypatch):
    code = ("import sys, retread; reach = retread.load_option('kinova3', 'reach'); "
            "print(reach.observation_space.shape, 'mujoco' in sys.modules, 'robosuite' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd="/").stdout
    assert out.split()[-2:] == ["False", "False"]  # the Kinova3 policy, and no MuJoCo

    kinematic = domains_module.get_domain("kinematic")
    built = []
    make = kinematic.make_simulator
    monkeypatch.setattr(kinematic, "make_simulator", lambda seed=None: built.append(seed) or make(seed))
    grasp = retread.load_option("kinematic", "grasp", "grasp__origin-finetune__reach-grasp")
    assert not built and grasp.name == "grasp" and grasp.source["name"] == "grasp__origin-finetune__reach-grasp"
    env = grasp.make_env()
    assert built
    observation, _ = env.reset(seed=0)
    assert grasp.action_space.contains(grasp.policy(observation))
    env.close()
    with pytest.raises(RetreadError, match="an adaptation of grasp, not of reach"):
        retread.load_option("kinematic", "reach", "grasp__origin-finetune__reach-grasp")


def test_shipped_adaptations_under_adapted_converged_or_accepted():
    """The package ships adapted/; an adaptation that did not converge, and that no measured plan accepted
    (``retread measure-plan --accept``), belongs under partial/ (not package data)."""
    from retread.adaptation.plans import usable

    for name in domains_module.domain_names():
        root = domains_module.get_domain(name).zoo_dir
        for manifest in sorted((root / "adapted").glob("*/manifest.json")):
            if not usable(json.loads(manifest.read_text())):
                pytest.fail(f"{manifest.parent} did not converge: `git mv {manifest.parent.relative_to(ROOT)} "
                            f"{(root / 'partial').relative_to(ROOT)}/`")


# --- extension points ----------------------------------------------------------------------------------------


@pytest.fixture
def registries():
    """What a test registers is gone after it: every registry and the record of registrations as before."""
    tables = [domains_module._DOMAINS, domains_module._ENV_PREFIX, htn.OPTIONS, htn._ACTIONS, htn.TASKS, ADAPTERS,
              gym.registry]
    saved = [dict(table) for table in tables]
    made = list(registrations_module._MADE)
    yield
    for table, before in zip(tables, saved):
        table.clear()
        table.update(before)
    registrations_module._MADE[:] = made


class CopyOrigin(OriginAdapter):
    """A user's adapter: the paper's Origin under another name."""

    name = "copy-origin"


def _registered_in_a_worker() -> dict:
    from retread.domains import domain_names

    return {"domains": domain_names(), "tasks": htn.task_names(), "adapters": sorted(ADAPTERS)}


def test_registrations_reach_spawn_workers(registries, tmp_path):
    retread.register_domain(toy_domain.PointerDomain(tmp_path / "zoo"))
    retread.register_option(toy_domain.APPROACH)
    retread.register_option(toy_domain.PRESS)
    retread.register_task(toy_domain.PRESS_BUTTON)
    retread.register_adapter(CopyOrigin())
    with spawn_pool(1) as pool:
        seen = pool.submit(_registered_in_a_worker).result()
    assert "toy" in seen["domains"] and "press_button" in seen["tasks"] and "copy-origin" in seen["adapters"]
    from retread.adaptation.selection import method_names
    from retread.experiments.evaluation.protocol import evaluation_methods

    assert "copy-origin" in method_names() and "copy-origin" in evaluation_methods()


def test_registration_errors(registries):
    with pytest.raises(RetreadError, match="register_option"):
        retread.register_task(htn.TaskSpec("t", ("x",), ("x",), (), (("fly", ("x",)),), (), (("t", ()),)))
    with pytest.raises(RetreadError, match="no methods for itself"):
        retread.register_task(htn.TaskSpec("t", ("x",), ("x",), (), (("reach", ("x",)),), (), ()))
    with pytest.raises(RetreadError, match="cannot be called 'auto'"):
        retread.register_adapter(type("Auto", (OriginAdapter,), {"name": "auto"})())
    with pytest.raises(RetreadError, match="Domain instance"):
        retread.register_domain(toy_domain.PointerDomain)
    retread.register_task(htn.TaskSpec("lambda_task", ("x",), ("x",), (("near", "near", ("x",)),),
                                       (("reach", ("x",)),), (("near", True),), (("lambda_task", (lambda s, x: [("reach", x)],)),)))
    with pytest.raises(RetreadError, match="cannot be sent to worker processes"):
        spawn_pool(2)


def test_a_toy_domain_plans_trains_predicts_and_executes(registries, tmp_path, monkeypatch):
    monkeypatch.setattr(training_module, "option_config", tiny_config)
    monkeypatch.chdir(tmp_path)  # the training runs go under runs/ here
    domain = toy_domain.PointerDomain(tmp_path / "zoo")
    retread.register_domain(domain)
    retread.register_option(toy_domain.APPROACH)
    retread.register_option(toy_domain.PRESS)
    retread.register_task(toy_domain.PRESS_BUTTON)

    assert [str(s) for s in htn.plan("press_button", {"near": False, "pressed": False})] == ["approach(button)", "press(button)"]
    for option in domain.option_names:
        training_module.train_independent(domain, option, progress=False, log=lambda _: None)
        assert (tmp_path / "zoo" / option / "manifest.json").exists()

    prediction = retread.predict("press_button", "toy")
    assert [(p.upstream, p.downstream) for p in prediction.pairs] == [("approach", "press")]
    assert 0.0 <= prediction.sequence.success <= 1.0

    runs = {workers: retread.plan_and_execute("press_button", "toy", method="none", episodes=4, workers=workers,
                                              log=lambda _: None)
            for workers in (1, 2)}
    for report in runs.values():
        assert len(report.episodes) == 4 and all(e.steps[0].option == "approach" for e in report.episodes)
    assert [e.success for e in runs[1].episodes] == [e.success for e in runs[2].episodes]  # same seeds, same episodes

    press = retread.load_option("toy", "press")
    env = gym.make(retread.env_id("toy", "press"))
    observation, _ = env.reset(seed=1)
    assert press.action_space.contains(np.asarray(press.policy(observation), dtype=np.float32))
    env.close()


class OtherPointer(toy_domain.PointerDomain):
    """The toy scene as a second domain, to carry an option into."""

    name = "toy-copy"


def test_an_option_reused_from_another_domain_starts_from_its_policy(tmp_path, monkeypatch):
    monkeypatch.setattr(training_module, "option_config", tiny_config)
    monkeypatch.chdir(tmp_path)
    source, target = toy_domain.PointerDomain(tmp_path / "zoo"), OtherPointer(tmp_path / "zoo-copy")
    _, trained = training_module.train_independent(source, "approach", progress=False, log=lambda _: None, force=True)
    _, reused = training_module.train_independent(target, "approach", reuse=source, progress=False,
                                                  log=lambda _: None, force=True)
    assert reused.path == tmp_path / "zoo-copy" / "approach"
    assert reused.manifest["reused_from"] == {"domain": "toy", "option": "approach",
                                              "model.zip": trained.manifest["files"]["model.zip"]}
    assert reused.manifest["curve"][0][0] == 0  # evaluated as it came, before any update
    assert reused.manifest["command"].endswith("--reuse toy")
    assert (tmp_path / "runs" / "toy-copy" / "approach-from-toy-seed0").is_dir()


@pytest.mark.slow
def test_the_custom_task_example_runs_on_two_workers():
    run = subprocess.run([sys.executable, str(ROOT / "examples" / "custom_task.py"), "--episodes", "4", "--workers", "2"],
                         capture_output=True, text=True, cwd=ROOT, timeout=900)
    assert run.returncode == 0, run.stderr[-2000:]
    assert "plan: reach(cup) → grasp(cup) → lift(cup) → carry(cup, target)" in run.stdout
    assert "task success" in run.stdout and "over 4 episodes" in run.stdout
