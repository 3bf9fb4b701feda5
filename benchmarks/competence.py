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

``--chain-run RUN`` adds the starts a chain-finetune run held out (where the repaired plan really starts the
downstream, never trained from), and ``--downstream-variant`` runs an adapted downstream entry instead of the
zoo's own. Each row also says which share of its starts the downstream's recorded episodes cover (failures and
successes apart: is a failure a start the model has never seen?) and how well each embedding column alone ranks
the failures (ROC AUC, either direction), which is where to look for what the embedding or the data misses:

    .venv/bin/python benchmarks/competence.py --domain kinova3 --upstream lift --downstream carry \
        --downstream-variant carry-chain-finetune-4d9166 --chain-run runs/kinova3/carry-chain-finetune-4d9166-seed0 \
        --variants "" --episodes 200
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
from collections import Counter
from pathlib import Path

import numpy as np
import yaml
from sklearn.metrics import roc_auc_score

from retread.adaptation.adapters import held_out_starts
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
    parser.add_argument("--chain-run", type=Path, default=None, help="also from the starts this chain-finetune run held out")
    parser.add_argument("--downstream-variant", default=None, help="the downstream entry to run (default: the zoo's own)")
    parser.add_argument("--json", default=None, help="also write the rows to this file")
    args = parser.parse_args()

    library = Library.of(args.domain)
    domain = library.domain
    down = library.record(args.downstream, args.downstream_variant)
    models = {metric: CompetenceModel(down, domain.oracle_embedding, metric=metric) for metric in COMPETENCE_METRICS}
    policy = [(args.downstream, library.option(args.downstream, args.downstream_variant).policy)]
    rows = []
    print(f"{'upstream entry':<44} {'measured':>24}  " + "  ".join(f"{m + ' pred / AUC':>22}" for m in models))
    simulator = domain.make_simulator() if args.at_rest else None
    starts_of = {"as recorded": lambda states: states}
    if simulator is not None:
        starts_of["at rest"] = lambda states: np.array([simulator.at_rest(s) for s in states])
    sources = [(name, library.record(args.upstream, None if name == "none" else name).successful_ends().states)
               for name in filter(None, args.variants.split(","))]
    if args.chain_run is not None:
        sources.append((f"held out by {args.chain_run.name}", held_out_chain_starts(args.chain_run)))
    for (name, states), how in ((source, h) for source in sources for h in starts_of):
        outcomes = measure_chain(domain, policy, args.episodes, args.seed, StatePool(starts_of[how](states)))
        success = np.array([o.success for o in outcomes])
        starts = down.origin.layout.view(np.array([o.steps[0].start_features for o in outcomes]))
        embedded = domain.oracle_embedding(starts)
        measured = rate_with_interval(success)
        failures = Counter(o.steps[0].reason for o in outcomes if not o.success)
        covered = next(iter(models.values())).covers(embedded)
        row = {"upstream": args.upstream if name == "none" else name, "starts": how, "measured": measured,
               "failures": dict(failures), "metrics": {},
               "covered": {"failures": float(covered[~success].mean()) if (~success).any() else None,
                           "successes": float(covered[success].mean()) if success.any() else None},
               "column_auc": [ranking(success, column) for column in embedded.T]}
        for metric, model in models.items():
            predicted = model.predict(embedded)
            auc = float(roc_auc_score(success, predicted)) if 0 < success.mean() < 1 else float("nan")
            row["metrics"][metric] = {"predicted": float(predicted.mean()), "auc": auc}
        rows.append(row)
        print(f"{row['upstream'] + ('' if how == 'as recorded' else ', at rest'):<44} {measured['rate']:7.1%} [{measured['low']:.1%}, {measured['high']:.1%}]  "
              + "  ".join(f"{v['predicted']:>13.1%} / {v['auc']:.2f}" for v in row["metrics"].values())
              + "  failures: " + ", ".join(f"{reason} {n}" for reason, n in failures.most_common()), flush=True)
        best = np.argsort([-a if a == a else 0 for a in row["column_auc"]])[:3]
        print(f"    covered by {args.downstream}'s episodes: failures {row['covered']['failures']}, successes "
              f"{row['covered']['successes']}; embedding columns ranking failures best: "
              + ", ".join(f"{j} ({row['column_auc'][j]:.2f})" for j in best), flush=True)
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"command": shlex.join(["python", "benchmarks/competence.py", *sys.argv[1:]]), "domain": args.domain,
                       "pair": [args.upstream, args.downstream], "downstream_variant": args.downstream_variant,
                       "episodes": args.episodes, "seed": args.seed,
                       "rows": rows}, f, indent=2)


def held_out_chain_starts(run: Path) -> np.ndarray:
    """The starts a chain-finetune run never trained from (its start pool and seed are in the run folder)."""
    ends = np.load(run / "start_pools.npz")["upstream_ends"]
    return ends[held_out_starts(len(ends), int(yaml.safe_load((run / "config.yml").read_text())["seed"]))]


def ranking(success: np.ndarray, column: np.ndarray) -> float:
    """ROC AUC of one column for telling failures from successes, in whichever direction it ranks them."""
    if not 0 < success.mean() < 1:
        return float("nan")
    auc = float(roc_auc_score(~success, column))
    return max(auc, 1 - auc)


if __name__ == "__main__":
    main()
