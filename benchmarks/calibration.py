"""Calibration of the oracle's estimators on held-out chain runs: every sequence of the protocol, predicted vs measured,
and each downstream option's predicted success where the real upstream hands over (per start: AUROC, Brier).

    .venv/bin/python benchmarks/calibration.py --domain kinematic --episodes 200
    .venv/bin/python benchmarks/calibration.py --domain kinova3 --episodes 200

Runs the plan's chain from each start position ``--episodes`` times per variant on seeds the oracle never saw
(:mod:`retread.experiments.calibration`), prints one line per sequence and pair with every estimator's prediction, and
writes everything with the command
to ``docs/figures/calibration-<domain>.json`` (``--json PATH`` for another file), and the starts each downstream option
was handed over, with their outcomes, to ``calibration-<domain>-starts.npz`` beside it.

    .venv/bin/python benchmarks/calibration.py --rescore docs/figures/calibration-kinova3.json

predicts those runs again with the current zoo and oracle (after new probes or a changed embedding) without running
them: the measured rates and starts are kept, the predictions and scores redone, and the command that rescored them
recorded beside the one that ran them.

    .venv/bin/python benchmarks/calibration.py --rescore docs/figures/calibration-kinova3.json --practised

does so with the practised episodes too (``retread probe OPTION --practised-from UPSTREAM``) into
``calibration-kinova3-practised.json``: no longer a priori, labelled ``"mode": "practised"``, row by row too.
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
import time
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from retread.experiments.calibration import HELD_OUT_SEED, calibrate, rescore
from retread.defaults import DEFAULT_DOMAIN
from retread.skills.io import write_bytes_atomic, write_npz_atomic


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="pick_place")
    parser.add_argument("--domain", default=DEFAULT_DOMAIN)
    parser.add_argument("--variants", default="independent,auto", help="comma-separated: independent, auto or an adapter")
    parser.add_argument("--episodes", type=int, default=200, help="chain runs per variant and start position")
    parser.add_argument("--seed", type=int, default=HELD_OUT_SEED)
    parser.add_argument("--json", type=Path, default=None, help="default docs/figures/calibration-<domain>[-practised].json "
                                                                   "(with --rescore: the file rescored, or beside it "
                                                                   "with -practised)")
    parser.add_argument("--rescore", type=Path, default=None, metavar="JSON",
                        help="predict the runs of an earlier calibration again instead of running new ones")
    parser.add_argument("--practised", action="store_true",
                        help="predict with the practised episodes too (`retread probe OPTION --practised-from UPSTREAM`): "
                             "labelled practised, not a priori (a practised file is rescored practised)")
    args = parser.parse_args()

    command = shlex.join(["python", "benchmarks/calibration.py", *sys.argv[1:]])
    if args.rescore:
        result = json.loads(args.rescore.read_text())
        with np.load(starts_path(args.rescore)) as saved:
            handed_over = {key: (saved[f"{key}/features"], saved[f"{key}/success"])
                           for key in {name.rsplit("/", 1)[0] for name in saved.files}}
        was_practised = result.get("mode") == "practised"
        result = rescore(result, handed_over, practised=args.practised or was_practised)
        result["rescore_command"] = command
        # an a-priori file is never overwritten by a practised rescore
        args.json = args.json or (args.rescore if was_practised or not args.practised else practised_path(args.rescore))
    else:
        start = time.perf_counter()
        result = calibrate(args.task, args.domain, args.variants.split(","), args.episodes, args.seed,
                           practised=args.practised)
        result["seconds"] = time.perf_counter() - start
        result["measured_at"] = datetime.now(timezone.utc).isoformat(timespec="seconds")  # the page leads with the newest
        result["command"] = command
    for estimator, s in result["summary"].items():
        intervals = (f"; the predicted interval for {result['episodes']} runs contains the measured rate on "
                     f"{s['runs_interval_contains']}/{s['sequences']}, the rate's interval on {s['interval_contains']} "
                     f"(overlaps its interval on {s['intervals_overlap']})" if s["interval_contains"] is not None else "")
        print(f"{estimator:<10} ({result['mode']}) {s['within_bound']}/{s['sequences']} sequences within {s['bound']:.0%} "
              f"(largest error {s['max_error']:.1%}, mean {s['mean_error']:.1%}){intervals}")
    print(f"{result['seconds']:.0f} s to run the chains")
    path = args.json or Path("docs/figures") / f"calibration-{result['domain']}{PRACTISED_SUFFIX if args.practised else ''}.json"
    handed_over = result.pop("handed_over")
    write_bytes_atomic(path, (json.dumps(result, indent=2) + "\n").encode())
    starts = starts_path(path)
    write_npz_atomic(starts, **{f"{key}/{part}": value for key, pair in handed_over.items()
                                for part, value in zip(("features", "success"), pair)})
    print(f"wrote {path} and {starts} (the handed-over starts' features and outcomes)")


def starts_path(path: Path) -> Path:
    return path.with_name(path.stem + "-starts.npz")


PRACTISED_SUFFIX = "-practised"


def practised_path(path: Path) -> Path:
    return path.with_name(path.stem + PRACTISED_SUFFIX + path.suffix)


if __name__ == "__main__":
    main()
