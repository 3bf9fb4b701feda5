"""Steps per second of the Kinova3 domain: bare robosuite env, our OptionEnv, raw MuJoCo.

    .venv/bin/python benchmarks/kinova3_env_speed.py [--repeats 10] [--json docs/figures/kinova3-env-speed.json]

All on one core, random actions in [-1, 1]^7, in one run. Times are CPU time of
this process (``time.process_time``), so other jobs on a shared machine count
only through the caches and cores they share.

(a) the bare robosuite env (``Kinova3CupEnv.step``, what our simulator wraps);
(b) ``OptionEnv.step`` on the *same* env instance: every step is run both ways from
    the same saved state with the same action, in random order, so physics and
    machine load are the same for both; the overhead is the median over the steps
    of (b)/(a) - 1, with its quartiles. Then what the wrapper does per step,
    each part timed alone: positions and contacts after the step (``mj_kinematics``
    + ``mj_collision``, so features are a function of the state), features + constraint checks +
    observation, and OptionEnv's TERM, maintenance and shaping;
(c) ``mujoco.mj_step`` x substeps with the controls held: the physics limit,
    i.e. what robosuite's Python controller costs on top.

Then what the speedups bought: robosuite's action limits cached (on vs off),
robosuite observables (off vs on), BLAS threads (default vs 1), and
reset/staging costs per option. ``--json`` writes (a), (b), the overhead and the
parts with the command (the results page quotes them).
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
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


def bench_bare_vs_option_env(domain, option, repeats, block, rng) -> tuple[object, dict]:
    env = domain.make_env(option)
    env.reset(seed=0)
    sim = env.sim
    bare = sim.env  # the robosuite env inside our simulator

    def option_step(a):
        env._t = 0  # keep stepping past termination/horizon: the same physics as (a)
        env.step(a)

    runs = {"bare": lambda a: bare.step(a.astype(np.float64)), "option": option_step}
    spent = {name: [] for name in runs}
    for _ in range(repeats):
        env.reset()
        for a in rng.uniform(-1, 1, (block, 7)).astype(np.float32):  # what action_space.sample() gives
            state = sim.get_state()
            for name in rng.permutation(list(runs)):  # both from this state, in random order: same physics, same load
                sim.set_state(state)
                start = clock()
                runs[name](a)
                spent[name].append(clock() - start)
    bare_s, option_s = (np.array(spent[name]) for name in runs)
    q1, median, q3 = 100 * (np.percentile(option_s / bare_s, [25, 50, 75]) - 1)
    print(f"(a) bare robosuite env.step        {rate(1, float(np.median(bare_s)))}")
    print(f"(b) OptionEnv.step ({option:<5})       {rate(1, float(np.median(option_s)))}")
    print(f"    overhead (b)/(a) - 1           {median:+6.2f} % median over {len(bare_s)} steps, each run both ways "
          f"(quartiles {q1:+.2f}, {q3:+.2f} %; target <= 5 %)")
    return env, {"steps": len(bare_s), "bare_ms": 1e3 * float(np.median(bare_s)), "option_ms": 1e3 * float(np.median(option_s)),
                 "overhead_pct": {"median": float(median), "q1": float(q1), "q3": float(q3)}}


def bench_parts(env, steps, rng) -> dict:
    """What OptionEnv.step adds to the robosuite step, part by part (each timed alone, per step)."""
    sim = env.sim
    start = sim.get_state()
    actions = rng.uniform(-1, 1, (steps, 7))
    sim.set_state(start)
    t_step = timed(sim.step, actions)
    view = env._layout.view(sim.features())

    def fresh(_):  # force the (normally once-per-step, cached) recomputation
        sim._dirty = True
        sim.features(), sim.violations(), sim.observation()

    def checks(_):
        distance = env.task.distance(view)
        env.task.reward(distance, distance, env.task.success(view))
        env.option_spec.holds("maintain", view)

    parts = {
        "positions and contacts after the step (mj_kinematics + mj_collision)": lambda _: sim._after_change(),
        "features + constraint checks + observation": fresh,
        "OptionEnv: TERM, maintenance, shaping, reward": checks,
    }
    print(f"    Kinova3Simulator.step (env.step + positions, contacts)  {1e3 * t_step / steps:6.2f} ms")
    cost = {}
    for name, fn in parts.items():
        cost[name] = 1e6 * timed(fn, actions[:200]) / 200
        print(f"    {name:<50} {cost[name]:7.1f} us")
    print(f"    {'sum':<50} {sum(cost.values()):7.1f} us")
    sim.set_state(start)
    return cost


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
    parser.add_argument("--steps", type=int, default=400, help="control steps per measurement of (c) and the speedups")
    parser.add_argument("--repeats", type=int, default=10, help="episodes (fresh scenes) of the a/b comparison")
    parser.add_argument("--block", type=int, default=40, help="steps per episode, each run both ways")
    parser.add_argument("--option", default="carry")
    parser.add_argument("--stage-samples", type=int, default=20)
    parser.add_argument("--json", default=None, help="also write (a), (b), the overhead and its parts to this file")
    args = parser.parse_args()
    domain = Kinova3Domain()
    rng = np.random.default_rng(0)
    print("Kinova3 env speed, random actions, CPU time (20 Hz control, 2 ms physics)")
    env, ab = bench_bare_vs_option_env(domain, args.option, args.repeats, args.block, rng)
    print("  what the wrapper does per step:")
    parts = bench_parts(env, args.steps // 2, rng)
    bench_physics_limit(env, args.steps)
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"command": shlex.join(["python", "benchmarks/kinova3_env_speed.py", *sys.argv[1:]]),
                       "option": args.option, "repeats": args.repeats, "block": args.block, **ab, "parts_us": parts},
                      f, indent=2)
    print("  what the speedups bought:")
    bench_variants(args.steps // 2, args.block, rng)
    print("  resets and staging:")
    bench_staging(domain, rng, args.stage_samples)


if __name__ == "__main__":
    main()
