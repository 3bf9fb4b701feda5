"""Whole plans measured in the simulator (the zoo's plans.json) and the plan-level repair's use of them, on the
kinematic domain in a temporary copy of its zoo."""

from __future__ import annotations

import shutil

import pytest

from retread.adaptation.library import Library
from retread.adaptation.plans import LEDGER, PlanLedger, measure_plan
from retread.adaptation.selection import repair_plan
from retread.domains import get_domain
from retread.errors import RetreadError
from retread.planning.predict import predict

SHIPPED = get_domain("kinematic").zoo_dir
OPTIONS = ["reach", "grasp", "lift", "carry", "place"]
needs_zoo = pytest.mark.skipif(not (SHIPPED / "adapted").exists(), reason="kinematic zoo not trained")


@pytest.fixture
def library(tmp_path):
    shutil.copytree(SHIPPED, tmp_path / "zoo")
    return Library.of("kinematic", zoo=tmp_path / "zoo")


def measured(rate, n=200):
    return {"rate": rate, "low": rate - 0.05, "high": rate + 0.05, "n": n}


@needs_zoo
def test_a_measured_plan_counts_while_its_policies_are_the_zoos(library):
    got = measure_plan(library, OPTIONS, {}, 20, seed=5)
    assert got["n"] == 20 and 0.0 <= got["rate"] <= 1.0
    assert measure_plan(library, OPTIONS, {}, 20, seed=5) == got  # same seed, same runs
    ledger = PlanLedger(library)
    ledger.record(OPTIONS, {}, got, 5, "retread measure-plan")
    assert ledger.lookup(OPTIONS, {})["measured"] == got
    assert ledger.lookup(OPTIONS, {"carry": "carry__rm-support__carry-place"}) is None  # another plan
    path = library.root / LEDGER  # measured with a place the zoo no longer has: it no longer counts
    path.write_text(path.read_text().replace(library.entry("place").manifest["files"]["model.zip"], "0" * 64))
    assert ledger.lookup(OPTIONS, {}) is None and ledger.measured(OPTIONS) == []
    with pytest.raises(RetreadError, match="at least one run"):
        measure_plan(library, OPTIONS, {}, 0, seed=5)


@needs_zoo
def test_the_repair_runs_a_plan_measured_higher_than_its_measured_choice(library):
    pairs = predict("pick_place", "kinematic").pairs
    chosen = repair_plan(library, pairs, train=False, log=lambda _: None).variants
    assert chosen, "the kinematic plan is repaired from the zoo"
    ledger = PlanLedger(library)
    ledger.record(OPTIONS, {}, measured(0.9), 0, "test")
    again = repair_plan(library, pairs, train=False, log=lambda _: None)
    assert again.variants == chosen  # its own choice unmeasured: a measured plan does not overrule a prediction
    ledger.record(OPTIONS, chosen, measured(0.5), 0, "test")
    again = repair_plan(library, pairs, train=False, log=lambda _: None)
    assert again.variants == {} and "measured as whole plans" in again.reasons[-1]
    ledger.record(OPTIONS, {}, measured(0.4), 0, "test")  # measured again, lower: the predicted choice stands
    assert repair_plan(library, pairs, train=False, log=lambda _: None).variants == chosen


@needs_zoo
def test_a_measured_plan_runs_even_with_entries_made_in_another_plans_context(library, monkeypatch):
    from retread.adaptation.selection import PlanModel, measured_choice

    model = PlanModel(library, predict("pick_place", "kinematic").pairs)
    monkeypatch.setattr(model, "valid", lambda variants: {})  # as if the chooser could build no adapted entry
    other = {"carry": "carry__rm-support__carry-place"}
    ledger = PlanLedger(library)
    ledger.record(OPTIONS, {}, measured(0.5), 0, "test")
    ledger.record(OPTIONS, other, measured(0.9), 0, "test")
    reasons = []
    assert measured_choice(model, {}, reasons) == other and "measured as whole plans" in reasons[-1]
    ledger.record(OPTIONS, {"carry": "carry__rm-centroid__carry-place"}, measured(0.95), 0, "test")  # a partial entry
    assert measured_choice(model, {}, []) == other


@needs_zoo
def test_a_broken_ledger_names_the_fix(library):
    (library.root / LEDGER).write_text("{not json")
    with pytest.raises(RetreadError, match="restore it from git or delete it"):
        PlanLedger(library).lookup(OPTIONS, {})


def with_outcomes(outcomes: str) -> dict:
    return measured(outcomes.count("1") / len(outcomes), len(outcomes)) | {"outcomes": outcomes}


PARTIAL_CARRY = {"carry": "carry__rm-centroid__carry-place"}  # the kinematic zoo's: it missed its bar


@needs_zoo
def test_measured_runs_keep_each_runs_outcome(library):
    got = measure_plan(library, OPTIONS, {}, 12, seed=5)
    assert len(got["outcomes"]) == 12 and got["outcomes"].count("1") == round(got["rate"] * 12)


@needs_zoo
def test_a_plan_clearly_better_than_every_runnable_one_accepts_its_partial_entries(library):
    """Measured from the same seeds, a sign test over the runs decides; an accepted entry moves to adapted/, says which
    plan accepted it against which, and the chooser then runs that plan."""
    from retread.adaptation.selection import PlanModel, measured_choice

    ledger, entry = PlanLedger(library), library.entry("carry", PARTIAL_CARRY["carry"])
    assert entry.path.parent.name == "partial" and ledger.runs_partial(PARTIAL_CARRY)
    ledger.record(OPTIONS, {}, with_outcomes("1" * 150 + "0" * 50), 0, "retread measure-plan")
    # 10 runs better, 5 worse: not clearly so
    ledger.record(OPTIONS, PARTIAL_CARRY, with_outcomes("1" * 145 + "0" * 5 + "1" * 10 + "0" * 40), 0, "test")
    assert ledger.accept(OPTIONS, PARTIAL_CARRY, log=lambda _: None) == [] and ledger.runs_partial(PARTIAL_CARRY)
    # 30 runs better, 2 worse, on the same seeds
    ledger.record(OPTIONS, PARTIAL_CARRY, with_outcomes("1" * 148 + "0" * 2 + "1" * 30 + "0" * 20), 0, "test")
    assert ledger.accept(OPTIONS, PARTIAL_CARRY, log=lambda _: None) == [PARTIAL_CARRY["carry"]]
    moved = library.entry("carry", PARTIAL_CARRY["carry"])
    assert moved.path.parent.name == "adapted" and not moved.manifest["converged"]
    assert moved.manifest["accepted"]["against"] == [[o, None] for o in OPTIONS]
    assert not ledger.runs_partial(PARTIAL_CARRY)
    model = PlanModel(library, predict("pick_place", "kinematic").pairs)
    assert measured_choice(model, {}, []) == PARTIAL_CARRY
    assert ledger.accept(OPTIONS, PARTIAL_CARRY) == []  # nothing partial left


@needs_zoo
def test_acceptance_needs_a_measured_rival_and_otherwise_compares_intervals(library):
    ledger = PlanLedger(library)
    ledger.record(OPTIONS, PARTIAL_CARRY, measured(0.9), 0, "test")
    with pytest.raises(RetreadError, match="measure the auto plan first"):
        ledger.accept(OPTIONS, PARTIAL_CARRY)
    ledger.record(OPTIONS, {}, measured(0.86), 7, "test")  # other seeds: 0.85 is not above 0.86
    assert ledger.accept(OPTIONS, PARTIAL_CARRY, log=lambda _: None) == []
    ledger.record(OPTIONS, {}, measured(0.84), 7, "test")
    assert ledger.accept(OPTIONS, PARTIAL_CARRY, log=lambda _: None) == [PARTIAL_CARRY["carry"]]
    with pytest.raises(RetreadError, match="measure it first"):
        ledger.accept(OPTIONS, {"carry": "carry__rm-density__carry-place"})
