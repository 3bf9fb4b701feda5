"""Is the oracle's end model right where a chain really goes? Each option of a real chain judged from the states it
really started in, and from the states the end model of the option before said it would start in.

    .venv/bin/python benchmarks/end_model.py --chain lift-carry-place --episodes 400 --seed 13100000 \
        --json docs/figures/kinova3-end-model.json

The chain runs from its first option's own origin (the zoo's independent options, as the calibration's
``independent`` variant). For every later option it reports the measured success of the runs that reached it, the
a-priori competence's mean over the starts it really had (is the competence model right?), and over the starts the
end model (:meth:`~retread.composability.oracle.CompetenceModel.forward`) of the option before predicts from that
option's real starts (is the end model right?), beside the oracle's own prediction of the whole prefix. Kinova3 or
any domain; no a-priori prediction reads these runs.
"""

from __future__ import annotations

import argparse
import shlex
import sys
import time
from pathlib import Path

import numpy as np

from retread.adaptation.library import Library
from retread.composability.oracle import FORWARD_DRAWS_SEED
from retread.domains.chain import measure_chain
from retread.skills.io import write_json_atomic
from retread.stats import rate_with_interval


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--domain", default="kinova3")
    parser.add_argument("--chain", default="lift-carry-place", help="options joined by '-'")
    parser.add_argument("--episodes", type=int, default=400)
    parser.add_argument("--seed", type=int, default=13_100_000)
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()

    library = Library.of(args.domain)
    names = args.chain.split("-")
    started = time.perf_counter()
    outcomes = measure_chain(library.domain, [(name, library.option(name).policy) for name in names], args.episodes, args.seed)
    oracle = library.oracle(estimator="competence")
    records = [library.record(name) for name in names]
    prefix, _ = oracle.chain(records)  # the prefix alone: no bootstrap
    embed, layout = library.domain.oracle_embedding, library.domain.layout
    draws = np.random.default_rng(FORWARD_DRAWS_SEED)
    rows = []
    for position in range(1, len(names)):
        reached = [o for o in outcomes if len(o.steps) > position]
        starts = embed(layout.view(np.array([o.steps[position].start_features for o in reached])))
        before = embed(layout.view(np.array([o.steps[position - 1].start_features for o in reached])))
        competence, upstream = oracle.competence(records[position]), oracle.competence(records[position - 1])
        rows.append({
            "option": names[position],
            "measured": rate_with_interval([o.steps[position].success for o in reached]),
            "from_real_starts": float(competence.predict(starts).mean()),
            "from_end_model": float(competence.predict(upstream.forward(before, draws)).mean()),
            "prefix_measured": rate_with_interval([o.completed > position for o in outcomes]),
            "prefix_predicted": float(prefix[position]),
        })
    result = {"domain": args.domain, "chain": args.chain, "episodes": args.episodes, "seed": args.seed, "rows": rows,
              "seconds": time.perf_counter() - started,
              "command": shlex.join(["python", "benchmarks/end_model.py", *sys.argv[1:]])}
    for row in rows:
        m, p = row["measured"], row["prefix_measured"]
        print(f"{row['option']:<8} measured {m['rate']:6.1%} [{m['low']:.1%}, {m['high']:.1%}] n={m['n']}  competence on its "
              f"real starts {row['from_real_starts']:6.1%}, on the end model's {row['from_end_model']:6.1%}  | prefix "
              f"measured {p['rate']:6.1%}, predicted {row['prefix_predicted']:6.1%}")
    if args.json:
        write_json_atomic(args.json, result)


if __name__ == "__main__":
    main()
