"""Is the competence model right where the upstream really ends? Predicted vs measured, per metric.

    .venv/bin/python benchmarks/competence.py --domain kinova3 --upstream carry --downstream place \
        --variants none,carry__rm-support-finetune__carry-place --episodes 150

For each upstream entry (``none``: the zoo's own), the downstream option is run from that entry's
recorded successful end states, one episode per draw. Each episode's start and outcome are held-out
data the competence model never saw: the table compares the model's mean prediction over those starts
with the measured success (with its 95 % interval), and how well it ranks them (ROC AUC), for every
competence metric. ``--at-rest`` adds a row per entry from the same end states with every velocity
zeroed (does the downstream fail because the upstream ends moving?). Writes the rows, with the command
and each row's failure reasons, as JSON with ``--json PATH``.
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
from collections import Counter

import numpy as np
from sklearn.metrics import roc_auc_score

from retread.adaptation.library import Library
from retread.composability.oracle import COMPETENCE_METRICS, CompetenceModel
from retread.domains.base import StatePool
from retread.domains.chain import measure_chain
from retread.defaults import DEFAULT_DOMAIN
from retread.stats import rate_with_interval


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--domain", default=DEFAULT_DOMAIN)
    parser.add_argument("--upstream", default="carry")
    parser.add_argument("--downstream", default="place")
    parser.add_argument("--variants", default="none", help="comma-separated upstream entries; none = the zoo's own")
    parser.add_argument("--episodes", type=int, default=150)
    parser.add_argument("--seed", type=int, default=999)
    parser.add_argument("--at-rest", action="store_true", help="also run from the end states with velocities zeroed")
    parser.add_argument("--json", default=None, help="also write the rows to this file")
    args = parser.parse_args()

    library = Library.of(args.domain)
    domain = library.domain
    down = library.record(args.downstream)
    models = {metric: CompetenceModel(down, domain.oracle_embedding, metric=metric) for metric in COMPETENCE_METRICS}
    policy = [(args.downstream, library.option(args.downstream).policy)]
    rows = []
    print(f"{'upstream entry':<44} {'measured':>24}  " + "  ".join(f"{m + ' pred / AUC':>22}" for m in models))
    simulator = domain.make_simulator() if args.at_rest else None
    starts_of = {"as recorded": lambda states: states}
    if simulator is not None:
        starts_of["at rest"] = lambda states: np.array([simulator.at_rest(s) for s in states])
    for name, how in ((n, h) for n in args.variants.split(",") for h in starts_of):
        variant = None if name == "none" else name
        ends = library.record(args.upstream, variant).successful_ends()
        outcomes = measure_chain(domain, policy, args.episodes, args.seed, StatePool(starts_of[how](ends.states)))
        success = np.array([o.success for o in outcomes])
        starts = down.origin.layout.view(np.array([o.steps[0].start_features for o in outcomes]))
        measured = rate_with_interval(success)
        failures = Counter(o.steps[0].reason for o in outcomes if not o.success)
        row = {"upstream": variant or args.upstream, "starts": how, "measured": measured, "failures": dict(failures),
               "metrics": {}}
        for metric, model in models.items():
            predicted = model.predict(domain.oracle_embedding(starts))
            auc = float(roc_auc_score(success, predicted)) if 0 < success.mean() < 1 else float("nan")
            row["metrics"][metric] = {"predicted": float(predicted.mean()), "auc": auc}
        rows.append(row)
        print(f"{row['upstream'] + ('' if how == 'as recorded' else ', at rest'):<44} {measured['rate']:7.1%} [{measured['low']:.1%}, {measured['high']:.1%}]  "
              + "  ".join(f"{v['predicted']:>13.1%} / {v['auc']:.2f}" for v in row["metrics"].values())
              + "  failures: " + ", ".join(f"{reason} {n}" for reason, n in failures.most_common()), flush=True)
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"command": shlex.join(["python", "benchmarks/competence.py", *sys.argv[1:]]), "domain": args.domain,
                       "pair": [args.upstream, args.downstream], "episodes": args.episodes, "seed": args.seed,
                       "rows": rows}, f, indent=2)


if __name__ == "__main__":
    main()
