"""The composability oracle: predict pair and sequence success from recorded samples.

Nothing is executed. For an adjacent pair (o_i, o_j) each estimator measures
how much of o_i's result set R_i lies where o_j can start, and turns it into a
predicted pair success ``P(o_i succeeds) * P(o_j succeeds | starts in R_i)``:

- ``coverage``   paper pose distance: fraction of R_i inside the k-NN support of O_j
- ``classifier`` k-NN two-sample density ratio: overlap coefficient E_R[min(1, p_O/p_R)]
- ``competence`` P(o_j succeeds | start) learned from o_j's own episodes, averaged over R_i
- ``connected``  fraction of R_i satisfying INIT_j: what "connected" alone would promise

The three overlap scores (coverage, classifier, connected) treat o_j as failing
outside its origin set and succeeding inside it at its own rate; competence
needs no such assumption. A sequence is predicted by pushing R_1 forward
through the chain with each option's recorded start -> end pairs
(nearest neighbour), multiplying competences. Its 95 % interval resamples the
samples and the models: each bootstrap draw also refits every competence on its
option's episodes resampled with replacement, and where a pushed sample lies
outside the downstream's recorded starts (:meth:`SuccessModel.covers`) the draw
cannot tell the nearest recorded cluster from the option's average, so it takes
a random mix of the two.
"""

from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Sequence

import numpy as np
from scipy.spatial import cKDTree
from sklearn.linear_model import LogisticRegression

from retread.composability.distance import PoseIndex
from retread.composability.sets import OptionRecord
from retread.errors import choose
from retread.skills.features import EE_POS, EE_QUAT, FeatureView
from retread.skills.io import atomic_path

Embedding = Callable[[FeatureView], np.ndarray]
# (downstream option name, features) -> (positions (N, 3), wxyz quaternions (N, 4)) in that option's frame
StartPose = Callable[[str, FeatureView], "tuple[np.ndarray, np.ndarray]"]


def absolute_ee_pose(option: str, features: FeatureView):
    """The paper's choice: the absolute end-effector pose."""
    return features[EE_POS], features[EE_QUAT]

ESTIMATORS = ("competence", "coverage", "classifier", "connected")
VERDICTS = ("composable", "not composable", "unknown")


@dataclass
class Estimate:
    estimator: str
    overlap: float  # in [0, 1]: how much of R_i is usable by o_j
    predicted_success: float  # predicted P(pair succeeds)


@dataclass
class PairPrediction:
    upstream: str
    downstream: str
    estimates: dict[str, Estimate]
    used: str
    verdict: str
    samples: int  # successful upstream end states the estimate rests on
    covered: float = 0.0  # share of those ends among the downstream's recorded starts (:meth:`CompetenceModel.covers`)

    @property
    def predicted_success(self) -> float:
        return self.estimates[self.used].predicted_success

    @property
    def overlap(self) -> float:
        return self.estimates[self.used].overlap

    def to_dict(self) -> dict:
        return {
            "upstream": self.upstream,
            "downstream": self.downstream,
            "verdict": self.verdict,
            "estimator": self.used,
            "samples": self.samples,
            "covered": self.covered,
            "estimates": {k: {"overlap": v.overlap, "predicted_success": v.predicted_success} for k, v in self.estimates.items()},
        }


@dataclass
class SequencePrediction:
    options: tuple[str, ...]
    success: float
    low: float
    high: float
    pairs: list[PairPrediction] = field(default_factory=list)
    prefix_success: list[float] = field(default_factory=list)  # after each option

    def to_dict(self) -> dict:
        return {
            "options": list(self.options),
            "predicted_success": self.success,
            "interval": [self.low, self.high],
            "prefix_success": self.prefix_success,
            "pairs": [p.to_dict() for p in self.pairs],
        }


class _Standardiser:
    def __init__(self, data: np.ndarray):
        self.mean = data.mean(axis=0)
        std = data.std(axis=0)
        self.scale = np.where(std > 1e-9, std, 1.0)

    def __call__(self, data: np.ndarray) -> np.ndarray:
        return (data - self.mean) / self.scale


FORWARD_DRAWS_SEED = 0
RESAMPLE_NEIGHBOURS = 3  # a resampled model's k nearest are among the full model's RESAMPLE_NEIGHBOURS * k nearest


def cache_dir() -> Path:
    """Where fitted numbers are kept between processes (``RETREAD_CACHE_DIR``, default ``~/.cache/retread``)."""
    return Path(os.environ.get("RETREAD_CACHE_DIR") or Path.home() / ".cache" / "retread")


def relevance_weights(standardised: np.ndarray, success: np.ndarray) -> np.ndarray:
    """:func:`fit_relevance_weights`, kept on disk by a hash of its inputs: the fit is most of a prediction's time
    (a second or more per option), and the zoo's episodes rarely change."""
    key = hashlib.sha256(np.ascontiguousarray(standardised, dtype=np.float64).tobytes()
                         + np.ascontiguousarray(success, dtype=np.float64).tobytes()).hexdigest()
    file = cache_dir() / "relevance" / f"{key}.npy"
    try:
        return np.load(file)
    except (OSError, ValueError):  # not cached yet, or a broken cache file: fit again
        weights = fit_relevance_weights(standardised, success)
    try:
        with atomic_path(file) as tmp:
            with open(tmp, "wb") as f:
                np.save(f, weights)
    except OSError:  # a read-only home still predicts, only slower
        pass
    return weights


def fit_relevance_weights(standardised: np.ndarray, success: np.ndarray) -> np.ndarray:
    """Per-dimension weights in [0, 1]: how strongly each standardised start dimension predicts success.

    Unweighted, every embedding dimension counts the same, so a k-NN query in 14
    dimensions takes its neighbours from whatever dense cluster is nearest overall.
    Kinova3 place then predicted 98 % from carry ends where it succeeds 71 % of the
    time: the cup's tilt, which decides whether place tips it, was one dimension
    among many. The weight is |a| + |b| of a logistic fit on (z, z^2), so a dimension
    that matters both ways (an offset from the target, either side) counts too.
    Uniform when success does not vary.
    """
    if len(np.unique(success)) < 2:
        return np.ones(standardised.shape[1])
    fit = LogisticRegression(C=1.0, max_iter=2000).fit(np.hstack([standardised, standardised**2]), success)
    coef = np.abs(fit.coef_[0]).reshape(2, -1).sum(axis=0)
    return coef / coef.max() if coef.max() > 0 else np.ones_like(coef)


COMPETENCE_METRICS = ("relevance", "standardised")


class SuccessModel:
    """k-NN estimate of P(success | start) from (embedded start, success) pairs.

    ``metric="relevance"`` (default) weights the standardised embedding dimensions by
    :func:`relevance_weights`; ``"standardised"`` weights them equally (the earlier model,
    kept as the ablation).
    """

    def __init__(self, starts: np.ndarray, success: np.ndarray, k: int = 15, metric: str = "relevance"):
        choose("competence metric", metric, COMPETENCE_METRICS)
        self.standardise = _Standardiser(starts)
        self.success = np.asarray(success).astype(float)
        standardised = self.standardise(starts)
        self.weights = (relevance_weights(standardised, self.success) if metric == "relevance"
                        else np.ones(standardised.shape[1]))
        self.tree = cKDTree(standardised * self.weights)
        self.k = min(k, len(self.success))
        # the recorded starts' reach: 99 % of them have another start this close (unweighted standardised space)
        self.start_tree = cKDTree(standardised)
        gaps = self.start_tree.query(standardised, k=2)[0][:, 1] if len(standardised) > 1 else np.zeros(1)
        self.support_radius = float(np.quantile(gaps, 0.99))

    def predict(self, embedded: np.ndarray) -> np.ndarray:
        return self.success[self._neighbours(embedded, self.k)].mean(axis=1)

    def _neighbours(self, embedded: np.ndarray, k: int) -> np.ndarray:
        _, idx = self.tree.query(self.standardise(embedded) * self.weights, k=k)
        return idx.reshape(len(embedded), -1)

    def predict_resampled(self, embedded: np.ndarray, draws: int, rng: np.random.Generator) -> np.ndarray:
        """(draws, N): :meth:`predict` of ``draws`` models fitted on the episodes resampled with replacement.

        A Poisson bootstrap: in each draw episode i counts c_i ~ Poisson(1) times, so the draw's k nearest are
        the nearest recorded starts taken with those multiplicities, found among the full model's
        ``RESAMPLE_NEIGHBOURS * k`` nearest with one tree query for every draw. Outside the recorded starts
        (:meth:`covers`) a draw predicts a random mix of that and its episodes' overall success: nothing there
        says whether the nearest cluster or the average applies. The relevance weights stay the full fit's
        (cached on disk; refitting them costs a second or more per option and draw).
        """
        counts = rng.poisson(1.0, size=(draws, len(self.success)))
        average = counts @ self.success / np.maximum(counts.sum(axis=1), 1)
        wide = self._neighbours(embedded, min(len(self.success), RESAMPLE_NEIGHBOURS * self.k))
        near = counts[:, wide]  # (draws, N, wide)
        taken = np.clip(self.k - (np.cumsum(near, axis=2) - near), 0, near)
        local = (taken * self.success[wide]).sum(axis=2) / np.maximum(taken.sum(axis=2), 1)
        mix = rng.random((draws, 1))
        return np.where(self.covers(embedded), local, mix * local + (1 - mix) * average[:, None])

    def covers(self, embedded: np.ndarray, factor: float = 2.0) -> np.ndarray:
        """Whether each start lies among the recorded ones: within ``factor`` times :attr:`support_radius` of one.
        Outside, :meth:`predict` only extrapolates from whichever recorded cluster is nearest."""
        distance = self.start_tree.query(self.standardise(embedded), k=1)[0]
        return distance <= factor * self.support_radius


class CompetenceModel(SuccessModel):
    """:class:`SuccessModel` of an option's own episodes, and an estimate of its end state.

    End states are drawn by plain standardised distance whatever the metric: what predicts success is not what
    predicts the end.
    """

    def __init__(self, record: OptionRecord, embed: Embedding, k: int = 15, metric: str = "relevance"):
        episodes = record.episodes
        starts = embed(episodes.view())
        super().__init__(starts, episodes.extras["success"], k, metric)
        ok = episodes.extras["success"]
        self.success_tree = cKDTree(self.standardise(starts)[ok]) if ok.any() else None
        self.success_ends = episodes.extras["end_features"][ok]

    def forward(self, embedded: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Where o_j would end from here: the end of one of the k nearest recorded successful episodes, drawn at random.

        Not just the nearest one: through a chain the nearest-episode map collapses the ends
        onto a handful of recorded episodes (7 distinct Kinova3 carry ends from 965 starts),
        and the next option is then judged on those few.
        """
        k = min(self.k, len(self.success_ends))
        _, idx = self.success_tree.query(self.standardise(embedded), k=k)
        idx = idx.reshape(len(embedded), k)
        return self.success_ends[idx[np.arange(len(embedded)), rng.integers(k, size=len(embedded))]]


class Oracle:
    """Predicts composability of adjacent options from their recorded sets.

    ``embed`` maps a FeatureView batch to the domain's comparison space and
    ``pose`` gives the pose a start of the downstream option is judged by (the
    planning layer passes the domain's ``oracle_embedding`` and ``start_pose``;
    the default pose is the paper's absolute end-effector pose). ``threshold`` is
    the overlap above which a pair is called composable, provided the downstream
    option succeeds from its own origin at least ``min_downstream_success`` of the
    time (an option that fails everywhere "overlaps" perfectly and is still useless);
    with fewer than ``min_samples`` successful upstream ends the verdict is ``unknown``.
    """

    def __init__(
        self,
        embed: Embedding,
        *,
        pose: StartPose = absolute_ee_pose,
        estimator: str = "competence",
        threshold: float = 0.8,
        min_downstream_success: float = 0.5,
        min_samples: int = 30,
        k: int = 10,
        rotation_weight: float = 1.0,
        bootstrap: int = 500,
        model_draws: int = 50,
        seed: int = 0,
        competence_metric: str = "relevance",
    ):
        self.embed = embed
        self.competence_metric = choose("competence metric", competence_metric, COMPETENCE_METRICS)
        self.pose = pose
        self.estimator = choose("estimator", estimator, ESTIMATORS)
        self.threshold = threshold
        self.min_downstream_success = min_downstream_success
        self.min_samples = min_samples
        self.k = k
        self.w = rotation_weight
        self.bootstrap = bootstrap
        self.model_draws = model_draws
        self.seed = seed
        self._competence: list[tuple[OptionRecord, CompetenceModel]] = []

    def competence(self, record: OptionRecord) -> CompetenceModel:
        """The record's competence model, fitted once per record this oracle sees."""
        for known, model in self._competence:
            if known is record:
                return model
        model = CompetenceModel(record, self.embed, metric=self.competence_metric)
        self._competence.append((record, model))
        return model

    # --- the four estimators -------------------------------------------------------
    def coverage(self, ends: FeatureView, origin: FeatureView, downstream: str = "") -> float:
        """Fraction of ends within the own k-NN radius of one of their k nearest origin samples.

        Checking only the k nearest origin samples (not every ball) keeps this
        O(N log N); an end beyond its k nearest samples' radii counts as outside
        even if a sparse, far sample's wide ball would reach it.
        """
        origin_pos, origin_quat = self.pose(downstream, origin)
        end_pos, end_quat = self.pose(downstream, ends)
        index = PoseIndex(origin_pos, origin_quat, self.w)
        k = min(self.k, len(index) - 1)
        radii = index.knn(origin_pos, origin_quat, k + 1)[0][:, -1]  # +1: each point finds itself first
        dist, idx = index.knn(end_pos, end_quat, k)
        return float(np.mean(np.any(dist <= radii[idx] + 1e-12, axis=1)))

    def classifier(self, ends: FeatureView, origin: FeatureView) -> float:
        """Overlap coefficient E_R[min(1, p_O/p_R)] from leave-one-out k-NN class probabilities."""
        r, o = self.embed(ends), self.embed(origin)
        standardise = _Standardiser(np.vstack([r, o]))
        pooled = standardise(np.vstack([r, o]))
        k = min(2 * self.k, len(pooled) - 1)
        _, idx = cKDTree(pooled).query(standardise(r), k=k + 1)
        from_origin = (idx[:, 1:] >= len(r)).mean(axis=1)  # column 0 is the point itself
        # Laplace smoothing keeps the ratio finite; n_R / n_O corrects for unequal set sizes
        p = (from_origin * k + 0.5) / (k + 1.0)
        ratio = p / (1.0 - p) * (len(r) / len(o))
        return float(np.mean(np.minimum(1.0, ratio)))

    def connected(self, ends: FeatureView, downstream: OptionRecord) -> float:
        return float(np.mean(downstream.spec.holds("init", ends)))

    # --- predictions ---------------------------------------------------------------------
    def pair(self, upstream: OptionRecord, downstream: OptionRecord) -> PairPrediction:
        ends = upstream.successful_ends()
        p_up, s_down = upstream.own_success(), downstream.own_success()
        estimates = {}
        if len(ends) >= 2:
            view, origin = ends.view(), downstream.origin.view()
            model, embedded = self.competence(downstream), self.embed(view)
            comp = float(np.mean(model.predict(embedded)))
            covered = float(np.mean(model.covers(embedded)))
            estimates["competence"] = Estimate("competence", min(1.0, comp / max(s_down, 1e-9)), p_up * comp)
            for name, overlap in (
                ("coverage", self.coverage(view, origin, downstream.name)),
                ("classifier", self.classifier(view, origin)),
                ("connected", self.connected(view, downstream)),
            ):
                estimates[name] = Estimate(name, overlap, p_up * overlap * s_down)
        else:
            estimates, covered = {name: Estimate(name, 0.0, 0.0) for name in ESTIMATORS}, 0.0
        if len(ends) < self.min_samples:
            verdict = "unknown"
        else:
            usable = s_down >= self.min_downstream_success
            verdict = "composable" if usable and estimates[self.estimator].overlap >= self.threshold else "not composable"
        return PairPrediction(upstream.name, downstream.name, estimates, self.estimator, verdict, len(ends), covered)

    def chain(self, records: Sequence[OptionRecord]) -> tuple[list[float], np.ndarray]:
        """Predicted success after each option of ``records`` run in order from the first one's origin set, and the
        weight (predicted success of the rest of the chain) of each of the first option's successful ends."""
        prefix, weights, _ = self._push(records, 0, None)
        return prefix, weights

    def _push(self, records: Sequence[OptionRecord], model_draws: int, resample: np.random.Generator | None):
        """:meth:`chain`, and the weights again under ``model_draws`` resampled competence models
        (:meth:`SuccessModel.predict_resampled`), shape (model_draws, ends)."""
        first = records[0]
        ends = first.successful_ends().features
        weights = np.ones(len(ends))
        drawn = np.ones((model_draws, len(ends)))
        prefix = [first.own_success()]
        draws = np.random.default_rng(FORWARD_DRAWS_SEED)  # part of the estimate, so not the bootstrap's seed
        for position, record in enumerate(records[1:], start=1):
            if len(ends) == 0:
                prefix.append(0.0)
                continue
            model = self.competence(record)
            embedded = self.embed(first.layout.view(ends))
            weights = weights * model.predict(embedded)
            if model_draws:
                drawn = drawn * model.predict_resampled(embedded, model_draws, resample)
            prefix.append(first.own_success() * float(weights.mean()))
            if position < len(records) - 1 and model.success_tree is not None:
                ends = model.forward(embedded, draws)
        return prefix, weights, drawn

    def sequence(self, records: Sequence[OptionRecord]) -> SequencePrediction:
        """Predicted success of running ``records`` in order from the first one's origin set; the interval's draw b
        resamples the first option's outcomes, the pushed samples and (model draw b mod ``model_draws``) the
        competence models' episodes."""
        rng = np.random.default_rng(self.seed)
        prefix, weights, drawn = self._push(records, self.model_draws, rng)
        first_outcomes = records[0].result.extras["success"].astype(float)
        n_first, n_ends = len(first_outcomes), len(weights)
        boot = np.empty(self.bootstrap)
        for b in range(self.bootstrap):
            p_first = first_outcomes[rng.integers(n_first, size=n_first)].mean()
            model = drawn[b % len(drawn)] if len(drawn) else weights
            chain = model[rng.integers(n_ends, size=n_ends)].mean() if n_ends else 0.0
            boot[b] = p_first * chain
        pairs = [self.pair(a, b) for a, b in zip(records, records[1:])]
        low, high = np.quantile(boot, [0.025, 0.975])
        return SequencePrediction(tuple(r.name for r in records), prefix[-1], float(low), float(high), pairs, prefix)
