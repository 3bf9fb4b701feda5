"""Whole-task success, predicted vs measured: ``plan_and_execute`` for N episodes, saved as JSON.

    .venv/bin/python benchmarks/task_success.py --domain kinova3 --method none --episodes 300 --workers 1
    .venv/bin/python benchmarks/task_success.py --domain kinova3 --method auto --episodes 300 --workers 1

What ``retread run`` prints (plan, repair, prediction, measured success with replanning), written to
``docs/figures/run-<domain>-<method>.json`` with the command and its wall time, so the results page
(``scripts/results_page.py``) can quote it. Episode ``e`` runs with seed ``seed + e`` for any ``--workers``.
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
import time
from datetime import datetime, timezone
from pathlib import Path

import retread

FIGURES = Path(__file__).resolve().parent.parent / "docs" / "figures"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="pick_place")
    parser.add_argument("--domain", default=None, help="default: the task's (open_door: kinova3-door, else kinova3)")
    parser.add_argument("--method", default="auto")
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--json", type=Path, default=None, help="default docs/figures/run-<domain>-<method>.json")
    args = parser.parse_args()

    start = time.perf_counter()
    report = retread.plan_and_execute(args.task, args.domain, method=args.method, episodes=args.episodes, seed=args.seed,
                                      workers=args.workers)
    wall = time.perf_counter() - start
    success, predicted = report.success, report.prediction.sequence
    print(f"{args.task} on {report.domain}, method={args.method}: measured {success['rate']:.1%} "
          f"[{success['low']:.1%}, {success['high']:.1%}] over {args.episodes} episodes, predicted {predicted.success:.1%}; "
          f"{wall:.0f} s")
    path = args.json or FIGURES / f"run-{report.domain}-{args.method}.json"
    path.write_text(json.dumps({"command": shlex.join(["python", "benchmarks/task_success.py", *sys.argv[1:]]),
                                "episodes": args.episodes, "seed": args.seed, "workers": args.workers,
                                "measured_at": datetime.now(timezone.utc).isoformat(timespec="seconds"),
                                "wall_time_s": wall, **report.to_dict()}, indent=2, default=float) + "\n")
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
