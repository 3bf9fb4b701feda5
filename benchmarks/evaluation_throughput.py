"""Evaluation throughput with 1 and 2 workers (the issue's bar: 2 workers >= 1.8x one).

    .venv/bin/python benchmarks/evaluation_throughput.py --domain kinematic   # the fast domain, local process pool
    .venv/bin/python benchmarks/evaluation_throughput.py --domain kinematic --backend ray --strict
    .venv/bin/python benchmarks/evaluation_throughput.py --domain kinova3 --chain reach,grasp --sets 4

Runs the same evaluation (the paper's protocol on the shipped zoo, independent
options, every start option) into a fresh ledger once per worker count and
prints episodes/s (worker start-up included) and the speed-up over one worker. Workers run whole sets, so
each worker count gets the same sets and seeds. Run it on a quiet machine: a
training job on the other core takes that core away from the second worker.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

from retread.defaults import DEFAULT_DOMAIN
from retread.experiments.evaluation.protocol import evaluate


def episodes_per_second(workers: int, args, ledger: Path) -> float:
    start = time.perf_counter()
    report = evaluate(args.task, args.domain, sets=args.sets, episodes_per_set=args.episodes_per_set, seed=args.seed,
                      ledger=ledger, backend=args.backend, workers=workers, chain=args.chain, log=lambda _: None)
    elapsed = time.perf_counter() - start
    episodes = args.sets * args.episodes_per_set * (len(report.plan) - 1)  # one chain per start option (all but the last)
    return episodes / elapsed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="pick_place")
    parser.add_argument("--domain", default=DEFAULT_DOMAIN)
    parser.add_argument("--backend", default="local")
    parser.add_argument("--sets", type=int, default=50, help="enough that starting the worker processes does not dominate")
    parser.add_argument("--episodes-per-set", type=int, default=10)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--chain", type=lambda s: s.split(","), default=None,
                        help="comma-separated options to chain instead of the task's plan (e.g. reach,grasp)")
    parser.add_argument("--strict", action="store_true", help="exit 1 if 2 workers are below 1.8x one")
    args = parser.parse_args()

    rates = {}
    with tempfile.TemporaryDirectory() as tmp:
        for workers in (1, 2):
            rates[workers] = episodes_per_second(workers, args, Path(tmp) / f"w{workers}.sqlite")
            print(f"{workers} worker(s): {rates[workers]:7.1f} episodes/s", flush=True)
    speedup = rates[2] / rates[1]
    print(f"speed-up with 2 workers: {speedup:.2f}x (bar: 1.8x)")
    if args.strict and speedup < 1.8:
        sys.exit(1)


if __name__ == "__main__":
    main()
