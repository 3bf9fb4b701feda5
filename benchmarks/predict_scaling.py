"""How Oracle.pair and Oracle.sequence scale with the size of the recorded sets.

Builds a synthetic 5-option chain whose origin, result and episodes sets each
hold N samples (ee_pos[3], ee_quat[4], x[1]), then times one cold call (a fresh
Oracle, so competence models are rebuilt) of ``Oracle.pair`` on the first two
options and of ``Oracle.sequence`` on all five, for each N. Prints seconds per
call and the empirical growth exponent log(t2/t1) / log(n2/n1) between
consecutive sizes, and checks it is sub-quadratic (< 1.6).

    .venv/bin/python benchmarks/predict_scaling.py                     # 1000 10000 100000
    .venv/bin/python benchmarks/predict_scaling.py --sizes 1000 5000 --strict
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import time

import numpy as np

from retread.composability.oracle import Oracle
from retread.composability.sets import OptionRecord
from retread.skills.features import FeatureLayout
from retread.skills.option import OptionSpec
from retread.skills.samples import SampleSet

LAYOUT = FeatureLayout.of([("ee_pos", 3), ("ee_quat", 4), ("x", 1)])
CHAIN = 5
LIMIT = 1.6


def embed(view):
    return np.atleast_2d(view.array)


def _sigmoid(z):
    return 1.0 / (1.0 + np.exp(-z))


def _states(rng, n, centre, spread=0.05):
    out = np.empty((n, LAYOUT.size))
    out[:, 0:3] = centre + rng.normal(scale=spread, size=(n, 3))
    half = rng.uniform(-0.2, 0.2, n) / 2  # small rotations about z
    out[:, 3:7] = np.column_stack([np.cos(half), np.zeros(n), np.zeros(n), np.sin(half)])
    out[:, 7] = rng.normal(size=n)
    return out


def _spec(name):
    return OptionSpec(name, (), lambda f: f["x"] > -np.inf, lambda f: f["x"] > 0, lambda f: np.zeros(np.shape(f["x"])), 10)


def _set(kind, name, feats, extras):
    return SampleSet(kind, name, "synthetic", LAYOUT, feats, None, extras, seed=0)


def build_chain(n: int, seed: int = 0) -> list[OptionRecord]:
    """Option i starts around c_i and ends around c_{i+1}; success is a smooth function of the start."""
    rng = np.random.default_rng(seed)
    centres = [np.array([0.1 * i, 0.0, 0.2]) for i in range(CHAIN + 1)]
    records = []
    for i in range(CHAIN):
        name = f"o{i}"
        starts = _states(rng, n, centres[i])
        # episodes: half starts from the origin set, half wider probes around it
        probes = _states(rng, n, centres[i], spread=0.15)
        ep_starts = np.vstack([starts[: n // 2], probes[: n - n // 2]])
        shift = centres[i + 1] - centres[i]
        ends = ep_starts.copy()
        ends[:, 0:3] += shift
        ends[:, 7] = 0.8 * ep_starts[:, 7] + 0.1
        ep_success = rng.random(n) < _sigmoid(2.0 * ep_starts[:, 7] + 1.5)
        result = starts.copy()
        result[:, 0:3] += shift
        result[:, 7] = 0.8 * starts[:, 7] + 0.1
        records.append(OptionRecord(
            name,
            _spec(name),
            _set("origin", name, starts, {}),
            _set("result", name, result, {"success": rng.random(n) < _sigmoid(2.0 * starts[:, 7] + 1.5)}),
            _set("episodes", name, ep_starts, {
                "success": ep_success,
                "end_features": ends,
                "steps": np.full(n, 10, dtype=np.int32),
                "source": np.full(n, 3, dtype=np.int8),
            }),
        ))
    return records


def time_call(fn, budget: float, max_repeats: int) -> float:
    """Median seconds per call over repeats that fit in ``budget`` (at least one)."""
    times = []
    start = time.perf_counter()
    while not times or (len(times) < max_repeats and time.perf_counter() - start < budget):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[1_000, 10_000, 100_000], help="samples per set")
    parser.add_argument("--bootstrap", type=int, default=500, help="Oracle bootstrap resamples (default as in Oracle)")
    parser.add_argument("--budget", type=float, default=2.0, help="seconds of repeats per measurement")
    parser.add_argument("--repeats", type=int, default=5, help="maximum repeats per measurement")
    parser.add_argument("--strict", action="store_true", help="exit 1 if any growth exponent is >= %.1f" % LIMIT)
    args = parser.parse_args(argv)
    sizes = sorted(set(args.sizes))

    rows = []
    for n in sizes:
        t0 = time.perf_counter()
        chain = build_chain(n)
        built = time.perf_counter() - t0
        pair = time_call(lambda: Oracle(embed, bootstrap=args.bootstrap).pair(chain[0], chain[1]), args.budget, args.repeats)
        seq = time_call(lambda: Oracle(embed, bootstrap=args.bootstrap).sequence(chain), args.budget, args.repeats)
        prediction = Oracle(embed, bootstrap=args.bootstrap).sequence(chain)
        rows.append((n, pair, seq))
        print(f"  n={n:>7}: built sets in {built:.2f}s, pair {pair:.4f}s, sequence {seq:.4f}s "
              f"(predicted {prediction.success:.3f} [{prediction.low:.3f}, {prediction.high:.3f}])", flush=True)

    print()
    print(f"{'samples/set':>12} {'pair s/call':>12} {'exp':>6} {'sequence s/call':>16} {'exp':>6}")
    worst = -math.inf
    for i, (n, pair, seq) in enumerate(rows):
        if i == 0:
            print(f"{n:>12} {pair:>12.4f} {'':>6} {seq:>16.4f} {'':>6}")
            continue
        n0, pair0, seq0 = rows[i - 1]
        e_pair = math.log(pair / pair0) / math.log(n / n0)
        e_seq = math.log(seq / seq0) / math.log(n / n0)
        worst = max(worst, e_pair, e_seq)
        print(f"{n:>12} {pair:>12.4f} {e_pair:>6.2f} {seq:>16.4f} {e_seq:>6.2f}")
    print()
    if len(rows) < 2:
        print("one size only: no growth exponent")
        return 0
    if worst < LIMIT:
        print(f"OK: sub-quadratic, largest growth exponent {worst:.2f} < {LIMIT}")
        return 0
    print(f"WARNING: growth exponent {worst:.2f} >= {LIMIT}: prediction is not sub-quadratic in the set size",
          file=sys.stderr)
    return 1 if args.strict else 0


if __name__ == "__main__":
    sys.exit(main())
