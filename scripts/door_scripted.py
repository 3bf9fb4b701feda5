"""Scripted OSC control of the Kinova3 door options: are reach, grasp, turn and pull achievable from their starts?

A hand-written controller per option, on the option's features only, run in the option's own env (TERM,
maintenance, collision: the checks training uses) from its own origin stager, and the whole chain
reach -> grasp -> turn -> pull from reach's origin. If it succeeds, each RL problem is well-posed: a policy
exists that reaches TERM from the origin within the horizon without touching the door.

    .venv/bin/python scripts/door_scripted.py [--episodes 50] [--seed 0]
"""

from __future__ import annotations

import argparse
import time

import mujoco
import numpy as np

from retread.domains import get_domain
from retread.domains.base import Continue
from retread.domains.kinova3 import door_options as do
from retread.domains.kinova3.constants import HINGE_TO_PIVOT, LATCH_TURNED, LEVER_OUT, LEVER_RADIUS

DOMAIN = "kinova3-door"
UP = np.array([0.0, 0.0, 1.0])
#: reach stands this far out of the door until the hand is lined up, then goes in
STANDOFF = 0.08
#: per step: OSC moves the hand at most 5 cm and turns it 0.1 rad at |action| = 1
MAX_MOVE, MAX_TURN = 0.05, 0.1


def _rotation_to(target: np.ndarray, quat: np.ndarray) -> np.ndarray:
    """Axis-angle (world frame) turning the hand's orientation ``quat`` into ``target``."""
    current = np.empty(9)
    mujoco.mju_quat2Mat(current, quat)
    delta = np.empty(4)
    mujoco.mju_mat2Quat(delta, (target @ current.reshape(3, 3).T).reshape(9))
    axis_angle = np.empty(3)
    mujoco.mju_quat2Vel(axis_angle, delta, 1.0)
    return axis_angle


def scripted_action(option: str, features: np.ndarray) -> np.ndarray:
    f = do.LAYOUT.view(np.asarray(features, dtype=np.float64))
    u, v, n = do.lever_axes(f)
    to_handle = f["handle_pos"] - f["ee_pos"]
    a = np.zeros(7)
    a[6] = 1.0  # close
    if option == "reach":
        front = do.front_grasp_orientation(v, n)
        turn = _rotation_to(front, f["ee_quat"])
        lined_up = np.linalg.norm(to_handle - (to_handle @ n) * n) < 0.01 and np.linalg.norm(turn) < 0.1
        goal = f["handle_pos"] + (0.0 if lined_up else STANDOFF) * n
        a[:3] = (goal - f["ee_pos"]) / MAX_MOVE
        a[3:6] = turn / MAX_TURN
        a[6] = -1.0  # open
    elif option == "grasp":
        a[:3] = to_handle / MAX_MOVE
    elif option == "turn":
        # turn about the latch axis (-n) at full rate; the grasp point swings down (-v) along its arc
        a[:3] = (to_handle - 2.0 * LEVER_RADIUS * MAX_TURN * v) / MAX_MOVE
        a[3:6] = -n
    elif option == "pull":
        # swing the grasp point along its arc about the hinge, turn the hand with the door, keep the lever down
        level = np.cross(UP, n)  # the lever's direction when level
        tangent = (HINGE_TO_PIVOT - LEVER_RADIUS) * n + LEVER_OUT * level
        hold = np.clip(LATCH_TURNED + 0.15 - f["latch"], 0.0, MAX_TURN) / MAX_TURN
        a[:3] = (to_handle + MAX_TURN * tangent) / MAX_MOVE
        a[3:6] = UP - hold * n
    return np.clip(a, -1.0, 1.0)


def run_episode(env, start_seed: int | None) -> dict:
    """One episode of the scripted controller; ``start_seed`` None continues where the simulator is."""
    _, info = env.reset(seed=start_seed) if start_seed is not None else env.reset(options={"start": Continue()})
    if not info["init_holds"]:
        return {"success": False, "reason": "init", "steps": 0}
    name = env.option_spec.name
    while True:
        _, _, terminated, truncated, info = env.step(scripted_action(name, env.sim.features()))
        if terminated or truncated:
            reason = "term" if info["is_success"] else (info["violation"] or "horizon")
            return {"success": bool(info["is_success"]), "reason": reason, "steps": info["steps"]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=50)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    domain = get_domain(DOMAIN)
    sim = domain.make_simulator(seed=args.seed)
    envs = {name: domain.make_env(name, sim=sim) for name in domain.option_names}
    for name, env in envs.items():
        started = time.time()
        runs = [run_episode(env, args.seed + e) for e in range(args.episodes)]
        _report(f"{name} from its own origin", runs, time.time() - started)
    started = time.time()
    chains = []
    for e in range(args.episodes):
        steps = []
        for position, name in enumerate(domain.option_names):
            steps.append(run_episode(envs[name], args.seed + 100_000 + e if position == 0 else None))
            if not steps[-1]["success"]:
                break
        chains.append({"success": all(s["success"] for s in steps) and len(steps) == len(domain.option_names),
                       "reason": "->".join(s["reason"] for s in steps), "steps": sum(s["steps"] for s in steps)})
    _report("reach -> grasp -> turn -> pull", chains, time.time() - started)
    sim.close()


def _report(what: str, runs: list[dict], seconds: float) -> None:
    wins = sum(r["success"] for r in runs)
    steps = [r["steps"] for r in runs if r["success"]]
    failures = sorted({r["reason"] for r in runs if not r["success"]})
    span = f", steps {min(steps)}-{max(steps)} (mean {np.mean(steps):.0f})" if steps else ""
    print(f"{what}: {wins}/{len(runs)}{span}{'; failures: ' + ', '.join(failures) if failures else ''} [{seconds:.0f} s]",
          flush=True)


if __name__ == "__main__":
    main()
