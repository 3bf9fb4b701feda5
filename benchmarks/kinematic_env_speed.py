"""Steps per second of the kinematic domain: raw simulator and through OptionEnv.

    .venv/bin/python benchmarks/kinematic_env_speed.py [--steps 100000]

Prints, for random actions on one core:
* raw ``Simulator.step``, and step + observation + features (what an env step needs);
* ``OptionEnv.step`` per option, with resets counted in (random actions end
  episodes within a few steps, so this includes many resets) and without;
* the cost of each piece of one ``OptionEnv.step``, in microseconds, to show
  what the generic env (base.py) adds on top of the simulator.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from retread.domains.kinematic import KinematicDomain
from retread.skills.option import TERM_BONUS


def rate(n, seconds):
    return f"{n / seconds:>10,.0f} steps/s  ({1e6 * seconds / n:6.2f} us/step)"


def bench_raw(domain, n, rng):
    sim = domain.make_simulator(0)
    actions = rng.uniform(-1, 1, (n, 5))
    t = time.perf_counter()
    for a in actions:
        sim.step(a)
    raw = time.perf_counter() - t
    t = time.perf_counter()
    for a in actions:
        sim.step(a)
        sim.observation()
        sim.features()
    full = time.perf_counter() - t
    print(f"raw Simulator.step                  {rate(n, raw)}")
    print(f"step + observation + features       {rate(n, full)}")


def bench_env(domain, option, n, rng):
    env = domain.make_env(option)
    env.reset(seed=0)
    actions = rng.uniform(-1, 1, (n, 5)).astype(np.float32)  # what action_space.sample() gives
    resets = 0
    reset_time = 0.0
    t = time.perf_counter()
    for a in actions:
        _, _, terminated, truncated, _ = env.step(a)
        if terminated or truncated:
            r = time.perf_counter()
            env.reset()
            reset_time += time.perf_counter() - r
            resets += 1
    total = time.perf_counter() - t
    print(
        f"OptionEnv {option:<6} with resets     {rate(n, total)}   "
        f"steps only {n / (total - reset_time):>8,.0f}/s   {resets} resets, {1e6 * reset_time / max(resets, 1):.1f} us/reset"
    )


def bench_parts(domain, option, n, rng):
    """Time each piece of OptionEnv.step separately (same order as base.OptionEnv.step)."""
    env = domain.make_env(option)
    env.reset(seed=0)
    sim, spec, task, layout = env.sim, env.spec, env.task, env.sim.layout
    start = sim.get_state()
    actions = rng.uniform(-1, 1, (n, 5)).astype(np.float32)
    features = sim.features()
    view = layout.view(features)
    parts = {
        "np.asarray(action, float64)": lambda a: np.asarray(a, dtype=np.float64),
        "sim.step": lambda a: sim.step(a),
        "sim.features()": lambda a: sim.features(),
        "layout.view(features)": lambda a: layout.view(features),
        "task.success (TERM)": lambda a: task.success(view),
        "sim.violations()": lambda a: sim.violations(),
        "spec.holds('maintain')": lambda a: spec.holds("maintain", view),
        "reward: -tanh(task.distance)^2": lambda a: -task.scale * np.tanh(task.distance(view)) ** 2 + (TERM_BONUS if False else 0.0),
        "info dict + float/bool casts": lambda a: ({"is_success": False, "violation": None, "features": features}, float(1.0), bool(False)),
        "sim.observation()": lambda a: sim.observation(),
    }
    print(f"  per-call cost inside OptionEnv.step ({option}):")
    total = 0.0
    for name, fn in parts.items():
        sim.set_state(start)
        t = time.perf_counter()
        for a in actions:
            fn(a)
        us = 1e6 * (time.perf_counter() - t) / n
        if name != "sim.step":
            sim.set_state(start)
        total += us
        print(f"    {name:<34} {us:6.2f} us")
    sim.set_state(start)
    env._t = 0
    t = time.perf_counter()
    for a in actions:
        _, _, te, tr, _ = env.step(a)
        if te or tr:  # restart from the same state: no reset cost here
            sim.set_state(start)
            env._t = 0
    whole = 1e6 * (time.perf_counter() - t) / n
    print(f"    {'sum of parts':<34} {total:6.2f} us;  whole OptionEnv.step {whole:.2f} us")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=100_000)
    parser.add_argument("--parts-steps", type=int, default=20_000)
    args = parser.parse_args()
    domain = KinematicDomain()
    rng = np.random.default_rng(0)
    bench_raw(domain, args.steps, rng)
    for option in domain.option_names:
        bench_env(domain, option, args.steps, rng)
    for option in ("reach", "place"):
        bench_parts(domain, option, args.parts_steps, rng)


if __name__ == "__main__":
    main()
