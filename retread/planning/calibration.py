"""Is the oracle calibrated? Its a-priori predictions against chain runs it never saw.

For every variant (``independent``, ``auto``: the zoo entries :func:`~retread.planning.evaluation.variant_mapping`
picks) the chain of the plan is run from each start position (its first option's origin, as the evaluation
protocol starts it), ``episodes`` times, on seeds from ``seed`` on that the oracle's sets never used. From those
runs:

- **sequences**: every contiguous sub-sequence of 2+ options (the paper's protocol), the oracle's predicted
  success with its 95 % interval (:meth:`~retread.composability.oracle.Oracle.sequence`) against the measured rate
  with its 95 % Wilson interval;
- **competence**: per downstream option, its competence model's prediction at each start where the real upstream
  (run from its own origin) handed over, against whether it then succeeded: per-start AUROC, Brier score, mean
  predicted vs measured, and the share of those starts among the option's recorded ones
  (:meth:`~retread.composability.oracle.SuccessModel.covers`).
"""

from __future__ import annotations

from typing import Callable, Sequence

import numpy as np
from sklearn.metrics import roc_auc_score

from retread.adaptation.library import Library
from retread.domains.base import OwnOrigin, StatePool
from retread.domains.chain import measure_chain
from retread.planning import htn
from retread.planning.evaluation import prefix_success, sequence_label, variant_mapping
from retread.planning.predict import initial_facts, make_oracle
from retread.stats import rate_with_interval

#: far from the seeds the zoo's sets were recorded with (training, evaluation, probes start near 0)
HELD_OUT_SEED = 7_000_000
POSITION_SEED_STRIDE = 100_000  # the chain from start position i uses seeds seed + i * stride + episode


def competence_scores(predicted: np.ndarray, success: np.ndarray) -> dict:
    """Per-start quality of a success probability: AUROC (nan when every start had the same outcome) and Brier."""
    success = np.asarray(success, dtype=bool)
    auroc = float(roc_auc_score(success, predicted)) if 0 < success.mean() < 1 else float("nan")
    return {"auroc": auroc, "brier": float(np.mean((predicted - success) ** 2)), "predicted": float(np.mean(predicted)),
            "measured": rate_with_interval(success)}


def calibrate(task: str, domain: str, variants: Sequence[str] = ("independent", "auto"), episodes: int = 200,
              seed: int = HELD_OUT_SEED, log: Callable[[str], None] = print) -> dict:
    """Sequence and per-start competence calibration of ``task``'s plan on ``domain`` (see the module doc)."""
    library = Library.of(domain)
    plan = [step.option for step in htn.plan(task, initial_facts(task))]
    oracle = make_oracle(library)
    sequences, competence = [], []
    for variant in variants:
        mapping = variant_mapping(library, plan, variant, log=log)
        records = [library.record(option, mapping.get(option)) for option in plan]
        policies = [(option, library.option(option, mapping.get(option)).policy) for option in plan]
        for i in range(len(plan) - 1):
            start = OwnOrigin() if mapping.get(plan[i]) is None else StatePool(records[i].origin.states)
            outcomes = measure_chain(library.domain, policies[i:], episodes, seed + i * POSITION_SEED_STRIDE, start)
            ok = np.array([prefix_success([vars(s) for s in o.steps], len(plan) - i) for o in outcomes])  # (episodes, options from i)
            for length in range(2, len(plan) - i + 1):
                prediction = oracle.sequence(records[i:i + length])
                measured = rate_with_interval(ok[:, length - 1])
                row = {"variant": variant, "sequence": sequence_label(plan[i:i + length]), "length": length,
                       "predicted": prediction.success, "interval": [prediction.low, prediction.high],
                       "measured": measured, "error": prediction.success - measured["rate"],
                       "contains": prediction.low <= measured["rate"] <= prediction.high,
                       "overlaps": prediction.low <= measured["high"] and measured["low"] <= prediction.high}
                sequences.append(row)
                log(f"{variant:<12} {row['sequence']:<30} predicted {row['predicted']:6.1%} "
                    f"[{prediction.low:.1%}, {prediction.high:.1%}]  measured {measured['rate']:6.1%} "
                    f"[{measured['low']:.1%}, {measured['high']:.1%}]")
            handed = [o.steps[1] for o in outcomes if len(o.steps) > 1]  # the downstream started where the upstream ended
            if handed:
                down = records[i + 1]
                embedded = library.domain.oracle_embedding(down.origin.layout.view(np.array([s.start_features for s in handed])))
                model = oracle.competence(down)
                scores = competence_scores(model.predict(embedded), np.array([s.success for s in handed]))
                competence.append({"variant": variant, "pair": f"{plan[i]}-{plan[i + 1]}", "starts": len(handed),
                                   "covered": float(np.mean(model.covers(embedded))), **scores})
                log(f"{variant:<12} {plan[i + 1]} from {plan[i]}'s real ends: AUROC {scores['auroc']:.2f}, "
                    f"Brier {scores['brier']:.3f}, predicted {scores['predicted']:.1%} vs {scores['measured']['rate']:.1%}")
    return {"domain": library.domain.name, "task": task, "plan": plan, "episodes": episodes, "seed": seed,
            "sequences": sequences, "competence": competence, "summary": summary(sequences)}


def summary(sequences: Sequence[dict], bound: float = 0.05) -> dict:
    """How many sequences are predicted within ``bound`` of the measured rate, and how many predicted intervals
    contain it (issue 17's acceptance) or overlap its Wilson interval, with the largest error."""
    errors = np.abs([row["error"] for row in sequences])
    return {"sequences": len(sequences), "bound": bound, "within_bound": int(np.sum(errors <= bound)),
            "interval_contains": int(sum(row["contains"] for row in sequences)),
            "intervals_overlap": int(sum(row["overlaps"] for row in sequences)),
            "max_error": float(errors.max()) if len(errors) else 0.0, "mean_error": float(errors.mean()) if len(errors) else 0.0}
