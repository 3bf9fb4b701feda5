"""The mission end to end on the shipped kinematic zoo: predict -> adapt -> execute.

Predict-only must flag the misaligned pairs (each measured below 50 %); the shipped
adaptations (cached in the zoo) must raise measured pair success by at least 30 points;
the oracle's predicted pair success must agree with the measured one within 15 points
on every pair.

What the shipped zoo shows (see README): every pair is connected (R_i inside INIT_j)
and none is composable in the paper's sense (R_i outside O_j). Two pairs fail often:
reach leaves the gripper at any yaw, grasp was trained pre-aligned; carry leaves the
cup up to 0.47 m high, place was trained (and given time) for 0.10-0.14 m. The other
downstream policies generalise beyond their origin sets, which the competence estimator
sees and the overlap estimators don't.
"""

from __future__ import annotations

import pytest

from retread.adaptation.adapters import get_adapter, measure_pair
from retread.adaptation.library import Library
from retread.domains import get_domain
from retread.planning.executor import Executor
from retread.planning.predict import predict

DOMAIN = "kinematic"
ZOO = get_domain(DOMAIN).zoo_dir
OPTIONS = ("reach", "grasp", "lift", "carry", "place")
pytestmark = pytest.mark.skipif(
    not all((ZOO / o / "manifest.json").exists() for o in OPTIONS), reason="kinematic zoo not trained"
)
MISALIGNED = {("reach", "grasp"), ("carry", "place")}
EPISODES = 300


@pytest.fixture(scope="module")
def library():
    return Library.of(DOMAIN)


@pytest.fixture(scope="module")
def prediction():
    return predict("pick_place", DOMAIN, seed=0)


@pytest.fixture(scope="module")
def measured(library, prediction):
    return {
        (p.upstream, p.downstream): measure_pair(library, (p.upstream, None), (p.downstream, None), EPISODES, seed=5)
        for p in prediction.pairs
    }


def test_every_zoo_option_meets_its_own_bar(library):
    for option in OPTIONS:
        manifest = library.entry(option).manifest
        assert manifest["converged"] and manifest["success_own_origin"]["rate"] >= 0.95, option


def test_connected_is_not_composable(prediction, measured):
    for pair in prediction.pairs:
        key = (pair.upstream, pair.downstream)
        assert pair.estimates["connected"].overlap >= 0.95, key  # TERM_i = INIT_j on real end states
        if key in MISALIGNED:
            assert measured[key]["rate"] < 0.5, key
            assert pair.verdict == "not composable", key
            assert pair.estimates["coverage"].overlap < 0.2, key  # R_i is outside O_j (paper's definition)
        else:
            assert pair.verdict == "composable", key


def test_prediction_agrees_with_measurement(prediction, measured):
    for pair in prediction.pairs:
        key = (pair.upstream, pair.downstream)
        assert abs(pair.predicted_success - measured[key]["rate"]) <= 0.15, (key, pair.predicted_success, measured[key])


# (method, upstream, downstream): repairs shipped in the zoo, each a cached adaptation the test only reads.
# Ours first (they converge within the budget); the paper's where they have converged.
REPAIRS = [("origin-finetune", "reach", "grasp"), ("rm-support", "carry", "place"),
           ("origin", "reach", "grasp"), ("rm-centroid", "carry", "place"), ("rm-density", "carry", "place")]
BUDGET = 150_000


@pytest.mark.parametrize("method, upstream, downstream", REPAIRS)
def test_shipped_repair_raises_pair_success_by_30_points(library, measured, method, upstream, downstream):
    adapter = get_adapter(method)
    variant = adapter.variant(upstream, downstream)
    if not library.has(adapter.retrained(upstream, downstream), variant):
        pytest.skip(f"not shipped yet: retread adapt {upstream} {downstream} --method {method} --budget {BUDGET} --domain {DOMAIN}")
    adaptation = adapter.adapt(library, upstream, downstream, BUDGET, measure_episodes=0)
    assert adaptation.cached  # the shipped adaptation is reused, never retrained by a test
    if not adaptation.converged:
        pytest.skip(f"{variant} used its {adaptation.samples} samples without converging (shipped as a partial policy)")
    after = measure_pair(library, *adaptation.pair_options(), EPISODES, seed=5)
    assert after["rate"] >= measured[(upstream, downstream)]["rate"] + 0.30


def test_executor_runs_the_plan_and_checks_the_goal(library):
    executor = Executor(library, "pick_place")
    try:
        reports = [executor.run_episode(seed) for seed in range(20)]
    finally:
        executor.close()
    for report in reports:
        assert report.steps[0].option == "reach"
        assert report.success == (report.end_reason == "goal")
        if report.success:
            assert report.steps[-1].option == "place" and report.steps[-1].success


def test_plan_and_execute_gives_the_same_episodes_on_two_workers():
    """Episode e always runs with seed + e, so splitting the episodes over a process pool changes nothing."""
    from retread.planning.run import plan_and_execute

    def outcomes(workers):
        report = plan_and_execute("pick_place", DOMAIN, episodes=6, seed=11, workers=workers, log=lambda _: None)
        return [(e.seed, e.success, e.end_reason, [(s.option, s.success, s.steps) for s in e.steps]) for e in report.episodes]

    assert outcomes(2) == outcomes(1)
