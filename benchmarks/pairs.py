"""Predicted (a priori) vs measured success of every adjacent pair of a task's plan, independent options.

    .venv/bin/python benchmarks/pairs.py --domain kinova3 --episodes 300

For each pair: how much of R_i lies in INIT_j (connected), in O_j (the paper's coverage), the competence
prediction the oracle acts on, and the pair success measured by running the two options from the
upstream's own origin sampler (the same ``measure_pair`` as ``tests/test_pipeline.py``), with its 95 %
interval. Then the whole-sequence prediction. ``--json PATH`` writes the measurements with the command
(the predictions' artifact is ``retread predict TASK --domain D --json``: one artifact per command).
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
import time

from retread.adaptation.adapters import measure_pair
from retread.adaptation.library import Library
from retread.planning.predict import predict


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="pick_place")
    parser.add_argument("--domain", default=None, help="default: the task's (open_door: kinova3-door, else kinova3)")
    parser.add_argument("--episodes", type=int, default=300)
    parser.add_argument("--seed", type=int, default=5)
    parser.add_argument("--json", default=None, help="also write the rows to this file")
    args = parser.parse_args()

    prediction = predict(args.task, args.domain, seed=args.seed)
    library = Library.of(prediction.domain)
    rows = []
    print(f"{'pair':<16} {'connected':>9} {'coverage':>9} {'predicted':>9}   measured (n={args.episodes})")
    for pair in prediction.pairs:
        start = time.perf_counter()
        measured = measure_pair(library, (pair.upstream, None), (pair.downstream, None), args.episodes, seed=args.seed)
        row = {"pair": f"{pair.upstream}-{pair.downstream}", "measured": measured, "seconds": time.perf_counter() - start}
        rows.append(row)
        print(f"{pair.upstream + ' → ' + pair.downstream:<16} {pair.estimates['connected'].overlap:9.0%} "
              f"{pair.estimates['coverage'].overlap:9.0%} {pair.predicted_success:9.1%}   "
              f"{measured['rate']:.1%} [{measured['low']:.1%}, {measured['high']:.1%}]"
              f"  ({pair.verdict}, {row['seconds']:.0f} s)", flush=True)
    sequence = prediction.sequence
    print(f"whole sequence predicted {sequence.success:.1%} [{sequence.low:.1%}, {sequence.high:.1%}]")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"command": shlex.join(["python", "benchmarks/pairs.py", *sys.argv[1:]]), "domain": prediction.domain,
                       "task": args.task, "episodes": args.episodes, "seed": args.seed, "pairs": rows}, f, indent=2)


if __name__ == "__main__":
    main()
