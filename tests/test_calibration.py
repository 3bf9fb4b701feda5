"""Issue 17's acceptance on the kinematic domain: the oracle's a-priori sequence predictions against chain runs on
held-out seeds (:mod:`retread.experiments.calibration`), for the protocol's 10 sequences x {independent, auto}, by
both estimators with a per-start model (competence, value).

60 chain runs per variant and start position keep this around two minutes; at that size the measured rate's own
95 % interval is about +-12 points, so the bar is on the error, on the two intervals overlapping and on the
predicted interval for 60 runs holding the measured rate (issue 17's bar, which the 200-run numbers in
docs/figures/calibration-kinematic.json, from benchmarks/calibration.py, meet as well).
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from retread.composability.oracle import ESTIMATORS, PER_START_ESTIMATORS
from retread.errors import RetreadError
from retread.experiments.calibration import calibrate, handover_ceiling, rescore


@pytest.fixture(scope="module")
def calibration():
    return calibrate("pick_place", "kinematic", episodes=60, log=lambda line: None)


@pytest.mark.parametrize("estimator", PER_START_ESTIMATORS)
def test_sequence_predictions_hold_on_held_out_chain_runs(calibration, estimator):
    s = calibration["summary"][estimator]
    assert s["sequences"] == 20
    assert s["intervals_overlap"] >= 18, calibration["sequences"]
    assert s["runs_interval_contains"] >= 18, calibration["sequences"]
    assert s["within_bound"] >= 14 and s["max_error"] <= 0.12, s


def test_overlap_estimators_are_reported_without_intervals(calibration):
    """coverage, classifier, connected chain as a product of their pair predictions; they have no interval, and
    coverage, which judges the connected-but-not-composable pairs by the origin sets, misses by far."""
    for name in set(ESTIMATORS) - set(PER_START_ESTIMATORS):
        assert calibration["summary"][name]["interval_contains"] is None
        assert all(row["predictions"][name]["interval"] is None for row in calibration["sequences"])
    assert calibration["summary"]["coverage"]["max_error"] > 0.5


@pytest.mark.parametrize("estimator", PER_START_ESTIMATORS)
def test_per_start_models_rank_the_real_upstreams_ends(calibration, estimator):
    """Place from the independent carry's real ends is ranked as issue 17 asks (AUROC >= 0.8; from the repaired
    carry's, which place nearly always completes, there is little to rank: 0.71 at 200 runs), and every downstream's
    per-start Brier score is well below a coin's 0.25."""
    place = [row["estimators"][estimator] for row in calibration["pairs"]
             if row["pair"] == "carry-place" and row["variant"] == "independent"]
    assert place and all(scores["auroc"] >= 0.8 for scores in place), place
    assert all(row["estimators"][estimator]["brier"] < 0.2 for row in calibration["pairs"]), calibration["pairs"]


def test_the_handed_over_starts_are_kept_with_their_outcomes(calibration):
    """Each pair's handed-over starts and outcomes stay in the result, to score a changed oracle on the same runs."""
    assert len(calibration["handed_over"]) == len(calibration["pairs"])
    for row in calibration["pairs"]:
        features, success = calibration["handed_over"][f"{row['variant']}/{row['pair']}"]
        assert len(features) == len(success) == row["starts"]
        assert success.mean() == pytest.approx(row["measured"]["rate"])


def test_rescoring_with_the_same_zoo_predicts_the_same(calibration):
    """:func:`rescore` redoes every prediction from the kept runs: with nothing changed, exactly what was predicted."""
    again = rescore(calibration, calibration["handed_over"], log=lambda line: None)
    assert again["sequences"] == calibration["sequences"]
    assert again["summary"] == calibration["summary"]
    assert json.dumps(again["pairs"]) == json.dumps(calibration["pairs"])  # as text: an AUROC may be nan
    assert calibration["mode"] == again["mode"] == "a priori"
    with pytest.raises(RetreadError, match="--practised-from"):  # the kinematic zoo holds no practised episodes
        rescore(calibration, calibration["handed_over"], log=lambda line: None, practised=True)


def test_the_handover_ceiling_says_whether_the_embedding_can_rank_the_starts():
    """Outcomes the embedding decides rank near 1, outcomes it does not near chance; too few of one outcome: nan."""
    rng = np.random.default_rng(0)
    embedded = rng.normal(size=(200, 3))
    assert handover_ceiling(embedded, embedded[:, 0] > 0) > 0.95
    assert abs(handover_ceiling(embedded, rng.random(200) < 0.5) - 0.5) < 0.12
    assert np.isnan(handover_ceiling(embedded, np.arange(200) < 3))


def test_each_variant_is_scored_with_its_own_entries(calibration):
    """A record is named by its option, so auto's repaired carry must not reuse the pair scored for the zoo's carry."""
    from retread.adaptation.library import Library
    from retread.planning.predict import make_oracle

    library = Library.of("kinematic")
    oracle = make_oracle(library)
    assert calibration["variants"]["auto"], "the kinematic auto plan repairs nothing: nothing to tell apart"
    for row in calibration["pairs"]:
        mapping = calibration["variants"][row["variant"]]
        up, down = (library.record(option, mapping.get(option)) for option in row["pair"].split("-"))
        expected = oracle.pair(up, down).estimates["coverage"].predicted_success / up.own_success()
        assert row["estimators"]["coverage"]["pair_predicted"] == pytest.approx(expected), row


def test_the_end_model_benchmark_judges_each_later_option_both_ways(tmp_path):
    """benchmarks/end_model.py on the kinematic zoo: one row per option after the first, each with the measured rate
    and the competence over the real starts and over the end model's."""
    script = Path(__file__).resolve().parent.parent / "benchmarks" / "end_model.py"
    out = tmp_path / "end-model.json"
    subprocess.run([sys.executable, str(script), "--domain", "kinematic", "--chain", "lift-carry-place", "--episodes", "30",
                    "--seed", "5", "--json", str(out)], check=True, capture_output=True)
    found = json.loads(out.read_text())
    assert [row["option"] for row in found["rows"]] == ["carry", "place"]
    for row in found["rows"]:
        assert 0.0 <= row["from_real_starts"] <= 1.0 and 0.0 <= row["from_end_model"] <= 1.0
        assert row["measured"]["n"] > 0 and 0.0 <= row["prefix_predicted"] <= 1.0
