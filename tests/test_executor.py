"""The executor does not launch an option blind: a start its competence model rejects is held back and the plan made
again when the plan from there offers another option, else launched (nothing else can be tried); the episode ends
early where no option can run. Constructed states on the kinematic domain."""

from __future__ import annotations

import numpy as np
import pytest

from retread.adaptation.library import Library
from retread.domains import get_domain
from retread.domains.base import OwnOrigin
from retread.domains.chain import StepOutcome
from retread.planning.executor import MIN_COMPETENCE, Executor

DOMAIN = "kinematic"
OPTIONS = ("reach", "grasp", "lift", "carry", "place")
needs_zoo = pytest.mark.skipif(
    not all((get_domain(DOMAIN).zoo_dir / o / "manifest.json").exists() for o in OPTIONS), reason="kinematic zoo not trained"
)


@pytest.fixture(scope="module")
def executor():
    ex = Executor(Library.of(DOMAIN), "pick_place")
    yield ex
    ex.close()


def _after_reach(executor: Executor, seed: int = 3):
    outcome = executor.runner.run_option("reach", executor.policies["reach"], start=OwnOrigin(), seed=seed)
    assert outcome.success
    return outcome


@needs_zoo
def test_an_option_is_launched_where_it_is_predicted_to_succeed_and_held_back_where_not(executor):
    _after_reach(executor)
    assert executor.launch_check("grasp") == ""  # reach ends where grasp succeeds
    embedded = executor.domain.oracle_embedding(executor.domain.layout.view(executor.runner.sim.features()[None]))
    predicted = float(executor.competence["grasp"].predict(embedded)[0])
    executor.min_competence = predicted + 0.01
    try:
        assert executor.launch_check("grasp") == f"predicted to succeed {predicted:.0%} from here"
    finally:
        executor.min_competence = MIN_COMPETENCE


@pytest.fixture
def strict(executor):
    ex = Executor(executor.library, "pick_place", min_competence=1.01)  # nothing is predicted that sure
    yield ex
    ex.close()


@needs_zoo
def test_an_option_predicted_to_fail_is_launched_when_the_plan_from_there_starts_with_it(strict):
    report = strict.run_episode(seed=3)
    # reach runs from its origin (the first option is not checked); grasp is predicted to fail, but the plan from
    # there starts with grasp again, so holding it back would only end the episode: it is launched, and counted
    assert [s.option for s in report.steps[:2]] == ["reach", "grasp"] and report.steps[1].steps > 0
    assert 1 in report.against_prediction and report.against_prediction == sorted(set(report.against_prediction))


@needs_zoo
def test_an_option_predicted_to_fail_is_held_back_when_the_plan_from_there_offers_another(strict, monkeypatch):
    monkeypatch.setattr(strict, "_plan_from_here_starts_with", lambda: "another option")
    report = strict.run_episode(seed=3)
    # grasp is held back, never run, and the plan made again
    assert not report.success and report.against_prediction == [] and report.replans >= 1
    assert [s.option for s in report.steps[:2]] == ["reach", "grasp"]
    assert report.steps[1].reason.startswith("held back: predicted to succeed") and report.steps[1].steps == 0


@needs_zoo
def test_the_episode_ends_early_where_no_option_can_run(executor, monkeypatch):
    run_option = executor.runner.run_option

    def grasp_cannot_start(name, policy, *, start, seed=None):
        if name != "grasp":
            return run_option(name, policy, start=start, seed=seed)
        sim = executor.runner.sim  # as if INIT did not hold: it fails before its first step, the state as it was
        return StepOutcome(name, False, "init", 0, sim.features(), sim.features(), sim.get_state())

    monkeypatch.setattr(executor.runner, "run_option", grasp_cannot_start)
    report = executor.run_episode(seed=3)
    assert [s.option for s in report.steps] == ["reach", "grasp"] and report.replans == 1
    assert report.end_reason == ("grasp: init at its start, and the plan from here starts with it again: "
                                 "no option can run from this state; ended early")


@needs_zoo
def test_with_the_default_threshold_grasp_is_launched_after_reach(executor):
    report = executor.run_episode(seed=3)
    assert [s.option for s in report.steps[:2]] == ["reach", "grasp"] and report.steps[1].steps > 0


@needs_zoo
def test_before_a_replan_the_scene_settles_with_the_domains_action_after_an_option_that_ran(executor, monkeypatch):
    run_option, sim = executor.runner.run_option, executor.runner.sim
    settled = []

    def grasp_fails_after_a_step(name, policy, *, start, seed=None):
        if name != "grasp":
            return run_option(name, policy, start=start, seed=seed)
        return StepOutcome(name, False, "maintenance", 1 if not settled else 0, sim.features(), sim.features(),
                           sim.get_state())

    def settle(features):
        settled.append(features)
        return np.zeros(sim.action_space.shape)

    monkeypatch.setattr(executor.runner, "run_option", grasp_fails_after_a_step)
    monkeypatch.setattr(executor.domain, "settle_action", settle)
    report = executor.run_episode(seed=3)
    # the first failed grasp ran a step: the scene settles before the replan; the second failed at its start: no
    # settling, and the episode ends early
    assert report.settle_steps == executor.settle_steps == len(settled) and report.replans == 2
    assert report.end_reason.endswith("ended early")
