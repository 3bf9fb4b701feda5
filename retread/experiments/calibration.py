"""Is the oracle calibrated? Its a-priori predictions against chain runs it never saw, for every estimator.

For every method (``independent``, ``auto``: the zoo variants :func:`~retread.experiments.evaluation.protocol.method_variants`
picks, kept as ``variants``) the chain of the plan is run from each start position (its first option's origin, as the evaluation
protocol starts it), ``episodes`` times, on seeds from ``seed`` on that the oracle's sets never used. From those
runs:

- **sequences**: every contiguous sub-sequence of 2+ options (the paper's protocol), against the measured rate with
  its 95 % Wilson interval, each estimator's predicted success: for those with a per-start model
  (:data:`~retread.composability.oracle.PER_START_ESTIMATORS`) the oracle's chain with its 95 % interval of the
  rate and the interval a measurement over as many runs should land in
  (:meth:`~retread.composability.oracle.SequencePrediction.interval_for_runs`); an overlap estimator has no model to push through the
  chain, so its prediction is the product of its pairs' (first option's success times each pair's overlap times
  the downstream's own success), without an interval;
- **pairs**: per downstream option, where the real upstream (run from its own origin) handed over, whether it then
  succeeded, against each estimator's pair prediction P(downstream succeeds | the upstream's recorded ends); for the
  per-start estimators also their prediction at each handed-over start: per-start AUROC, Brier score, mean predicted,
  and the share of those starts among the option's recorded ones (:meth:`~retread.composability.oracle.RecordedStarts.covers`);
  and the AUROC a model fit on those starts reaches (:func:`handover_ceiling`: is it the data or the embedding?).
  ``handed_over`` keeps those starts' features and outcomes (``"<variant>/<pair>"``: (features, success)), so a
  changed embedding or competence data can be scored on the same held-out episodes without running them again
  (:func:`rescore`).
"""

from __future__ import annotations

from typing import Callable, Sequence

import numpy as np
from sklearn.linear_model import LogisticRegression
from sklearn.metrics import roc_auc_score
from sklearn.model_selection import cross_val_predict
from sklearn.pipeline import make_pipeline
from sklearn.preprocessing import StandardScaler

from retread.adaptation.library import Library, chain_steps
from retread.composability.oracle import ESTIMATORS, PER_START_ESTIMATORS, Oracle, PairPrediction
from retread.composability.sets import NothingPractised, OptionRecord, mode_of
from retread.domains.base import OwnOrigin, StatePool
from retread.domains.chain import measure_chain
from retread.experiments.evaluation.protocol import AUTO, INDEPENDENT, method_variants, prefix_success, sequence_label
from retread.planning import htn
from retread.planning.predict import initial_facts, make_oracle
from retread.stats import rate_with_interval

#: far from the seeds the zoo's sets were recorded with (training, evaluation, probes start near 0)
HELD_OUT_SEED = 7_000_000
POSITION_SEED_STRIDE = 100_000  # the chain from start position i uses seeds seed + i * stride + episode


def start_scores(predicted: np.ndarray, success: np.ndarray) -> dict:
    """Per-start quality of a success probability: AUROC (nan when every start had the same outcome) and Brier."""
    success = np.asarray(success, dtype=bool)
    auroc = float(roc_auc_score(success, predicted)) if 0 < success.mean() < 1 else float("nan")
    return {"auroc": auroc, "brier": float(np.mean((predicted - success) ** 2)), "predicted": float(np.mean(predicted))}


CEILING_FOLDS = 5


def handover_ceiling(embedded: np.ndarray, success: np.ndarray) -> float:
    """AUROC of a logistic regression fit on the hand-overs themselves, cross-validated (:data:`CEILING_FOLDS`
    folds): how well the embedding can rank the downstream's success where the chain really goes, given data
    from there. Far above the a-priori models' AUROC, the competence data misses those starts, not the
    embedding; near it, the embedding does. nan when either outcome has fewer starts than folds."""
    success = np.asarray(success, dtype=bool)
    if min(success.sum(), (~success).sum()) < CEILING_FOLDS:
        return float("nan")
    model = make_pipeline(StandardScaler(), LogisticRegression(max_iter=2000))
    return float(roc_auc_score(success, cross_val_predict(model, embedded, success, cv=CEILING_FOLDS,
                                                          method="predict_proba")[:, 1]))


def predicted_sequence(oracle: Oracle, records: Sequence[OptionRecord], pairs: Sequence[PairPrediction],
                       measured: dict) -> dict:
    """The oracle's estimator's prediction for running ``records`` (whose adjacent pairs are ``pairs``) against the
    ``measured`` rate (see the module doc)."""
    if oracle.estimator not in PER_START_ESTIMATORS:
        predicted = records[0].own_success() * float(np.prod(
            [pair.estimates[oracle.estimator].overlap * down.own_success() for pair, down in zip(pairs, records[1:])]))
        return {"predicted": predicted, "interval": None, "interval_for_runs": None, "error": predicted - measured["rate"],
                "contains": None, "overlaps": None, "runs_contain": None}
    prediction = oracle.sequence(records)
    interval, for_runs = [prediction.low, prediction.high], list(prediction.interval_for_runs(measured["n"]))
    return {"predicted": prediction.success, "interval": interval, "interval_for_runs": for_runs,
            "error": prediction.success - measured["rate"],
            "contains": interval[0] <= measured["rate"] <= interval[1],
            "overlaps": interval[0] <= measured["high"] and measured["low"] <= interval[1],
            "runs_contain": for_runs[0] <= measured["rate"] <= for_runs[1]}


def calibrate(task: str, domain: str, methods: Sequence[str] = (INDEPENDENT, AUTO), episodes: int = 200,
              seed: int = HELD_OUT_SEED, log: Callable[[str], None] = print, practised: bool = False) -> dict:
    """Sequence and per-pair calibration of every estimator on ``task``'s plan on ``domain`` (see the module doc);
    ``practised``: of the predictions that also read practised episodes (``Library(practised=True)``)."""
    library = Library.of(domain, practised=practised)
    plan = [step.option for step in htn.plan(task, initial_facts(task))]
    scorer = Scorer(library)
    if practised and mode_of(scorer.records(plan, {})) != "practised":  # before the chains run, not after
        raise NothingPractised()
    sequences, handovers, starts, variants = [], [], {}, {}
    for method in methods:
        mapping = variants[method] = method_variants(library, plan, method, log=log)
        policies = [(option, library.option(option, mapping.get(option)).policy) for option in plan]
        records = scorer.records(plan, mapping)
        for i in range(len(plan) - 1):
            start = OwnOrigin() if mapping.get(plan[i]) is None else StatePool(records[i].origin.states)
            outcomes = measure_chain(library.domain, policies[i:], episodes, seed + i * POSITION_SEED_STRIDE, start)
            ok = np.array([prefix_success([vars(s) for s in o.steps], len(plan) - i) for o in outcomes])  # (episodes, options from i)
            for length in range(2, len(plan) - i + 1):
                sequences.append(scorer.sequence(method, mapping, plan[i:i + length], rate_with_interval(ok[:, length - 1])))
                log(sequence_line(sequences[-1]))
            handed = [o.steps[1] for o in outcomes if len(o.steps) > 1]  # the downstream started where the upstream ended
            if handed:
                key = f"{method}/{plan[i]}-{plan[i + 1]}"
                starts[key] = (np.array([s.start_features for s in handed]), np.array([s.success for s in handed]))
                handovers.append(scorer.handover(method, mapping, plan[i], plan[i + 1], *starts[key]))
                log(handover_line(handovers[-1]))
    return {"domain": library.domain.name, "task": task, "plan": plan, "variants": variants, "episodes": episodes, "seed": seed,
            **scored(sequences, handovers, practised), "handed_over": starts}


def rescore(result: dict, handed_over: dict, log: Callable[[str], None] = print, practised: bool = False) -> dict:
    """``result`` of :func:`calibrate` (with the ``handed_over`` starts it kept) predicted again by the current zoo
    and oracle (``practised``: as in :func:`calibrate`): the measured rates and starts are kept, every prediction
    and score is redone. For a changed embedding or competence data, on the same held-out runs, without running
    them again."""
    library = Library.of(result["domain"], practised=practised)
    scorer = Scorer(library)
    sequences = []
    for row in result["sequences"]:
        sequences.append(scorer.sequence(row["variant"], result["variants"][row["variant"]], row["sequence"].split("-"),
                                         row["measured"]))
        log(sequence_line(sequences[-1]))
    handovers = []
    for row in result["pairs"]:
        up, down = row["pair"].split("-")
        handovers.append(scorer.handover(row["variant"], result["variants"][row["variant"]], up, down,
                                         *handed_over[f"{row['variant']}/{row['pair']}"]))
        log(handover_line(handovers[-1]))
    return {**result, **scored(sequences, handovers, practised), "handed_over": handed_over}


def scored(sequences: list[dict], handovers: list[dict], practised: bool) -> dict:
    """The scored rows and each estimator's summary; of a practised calibration, summed over its practised rows only
    (the others, whose entries hold no practised episodes, the repaired variants' among them, are a priori)."""
    mode = "practised" if practised else "a priori"
    counted = [row for row in sequences if row["mode"] == mode]
    if not counted:
        raise NothingPractised()
    return {"mode": mode, "sequences": sequences, "pairs": handovers,
            "summary": {name: summary(counted, name) for name in ESTIMATORS}}


class Scorer:
    """Every estimator's predictions for a variant's sequences and hand-overs, against what was measured."""

    def __init__(self, library: Library):
        self.library = library
        self.oracles = {name: make_oracle(library, estimator=name) for name in ESTIMATORS}
        # a pair is in several sequences; records by (option, variant, what runs before it), as a record's name is its option's
        self._records: dict[tuple, OptionRecord] = {}
        self._pairs: dict[tuple[int, int], PairPrediction] = {}

    def pair(self, up: OptionRecord, down: OptionRecord) -> PairPrediction:
        """The pair's prediction with every estimator's estimate."""
        key = (id(up), id(down))
        if key not in self._pairs:
            self._pairs[key] = self.oracles["competence"].pair(up, down)
        return self._pairs[key]

    def records(self, options: Sequence[str], mapping: dict) -> list[OptionRecord]:
        steps = chain_steps(list(options), mapping)
        for option, variant, after in steps:
            if (option, variant, after) not in self._records:
                self._records[option, variant, after] = self.library.record(option, variant, after=after)
        return [self._records[step] for step in steps]

    def sequence(self, method: str, mapping: dict, options: Sequence[str], measured: dict) -> dict:
        records = self.records(options, mapping)
        pairs = [self.pair(up, down) for up, down in zip(records, records[1:])]
        return {"variant": method, "sequence": sequence_label(options), "length": len(options), "mode": mode_of(records),
                "measured": measured,
                "predictions": {name: predicted_sequence(oracle, records, pairs, measured)
                                for name, oracle in self.oracles.items()}}

    def handover(self, method: str, mapping: dict, upstream: str, downstream: str, features: np.ndarray,
                 success: np.ndarray) -> dict:
        """Where the real ``upstream`` handed over (the downstream's start ``features``) and whether ``downstream``
        then succeeded, against each estimator's pair prediction and, per start, its predicted success."""
        up, down = self.records([upstream, downstream], mapping)
        pair = self.pair(up, down)
        embedded = self.library.domain.oracle_embedding(down.origin.layout.view(features))
        p_up = up.own_success()
        estimators = {}
        for name, oracle in self.oracles.items():
            estimators[name] = {"pair_predicted": pair.estimates[name].predicted_success / p_up if p_up else 0.0}
            if name in PER_START_ESTIMATORS:
                estimators[name].update(start_scores(oracle.success_model(down).predict(embedded), success))
        return {"variant": method, "pair": f"{upstream}-{downstream}", "mode": mode_of([down]), "starts": len(success),
                "covered": float(np.mean(self.oracles["competence"].competence(down).covers(embedded))),
                "measured": rate_with_interval(success), "estimators": estimators,
                "handover_ceiling": handover_ceiling(embedded, success)}


def practised_tag(row: dict) -> str:
    """What a printed row says of its mode: nothing a priori, which every row is unless practised."""
    return " (practised)" if row["mode"] == "practised" else ""


def sequence_line(row: dict) -> str:
    measured = row["measured"]
    return (f"{row['variant']:<12} {row['sequence']:<30}{practised_tag(row)} measured {measured['rate']:6.1%} "
            f"[{measured['low']:.1%}, {measured['high']:.1%}]  predicted " + ", ".join(
                f"{name} {p['predicted']:.1%}" + (f" [{p['interval'][0]:.1%}, {p['interval'][1]:.1%}]" if p["interval"] else "")
                for name, p in row["predictions"].items()))


def handover_line(row: dict) -> str:
    upstream, downstream = row["pair"].split("-")
    return (f"{row['variant']:<12} {downstream} from {upstream}'s real ends{practised_tag(row)}: "
            f"measured {row['measured']['rate']:.1%}; " + "; ".join(
        f"{name} AUROC {scores['auroc']:.2f}, Brier {scores['brier']:.3f}, predicted {scores['predicted']:.1%}"
        for name, scores in row["estimators"].items() if name in PER_START_ESTIMATORS)
        + f"; hand-over ceiling AUROC {row['handover_ceiling']:.2f}")


def summary(sequences: Sequence[dict], estimator: str, bound: float = 0.05) -> dict:
    """How many sequences ``estimator`` predicts within ``bound`` of the measured rate; how many of its intervals of
    the rate contain it or overlap its Wilson interval, and how many of its intervals for that many runs contain it
    (issue 17's acceptance; None without intervals); the largest error."""
    predictions = [row["predictions"][estimator] for row in sequences]
    errors = np.abs([p["error"] for p in predictions])
    with_interval = all(p["interval"] is not None for p in predictions)
    return {"sequences": len(sequences), "bound": bound, "within_bound": int(np.sum(errors <= bound)),
            "interval_contains": sum(p["contains"] for p in predictions) if with_interval else None,
            "runs_interval_contains": sum(p["runs_contain"] for p in predictions) if with_interval else None,
            "intervals_overlap": sum(p["overlaps"] for p in predictions) if with_interval else None,
            "max_error": float(errors.max()) if len(errors) else 0.0, "mean_error": float(errors.mean()) if len(errors) else 0.0}
