"""Env steps/s during SAC training (with gradient updates), to plan training budgets.

    .venv/bin/python benchmarks/training_speed.py --domain kinova3 --steps 2000

Measures, in one run: 1 and 2 torch threads for a single training run, one run
stepping 2 envs in subprocesses (``SubprocVecEnv``, two gradient steps per
vector step, so still one update per env step), and 2 training runs in parallel
(separate processes, 1 thread each), on the option's own-origin env with the
domain's YAML hyperparameters (learning starts after 200 steps). Runs in parallel
start their timed steps together (a barrier after the warm-up), and their total is
every run's steps over one shared window, from the first start to the last end. Run
it on a quiet machine (``scripts/quiet_benchmark.sh`` pauses training jobs meanwhile):
it is the numbers, not the machine, that should vary. ``--json PATH`` writes the
rows with the command.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import shlex
import sys
import time

from retread.defaults import DEFAULT_DOMAIN


def _run(domain_name: str, option: str, steps: int, threads: int, n_envs: int, barrier, queue) -> None:
    import torch
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    torch.set_num_threads(threads)
    from retread.domains import get_domain
    from retread.domains.training import option_config
    from retread.skills.checkpoint import algorithm

    domain = get_domain(domain_name)
    config = option_config(domain, option)
    kwargs = {**config.algo_kwargs, "learning_starts": 200}
    kwargs["gradient_steps"] = kwargs.get("gradient_steps", 1) * n_envs  # same updates per env step
    make = [lambda: domain.make_env(option)] * n_envs
    env = SubprocVecEnv(make, start_method="spawn") if n_envs > 1 else DummyVecEnv(make)
    model = algorithm(config.algo)("MlpPolicy", env, device="cpu", verbose=0,
                                   policy_kwargs=config.policy_kwargs or None, **kwargs)
    model.learn(200)  # random warm-up, excluded from the timing
    barrier.wait()  # parallel runs time the same window
    start = time.monotonic()  # system-wide: comparable between the processes
    model.learn(steps, reset_num_timesteps=False)
    queue.put((start, time.monotonic()))
    env.close()


def measure(domain: str, option: str, steps: int, threads: int, parallel: int, n_envs: int) -> tuple[list[float], float]:
    """Steps/s of each run over its own timed steps, and of all of them together over one shared window."""
    context = mp.get_context("spawn")
    queue, barrier = context.Queue(), context.Barrier(parallel)
    procs = [context.Process(target=_run, args=(domain, option, steps, threads, n_envs, barrier, queue))
             for _ in range(parallel)]
    for p in procs:
        p.start()
    windows = [queue.get() for _ in procs]
    for p in procs:
        p.join()
    shared = max(end for _, end in windows) - min(start for start, _ in windows)
    return [steps / (end - start) for start, end in windows], parallel * steps / shared


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--domain", default=DEFAULT_DOMAIN)
    parser.add_argument("--option", default="reach")
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--json", default=None, help="also write the rows to this file")
    args = parser.parse_args()
    print(f"SAC training speed, {args.domain}/{args.option}, {args.steps} timed steps per run")
    print(f"{'setting':<34}{'steps/s per run':>16}{'total (one window)':>19}")
    settings = (("1 run, 1 thread", 1, 1, 1), ("1 run, 2 threads", 2, 1, 1), ("1 run, 2 envs (subprocesses)", 1, 1, 2),
                ("2 runs in parallel, 1 thread each", 1, 2, 1))
    rows = []
    for label, threads, parallel, n_envs in settings:
        per_run, total = measure(args.domain, args.option, args.steps, threads, parallel, n_envs)
        rows.append({"setting": label, "per_run": per_run, "total": total})
        print(f"{label:<34}{sum(per_run) / len(per_run):>16.1f}{total:>19.1f}", flush=True)
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"command": shlex.join(["python", "benchmarks/training_speed.py", *sys.argv[1:]]),
                       "domain": args.domain, "option": args.option, "steps": args.steps, "rows": rows}, f, indent=2)


if __name__ == "__main__":
    main()
