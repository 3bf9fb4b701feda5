"""Sample complexity of the adapters: samples to convergence and pair success before/after, per pair and method.

With ``--run`` it first adapts every requested pair with every requested method
(cached adaptations in the zoo are reused, interrupted ones resume), then it
reports every adaptation the domain's zoo holds (``adapted/``, and ``partial/``
for those that did not converge): per pair and method the env samples spent,
whether the run converged, the measured pair success before and after with
95 % intervals, and each method's samples relative to the
paper's Origin on the same pair. The paper's "training samples" figure is
written as a bar chart PNG (+ CSV) beside the table.

    .venv/bin/python benchmarks/adaptation.py                                     # report what is cached
    nohup .venv/bin/python benchmarks/adaptation.py --domain kinematic --run \\
        --pairs reach-grasp carry-place --methods origin origin-finetune rm-centroid rm-density \\
        --budget 150000 > logs/bench-adaptation.log 2>&1 &

Two runners with the same list share it: each skips the adaptation the other is training.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from retread.adaptation.adapters import get_adapter, pair_label
from retread.adaptation.library import Library
from retread.domains import get_domain
from retread.errors import RunInUseError
from retread.experiments.figures import training_samples_bars
from retread.defaults import DEFAULT_DOMAIN
from retread.skills.zoo import adapted_manifests

ROOT = Path(__file__).resolve().parent.parent


def _interval(measured: dict | None) -> str:
    if not measured or not measured.get("n"):
        return "-"
    return f"{measured['rate']:6.1%} [{measured['low']:5.1%}, {measured['high']:5.1%}] n={measured['n']}"


def adapted_rows(library: Library) -> list[dict]:
    rows = []
    for file in adapted_manifests(library.root):
        m = json.loads(file.read_text())
        if "after" not in m:
            continue  # interrupted before it was measured
        rows.append({
            "pair": pair_label(library, m), "method": m["method"],
            "retrained": m["option"], "samples": m["steps"], "converged": m["converged"], "budget": m["budget"],
            "before": m["before"]["measured"], "after": m["after"]["measured"],
            "predicted_after": m["after"]["predicted"],
        })
    return rows


def report(rows: list[dict]) -> None:
    origin_samples = {r["pair"]: r["samples"] for r in rows if r["method"] == "origin" and r["converged"]}
    width = max([len("pair"), *(len(r["pair"]) for r in rows)])
    header = f"{'pair':<{width}} {'method':<20} {'retrains':<8} {'samples':>8} {'conv':>5} {'/origin':>7}  {'before':<34} {'after':<34}"
    print(header)
    print("-" * len(header))
    for r in sorted(rows, key=lambda r: (r["pair"], r["method"])):
        ratio = origin_samples.get(r["pair"])
        ratio_text = f"{r['samples'] / ratio:7.2f}" if ratio and r["converged"] else "      -"
        print(f"{r['pair']:<{width}} {r['method']:<20} {r['retrained']:<8} {r['samples']:>8} {'yes' if r['converged'] else 'no':>5} "
              f"{ratio_text}  {_interval(r['before']):<34} {_interval(r['after']):<34}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--domain", default=DEFAULT_DOMAIN)
    parser.add_argument("--run", action="store_true", help="adapt the requested pairs first (cached ones are reused)")
    parser.add_argument("--pairs", nargs="*", default=[], help="upstream-downstream, e.g. reach-grasp")
    parser.add_argument("--methods", nargs="*", default=["origin", "rm-centroid", "rm-density"])
    parser.add_argument("--budget", type=int, default=150_000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--episodes", type=int, default=200, help="pair episodes measured before and after")
    parser.add_argument("--figure", type=Path, default=None, help="PNG path (default docs/figures/adaptation-samples-<domain>.png)")
    args = parser.parse_args()

    library = Library.of(get_domain(args.domain))
    if args.run:
        for pair in args.pairs:
            upstream, downstream = pair.split("-")
            for method in args.methods:
                try:
                    result = get_adapter(method).adapt(library, upstream, downstream, args.budget, seed=args.seed,
                                                       measure_episodes=args.episodes)
                except RunInUseError as busy:  # another runner has it: two runners can share one queue
                    print(f"{pair} {method}: skipped, {busy}", flush=True)
                    continue
                print(f"{pair} {method}: {result.samples} samples, converged={result.converged}"
                      f"{' (cached)' if result.cached else ''}", flush=True)
    rows = adapted_rows(library)
    print(f"adapted options in {library.root / 'adapted'} (env samples; pair success measured from where the pair starts: the upstream's own origin, or the ends of the option before it)")
    report(rows)
    figure = args.figure or ROOT / "docs" / "figures" / f"adaptation-samples-{args.domain}.png"
    figure.parent.mkdir(parents=True, exist_ok=True)
    print(f"figure: {training_samples_bars(library, figure)}")


if __name__ == "__main__":
    main()
