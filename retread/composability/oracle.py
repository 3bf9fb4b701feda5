"""The composability oracle: predict pair and sequence success from recorded samples.

Nothing is executed. For an adjacent pair (o_i, o_j) each estimator measures
how much of o_i's result set R_i lies where o_j can start, and turns it into a
predicted pair success ``P(o_i succeeds) * P(o_j succeeds | starts in R_i)``:

- ``competence`` P(o_j succeeds | start) learned from o_j's own episodes (k-NN), averaged over R_i
- ``value``      the same from a learned success probability of o_j's own episodes (:class:`ValueModel`)
- ``coverage``   paper pose distance: fraction of R_i inside the k-NN support of O_j
- ``classifier`` k-NN two-sample density ratio: overlap coefficient E_R[min(1, p_O/p_R)]
- ``connected``  fraction of R_i satisfying INIT_j: what "connected" alone would promise

The three overlap scores (coverage, classifier, connected) treat o_j as failing
outside its origin set and succeeding inside it at its own rate; competence and
value need no such assumption. A sequence is predicted by pushing R_1 forward
through the chain with each option's recorded start -> end pairs
(nearest neighbour), multiplying per-start success probabilities (value's under
``value``, else competence's). Its 95 % interval resamples the
samples and the models: each bootstrap draw also refits every success model on its
option's episodes resampled with replacement, and where a pushed sample lies
outside the downstream's recorded starts (:meth:`RecordedStarts.covers`) the draw
cannot tell the model's extrapolation from the option's average, so it takes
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
from scipy.special import expit

from retread.composability.distance import QUERY_WORKERS, PoseIndex
from retread.composability.sets import OptionRecord
from retread.defaults import DEFAULT_ESTIMATOR, DEFAULT_THRESHOLD
from retread.errors import choose
from retread.skills.features import EE_POS, EE_QUAT, FeatureView
from retread.skills.io import atomic_path

Embedding = Callable[[FeatureView], np.ndarray]
# (downstream option name, features) -> (positions (N, 3), wxyz quaternions (N, 4)) in that option's frame
StartPose = Callable[[str, FeatureView], "tuple[np.ndarray, np.ndarray]"]


def absolute_ee_pose(option: str, features: FeatureView):
    """The paper's choice: the absolute end-effector pose."""
    return features[EE_POS], features[EE_QUAT]

ESTIMATORS = ("competence", "value", "coverage", "classifier", "connected")
PER_START_ESTIMATORS = ("competence", "value")  # with a model of P(success | start), which a sequence multiplies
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


RUNS_DRAWS_SEED = 0  # the binomial draws of :meth:`SequencePrediction.interval_for_runs`
RUNS_DRAWS_PER_RATE = 20  # binomial draws per bootstrap draw of the rate: 10 000 from the default 500


@dataclass
class SequencePrediction:
    """Predicted success of a sequence. ``low``/``high`` bound the success *rate* (95 %: the first option's outcomes,
    the pushed samples and the success models resampled, ``draws`` of the rate); a rate *measured* over n runs
    scatters further, by its binomial noise: :meth:`interval_for_runs` is where such a measurement should land."""

    options: tuple[str, ...]
    success: float
    low: float
    high: float
    pairs: list[PairPrediction] = field(default_factory=list)
    prefix_success: list[float] = field(default_factory=list)  # after each option
    draws: np.ndarray = field(default_factory=lambda: np.zeros(0), repr=False)  # bootstrap draws of the rate

    def interval_for_runs(self, runs: int, level: float = 0.95) -> tuple[float, float]:
        """The central ``level`` interval of the success rate that ``runs`` runs of the sequence would measure: each
        bootstrap draw of the rate, then the share of ``runs`` Bernoulli trials at that rate that succeed."""
        if runs < 1:
            raise ValueError(f"runs must be at least 1, not {runs}")
        rates = self.draws if len(self.draws) else np.array([self.success])
        measured = np.random.default_rng(RUNS_DRAWS_SEED).binomial(runs, np.repeat(rates, RUNS_DRAWS_PER_RATE)) / runs
        low, high = np.quantile(measured, [(1 - level) / 2, (1 + level) / 2])
        return float(low), float(high)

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


def _cached(kind: str, inputs: Sequence[np.ndarray], fit: Callable[[], np.ndarray]) -> np.ndarray:
    """``fit()``, kept on disk under :func:`cache_dir` / ``kind`` by a hash of ``inputs``: the fits are most of a
    prediction's time (a second or more per option), and the zoo's episodes rarely change."""
    digest = hashlib.sha256()
    for array in inputs:
        digest.update(np.ascontiguousarray(array, dtype=np.float64).tobytes())
    file = cache_dir() / kind / f"{digest.hexdigest()}.npy"
    try:
        return np.load(file)
    except (OSError, ValueError):  # not cached yet, or a broken cache file: fit again
        fitted = fit()
    try:
        with atomic_path(file) as tmp:
            with open(tmp, "wb") as f:
                np.save(f, fitted)
    except OSError:  # a read-only home still predicts, only slower
        pass
    return fitted


def _quadratic(standardised: np.ndarray) -> np.ndarray:
    """The standardised starts z and their squares: a logistic fit on them draws a boundary either side of a target."""
    return np.hstack([standardised, standardised**2])


def relevance_weights(standardised: np.ndarray, success: np.ndarray) -> np.ndarray:
    """:func:`fit_relevance_weights`, cached (:func:`_cached`)."""
    return _cached("relevance", (standardised, success), lambda: fit_relevance_weights(standardised, success))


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
    from sklearn.linear_model import LogisticRegression  # here: a cached fit never loads scikit-learn (1 s of imports)

    fit = LogisticRegression(C=1.0, max_iter=2000).fit(_quadratic(standardised), success)
    coef = np.abs(fit.coef_[0]).reshape(2, -1).sum(axis=0)
    return coef / coef.max() if coef.max() > 0 else np.ones_like(coef)


COMPETENCE_METRICS = ("relevance", "standardised")


class RecordedStarts:
    """An option's recorded (embedded start, success) pairs, standardised, and how far those starts reach: what
    every per-start success model (:class:`SuccessModel`, :class:`ValueModel`) is fitted on and judged by."""

    def __init__(self, starts: np.ndarray, success: np.ndarray):
        self.standardise = _Standardiser(starts)
        self.success = np.asarray(success).astype(float)
        self.standardised = self.standardise(starts)
        # the recorded starts' reach: 99 % of them have another start this close (unweighted standardised space)
        self.start_tree = cKDTree(self.standardised)
        gaps = self.start_tree.query(self.standardised, k=2, workers=QUERY_WORKERS)[0][:, 1] if len(self.standardised) > 1 else np.zeros(1)
        self.support_radius = float(np.quantile(gaps, 0.99))

    def predict(self, embedded: np.ndarray) -> np.ndarray:
        """P(success | start) at each embedded start, shape (N,)."""
        raise NotImplementedError

    def _resampled(self, embedded: np.ndarray, draws: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """Per draw, how many times each episode counts (draws, episodes) and that draw's :meth:`predict` (draws, N)."""
        raise NotImplementedError

    def predict_resampled(self, embedded: np.ndarray, draws: int, rng: np.random.Generator) -> np.ndarray:
        """(draws, N): :meth:`predict` of ``draws`` models fitted on the episodes resampled with replacement.

        A Poisson bootstrap: in each draw episode i counts c_i ~ Poisson(1) times. Outside the recorded starts
        (:meth:`covers`) a draw predicts a random mix of its model's prediction and its episodes' overall success:
        nothing there says whether the model's extrapolation or the average applies.
        """
        counts, local = self._resampled(embedded, draws, rng)
        average = counts @ self.success / np.maximum(counts.sum(axis=1), 1)
        mix = rng.random((draws, 1))
        return np.where(self.covers(embedded), local, mix * local + (1 - mix) * average[:, None])

    def covers(self, embedded: np.ndarray, factor: float = 2.0) -> np.ndarray:
        """Whether each start lies among the recorded ones: within ``factor`` times :attr:`support_radius` of one.
        Outside, :meth:`predict` only extrapolates from the recorded starts."""
        distance = self.start_tree.query(self.standardise(embedded), k=1, workers=QUERY_WORKERS)[0]
        return distance <= factor * self.support_radius


class SuccessModel(RecordedStarts):
    """k-NN estimate of P(success | start) from (embedded start, success) pairs.

    ``metric="relevance"`` (default) weights the standardised embedding dimensions by
    :func:`relevance_weights`; ``"standardised"`` weights them equally (the earlier model,
    kept as the ablation).
    """

    def __init__(self, starts: np.ndarray, success: np.ndarray, k: int = 15, metric: str = "relevance"):
        choose("competence metric", metric, COMPETENCE_METRICS)
        super().__init__(starts, success)
        self.weights = (relevance_weights(self.standardised, self.success) if metric == "relevance"
                        else np.ones(self.standardised.shape[1]))
        self.tree = cKDTree(self.standardised * self.weights)
        self.k = min(k, len(self.success))

    def predict(self, embedded: np.ndarray) -> np.ndarray:
        return self.success[self._neighbours(embedded, self.k)].mean(axis=1)

    def _neighbours(self, embedded: np.ndarray, k: int) -> np.ndarray:
        _, idx = self.tree.query(self.standardise(embedded) * self.weights, k=k, workers=QUERY_WORKERS)
        return idx.reshape(len(embedded), -1)

    def _resampled(self, embedded: np.ndarray, draws: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """A draw's k nearest are the nearest recorded starts taken with the draw's multiplicities, found among the
        full model's ``RESAMPLE_NEIGHBOURS * k`` nearest with one tree query for every draw. The relevance weights
        stay the full fit's (refitting them costs a second or more per option and draw)."""
        counts = rng.poisson(1.0, size=(draws, len(self.success)))
        wide = self._neighbours(embedded, min(len(self.success), RESAMPLE_NEIGHBOURS * self.k))
        near = counts[:, wide]  # (draws, N, wide)
        taken = np.clip(self.k - (np.cumsum(near, axis=2) - near), 0, near)
        return counts, (taken * self.success[wide]).sum(axis=2) / np.maximum(taken.sum(axis=2), 1)


def _logit(C: float):
    from sklearn.linear_model import LogisticRegression  # as in fit_relevance_weights

    return LogisticRegression(C=C, solver="newton-cholesky", max_iter=100)


VALUE_DRAWS_SEED = 0  # the value model's resampled fits are cached with the model, so not drawn from the bootstrap's seed
VALUE_CS = (0.01, 0.1, 1.0, 10.0, 100.0, 1000.0)  # the inverse regularisation strengths cross-validation chooses from
VALUE_FOLDS = 5


class ValueModel(RecordedStarts):
    """A learned success probability: a logistic fit of an option's own episodes' success on :func:`_quadratic` of
    their embedded starts (the value-based estimator; STAP multiplies learned Q-values along a plan the same way).

    Fitted on features, not on the policy's SAC critic: the episodes record features only, from which the observation
    cannot be rebuilt (the kinematic target yaw's sign is lost, Kinova3's joint angles are not there), the chain's
    pushed samples are features too, and the critic values a shaped return, not success. Where :class:`SuccessModel`
    averages the nearest recorded starts, this is one smooth surface across sparse regions. Beyond the recorded range
    of each dimension it stays flat (the start is clipped to it): extrapolated, the quadratic went to 0 or 1 where the
    option's probes showed neither (fitted on Kinova3 carry's own-origin episodes, Brier 0.93 on its probes, 0.07
    clipped). Its regularisation is chosen by cross-validated log-loss (:data:`VALUE_CS`): a fixed one biased a
    steep success curve fitted on a few hundred episodes.
    """

    def __init__(self, starts: np.ndarray, success: np.ndarray):
        super().__init__(starts, success)
        self.low, self.high = self.standardised.min(axis=0), self.standardised.max(axis=0)
        self.constant = len(np.unique(self.success)) < 2  # every episode ended the same way: nothing to fit
        if not self.constant:
            fitted = _cached("value", (self.standardised, self.success, VALUE_CS), self._fit_full)
            self.C, self.parameters = fitted[0], fitted[1:]

    def predict(self, embedded: np.ndarray) -> np.ndarray:
        if self.constant:
            return np.full(len(embedded), self.success[0])
        return self._probability(self.parameters[None], embedded)[0]

    def _probability(self, parameters: np.ndarray, embedded: np.ndarray) -> np.ndarray:
        """(fits, N) from (fits, 1 + 2 dims) parameters."""
        inside = np.clip(self.standardise(embedded), self.low, self.high)
        return expit(parameters[:, :1] + parameters[:, 1:] @ _quadratic(inside).T)

    def _resampled(self, embedded: np.ndarray, draws: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        counts = np.random.default_rng(VALUE_DRAWS_SEED).poisson(1.0, size=(draws, len(self.success)))
        if self.constant:
            return counts, np.full((draws, len(embedded)), self.success[0])
        refits = _cached("value-draws", (self.standardised, self.success, [self.C], counts),
                         lambda: np.array([self._fit(self.C, weights) for weights in counts]))
        return counts, self._probability(refits, embedded)

    def _fit_full(self) -> np.ndarray:
        """(C, intercept, coefficients on z, on z^2): C by :data:`VALUE_FOLDS`-fold cross-validated log-loss, or
        scikit-learn's default 1 when the rarer outcome has fewer episodes than folds."""
        success = self.success.astype(int)
        if np.bincount(success).min() < VALUE_FOLDS:
            return np.concatenate([[1.0], self._fit(1.0)])
        from sklearn.model_selection import StratifiedKFold, cross_val_score

        folds = StratifiedKFold(VALUE_FOLDS, shuffle=True, random_state=0)  # the episodes are stored by source
        scores = [cross_val_score(_logit(C), _quadratic(self.standardised), success, cv=folds, scoring="neg_log_loss").mean()
                  for C in VALUE_CS]
        chosen = VALUE_CS[int(np.argmax(scores))]
        return np.concatenate([[chosen], self._fit(chosen)])

    def _fit(self, C: float, weights: np.ndarray | None = None) -> np.ndarray:
        """(intercept, coefficients on z, on z^2) of the logistic fit with episode ``weights``. Newton's method:
        exact in a few steps, where L-BFGS stops early and a refit's difference from the full fit would be partly
        its stopping point."""
        fit = _logit(C).fit(_quadratic(self.standardised), self.success, sample_weight=weights)
        return np.concatenate([fit.intercept_, fit.coef_[0]])


def kept_columns(starts: np.ndarray, ends: np.ndarray, min_correlation: float = 0.9, slack: float = 0.2) -> np.ndarray:
    """Per column, 1.0 where an option's successful episodes end as they started, up to noise (correlation of end
    and start at least ``min_correlation``, least-squares slope within ``slack`` of 1), else 0.0."""
    if len(starts) < 2:
        return np.zeros(starts.shape[1])
    spread, end_spread = starts - starts.mean(axis=0), ends - ends.mean(axis=0)
    variance, end_variance = (spread**2).sum(axis=0), (end_spread**2).sum(axis=0)
    covariance = (spread * end_spread).sum(axis=0)
    varies = (variance > 1e-12 * len(starts)) & (end_variance > 0)
    slope = np.where(varies, covariance / np.maximum(variance, 1e-300), 0.0)
    correlation = np.where(varies, covariance / np.sqrt(np.maximum(variance * end_variance, 1e-300)), 0.0)
    return ((correlation >= min_correlation) & (np.abs(slope - 1.0) <= slack)).astype(float)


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
        self.success_starts = starts[ok]
        self.success_ends = embed(episodes.layout.view(episodes.extras["end_features"][ok]))
        self.kept = kept_columns(self.success_starts, self.success_ends)

    def forward(self, embedded: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Where o_j would end from here (embedded): the end of one of the k nearest recorded successful episodes,
        drawn at random, with the columns the option keeps (:func:`kept_columns`) taken from this start.

        Not just the nearest one: through a chain the nearest-episode map collapses the ends
        onto a handful of recorded episodes (7 distinct Kinova3 carry ends from 965 starts),
        and the next option is then judged on those few.
        """
        k = min(self.k, len(self.success_ends))
        _, idx = self.success_tree.query(self.standardise(embedded), k=k, workers=QUERY_WORKERS)
        idx = idx.reshape(len(embedded), k)
        drawn = idx[np.arange(len(embedded)), rng.integers(k, size=len(embedded))]
        return self.success_ends[drawn] + self.kept * (embedded - self.success_starts[drawn])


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
        estimator: str = DEFAULT_ESTIMATOR,
        threshold: float = DEFAULT_THRESHOLD,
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
        self._fitted: list[tuple[OptionRecord, type, RecordedStarts]] = []

    def competence(self, record: OptionRecord) -> CompetenceModel:
        """The record's competence model, fitted once per record this oracle sees."""
        return self._model(record, CompetenceModel, lambda: CompetenceModel(record, self.embed, metric=self.competence_metric))

    def value(self, record: OptionRecord) -> ValueModel:
        """The record's value model, fitted once per record this oracle sees."""
        episodes = record.episodes
        return self._model(record, ValueModel, lambda: ValueModel(self.embed(episodes.view()), episodes.extras["success"]))

    def success_model(self, record: OptionRecord) -> RecordedStarts:
        """What a sequence multiplies along the chain: the value model under the ``value`` estimator, else the
        competence model (the overlap estimators have no per-start model of their own: :data:`PER_START_ESTIMATORS`)."""
        return self.value(record) if self.estimator == "value" else self.competence(record)

    def _model(self, record: OptionRecord, kind: type, fit: Callable[[], RecordedStarts]) -> RecordedStarts:
        for known, known_kind, model in self._fitted:
            if known is record and known_kind is kind:
                return model
        model = fit()
        self._fitted.append((record, kind, model))
        return model

    # --- the overlap estimators ------------------------------------------------------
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
        _, idx = cKDTree(pooled).query(standardise(r), k=k + 1, workers=QUERY_WORKERS)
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
            embedded, competence = self.embed(view), self.competence(downstream)
            covered = float(np.mean(competence.covers(embedded)))
            for name, model in (("competence", competence), ("value", self.value(downstream))):
                p_down = float(np.mean(model.predict(embedded)))
                estimates[name] = Estimate(name, min(1.0, p_down / max(s_down, 1e-9)), p_up * p_down)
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
        """:meth:`chain`, and the weights again under ``model_draws`` resampled success models
        (:meth:`RecordedStarts.predict_resampled`), shape (model_draws, ends)."""
        first = records[0]
        ends = first.successful_ends()
        embedded = self.embed(ends.view()) if len(ends) else np.zeros((0, 0))
        weights = np.ones(len(embedded))
        drawn = np.ones((model_draws, len(embedded)))
        prefix = [first.own_success()]
        draws = np.random.default_rng(FORWARD_DRAWS_SEED)  # part of the estimate, so not the bootstrap's seed
        for position, record in enumerate(records[1:], start=1):
            if len(embedded) == 0:
                prefix.append(0.0)
                continue
            model, competence = self.success_model(record), self.competence(record)
            weights = weights * model.predict(embedded)
            if model_draws:
                drawn = drawn * model.predict_resampled(embedded, model_draws, resample)
            prefix.append(first.own_success() * float(weights.mean()))
            if position < len(records) - 1 and competence.success_tree is not None:
                embedded = competence.forward(embedded, draws)
        return prefix, weights, drawn

    def sequence(self, records: Sequence[OptionRecord]) -> SequencePrediction:
        """Predicted success of running ``records`` in order from the first one's origin set; the interval's draw b
        resamples the first option's outcomes, the pushed samples and (model draw b mod ``model_draws``) the
        episodes of the success models (:meth:`success_model`)."""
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
        return SequencePrediction(tuple(r.name for r in records), prefix[-1], float(low), float(high), pairs, prefix, boot)
