"""Suffix feasibility F_k and the suffix result method (rm-suffix-finetune).

F_k is fitted on a synthetic chain whose answer is known; the adapter runs end to end on the kinematic domain with
tiny budgets in a temporary copy of the zoo (the shipped one is never written)."""

from __future__ import annotations

import numpy as np
import pytest
from sklearn.metrics import roc_auc_score

from retread.composability.feasibility import SuffixFeasibility
from retread.domains.chain import ChainOutcome, StepOutcome, suffix_samples


def sigmoid(x):
    return 1.0 / (1.0 + np.exp(-x))


# A three-option chain over a 2-D state with three irrelevant dimensions of larger scale. Option 0 (before the
# suffix) succeeds half the time and leaves the state as it was; option 1 succeeds when |x| is small (either side
# of 0, which no linear boundary draws) and moves y; option 2 succeeds when the moved y is low.
def p_first(s):
    return sigmoid(10 * (0.5 - np.abs(s[:, 0])))


def moved(s):
    return 0.5 * s[:, 1] + 0.3


def p_second(y):
    return sigmoid(12 * (0.4 - y))


def truth(s):
    """F_1(s): P(options 1 and 2 both succeed | option 1 starts in s)."""
    return p_first(s) * p_second(moved(s))


def step(option, success, start):
    return StepOutcome(option, bool(success), "term" if success else "horizon", 1, start, start, start)


def synthetic_chains(n, rng):
    states = np.hstack([rng.uniform(-1, 1, (n, 2)), rng.normal(0, 5, (n, 3))])
    outcomes = []
    for s in states:
        chain = ChainOutcome([step("zero", rng.random() < 0.5, s)])
        if chain.steps[-1].success:
            chain.steps.append(step("one", rng.random() < p_first(s[None])[0], s))
        if chain.steps[-1].success and len(chain.steps) == 2:
            after = np.array([s[0], moved(s[None])[0], *s[2:]])
            chain.steps.append(step("two", rng.random() < p_second(after[None, 1])[0], after))
        outcomes.append(chain)
    return outcomes


def test_suffix_samples_are_the_runs_that_reached_the_option_and_whether_the_rest_succeeded():
    outcomes = synthetic_chains(400, np.random.default_rng(1))
    starts, success = suffix_samples(outcomes, 1)
    reached = [o for o in outcomes if o.steps[0].success]
    assert len(starts) == len(reached) and np.array_equal(starts, [o.steps[1].start_features for o in reached])
    assert np.array_equal(success, [len(o.steps) == 3 and o.steps[2].success for o in reached])


def test_suffix_feasibility_recovers_a_known_answer():
    rng = np.random.default_rng(0)
    starts, success = suffix_samples(synthetic_chains(8000, rng), 1)
    model = SuffixFeasibility(starts, success)
    assert model.rate == pytest.approx(success.mean())
    # on a grid of the two relevant dimensions, the irrelevant ones at random
    g = np.linspace(-0.95, 0.95, 25)
    grid = np.array([(x, y) for x in g for y in g])
    queries = np.hstack([grid, rng.normal(0, 5, (len(grid), 3))])
    error = np.abs(model.predict(queries) - truth(queries))
    assert error.mean() < 0.04 and np.quantile(error, 0.95) < 0.12, (error.mean(), np.quantile(error, 0.95))
    # held-out chains: ranked almost as well as the truth ranks them, and calibrated (Brier near the truth's)
    test_starts, test_success = suffix_samples(synthetic_chains(3000, rng), 1)
    predicted, true = model.predict(test_starts), truth(test_starts)
    assert roc_auc_score(test_success, predicted) > roc_auc_score(test_success, true) - 0.01
    brier = lambda p: float(np.mean((p - test_success) ** 2))  # noqa: E731
    assert brier(predicted) < brier(true) + 0.005


def test_suffix_feasibility_needs_a_rollout_that_reached_the_suffix():
    with pytest.raises(ValueError, match="at least one rollout"):
        SuffixFeasibility(np.zeros((0, 2)), np.zeros(0, dtype=bool))


# --- the suffix result method on the kinematic domain ------------------------------------------------------------
import shutil  # noqa: E402

import retread.adaptation.adapters as adapters_module  # noqa: E402
from retread.adaptation.adapters import get_adapter  # noqa: E402
from retread.adaptation.library import Library  # noqa: E402
from retread.adaptation.selection import PlanModel, candidates  # noqa: E402
from retread.domains import get_domain  # noqa: E402
from retread.domains.training import adaptation_run_dir  # noqa: E402
from retread.errors import RetreadError  # noqa: E402
from retread.planning.predict import predict  # noqa: E402
from tiny import tiny_config  # noqa: E402

OPTIONS = ("reach", "grasp", "lift", "carry", "place")
SHIPPED = get_domain("kinematic").zoo_dir
needs_zoo = pytest.mark.skipif(not all((SHIPPED / o / "manifest.json").exists() for o in OPTIONS),
                               reason="kinematic zoo not trained")


def rollouts_config(*args, **kwargs):
    """The tiny config with enough plan rollouts for F_k to vary (the rollouts are the result episodes' number)."""
    config = tiny_config(*args, **kwargs)
    config.result_episodes = 30
    return config


@pytest.fixture
def library(tmp_path, monkeypatch):
    for option in OPTIONS:
        shutil.copytree(SHIPPED / option, tmp_path / "zoo" / option)
    monkeypatch.setattr(adapters_module, "option_config", rollouts_config)
    monkeypatch.chdir(tmp_path)  # run directories go under runs/ here
    return Library.of("kinematic", zoo=tmp_path / "zoo")


@needs_zoo
def test_the_suffix_method_fine_tunes_the_upstream_against_the_rest_of_the_plan_and_resumes_on_its_rollouts(library):
    adapter, context, then = get_adapter("rm-suffix-finetune"), (("grasp", None),), (("place", None),)
    adapted = adapter.adapt(library, "lift", "carry", 400, context=context, then=then, measure_episodes=3,
                            log=lambda _: None)
    assert adapted.variant == "lift__rm-suffix-finetune__grasp-lift-carry-place" and adapted.retrained == "lift"
    manifest = adapted.entry.manifest
    assert manifest["then"] == [["place", None]] and "--after grasp --then place" in manifest["command"]
    assert {o: manifest["parents"][o] for o in ("grasp", "lift", "carry", "place")} == \
        {o: library.entry(o).manifest["files"]["model.zip"] for o in ("grasp", "lift", "carry", "place")}
    for when in ("before", "after"):  # the pair as the plan runs it, and the pair with the rest of the plan after it
        assert manifest[when]["measured"]["n"] == 3 and manifest[when]["suffix_measured"]["n"] == 3
    with np.load(adaptation_run_dir(library.domain, adapted.variant, 0) / "suffix_rollouts.npz") as saved:
        assert len(saved["downstream_starts"]) == len(saved["success"]) > 0 and len(saved["made_from"]) == 4
    assert adapter.adapt(library, "lift", "carry", 400, context=context, then=then, measure_episodes=3,
                         log=lambda _: None).cached
    # the plan-level repair weighs it against the rest of the plan, and keeps it only while the plan runs that rest
    pairs = predict("pick_place", "kinematic").pairs
    model = PlanModel(library, pairs)
    if adapted.converged:
        assert model.valid({"lift": adapted.variant}) == {"lift": adapted.variant}
    ahead = {c.pair.upstream: c for c in candidates(model, {}, 10**9, True)
             if c.adapter.name == "rm-suffix-finetune" and not c.cached}
    assert ahead["lift"].then == (("place", None),) and ahead["grasp"].then == (("carry", None), ("place", None))
    assert ahead["carry"].then is None and ahead["lift"].variant == "lift__rm-suffix-finetune__reach-grasp-lift-carry-place"
    # another suffix is another adaptation; methods that do not plan ahead refuse one
    assert adapter.variant("lift", "carry", None, context) != adapted.variant
    with pytest.raises(RetreadError, match="--then is for rm-suffix-finetune"):
        get_adapter("rm-support-finetune").adapt(library, "lift", "carry", 400, then=then, log=lambda _: None)


class _Constant:
    """A feasibility model that predicts the same F_k everywhere."""

    def __init__(self, value):
        self.value = value

    def predict(self, embedded):
        return np.full(len(embedded), self.value)


@needs_zoo
def test_the_suffix_task_stops_at_term_as_a_plan_does_and_pays_in_proportion_to_f_k():
    """Ending at TERM succeeds whatever F_k is there (no bar to clear first, no term-too-soon); the bonus it earns is
    TERM_BONUS x F_k, so ending where the rest of the plan succeeds pays more."""
    from retread.adaptation.tasks import SuffixBonusTask
    from retread.domains.base import StatePool
    from retread.skills.option import TERM_BONUS
    from retread.skills.samples import SampleSet

    domain = get_domain("kinematic")
    ends = SampleSet.load(SHIPPED / "reach" / "result.npz", kind="result")
    at_term = StatePool(ends.states[ends.extras["success"]][:1])
    pos, quat = domain.start_pose("grasp", ends.view())
    pose = lambda f: domain.start_pose("grasp", f)  # noqa: E731
    rewards = []
    for f_k in (0.2, 0.8):
        task = SuffixBonusTask(domain.spec("reach"), pose, domain.oracle_embedding, _Constant(f_k), pos, quat)
        assert not task.asks_more_than_term
        env = domain.make_env("reach", start=at_term, task=task)
        env.reset(seed=0)
        _, reward, terminated, _, info = env.step(np.zeros(env.action_space.shape, dtype=np.float32))
        assert terminated and info["is_success"] and info["violation"] is None
        assert task.success_bonus(domain.layout.view(info["features"])) == pytest.approx(TERM_BONUS * f_k)
        rewards.append(reward)
        env.close()
    assert rewards[1] - rewards[0] == pytest.approx(TERM_BONUS * 0.6)


@needs_zoo
def test_the_suffix_method_is_trained_against_the_adapted_downstream_the_plan_runs(library):
    """With ``downstream_variant`` the rest of the plan starts with that entry: its name, its parents, its rollouts and
    its command say so; a method trained against the downstream's own recorded sets refuses one."""
    carry = get_adapter("origin-finetune").adapt(library, "lift", "carry", 400, measure_episodes=3, log=lambda _: None).variant
    adapter, then = get_adapter("rm-suffix-finetune"), (("place", None),)
    against = adapter.adapt(library, "lift", "carry", 400, then=then, downstream_variant=carry, measure_episodes=3,
                            log=lambda _: None)
    assert against.variant == f"lift__rm-suffix-finetune__lift-{carry}-place" and against.downstream_variant == carry
    manifest = against.entry.manifest
    assert manifest["downstream_variant"] == carry and f"--downstream-variant {carry}" in manifest["command"]
    assert manifest["parents"]["carry"] == library.entry("carry", carry).manifest["files"]["model.zip"]
    with np.load(adaptation_run_dir(library.domain, against.variant, 0) / "suffix_rollouts.npz") as saved:
        assert saved["made_from"][1] == manifest["parents"]["carry"]
    assert adapter.cached(library, "lift", "carry", None, None, then, carry) is not None
    assert adapter.cached(library, "lift", "carry", None, None, then) is None  # against the zoo's own carry: another
    assert adapter.variant("lift", "carry", None, None, then) != against.variant
    with pytest.raises(RetreadError, match="--downstream-variant"):
        get_adapter("rm-support-finetune").adapt(library, "lift", "carry", 400, downstream_variant=carry, log=lambda _: None)


def _refit_run(library, budget):
    return get_adapter("rm-suffix-refit").adapt(library, "lift", "carry", budget, then=(("place", None),),
                                                measure_episodes=3, log=lambda _: None)


def _refits(library, variant):
    with np.load(adaptation_run_dir(library.domain, variant, 0) / "suffix_refits.npz") as saved:
        return {key: saved[key] for key in ("steps", "starts", "success")}


@needs_zoo
def test_the_refit_method_refits_f_k_on_live_runs_at_every_evaluation_and_a_resume_refits_the_same(library, tmp_path,
                                                                                                    monkeypatch):
    """Every evaluation runs the upstream as it now is and the rest of the plan after it, keeps where those runs
    started the downstream (and whether the rest succeeded), and judges by how many runs all succeeded; a run resumed
    from its checkpoint refits F_k on the same runs, and goes on exactly as a straight run does."""
    from retread.adaptation.adapters import REFIT_ROLLOUTS

    monkeypatch.setattr(type(get_adapter("rm-suffix-refit")), "success_bar", lambda self, pair: 2.0)  # never converges
    partial = _refit_run(library, 400)
    assert not partial.converged and partial.variant == "lift__rm-suffix-refit__lift-carry-place"
    first = _refits(library, partial.variant)
    assert set(first["steps"]) == {0, 200, 400}  # the warm start as it is, then every evaluation
    assert all((first["steps"] == s).sum() <= REFIT_ROLLOUTS for s in (0, 200, 400))
    assert len(first["starts"]) == len(first["success"]) > 0
    assert all(0.0 <= rate <= 1.0 for _, rate in partial.curve)
    assert partial.entry.manifest["target"] == 0.9  # its bar follows from the target, which the entry keeps
    other_target = get_adapter("rm-suffix-refit").adapt(library, "lift", "carry", 400, then=(("place", None),),
                                                        measure_episodes=3, log=lambda _: None, target=0.95)
    assert other_target.cached and "made for a 90% task, not 95%" in other_target.note
    resumed = _refits(library, _refit_run(library, 800).variant)
    assert set(resumed["steps"]) <= {0, 200, 400, 600, 800}  # an evaluation whose runs never reached carry adds none
    assert all(np.array_equal(resumed[k][resumed["steps"] <= 400], first[k]) for k in first)

    monkeypatch.chdir(tmp_path / "zoo")  # a straight run elsewhere, in another copy of the zoo
    straight_zoo = tmp_path / "straight"
    for option in OPTIONS:
        shutil.copytree(SHIPPED / option, straight_zoo / option)
    straight_library = Library.of("kinematic", zoo=straight_zoo)
    straight = _refits(straight_library, _refit_run(straight_library, 800).variant)
    assert all(np.array_equal(straight[k], resumed[k]) for k in resumed)


def test_the_refit_bar_is_the_task_target_over_how_often_the_plan_gets_to_the_upstream():
    """A 90 % task whose first options get 96 % of its runs to the upstream needs the rest at 93.75 %; the bar is never
    below SUPPORTED (the first option: every run gets to it) nor above REFIT_MAX_BAR (a plan that rarely gets there)."""
    from types import SimpleNamespace

    from retread.adaptation.adapters import REFIT_MAX_BAR, SUPPORTED

    refit = get_adapter("rm-suffix-refit")
    def bar(prefix, target=0.9):
        return refit.success_bar(SimpleNamespace(target=target, suffix=SimpleNamespace(prefix_success=prefix)))

    assert bar(0.96) == pytest.approx(0.9 / 0.96) and bar(0.96, target=0.93) == pytest.approx(0.93 / 0.96)
    assert bar(1.0) == SUPPORTED == 0.9
    assert bar(0.5) == bar(0.0) == REFIT_MAX_BAR
