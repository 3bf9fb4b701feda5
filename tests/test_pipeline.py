"""The mission end to end on the shipped kinematic zoo: predict -> adapt -> execute.

Predict-only must flag the misaligned pairs (each measured below 50 %); the shipped
repairs of ours (cached in the zoo) must raise measured pair success by at least 30 points;
the oracle's predicted pair success must agree with the measured one within 2 points on
every pair, and the measurements must be the ones docs/figures/pairs-kinematic.json holds
(docs/results.md quotes them). The paper's methods: Origin is trained here, on the pair where
it converges in seconds (grasp -> lift); RM-Centroid and RM-Density used their whole budget
on carry -> place without converging, and a plan never uses what they left.

What the shipped zoo shows (see README): every pair is connected (R_i inside INIT_j)
and none is composable in the paper's sense (R_i outside O_j). Two pairs fail often:
reach leaves the gripper at any yaw, grasp was trained pre-aligned; carry leaves the
cup up to 0.47 m high, place was trained (and given time) for 0.10-0.14 m. The other
downstream policies generalise beyond their origin sets, which the competence estimator
sees and the overlap estimators don't.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from retread.adaptation.adapters import get_adapter, measure_pair
from retread.adaptation.library import Library
from retread.adaptation.selection import repair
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
EPISODES, SEED = 300, 5
TOLERANCE = 0.02  # |predicted - measured| pair success; docs/results.md shows each pair's gap
PAIRS_ARTIFACT = Path(__file__).resolve().parent.parent / "docs" / "figures" / "pairs-kinematic.json"


@pytest.fixture(scope="module")
def library():
    return Library.of(DOMAIN)


@pytest.fixture(scope="module")
def prediction():
    return predict("pick_place", DOMAIN, seed=0)


@pytest.fixture(scope="module")
def measured(library, prediction):
    return {
        (p.upstream, p.downstream): measure_pair(library, (p.upstream, None), (p.downstream, None), EPISODES, seed=SEED)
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
        assert abs(pair.predicted_success - measured[key]["rate"]) <= TOLERANCE, (key, pair.predicted_success, measured[key])


def test_pair_measurements_are_the_committed_ones(measured):
    committed = json.loads(PAIRS_ARTIFACT.read_text())
    assert (committed["episodes"], committed["seed"]) == (EPISODES, SEED)
    assert {tuple(row["pair"].split("-")): row["measured"] for row in committed["pairs"]} == measured


# (method, upstream, downstream): our repairs shipped in the zoo, each a converged adaptation the test only reads
REPAIRS = [("origin-finetune", "reach", "grasp"), ("rm-support", "carry", "place")]
BUDGET = 150_000


@pytest.mark.parametrize("method, upstream, downstream", REPAIRS)
def test_shipped_repair_raises_pair_success_by_30_points(library, measured, method, upstream, downstream):
    adaptation = get_adapter(method).adapt(library, upstream, downstream, BUDGET, measure_episodes=0)
    assert adaptation.cached and adaptation.converged  # the shipped adaptation is reused, never retrained by a test
    after = measure_pair(library, *adaptation.pair_options(), EPISODES, seed=SEED)
    assert after["rate"] >= measured[(upstream, downstream)]["rate"] + 0.30


def test_paper_origin_converges_on_grasp_lift_and_keeps_it_composable(tmp_path, monkeypatch):
    """Origin (paper), trained here with the domain's own hyperparameters: lift retrained from grasp's real ends."""
    for option in OPTIONS:
        shutil.copytree(ZOO / option, tmp_path / "zoo" / option)
    monkeypatch.chdir(tmp_path)  # its run directory goes under runs/ here
    budget = 12_000  # lift converged independently in 4 000 samples
    result = get_adapter("origin").adapt(Library.of(DOMAIN, zoo=tmp_path / "zoo"), "grasp", "lift", budget,
                                         measure_episodes=EPISODES, log=lambda _: None)
    assert result.converged and not result.cached and result.samples <= budget
    assert result.after["measured"]["rate"] >= 0.95 and result.after["measured"]["n"] == EPISODES


@pytest.mark.parametrize("method", ["rm-centroid", "rm-density"])
def test_paper_result_methods_did_not_converge_on_carry_place_and_a_plan_never_uses_them(library, prediction, method):
    variant = get_adapter(method).variant("carry", "place")
    manifest = library.entry("carry", variant).manifest
    assert not manifest["converged"] and manifest["steps"] == manifest["budget"] == BUDGET
    pair = next(p for p in prediction.pairs if (p.upstream, p.downstream) == ("carry", "place"))
    fixed = repair(library, [pair], method, BUDGET, train=False, log=lambda _: None)
    assert fixed.variants == {} and fixed.missing == [] and "did not converge" in fixed.reasons[0]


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
    from retread.experiments.run import plan_and_execute

    def outcomes(workers):
        report = plan_and_execute("pick_place", DOMAIN, episodes=6, seed=11, workers=workers, log=lambda _: None)
        return [(e.seed, e.success, e.end_reason, [(s.option, s.success, s.steps) for s in e.steps]) for e in report.episodes]

    assert outcomes(2) == outcomes(1)
