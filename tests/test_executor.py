"""The executor does not launch an option blind: a start its competence model rejects is held back, the plan is
made again, and the episode ends early when nothing else can recover. Constructed states on the kinematic domain."""

from __future__ import annotations

import pytest

from retread.adaptation.library import Library
from retread.domains import get_domain
from retread.domains.base import OwnOrigin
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


@needs_zoo
def test_an_option_predicted_to_fail_is_held_back_and_the_episode_ends_early(executor):
    strict = Executor(executor.library, "pick_place", min_competence=1.01)  # nothing is predicted that sure
    try:
        report = strict.run_episode(seed=3)
    finally:
        strict.close()
    assert not report.success
    # reach runs from its origin (the first option is not checked), grasp is held back, and the plan made again
    # from there starts with grasp once more: nothing can recover
    assert [s.option for s in report.steps] == ["reach", "grasp"]
    assert report.steps[-1].reason.startswith("held back: predicted to succeed") and report.steps[-1].steps == 0
    assert report.end_reason.endswith("no other option can recover; ended early") and report.replans == 1


@needs_zoo
def test_with_the_default_threshold_grasp_is_launched_after_reach(executor):
    report = executor.run_episode(seed=3)
    assert [s.option for s in report.steps[:2]] == ["reach", "grasp"] and report.steps[1].steps > 0
