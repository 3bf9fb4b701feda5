"""Composability oracle (retread.composability.oracle / distance) on synthetic sets with known answers.

Every set here is built directly as a SampleSet in a small layout
(ee_pos[3], ee_quat[4], x[1]); nothing is simulated.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from retread.composability.distance import PoseIndex, pose_distance, rho
from retread.composability.oracle import (
    ESTIMATORS,
    PER_START_ESTIMATORS,
    CompetenceModel,
    Oracle,
    PairPrediction,
    ValueModel,
    kept_columns,
)
from retread.composability.sets import OptionRecord
from retread.errors import RetreadError
from retread.skills.features import FeatureLayout
from retread.skills.option import OptionSpec
from retread.skills.samples import SampleSet

LAYOUT = FeatureLayout.of([("ee_pos", 3), ("ee_quat", 4), ("x", 1)])
IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])
Z180 = np.array([0.0, 0.0, 0.0, 1.0])  # 180 degrees about z, (w, x, y, z)


def embed(view):
    return np.atleast_2d(view.array)


def sigmoid(z):
    return 1.0 / (1.0 + np.exp(-z))


def features(n, pos=None, quat=None, x=None):
    """(n, 8) feature rows; missing parts are zeros / identity rotation."""
    out = np.zeros((n, LAYOUT.size))
    out[:, LAYOUT.slice("ee_pos")] = 0.0 if pos is None else pos
    out[:, LAYOUT.slice("ee_quat")] = IDENTITY if quat is None else quat
    out[:, LAYOUT.slice("x")] = 0.0 if x is None else np.reshape(x, (n, 1))
    return out


def z_quats(angles):
    """Unit quaternions (w, x, y, z) for rotations by ``angles`` about z."""
    angles = np.asarray(angles, dtype=float)
    return np.stack([np.cos(angles / 2), 0 * angles, 0 * angles, np.sin(angles / 2)], axis=-1)


def random_quats(rng, n):
    q = rng.normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def make_spec(name, init=None):
    return OptionSpec(
        name,
        (),
        init if init is not None else (lambda f: np.ones(np.shape(f["x"]), dtype=bool)),
        lambda f: f["x"] > 0,
        lambda f: np.zeros(np.shape(f["x"])),
        horizon=10,
    )


def make_set(kind, feats, extras=None, name="opt"):
    return SampleSet(kind, name, "synthetic", LAYOUT, feats, None, dict(extras or {}), seed=0)


def episodes_set(starts, success, ends=None, name="opt"):
    n = len(starts)
    return make_set(
        "episodes",
        starts,
        {
            "success": np.asarray(success, dtype=bool),
            "end_features": starts.copy() if ends is None else ends,
            "steps": np.full(n, 10, dtype=np.int32),
            "source": np.full(n, 3, dtype=np.int8),
        },
        name,
    )


def make_record(name, *, origin, result, result_success, ep_starts=None, ep_success=None, ep_ends=None, init=None):
    """An OptionRecord; episodes default to "starts in the origin set, always succeeds, ends where it starts"."""
    if ep_starts is None:
        ep_starts = origin
    if ep_success is None:
        ep_success = np.ones(len(ep_starts), dtype=bool)
    return OptionRecord(
        name,
        make_spec(name, init),
        make_set("origin", origin, name=name),
        make_set("result", result, {"success": np.asarray(result_success, dtype=bool)}, name=name),
        episodes_set(ep_starts, ep_success, ep_ends, name=name),
    )


def cube(rng, n, offset=0.0, quat_spread=0.3):
    """Positions uniform in [0,1]^3 (+offset), small random rotations about z."""
    return features(n, pos=rng.random((n, 3)) + offset, quat=z_quats(rng.uniform(-quat_spread, quat_spread, n)))


def view(feats):
    return LAYOUT.view(feats)


# --- rho and the pose distance ---------------------------------------------------------------


def test_rho_equal_and_antipodal_quaternions_are_zero():
    rng = np.random.default_rng(0)
    q = random_quats(rng, 50)
    assert np.allclose(rho(q, q), 0.0, atol=1e-12)
    assert np.allclose(rho(q, -q), 0.0, atol=1e-12)
    assert rho(IDENTITY, IDENTITY) == pytest.approx(0.0)
    assert rho(IDENTITY, -IDENTITY) == pytest.approx(0.0)


@pytest.mark.parametrize("w", [1.0, 0.5, 2.5, 10.0])
def test_rho_is_w_for_rotations_180_degrees_apart(w):
    assert rho(IDENTITY, Z180, w) == pytest.approx(w)
    assert rho(IDENTITY, -Z180, w) == pytest.approx(w)
    # any rotation vs itself followed by 180 degrees about any axis through it
    rng = np.random.default_rng(1)
    angles = rng.uniform(-np.pi, np.pi, 20)
    assert np.allclose(rho(z_quats(angles), z_quats(angles + np.pi), w), w)


def test_rho_default_weight_is_one_and_scales_linearly():
    assert rho(IDENTITY, Z180) == pytest.approx(1.0)
    q90 = z_quats(np.pi / 2)
    assert rho(IDENTITY, q90) == pytest.approx(1 - np.cos(np.pi / 4))
    rng = np.random.default_rng(2)
    a, b = random_quats(rng, 30), random_quats(rng, 30)
    base = rho(a, b)
    assert np.all((base >= 0) & (base <= 1 + 1e-12))
    for w in (0.0, 0.3, 7.0):
        assert np.allclose(rho(a, b, w), w * base)


def test_pose_distance_is_position_norm_plus_rho():
    p1, p2 = np.array([0.0, 0.0, 0.0]), np.array([3.0, 4.0, 0.0])
    assert pose_distance(p1, IDENTITY, p2, IDENTITY) == pytest.approx(5.0)
    assert pose_distance(p1, IDENTITY, p2, Z180) == pytest.approx(6.0)
    assert pose_distance(p1, IDENTITY, p2, Z180, w=2.0) == pytest.approx(7.0)
    assert pose_distance(p1, IDENTITY, p1, -IDENTITY) == pytest.approx(0.0)


# --- PoseIndex.knn is exact --------------------------------------------------------------------


class _SpyIndex(PoseIndex):
    """Counts the rows the position candidates could not settle (compared with every sample instead)."""

    exhaustive_rows = 0

    def exhaustive(self, positions, quats, k, chunk=7):  # a small chunk: several chunks are stitched together
        self.exhaustive_rows += len(positions)
        return super().exhaustive(positions, quats, k, chunk)


def brute_knn(pos, quat, qpos, qquat, k, w):
    d = np.linalg.norm(qpos[:, None, :] - pos[None, :, :], axis=-1) + w * (1 - np.abs(qquat @ quat.T))
    idx = np.argsort(d, axis=1, kind="stable")[:, :k]
    return np.take_along_axis(d, idx, axis=1), idx


@pytest.fixture(scope="module")
def knn_data():
    rng = np.random.default_rng(42)
    return rng.random((2000, 3)), random_quats(rng, 2000), rng.random((300, 3)), random_quats(rng, 300)


@pytest.mark.parametrize("w", [0.0, 1.0, 10.0, 1000.0])
@pytest.mark.parametrize("k", [1, 5, 17, 50])
def test_knn_matches_brute_force(knn_data, k, w):
    pos, quat, qpos, qquat = knn_data
    index = spy = _SpyIndex(pos, quat, w)
    dist, idx = index.knn(qpos, qquat, k)
    want_d, want_i = brute_knn(pos, quat, qpos, qquat, k, w)
    assert dist.shape == idx.shape == (300, k)
    np.testing.assert_allclose(dist, want_d, rtol=0, atol=1e-9)
    assert np.mean(idx == want_i) == 1.0  # continuous random data: no ties
    # the returned distances are the pose distances of the returned indices
    np.testing.assert_allclose(dist, pose_distance(pos[idx], quat[idx], qpos[:, None], qquat[:, None], w), atol=1e-9)
    if w >= 1000.0:
        assert spy.exhaustive_rows > 0, "large rotation weight should defeat the candidate check"
    if w == 0.0:
        assert spy.exhaustive_rows == 0


def test_knn_ignores_quaternion_sign_and_caps_k(knn_data):
    pos, quat, qpos, qquat = knn_data
    index = PoseIndex(pos, quat, 1.0)
    d1, i1 = index.knn(qpos, qquat, 7)
    d2, i2 = index.knn(qpos, -qquat, 7)
    np.testing.assert_allclose(d1, d2, atol=1e-12)
    np.testing.assert_array_equal(i1, i2)

    small = PoseIndex(pos[:10], quat[:10], 3.0)
    d, i = small.knn(qpos[:5], qquat[:5], 25)  # k > n: all n, sorted
    assert d.shape == (5, 10) and np.all(np.diff(d, axis=1) >= 0)
    want_d, want_i = brute_knn(pos[:10], quat[:10], qpos[:5], qquat[:5], 10, 3.0)
    np.testing.assert_allclose(d, want_d, atol=1e-9)
    np.testing.assert_array_equal(i, want_i)

    one_d, one_i = index.knn(qpos[0], qquat[0], 3)  # a single query vector
    assert one_d.shape == one_i.shape == (1, 3)


# --- coverage ------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def oracle():
    return Oracle(embed)


def test_coverage_identical_sets_is_one(oracle):
    rng = np.random.default_rng(3)
    o = cube(rng, 1500)
    assert oracle.coverage(view(o), view(o)) == pytest.approx(1.0)


def test_coverage_same_distribution_is_near_one(oracle):
    rng = np.random.default_rng(4)
    assert oracle.coverage(view(cube(rng, 1500)), view(cube(rng, 1500))) >= 0.9


def test_coverage_disjoint_is_zero(oracle):
    rng = np.random.default_rng(5)
    o, r = cube(rng, 1500), cube(rng, 1500, offset=5.0)
    assert oracle.coverage(view(r), view(o)) == pytest.approx(0.0, abs=0.01)


def test_coverage_counts_orientation(oracle):
    """Same positions, rotated 180 degrees: far apart under the pose distance."""
    rng = np.random.default_rng(6)
    o = cube(rng, 1500)
    r = o.copy()
    r[:, LAYOUT.slice("ee_quat")] = z_quats(rng.uniform(-0.3, 0.3, 1500) + np.pi)
    assert oracle.coverage(view(r), view(o)) == pytest.approx(0.0, abs=0.01)
    assert Oracle(embed, rotation_weight=0.0).coverage(view(r), view(o)) == pytest.approx(1.0)


def test_coverage_half_overlap_is_half(oracle):
    rng = np.random.default_rng(7)
    o = cube(rng, 2000)
    r = np.vstack([cube(rng, 1000), cube(rng, 1000, offset=5.0)])
    assert oracle.coverage(view(r), view(o)) == pytest.approx(0.5, abs=0.1)


# --- classifier (overlap coefficient) ------------------------------------------------------------


def box(rng, n, low, high):
    return features(n, pos=np.column_stack([rng.uniform(low, high, n), np.zeros(n), np.zeros(n)]))


def test_classifier_half_overlapping_boxes(oracle):
    rng = np.random.default_rng(9)
    r, o = box(rng, 2000, 0.0, 1.0), box(rng, 2000, 0.5, 1.5)
    assert oracle.classifier(view(r), view(o)) == pytest.approx(0.5, abs=0.1)


def test_classifier_identical_distributions(oracle):
    rng = np.random.default_rng(10)
    r, o = box(rng, 2000, 0.0, 1.0), box(rng, 2000, 0.0, 1.0)
    assert oracle.classifier(view(r), view(o)) >= 0.85
    # unequal set sizes are corrected for (E[min(1, ratio)] is ~0.85 here too: min() of a noisy ratio is biased low)
    assert oracle.classifier(view(r), view(box(rng, 500, 0.0, 1.0))) >= 0.8


def test_classifier_disjoint_is_near_zero(oracle):
    rng = np.random.default_rng(11)
    r, o = box(rng, 2000, 0.0, 1.0), box(rng, 2000, 3.0, 4.0)
    assert oracle.classifier(view(r), view(o)) < 0.05


# --- competence -----------------------------------------------------------------------------------


def x_states(x):
    return features(len(x), x=x)


def competence_record(rng, n, success_fn, low=-3.0, high=3.0, stochastic=True):
    starts = x_states(rng.uniform(low, high, n))
    p = success_fn(starts[:, -1])
    success = rng.random(n) < p if stochastic else p.astype(bool)
    return make_record("down", origin=starts, result=starts, result_success=success, ep_starts=starts, ep_success=success)


def test_competence_recovers_a_step_function():
    rng = np.random.default_rng(12)
    record = competence_record(rng, 4000, lambda x: (x > 0).astype(float), stochastic=False)
    grid = np.linspace(-1.5, 1.5, 61)
    got = CompetenceModel(record, embed).predict(embed(view(x_states(grid))))
    assert np.mean(np.abs(got - (grid > 0))) < 0.05


def test_competence_recovers_a_sigmoid():
    rng = np.random.default_rng(13)
    record = competence_record(rng, 8000, lambda x: sigmoid(2 * x))
    grid = np.linspace(-2.0, 2.0, 81)
    got = CompetenceModel(record, embed).predict(embed(view(x_states(grid))))
    assert np.all((got >= 0) & (got <= 1))
    assert np.mean(np.abs(got - sigmoid(2 * grid))) < 0.1


def test_competence_metric_weights_the_dimensions_that_predict_success():
    """Success depends on x only; three broad nuisance dimensions blur an unweighted k-NN, not the relevance metric."""
    rng = np.random.default_rng(21)
    n = 3000
    starts = features(n, pos=rng.uniform(-3, 3, (n, 3)), x=rng.uniform(-3, 3, n))
    success = starts[:, -1] > 0
    record = make_record("down", origin=starts, result=starts, result_success=success, ep_starts=starts, ep_success=success)
    grid = np.linspace(-1.5, 1.5, 61)
    queries = embed(view(features(len(grid), pos=rng.uniform(-3, 3, (len(grid), 3)), x=grid)))
    error = {metric: np.mean(np.abs(CompetenceModel(record, embed, metric=metric).predict(queries) - (grid > 0)))
             for metric in ("relevance", "standardised")}
    assert error["relevance"] < 0.05 < error["standardised"]
    with pytest.raises(RetreadError, match="did you mean 'relevance'"):
        CompetenceModel(record, embed, metric="relevanse")


def test_competence_metric_counts_a_dimension_that_matters_both_ways():
    """Success when |x| < 1 (an offset either side of a target): x still dominates the metric."""
    rng = np.random.default_rng(22)
    n = 3000
    starts = features(n, pos=rng.uniform(-3, 3, (n, 3)), x=rng.uniform(-3, 3, n))
    success = np.abs(starts[:, -1]) < 1
    record = make_record("down", origin=starts, result=starts, result_success=success, ep_starts=starts, ep_success=success)
    weights = CompetenceModel(record, embed).weights
    assert weights[-1] == 1.0 and np.all(weights[:3] < 0.3)


@pytest.mark.parametrize("estimator", PER_START_ESTIMATORS)
def test_pair_competence_is_p_up_times_mean_true_success(estimator):
    rng = np.random.default_rng(14)
    down = competence_record(rng, 8000, lambda x: sigmoid(2 * x))
    n = 3000
    ends = x_states(np.clip(rng.normal(0.3, 0.8, n), -2.5, 2.5))
    up_success = rng.random(n) < 0.7
    up = make_record("up", origin=x_states(rng.uniform(-1, 1, n)), result=ends, result_success=up_success)
    pred = Oracle(embed, estimator=estimator).pair(up, down)
    p_up = up_success.mean()
    truth = p_up * sigmoid(2 * ends[up_success, -1]).mean()
    assert pred.used == estimator
    assert pred.samples == int(up_success.sum())
    assert set(pred.estimates) == set(ESTIMATORS)
    assert pred.predicted_success == pytest.approx(truth, abs=0.05)
    est = pred.estimates[estimator]
    assert est.overlap == pytest.approx(min(1.0, est.predicted_success / p_up / down.own_success()))
    assert 0.0 <= pred.overlap <= 1.0


# --- the value model ------------------------------------------------------------------------------


@pytest.mark.parametrize("logit", [lambda x: 2 * x - 0.5, lambda x: 3 - 2 * x**2], ids=["sigmoid", "band"])
def test_value_recovers_a_known_success_probability(logit):
    """Success drawn with P = sigmoid(logit(x)), x the start's last column, beside three nuisance dimensions: the
    value model fitted on those episodes recovers P, a threshold (sigmoid) and an offset either side (band) alike."""
    rng = np.random.default_rng(24)
    n = 4000
    starts = features(n, pos=rng.uniform(-3, 3, (n, 3)), x=rng.uniform(-3, 3, n))
    success = rng.random(n) < sigmoid(logit(starts[:, -1]))
    record = make_record("down", origin=starts, result=starts, result_success=success, ep_starts=starts, ep_success=success)
    grid = np.linspace(-2.5, 2.5, 51)
    queries = embed(view(features(len(grid), pos=rng.uniform(-3, 3, (len(grid), 3)), x=grid)))
    got = Oracle(embed).value(record).predict(queries)
    error = np.abs(got - sigmoid(logit(grid)))
    assert np.mean(error) < 0.03 and np.max(error) < 0.1, error


def test_value_of_an_option_that_always_succeeds_is_one():
    rng = np.random.default_rng(25)
    record = competence_record(rng, 200, lambda x: np.ones_like(x))
    model = Oracle(embed).value(record)
    queries = embed(view(x_states(np.array([0.0, 50.0]))))
    assert np.all(model.predict(queries) == 1.0) and np.all(model.predict_resampled(queries, 5, rng) == 1.0)


def test_value_model_is_cached_on_disk(tmp_path, monkeypatch):
    """The fits (the full one and every resampled one) are kept under RETREAD_CACHE_DIR by a hash of the episodes:
    a second process refits nothing and predicts the same; a broken cache file is fitted again."""
    import sklearn.linear_model

    monkeypatch.setenv("RETREAD_CACHE_DIR", str(tmp_path))
    rng = np.random.default_rng(26)
    record = competence_record(rng, 1000, lambda x: sigmoid(2 * x))
    queries = embed(view(x_states(np.linspace(-2, 2, 9))))
    first = ValueModel(embed(record.episodes.view()), record.episodes.extras["success"])
    predicted, resampled = first.predict(queries), first.predict_resampled(queries, 20, np.random.default_rng(0))
    files = sorted(tmp_path.glob("value*/*.npy"))
    assert [f.parent.name for f in files] == ["value", "value-draws"]  # the full fit, the 20 resampled ones

    def refuse(*args, **kwargs):
        raise AssertionError("refitted although cached")

    with monkeypatch.context() as patched:
        patched.setattr(sklearn.linear_model.LogisticRegression, "fit", refuse)
        again = ValueModel(embed(record.episodes.view()), record.episodes.extras["success"])
        assert np.array_equal(again.predict(queries), predicted)
        assert np.array_equal(again.predict_resampled(queries, 20, np.random.default_rng(0)), resampled)
    files[0].write_bytes(b"broken")
    assert np.array_equal(ValueModel(embed(record.episodes.view()), record.episodes.extras["success"]).predict(queries),
                          predicted)


@pytest.mark.parametrize("estimator", ESTIMATORS)
def test_every_estimator_predicts_a_pair_and_a_sequence(chain, estimator):
    oracle = Oracle(embed, estimator=estimator, bootstrap=50)
    pair = oracle.pair(chain[0], chain[1])
    assert isinstance(pair, PairPrediction) and pair.used == estimator and set(pair.estimates) == set(ESTIMATORS)
    assert 0.0 <= pair.predicted_success <= 1.0
    sequence = oracle.sequence(chain)
    assert 0.0 <= sequence.low <= sequence.success <= sequence.high <= 1.0
    assert all(p.used == estimator for p in sequence.pairs)


# --- connected is not composable ----------------------------------------------------------------


def test_connected_without_overlap():
    rng = np.random.default_rng(15)
    n = 1000
    r = cube(rng, n)
    r[:, -1] = rng.random(n)  # x in [0, 1]
    up = make_record("up", origin=cube(rng, n), result=r, result_success=np.ones(n, bool))
    far = cube(rng, n, offset=5.0)
    down = make_record("down", origin=far, result=far, result_success=np.ones(n, bool), init=lambda f: f["x"] > -10.0)
    oracle = Oracle(embed, estimator="coverage")
    pred = oracle.pair(up, down)
    assert pred.estimates["connected"].overlap == 1.0
    assert pred.estimates["connected"].predicted_success == pytest.approx(1.0)
    assert pred.estimates["coverage"].overlap == pytest.approx(0.0, abs=0.01)
    assert pred.estimates["classifier"].overlap < 0.05
    assert pred.verdict == "not composable"
    assert oracle.connected(view(r), down) == 1.0
    partial = make_record("partial", origin=far, result=far, result_success=np.ones(n, bool), init=lambda f: f["x"] > 0.5)
    assert oracle.connected(view(r), partial) == pytest.approx(np.mean(r[:, -1] > 0.5))


# --- verdicts ----------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def verdict_records():
    rng = np.random.default_rng(16)
    n = 1000
    o = cube(rng, n)
    # episodes: the origin starts (all succeed) plus probes around them that fail outside the unit cube,
    # without which k-NN competence would extrapolate success to states it never saw
    probes = features(3000, pos=rng.uniform(-1.0, 7.0, (3000, 3)), quat=z_quats(rng.uniform(-0.3, 0.3, 3000)))
    inside = np.all((probes[:, :3] >= 0) & (probes[:, :3] <= 1), axis=1)
    down = make_record("down", origin=o, result=o, result_success=np.ones(n, bool),
                       ep_starts=np.vstack([o, probes]), ep_success=np.concatenate([np.ones(n, bool), inside]))
    same = make_record("same", origin=o, result=cube(rng, n), result_success=np.ones(n, bool))
    far = make_record("far", origin=o, result=cube(rng, n, offset=5.0), result_success=np.ones(n, bool))
    half = make_record("half", origin=o, result=np.vstack([cube(rng, n // 2), cube(rng, n // 2, offset=5.0)]),
                       result_success=np.ones(n, bool))
    few_success = np.zeros(n, bool)
    few_success[:20] = True
    few = make_record("few", origin=o, result=cube(rng, n), result_success=few_success)
    return {"down": down, "same": same, "far": far, "half": half, "few": few}


@pytest.mark.parametrize("estimator", ESTIMATORS)
def test_verdict_composable_and_not(verdict_records, estimator):
    r = verdict_records
    oracle = Oracle(embed, estimator=estimator)
    good = oracle.pair(r["same"], r["down"])
    assert good.verdict == "composable" and good.used == estimator
    assert (good.upstream, good.downstream) == ("same", "down")
    bad = oracle.pair(r["far"], r["down"])
    if estimator == "connected":  # INIT holds everywhere: connected cannot tell
        assert bad.verdict == "composable"
    else:
        assert bad.verdict == "not composable"
    d = bad.to_dict()
    assert d["estimator"] == estimator and d["verdict"] == bad.verdict and set(d["estimates"]) == set(ESTIMATORS)


def test_verdict_unknown_with_few_successful_ends(verdict_records):
    r = verdict_records
    pred = Oracle(embed, estimator="coverage").pair(r["few"], r["down"])
    assert pred.samples == 20 and pred.verdict == "unknown"
    assert pred.overlap >= 0.8  # the estimate is there, there is just too little of it
    assert Oracle(embed, estimator="coverage", min_samples=20).pair(r["few"], r["down"]).verdict == "composable"


def test_verdict_unknown_with_no_successful_ends(verdict_records):
    r = verdict_records
    rec = r["few"]
    none = OptionRecord("none", rec.spec, rec.origin, make_set("result", rec.result.features, {"success": np.zeros(len(rec.result), bool)}), rec.episodes)
    pred = Oracle(embed).pair(none, r["down"])
    assert pred.samples == 0 and pred.verdict == "unknown" and pred.predicted_success == 0.0


def test_threshold_is_configurable(verdict_records):
    r = verdict_records
    half = Oracle(embed, estimator="coverage").pair(r["half"], r["down"])
    assert half.overlap == pytest.approx(0.5, abs=0.1)
    assert half.verdict == "not composable"
    assert Oracle(embed, estimator="coverage", threshold=0.3).pair(r["half"], r["down"]).verdict == "composable"
    assert Oracle(embed, estimator="coverage", threshold=0.7).pair(r["half"], r["down"]).verdict == "not composable"


def test_unknown_estimator_suggests_the_closest():
    with pytest.raises(RetreadError, match=r"did you mean 'coverage'\?"):
        Oracle(embed, estimator="coverag")
    with pytest.raises(RetreadError, match="competence"):
        Oracle(embed, estimator="competance")
    with pytest.raises(RetreadError, match="choose from"):
        Oracle(embed, estimator="zzz")


# --- sequences ---------------------------------------------------------------------------------------

P_A = 0.8


def s_b(x):
    return sigmoid(2 * x + 1)


def f_b(x):
    return 0.6 * x + 0.8


def s_c(x):
    return sigmoid(3 * (x - 0.5))


def f_c(x):
    return x - 1.0


def chain_records(seed=17, n=3000):
    """A -> B -> C in x only: A ends at N(0,1) w.p. P_A; B, C succeed w.p. s_b, s_c and end at f_b, f_c."""
    rng = np.random.default_rng(seed)
    a_ends = x_states(rng.normal(0.0, 1.0, n))
    a = make_record("A", origin=x_states(rng.uniform(-1, 1, n)), result=a_ends, result_success=rng.random(n) < P_A)

    def option(name, s, f, low, high, m=6000):
        starts = x_states(rng.uniform(low, high, m))
        success = rng.random(m) < s(starts[:, -1])
        ends = x_states(f(starts[:, -1]))
        result_ends = x_states(f(rng.uniform(low, high, n)))
        return make_record(name, origin=starts, result=result_ends, result_success=rng.random(n) < s(result_ends[:, -1]),
                           ep_starts=starts, ep_success=success, ep_ends=ends)

    return [a, option("B", s_b, f_b, -4.5, 4.5), option("C", s_c, f_c, -3.0, 4.5)]


def analytic_chain(m=2_000_000, seed=99):
    x = np.random.default_rng(seed).normal(0.0, 1.0, m)
    return P_A * s_b(x).mean(), P_A * np.mean(s_b(x) * s_c(f_b(x)))


@pytest.fixture(scope="module")
def chain():
    return chain_records()


@pytest.mark.parametrize("estimator", PER_START_ESTIMATORS)
def test_sequence_interval_contains_analytic_product(chain, estimator):
    after_b, truth = analytic_chain()
    pred = Oracle(embed, bootstrap=400, estimator=estimator).sequence(chain)
    assert pred.options == ("A", "B", "C")
    assert pred.low <= pred.success <= pred.high
    assert pred.low <= truth <= pred.high, (pred.low, truth, pred.high)
    assert pred.success == pytest.approx(truth, abs=0.03)
    assert pred.prefix_success[0] == pytest.approx(chain[0].own_success())
    assert pred.prefix_success[1] == pytest.approx(after_b, abs=0.03)
    assert pred.prefix_success[-1] == pred.success
    assert [(p.upstream, p.downstream) for p in pred.pairs] == [("A", "B"), ("B", "C")]
    d = pred.to_dict()
    assert d["interval"] == [pred.low, pred.high] and d["predicted_success"] == pred.success


@pytest.mark.parametrize("estimator", PER_START_ESTIMATORS)
def test_sequence_interval_includes_the_success_models_error(estimator):
    """With 300 episodes per option the success models are noisy. Over six draws of the data the point prediction
    spreads wider than an interval over the pushed samples alone; one that also resamples the models' episodes is
    wider than that spread and contains the analytic truth every time."""
    _, truth = analytic_chain()
    points, widths = [], {0: [], 50: []}
    for seed in range(6):
        records = chain_records(seed=seed, n=1000)
        records[1:] = [replace(r, episodes=r.episodes.subset(np.arange(len(r.episodes.features)) < 300)) for r in records[1:]]
        for draws, width in widths.items():
            pred = Oracle(embed, bootstrap=400, model_draws=draws, estimator=estimator).sequence(records)
            width.append(pred.high - pred.low)
            assert draws == 0 or pred.low <= truth <= pred.high, (seed, pred.low, truth, pred.high)
        points.append(pred.success)
    spread = 2 * 1.96 * np.std(points)
    assert np.mean(widths[0]) < spread < np.mean(widths[50]), (widths, spread)


@pytest.mark.parametrize("estimator", PER_START_ESTIMATORS)
def test_the_interval_for_n_runs_holds_a_measurement_over_n_runs(chain, estimator):
    """A rate measured over 200 runs scatters by its binomial noise as well as by the oracle's error: the interval for
    200 runs holds about 95 % of such measurements of the analytic truth, the rate's own interval (narrower) far
    fewer; with many runs the interval for runs shrinks to the rate's."""
    _, truth = analytic_chain()
    pred = Oracle(embed, bootstrap=400, estimator=estimator).sequence(chain)
    low, high = pred.interval_for_runs(200)
    assert low < pred.low < pred.high < high
    measured = np.random.default_rng(3).binomial(200, truth, size=4000) / 200
    held = np.mean((low <= measured) & (measured <= high))
    assert held >= 0.9 and np.mean((pred.low <= measured) & (measured <= pred.high)) < held - 0.2, held
    wide_low, wide_high = pred.interval_for_runs(10**7)
    assert wide_low == pytest.approx(pred.low, abs=0.005) and wide_high == pytest.approx(pred.high, abs=0.005)
    with pytest.raises(ValueError, match="runs must be at least 1"):
        pred.interval_for_runs(0)


def test_kept_columns_are_the_ones_an_option_ends_as_it_started():
    """Column 0 the option sets (ends at 2 whatever the start), column 1 it leaves as it was (up to noise), column 2
    it halves, column 3 never varies: only column 1 is kept."""
    rng = np.random.default_rng(8)
    starts = np.column_stack([rng.normal(size=500), rng.normal(size=500), rng.normal(size=500), np.ones(500)])
    ends = np.column_stack([np.full(500, 2.0), starts[:, 1] + 0.05 * rng.normal(size=500), starts[:, 2] / 2, np.ones(500)])
    assert kept_columns(starts, ends).tolist() == [0.0, 1.0, 0.0, 0.0]
    assert kept_columns(starts[:1], ends[:1]).tolist() == [0.0] * 4


def test_resampled_competence_outside_the_recorded_starts_spans_the_nearest_cluster_and_the_average():
    rng = np.random.default_rng(23)
    record = competence_record(rng, 2000, lambda x: (x > 0).astype(float), low=-1.0, high=1.0, stochastic=False)
    model = CompetenceModel(record, embed)
    inside, outside = embed(view(x_states(np.array([0.8])))), embed(view(x_states(np.array([40.0]))))
    assert model.covers(inside)[0] and not model.covers(outside)[0]
    assert np.all(model.predict_resampled(inside, 50, rng) == 1.0)  # the same unanimous neighbours in every draw
    far = model.predict_resampled(outside, 50, rng)[:, 0]
    assert model.predict(outside)[0] == 1.0 and far.min() < 0.6 < 0.9 < far.max() <= 1.0


def test_sequence_prefix_success_is_non_increasing(chain):
    pred = Oracle(embed, bootstrap=50).sequence(chain + chain[1:])  # A B C B C
    assert len(pred.prefix_success) == 5
    assert np.all(np.diff(pred.prefix_success) <= 1e-12)
    assert all(0.0 <= p <= 1.0 for p in pred.prefix_success)


def test_sequence_of_one_option(chain):
    pred = Oracle(embed, bootstrap=50).sequence(chain[:1])
    assert pred.success == pytest.approx(chain[0].own_success())
    assert pred.pairs == [] and pred.prefix_success == [pred.success]


def test_sequence_is_deterministic(chain):
    numbers = lambda p: (p.success, p.low, p.high, tuple(p.prefix_success), tuple(q.predicted_success for q in p.pairs))
    first = Oracle(embed, bootstrap=200, seed=5)
    a = numbers(first.sequence(chain))
    assert numbers(first.sequence(chain)) == a  # predict twice
    assert numbers(Oracle(embed, bootstrap=200, seed=5).sequence(chain)) == a  # same seed, fresh oracle
    rebuilt = chain_records()  # same data rebuilt from the same seed
    assert numbers(Oracle(embed, bootstrap=200, seed=5).sequence(rebuilt)) == a
    other = numbers(Oracle(embed, bootstrap=200, seed=6).sequence(chain))
    assert other[0] == a[0] and other[3] == a[3]  # only the bootstrap depends on the seed
    assert (other[1], other[2]) != (a[1], a[2])


def test_pair_is_deterministic(chain):
    o = Oracle(embed)
    a = o.pair(chain[0], chain[1]).to_dict()
    assert o.pair(chain[0], chain[1]).to_dict() == a
    assert Oracle(embed).pair(chain[0], chain[1]).to_dict() == a


# --- the competence cache ----------------------------------------------------------------------------


def test_competence_cache_is_keyed_by_the_record_not_its_id():
    """Records made and dropped one after another, alternately never and always succeeding: each gets its own model.

    CPython reuses a freed object's address, so a cache keyed by ``id()`` that let its records go would hand a new
    record the model of an old one at the same address; the oracle's holds each record it fitted."""
    rng = np.random.default_rng(18)
    n = 100
    up_ends = cube(rng, n)
    up = make_record("up", origin=up_ends, result=up_ends, result_success=np.ones(n, bool))
    o = cube(rng, n)
    parts = make_record("down", origin=o, result=o, result_success=np.ones(n, bool))
    episodes = {flag: episodes_set(o, np.full(n, flag)) for flag in (False, True)}  # never / always succeeds
    oracle = Oracle(embed, min_samples=2)
    for i in range(20):
        succeeds = bool(i % 2)
        down = OptionRecord("down", parts.spec, parts.origin, parts.result, episodes[succeeds])
        assert oracle.pair(up, down).estimates["competence"].predicted_success == (1.0 if succeeds else 0.0), i
        assert oracle.competence(down) is oracle.competence(down)  # fitted once per record
        del down


def test_a_downstream_that_fails_from_its_own_origin_is_never_composable(verdict_records):
    """Overlap is relative to the downstream's own success; an option failing everywhere overlaps perfectly."""
    r = verdict_records
    down = r["down"]
    failing = np.zeros(len(down.result), bool)
    failing[:100] = True  # 10 % from its own origin
    weak = OptionRecord("weak", down.spec, down.origin, make_set("result", down.result.features, {"success": failing}), down.episodes)
    oracle = Oracle(embed, estimator="coverage")
    pred = oracle.pair(r["same"], weak)
    assert pred.overlap >= 0.8 and pred.predicted_success < 0.15
    assert pred.verdict == "not composable"
    assert Oracle(embed, estimator="coverage", min_downstream_success=0.05).pair(r["same"], weak).verdict == "composable"


def test_forward_map_does_not_collapse_onto_one_episode(chain):
    """Starts far from every recorded one all have the same nearest episode; the forward map still spreads them."""
    model = Oracle(embed).competence(chain[1])
    far = embed(LAYOUT.view(x_states(np.full(500, 50.0))))
    ends = model.forward(far, np.random.default_rng(0))
    assert len(np.unique(ends, axis=0)) == min(model.k, len(model.success_ends))
