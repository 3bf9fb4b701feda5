"""What place's competence data misses where carry really hands over: place run from each real hand-over as it was,
and from the same hand-over with one thing a staged probe cannot reproduce taken away.

    .venv/bin/python benchmarks/handover_restaging.py --episodes 200 --seed 12300000 \
        --json docs/figures/kinova3-handover-restaging.json

Carry runs from its own origin (the zoo's independent options, as the calibration's ``independent/carry-place``);
from every state it hands over in, place runs four times (a hand-over one of them cannot stage inside place's INIT
is left out and counted), each from:

- ``as handed over``: the exact simulator state (velocities, joints, grip and cup as carry left them);
- ``stopped``: the same state at rest (velocities zeroed, the controller re-synced: what every staged start has);
- ``re-gripped``: the same hand pose and joints, the cup in the calibrated grasp and the arm at rest;
- ``re-staged``: the same hand pose with the calibrated grasp, the arm's joints by IK from home, started at once:
  how place's probes were staged before they held the cup first
  (:func:`~retread.domains.kinova3.staging.stage_holding`; now :data:`~retread.domains.kinova3.staging.SETTLED_GRIP_STEPS`).

The oracle's embedding of the four starts is nearly the same (the largest differences are written beside the
rates), and so is place's a-priori competence there (written beside them too), so where their success differs, by
the cup's contents above all, it differs on what the embedding and the probes do not hold. Kinova3 only; no a-priori prediction reads these runs.
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
import time
from pathlib import Path

import numpy as np

from retread.adaptation.library import Library
from retread.domains.base import OwnOrigin, StartDistribution
from retread.domains.chain import ChainRunner
from retread.domains.kinova3.options import CONTENTS_FEATURE, LAYOUT, cup_axis_cos
from retread.domains.kinova3.staging import stage_holding
from retread.skills.io import write_bytes_atomic
from retread.stats import rate_with_interval

CONTENTS = {-1: "empty", 0: "none", 1: "full"}


class HandedOver(StartDistribution):
    """One saved hand-over state, restored and then ``change``d (``None``: as it was)."""

    def __init__(self, state: np.ndarray, change: str | None):
        self.state, self.change = state, change

    def stage(self, env, rng):
        sim = env.sim
        sim.set_state(self.state)
        if self.change == "stopped":
            sim.finish_staging()
        elif self.change in ("re-gripped", "re-staged"):
            ee_pos, ee_mat = sim.ee_pose()
            joints = sim.d.qpos[sim.arm_qpos].copy() if self.change == "re-gripped" else None
            stage_holding(sim, sim.d.xpos[sim.cup_body].copy(), ee_mat, q_seed=joints)
        self.joints = sim.d.qpos[sim.arm_qpos].copy()  # where the arm started: the layout has no joint angles

    def describe(self):
        return self.change or "as handed over"


VARIANTS = (None, "stopped", "re-gripped", "re-staged")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=200, help="carry runs from its own origin")
    parser.add_argument("--seed", type=int, default=12_300_000)
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()

    library = Library.of("kinova3")
    carry, place = (library.option(name).policy for name in ("carry", "place"))
    runner = ChainRunner(library.domain, ["carry", "place"])
    start, dropped = time.perf_counter(), 0
    contents = []  # of each hand-over compared
    outcomes, starts, joints = ({v: [] for v in VARIANTS} for _ in range(3))  # per variant, one per hand-over
    try:
        for e in range(args.episodes):
            if e and e % 20 == 0:
                print(f"{e}/{args.episodes} carry runs, {len(contents)} hand-overs compared", flush=True)
            handed = runner.run_option("carry", carry, start=OwnOrigin(), seed=args.seed + e)
            if not handed.success:
                continue
            runs = []
            try:
                for change in VARIANTS:
                    handed_over = HandedOver(handed.end_state, change)
                    runs.append((runner.run_option("place", place, start=handed_over, seed=args.seed + e), handed_over.joints))
            except RuntimeError:  # a re-staged cup at the very edge of INIT settled outside it: compare like with like
                dropped += 1
                continue
            contents.append(int(handed.end_features[LAYOUT.slice(CONTENTS_FEATURE)][0]))
            for change, (step, arm) in zip(VARIANTS, runs):
                outcomes[change].append(step.success)
                starts[change].append(step.start_features)
                joints[change].append(arm)
    finally:
        runner.close()
    contents = np.array(contents)
    embedded = {v: library.domain.oracle_embedding(LAYOUT.view(np.array(starts[v]))) for v in VARIANTS}
    competence = library.oracle(estimator="competence").success_model(library.record("place"))  # a priori, as predict
    rows = []
    for change in VARIANTS:
        ok = np.array(outcomes[change])
        view, exact = LAYOUT.view(np.array(starts[change])), LAYOUT.view(np.array(starts[None]))
        tilt = np.degrees(np.arccos(np.clip(cup_axis_cos(view), -1, 1)) - np.arccos(np.clip(cup_axis_cos(exact), -1, 1)))
        rows.append({
            "start": change or "as handed over", "success": rate_with_interval(ok),
            "predicted": float(competence.predict(embedded[change]).mean()),
            "by_contents": {name: rate_with_interval(ok[contents == c]) for c, name in CONTENTS.items()},
            "largest_change": {
                "embedding": float(np.abs(embedded[change] - embedded[None]).max()),
                "hand_mm": float(1000 * np.linalg.norm(view["ee_pos"] - exact["ee_pos"], axis=1).max()),
                "cup_mm": float(1000 * np.linalg.norm(view["cup_pos"] - exact["cup_pos"], axis=1).max()),
                "tilt_deg": float(np.abs(tilt).max()),
                "arm_joints_rad": float(np.abs(np.array(joints[change]) - np.array(joints[None])).max()),
            },
        })
    result = {"domain": "kinova3", "pair": "carry-place", "episodes": args.episodes, "seed": args.seed,
              "handed_over": int(len(contents)), "not_restageable": dropped, "rows": rows, "seconds": time.perf_counter() - start,
              "command": shlex.join(["python", "benchmarks/handover_restaging.py", *sys.argv[1:]])}
    print(f"{len(contents)} hand-overs compared, {dropped} left out (a re-staged start fell outside place's INIT)")
    for row in rows:
        s = row["success"]
        print(f"{row['start']:<15} place {s['rate']:6.1%} [{s['low']:.1%}, {s['high']:.1%}] n={s['n']}, predicted "
              f"{row['predicted']:.1%}  " + ", ".join(
            f"{name} {r['rate']:.0%}" for name, r in row["by_contents"].items()) + f"  (largest change {row['largest_change']})")
    if args.json:
        write_bytes_atomic(args.json, (json.dumps(result, indent=2) + "\n").encode())


if __name__ == "__main__":
    main()
