"""Steps per second of the Kinova3 domain: bare robosuite env, our OptionEnv, raw MuJoCo.

    .venv/bin/python benchmarks/kinova3_env_speed.py [--steps 400]

All on one core, random actions in [-1, 1]^7, in one run:

(a) the bare robosuite env (``Kinova3CupEnv.step``, what our simulator wraps);
(b) ``OptionEnv.step`` on the *same* env instance, from the same states with the
    same actions (blocks alternate a/b from one saved state, so machine load
    and physics are identical) -- the ratio is the overhead of the simulator
    wrapper (mj_forward, features, constraint checks, observation) plus the
    generic env (TERM, maintenance, reward);
(c) ``mujoco.mj_step`` x substeps with the controls held: the physics limit,
    i.e. what robosuite's Python controller costs on top.

Then what the speedups bought: BLAS threads (1 vs 2), robosuite observables
(off vs on), robosuite's ``action_spec`` (recomputed per call) vs our cached
limits, and reset/staging costs per option.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from retread.domains.kinova3 import Kinova3Domain
from retread.domains.kinova3.simulator import limit_blas_threads


def rate(n: int, seconds: float) -> str:
    return f"{n / seconds:8.1f} steps/s ({1e3 * seconds / n:6.2f} ms/step)"


def timed(fn, actions) -> float:
    t = time.perf_counter()
    for a in actions:
        fn(a)
    return time.perf_counter() - t


def bench_bare_vs_option_env(domain, option, steps, block, rng):
    env = domain.make_env(option)
    env.reset(seed=0)
    sim = env.sim
    bare = sim.env  # the robosuite env inside our simulator
    bare_s = opt_s = 0.0
    done = 0
    while done < steps:
        env.reset()
        start = sim.get_state()
        actions = rng.uniform(-1, 1, (block, 7)).astype(np.float32)  # what action_space.sample() gives
        sim.set_state(start)
        bare_s += timed(bare.step, actions.astype(np.float64))
        sim.set_state(start)
        env._t = 0
        opt_s += timed(env.step, actions)  # keeps stepping past termination: same physics as (a)
        done += block
    print(f"(a) bare robosuite env.step        {rate(done, bare_s)}")
    print(f"(b) OptionEnv.step ({option:<5})       {rate(done, opt_s)}")
    print(f"    overhead (b)/(a) - 1           {100 * (opt_s / bare_s - 1):+6.2f} %   (target <= 5 %)")
    return env


def bench_parts(env, steps, rng):
    sim = env.sim
    start = sim.get_state()
    actions = rng.uniform(-1, 1, (steps, 7))
    sim.set_state(start)
    t_step = timed(sim.step, actions)

    def fresh(*getters):  # force the (normally once-per-step, cached) recomputation each call
        def call(_):
            sim._dirty = True
            for get in getters:
                get()

        return call

    parts = {
        "features()": fresh(sim.features),
        "violations()": fresh(sim.violations),
        "observation()": fresh(sim.observation),
        "features + violations + observation": fresh(sim.features, sim.violations, sim.observation),
    }
    print(f"    Kinova3Simulator.step (env.step + mj_forward)  {1e3 * t_step / steps:6.2f} ms")
    for name, fn in parts.items():
        us = 1e6 * timed(fn, actions[:200]) / 200
        print(f"    {name:<46} {us:7.1f} us")
    sim.set_state(start)


def bench_physics_limit(env, steps):
    import mujoco

    sim = env.sim
    m, d = sim.m, sim.d
    substeps = int(round(sim.env.control_timestep / sim.env.model_timestep))
    t = time.perf_counter()
    for _ in range(steps):
        for _ in range(substeps):
            mujoco.mj_step(m, d)
    seconds = time.perf_counter() - t
    print(f"(c) mujoco.mj_step x {substeps} (physics)    {rate(steps, seconds)}")


def bench_variants(steps, block, rng):
    """Interleaved blocks from identical resets, so the comparisons see the same load and physics."""
    from threadpoolctl import threadpool_limits

    from retread.domains.kinova3.scene import Kinova3CupEnv

    base = Kinova3CupEnv(seed=0)
    with_obs = Kinova3CupEnv(seed=0, observables=True)
    t = {"1 BLAS thread": 0.0, "2 BLAS threads": 0.0, "observables on": 0.0}
    done, seed = 0, 0
    while done < steps:
        actions = rng.uniform(-1, 1, (block, 7))
        for name, env in (("1 BLAS thread", base), ("observables on", with_obs)):
            env.rng = np.random.default_rng(seed)
            env.reset()
            t[name] += timed(env.step, actions)
        with threadpool_limits(limits=2, user_api="blas"):
            base.rng = np.random.default_rng(seed)
            base.reset()
            t["2 BLAS threads"] += timed(base.step, actions)
        done += block
        seed += 1
    one = t["1 BLAS thread"]
    print(f"    bare env, 1 BLAS thread              {rate(done, one)}")
    two = t["2 BLAS threads"]
    print(f"    bare env, 2 BLAS threads             {rate(done, two)}   -> 1 thread is {two / one:.1f}x faster")
    obs = t["observables on"]
    print(f"    bare env, robosuite observables on   {rate(done, obs)}   -> off saves {100 * (1 - one / obs):.1f} %")
    n = 2000
    start = time.perf_counter()
    for _ in range(n):
        base.action_spec
    spec_us = 1e6 * (time.perf_counter() - start) / n
    print(f"    robosuite env.action_spec per call   {spec_us:7.1f} us   (we clip to limits cached at build)")
    with_obs.close()
    base.close()


def bench_staging(domain, rng, n):
    sim = domain.make_simulator(seed=0)
    sim.new_scene(rng)
    t = time.perf_counter()
    for _ in range(n):
        sim.new_scene(rng)
    reset_ms = 1e3 * (time.perf_counter() - t) / n
    print(f"    new_scene (robosuite reset, hard_reset=False)   {reset_ms:6.2f} ms")
    for option in domain.option_names:
        for kind, get in (("origin", domain.origin_stager), ("probe", domain.probe_stager)):
            stager = get(option)
            stager(sim, rng)  # first holding stage calibrates the grasp once
            total = 0.0
            for _ in range(n):
                sim.new_scene(rng)
                t = time.perf_counter()
                stager(sim, rng)
                total += time.perf_counter() - t
            print(f"    {option:<5} {kind:<6} stager                             {1e3 * total / n:6.2f} ms")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=400, help="control steps per measurement")
    parser.add_argument("--block", type=int, default=40, help="steps per alternating a/b block")
    parser.add_argument("--option", default="carry")
    parser.add_argument("--stage-samples", type=int, default=20)
    args = parser.parse_args()
    limit_blas_threads()
    domain = Kinova3Domain()
    rng = np.random.default_rng(0)
    print(f"Kinova3 env speed, {args.steps} random-action steps per row (20 Hz control, 2 ms physics step)")
    env = bench_bare_vs_option_env(domain, args.option, args.steps, args.block, rng)
    bench_physics_limit(env, args.steps)
    print("  inside one simulator step:")
    bench_parts(env, args.steps // 2, rng)
    print("  what the speedups bought:")
    bench_variants(args.steps // 2, args.block, rng)
    print("  resets and staging:")
    bench_staging(domain, rng, args.stage_samples)


if __name__ == "__main__":
    main()
