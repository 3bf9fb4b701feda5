"""Steps per second of the Kinova3 domain: bare robosuite env, our OptionEnv, raw MuJoCo.

    .venv/bin/python benchmarks/kinova3_env_speed.py [--steps 400]

All on one core, random actions in [-1, 1]^7, in one run. Times are CPU time of
this process (``time.process_time``), so other jobs on a shared machine do not
count; comparisons alternate blocks in random order from identical states.

(a) the bare robosuite env (``Kinova3CupEnv.step``, what our simulator wraps);
(b) ``OptionEnv.step`` on the *same* env instance, from the same states with the
    same actions (blocks alternate a/b from one saved state, so machine load
    and physics are identical) -- the ratio is the overhead of the simulator
    wrapper (mj_forward, features, constraint checks, observation) plus the
    generic env (TERM, maintenance, reward);
(c) ``mujoco.mj_step`` x substeps with the controls held: the physics limit,
    i.e. what robosuite's Python controller costs on top.

Then what the speedups bought: robosuite's action limits cached (on vs off),
robosuite observables (off vs on), BLAS threads (default vs 1), and
reset/staging costs per option.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from retread.domains.kinova3 import Kinova3Domain


def rate(n: int, seconds: float) -> str:
    return f"{n / seconds:8.1f} steps/s ({1e3 * seconds / n:6.2f} ms/step)"


clock = time.process_time


def timed(fn, actions) -> float:
    t = clock()
    for a in actions:
        fn(a)
    return clock() - t


def bench_bare_vs_option_env(domain, option, steps, block, rng):
    env = domain.make_env(option)
    env.reset(seed=0)
    sim = env.sim
    bare = sim.env  # the robosuite env inside our simulator

    def option_step(a):
        env._t = 0  # keep stepping past termination/horizon: the same physics as (a)
        env.step(a)

    runs = {"bare": lambda a: bare.step(a.astype(np.float64)), "option": option_step}
    spent = {name: 0.0 for name in runs}
    done = 0
    while done < steps:
        env.reset()
        start = sim.get_state()
        actions = rng.uniform(-1, 1, (block, 7)).astype(np.float32)  # what action_space.sample() gives
        for name in rng.permutation(list(runs)):
            sim.set_state(start)
            spent[name] += timed(runs[name], actions)
        done += block
    bare_s, opt_s = spent["bare"], spent["option"]
    print(f"(a) bare robosuite env.step        {rate(done, bare_s)}")
    print(f"(b) OptionEnv.step ({option:<5})       {rate(done, opt_s)}")
    print(f"    overhead (b)/(a) - 1           {100 * (opt_s / bare_s - 1):+6.2f} %   (target <= 5 %; noisy on a shared machine)")
    # the same overhead without the noise of two physics runs: OptionEnv.step with robosuite's step stubbed
    # out, so only what we add runs (mj_forward, features, constraints, observation, TERM/maintain/reward)
    real_step = bare.step
    bare.step = lambda action: None
    try:
        n = 500
        wrapper_s = timed(option_step, rng.uniform(-1, 1, (n, 7)).astype(np.float32))
    finally:
        bare.step = real_step
    wrapper_ms = 1e3 * wrapper_s / n
    print(
        f"    wrapper alone: {wrapper_ms:.3f} ms/step = {100 * wrapper_ms / (1e3 * bare_s / done):.1f} % of (a)"
        "   (mj_forward + features + checks + observation + OptionEnv)"
    )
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
    t = clock()
    for _ in range(steps):
        for _ in range(substeps):
            mujoco.mj_step(m, d)
    seconds = clock() - t
    print(f"(c) mujoco.mj_step x {substeps} (physics)    {rate(steps, seconds)}")


def bench_variants(steps, block, rng):
    """Bare env variants, interleaved blocks from identical resets (same physics, same load)."""
    from threadpoolctl import threadpool_limits

    from retread.domains.kinova3.scene import Kinova3CupEnv

    envs = {
        "ours": Kinova3CupEnv(seed=0),
        "limits not cached": Kinova3CupEnv(seed=0, cache_action_limits=False),
        "observables on": Kinova3CupEnv(seed=0, observables=True),
        "1 BLAS thread": None,  # "ours" under threadpool_limits(1)
    }
    spent = {name: 0.0 for name in envs}
    done, seed = 0, 0
    while done < steps:
        actions = rng.uniform(-1, 1, (block, 7))
        for name in rng.permutation(list(envs)):
            env = envs[name] or envs["ours"]
            env.rng = np.random.default_rng(seed)
            env.reset()
            if name == "1 BLAS thread":
                with threadpool_limits(limits=1, user_api="blas"):
                    spent[name] += timed(env.step, actions)
            else:
                spent[name] += timed(env.step, actions)
        done += block
        seed += 1
    # per-step costs measured directly (robust to machine load, unlike whole-step A/B rows below)
    substeps = int(round(envs["ours"].control_timestep / envs["ours"].model_timestep))
    for name in ("limits not cached", "ours"):
        robot = envs[name].robots[0]
        n = 20000
        t = clock()
        for _ in range(n):
            robot.action_dim
        per_call = (clock() - t) / n
        # robosuite asks 3x per substep: robot_env._pre_action (2x), FixedBaseRobot.control (1x)
        print(f"    robot.action_dim, {name:<18} {1e6 * per_call:6.2f} us/call = {3e3 * substeps * per_call:.3f} ms/step")
    obs_env = envs["observables on"]
    n = 200
    t = clock()
    for _ in range(n):
        for _ in range(substeps):
            obs_env._update_observables()
        obs_env._get_observations()
    print(f"    robosuite observables (robot proprio) update + get      {1e3 * (clock() - t) / n:.3f} ms/step")
    ours = spent["ours"]
    print(f"    bare env as used (limits cached, observables off)  {rate(done, ours)}")
    for name, label in (
        ("limits not cached", "robosuite's action limits recomputed"),
        ("observables on", "robosuite observables on"),
        ("1 BLAS thread", "same, BLAS limited to 1 thread"),
    ):
        print(f"    {label:<50} {rate(done, spent[name])}  -> ours is {100 * (spent[name] / ours - 1):+5.1f} % faster")
    for env in envs.values():
        if env is not None:
            env.close()


def bench_staging(domain, rng, n):
    sim = domain.make_simulator(seed=0)
    sim.new_scene(rng)
    t = clock()
    for _ in range(n):
        sim.new_scene(rng)
    reset_ms = 1e3 * (clock() - t) / n
    print(f"    new_scene (robosuite reset, hard_reset=False)   {reset_ms:6.2f} ms")
    for option in domain.option_names:
        for kind, get in (("origin", domain.origin_stager), ("probe", domain.probe_stager)):
            stager = get(option)
            stager(sim, rng)  # first holding stage calibrates the grasp once
            total = 0.0
            for _ in range(n):
                sim.new_scene(rng)
                t = clock()
                stager(sim, rng)
                total += clock() - t
            print(f"    {option:<5} {kind:<6} stager                             {1e3 * total / n:6.2f} ms")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=400, help="control steps per measurement")
    parser.add_argument("--block", type=int, default=40, help="steps per alternating a/b block")
    parser.add_argument("--option", default="carry")
    parser.add_argument("--stage-samples", type=int, default=20)
    args = parser.parse_args()
    domain = Kinova3Domain()
    rng = np.random.default_rng(0)
    print(f"Kinova3 env speed, {args.steps} random-action steps per row, CPU time (20 Hz control, 2 ms physics)")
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
