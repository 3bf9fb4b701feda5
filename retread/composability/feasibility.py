"""Suffix feasibility F_k(s) = P(options k..n of a plan all succeed | option k starts in s).

Fitted from chain rollouts of the plan's suffix (each: where option k started, and whether it and every option
after it succeeded), so it judges a start by what the rest of the plan really does from there, not by a product
of per-option competences pushed through recorded end states (the oracle's chain, which predicted Kinova3 carry
→ place at 97 % where it measured 60 %). It is the terminal bonus of the suffix result method: option k-1 is
fine-tuned to end where F_k is high (RM-Support with the next option's competence replaced by the rest of the
plan's; T-STAR's initiation-set discriminator, Sequential Dexterity's transition feasibility).

The estimator is the oracle's relevance-weighted k-NN (:class:`~retread.composability.oracle.SuccessModel`), not a
logistic or MLP classifier: what decides a suffix is often an offset either side of a target (a tilt, a grasp
height), which a linear boundary cannot draw, a few hundred rollouts are too few to fit a network reliably, and
the relevance weights keep a decisive dimension from being outvoted by the many that do not matter. rm-suffix-finetune
fits it once, on where the current upstream ends, so a policy that learns to end far from every rollout is judged by
the nearest ones; rm-suffix-refit refits it on the upstream's new ends as it learns, as T-STAR alternates.
"""

from __future__ import annotations

import numpy as np

from retread.composability.oracle import SuccessModel


class SuffixFeasibility(SuccessModel):
    """F_k from ``starts`` (embedded start of option k, one row per rollout that reached it) and ``success``
    (whether options k..n all succeeded); :meth:`predict` gives F_k of embedded starts, as a competence model."""

    def __init__(self, starts: np.ndarray, success: np.ndarray, k: int | None = None, metric: str = "relevance"):
        if len(starts) == 0:
            raise ValueError("suffix feasibility needs at least one rollout that reached the suffix")
        # k ~ sqrt(n), the consistent choice (k grows, k/n shrinks): a suffix's success is noisier than one option's,
        # so a few hundred rollouts need more neighbours than a competence model's 15; a handful still varies
        super().__init__(np.asarray(starts, dtype=float), success, k or max(1, round(np.sqrt(len(starts)))), metric)

    @property
    def rate(self) -> float:
        """The suffix's success over the rollouts it was fitted on."""
        return float(self.success.mean())
